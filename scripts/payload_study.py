"""The payload study (issue 18, item 4): every law over the issue's cases on the 3-D plant, behind the bundled
emulator (lockstep) and behind PX4 SITL, each run judged on the plant's truth (``plant_truth.csv``).

A run is one function call, ``fly(case, law, target, out)``: the case's copy of the scenario (and of the emulator's
config) written into the run folder, ``mavlift mission run`` into it, and ``score(out)``'s figures back. The loop
over cases, laws and repeats is plain and serial; a sweep engine can call ``fly`` instead.

Cases (``CASES``): the shipped ``configs/px4_payload.toml``; the plant's payload 30 % lighter / heavier than the
controller's m3 (``[plant] m3``); both cables 15 % shorter / longer, and unequal cables (l1 +15 %, l2 -15 %); a
steady wind of 2 and 5 m/s along the plane with gusts; on the emulator only, 100 ms of latency each way and 5 %
packet loss each way (its ``[faults]``).

Per run, from the truth (``score``): peak |th3| while the payload is airborne (lift-off included; landing included,
and without it: up to the hold's end, the law's part), RMS |th3| over the hold (from both vehicles within
``HOLD_IN_M`` of their targets to ``FINAL_BEFORE_S`` before the landing's descent: the mission lands 2 s after
the bridge sees its 0.2 m band, so the hold is short), the lift-off's peak cable tension, the true spacing error
over the hold, the true final error of each vehicle and of the payload, the settle time, V's largest rise (the
bridge's summary) and the control loop's median step in vehicle time. Per case and law the spread (max - min) of
peak |th3| over repeats. Writes ``payload_study.json``, ``payload_study.png`` and the tables
(``payload_study.tables.md``) into ``--out``.

Usage: python scripts/payload_study.py [--target emulator|px4] [--cases shipped,m3-30,...] [--laws payload,...]
       [--repeats N] [--px4 BUILD] --runs DIR [--score-only] [--out docs/results]
"""

from __future__ import annotations

import argparse
import csv
import json
import re
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))

from liftoff_study import score as liftoff_score  # noqa: E402

SCENARIO = ROOT / "configs" / "px4_payload.toml"
EMULATOR_3D = ROOT / "configs" / "emulator_3d.toml"
LAWS = ("payload", "energy", "energy-basic", "pd", "lqr")
#: Airborne: the payload's centre this far above the ground [m] (it lies at l3 = 0.05 m).
AIRBORNE_M = 0.1
#: The hold starts when both vehicles are within this of their targets (truth) [m] ...
HOLD_IN_M = 0.2
#: ... and ends ``FINAL_BEFORE_S`` before the last sample with the vehicles' mean height within this of the
#: targets' (the landing's descent leaves it) [m]; the final errors are taken there.
DESCENT_M = 0.15
FINAL_BEFORE_S = 0.5


@dataclass(frozen=True)
class Case:
    """One case: keys set in the scenario's ``[plant]`` and in the emulator's ``[faults]`` (emulator only)."""

    name: str
    what: str
    plant: dict[str, str] = field(default_factory=dict)
    faults: dict[str, str] = field(default_factory=dict)

    @property
    def emulator_only(self) -> bool:
        return bool(self.faults)


