"""What an animation of a run shows, as pure functions of a run folder's data (``animation.py`` only draws it).

Two sources, both in the paper's plane (Y = North with ``y_axis = "north"``, Z = Up) [m]:

* the 3-D plant's ground truth (``plant_truth.csv``, the plant's ``TRUTH_COLUMNS``, on PX4 or behind the emulator):
  vehicles with their attitude, the cables' hook and payload ends, the payload, the cables' lengths and tensions;
* the paper's 7-DOF state (a mission's ``control.csv`` or a simulation's ``<law>.csv``) with the geometry l0..l3
  that ``summary.json`` records (``config.params``): the model's cables are rigid, their tensions are computed
  (``mavlift.model.tension``).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from mavlift.frames import quaternion_to_dcm
from mavlift.model.dynamics import payload_point
from mavlift.model.params import Q_NAMES, FloatArray, PlantParams
from mavlift.model.tension import cable_ends, cable_tensions
from mavlift.viz.plotdata import MISSION_TIME_LABEL, PlotFolderError, folder_kind, read_csv, sent_mask, simulation_runs

TRUTH_FILE = "plant_truth.csv"
#: The time axis of a scene with no run to align it to: its own first sample.
LOG_TIME_LABEL = "t [s] (from the log's first sample)"
#: A 3-D cable counts as taut when its ends are this close to its length [m]: the plant's own slack-event
#: threshold (docs/plant3d.md), so a cable drawn slack is one the plant would count slack.
TAUT_MARGIN_M = 0.005
#: Half the drawn rotor bar [m]: the Iris's rotor positions are 0.15-0.25 m from its centre (docs/plant3d.md).
ROTOR_HALF_M = 0.25
#: The truth columns an animation needs (hook, end and payload positions, the vehicles' centres).
_TRUTH_NEEDS = ("t_s", "uav0_n", "uav0_u", "uav1_n", "uav1_u", "payload_n", "payload_u",
                "hook1_n", "hook1_u", "hook2_n", "hook2_u", "end1_n", "end1_u", "end2_n", "end2_u")  # fmt: skip


#: Where a scene comes from: the 3-D plant's truth (cables that go slack) or the 7-DOF model (rigid cables).
SceneKind = Literal["plant3d", "model"]


class NoAnimationDataError(PlotFolderError):
    """A run folder without what an animation needs (one line naming what is missing)."""


@dataclass(frozen=True, eq=False)
class Scene:
    """One run as an animation draws it: n samples in the paper's plane, (Y, Z) [m] in the last axis; ``source``
    says where they come from in words.

    ``uav``, ``hook``, ``end`` (n, 2, 2): vehicle i's centre, cable i's top and payload end; ``payload`` (n, 2) its
    centre (the 7-DOF model's payload point p); ``rotor_axis`` (n, 2, 2) the unit vector along each vehicle's rotor
    bar (body forward in the plane) or None if not logged; ``taut`` (n, 2) cable i straight; ``tension_n`` (n, 2)
    or None; ``cable_length_m`` (2,) the cables' lengths, ``plane_length_m`` (n, 2) as the plane shows them (less
    their out-of-plane part); ``phase`` a label per sample or None; ``ground_z_m`` the ground (or supports) height,
    with ``ground_label``; ``theta_rad`` (n, 3) the swing angles (NaN where they say nothing)."""

    label: str
    kind: SceneKind
    source: str
    t_s: FloatArray
    uav: FloatArray
    hook: FloatArray
    end: FloatArray
    payload: FloatArray
    rotor_axis: FloatArray | None
    taut: np.ndarray
    tension_n: FloatArray | None
    cable_length_m: FloatArray
    plane_length_m: FloatArray
    phase: Sequence[str] | None
    ground_z_m: float
    ground_label: str
    y_label: str
    z_label: str
    theta_rad: FloatArray | None = None
    rotor_half_m: float = ROTOR_HALF_M  # half the drawn rotor bar [m]
    time_label: str = LOG_TIME_LABEL  # what t_s = 0 is, for the time axes


# --- what a folder records ----------------------------------------------------------------------------------


def _config(folder: Path) -> dict:  # type: ignore[type-arg]
    """summary.json's ``config`` (what the run flew; mission run and simulate write it), or {}."""
    try:
        cfg = json.loads((folder / "summary.json").read_text())["config"]
    except (OSError, ValueError, KeyError, TypeError):
        return {}
    return cfg if isinstance(cfg, dict) else {}


