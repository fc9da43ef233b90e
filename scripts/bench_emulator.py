"""Benchmark the emulator: the sustained speed-up over real time with two vehicles streaming PX4's default
telemetry on both links (API and GCS) and a trivial offboard controller answering every telemetry
datagram, in lockstep and free-running, against a baseline measured in the same run (the bare plant
stepping at the same physics rate, no protocol).

    python scripts/bench_emulator.py [--seconds 8] [--physics-rate 500] [--json out.json] [--no-mission]

Two more rows, in the same run: the **UDP lockstep floor**, a bare Python ping-pong between two processes on
loopback with two datagrams each way per 250 Hz step (one per vehicle: the emulator's telemetry, the bridge's
answer) and nothing else, which no lockstep run over UDP can beat; and **the 100 s lockstep mission**, group 1
flown by mavlift's bridge (``Mission``) on this launcher in lockstep at 250 Hz, held 100 s at its targets, its
flight phase's wall time against the floor's for the same 25 000 steps, with each process's CPU per step
(``scripts/bench_bridge.py`` part 4 flies it the same way).

The controller runs in this process: it arms both vehicles, streams hover-thrust SET_ATTITUDE_TARGET
stamped with the newest telemetry time it has seen (the lockstep contract, docs/emulator.md), switches them
to OFFBOARD and keeps answering. It reads only frame headers and timestamps, so the numbers measure the
emulator, not a Python MAVLink decoder. Everything runs on 127.0.0.1 with ports the OS picks.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import select
import socket
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from mavlift import frames  # noqa: E402
from mavlift.backends.emulator_process import start_emulator  # noqa: E402
from mavlift.config import load_scenario  # noqa: E402
from mavlift.link.px4 import ATT_MASK_ATTITUDE_THRUST, Cmd, Px4Mode  # noqa: E402
from mavlift.machine import conditions  # noqa: E402
from sim_plant import wire  # noqa: E402
from sim_plant.clock import ClockSettings  # noqa: E402

SCENARIO = REPO / "configs" / "paper_group1.toml"
# Messages whose first wire field is time_boot_ms (uint32) or time_usec (uint64).
_MS_FIRST = {30, 31, 32, 33, 83, 85}
_US_FIRST = {24, 105, 141, 331}


_LPN = struct.Struct("<I6f")  # LOCAL_POSITION_NED on the wire: time_boot_ms, x, y, z, vx, vy, vz


def scan(data: bytes) -> tuple[int, tuple[float, float] | None]:
    """Newest autopilot (compid 1) timestamp [ms] in a datagram of MAVLink 2 frames (-1 if none), and the
    (down [m], down velocity [m/s]) of its last LOCAL_POSITION_NED (None if none)."""
    newest = -1
    zv = None
    p, n = 0, len(data)
    while p + 12 <= n:
        if data[p] != 0xFD:
            p += 1
            continue
        plen = data[p + 1]
        msgid = data[p + 7] | (data[p + 8] << 8) | (data[p + 9] << 16)
        body = data[p + 10 : p + 10 + plen] + b"\x00" * 8
        if data[p + 6] == 1:
            if msgid == 32:
                v = _LPN.unpack_from(body)
                zv = (v[3], v[6])
            if msgid in _MS_FIRST:
                newest = max(newest, struct.unpack_from("<I", body)[0])
            elif msgid in _US_FIRST:
                newest = max(newest, struct.unpack_from("<Q", body)[0] // 1000)
        p += 12 + plen + (13 if data[p + 2] & 1 else 0)
    return newest, zv


class TrivialController:
    """Answers every telemetry datagram of both vehicles with a level-attitude setpoint stamped with its time:
    hover thrust plus a PD on height toward 2 m above the support, so both stay airborne and armed."""

    def __init__(self, hover: tuple[float, float], q: tuple[tuple[float, ...], tuple[float, ...]]) -> None:
        self.socks = []
        for _ in range(2):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
            s.setblocking(False)
            self.socks.append(s)
        self.ports = [s.getsockname()[1] for s in self.socks]
        self.peer: list[tuple[str, int] | None] = [None, None]
        self.hover = hover
        self.q = q
        self.newest = [-1, -1]
        self.zv: list[tuple[float, float]] = [(0.0, 0.0), (0.0, 0.0)]
        self.seq = 0
        self.answers = 0

    def _send(self, i: int, name: str, payload: bytes) -> None:
        if self.peer[i] is not None:
            fr = wire.frame(wire.spec(name), payload, self.seq, 245, 190)
            self.seq += 1
            self.socks[i].sendto(fr, self.peer[i])

    def setpoint(self, i: int) -> None:
        down, vdown = self.zv[i]
        thrust = min(max(self.hover[i] * (1.0 + 0.08 * (down + 2.0) + 0.1 * vdown), 0.0), 1.0)
        payload = wire.spec("SET_ATTITUDE_TARGET").pack(max(self.newest[i], 0), i + 1, 1, ATT_MASK_ATTITUDE_THRUST,
                                                        self.q[i], 0.0, 0.0, 0.0, thrust)  # fmt: skip
        self._send(i, "SET_ATTITUDE_TARGET", payload)
        self.answers += 1

    def command(self, i: int, cmd: int, *p: float) -> None:
        params = list(p) + [0.0] * (7 - len(p))
        self._send(i, "COMMAND_LONG", wire.spec("COMMAND_LONG").pack(i + 1, 1, cmd, 0, *params))

    def pump(self, timeout: float) -> None:
        r, _, _ = select.select(self.socks, [], [], timeout)
        for s in r:
            i = self.socks.index(s)
            got = False
            while True:
                try:
                    data, addr = s.recvfrom(65535)
                except BlockingIOError:
                    break
                self.peer[i] = addr
                st, zv = scan(data)
                if zv is not None:
                    self.zv[i] = zv
                if st >= 0:
                    self.newest[i] = max(self.newest[i], st)
                    got = True
            if got:
                self.setpoint(i)


def run_emulator_case(mode: str, seconds: float, physics_rate: float, tmp: Path) -> dict[str, float]:
    """Fly both vehicles in OFFBOARD at hover for ``seconds`` of wall time; emulator time / wall time."""
    sc = load_scenario(SCENARIO)
    ctrl = TrivialController((0.5, 0.5), tuple(tuple(frames.plane_angle_to_quaternion(0.0, i, frames.PlaneMapping()))
                                                for i in range(2)))  # type: ignore[arg-type]  # fmt: skip
    del sc
    gcs_sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs_sink.bind(("127.0.0.1", 0))
    # mavlift's one launcher (the bridge's and the tests'), with PX4's default streams on both links.
    extra = (f"[plant]\nphysics_rate_hz = {physics_rate}\n[clock]\nlockstep_timeout_s = 2.0\n"
             "[autopilot.params]\nCOM_DISARM_PRFLT = 30.0\n")  # fmt: skip
    proc = start_emulator(SCENARIO, (ctrl.ports[0], ctrl.ports[1]), lockstep=mode == "lockstep",
                          speed=None if mode == "lockstep" else 1000.0, extra_toml=extra, log_dir=tmp,
                          gcs_remote=gcs_sink.getsockname()[1], control=False, cwd=REPO)  # fmt: skip
    try:
        proc.wait_ready(60.0)
        # Set up: setpoints flowing, both armed, both in OFFBOARD.
        t_end = time.monotonic() + 3.0
        phase = 0
        while time.monotonic() < t_end and phase < 3:
            ctrl.pump(0.01)
            if all(p is not None for p in ctrl.peer):
                for i in range(2):
                    ctrl.setpoint(i)
                if phase == 0:
                    for i in range(2):
                        ctrl.command(i, Cmd.COMPONENT_ARM_DISARM, 1.0)
                    phase = 1
                elif phase == 1:
                    for i in range(2):
                        ctrl.command(i, Cmd.DO_SET_MODE, 1.0, Px4Mode.OFFBOARD.main, 0.0)
                    phase = 2
                else:
                    phase = 3
        # Measure.
        t0_wall = time.monotonic()
        e0 = min(ctrl.newest)
        n0 = ctrl.answers
        while time.monotonic() - t0_wall < seconds:
            ctrl.pump(0.05)
        wall = time.monotonic() - t0_wall
        emu = (min(ctrl.newest) - e0) / 1e3
        return {"speedup": emu / wall, "emulated_s": emu, "wall_s": wall, "answers": ctrl.answers - n0,
                "answers_per_emulated_s": (ctrl.answers - n0) / emu if emu > 0 else math.nan}  # fmt: skip
    finally:
        proc.stop()
        for s in ctrl.socks:
            s.close()
        gcs_sink.close()


def baseline(seconds: float, physics_rate: float) -> dict[str, float]:
    """The bare plant stepping one physics step at a time (what the emulator steps, without any protocol)."""
    from dataclasses import replace

    from sim_plant.plant import Plant, PlantConfig

    sc = load_scenario(SCENARIO)
    plant = Plant(sc, replace(PlantConfig(), physics_rate_hz=physics_rate))
    hover = plant.params.hover_thrust_n
    plant.command_plane(0, 0.0, hover[0] * 1.0)
    plant.command_plane(1, 0.0, hover[1] * 1.0)
    plant.step(10)
    t0 = time.monotonic()
    n = 0
    while time.monotonic() - t0 < seconds:
        for _ in range(1000):
            plant.step(1)
        n += 1000
    wall = time.monotonic() - t0
    return {"speedup": n / physics_rate / wall, "steps_per_s": n / wall}


FLOOR_PEER = r"""
import socket, sys, time
n, ports = int(sys.argv[1]), [int(p) for p in sys.argv[2:4]]
socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in ports]
for s in socks:
    s.bind(("127.0.0.1", 0))