CASES = (
    Case("shipped", "configs/px4_payload.toml as shipped"),
    Case("m3-30", "the plant's payload 0.35 kg (controller 0.5)", {"m3": "0.35"}),
    Case("m3+30", "the plant's payload 0.65 kg (controller 0.5)", {"m3": "0.65"}),
    Case("cables-15", "both cables 0.85 m (controller 1.0)", {"l1": "0.85", "l2": "0.85"}),
    Case("cables+15", "both cables 1.15 m (controller 1.0)", {"l1": "1.15", "l2": "1.15"}),
    Case("cables-unequal", "l1 1.15 m, l2 0.85 m (controller 1.0, 1.0)", {"l1": "1.15", "l2": "0.85"}),
    Case("wind2", "2 m/s along the plane (North), gusts 0.5 m/s std", {"wind_enu_m_s": "[0.0, 2.0, 0.0]",
                                                                       "gust_std_m_s": "0.5"}),
    Case("wind5", "5 m/s along the plane (North), gusts 1.0 m/s std", {"wind_enu_m_s": "[0.0, 5.0, 0.0]",
                                                                       "gust_std_m_s": "1.0"}),
    Case("latency100", "100 ms each way on the links (emulator)", faults={"latency_down_s": "0.1",
                                                                          "latency_up_s": "0.1"}),
    Case("loss5", "5 % packet loss each way (emulator)", faults={"loss_down": "0.05", "loss_up": "0.05"}),
)  # fmt: skip
CASE_BY_NAME = {c.name: c for c in CASES}


def _set_keys(text: str, table: str, keys: dict[str, str]) -> str:
    """``text`` with each of ``keys`` set in ``[table]`` (an existing key's line replaced, else added at the top)."""
    head = re.search(rf"^\[{re.escape(table)}\][^\n]*\n", text, flags=re.M)
    if head is None:
        return text.rstrip("\n") + f"\n\n[{table}]\n" + "".join(f"{k} = {v}\n" for k, v in keys.items())
    end = re.search(r"^\[", text[head.end() :], flags=re.M)
    stop = head.end() + (end.start() if end else len(text) - head.end())
    body = text[head.end() : stop]
    added = []
    for k, v in keys.items():
        body, n = re.subn(rf"^{re.escape(k)}\s*=.*$", f"{k} = {v}", body, count=1, flags=re.M)
        if n == 0:
            added.append(f"{k} = {v}\n")
    return text[: head.end()] + "".join(added) + body + text[stop:]