def run_params(folder: Path) -> PlantParams | None:
    """The plant's parameters a run recorded in summary.json (``config.params``), or None."""
    try:
        return PlantParams(**_config(folder)["params"])
    except (ValueError, KeyError, TypeError):
        return None


def _y_axis(folder: Path) -> str:
    """Which local axis paper +Y is in a mission folder ("north" unless summary.json says otherwise)."""
    try:
        return str(_config(folder)["vehicles"][0]["mapping"]["y_axis"])
    except (KeyError, TypeError, IndexError):
        return "north"


def run_time_origin_s(folder: Path) -> float | None:
    """The plant (= vehicle 1's) time of a mission's control.csv t = 0, from summary.json's
    ``time_origin_vehicle_s``; None where not recorded (a plant's log alone, an older run)."""
    try:
        v = json.loads((folder / "summary.json").read_text())["time_origin_vehicle_s"][0]
    except (OSError, ValueError, KeyError, TypeError, IndexError):
        return None
    return float(v) if isinstance(v, int | float) and np.isfinite(v) else None


def _run_label(folder: Path) -> str:
    """A mission's scenario and law from summary.json ("px4_payload, law energy"), else the folder's name."""
    cfg = _config(folder)
    return f"{cfg['scenario']}, law {cfg['law']}" if "scenario" in cfg and "law" in cfg else folder.name


def mission_swing(folder: Path) -> str:
    """A mission's ``mission.swing`` from summary.json ("required" where not recorded)."""
    try:
        return str(_config(folder)["mission"]["swing"])
    except (KeyError, TypeError):
        return "required"


def _plane_labels(y_axis: str | None) -> tuple[str, str]:
    if y_axis is None:  # an offline run: no vehicle, no local frame
        return "paper Y [m] (North when flown, y_axis = north)", "paper Z = Up (-NED z, ENU z) [m]"
    if y_axis == "east":
        return "paper Y = East (NED y, ENU x) [m]", "paper Z = Up (-NED z, ENU z) [m]"
    return "paper Y = North (NED x, ENU y) [m]", "paper Z = Up (-NED z, ENU z) [m]"


# --- the 3-D plant's truth ----------------------------------------------------------------------------------


