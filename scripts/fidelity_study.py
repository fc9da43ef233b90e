"""Judge the law off its own model (issue 11 item 5): one scenario, every law, three steps away from the model the
law was derived from, and a plain verdict at each step on the paper's swing-suppression claim.

(a) offline: the paper's 7-DOF model (``mavlift simulate``'s ``mavlift.sim.simulate``), airborne from the start;
(b) the 3-D plant (MuJoCo) behind the bundled emulator and its PX4-like attitude controller
    (``mavlift mission run CONFIG --emulator``, lockstep): ground start, lift-off, flight, landing;
(c) the same 3-D plant as PX4's external simulator with two real PX4 SITL instances
    (``mavlift mission run CONFIG --px4-sitl BUILD --px4-instance K``; skipped, with the reason, without a build).

Every figure of (a), (b), (c) comes from mavlift's one metrics code (``mavlift.sim.metrics``: offline
``result_metrics``, flown ``summary.json``'s ``metrics``, which ``mission_metrics`` computed from what the bridge
saw); (b) and (c) add the plant's own truth (``plant_truth.csv``: the true swing while both cables are taut and the
payload above 0.3 m, slack events while airborne, cable tensions). Writes ``docs/results/fidelity.md`` and
``fidelity.json``.

Usage: python scripts/fidelity_study.py [--config configs/px4_payload.toml] [--laws energy,energy-basic,pd,lqr]
       [--px4 [BUILD] | --no-px4] [--px4-instance 20] [--runs DIR] [--out docs/results]
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT))

from mavlift.config import load_scenario  # noqa: E402
from mavlift.machine import conditions  # noqa: E402
from mavlift.sim import simulate  # noqa: E402
from mavlift.sim.metrics import result_metrics  # noqa: E402

LAWS = ("energy", "energy-basic", "pd", "lqr")
#: "th3 small": below the energy law's largest peak the paper prints (group 3, 5.02 deg; README's table).
SMALL_TH3_DEG = 5.0
#: The payload counts as airborne above this height of its centre [m] (it lies at l3 = 0.05 m).
AIRBORNE_M = 0.3
STEPS = {
    "a": "offline 7-DOF model (the law's own)",
    "b": "3-D plant behind the bundled emulator",
    "c": "3-D plant with real PX4 SITL",
}


def offline(config: Path, law: str) -> dict[str, Any]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s = load_scenario(config)
    r = simulate(s, law)
    m = result_metrics(r, s).as_dict()
    return {"status": m["exit_status"], "metrics": m, "truth": None}


def truth_figures(path: Path, l1: float, l2: float) -> dict[str, Any] | None:
    """The plant's truth: the largest true swing angles while both cables are taut and the payload airborne, time
    airborne, slack events while airborne (and in all), the largest cable tension."""
    if not path.exists():
        return None
    with path.open() as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return None
    peak = [0.0, 0.0, 0.0]
    lift_off: float | None = None
    last_over = None  # the last time |th3| > 1 deg while airborne with both cables taut
    airborne_s = 0.0
    slack_air = 0
    tension = 0.0
    prev: dict[str, str] | None = None
    for r in rows:
        up = float(r["payload_u"])
        taut = float(r["cable1_len"]) >= l1 - 0.005 and float(r["cable2_len"]) >= l2 - 0.005
        if up > AIRBORNE_M:
            airborne_s += 0.02
            t = float(r["t_s"])
            lift_off = t if lift_off is None else lift_off
            if taut:
                for k in range(3):
                    peak[k] = max(peak[k], abs(math.degrees(float(r[f"th{k + 1}"]))))
                if abs(math.degrees(float(r["th3"]))) > 1.0:
                    last_over = t
            if prev is not None:
                slack_air += int(
                    float(r["slack1"]) - float(prev["slack1"]) + float(r["slack2"]) - float(prev["slack2"])
                )
        tension = max(tension, float(r["cable1_tension_n"]), float(r["cable2_tension_n"]))
        prev = r
    last = rows[-1]
    return {
        "peak_theta_true_deg": peak, "airborne_s": round(airborne_s, 2), "slack_events_airborne": slack_air,
        "slack_events_total": int(float(last["slack1"]) + float(last["slack2"])), "peak_tension_n": tension,
        "lift_off_s": lift_off,
        "th3_under_1deg_after_lift_off_s": None if lift_off is None else round((last_over or lift_off) - lift_off, 2),
    }  # fmt: skip


def flown(config: Path, law: str, out: Path, extra: list[str], l1: float, l2: float) -> dict[str, Any]:
    """One ``mavlift mission run`` into ``out``; its summary's metrics and the plant's truth."""
    cmd = [sys.executable, "-m", "mavlift", "mission", "run", str(config), "--law", law, "--out", str(out), *extra]
    t0 = time.monotonic()
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=900)
    wall = time.monotonic() - t0
    summary = out / "summary.json"
    if not summary.exists():
        last = (r.stderr.strip().splitlines() or ["(no output)"])[-1]
        return {"status": f"no run (exit {r.returncode}: {last})", "metrics": None, "truth": None, "wall_s": wall}
    s = json.loads(summary.read_text())
    return {"status": s["exit_status"], "reason": s.get("reason"), "metrics": s.get("metrics"),
            "truth": truth_figures(out / "plant_truth.csv", l1, l2), "wall_s": round(wall, 1)}  # fmt: skip


def px4_build(arg: str | None, disabled: bool) -> tuple[Path | None, str]:
    """(the PX4 build to use, or None and why not): mavlift's one lookup (``--px4 BUILD``, else
    ``MAVLIFT_PX4_BUILD``, else ``../shared/px4-sitl`` beside the repository)."""
    from mavlift.backends.px4_sitl import find_px4_build, why_no_px4_build

    if disabled:
        return None, "--no-px4 given"
    build = find_px4_build(arg or None)
    return (build, "") if build is not None else (None, why_no_px4_build(arg or None))


def _num(v: Any, fmt: str) -> str:
    if v is None:
        return "never"
    return format(v, fmt)


def peak_th3(cell: dict[str, Any]) -> float | None:
    m = cell.get("metrics")
    return None if not m else float(m["peak_theta_deg"][2])


def verdict(cells: dict[str, dict[str, Any]]) -> tuple[str, str]:
    """(verdict, why) of the claim "the energy law damps th3 better than PD and LQR, and its th3 peak is small"."""
    p = {law: peak_th3(c) for law, c in cells.items() if c.get("status") == "COMPLETE"}
    if "energy" not in p or not any(k in p for k in ("pd", "lqr")):
        return "not judged", "the energy law or both baselines did not complete"
    e = p["energy"]
    base = {k: v for k, v in p.items() if k in ("pd", "lqr") and v is not None}
    better = all(e < v for v in base.values())
    small = e < SMALL_TH3_DEG
    nums = ", ".join(f"{k} {v:.1f} deg" for k, v in p.items() if v is not None)
    if better and small:
        return "survives", f"peak |th3|: {nums}; the energy law's is the lowest and under {SMALL_TH3_DEG:g} deg"
    if better:
        return "partly", f"peak |th3|: {nums}; the energy law's is the lowest but not small (>= {SMALL_TH3_DEG:g} deg)"
    worse = ", ".join(k for k, v in base.items() if v <= e)
    return "does not survive", f"peak |th3|: {nums}; {worse} swing(s) the payload less than the energy law"


def table(results: dict[str, dict[str, dict[str, Any]]], laws: list[str]) -> list[str]:
    lines = [
        "| step | law | status | peak \\|th3\\| [deg] (law's view) | peak \\|th1\\|/\\|th2\\| [deg] | "
        "settling 5 cm / 2 % [s] | final error UAV1 / UAV2 [m] | true peak \\|th3\\| taut, airborne [deg] | "
        "true \\|th3\\| under 1 deg for good, after lift-off [s] | slack events airborne / total | peak tension [N] |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for step, cells in results.items():
        for law in laws:
            c = cells.get(law)
            if c is None:
                continue
            m = c.get("metrics")
            tr = c.get("truth")
            if m:
                th = m["peak_theta_deg"]
                fe = m["final_error_m"]
                row = [f"{th[2]:.2f}", f"{th[0]:.1f} / {th[1]:.1f}",
                       f"{_num(m['settling_time_5cm_s'], '.1f')} / {_num(m['settling_time_2pct_s'], '.1f')}",
                       f"{fe[0]:.3f} / {fe[1]:.3f}"]  # fmt: skip
            else:
                row = ["-"] * 4
            if tr:
                slack = f"{tr['slack_events_airborne']} / {tr['slack_events_total']}"
                row += [f"{tr['peak_theta_true_deg'][2]:.2f}", _num(tr["th3_under_1deg_after_lift_off_s"], ".1f"),
                        slack, f"{tr['peak_tension_n']:.1f}"]  # fmt: skip
            elif step == "a":
                row += ["(= law's view)", "(no lift-off)", "0 / 0 (no slack in the model)", "-"]
            else:
                row += ["-"] * 4
            lines.append(f"| ({step}) | {law} | {c['status']} | " + " | ".join(row) + " |")
    return lines


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default=str(ROOT / "configs" / "px4_payload.toml"))
    ap.add_argument("--laws", default=",".join(LAWS))
    ap.add_argument("--px4", nargs="?", const="", default=None, metavar="BUILD",
                    help="PX4 build for step (c) (default: MAVLIFT_PX4_BUILD, else ../shared/px4-sitl)")  # fmt: skip
    ap.add_argument("--no-px4", action="store_true", help="skip step (c)")
    ap.add_argument("--px4-instance", type=int, default=None, metavar="K", help="first PX4 instance for step (c)")
    ap.add_argument("--steps", default="a,b,c", help="which steps to run (a, b, c)")
    ap.add_argument("--runs", default=None, help="keep the run folders here (default: a temporary folder)")
    ap.add_argument("--out", default=str(ROOT / "docs" / "results"))
    ap.add_argument("--merge", action="store_true", help="keep the steps of an earlier fidelity.json not run now")
    args = ap.parse_args()
    config = Path(args.config).resolve()
    laws = [x for x in args.laws.split(",") if x]
    steps = [x for x in args.steps.split(",") if x]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s = load_scenario(config)
    l1, l2 = s.params.l1, s.params.l2
    runs = Path(args.runs) if args.runs else Path(tempfile.mkdtemp(prefix="mavlift-fidelity-"))
    runs.mkdir(parents=True, exist_ok=True)
    out = Path(args.out)
    before = conditions()
    print(f"conditions before: {before.describe()}", flush=True)
    old: dict[str, Any] = {}
    if args.merge and (out / "fidelity.json").exists():
        old = json.loads((out / "fidelity.json").read_text())
    results: dict[str, dict[str, dict[str, Any]]] = {k: v for k, v in old.get("results", {}).items() if k not in steps}
    notes: dict[str, str] = {k: v for k, v in old.get("notes", {}).items() if k not in steps}
    conds: dict[str, str] = {k: v for k, v in old.get("conditions", {}).items() if k not in steps}
    build, why = px4_build(args.px4, args.no_px4)
    for step in ("a", "b", "c"):
        if step not in steps:
            continue
        c0 = conditions().describe()
        cells: dict[str, dict[str, Any]] = {}
        if step == "c" and build is None:
            notes["c"] = f"skipped: {why}"
            print(f"({step}) {notes['c']}", flush=True)
            continue
        for law in laws:
            if step == "a":
                cells[law] = offline(config, law)
            elif step == "b":
                cells[law] = flown(config, law, runs / f"b-{law}", ["--emulator"], l1, l2)
            else:
                extra = ["--px4-sitl", str(build)]
                if args.px4_instance is not None:
                    extra += ["--px4-instance", str(args.px4_instance)]
                cells[law] = flown(config, law, runs / f"c-{law}", extra, l1, l2)
            print(f"({step}) {law}: {cells[law]['status']}, peak |th3| {peak_th3(cells[law])}", flush=True)
        results[step] = cells
        conds[step] = f"before: {c0}; after: {conditions().describe()}"
    after = conditions()
    print(f"conditions after: {after.describe()}", flush=True)
    verdicts = {step: verdict(cells) for step, cells in results.items()}
    doc = {"config": str(config.relative_to(ROOT)) if config.is_relative_to(ROOT) else config.name, "laws": laws,
           "results": results, "verdicts": verdicts, "notes": notes, "conditions": conds,
           "small_th3_deg": SMALL_TH3_DEG}  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)
    (out / "fidelity.json").write_text(json.dumps(doc, indent=1, allow_nan=True) + "\n")
    md = [
        "# Fidelity: the law judged off its own model",
        "",
        f"Scenario `{doc['config']}`, laws {', '.join(laws)}; one run per law and step (so: whether the claim holds "
        "in these runs, not a statistic). Written by `python scripts/fidelity_study.py` (docs/plant3d.md says how "
        "each step is flown). Swing angles in the paper's convention; *law's view* = mavlift's metrics "
        "(`mavlift.sim.metrics`: offline from the model, flown from the bridge's control.csv, where the swing "
        "sensor reports the payload plumb while a cable is slack); *true* = the plant's `plant_truth.csv` while "
        f"both cables are taut and the payload's centre is above {AIRBORNE_M:g} m.",
        "",
        *table(results, laws),
        "",
        '## Verdicts: does "the energy law suppresses the swing better than PD and LQR, th3 stays small" survive?',
        "",
        f"\"Small\": peak |th3| under {SMALL_TH3_DEG:g} deg (the energy law's largest peak in the paper's groups).",
        "",
    ]
    for step in ("a", "b", "c"):
        if step in verdicts:
            v, why_v = verdicts[step]
            md.append(f"- **({step}) {STEPS[step]}: {v}.** {why_v}.")
        elif step in notes:
            md.append(f"- **({step}) {STEPS[step]}:** {notes[step]}.")
    md += ["", "## Conditions", ""]
    for step in ("a", "b", "c"):
        if step in conds:
            md.append(f"- ({step}) {conds[step]}")
    (out / "fidelity.md").write_text("\n".join(md) + "\n")
    print(f"wrote {out / 'fidelity.md'} and fidelity.json (runs in {runs})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