def case_files(case: Case, out: Path, scenario: Path = SCENARIO) -> tuple[Path, Path | None]:
    """The case's scenario (and, for a fault case, emulator config) written into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    s = out / "case.toml"
    s.write_text(_set_keys(scenario.read_text(), "plant", case.plant) if case.plant else scenario.read_text())
    if not case.faults:
        return s, None
    e = out / "case_emulator.toml"
    e.write_text(_set_keys(EMULATOR_3D.read_text(), "faults", case.faults))
    return s, e


def score(out: Path) -> dict[str, Any]:
    """The run's figures from its ``plant_truth.csv`` (the plant's truth) and ``summary.json`` (the bridge's)."""
    import tomllib

    sc = tomllib.loads((out / "case.toml").read_text())
    tgt, plant, par = sc["target"], sc.get("plant", {}), sc["params"]
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else {}
    res: dict[str, Any] = {"status": summary.get("exit_status", "no summary")}
    path = out / "plant_truth.csv"
    if not path.exists():
        return res
    with path.open() as fh:
        reader = csv.reader(fh)
        cols = {n: k for k, n in enumerate(next(reader))}
        a = np.array([[float(v) for v in r] for r in reader])
    if a.size == 0:
        return res

    def c(name: str) -> np.ndarray:
        return a[:, cols[name]]

    t, th3 = c("t_s"), np.degrees(np.abs(c("th3")))
    airborne = c("payload_u") > AIRBORNE_M
    e1 = np.hypot(c("uav0_n") - tgt["y1d"], c("uav0_u") - tgt["z1d"])
    e2 = np.hypot(c("uav1_n") - tgt["y2d"], c("uav1_u") - tgt["z2d"])
    both = np.maximum(e1, e2)
    res["peak_th3_deg"] = float(th3[airborne].max()) if airborne.any() else None
    res["lift_off_peak_tension_n"] = (liftoff_score(path) or {}).get("lift_off_peak_tension_n")
    rise = (summary.get("metrics") or {}).get("v_max_rise")
    res["control_dt_median_s"] = control_dt(out / "control.csv")
    res["v_rise_pct"] = None if rise is None else 100.0 * float(rise)
    k_in = np.flatnonzero(both < HOLD_IN_M)
    if k_in.size == 0:
        return res
    up_mean = 0.5 * (c("uav0_u") + c("uav1_u"))
    k_end = np.flatnonzero(up_mean >= 0.5 * (tgt["z1d"] + tgt["z2d"]) - DESCENT_M)[-1]
    k_out = int(np.searchsorted(t, t[k_end] - FINAL_BEFORE_S))
    if k_out <= k_in[0]:
        return res
    hold = slice(int(k_in[0]), k_out + 1)
    start = np.flatnonzero((c("uav0_u") > 0.2) | (c("uav1_u") > 0.2))
    t0 = t[start[0]] if start.size else t[0]
    spacing = c("uav1_n") - c("uav0_n") - (tgt["y2d"] - tgt["y1d"])
    height = c("uav1_u") - c("uav0_u") - (tgt["z2d"] - tgt["z1d"])
    l1, l2 = float(plant.get("l1", par["l1"])), float(plant.get("l2", par["l2"]))
    l3 = float(plant.get("l3", par["l3"]))
    hook = float(plant.get("hook_below_m", 0.0))
    pay_n = 0.5 * (tgt["y1d"] + tgt["y2d"])
    pay_u = 0.5 * (tgt["z1d"] + tgt["z2d"]) - hook - 0.5 * (l1 + l2) - l3
    k = int(k_out)
    out_band = np.flatnonzero(both[: k + 1] > HOLD_IN_M)
    flight = airborne.copy()
    flight[k + 1 :] = False  # up to the hold's end: the landing (two AUTO.LANDs, no law) left out
    res.update({
        "peak_th3_flight_deg": float(th3[flight].max()) if flight.any() else None,
        "hold_s": float(t[k] - t[hold.start]),
        "rms_th3_hold_deg": float(np.sqrt(np.mean(th3[hold] ** 2))),
        "spacing_err_hold_m": float(np.mean(np.abs(spacing[hold]))),
        "height_diff_hold_m": float(np.mean(np.abs(height[hold]))),
        "final_err_uav_m": [float(e1[k]), float(e2[k])],
        "final_err_payload_m": float(np.hypot(c("payload_n")[k] - pay_n, c("payload_u")[k] - pay_u)),
        "settle_s": float(t[out_band[-1] + 1] - t0) if out_band.size else 0.0,
    })  # fmt: skip
    return res


def control_dt(path: Path) -> float | None:
    """The median time between the law's steps in the flight [s, vehicle time] (100 Hz asked: 0.01 s). On PX4 SITL
    the 3-D plant and PX4 run in lockstep with each other but not with the bridge: a loaded machine that starves
    the bridge lowers the control rate in vehicle time (a run's own figure, so it is reported beside the others)."""
    if not path.exists():
        return None
    with path.open() as fh:
        t = [float(r["t"]) for r in csv.DictReader(fh) if r.get("phase") == "fly"]
    return float(np.median(np.diff(t))) if len(t) > 2 else None


def fly(case: Case, law: str, target: str, out: Path, px4_build: str | None = None, timeout_s: float = 400.0,
        scenario: Path = SCENARIO) -> dict[str, Any]:  # fmt: skip
    """One run: ``law`` on ``case`` behind ``target`` ("emulator" or "px4") into the run folder ``out``."""
    s, emu = case_files(case, out, scenario)
    cmd = [sys.executable, "-m", "mavlift", "mission", "run", str(s), "--law", law, "--out", str(out)]
    if target == "emulator":
        cmd += ["--emulator", str(emu if emu is not None else EMULATOR_3D)]
    else:
        cmd += ["--px4-sitl", str(px4_build)] if px4_build else ["--px4-sitl"]
    t0 = time.monotonic()
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=timeout_s)
        (out / "mission.log").write_text(r.stdout + r.stderr)
    except subprocess.TimeoutExpired:
        return {"status": f"no answer in {timeout_s:g} s"}
    res = score(out)
    res["wall_s"] = round(time.monotonic() - t0, 1)
    return res