def truth_scene(cols: Mapping[str, FloatArray], cable_length_m: Sequence[float] | None = None,
                label: str = "3-D plant", t_origin_s: float | None = None) -> Scene:  # fmt: skip
    """A Scene from plant_truth.csv's columns. ``cable_length_m``: the cables' lengths (the run's l1, l2); None
    takes each cable's longest logged end-to-end distance (a taut cable's length). ``t_origin_s``: the plant time
    of the run's control.csv t = 0 (``run_time_origin_s``), so the scene's time is the mission figures'; None: from
    the log's first sample."""
    missing = [c for c in _TRUTH_NEEDS if c not in cols]
    if missing:
        raise NoAnimationDataError(f"{TRUTH_FILE}: no column {missing[0]} (a plant truth log names the hook and end "
                                   "positions)")  # fmt: skip
    n = len(cols["t_s"])
    if n < 2:
        raise NoAnimationDataError(f"{TRUTH_FILE}: fewer than two samples")

    def pair(a: str, b: str) -> FloatArray:
        """(n, 2, 2): the (North, Up) of points a and b."""
        return np.stack([np.stack([cols[f"{x}_n"], cols[f"{x}_u"]], axis=-1) for x in (a, b)], axis=1)

    uav, hook, end = pair("uav0", "uav1"), pair("hook1", "hook2"), pair("end1", "end2")
    chord = np.linalg.norm(end - hook, axis=-1)  # in the plane
    # The cables' 3-D end-to-end distances (a cable leaves the plane when the payload swings East or West).
    span = (np.stack([cols["cable1_len"], cols["cable2_len"]], axis=-1)
            if "cable1_len" in cols and "cable2_len" in cols else chord)  # fmt: skip
    lengths = np.asarray(cable_length_m if cable_length_m is not None else np.nanmax(span, axis=0), dtype=float)
    taut = span >= lengths - TAUT_MARGIN_M
    # A cable's length as the plane shows it: less its out-of-plane part (what a slack cable is drawn with).
    lateral_sq = np.maximum(span**2 - chord**2, 0.0)
    plane_length = np.sqrt(np.maximum(lengths**2 - lateral_sq, chord**2))
    rotor = None
    quat = [f"uav{i}_q{k}" for i in range(2) for k in "wxyz"]
    if all(c in cols for c in quat):
        rotor = np.empty((n, 2, 2))
        for i in range(2):
            q = np.stack([cols[f"uav{i}_q{k}"] for k in "wxyz"], axis=-1)
            for r in range(n):
                if not np.isfinite(q[r]).all() or not np.any(q[r]):  # not logged: no bar
                    rotor[r, i] = np.nan
                    continue
                R = quaternion_to_dcm(q[r])  # MuJoCo's [w, x, y, z]: body FLU relative to world ENU
                rotor[r, i] = (R[1, 0], R[2, 0])  # body forward (x) in North, Up
    tension = None
    if "cable1_tension_n" in cols and "cable2_tension_n" in cols:
        tension = np.stack([cols["cable1_tension_n"], cols["cable2_tension_n"]], axis=-1)
    theta = None
    if all(f"th{k}" in cols for k in (1, 2, 3)):
        # The angles say nothing about a swing while a cable is slack (docs/plant3d.md): not shown then.
        theta = np.where(taut.all(axis=1)[:, None], np.stack([cols["th1"], cols["th2"], cols["th3"]], axis=-1),
                         np.nan)  # fmt: skip
    y_label, z_label = _plane_labels("north")  # the plant's plane is North-Up (docs/plant3d.md)
    return Scene(
        label=label,
        kind="plant3d",
        source="3-D plant truth (plant_truth.csv)",
        t_s=cols["t_s"] - (cols["t_s"][0] if t_origin_s is None else t_origin_s),
        uav=uav,
        hook=hook,
        end=end,
        payload=np.stack([cols["payload_n"], cols["payload_u"]], axis=-1),
        rotor_axis=rotor,
        taut=taut,
        tension_n=tension,
        cable_length_m=lengths,
        plane_length_m=plane_length,
        phase=truth_phases(cols, taut),
        ground_z_m=0.0,
        ground_label="ground",
        y_label=y_label,
        z_label=z_label,
        theta_rad=theta,
        rotor_half_m=ROTOR_HALF_M,
        time_label=LOG_TIME_LABEL if t_origin_s is None else MISSION_TIME_LABEL,
    )


def truth_angles_deg(t: FloatArray, truth_cols: Mapping[str, FloatArray], t_origin_s: float,
                     cable_length_m: Sequence[float] | None = None) -> dict[str, FloatArray]:  # fmt: skip
    """The 3-D plant's swing angles [deg] at control.csv's times ``t`` ({theta1..3}; NaN where a cable is slack or
    outside the log); ``t_origin_s``: the plant time of t = 0 (summary.json's ``time_origin_vehicle_s``)."""
    sc = truth_scene(truth_cols, cable_length_m, t_origin_s=t_origin_s)
    if sc.theta_rad is None:
        return {}
    return {f"theta{k + 1}": np.interp(t, sc.t_s, np.degrees(sc.theta_rad[:, k]), left=np.nan, right=np.nan)
            for k in range(3)}  # fmt: skip


def truth_swing_peak_deg(cols: Mapping[str, FloatArray], t0_s: float, t1_s: float,
                         cable_length_m: Sequence[float] | None = None
                         ) -> tuple[float, float, float] | None:  # fmt: skip
    """The plant's peak |th1|, |th2|, |th3| [deg] over plant time [t0_s, t1_s] of a truth log's columns, where both
    cables are taut (a slack cable's angle says nothing of a swing); None if no such sample."""
    if "t_s" not in cols or not all(f"th{k}" in cols for k in (1, 2, 3)) or len(cols["t_s"]) < 2:
        return None
    try:
        scene = truth_scene(cols, cable_length_m)
    except NoAnimationDataError:
        return None
    assert scene.theta_rad is not None
    t = cols["t_s"]
    rows = (t >= t0_s) & (t <= t1_s) & np.isfinite(scene.theta_rad).all(axis=1)
    if not rows.any():
        return None
    peak = np.degrees(np.abs(scene.theta_rad[rows])).max(axis=0)
    return float(peak[0]), float(peak[1]), float(peak[2])


