"""Offboard bridge speed, against the bundled emulator, with MAVSDK's offboard path as the baseline.

1. **Latency at 100 Hz, real time**: group 1 flown by ``Mission`` with LOCAL_POSITION_NED at 100 Hz from
   both vehicles. Measured per step: the moment the newer of the two positions was taken off the socket ->
   both SET_ATTITUDE_TARGET sent (p50, p99, max).
2. **The same loop through MAVSDK** (the mavsdk 4.x native library), in the same run on a fresh emulator:
   ``Telemetry.subscribe_position_velocity_ned`` at 100 Hz on both vehicles -> the same control step ->
   ``Offboard.set_attitude``. Measured per callback: callback entry -> set_attitude returned.
3. **Against two PX4 SITL instances** (SIH, real time, started by ``mavlift.backends.px4_sitl`` on a free
   instance block; skipped with the reason when no PX4 build is found): ``configs/px4_sitl.toml`` flown by
   ``Mission`` (LOCAL_POSITION_NED at 100 Hz, the latency of part 1), then MAVSDK's loop of part 2 on a fresh
   pair (a PX4 link answers its first partner only). Target: mavlift's p99 <= 1 ms. PX4 SITL's own threads run
   SCHED_FIFO (as root), so both loops are measured twice: at the normal policy, and at SCHED_FIFO
   ``--rt-priority`` (mavlift: ``mission.rt_priority``; MAVSDK: the same for its threads).
4. **Lockstep throughput**: group 1 in lockstep at the default 250 Hz, held for 100 s of flight: control
   steps per wall second and the mission's wall time (target: a 100 s mission in <= 5 s), with the
   emulator's pipelined lockstep (the default) against plain lockstep (``clock.lockstep_pipeline = false``)
   as the baseline of the same run, and against the pipeline with both ends sleeping in select between
   datagrams (``mission.busy_poll_us = 0``, ``clock.lockstep_busy_poll_us = 0``; ``mavlift.link.busy``), and
   each process's CPU time per control step while flying.

The paper's gains need a loop above 100.6 Hz (docs/model.md); parts 1 and 2 fly 100 Hz with
``allow_low_rate`` because the issue's latency target is stated at 100 Hz: it measures the plumbing, not
the control quality.

The machine's conditions (CPU count, load average, busy polling on or off; ``mavlift.machine``) are printed
before and after: the numbers are only comparable within one run. The run folders (about 80 MB of tlogs) are
deleted at the end unless ``--keep``.

Usage: python scripts/bench_bridge.py [--seconds 15] [--px4-only] [--px4-instances LO-HI] [--keep]
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from mavlift.backends import px4_sitl  # noqa: E402
from mavlift.backends.emulator_process import open_link_pair, start_emulator  # noqa: E402
from mavlift.config import load_mission  # noqa: E402
from mavlift.frames import quaternion_to_euler  # noqa: E402
from mavlift.link.clock import MonotonicClock  # noqa: E402
from mavlift.link.transport import MavlinkLink  # noqa: E402
from mavlift.machine import conditions as machine_conditions  # noqa: E402
from mavlift.offboard.fleet import Fleet  # noqa: E402
from mavlift.offboard.mission import Mission  # noqa: E402
from mavlift.offboard.step import ZERO_SWING, VehicleSnapshot, control_step  # noqa: E402
from mavlift.offboard.vehicle import Vehicle  # noqa: E402
from mavlift.rules.settings import MissionSettings  # noqa: E402
from mavlift.runlog.run import RunFolder  # noqa: E402


def pct(xs_ms: list[float]) -> str:
    a = np.array(xs_ms)
    return f"p50 {np.percentile(a, 50):6.3f}  p99 {np.percentile(a, 99):6.3f}  max {a.max():7.3f} ms  (n = {a.size})"


def config(tmp: Path, extra: str) -> Path:
    p = tmp / f"bench-{len(list(tmp.glob('bench-*.toml')))}.toml"  # a file per config: runs read theirs late
    p.write_text((ROOT / "configs/paper_group1.toml").read_text() + "\n" + extra)
    return p


def _cpu_s(pid: int) -> float:
    """User + system CPU time [s] of a process (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class _TimedMission(Mission):
    """Records wall time, steps and both processes' CPU time over the flight phase only."""

    emu_pid = 0
    flight: dict[str, float]

    def fly(self) -> None:
        t0, c0, e0, s0 = time.perf_counter(), time.process_time(), _cpu_s(self.emu_pid), self.steps
        try:
            super().fly()
        finally:
            n = max(self.steps - s0, 1)
            self.flight = {"steps": n, "wall_s": time.perf_counter() - t0,
                           "bridge_cpu_us": (time.process_time() - c0) / n * 1e6,
                           "emulator_cpu_us": (_cpu_s(self.emu_pid) - e0) / n * 1e6}  # fmt: skip


def fly_mavlift(tmp: Path, cfg_path: Path, *, lockstep: bool, speed: float | None = None,
                extra_toml: str = "") -> dict:  # type: ignore[type-arg]  # fmt: skip
    cfg = load_mission(cfg_path)
    run = RunFolder(tmp / f"run-{time.monotonic_ns()}", config_file=cfg_path)
    l1, l2 = open_link_pair(tlog=run.tlog)
    emu = start_emulator(cfg_path, l1.endpoint.port, lockstep=lockstep, speed=speed, log_dir=run.path,
                         extra_toml=extra_toml)  # fmt: skip
    try:
        fleet = Fleet([Vehicle(0, 1, l1), Vehicle(1, 2, l2)], MonotonicClock())
        mission = _TimedMission(cfg, fleet, run, out=open(os.devnull, "w"))  # noqa: SIM115
        mission.emu_pid = emu.proc.pid
        res = mission.run()
        return {"status": res.status.name, **res.summary, "flight": getattr(mission, "flight", None)}
    finally:
        l1.close()
        l2.close()
        emu.stop()


def fly_mavsdk(tmp: Path, cfg_path: Path, seconds: float, px4_build: Path | None = None,
               px4_range: tuple[int, int] = (0, px4_sitl.MAX_INSTANCES),
               rt_priority: int = 0) -> list[float]:  # fmt: skip
    """MAVSDK's loop on a fresh emulator, or with ``px4_build`` on two fresh PX4 SITL instances. ``rt_priority``:
    this thread runs SCHED_FIFO at it from after PX4's start, so MAVSDK's own threads (created by its constructor,
    inheriting the policy) do too, as mission.rt_priority runs mavlift's loop."""
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.offboard import Attitude, Offboard
    from mavsdk.plugins.telemetry import Telemetry

    cfg = load_mission(cfg_path)
    s = cfg.scenario
    law = s.law(cfg.mission.law)
    stop: Any
    if px4_build is None:
        l1, l2 = open_link_pair()
        port = l1.endpoint.port
        l1.close()
        l2.close()
        emu = start_emulator(cfg_path, port, lockstep=False, speed=1.0, log_dir=tmp)
        stop = emu.stop
        urls = [f"udpin://127.0.0.1:{p}" for p in (port, port + 1)]
    else:
        sitl = start_px4(px4_build, tmp, px4_range)
        stop = sitl.stop
        urls = [f"udpout://127.0.0.1:{14580 + i}" for i in sitl.instance_numbers]
    old_policy = (os.sched_getscheduler(0), os.sched_getparam(0))
    if rt_priority:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(rt_priority))  # raises where not permitted
    sdks, systems = [], []
    latencies: list[float] = []
    lock = threading.Lock()
    latest: list[VehicleSnapshot | None] = [None, None]
    offs: list[Offboard] = []
    try:
        for url in urls:
            sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
            sdks.append(sdk)
            if sdk.add_any_connection(url) != 0:
                raise RuntimeError(f"MAVSDK could not open {url}")
            system = sdk.first_autopilot(15.0)
            if system is None:
                raise RuntimeError(f"MAVSDK found no autopilot on {url}")
            systems.append(system)
        tels = [Telemetry(x) for x in systems]
        offs = [Offboard(x) for x in systems]
        acts = [Action(x) for x in systems]
        maps = (cfg.vehicles[0].mapping, cfg.vehicles[1].mapping)
        tmaps = (cfg.vehicles[0].thrust_map, cfg.vehicles[1].thrust_map)

        def on_position(i: int):  # type: ignore[no-untyped-def]
            def cb(pv, _ud) -> None:  # type: ignore[no-untyped-def]
                t0 = time.perf_counter()
                snap = VehicleSnapshot(
                    np.array([pv.position.north_m, pv.position.east_m, pv.position.down_m]),
                    np.array([pv.velocity.north_m_s, pv.velocity.east_m_s, pv.velocity.down_m_s]),
                )
                with lock:
                    latest[i] = snap
                    pair = (latest[0], latest[1])
                if pair[0] is None or pair[1] is None:
                    return
                out = control_step((pair[0], pair[1]), ZERO_SWING, maps, law, s.target, s.controller_params,
                                   s.limits, tmaps)  # fmt: skip
                sp = out.setpoints[i]
                roll, pitch, yaw = quaternion_to_euler(sp.q)
                offs[i].set_attitude(Attitude(math.degrees(roll), math.degrees(pitch), math.degrees(yaw),
                                              sp.thrust_norm))  # fmt: skip
                latencies.append(time.perf_counter() - t0)

            return cb

        for i, tel in enumerate(tels):
            tel.set_rate_position_velocity_ned(100.0)
            tel.subscribe_position_velocity_ned(on_position(i))
        time.sleep(1.0)
        for act, off in zip(acts, offs, strict=True):
            act.arm()
            off.start()
        latencies.clear()  # measure the flight only
        time.sleep(seconds)
        for off, act in zip(offs, acts, strict=True):
            off.stop()
            act.land()
        if px4_build is not None:  # never stop a PX4 in the air: wait for the landing (auto-disarm)
            deadline = time.monotonic() + 40.0
            while any(t.armed() for t in tels) and time.monotonic() < deadline:
                time.sleep(0.2)
    finally:
        for sdk in sdks:
            sdk.destroy()
        os.sched_setscheduler(0, *old_policy)
        stop()
    return latencies