def fly_in_process(s: Any, law_name: str, duration_s: float, rate_hz: float = 100.0) -> np.ndarray:
    """``law_name`` flown from the ground on the 3-D plant in process (``Plant3dBackend``: MuJoCo and its PX4-like
    attitude loop, no link), on the swing sensor's angles and the true vehicle states at ``rate_hz``. The truth per
    sample: t, the vehicles' (Y, Z) (4), th3 [rad], the payload's height [m]."""
    from mavlift.control.laws import law_memory
    from mavlift.control.remarks import remark1
    from mavlift.model.params import State
    from sim_plant.plant3d.backend import Plant3dBackend

    b = Plant3dBackend(s)
    law = s.law(law_name)
    mem = law_memory(law)
    for i in range(2):
        b.set_armed(i, True)
    k = round(1.0 / (rate_hz * b.dt_s))
    rows = []
    for _ in range(int(duration_s * rate_hz)):
        kin = [b.plane_kinematics(i) for i in range(2)]
        th, thd = b.swing()
        st = State(
            q=np.array([kin[0].y_m, kin[0].z_m, kin[1].y_m, kin[1].z_m, *th]),
            q_dot=np.array([kin[0].y_dot_m_s, kin[0].z_dot_m_s, kin[1].y_dot_m_s, kin[1].z_dot_m_s, *thd]),
        )
        u = law.update(st, s.target) if mem is None else mem.step(st, s.target, b.t_s)
        ta = remark1(u, s.controller_params, s.limits)
        b.command_plane(0, ta.phi1_rad, min(ta.f1_n, b.thrust_maps[0].max_thrust_n))
        b.command_plane(1, ta.phi2_rad, min(ta.f2_n, b.thrust_maps[1].max_thrust_n))
        b.step(k)
        v = [b.world.vehicle(i).pos_ned_m for i in range(2)]
        rows.append(
            (
                b.t_s,
                v[0][0],
                -v[0][2],
                v[1][0],
                -v[1][2],
                b.world.swing().theta_rad[2],
                float(b.world.payload_pos_enu_m()[2]),
            )
        )
    b.close()
    return np.array(rows)  # fmt: skip


def montecarlo_3d(law: str, n: int, seed: int = 0, duration_s: float = 40.0) -> dict[str, Any]:
    """Monte Carlo on the 3-D plant in process: the plant's m3 +-50 %, l1 and l2 +-20 % (``mavlift.sim.montecarlo``'s
    draw, seed ``seed``), the controller on the nominal parameters. Success as ``mavlift montecarlo``'s: both
    vehicles' true positions within 5 cm of their targets over the last 5 s (and the payload carried)."""
    from mavlift.config import load_scenario
    from mavlift.sim.montecarlo import draw_scenarios

    s = load_scenario(SCENARIO)
    drawn = draw_scenarios(s, n, {"m3": 0.5, "l1": 0.2, "l2": 0.2}, seed, known_params=False)
    ok, peaks, settle = 0, [], []
    tgt = s.target.as_array()
    for sc in drawn:
        r = fly_in_process(sc, law, duration_s)
        err = np.abs(r[:, 1:5] - tgt).max(axis=1)
        late = r[:, 0] > duration_s - 5.0
        good = bool(err[late].max() < 0.05 and r[late, 6].min() > 1.0)
        ok += good
        air = r[:, 6] > AIRBORNE_M
        peaks.append(float(np.degrees(np.abs(r[air, 5])).max()) if air.any() else float("nan"))
        out = np.flatnonzero(err > 0.05)
        if good and out.size:
            settle.append(float(r[out[-1], 0]))
    return {"law": law, "runs": n, "success_rate": ok / n, "peak_th3_deg_median": float(np.nanmedian(peaks)),
            "peak_th3_deg_max": float(np.nanmax(peaks)),
            "settle_5cm_s_median": float(np.median(settle)) if settle else None}  # fmt: skip


