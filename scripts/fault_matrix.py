"""Fault matrix: the paper's group-1 mission flown by the bridge against the bundled emulator in lockstep,
under a grid of link faults, for the energy law and the baselines; writes docs/results/faults.md.

Each cell is one fresh emulator (``python -m sim_plant --lockstep``) with its faults in ``[faults]`` from the
start (so connecting, arming, the mode switches and landing see them too), and one ``Mission`` flown
in-process as ``scripts/bench_bridge.py`` does. Loss, latency, jitter, duplication and reordering act on
both directions at once. A telemetry freeze is set at run time through the sim-control socket, 3 s into
the flight, on vehicle 2, and lifted after its duration in emulator time.

Per cell: the mission's exit status, final error per vehicle, peak |th3| and the largest of |th1..th3|
(flight phase), when the failsafe fired and how long the run went on after it, resent setpoints, lockstep
gate timeouts, and the emulator's own state at the end (sim-control ``state``): no vehicle may be left
armed in OFFBOARD.

Usage: python scripts/fault_matrix.py [--quick] [--laws energy,pd,lqr] [--jobs 1] [--out docs/results/faults.md]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from mavlift.backends.emulator_process import EmulatorProcess, open_link_pair, start_emulator  # noqa: E402
from mavlift.config import load_mission  # noqa: E402
from mavlift.link.clock import MonotonicClock  # noqa: E402
from mavlift.offboard.fleet import Fleet  # noqa: E402
from mavlift.offboard.mission import Mission  # noqa: E402
from mavlift.offboard.vehicle import Vehicle  # noqa: E402
from mavlift.runlog.run import RunFolder  # noqa: E402

SCENARIO = ROOT / "configs" / "paper_group1.toml"
#: The flight phase's limit (mission.timeout_s, default 150 s): group 1 settles in about 12 s without faults,
#: so a cell that has not settled in 60 s will not; the limit keeps such cells short.
TIMEOUT_S = 60.0
#: Marks the end of what the script writes; anything after it in the output file is kept (notes, fixes).
END_MARK = "<!-- end of generated table: text below is kept when the matrix is rerun -->"


@dataclass(frozen=True)
class Cell:
    """One fault setting: ``faults`` goes into the emulator's [faults] table (both directions, both
    vehicles); ``freeze_s`` > 0 freezes vehicle 2's telemetry that long (emulator s) 3 s into the flight."""

    name: str
    faults: dict[str, float | str]
    freeze_s: float = 0.0

    def toml(self) -> str:
        lines = ["[faults]", "seed = 7"]
        lines += [f"{k} = {v!r}" for k, v in self.faults.items()]
        return "\n".join(lines) + "\n"


def _both(**kw: float) -> dict[str, float | str]:
    """The same fault value down and up: ``loss=0.2`` -> loss_down = loss_up = 0.2."""
    out: dict[str, float | str] = {}
    for k, v in kw.items():
        base, _, unit = k.partition("_")
        for d in ("down", "up"):
            out[f"{base}_{d}{'_' + unit if unit else ''}"] = v
    return out


def grid(quick: bool) -> list[Cell]:
    cells = [Cell("none", {})]
    losses = (0.2,) if quick else (0.05, 0.1, 0.2, 0.3)
    cells += [Cell(f"loss {p:.0%}", _both(loss=p)) for p in losses]
    lats = (0.05,) if quick else (0.02, 0.05, 0.1)
    cells += [Cell(f"latency {t * 1e3:.0f} ms", _both(latency_s=t)) for t in lats]
    cells.append(Cell("loss 20% + latency 50 ms", _both(loss=0.2, latency_s=0.05)))
    if not quick:
        cells.append(Cell("jitter 0..20 ms uniform", _both(jitter_s=0.02)))
        cells.append(Cell("jitter \\|N(0, 10 ms)\\|", {**_both(jitter_s=0.01), "jitter_dist": "gauss"}))
        cells.append(Cell("duplicate 20%", _both(duplicate=0.2)))
        cells.append(Cell("reorder 20% (held 10 ms)", _both(reorder=0.2)))
    cells.append(Cell("freeze 0.2 s (stale)", {}, freeze_s=0.2))
    if not quick:
        cells.append(Cell("freeze 0.5 s (stale)", {}, freeze_s=0.5))
    return cells


def _control(emu: EmulatorProcess, req: dict[str, Any]) -> dict[str, Any]:
    reply = emu.control(req)
    if not reply.get("ok"):
        raise RuntimeError(f"sim-control {req}: {reply}")
    return reply