def truth_phases(cols: Mapping[str, FloatArray], taut: np.ndarray) -> list[str]:
    """What each truth sample shows, from the truth alone (the plant's clock is not the bridge's): armed or not,
    the payload lifted (both cables taut) or not."""
    armed = np.zeros(len(cols["t_s"]), dtype=bool)
    for i in range(2):
        if f"uav{i}_armed" in cols:
            armed |= cols[f"uav{i}_armed"] > 0.5
    lifted = taut.all(axis=1)
    out = []
    for a, lift in zip(armed, lifted, strict=True):
        out.append(("armed" if a else "disarmed") + (", payload lifted" if lift else ", cable slack"))
    return out


# --- the paper's 7-DOF state --------------------------------------------------------------------------------


def model_scene(cols: Mapping[str, FloatArray], p: PlantParams, label: str, phase: Sequence[str] | None = None,
                ground_z_m: float | None = None, y_axis: str | None = None,
                mission: bool = False) -> Scene:  # fmt: skip
    """A Scene from the 7-DOF state columns (t, y1 ... theta3 and their _dot) and the run's geometry. The model's
    cables are rigid: drawn straight, tensions computed (``mavlift.model.tension``; negative: the link pushes).
    ``ground_z_m``: the emulator's supports (the vehicles' start height); None draws Z = 0. ``mission``: a
    mission's control.csv, whose t is kept as it is (the axis of the mission's other figures)."""
    names = ["t", *Q_NAMES, *(f"{n}_dot" for n in Q_NAMES)]
    missing = [c for c in names if c not in cols]
    if missing:
        raise NoAnimationDataError(f"no column {missing[0]} (the 7-DOF state t, y1 ... theta3_dot)")
    t = np.asarray(cols["t"], dtype=float)
    # Rows the vehicle clock stamped twice (or a cut line) cannot be differentiated; keep the strictly increasing.
    keep = np.concatenate([[True], np.diff(t) > 0]) & np.isfinite(t)
    keep &= np.all([np.isfinite(cols[c]) for c in names[1:]], axis=0)
    if keep.sum() < 2:
        raise NoAnimationDataError("fewer than two logged states")
    q = np.stack([cols[n][keep] for n in Q_NAMES], axis=-1)
    q_dot = np.stack([cols[f"{n}_dot"][keep] for n in Q_NAMES], axis=-1)
    t = t[keep]
    uav = np.stack([q[:, 0:2], q[:, 2:4]], axis=1)
    tension = cable_tensions(t, q, q_dot, p)
    y_label, z_label = _plane_labels(y_axis)
    return Scene(
        label=label,
        kind="model",
        source="7-DOF model state (rigid cables; tensions computed from the model)",
        t_s=t if mission else t - t[0],
        uav=uav,
        hook=uav.copy(),  # the paper's cables hang from the UAVs' centres
        end=cable_ends(q, p),
        payload=payload_point(q, p),
        rotor_axis=model_rotor_axes(cols, keep, phase),
        taut=np.ones((len(t), 2), dtype=bool),
        tension_n=tension,
        cable_length_m=np.array([p.l1, p.l2]),
        plane_length_m=np.broadcast_to(np.array([p.l1, p.l2]), (len(t), 2)),
        phase=[ph for ph, k in zip(phase, keep, strict=True) if k] if phase is not None else None,
        ground_z_m=0.0 if ground_z_m is None else ground_z_m,
        ground_label="Z = 0 (the 7-DOF model has no ground)" if ground_z_m is None else "supports (start height)",
        y_label=y_label,
        z_label=z_label,
        theta_rad=q[:, 4:7].copy(),
        rotor_half_m=p.l0 / 4,  # the model's UAVs are points: a symbol, a quarter of the payload's span
        time_label=MISSION_TIME_LABEL if mission else "t [s]",
    )