def _f(v: Any, fmt: str = ".2f") -> str:
    return "-" if v is None else format(v, fmt)


def _agg(rs: list[dict[str, Any]], key: str, fn: Any = np.median) -> float | None:
    v = [r[key] for r in rs if r.get(key) is not None]
    return float(fn(v)) if v else None


def tables(results: dict[str, dict[str, dict[str, list[dict[str, Any]]]]]) -> list[str]:
    lines = []
    for target, by_case in results.items():
        lines += [f"### {target}", "",
                  "| case | law | runs | complete | peak \\|th3\\| [deg] median (min-max) | spread [deg] | "
                  "peak before landing [deg] | "
                  "RMS \\|th3\\| hold [deg] | lift-off peak T [N] | spacing err [cm] | height diff [cm] | "
                  "final err UAV1 / UAV2 / payload [cm] | settle [s] | V rise [%] | control dt [s] |",
                  "|---|---|---:|---:|---|---:|---:|---:|---:|---:|---:|---|---:|---:|---:|"]  # fmt: skip
        for case, by_law in by_case.items():
            for law, rs in by_law.items():
                pk = [r["peak_th3_deg"] for r in rs if r.get("peak_th3_deg") is not None]
                done = sum(r.get("status") == "COMPLETE" for r in rs)
                fin = [r["final_err_uav_m"] for r in rs if r.get("final_err_uav_m")]
                fin_s = (
                    "-"
                    if not fin
                    else " / ".join(f"{100 * float(np.median([x[i] for x in fin])):.0f}" for i in range(2))
                    + f" / {_f(_agg(rs, 'final_err_payload_m') and 100 * _agg(rs, 'final_err_payload_m'), '.0f')}"
                )
                pk_s = "-" if not pk else f"{np.median(pk):.1f} ({min(pk):.1f}-{max(pk):.1f})"
                sp = _agg(rs, "spacing_err_hold_m")
                hd = _agg(rs, "height_diff_hold_m")
                spread = max(pk) - min(pk) if pk else None
                lines.append(
                    f"| {case} | {law} | {len(rs)} | {done} | {pk_s} | {_f(spread, '.1f')} | "
                    f"{_f(_agg(rs, 'peak_th3_flight_deg'), '.1f')} | "
                    f"{_f(_agg(rs, 'rms_th3_hold_deg'))} | {_f(_agg(rs, 'lift_off_peak_tension_n'), '.1f')} | "
                    f"{_f(None if sp is None else 100 * sp, '.1f')} | {_f(None if hd is None else 100 * hd, '.1f')} | "
                    f"{fin_s} | {_f(_agg(rs, 'settle_s'), '.1f')} | {_f(_agg(rs, 'v_rise_pct'), '.1f')} | "
                    f"{_f(_agg(rs, 'control_dt_median_s'), '.3f')} |"
                )
        lines.append("")
    return lines


