"""Speed of the 3-D plant (sim_plant.plant3d) and of its PX4 lockstep loop (sim_plant.px4_sim), each against a
baseline measured in the same run.

1. **Plant alone**: ``World3d.step`` (rotor wrenches, motor lag, drag, slack counting + MuJoCo) on the payload
   scenario, both vehicles at the hover command with the payload hanging, in physics steps per wall second;
   baseline: MuJoCo's own ``mj_step`` on the same model with nothing computed in Python (the engine's floor).
   Sim seconds per wall second = steps/s x timestep.
2. **PX4 lockstep loop** (with ``--px4``, needs a PX4 build): two PX4 SITL instances (10016 Iris, external mode)
   on the plant at ``--speed 0`` (as fast as both PX4 answer), idle on the ground after "Ready for takeoff", in
   PX4 seconds per wall second, PX4's own CPU included (everything runs on this machine); baseline: the plant's
   own loop without PX4 (part 1's figure at 4 physics steps per 250 Hz sensor step). The CPU time of each
   process over the window says where the time goes.

   Measured twice: the plant at the normal scheduling policy (baseline), then at SCHED_FIFO ``--rt-priority``
   (PX4 SITL's own threads are SCHED_FIFO 40-99 when started by root), with the plant's own breakdown of its
   step (PX4's answers, physics, sensors, truth log, pacing).

Usage: python scripts/bench_plant.py [--seconds 5] [--px4 [BUILD_DIR]] [--px4-seconds 20] [--rt-priority 99]
"""

from __future__ import annotations

import argparse
import math
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT))

import mujoco  # noqa: E402

from sim_plant.plant3d.model import Plant3dParams, Start3d  # noqa: E402
from sim_plant.plant3d.world import World3d  # noqa: E402


def _hovering_world() -> World3d:
    p = Plant3dParams()
    w = World3d(p, Start3d.hanging(0.0, 3.0, p))
    u = p.iris.hover_command(carried_kg=p.m3 / 2)
    for i in range(2):
        w.set_motor_commands(i, [u] * 4)
        w.set_rotor_speeds(i, np.full(4, p.iris.omega_max_rad_s * math.sqrt(u)))
    return w


def bench_plant(seconds: float) -> tuple[float, float]:
    w = _hovering_world()
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        w.step(100)
        n += 100
    plant = n / (time.perf_counter() - t0)
    base = _hovering_world()
    m, d = base.model, base.data
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for _ in range(100):
            mujoco.mj_step(m, d)
        n += 100
    return plant, n / (time.perf_counter() - t0)


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process and its threads (Linux /proc)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return float("nan")
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def bench_px4(build: Path, seconds: float, busy_poll_us: int = 0, rt_priority: int = 0) -> dict[str, Any]:
    from mavlift.backends.px4_sitl import Px4Sitl, free_instance_block

    k = free_instance_block(2)
    with tempfile.TemporaryDirectory() as tmp:
        tmpd = Path(tmp)
        px = Px4Sitl(build, k, 2, mode="external", work_dir=tmpd / "px4", run_dir=tmpd)
        px.start()
        log = open(tmpd / "plant.log", "wb")  # noqa: SIM115
        plant = subprocess.Popen(
            [sys.executable, "-m", "sim_plant.px4_sim", str(ROOT / "configs" / "px4_payload.toml"), "--instance",
             str(k), "--speed", "0", "--busy-poll-us", str(busy_poll_us), "--rt-priority",
             str(rt_priority), "-v"],
            cwd=ROOT, stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
        )  # fmt: skip
        try:
            px.wait_ready(timeout_s=120, check_link=False)
            pids = {"plant": plant.pid, **{f"px4 {x.index}": x.proc.pid for x in px.instances if x.proc}}
            cpu0 = {k_: _cpu_s(p) for k_, p in pids.items()}
            wall0 = time.monotonic()
            time.sleep(seconds)
            wall = time.monotonic() - wall0
            cpu = {k_: (_cpu_s(p) - cpu0[k_]) / wall for k_, p in pids.items()}
        finally:
            os.killpg(plant.pid, signal.SIGTERM)
            try:
                plant.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(plant.pid, signal.SIGKILL)
            px.stop()
            log.close()
        text = (tmpd / "plant.log").read_text(errors="replace")
    m = re.search(r"lockstep ([0-9.]+) sim-s per wall-s", text)
    out: dict[str, Any] = {"lockstep_sim_per_wall": float(m.group(1)) if m else float("nan")}
    w = re.search(r"lockstep (per step .*)", text)
    out["where"] = w.group(1) if w else "n/a (the plant printed no breakdown)"
    out.update({f"cpu {k_} [cores]": v for k_, v in cpu.items()})
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--px4", nargs="?", const="", default=None, metavar="BUILD_DIR")
    ap.add_argument("--px4-seconds", type=float, default=20.0)
    ap.add_argument(
        "--rt-priority",
        type=int,
        default=99,
        metavar="N",
        help="SCHED_FIFO priority of the plant in the second PX4 row (default 99, PX4's highest)",
    )
    args = ap.parse_args()
    dt = Plant3dParams().timestep_s
    plant, base = bench_plant(args.seconds)
    print(f"cores: {os.cpu_count()}, load average {os.getloadavg()[0]:.2f}")
    print(f"plant alone (World3d.step)   {plant:9.0f} steps/s = {plant * dt:6.2f} sim-s/wall-s")
    print(f"baseline (mj_step only)      {base:9.0f} steps/s = {base * dt:6.2f} sim-s/wall-s")
    print(f"plant / baseline             {plant / base:9.2f}  (the rest is Python: rotor wrenches, drag, slack)")
    if args.px4 is not None:
        from mavlift.backends.px4_sitl import require_px4_build

        build = require_px4_build(args.px4 or None)
        ceiling = plant * dt
        rates = {}
        # PX4 SITL's threads run SCHED_FIFO 40-99 (as root) and preempt a normal-policy plant whenever they wake;
        # the baseline row is the plant at the normal policy, the second the plant at SCHED_FIFO --rt-priority.
        for rt in (0, args.rt_priority):
            tag = "normal policy" if rt == 0 else f"SCHED_FIFO {rt}"
            r = bench_px4(build, args.px4_seconds, rt_priority=rt)
            rates[rt] = r["lockstep_sim_per_wall"]
            print(f"PX4 lockstep, 2 PX4, speed 0, plant at {tag}: {r['lockstep_sim_per_wall']:6.2f} sim-s/wall-s "
                  f"({r['lockstep_sim_per_wall'] / ceiling:.2f} x the plant alone)")  # fmt: skip
            print(f"  the plant's loop, {r['where']}")
            for k, v in r.items():
                if k.startswith("cpu"):
                    print(f"  {k:28s} {v:6.2f}")
        if rates[0] > 0:
            print(f"SCHED_FIFO {args.rt_priority} / normal policy = {rates[args.rt_priority] / rates[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