def start_px4(build: Path, tmp: Path, px4_range: tuple[int, int]) -> px4_sitl.Px4Sitl:
    """Two SIH instances on the first free block in ``px4_range``, ready for takeoff."""
    sitl = px4_sitl.start_free(build, tmp / f"px4-{time.monotonic_ns()}", count=2, lo=px4_range[0],
                               hi=px4_range[1])  # fmt: skip
    try:
        sitl.wait_ready(90.0, check_link=False)
    except BaseException:
        sitl.stop()
        raise
    return sitl


def px4_config(tmp: Path, first: int, seconds: float, rt_priority: int = 0) -> Path:
    """configs/px4_sitl.toml for instances ``first`` and ``first + 1``: their sysids, and udpout to their API
    ports (mavlift talks first, so PX4 answers it: instances above 9 all send to 14549 until a peer talks)."""
    text = (ROOT / "configs/px4_sitl.toml").read_text()
    for i in (0, 1):
        text = text.replace(f'url = "udpin://0.0.0.0:{14540 + i}"\nsysid = {i + 1}',
                            f'url = "udpout://127.0.0.1:{14580 + first + i}"\nsysid = {first + i + 1}')  # fmt: skip
    text = text.replace("settle_hold_s = 2.0", f"settle_hold_s = {seconds}")
    text = text.replace("timeout_s = 60.0", f"timeout_s = {seconds + 40.0}")
    text = text.replace("[mission]\n", f"[mission]\nrt_priority = {rt_priority}\n")
    p = tmp / f"px4-{first}-rt{rt_priority}.toml"
    p.write_text(text)
    return p