def model_rotor_axes(cols: Mapping[str, FloatArray], keep: np.ndarray, phase: Sequence[str] | None
                     ) -> FloatArray | None:  # fmt: skip
    """Each UAV's rotor bar (n, 2, 2), perpendicular to its thrust, from the attitude phi1, phi2 the run logged:
    thrust 1 along (-sin phi1, cos phi1), thrust 2 along (sin phi2, cos phi2) (eq. (1)'s u1, u3). Offline that is
    the model's attitude; in a mission it is the commanded one, drawn only where it was sent (``SENT_PHASES``;
    NaN, not drawn, elsewhere). None without the columns."""
    if "phi1" not in cols or "phi2" not in cols:
        return None
    phi1, phi2 = cols["phi1"][keep], cols["phi2"][keep]
    axes = np.stack([np.stack([np.cos(phi1), np.sin(phi1)], -1), np.stack([np.cos(phi2), -np.sin(phi2)], -1)], 1)
    if phase is not None:
        axes[~sent_mask([ph for ph, k in zip(phase, keep, strict=True) if k])] = np.nan
    return axes


def folder_scenes(folder: Path) -> list[Scene]:
    """The scenes of a run folder: its 3-D truth if it has one, else its 7-DOF state (a mission: one scene; a
    simulation: one per law). NoAnimationDataError (one line) if the folder holds neither."""
    if (folder / TRUTH_FILE).is_file():
        params = run_params(folder)
        nums, _ = read_csv(folder / TRUTH_FILE)
        lengths = (params.l1, params.l2) if params is not None else None
        return [truth_scene(nums, lengths, label=_run_label(folder), t_origin_s=run_time_origin_s(folder))]
    kind = folder_kind(folder)
    if kind == "montecarlo":
        raise NoAnimationDataError(f"{folder}: a Monte Carlo folder holds no trajectories")
    params = run_params(folder)
    if params is None:
        raise NoAnimationDataError(f"{folder / 'summary.json'}: no config.params (the run's l0..l3; mission run "
                                   "and simulate write it)")  # fmt: skip
    if kind == "mission":
        if (
            mission_swing(folder) == "disabled"
        ):  # e.g. PX4 SIH with no payload: the angles in control.csv are not measured
            raise NoAnimationDataError(f"{folder}: the swing was not measured (mission.swing = \"disabled\") and "
                                       "there is no plant_truth.csv: nothing says where the payload was")  # fmt: skip
        nums, texts = read_csv(folder / "control.csv")
        if "t" not in nums or len(nums["t"]) < 2:
            raise NoAnimationDataError(f"{folder / 'control.csv'}: fewer than two control steps logged")
        start = min(float(nums["z1"][0]), float(nums["z2"][0])) if "z1" in nums and "z2" in nums else None
        return [model_scene(nums, params, _run_label(folder), texts.get("phase"), start, _y_axis(folder), mission=True)]
    return [model_scene(cols, params, law) for law, cols in simulation_runs(folder).items()]


# --- frames -------------------------------------------------------------------------------------------------


def active_span(scene: Scene) -> tuple[int, int]:
    """[lo, hi) of the rows worth animating: for the 3-D truth from the first to the last sample with a vehicle
    armed, a second either side (PX4's EKF2 wait on the ground is left out); else every row."""
    if scene.phase is None or scene.kind != "plant3d":
        return 0, len(scene.t_s)
    on = np.flatnonzero([p.startswith("armed") for p in scene.phase])
    if not len(on):
        return 0, len(scene.t_s)
    t = scene.t_s
    lo = int(np.searchsorted(t, t[on[0]] - 1.0))
    hi = int(np.searchsorted(t, t[on[-1]] + 1.0, side="right"))
    return lo, max(hi, lo + 2)


def frame_rows(scene: Scene, max_frames: int) -> np.ndarray:
    """At most ``max_frames`` row indices, evenly spaced in time over ``active_span`` (the first and last
    included), no row twice."""
    if max_frames < 1:
        raise ValueError(f"max_frames must be at least 1, got {max_frames}")
    lo, hi = active_span(scene)
    t = scene.t_s[lo:hi]
    n = min(max_frames, hi - lo)
    return np.unique(_nearest(t, np.linspace(t[0], t[-1], n))) + lo


def _nearest(t: FloatArray, times_s: FloatArray) -> np.ndarray:
    """The index of the sample of ``t`` (increasing) nearest each time."""
    i = np.clip(np.searchsorted(t, times_s), 1, max(len(t) - 1, 1))
    before = np.abs(times_s - t[i - 1]) <= np.abs(t[np.minimum(i, len(t) - 1)] - times_s)
    return np.where(before, i - 1, i).clip(0, len(t) - 1)