def _freezer(emu: EmulatorProcess, duration_s: float) -> Callable[[Mission], None]:
    fired: dict[str, float] = {}

    def hook(m: Mission) -> None:
        if m.phase != "fly" or m._offboard_t is None:
            return
        now = m.vehicle_now()  # vehicle 1 keeps its clock going while vehicle 2 is frozen
        if "on" not in fired and now - m._offboard_t > 3.0:
            _control(emu, {"cmd": "fault", "vehicle": 1, "freeze": True, "freeze_mode": "stale"})
            fired["on"] = now
        elif "on" in fired and "off" not in fired and now - fired["on"] >= duration_s:
            _control(emu, {"cmd": "fault", "vehicle": 1, "freeze": False})
            fired["off"] = now

    return hook


def fly_cell(law: str, cell: Cell) -> dict[str, Any]:
    """One mission under one cell's faults; returns what the table shows."""
    with tempfile.TemporaryDirectory(prefix="mavlift-faults-") as tmp_s:
        tmp = Path(tmp_s)
        cfg_path = tmp / "mission.toml"
        cfg_path.write_text(SCENARIO.read_text() + f'\n[mission]\nlaw = "{law}"\ntimeout_s = {TIMEOUT_S}\n')
        cfg = load_mission(cfg_path)
        run = RunFolder(tmp / "run", config_file=cfg_path, tlog=False)
        l1, l2 = open_link_pair()
        emu = start_emulator(cfg_path, l1.endpoint.port, lockstep=True, log_dir=tmp, extra_toml=cell.toml())
        wall0 = time.monotonic()
        try:
            fleet = Fleet([Vehicle(0, 1, l1), Vehicle(1, 2, l2)], MonotonicClock())
            mission = Mission(cfg, fleet, run, out=open(os.devnull, "w"))  # noqa: SIM115
            if cell.freeze_s > 0:
                hook = _freezer(emu, cell.freeze_s)
                fleet.watchdogs.append(lambda: hook(mission))
            res = mission.run()
            end_t = mission.vehicle_now()
            state = _control(emu, {"cmd": "state"})
            stats = _control(emu, {"cmd": "stats"})
        finally:
            l1.close()
            l2.close()
            emu.stop()
        s = res.summary
        fs = s.get("failsafe_at_s")
        t0 = mission._t0_vehicle
        vehicles = state["vehicles"]
        return {
            "law": law,
            "cell": cell.name,
            "status": res.status.name,
            "reason": res.reason,
            "final_error_m": s.get("final_error_m"),
            "peak_theta_deg": s.get("peak_theta_deg"),
            "failsafe_at_s": fs,
            "after_failsafe_s": None if fs is None or t0 is None else end_t - t0 - fs,
            "steps": s.get("steps"),
            "resent": s.get("resent_setpoints"),
            "lockstep_timeouts": stats["lockstep"]["timeouts"],
            "end_modes": [f"{v['mode']}{' armed' if v['armed'] else ''}" for v in vehicles],
            "armed_offboard": any(v["armed"] and v["mode"] == "OFFBOARD" for v in vehicles),
            "wall_s": time.monotonic() - wall0,
        }


def _fmt_pair(xs: list[float] | None, scale: float = 1.0, digits: int = 3) -> str:
    if not xs:
        return "-"
    return " / ".join(f"{x * scale:.{digits}f}" for x in xs)


def table(rows: list[dict[str, Any]]) -> str:
    head = ("| law | fault | exit status | final error UAV1 / UAV2 [m] | peak \\|th3\\| [deg] | max \\|th1..3\\| [deg] "
            "| failsafe at [s] / then [s] | resent | gate timeouts | emulator at end | wall [s] |")  # fmt: skip
    out = [head, "|" + "---|" * 11]
    for r in rows:
        pk = r["peak_theta_deg"]
        fs = "-" if r["failsafe_at_s"] is None else f"{r['failsafe_at_s']:.2f} / {r['after_failsafe_s']:.2f}"
        status = r["status"] if r["status"] == "COMPLETE" else f"**{r['status']}** ({r['reason']})"
        ends = ", ".join(r["end_modes"]) + (" **ARMED IN OFFBOARD**" if r["armed_offboard"] else "")
        out.append(
            f"| {r['law']} | {r['cell']} | {status} | {_fmt_pair(r['final_error_m'])} "
            f"| {'-' if not pk else f'{pk[2]:.2f}'} | {'-' if not pk else f'{max(pk):.2f}'} | {fs} "
            f"| {r['resent']} | {r['lockstep_timeouts']} | {ends} | {r['wall_s']:.1f} |"
        )
    return "\n".join(out)