def fly_mavlift_px4(tmp: Path, build: Path, px4_range: tuple[int, int], seconds: float,
                    rt_priority: int = 0) -> dict:  # type: ignore[type-arg]  # fmt: skip
    """``Mission`` on two fresh PX4 SITL instances, real time; PX4 always stopped afterwards."""
    sitl = start_px4(build, tmp, px4_range)
    try:
        k = sitl.first_instance
        cfg_path = px4_config(tmp, k, seconds, rt_priority)
        cfg = load_mission(cfg_path)
        run = RunFolder(tmp / f"run-px4-{time.monotonic_ns()}", config_file=cfg_path)
        links = [MavlinkLink(v.url, tlog=run.tlog) for v in cfg.vehicles]
        try:
            fleet = Fleet([Vehicle(i, v.sysid, lk) for i, (v, lk) in enumerate(zip(cfg.vehicles, links,
                                                                                   strict=True))],
                          MonotonicClock())  # fmt: skip
            mission = _TimedMission(cfg, fleet, run, out=open(os.devnull, "w"))  # noqa: SIM115
            mission.emu_pid = sitl.instances[0].proc.pid  # type: ignore[union-attr]
            res = mission.run()
            rx = {v.name: {"rx": v.link.stats.rx_packets, "bad": v.link.stats.rx_bad,
                           "unknown": v.link.stats.rx_unknown} for v in fleet.vehicles}  # fmt: skip
            return {"status": res.status.name, **res.summary, "flight": getattr(mission, "flight", None),
                    "rt": res.summary.get("rt_priority"),
                    "instances": sitl.instance_numbers, "rx": rx}  # fmt: skip
        finally:
            for lk in links:
                lk.close()
    finally:
        sitl.stop()