def plot(results: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    targets = list(results)
    fig, axes = plt.subplots(len(targets), 1, figsize=(10, 3.2 * len(targets)), squeeze=False)
    for ax, target in zip(axes[:, 0], targets, strict=True):
        by_case = results[target]
        cases = list(by_case)
        laws = [law for law in LAWS if any(law in by_case[c] for c in cases)]
        w = 0.8 / max(1, len(laws))
        top = 40.0  # deg: a run beyond it is drawn at the top as a triangle (its value in the tables)
        for j, law in enumerate(laws):
            colour = f"C{LAWS.index(law)}" if law in LAWS else f"C{5 + j}"
            for i, case in enumerate(cases):
                pk = [r["peak_th3_deg"] for r in by_case[case].get(law, []) if r.get("peak_th3_deg") is not None]
                if pk:
                    x = i + (j - (len(laws) - 1) / 2) * w
                    ax.bar(x, min(top, float(np.median(pk))), w, color=colour, label=law if i == 0 else None)
                    ax.plot([x] * len(pk), [min(top, v) for v in pk], "k.", ms=3)
                    ax.plot([x for v in pk if v > top], [top for v in pk if v > top], "k^", ms=5)
        ax.set_ylim(0, top * 1.05)
        ax.set_xticks(range(len(cases)), cases, fontsize=8)
        ax.set_ylabel("true peak |th3| [deg]")
        ax.set_title(f"{target}: median bar, each run a dot")
        ax.legend(fontsize=7, ncol=len(laws))
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--target", choices=("emulator", "px4"), action="append",
                    help="emulator and/or px4 (repeatable; default emulator)")  # fmt: skip
    ap.add_argument("--config", default=str(SCENARIO), help="the shipped case's scenario (default %(default)s)")
    ap.add_argument("--cases", default=",".join(c.name for c in CASES))
    ap.add_argument("--laws", default=",".join(LAWS))
    ap.add_argument("--repeats", type=int, default=1, help="runs per case and law (default %(default)s)")
    ap.add_argument("--first", type=int, default=1, help="number of the first repeat (default %(default)s)")
    ap.add_argument("--px4", default=None, help="PX4 SITL build (default: mavlift's own lookup)")
    ap.add_argument("--runs", default=None, help="run folders: RUNS/TARGET/CASE-LAW-K")
    ap.add_argument("--score-only", action="store_true", help="score the run folders already in --runs, fly none")
    ap.add_argument("--out", default=str(ROOT / "docs" / "results"))
    ap.add_argument(
        "--montecarlo-3d",
        type=int,
        default=0,
        metavar="N",
        help="instead: N Monte Carlo runs per law on the 3-D plant in process (m3 +-50 %%, cables +-20 %%)",
    )
    args = ap.parse_args()
    if args.montecarlo_3d:
        laws = [x.strip() for x in args.laws.split(",") if x.strip()]
        mc = [montecarlo_3d(law, args.montecarlo_3d) for law in laws]
        for m in mc:
            print(json.dumps(m), flush=True)
        (Path(args.out) / "payload_study_montecarlo3d.json").write_text(json.dumps(mc, indent=1) + "\n")
        return 0
    cases = [c.strip() for c in args.cases.split(",") if c.strip()]
    bad = [c for c in cases if c not in CASE_BY_NAME]
    if bad:
        print(f"payload_study: unknown case {bad[0]!r} (cases: {', '.join(CASE_BY_NAME)})", file=sys.stderr)
        return 2
    laws = [x.strip() for x in args.laws.split(",") if x.strip()]
    if args.runs is None:
        print("payload_study: --runs DIR is needed (the run folders go there)", file=sys.stderr)
        return 2
    runs = Path(args.runs)
    results: dict[str, dict[str, dict[str, list[dict[str, Any]]]]] = {}
    for target in args.target or ["emulator"]:
        for name in cases:
            case = CASE_BY_NAME[name]
            if target == "px4" and case.emulator_only:
                continue
            for law in laws:
                for k in range(args.first, args.first + args.repeats):
                    out = runs / target / f"{name}-{law}-{k}"
                    if args.score_only:
                        if not (out / "case.toml").exists():
                            continue
                        r = score(out)
                    else:
                        r = fly(case, law, target, out, args.px4, scenario=Path(args.config))
                    r["run"] = out.name
                    results.setdefault(target, {}).setdefault(name, {}).setdefault(law, []).append(r)
                    print(target, name, law, k, json.dumps(r), flush=True)
    out = Path(args.out)
    (out / "payload_study.json").write_text(json.dumps(results, indent=1) + "\n")
    plot(results, out / "payload_study.png")
    (out / "payload_study.tables.md").write_text("\n".join(tables(results)) + "\n")
    print("\n".join(tables(results)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
