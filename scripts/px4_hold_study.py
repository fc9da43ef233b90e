"""mavlift's hold against PX4's own position controller, side by side, on the same two PX4 SITL (SIH) instances.

One run, one pair of instances:

1. **PX4 itself**: both vehicles arm and take off (NAV_TAKEOFF to MIS_TAKEOFF_ALT, set at boot to the
   config's target height) and hold in AUTO.LOITER for ``--settle`` + ``--window`` seconds, then land.
2. **mavlift**: for each law, ``Mission`` flies the config (targets, gains, thrust map) and holds at the
   targets for ``--settle`` + ``--window`` seconds of vehicle time (``mission.hold_s``), then lands.

Then, from each vehicle's ULog (pyulog): over the last ``--window`` s of each hold, the std and max |.| of EKF2's
estimate (``vehicle_local_position``) minus the setpoint and of SIH's ground truth
(``vehicle_local_position_groundtruth``) minus the setpoint, per NED axis (x north, y east, z down). PX4's
setpoint is its own ``vehicle_local_position_setpoint``; mavlift's is the config's target in the vehicle's
local frame (out-of-plane 0).

``--param NAME=VALUE`` sets PX4 parameters at boot for both phases (e.g. EKF2 noise settings), so a setting's
effect on SIH's hold can be measured the same way.

Usage: python scripts/px4_hold_study.py [--config configs/px4_sitl.toml] [--laws energy,pd] [--window 20]
         [--build DIR] [--instance K] [--param EKF2_ACC_NOISE=1.0 ...] [--out DIR] [--json FILE]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from mavlift.backends.px4_run import with_endpoints  # noqa: E402
from mavlift.backends.px4_sitl import Px4Sitl, free_instance_block, require_px4_build  # noqa: E402
from mavlift.backends.px4_ulog import (  # noqa: E402
    NAV_STATE_AUTO_LOITER,
    NAV_STATE_OFFBOARD,
    Hold,
    fixed_setpoint,
    hold_stats,
    last_window,
    logged_setpoint,
    read_ulog,
    segments,
)
from mavlift.config import load_mission  # noqa: E402
from mavlift.frames import paper_to_ned  # noqa: E402
from mavlift.link import px4  # noqa: E402
from mavlift.link.clock import MonotonicClock  # noqa: E402
from mavlift.link.transport import MavlinkLink  # noqa: E402
from mavlift.offboard.fleet import Fleet  # noqa: E402
from mavlift.offboard.mission import Mission  # noqa: E402
from mavlift.offboard.vehicle import Vehicle  # noqa: E402
from mavlift.runlog.run import RunFolder  # noqa: E402


def px4_hold(sitl: Px4Sitl, hold_s: float, out: Any) -> None:
    """Arm, take off, hold ``hold_s`` in AUTO.LOITER, land: PX4's own position controller."""
    links = [MavlinkLink(ep.url) for ep in sitl.endpoints]
    vs = [Vehicle(k, ep.sysid, link) for k, (ep, link) in enumerate(zip(sitl.endpoints, links, strict=True))]
    fleet = Fleet(vs, MonotonicClock())
    nan = math.nan
    try:
        fleet.wait_until(lambda: all(v.cache.heartbeat is not None for v in vs), 10.0, "heartbeats")
        for v in vs:
            fleet.command(v, px4.Cmd.COMPONENT_ARM_DISARM, (1.0,), label="arm")
            fleet.command(v, px4.Cmd.NAV_TAKEOFF, (-1.0, 0.0, 0.0, nan, nan, nan, nan), label="takeoff")

        def loitering() -> bool:
            return all(v.cache.heartbeat is not None and v.cache.heartbeat.value.mode is px4.Px4Mode.AUTO_LOITER
                       for v in vs)  # fmt: skip

        fleet.wait_until(loitering, 60.0, "takeoff to AUTO.LOITER")
        # Held for hold_s of PX4's time (its timestamps): on a loaded machine SIH runs slower than the wall.
        out.write(f"px4: both in AUTO.LOITER; holding {hold_s:g} s of vehicle time\n")
        t0 = [v.cache.vehicle_time_s or 0.0 for v in vs]

        def held() -> bool:
            return all((v.cache.vehicle_time_s or 0.0) - t > hold_s for v, t in zip(vs, t0, strict=True))

        fleet.wait_until(held, 10 * hold_s + 30, "hold")
        for v in vs:
            fleet.command(v, px4.Cmd.NAV_LAND, (0.0, 0.0, 0.0, nan, nan, nan, nan), label="land")
        fleet.wait_until(lambda: all(not v.cache.heartbeat.value.armed for v in vs if v.cache.heartbeat), 90.0,
                         "landing")  # fmt: skip
        out.write("px4: both landed\n")
    finally:
        for link in links:
            link.close()


