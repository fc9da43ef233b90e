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
    t_peak3 = None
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
                if abs(math.degrees(float(r["th3"]))) > peak[2]:
                    t_peak3 = t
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
        "t_peak_th3_after_lift_off_s": None if lift_off is None or t_peak3 is None else round(t_peak3 - lift_off, 2),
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


def recovery(cell: dict[str, Any]) -> float | None:
    tr = cell.get("truth")
    return None if not tr else tr.get("th3_under_1deg_after_lift_off_s")


def verdict(cells: dict[str, dict[str, Any]]) -> tuple[str, str]:
    """(verdict, why) of the claim "the energy law damps th3 better than PD and LQR, and its th3 peak is small":
    better = a lower peak |th3| than both baselines and, where the plant's truth says how long the swing lasted
    after lift-off, a swing back under 1 deg no later than theirs; small = under ``SMALL_TH3_DEG``."""
    done = {law: c for law, c in cells.items() if c.get("status") == "COMPLETE" and c.get("metrics")}
    if "energy" not in done or not any(k in done for k in ("pd", "lqr")):
        return "not judged", "the energy law or both baselines did not complete"
    p = {law: float(c["metrics"]["peak_theta_deg"][2]) for law, c in done.items()}
    rec = {law: recovery(c) for law, c in done.items()}
    base = [k for k in ("pd", "lqr") if k in done]
    e = p["energy"]
    lower_peak = all(e < p[k] for k in base)
    faster = all(rec["energy"] is None or rec[k] is None or rec["energy"] <= rec[k] for k in base)
    small = e < SMALL_TH3_DEG
    nums = ", ".join(f"{k} {v:.1f} deg" for k, v in p.items())
    why = f"peak |th3|: {nums}"
    if any(v is not None for v in rec.values()):
        why += "; |th3| under 1 deg for good after lift-off: " + ", ".join(
            f"{k} {v:.1f} s" for k, v in rec.items() if v is not None
        )
    if lower_peak and faster and small:
        over = ", over soonest" if rec["energy"] is not None else ""
        return "survives", why + f"; the energy law's swing is the smallest{over} and under {SMALL_TH3_DEG:g} deg"
    if lower_peak or faster:
        parts = [w for w, ok in (("the lowest peak", lower_peak), ("the soonest recovery", faster)) if ok]
        return "partly", why + f"; the energy law has {' and '.join(parts)}, not all of the claim" + (
            "" if small else f" (its peak is not under {SMALL_TH3_DEG:g} deg)"
        )
    worse = " and ".join(k for k in base if p[k] <= e)
    sooner = " and ".join(
        k for k in base if rec["energy"] is not None and rec[k] is not None and rec[k] < rec["energy"]
    )
    tail = f"; {worse} swing the payload less" + (f", {sooner} bring it back under 1 deg sooner" if sooner else "")
    return "does not survive", why + tail + ", than the energy law"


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


def command_line(step: str) -> str:
    """This run's command as a reader would type it (the run folders' place left out: it is the machine's)."""
    args, skip = [], False
    for a in sys.argv[1:]:
        if skip:
            skip = False
            continue
        if a == "--runs":
            skip = True
            continue
        if not a.startswith("--runs="):
            args.append(a)
    return " ".join(["python scripts/fidelity_study.py", *args])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default=str(ROOT / "configs" / "px4_payload.toml"))
    ap.add_argument("--laws", default=",".join(LAWS))
    ap.add_argument("--px4", nargs="?", const="", default=None, metavar="BUILD",
                    help="PX4 build for step (c) (default: MAVLIFT_PX4_BUILD, else ../shared/px4-sitl)")  # fmt: skip
    ap.add_argument("--no-px4", action="store_true", help="skip step (c)")
    ap.add_argument("--px4-instance", type=int, default=None, metavar="K", help="first PX4 instance for step (c)")
    ap.add_argument(
        "--steps",
        default="a,b,c",
        help="which steps to run (a, b, c; 'none' with --merge: re-write the table from fidelity.json)",
    )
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
    flying = any(x in steps for x in ("b", "c"))
    runs = Path(args.runs) if args.runs else Path(tempfile.mkdtemp(prefix="mavlift-fidelity-")) if flying else Path()
    if flying:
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
    commands: dict[str, str] = {k: v for k, v in old.get("commands", {}).items() if k not in steps}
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
        commands[step] = command_line(step)
    after = conditions()
    print(f"conditions after: {after.describe()}", flush=True)
    verdicts = {step: verdict(cells) for step, cells in results.items()}
    doc = {"config": str(config.relative_to(ROOT)) if config.is_relative_to(ROOT) else config.name, "laws": laws,
           "results": results, "verdicts": verdicts, "notes": notes, "conditions": conds, "commands": commands,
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
        f"both cables are taut and the payload's centre is above {AIRBORNE_M:g} m. (a) starts in the air with the "
        "payload hanging plumb (the model has no ground and no slack cable); (b) and (c) start on the ground and lift "
        "the payload off, so their swing includes the lift-off (the cables come taut at ~20 deg); (b) flies the "
        "emulator's PX4-like attitude controller on the true state, (c) PX4's EKF2, attitude controller and mixer on "
        "the plant's noisy sensors. Settling is mavlift's (from the switch to OFFBOARD into the 5 cm / 2 % band for "
        "good); the flown missions end at the config's 0.2 m band, so *never* is common there.",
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
    md += ["", "## Commands and conditions", ""]
    for step in ("a", "b", "c"):
        if step in conds:
            cmd = f"`{commands[step]}`; " if step in commands else ""
            md.append(f"- ({step}) {cmd}machine {conds[step]}")
    (out / "fidelity.md").write_text("\n".join(md) + "\n")
    print(f"wrote {out / 'fidelity.md'} and fidelity.json" + (f" (runs in {runs})" if flying else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