def conditions() -> str:
    """CPUs, load average, busy polling at its default (both ends' 300 us; off on a single CPU)."""
    return machine_conditions(MissionSettings().busy_poll_us).describe()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=15.0, help="real-time flight for the latency parts")
    ap.add_argument("--px4-only", action="store_true", help="only the latency rows (emulator, PX4, MAVSDK)")
    ap.add_argument(
        "--rt-priority",
        type=int,
        default=60,
        metavar="N",
        help="SCHED_FIFO priority of the second pair of PX4 rows (mission.rt_priority; default 60)",
    )
    ap.add_argument("--px4-instances", default=f"0-{px4_sitl.MAX_INSTANCES - 1}", metavar="LO-HI",
                    help="PX4 instance numbers to pick a free pair from (default: any)")  # fmt: skip
    ap.add_argument("--keep", action="store_true", help="keep the run folders (tlogs, control.csv) and say where")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="mavlift-bench-"))
    try:
        return bench(args, tmp)
    finally:
        if args.keep:
            print(f"run folders kept in {tmp}")
        else:
            shutil.rmtree(tmp, ignore_errors=True)


def bench(args: argparse.Namespace, tmp: Path) -> int:
    lo, _, hi = args.px4_instances.partition("-")
    px4_range = (int(lo), int(hi) + 1)
    rt = config(tmp, f"[mission]\nrate_hz = 100.0\nallow_low_rate = true\nsettle_hold_s = {args.seconds}\n")
    print("# bench_bridge: two vehicles on loopback (emulator: group 1; PX4 SITL: configs/px4_sitl.toml)")
    print(f"machine: {conditions()}")
    a = fly_mavlift(tmp, rt, lockstep=False, speed=1.0)
    lat = a["loop_latency_ms"]
    print("\n## latency, telemetry received -> setpoints sent, 100 Hz, real time")
    print(f"{'mavlift on the emulator (both per step)':<44} p50 {lat['p50']:6.3f}  p99 {lat['p99']:6.3f}  "
          f"max {lat['max']:7.3f} ms  (n = {int(lat['n'])}; {a['status']})")  # fmt: skip
    m_p99 = math.nan
    try:
        m = fly_mavsdk(tmp, rt, args.seconds)
        print(f"{'MAVSDK on the emulator, subscribe -> set_attitude':<44} {pct([x * 1e3 for x in m])}")
        m_p99 = float(np.percentile(np.array(m) * 1e3, 99))
        print(f"mavlift p99 / MAVSDK p99 (emulator) = {lat['p99'] / m_p99:.2f} (below 1: mavlift is faster)")
    except Exception as exc:
        print(f"MAVSDK baseline failed: {exc}")
    build = px4_sitl.find_px4_build()
    if build is None:
        print(f"PX4 rows skipped: {px4_sitl.why_no_px4_build()}")
    else:
        # PX4 SITL's threads run SCHED_FIFO 40-99 (as root): each row at the normal policy, then both loops at
        # SCHED_FIFO RT (mission.rt_priority; MAVSDK's threads the same), where the system permits it.
        for rt_prio in (0, args.rt_priority):
            tag = "normal policy" if rt_prio == 0 else f"SCHED_FIFO {rt_prio}"
            pl: dict | None = None  # type: ignore[type-arg]
            try:
                p = fly_mavlift_px4(tmp, build, px4_range, args.seconds, rt_priority=rt_prio)
                pl = p["loop_latency_ms"]
                granted = "" if rt_prio == 0 else f"; granted: {p['rt']['granted']}"
                print(f"{'mavlift on 2 PX4 SITL, ' + tag:<44} p50 {pl['p50']:6.3f}  p99 {pl['p99']:6.3f}  "
                      f"max {pl['max']:7.3f} ms  (n = {int(pl['n'])}; {p['status']}; instances {p['instances']}"
                      f"{granted}; p99 target <= 1 ms: {'met' if pl['p99'] <= 1.0 else 'NOT met'})")  # fmt: skip
                print(f"{'':<44} link: {p['rx']}")
                print(f"mavlift p99 on PX4 / on the emulator = {pl['p99'] / lat['p99']:.2f}")
            except Exception as exc:
                print(f"mavlift on PX4 ({tag}) failed: {type(exc).__name__}: {exc}")
            try:
                pm = fly_mavsdk(tmp, ROOT / "configs/px4_sitl.toml", args.seconds, px4_build=build,
                                px4_range=px4_range, rt_priority=rt_prio)  # fmt: skip
                print(f"{'MAVSDK on 2 PX4 SITL, ' + tag:<44} {pct([x * 1e3 for x in pm])}")
                pm_p99 = float(np.percentile(np.array(pm) * 1e3, 99))
                if pl is not None:
                    print(f"mavlift p99 / MAVSDK p99 (PX4, {tag}) = {pl['p99'] / pm_p99:.2f} (below 1: mavlift "
                          "is faster)")  # fmt: skip
            except Exception as exc:
                print(f"MAVSDK on PX4 ({tag}) failed: {type(exc).__name__}: {exc}")
    print(f"machine after the latency rows: {conditions()}")
    if args.px4_only:
        return 0
    hold = "[mission]\nsettle_hold_s = 100.0\ntimeout_s = 300.0\n"
    ls = config(tmp, hold)
    print("\n## lockstep throughput, 250 Hz, >= 100 s of flight (flight phase: OFFBOARD to settled)")
    walls = {}
    for label, extra, mission_extra in (
        ("plain lockstep (baseline)", "[clock]\nlockstep_pipeline = false\n", ""),
        ("pipelined, both ends asleep", "[clock]\nlockstep_busy_poll_us = 0.0\n", "busy_poll_us = 0.0\n"),
        ("pipelined lockstep (default)", "", ""),
    ):
        cfg_path = config(tmp, hold + mission_extra) if mission_extra else ls
        b = fly_mavlift(tmp, cfg_path, lockstep=True, extra_toml=extra)
        f = b["flight"]
        if f is None:  # e.g. OFFBOARD refused on a loaded machine: say so, measure the others
            print(f"{label:<30} never flew: {b['status']} ({b.get('reason', '')})")
            continue
        sim_s = f["steps"] / 250.0  # control steps at 250 Hz: seconds of flight
        per100 = f["wall_s"] * 100.0 / sim_s
        walls[label] = per100
        print(f"{label:<30} {f['steps']} steps in {f['wall_s']:.1f} s wall: {f['steps'] / f['wall_s']:.0f} steps/s, "
              f"{sim_s / f['wall_s']:.1f}x real time, 100 s of flight in {per100:.1f} s "
              f"(target <= 5 s: {'met' if per100 <= 5.0 else 'NOT met'}); CPU per step: bridge "
              f"{f['bridge_cpu_us']:.0f} us, emulator {f['emulator_cpu_us']:.0f} us; whole mission "
              f"{b['wall_time_s']:.1f} s wall, {b['status']}; loop latency p50 {b['loop_latency_ms']['p50']:.3f} "
              f"p99 {b['loop_latency_ms']['p99']:.3f} ms")  # fmt: skip
    if len(walls) == 3:
        base, asleep, new = walls.values()
        print(f"pipelined / plain wall time = {new / base:.2f} (below 1: the pipeline is faster)")
        print(f"busy polling / both ends asleep = {new / asleep:.2f} (below 1: busy polling is faster)")
    print(f"machine after: {conditions()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