def mavlift_hold(sitl: Px4Sitl, config: Path, law: str, hold_s: float, run_dir: Path) -> tuple[str, Any]:
    cfg = with_endpoints(load_mission(config), sitl.endpoints)
    m = dataclasses.replace(cfg.mission, law=law, hold_s=hold_s, timeout_s=max(cfg.mission.timeout_s, hold_s + 30))
    cfg = dataclasses.replace(cfg, mission=m)
    run = RunFolder(run_dir, config_file=config)
    links = [MavlinkLink(v.url, tlog=run.tlog) for v in cfg.vehicles]
    fleet = Fleet([Vehicle(k, v.sysid, links[k]) for k, v in enumerate(cfg.vehicles)], MonotonicClock())
    try:
        result = Mission(cfg, fleet, run, out=sys.stderr, status_period_s=5.0).run()
    finally:
        for link in links:
            link.close()
    return result.status.name, cfg


def plot_traces(out: Path, config: Path, laws: list[str]) -> Path | None:
    """Each law's flown Y and Z (EKF2's estimate, from control.csv) against the offline simulation of the same
    airframe and gains (``mavlift simulate``), both from the switch to OFFBOARD."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        import numpy as np
    except ImportError:
        return None
    from mavlift.config import load_scenario
    from mavlift.sim import simulate
    from mavlift.sim.result import CSV_COLUMNS

    scenario = load_scenario(config)
    fig, axes = plt.subplots(len(laws), 2, figsize=(11, 2.6 * len(laws)), squeeze=False)
    for row, law in zip(axes, laws, strict=True):
        sim = simulate(scenario, law).table()
        col = {n: j for j, n in enumerate(CSV_COLUMNS)}
        csv = out / f"mission-{law}" / "control.csv"
        if not csv.exists():
            continue
        data = np.genfromtxt(csv, delimiter=",", names=True, dtype=None, encoding=None)
        fly = data[data["phase"] == "fly"]
        t = fly["t"] - fly["t"][0]
        for ax, (a, b) in zip(row, (("y1", "y2"), ("z1", "z2")), strict=True):
            for name in (a, b):
                ax.plot(t, fly[name], label=f"{name} PX4 (estimate)")
                ax.plot(sim[:, col["t"]], sim[:, col[name]], "--", label=f"{name} offline")
            ax.set_xlim(0, max(float(t[-1]), 1.0))
            ax.set_title(f"{law}: paper {a[0].upper()} [m]")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
    axes[-1][0].set_xlabel("s since OFFBOARD")
    axes[-1][1].set_xlabel("s since OFFBOARD")
    fig.tight_layout()
    path = out / "traces.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def table(rows: list[tuple[str, int, Hold]]) -> str:
    head = (f"{'controller':<34}{'vehicle':>8}  {'est-sp std x/y/z [m]':>22}  {'est-sp max x/y/z [m]':>22}  "
            f"{'gt-sp std x/y/z [m]':>22}  {'gt-sp max x/y/z [m]':>22}")  # fmt: skip
    lines = [head, "-" * len(head)]
    for name, inst, h in rows:
        a = h.axes

        def tri(f: str, a: Any = a) -> str:
            return " / ".join(f"{getattr(a[k], f):.2f}" for k in ("x", "y", "z"))

        lines.append(f"{name:<34}{inst:>8}  {tri('est_std_m'):>22}  {tri('est_max_m'):>22}  "
                     f"{tri('gt_std_m'):>22}  {tri('gt_max_m'):>22}")  # fmt: skip
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(ROOT / "configs" / "px4_sitl.toml"))
    ap.add_argument("--laws", default="energy", help="comma-separated laws to fly after PX4's own hold")
    ap.add_argument("--window", type=float, default=20.0, help="seconds of hold judged (default 20)")
    ap.add_argument("--settle", type=float, default=8.0, help="seconds of hold before the window (default 8)")
    ap.add_argument("--build", default=None, help="PX4 build folder (default: MAVLIFT_PX4_BUILD or ../shared)")
    ap.add_argument("--instance", type=int, default=None, help="first PX4 instance (default: first free pair)")
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help="PX4 parameter at boot")
    ap.add_argument("--no-px4", action="store_true", help="skip PX4's own hold (mavlift only)")
    ap.add_argument("--out", default=None, help="folder for the runs and ULogs (default: a temporary one)")
    ap.add_argument("--json", default=None, help="write the table's numbers here")
    args = ap.parse_args()

    build = require_px4_build(args.build)
    config = Path(args.config)
    cfg = load_mission(config)
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="px4-hold-"))
    params: dict[str, float | int | str] = {}
    for item in args.param:
        name, _, value = item.partition("=")
        params[name.strip()] = value.strip()
    # PX4's takeoff climbs to MIS_TAKEOFF_ALT above home: the config's target height above the origin.
    params.setdefault("MIS_TAKEOFF_ALT", f"{cfg.scenario.target.z1d - cfg.vehicles[0].mapping.origin_z_m:g}")
    k = args.instance if args.instance is not None else free_instance_block(2, 2, 40)
    hold_s = args.settle + args.window
    sitl = Px4Sitl(build, k, 2, "sih", out / "px4", params=params, run_dir=out)
    laws = [x for x in args.laws.split(",") if x]
    statuses: dict[str, str] = {}
    try:
        sitl.start()
        sitl.wait_ready(90.0)
        if not args.no_px4:
            px4_hold(sitl, hold_s, sys.stderr)
        for law in laws:
            statuses[law], _ = mavlift_hold(sitl, config, law, hold_s, out / f"mission-{law}")
            sys.stderr.write(f"mavlift {law}: {statuses[law]}\n")
    finally:
        sitl.stop()

    rows: list[tuple[str, int, Hold]] = []
    for vk, inst in enumerate(sitl.instance_numbers):
        tgt = cfg.scenario.target
        yd, zd = ((tgt.y1d, tgt.z1d), (tgt.y2d, tgt.z2d))[vk]
        ned = paper_to_ned(yd, zd, cfg.vehicles[vk].mapping)
        mavlift_sp = fixed_setpoint((float(ned[0]), float(ned[1]), float(ned[2])))
        flown = iter(laws)
        # PX4 starts a new ULog at each arming after the first landing: the holds are read in flight order.
        for path in sitl.collected_ulogs(inst):
            logs = read_ulog(path)
            st = logs["vehicle_status"]
            holds = [("px4", s) for s in segments(st, NAV_STATE_AUTO_LOITER) if s[1] - s[0] > args.window]
            holds += [("mavlift", s) for s in segments(st, NAV_STATE_OFFBOARD) if s[1] - s[0] > args.window]
            for who, seg in sorted(holds, key=lambda h: h[1][0]):
                # Each hold ends where the vehicle was told to land: its last window s.
                win = last_window(seg, args.window)
                if who == "px4":
                    rows.append(("PX4 AUTO.LOITER", inst, hold_stats(logs, win, logged_setpoint(logs))))
                else:
                    law = next(flown, "?")
                    rows.append((f"mavlift {law} ({statuses.get(law, '?')})", inst,
                                 hold_stats(logs, win, mavlift_sp)))  # fmt: skip
    rows.sort(key=lambda r: (not r[0].startswith("PX4"), r[0], r[1]))
    print(f"hold over {args.window:g} s windows, PX4 instances {sitl.instance_numbers}, params {params}")
    print(table(rows))
    png = plot_traces(out, config, laws) if laws else None
    if png is not None:
        print(f"position traces against the offline simulation: {png}")
    print(f"runs and ULogs in {out}")
    if args.json:
        Path(args.json).write_text(json.dumps([{"controller": n, "instance": i, "window_s": [h.t0_s, h.t1_s],
                                                 **{ax: dataclasses.asdict(v) for ax, v in h.axes.items()}}
                                                for n, i, h in rows], indent=2) + "\n")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