state = bytes(120)  # about a LOCAL_POSITION_NED + ATTITUDE datagram
print("ready", flush=True)
t0 = time.perf_counter()
for _ in range(n):
    for s, p in zip(socks, ports):
        s.sendto(state, ("127.0.0.1", p))
    for s in socks:
        s.recv(2048)  # each vehicle's answer before the next step
print(time.perf_counter() - t0, flush=True)
"""


def udp_floor(steps: int) -> dict[str, float]:
    """The bare lockstep round trip: a peer process sends one datagram per vehicle per step and waits for both
    answers; this process answers each as it comes. Wall time of ``steps`` steps as the peer measures it."""
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
    for sk in socks:
        sk.bind(("127.0.0.1", 0))
    ports = [str(sk.getsockname()[1]) for sk in socks]
    peer = subprocess.Popen([sys.executable, "-c", FLOOR_PEER, str(steps), *ports], stdout=subprocess.PIPE, text=True)
    try:
        assert peer.stdout is not None and peer.stdout.readline().strip() == "ready"
        answer = bytes(60)  # about a SET_ATTITUDE_TARGET datagram
        for _ in range(steps):
            for sk in socks:
                _, addr = sk.recvfrom(2048)
                sk.sendto(answer, addr)
        wall = float(peer.stdout.readline())
    finally:
        peer.wait(30)
        for sk in socks:
            sk.close()
    return {"steps": steps, "wall_s": wall, "per_step_us": wall / steps * 1e6}


def mission_100s(tmp: Path) -> dict[str, Any] | None:
    """Group 1 in lockstep at 250 Hz, held 100 s at its targets: the flight phase (``bench_bridge.fly_mavlift``)."""
    sys.path.insert(0, str(REPO / "scripts"))
    from bench_bridge import config, fly_mavlift

    cfg = config(tmp, "[mission]\nsettle_hold_s = 100.0\ntimeout_s = 300.0\n")
    b = fly_mavlift(tmp, cfg, lockstep=True)
    return b["flight"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=8.0, help="wall seconds measured per case")
    ap.add_argument("--physics-rate", type=float, default=500.0)
    ap.add_argument("--json", type=Path, default=None, help="also write the results here")
    ap.add_argument("--no-mission", action="store_true", help="skip the floor and the 100 s mission rows")
    args = ap.parse_args()
    results: dict[str, object] = {"physics_rate_hz": args.physics_rate, "cpu_count": os.cpu_count()}
    # The emulator's own lockstep busy polling (its default; this controller sleeps in select).
    busy_us = ClockSettings().lockstep_busy_poll_s * 1e6
    before = conditions(busy_us)
    print(f"conditions before: {before.describe()} (the emulator's lockstep busy polling)")
    with tempfile.TemporaryDirectory() as d:
        results["baseline_plant"] = baseline(min(args.seconds, 3.0), args.physics_rate)
        results["lockstep"] = run_emulator_case("lockstep", args.seconds, args.physics_rate, Path(d))
        results["free_running"] = run_emulator_case("free", args.seconds, args.physics_rate, Path(d))
        if not args.no_mission:
            results["mission_100s"] = mission_100s(Path(d))
            results["udp_floor"] = udp_floor(25_000)  # 100 s at 250 Hz
    base = results["baseline_plant"]["speedup"]  # type: ignore[index]
    print(f"physics {args.physics_rate:g} Hz, two vehicles, PX4 default streams on API + GCS links")
    print(f"  bare plant (no protocol):   {base:8.1f} x real time")
    for key in ("lockstep", "free_running"):
        r = results[key]  # type: ignore[assignment]
        print(
            f"  {key:<26s}: {r['speedup']:8.1f} x real time  ({r['speedup'] / base:.3f} of bare plant; "  # type: ignore[index]
            f"{r['answers_per_emulated_s']:.0f} setpoints per emulated s)"
        )  # type: ignore[index]
    floor, flight = results.get("udp_floor"), results.get("mission_100s")
    if isinstance(floor, dict):
        print(f"  UDP lockstep floor:          {floor['wall_s']:8.2f} s wall for 25000 steps "
              f"({floor['per_step_us']:.0f} us per step: two datagrams each way, nothing else)")  # fmt: skip
    if isinstance(flight, dict) and isinstance(floor, dict):
        per_step = flight["wall_s"] / flight["steps"] * 1e6
        print(f"  100 s lockstep mission:      {flight['wall_s'] * 25_000 / flight['steps']:8.2f} s wall per 25000 "
              f"steps ({per_step:.0f} us per step: {per_step / floor['per_step_us']:.1f}x the floor; CPU per step: "
              f"bridge {flight['bridge_cpu_us']:.0f} us, emulator {flight['emulator_cpu_us']:.0f} us)")  # fmt: skip
    elif not args.no_mission:
        print("  100 s lockstep mission:      never flew (see its run folder)")
    after = conditions(busy_us)
    print(f"conditions after: {after.describe()}")
    results["conditions"] = {"before": before.describe(), "after": after.describe()}
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