def write(out: Path, rows: list[dict[str, Any]], command: str, total_wall_s: float) -> None:
    kept = ""
    if out.exists():
        old = out.read_text()
        if END_MARK in old:
            kept = old.split(END_MARK, 1)[1]
    n_ok = sum(r["status"] == "COMPLETE" for r in rows)
    bad = [r for r in rows if r["armed_offboard"]]
    text = f"""# Fault matrix: group 1 over a faulty link

Generated by `{command}` ({len(rows)} missions, {total_wall_s / 60:.1f} min wall on this machine; the
script's docstring says how each cell is flown). Group 1 (configs/paper_group1.toml) in lockstep; faults
from the emulator's `[faults]` table (docs/emulator.md "Faults"), active from connection to landing, on
**both directions at once** and both vehicles, seed 7. Latency is one-way, per direction (a round trip is
twice it). The freeze cells freeze vehicle 2's telemetry ("stale": the old sample keeps coming) 3 s into
the flight; the bridge's stale limit is `mission.stale_s` = 0.3 s of vehicle time.

Columns: exit status (`MissionStatus`, with the reason when not COMPLETE); final error per vehicle and the
peak swing angles over the flight phase (summary.json); when the failsafe fired (s after the first logged
step) and how long the run went on after it until the bridge let go (both vehicles out of OFFBOARD);
setpoints resent for lack of fresh telemetry; lockstep gates that timed out (0.5 s wall: a stall); each
vehicle's mode at the end as the emulator reports it (sim-control `state`).

{n_ok} of {len(rows)} cells COMPLETE; {len(bad)} cells ended with a vehicle armed in OFFBOARD.

{table(rows)}

{END_MARK}"""
    out.write_text(text + kept)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    ap.add_argument("--quick", action="store_true", help="a few cells per law (loss 20 %%, 50 ms, both, freeze)")
    ap.add_argument("--laws", default="energy,pd,lqr", help="comma-separated [mission] laws (default: %(default)s)")
    ap.add_argument("--jobs", type=int, default=1, help="missions flown at once (each is 2 busy processes)")
    ap.add_argument("--only", default="", help="only cells whose name contains this text")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "results" / "faults.md")
    ap.add_argument("--json", type=Path, default=None, help="also write the rows as JSON here")
    args = ap.parse_args(argv)
    laws = [x.strip() for x in args.laws.split(",") if x.strip()]
    known = ("energy", "energy-basic", "pd", "lqr")
    for law in laws:
        if law not in known:
            print(f"fault_matrix: error: --laws: unknown law {law!r} (one of {', '.join(known)})", file=sys.stderr)
            return 2
    if args.jobs < 1:
        print("fault_matrix: error: --jobs must be at least 1", file=sys.stderr)
        return 2
    cells = [c for c in grid(args.quick) if args.only in c.name]
    work = [(law, c) for law in laws for c in cells]
    wall0 = time.monotonic()
    rows: list[dict[str, Any]] = []
    if args.jobs == 1:
        for law, c in work:
            rows.append(fly_cell(law, c))
            _progress(rows[-1])
    else:
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            for r in pool.map(fly_cell, *zip(*work, strict=True)):
                rows.append(r)
                _progress(r)
    parts = ["python scripts/fault_matrix.py"]
    if args.quick:
        parts.append("--quick")
    if laws != ["energy", "pd", "lqr"]:
        parts.append(f"--laws {','.join(laws)}")
    if args.only:
        parts.append(f"--only '{args.only}'")
    if args.jobs != 1:
        parts.append(f"--jobs {args.jobs}")
    write(args.out, rows, " ".join(parts), time.monotonic() - wall0)
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=1))
    print(f"wrote {args.out} ({len(rows)} cells, {(time.monotonic() - wall0) / 60:.1f} min)")
    return 0


def _progress(r: dict[str, Any]) -> None:
    err = _fmt_pair(r["final_error_m"])
    pk = r["peak_theta_deg"]
    th3 = "-" if not pk else f"{pk[2]:.2f}"
    flag = " ARMED IN OFFBOARD" if r["armed_offboard"] else ""
    print(f"{r['law']:>6} | {r['cell']:<32} | {r['status']:<14} | err {err} | th3 {th3} | gate timeouts "
          f"{r['lockstep_timeouts']} | {r['wall_s']:.1f} s{flag}  {'' if r['status'] == 'COMPLETE' else r['reason']}",
          flush=True)  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())
