"""Performance metrics of one run (offline or flown): the same function serves ``mavlift simulate`` and the
offboard bridge, so their tables and ``metrics.json`` share keys, and each metric means the same in both.

All inputs are plain arrays (the ``Result`` fields), so a flight log can be scored as well as a simulation.
The window is the law's: offline from t = 0 to the end of the run; flown, from the switch to OFFBOARD
(t = 0) to the start of the landing (control.csv's ``fly`` rows). A metric the window cannot give (the
residual swing of a flight shorter than 10 s) is None, with the reason in ``Metrics.not_available``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from mavlift.model.dynamics import kinetic_energy, swing_potential
from mavlift.model.params import FloatArray, PlantParams
from mavlift.rules.safety import judge_run
from mavlift.rules.settings import MissionSettings
from mavlift.sim.result import CSV_COLUMNS, Result
from mavlift.sim.scenario import Scenario

#: Swing level for "recovered" after a disturbance [deg] and the start of "residual" swing [s].
TH3_RECOVERY_DEG = 0.5
RESIDUAL_AFTER_S = 10.0
#: "V non-increasing": V never rises more than this share of its scale (max |V|, at least 1 J) above its lowest
#: earlier value. The energy laws keep it to 1e-15 offline and ~1e-5 flown (a 50 ms inner loop and a 250 Hz
#: step are not the paper's continuous law); PD and LQR rise 1.5-11 % on the paper's groups.
V_RISE_TOL = 1e-3

#: What the settling times mean, printed under the table.
SETTLING_NOTE = (
    "settling: from the law's start (offline t = 0; flown: the switch to OFFBOARD) until every axis is in the "
    "band for good (offline: to the end of the run; flown: to the start of the landing, which comes "
    "mission.settle_hold_s after entering the mission's band, mission.settle_band_m: the band a flown "
    "mission's COMPLETE verdict is judged by)"
)
#: The paper-style tight band [m], reported as an extra row where the mission's own band differs.
TIGHT_BAND_M = 0.05


@dataclass(frozen=True)
class StorageRise:
    """Where V (the storage function (10)) rose most above its lowest earlier value (``storage_rise``'s rise).

    ``rise_j`` [J] and ``rise_pct`` (% of V's scale, max |V|, at least 1 J) from ``from_s`` (the lowest value) to
    ``to_s`` (the peak) [s], on the run's time axis (flown: from the switch to OFFBOARD), in ``phase``;
    ``terms_j``: how much each of V's terms changed over that stretch [J] (``kinetic``, q_dot^T M q_dot / 2;
    ``swing_potential``, the angle terms; ``shaping``, the position-error terms of the energy law's k_p), which
    says what rose: motion (a cable snapping taut, a gust), the payload's swing, or the vehicles' position error
    (PX4's own loops, a model that is not the plant). docs/offboard.md, "V on the real stack"."""

    rise_j: float
    rise_pct: float
    from_s: float
    to_s: float
    phase: str
    terms_j: dict[str, float] | None = None


@dataclass(frozen=True)
class Metrics:
    """Scores of one run. Times [s] are None where the band is never held to the end of the run."""

    exit_status: str
    settling_time_2pct_s: float | None
    settling_time_5cm_s: float | None
    settling_time_band_s: float | None  # in the mission's band, ``settle_band_m`` (what COMPLETE is judged by)
    settle_band_m: float
    final_error_m: tuple[float, float]
    peak_theta_deg: tuple[float, float, float] | None  # None: not measured (a blind flight, ``blind_swing``)
    residual_swing_deg: tuple[float, float, float] | None
    th3_recovery_s: tuple[float | None, ...]
    peak_thrust_n: tuple[float, float] | None
    peak_tilt_deg: tuple[float, float] | None
    min_remark1_margin_n: tuple[float, float] | None
    clipped_fraction: float
    v_monotonic: bool | None
    v_max_rise: float | None = None  # the largest rise of V above its lowest earlier value, share of its scale
    v_rise: StorageRise | None = None  # that rise: by how much, where and of which term (None: V never rose)
    would_stop: str | None = None  # the mission's in-flight rules over this run (supervisor.judge_run)
    truth_peak_theta_deg: tuple[float, float, float] | None = None  # a blind flight's swing from the plant's truth
    not_available: dict[str, str] = field(default_factory=dict)  # key -> why it is None

    def as_dict(self) -> dict[str, object]:
        return asdict(self)


def settle_time(t: FloatArray, err: FloatArray, band: FloatArray | float) -> float | None:
    """First time after which every column of ``err`` (n, k) stays within ``band`` (k,) to the end."""
    err = np.abs(np.atleast_2d(np.asarray(err, dtype=np.float64).T).T)
    outside = np.any(err > np.asarray(band), axis=1)
    if not outside.any():
        return 0.0
    last = int(np.nonzero(outside)[0][-1])
    if last >= t.size - 1:
        return None
    return float(t[last + 1])


def _storage_rise_at(t: FloatArray, V: FloatArray, breaks: Sequence[tuple[float, float]] = ()
                     ) -> tuple[float, int, int]:  # fmt: skip
    """The largest rise of V above its lowest earlier value [J], and the indices of that low and of the peak,
    excusing steps that touch a disturbance window (the lowest value restarts after them)."""
    t, V = np.asarray(t, dtype=np.float64), np.asarray(V, dtype=np.float64)
    if V.size < 2:
        return 0.0, 0, 0
    excused = np.zeros(V.size - 1, dtype=bool)
    for a, b in breaks:
        # A step from t[k] to t[k+1] is excused if it overlaps [a, b] (a kick at a, a force over [a, b]).
        excused |= (t[1:] >= a - 1e-12) & (t[:-1] <= b + 1e-12)
    # Segments between excused steps: within each, V against its running minimum.
    cuts = np.nonzero(excused)[0] + 1
    best, lo, hi, base = 0.0, 0, 0, 0
    for seg in np.split(V, cuts):
        if seg.size > 1:
            low = np.minimum.accumulate(seg)
            k = int(np.argmax(seg - low))
            if seg[k] - low[k] > best:
                best, hi = float(seg[k] - low[k]), base + k
                lo = base + int(np.argmin(seg[: k + 1]))
        base += seg.size
    return best, lo, hi


def storage_rise(t: FloatArray, V: FloatArray, breaks: Sequence[tuple[float, float]] = ()) -> float:
    """The largest rise of V above its lowest earlier value, as a share of its scale (max |V|, at least 1),
    excusing steps that touch a disturbance window (the lowest value restarts after them)."""
    V = np.asarray(V, dtype=np.float64)
    if V.size < 2:
        return 0.0
    return _storage_rise_at(t, V, breaks)[0] / max(float(np.max(np.abs(V))), 1.0)


def storage_rise_where(t: FloatArray, V: FloatArray, breaks: Sequence[tuple[float, float]] = (), *,
                       phase: str = "", q: FloatArray | None = None, q_dot: FloatArray | None = None,
                       target: FloatArray | None = None, k_p: Sequence[float] | None = None,
                       params: PlantParams | None = None) -> StorageRise | None:  # fmt: skip
    """``storage_rise``'s rise as a ``StorageRise`` (None if V never rose). With the state ``q``, ``q_dot``
    (n, 7), ``target`` (4,), the gains ``k_p`` and the ``params`` V was computed with, each term's share."""
    t, V = np.asarray(t, dtype=np.float64), np.asarray(V, dtype=np.float64)
    rise, lo, hi = _storage_rise_at(t, V, breaks)
    if rise <= 0:
        return None
    terms = None
    if q is not None and q_dot is not None and target is not None and k_p is not None and params is not None:
        idx = [lo, hi]
        qq, qd = np.asarray(q)[idx], np.asarray(q_dot)[idx]
        e = qq[:, :4] - np.asarray(target)[None, :]
        kp = np.asarray(k_p, dtype=np.float64)
        parts = {
            "kinetic": kinetic_energy(qq, qd, params),
            "swing_potential": swing_potential(qq, params),
            "shaping": np.sum(kp * (e * np.arctan(e) - 0.5 * np.log1p(e**2)), axis=-1),
        }
        terms = {k: float(v[1] - v[0]) for k, v in parts.items()}
    return StorageRise(rise_j=rise, rise_pct=100.0 * rise / max(float(np.max(np.abs(V))), 1.0),
                       from_s=float(t[lo]), to_s=float(t[hi]), phase=phase, terms_j=terms)  # fmt: skip


def storage_monotonic(t: FloatArray, V: FloatArray, breaks: Sequence[tuple[float, float]] = (),
                      rel_tol: float = V_RISE_TOL) -> bool:  # fmt: skip
    """V non-increasing: it never rises more than ``rel_tol`` of its scale above its lowest earlier value,
    ignoring steps that touch a disturbance window (``storage_rise``)."""
    return storage_rise(t, V, breaks) <= rel_tol


def compute_metrics(
    t: FloatArray,
    q: FloatArray,
    target: FloatArray,
    start: FloatArray,
    *,
    f: FloatArray | None = None,
    phi: FloatArray | None = None,
    a: FloatArray | None = None,
    clip: np.ndarray | None = None,
    V: FloatArray | None = None,
    disturbances: Sequence[tuple[float, float]] = (),
    exit_status: str = "COMPLETE",
    rules: MissionSettings | None = None,
    q_dot: FloatArray | None = None,
    storage: tuple[Sequence[float], PlantParams] | None = None,
    phase: str = "",
    settle_band_m: float | None = None,
) -> Metrics:
    """Metrics from time ``t`` (n,), positions/angles ``q`` (n, 7), target and start positions (4,).

    The 2 % band is 2 % of each axis's commanded step |target - start| (axes without a step use the 5 cm
    band); ``disturbances`` are (start_s, end_s) windows: th3 recovery is timed from each start until
    |th3| stays under 0.5 deg, within the time before the next disturbance (None if it never does).
    ``rules``: the mission's settings to replay its in-flight safety rules with (``would_stop``,
    ``rules.safety.judge_run``).
    ``q_dot`` (n, 7) and ``storage`` (the energy law's k_p and the parameters V was computed with) split V's
    largest rise into its terms (``StorageRise.terms_j``); ``phase`` names the window (``StorageRise.phase``).
    ``settle_band_m``: the mission's settling band [m] (max |error| per axis, as ``supervisor.SettleTracker``
    judges it; default: ``rules.settle_band_m``, else 5 cm).
    """
    if settle_band_m is None:
        settle_band_m = rules.settle_band_m if rules is not None else TIGHT_BAND_M
    t = np.asarray(t, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    e = q[:, :4] - np.asarray(target)[None, :]
    step = np.abs(np.asarray(target) - np.asarray(start))
    band2 = np.where(step > 0, 0.02 * step, 0.05)
    th_deg = np.degrees(np.abs(q[:, 4:7]))
    na: dict[str, str] = {}
    late = t >= RESIDUAL_AFTER_S
    residual: tuple[float, float, float] | None = None
    if late.any():
        r = th_deg[late].max(axis=0)
        residual = (float(r[0]), float(r[1]), float(r[2]))
    else:
        na["residual_swing_deg"] = f"the run lasted {t[-1] - t[0]:.1f} s, not {RESIDUAL_AFTER_S:g}"
    recov: list[float | None] = []
    starts = sorted(d[0] for d in disturbances)
    for j, t0 in enumerate(starts):
        # Each recovery is timed until the next disturbance (or the end): later kicks are not its fault.
        t_next = starts[j + 1] if j + 1 < len(starts) else math.inf
        win = (t >= t0) & (t < t_next)
        rel = settle_time(t[win], th_deg[win, 2:3], TH3_RECOVERY_DEG)
        recov.append(None if rel is None else max(rel - t0, 0.0))

    def pair(x: FloatArray | None, fn: str, key: str) -> tuple[float, float] | None:
        if x is None or x.size == 0:
            na[key] = "not logged"
            return None
        v = getattr(np, fn)(x, axis=0)
        return (float(v[0]), float(v[1]))

    rise = None
    where = None
    if V is None:
        na["v_monotonic"] = na["v_max_rise"] = na["v_rise"] = "V not logged"
    else:
        rise = storage_rise(t, V, disturbances)
        k_p, prm = storage if storage is not None else (None, None)
        where = storage_rise_where(t, V, disturbances, phase=phase, q=q, q_dot=q_dot, target=np.asarray(target),
                                   k_p=k_p, params=prm)  # fmt: skip
    would_stop = None
    if rules is not None:
        would_stop = judge_run(t, q, np.zeros(t.size) if clip is None else clip, target, rules).describe()
    return Metrics(
        exit_status=exit_status,
        settling_time_2pct_s=settle_time(t, e, band2),
        settling_time_5cm_s=settle_time(t, e, TIGHT_BAND_M),
        settling_time_band_s=settle_time(t, e, settle_band_m),
        settle_band_m=float(settle_band_m),
        final_error_m=(float(np.hypot(*e[-1, 0:2])), float(np.hypot(*e[-1, 2:4]))),
        peak_theta_deg=(float(th_deg[:, 0].max()), float(th_deg[:, 1].max()), float(th_deg[:, 2].max())),
        residual_swing_deg=residual,
        th3_recovery_s=tuple(recov),
        peak_thrust_n=pair(f, "max", "peak_thrust_n"),
        peak_tilt_deg=pair(None if phi is None else np.degrees(np.abs(phi)), "max", "peak_tilt_deg"),
        min_remark1_margin_n=pair(a, "min", "min_remark1_margin_n"),
        clipped_fraction=float(np.mean(clip != 0)) if clip is not None and clip.size else 0.0,
        v_monotonic=None if rise is None else rise <= V_RISE_TOL,
        v_max_rise=rise,
        v_rise=where,
        would_stop=would_stop,
        not_available=na,
    )


def result_metrics(r: Result, s: Scenario, rules: MissionSettings | None = None) -> Metrics:
    """Metrics of an offline run of scenario ``s``; ``would_stop`` by ``rules`` (default: the mission's
    default settings, ``MissionSettings()``)."""
    if rules is None:
        rules = MissionSettings()
    return compute_metrics(
        r.t, r.q, s.target_state(), s.start.q[:4], f=r.f, phi=r.phi, a=r.a, clip=r.clip, V=r.V,
        disturbances=[(d.start_s, d.end_s) for d in s.disturbances], exit_status=r.status.name, rules=rules,
        q_dot=r.q_dot, storage=(s.gains.energy.k_p, s.params), phase="sim",
    )  # fmt: skip


def mission_metrics(rows: FloatArray, s: Scenario, rules: MissionSettings, exit_status: str,
                    disturbances: Sequence[tuple[float, float]] = ()) -> Metrics:  # fmt: skip
    """Metrics of a flown mission of scenario ``s`` from control.csv's flight rows (the simulator's columns,
    ``CSV_COLUMNS``): scored like the simulator, from the switch to OFFBOARD (t = 0) to the start of the landing,
    with the mission's own ``rules`` for ``would_stop``. ``disturbances``: (start_s, end_s) on that same time axis."""
    col = {name: k for k, name in enumerate(CSV_COLUMNS)}
    t = rows[:, col["t"]] - rows[0, col["t"]]
    return compute_metrics(
        t, rows[:, col["y1"] : col["theta3"] + 1], s.target_state(), s.start.q[:4],
        f=rows[:, [col["f1"], col["f2"]]], phi=rows[:, [col["phi1"], col["phi2"]]],
        a=rows[:, [col["a1"], col["a2"]]], clip=rows[:, col["clip_flags"]].astype(int), V=rows[:, col["V"]],
        disturbances=disturbances, exit_status=exit_status, rules=rules,
        q_dot=rows[:, col["y1_dot"] : col["theta3_dot"] + 1], storage=(s.gains.energy.k_p, s.params), phase="fly",
    )  # fmt: skip


#: Rows of the metrics table: (label, key, index or None, format).
TABLE_ROWS: tuple[tuple[str, str, int | None, str], ...] = (
    ("exit status", "exit_status", None, "{}"),
    ("settling 2% [s]", "settling_time_2pct_s", None, "{:.2f}"),
    ("settling, mission band {band} [s]", "settling_time_band_s", None, "{:.2f}"),
    ("settling 5 cm (extra, tighter than the mission's band) [s]", "settling_time_5cm_s", None, "{:.2f}"),
    ("final error UAV1 [m]", "final_error_m", 0, "{:.2e}"),
    ("final error UAV2 [m]", "final_error_m", 1, "{:.2e}"),
    ("peak |th1| [deg]", "peak_theta_deg", 0, "{:.3f}"),
    ("peak |th2| [deg]", "peak_theta_deg", 1, "{:.3f}"),
    ("peak |th3| [deg]", "peak_theta_deg", 2, "{:.3f}"),
    ("peak |th3|, the 3-D plant's truth [deg]", "truth_peak_theta_deg", 2, "{:.3f}"),
    ("residual |th3| after 10 s [deg]", "residual_swing_deg", 2, "{:.3f}"),
    ("peak thrust UAV1 [N]", "peak_thrust_n", 0, "{:.1f}"),
    ("peak thrust UAV2 [N]", "peak_thrust_n", 1, "{:.1f}"),
    ("peak tilt [deg]", "peak_tilt_deg", None, "{:.2f}"),
    ("min Remark-1 margin [N]", "min_remark1_margin_n", None, "{:.1f}"),
    ("clipped samples", "clipped_fraction", None, "{:.1%}"),
    ("V non-increasing (to 0.1 %)", "v_monotonic", None, "{}"),
    ("V largest rise [% of its scale]", "v_max_rise", None, "{:.1e}"),
    ("V largest rise: J, from-to [s], biggest term", "v_rise", None, "{}"),
    ("mission rules would stop", "would_stop", None, "{}"),
)

#: Keys whose None means "never settled" (every other None is "n/a" with its reason).
_SETTLING_KEYS = ("settling_time_2pct_s", "settling_time_5cm_s", "settling_time_band_s")
#: Rows shown only where some run has the value.
_SHOWN_IF_GIVEN = ("truth_peak_theta_deg",)


def _rise_cell(v: dict[str, object]) -> str:
    """``v_rise`` in a cell: how much, where, and the term that rose most."""
    terms = v.get("terms_j")
    top = f", {max(terms, key=lambda k: terms[k])}" if isinstance(terms, dict) and terms else ""
    return f"{v['rise_j']:.3g} J, {v['from_s']:.2f}-{v['to_s']:.2f} s{top}"


def _cell(m: dict[str, object], key: str, idx: int | None, fmt: str) -> str:
    v = m[key]
    if key == "v_rise":
        if isinstance(v, dict):
            return _rise_cell(v)
        if v is None and "v_rise" not in m.get("not_available", {}):  # type: ignore[operator]
            return "none"
    if v is None and key not in _SETTLING_KEYS:
        why = m.get("not_available", {}).get(key)  # type: ignore[attr-defined]
        return f"n/a ({why})" if why else "n/a"
    if key == "v_max_rise" and isinstance(v, float):
        v = 100.0 * v
    if isinstance(v, tuple | list) and idx is None:
        vals = [x for x in v if x is not None]
        if not vals:
            return "-"
        v = max(vals) if key != "min_remark1_margin_n" else min(vals)
    elif isinstance(v, tuple | list):
        v = v[idx] if idx is not None and idx < len(v) else None
    if v is None:
        return "not settled"
    return fmt.format(v)


def metrics_table(by_law: dict[str, Metrics], *, markdown: bool = False, title: str = "") -> str:
    """Laws side by side, one metric per row (plain text, or a markdown table)."""
    laws = list(by_law)
    dicts = {k: v.as_dict() for k, v in by_law.items()}
    bands = sorted({m.settle_band_m for m in by_law.values()})
    band = " / ".join(f"{b:g} m" for b in bands)
    rows = [
        (label.replace("{band}", band), [_cell(dicts[law], key, idx, fmt) for law in laws])
        for label, key, idx, fmt in TABLE_ROWS
        # The 5 cm row only where it says something the mission band's row does not.
        if not (key == "settling_time_5cm_s" and bands == [TIGHT_BAND_M])
        and (key not in _SHOWN_IF_GIVEN or any(d[key] is not None for d in dicts.values()))
    ]
    n_dist = max((len(m.th3_recovery_s) for m in by_law.values()), default=0)
    for j in range(n_dist):
        cells = []
        for law in laws:
            r = by_law[law].th3_recovery_s
            cells.append("not settled" if j >= len(r) or r[j] is None else f"{r[j]:.2f}")
        rows.append((f"th3 < {TH3_RECOVERY_DEG} deg after disturbance {j + 1} [s]", cells))
    if markdown:
        head = f"| {title or 'metric'} | " + " | ".join(laws) + " |"
        sep = "|---|" + "---:|" * len(laws)
        rows_md = [(label.replace("|", "\\|"), cells) for label, cells in rows]
        return "\n".join([head, sep, *(f"| {label} | " + " | ".join(c) + " |" for label, c in rows_md)])
    w0 = max(len(r[0]) for r in rows)
    w = [max(len(law), *(len(r[1][i]) for r in rows)) for i, law in enumerate(laws)]
    lines = [f"{title:<{w0}}  " + "  ".join(f"{law:>{w[i]}}" for i, law in enumerate(laws))]
    lines += [f"{label:<{w0}}  " + "  ".join(f"{c:>{w[i]}}" for i, c in enumerate(cells)) for label, cells in rows]
    return "\n".join([*lines, SETTLING_NOTE])


#: Why a blind flight has no swing metrics (``mission.swing = "disabled"``).
SWING_NOT_MEASURED = 'not measured: mission.swing = "disabled"'


def blind_swing(m: Metrics, truth_peak_deg: tuple[float, float, float] | None = None) -> Metrics:
    """The metrics of a flight without a swing measurement (``mission.swing = "disabled"``): the law flew with
    th = 0, so the swing it logged is no measurement. Its peak and residual swing and th3 recoveries are None
    with the reason (never 0.000); ``truth_peak_deg``, the plant's own peak |th1..3| [deg] over the flight where
    the run has a truth log (the 3-D plant), is kept apart, labelled as the truth."""
    na = {**m.not_available, "peak_theta_deg": SWING_NOT_MEASURED, "residual_swing_deg": SWING_NOT_MEASURED}
    return replace(m, peak_theta_deg=None, residual_swing_deg=None, th3_recovery_s=(),
                   truth_peak_theta_deg=truth_peak_deg, not_available=na)  # fmt: skip