def rows_at(scene: Scene, times_s: FloatArray) -> np.ndarray:
    """The row of ``scene`` nearest each time (the first or last row outside its span)."""
    return _nearest(scene.t_s, np.asarray(times_s, dtype=float))


def showcase_row(scene: Scene, rows: np.ndarray) -> int:
    """The one frame a still picture shows: of ``rows``, the largest payload tilt |th3| while both cables are taut
    and the payload is clear of the ground (else the highest payload)."""
    rows = np.asarray(rows)
    ok = scene.taut[rows].all(axis=1) & (scene.payload[rows, 1] > scene.ground_z_m + 0.3)
    if scene.theta_rad is not None and ok.any():
        score = np.where(ok, np.abs(scene.theta_rad[rows, 2]), -1.0)
        return int(rows[int(np.argmax(score))])
    return int(rows[int(np.argmax(scene.payload[rows, 1]))])


def cable_polyline(hook: FloatArray, end: FloatArray, length_m: float, taut: bool, n_points: int = 21) -> FloatArray:
    """The drawn cable, (k, 2): the straight segment [hook, end] when taut; when slack a parabola through both
    ends sagging downward so that the drawn curve is ``length_m`` long (bisection on the sag), no lower than
    ``min(hook, end)`` minus the length (a slack cable hangs, it does not stretch)."""
    hook, end = np.asarray(hook, dtype=float), np.asarray(end, dtype=float)
    if taut:
        return np.stack([hook, end])
    s = np.linspace(0.0, 1.0, n_points)
    base = hook[None, :] + s[:, None] * (end - hook)[None, :]
    bump = 4.0 * s * (1.0 - s)  # 1 at the middle, 0 at the ends

    def curve(sag: float) -> FloatArray:
        c = base.copy()
        c[:, 1] -= sag * bump
        return c

    def arc(c: FloatArray) -> float:
        return float(np.sum(np.linalg.norm(np.diff(c, axis=0), axis=1)))

    if arc(base) >= length_m:
        return curve(0.0)
    lo, hi = 0.0, length_m
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if arc(curve(mid)) < length_m else (lo, mid)
    return curve(0.5 * (lo + hi))


def plot_limits(scenes: Sequence[Scene], rows: Sequence[np.ndarray], margin_m: float = 0.5
                ) -> tuple[tuple[float, float], tuple[float, float]]:  # fmt: skip
    """((y_min, y_max), (z_min, z_max)) [m] holding every drawn point of the given rows, the ground and a margin."""
    ys, zs = [], []
    for sc, r in zip(scenes, rows, strict=True):
        bottom = 2.0 * sc.payload[r] - sc.end[r].mean(axis=1)  # the payload box's far side (``ScenePanel``)
        pts = np.concatenate([sc.uav[r].reshape(-1, 2), sc.end[r].reshape(-1, 2), sc.payload[r], bottom])
        ys.append(pts[:, 0])
        zs.append(np.append(pts[:, 1], sc.ground_z_m))
    y, z = np.concatenate(ys), np.concatenate(zs)
    y, z = y[np.isfinite(y)], z[np.isfinite(z)]
    return (float(y.min()) - margin_m, float(y.max()) + margin_m), (float(z.min()) - margin_m, float(z.max()) +
                                                                     margin_m)  # fmt: skip


def hanging_tension_n(p: PlantParams) -> float:
    """Each cable's tension at the model's hanging equilibrium (plumb cables): m3 g / 2 [N]."""
    return 0.5 * p.m3 * p.g


def describe_time(scene: Scene, row: int) -> str:
    """A frame's clock line: time and phase."""
    text = f"t = {scene.t_s[row]:6.2f} s"
    return text + (f"   phase: {scene.phase[row]}" if scene.phase is not None else "")


def describe_tensions(scene: Scene, row: int) -> str:
    """The cables' tensions at a frame ("" where not known)."""
    if scene.tension_n is None or not np.isfinite(scene.tension_n[row]).all():
        return ""
    return f"T1 = {scene.tension_n[row, 0]:.1f} N, T2 = {scene.tension_n[row, 1]:.1f} N"
