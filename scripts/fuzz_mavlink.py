"""Flood a flying emulator and the bridge's receive path with mutated MAVLink frames, and measure what it did.

    python scripts/fuzz_mavlink.py [--frames 100000] [--rate 10000] [--garbage 20000] [--speed 2] [--seed 1]
                                   [--window 5] [--out docs/results/fuzz.md]

A real control loop runs throughout: the bundled emulator free-running at ``--speed`` x real time, both
vehicles armed in OFFBOARD, and the bridge (``Fleet``/``Vehicle``/``MavlinkLink``, this process) answering
every new pair of LOCAL_POSITION_NED (100 Hz of emulator time) with a hover SET_ATTITUDE_TARGET for each.

1. Baseline: the loop's rate for ``--window`` wall seconds, no flood.
2. Flood of broken frames (a separate sender process, paced at ``--rate`` frames/s): ``--frames`` to the
   emulator (both vehicles' API ports, from another socket, for the vehicles' system ids, frames that would
   disarm, switch modes, set parameters or steer if one got through) and ``--frames`` to the bridge (its two
   flying links and a third ``MavlinkLink`` + ``Vehicle`` on its own port, telemetry of the vehicles' own
   system ids carrying marker values). Mutations: ``tests/mavlink_mutations.py`` (bit flips, truncation,
   extension, length byte, message id, CRC, incompatibility flags, noise). A mutated datagram that
   pymavlink's own parser would take (a CRC-16 collision) is not sent, and counted.
   Checks: no crash (the emulator process alive and answering sim-control ping, the bridge loop never
   raised); no state change from a broken frame (the emulator's vehicle state, parameters and counters;
   every frame it accepted is one the bridge sent; the bridge never took a marker message, its probe link
   took nothing); drops by reason on every receiver; the loop rate during the flood over the baseline.
3. After the flood: the rate again for ``--window`` s.
4. Valid frames with garbage payloads (``--garbage`` of them, correct CRCs, known ids, plus NaN/inf
   setpoints): to the probe link and to the emulator. They are valid frames, so they may act; the report
   says what they did (commands acknowledged, setpoints refused by reason, parameters changed, modes).

Everything runs on 127.0.0.1 with ports the OS picks; the report goes to ``--out`` (markdown).
"""

from __future__ import annotations

import argparse
import math
import multiprocessing as mp
import random
import socket
import sys
import time
import traceback
from collections import Counter
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT / "tests"))

import numpy as np  # noqa: E402
from mavlink_mutations import KINDS, KNOWN_IDS, frame_of, mutate, valid_garbage  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from mavlift.backends.emulator_process import EmulatorProcess, open_link_pair, start_emulator  # noqa: E402
from mavlift.link import px4, wire  # noqa: E402
from mavlift.link.clock import MonotonicClock  # noqa: E402
from mavlift.offboard.fleet import Fleet  # noqa: E402
from mavlift.offboard.vehicle import Vehicle  # noqa: E402

SCENARIO = ROOT / "configs" / "paper_group1.toml"
LPN_ID = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED
MARK = 4242.0  # in every frame meant for the bridge: a message carrying it was taken from the flood
HOVER = 0.5  # the emulator's default hover thrust (plant.hover_thrust)
CLIMB_M = 1.5  # the hold loop flies this far above the start (standing still there, PX4 would auto-disarm)
LEVEL = np.array([1.0, 0.0, 0.0, 0.0])
#: Messages the emulator acts on (sim_plant.handlers.HANDLERS).
EMU_IDS = (76, 75, 82, 84, 23, 20, 21, 43, 44, 45, 11, 111, 4)
COMMANDS = (400, 176, 22, 21, 511, 512, 520, 410, 12345)


def control(emu: EmulatorProcess, **req: Any) -> dict[str, Any]:
    return emu.control(req, timeout_s=3.0)


# --- frames --------------------------------------------------------------------------------------------------


def bridge_bases(sysid: int) -> list[bytes]:
    """Telemetry of vehicle ``sysid`` with MARK in it: what a broken frame aimed at the bridge starts as."""
    m = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
    sw = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=px4.SWING_COMPONENT_ID)
    msgs = [
        (m, m.local_position_ned_encode(2**32 - 1, MARK, MARK, MARK, 0.0, 0.0, 0.0)),
        (m, m.heartbeat_encode(2, 12, 0, int(MARK), 3)),  # disarmed, a custom mode nobody uses
        (m, m.attitude_quaternion_encode(2**32 - 1, MARK, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)),
        (m, m.command_ack_encode(int(MARK), 0, 0, 0, 245, 191)),
        (m, m.statustext_encode(2, b"FUZZ MARKER 4242")),
        (m, m.extended_sys_state_encode(0, 4)),
        (m, m.home_position_encode(0, 0, 0, MARK, MARK, MARK, [1.0, 0, 0, 0], 0, 0, 0)),
        (sw, sw.debug_float_array_encode(2**63, b"SWING", px4.SWING_ARRAY_ID, [MARK] * 58)),
    ]
    return [bytes(msg.pack(mav)) for mav, msg in msgs]


def emulator_bases(sysid: int) -> list[bytes]:
    """What a broken frame aimed at the emulator starts as: each would matter if it got through."""
    m = mavlink.MAVLink(None, srcSystem=245, srcComponent=191)
    tilt = [math.cos(0.4), math.sin(0.4), 0.0, 0.0]
    loiter = px4.Px4Mode.AUTO_LOITER
    msgs = [
        m.command_long_encode(sysid, 1, 400, 0, 0.0, float(px4.FORCE_ARM_DISARM_MAGIC), 0, 0, 0, 0, 0),  # kill
        m.command_long_encode(sysid, 1, 176, 0, 1.0, float(loiter.main), float(loiter.sub), 0, 0, 0, 0),
        m.set_attitude_target_encode(0, sysid, 1, 7, tilt, 0.0, 0.0, 0.0, 0.0),  # tilted, no thrust
        m.param_set_encode(sysid, 1, b"COM_OF_LOSS_T", 0.1, 9),
        m.set_mode_encode(sysid, 1, 0),
        m.command_long_encode(sysid, 1, 21, 0, 0, 0, 0, 0, 0, 0, 0),  # land
    ]
    return [bytes(x.pack(m)) for x in msgs]


def garbage_for_emulator(rng: random.Random, sysid: int) -> bytes:
    """A valid frame the emulator acts on, with a random payload or random command parameters."""
    r = rng.random()
    if r < 0.4:
        return valid_garbage(rng, rng.choice(EMU_IDS), sysid=245, compid=190)
    if r < 0.8:
        ext = [math.nan, math.inf, -math.inf, 0.0, 1.0, -1.0, 1e9, 21196.0, 6.0, 129.0]
        p = [rng.choice(ext) if rng.random() < 0.6 else rng.uniform(-1e4, 1e4) for _ in range(7)]
        s = wire.spec("COMMAND_LONG")
        payload = s.pack(rng.choice([sysid, sysid, 0, 77]), rng.choice([1, 0, 25]), rng.choice(COMMANDS),
                         rng.randrange(256), *p)  # fmt: skip
        return wire.frame(s, payload, rng.randrange(256), 245, 190)
    if r < 0.85:
        return valid_garbage(rng, None, sysid=245, compid=190)
    if r < 0.9:  # a real parameter, any value (the emulator must refuse what is out of range)
        name = rng.choice([b"COM_OF_LOSS_T", b"MPC_LAND_SPEED", b"COM_DISARM_PRFLT", b"MIS_TAKEOFF_ALT"])
        value = rng.choice([math.nan, math.inf, -1.0, 1e30, 0.0, rng.uniform(0.0, 5.0)])
        s = wire.spec("PARAM_SET")
        return wire.frame(s, s.pack(sysid, 1, name, value, 9), rng.randrange(256), 245, 190)
    # Setpoints with NaN/inf in them (they must be refused), addressed right.
    bad = [math.nan, math.inf, -math.inf]
    q = [1.0, 0.0, 0.0, 0.0]
    thrust = 0.5
    if rng.random() < 0.5:
        q[rng.randrange(4)] = rng.choice(bad)
    else:
        thrust = rng.choice(bad)
    s = wire.spec("SET_ATTITUDE_TARGET")
    return wire.frame(s, s.pack(0, sysid, 1, 7, q, 0.0, 0.0, 0.0, thrust), rng.randrange(256), 245, 190)


def pymavlink_finds(datagram: bytes) -> bool:
    p = mavlink.MAVLink(None)
    p.robust_parsing = True
    try:
        msgs = p.parse_buffer(datagram) or []
    except Exception:
        return False
    return any(m.get_type() != "BAD_DATA" and not m.get_type().startswith("UNKNOWN_") for m in msgs)


# --- the sender process --------------------------------------------------------------------------------------


def sender(targets: list[tuple[str, int, str, int]], frames: int, rate: float, seed: int, mode: str,
           conn: Any) -> None:  # fmt: skip
    """Send ``frames`` datagrams round-robin to ``targets`` (name, port, kind, sysid), ``rate`` a second.

    mode "broken": one mutated frame per datagram; "garbage": valid frames with garbage payloads.
    Sends back {target name: Counter(kind)} and the number of datagrams skipped as pymavlink-valid.
    """
    rng = random.Random(seed)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 22)
    bases = {(kind, sid): (bridge_bases(sid) if kind == "bridge" else emulator_bases(sid))
             for _, _, kind, sid in targets}  # fmt: skip
    sent: dict[str, Counter[str]] = {name: Counter() for name, _, _, _ in targets}
    skipped = 0
    t0 = time.monotonic()
    for k in range(frames):
        name, port, kind, sid = targets[k % len(targets)]
        if mode == "broken":
            while True:
                if rng.random() < 0.7:
                    base = rng.choice(bases[(kind, sid)])
                else:  # any message of the dialect, random payload, from the same system
                    base = frame_of(rng.choice(KNOWN_IDS), rng.randbytes(rng.randint(1, 80)), seq=rng.randrange(256),
                                    sysid=sid if kind == "bridge" else 245,
                                    compid=1 if kind == "bridge" else 191)  # fmt: skip
                what = rng.choice(KINDS)
                data = mutate(base, what, rng)
                if not pymavlink_finds(data):
                    break
                skipped += 1
        elif kind == "bridge":
            what = "garbage"
            comp = px4.SWING_COMPONENT_ID if rng.random() < 0.15 else 1
            ids = (*(wire.spec(n).msg_id for n in ("LOCAL_POSITION_NED", "ATTITUDE_QUATERNION", "HEARTBEAT",
                                                    "HOME_POSITION", "GPS_GLOBAL_ORIGIN", "DEBUG_FLOAT_ARRAY",
                                                    "STATUSTEXT", "COMMAND_ACK", "EXTENDED_SYS_STATE")),)  # fmt: skip
            data = valid_garbage(rng, rng.choice(ids) if rng.random() < 0.8 else None, sysid=sid, compid=comp)
        else:
            what = "garbage"
            data = garbage_for_emulator(rng, sid)
        sent[name][what] += 1
        try:
            sock.sendto(data, ("127.0.0.1", port))
        except OSError:
            sent[name]["send_error"] += 1
        ahead = (k + 1) / rate - (time.monotonic() - t0)
        if ahead > 0.002:
            time.sleep(ahead)
    conn.send({"sent": {n: dict(c) for n, c in sent.items()}, "skipped": skipped,
               "seconds": time.monotonic() - t0})  # fmt: skip
    sock.close()


# --- the bridge side -----------------------------------------------------------------------------------------


def carries_mark(m: Any) -> bool:
    t = m.get_type()
    vals: list[Any] = []
    if t in ("LOCAL_POSITION_NED", "HOME_POSITION"):
        vals = [m.x, m.y, m.z]
    elif t == "ATTITUDE_QUATERNION":
        vals = [m.q1]
    elif t == "HEARTBEAT":
        vals = [m.custom_mode]
    elif t == "COMMAND_ACK":
        vals = [m.command]
    elif t == "DEBUG_FLOAT_ARRAY":
        vals = list(m.data[:3])
    elif t == "STATUSTEXT":
        return "FUZZ" in str(m.text)
    return any(v == MARK for v in vals)


class WatchedVehicle(Vehicle):
    """A Vehicle that notes every message it takes that came from the flood (it carries the marker)."""

    marked = 0

    def handle(self, msg: Any, now_s: float) -> None:
        if carries_mark(msg):
            self.marked += 1
        super().handle(msg, now_s)


class Loop:
    """The hold loop: a hover setpoint for each vehicle on every new pair of positions."""

    def __init__(self, fleet: Fleet, probe: WatchedVehicle) -> None:
        self.fleet = fleet
        self.probe = probe
        self.steps = 0
        self.sent = 0
        self.last = [-1.0, -1.0]
        self.z0: list[float | None] = [None, None]

    def tick(self) -> None:
        for m in self.probe.link.poll():
            self.probe.handle(m, self.fleet.clock.now())
        lp = [v.cache.local_position for v in self.fleet.vehicles]
        if any(e is None or e.vehicle_s is None or e.vehicle_s <= last for e, last in zip(lp, self.last, strict=True)):
            return
        for i, (v, e) in enumerate(zip(self.fleet.vehicles, lp, strict=True)):
            assert e is not None and e.vehicle_s is not None
            self.last[i] = e.vehicle_s
            z, vz = float(e.value.position_ned_m[2]), float(e.value.velocity_ned_m_s[2])
            if self.z0[i] is None:
                self.z0[i] = z
            z_hold = (self.z0[i] or z) - CLIMB_M  # NED: up is -z
            thrust = min(max(HOVER + 0.08 * (z - z_hold) + 0.15 * vz, 0.2), 0.8)
            v.send_attitude_target(LEVEL, thrust, int(e.vehicle_s * 1e3))
            self.sent += 1
        self.steps += 1

    def run_for(self, seconds: float, until: Any = None) -> float:
        """Run the loop ``seconds`` of wall time (or until ``until()``); returns its rate [steps/s]."""
        s0, t0 = self.steps, time.monotonic()
        while time.monotonic() - t0 < seconds and not (until is not None and until()):
            self.fleet.pump()
            self.tick()
            self.fleet.idle()
        return (self.steps - s0) / max(time.monotonic() - t0, 1e-9)


def vehicle_state(emu: EmulatorProcess) -> list[dict[str, Any]]:
    keys = ("sysid", "armed", "mode", "user_mode", "failsafe", "params")
    return [{k: v[k] for k in keys} for v in control(emu, cmd="state")["vehicles"]]


def rx_of(stats: dict[str, Any], i: int) -> dict[str, Any]:
    return next(lk for lk in stats["links"] if lk["vehicle"] == i and lk["kind"] == "api")


def delta(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    return {k: b[k] - a.get(k, 0) for k in b if isinstance(b[k], int | float) and b[k] != a.get(k, 0)}


def flood(targets: list[tuple[str, int, str, int]], frames: int, rate: float, seed: int, mode: str,
          loop: Loop) -> tuple[dict[str, Any], float]:  # fmt: skip
    """Run the sender process while the loop runs; returns its report and the loop's rate meanwhile."""
    here, there = mp.Pipe()
    proc = mp.get_context("fork").Process(target=sender, args=(targets, frames, rate, seed, mode, there))
    proc.start()
    rate_hz = loop.run_for(1e9, until=here.poll)
    report = here.recv()
    proc.join()
    return report, rate_hz


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=100_000, help="broken frames to each side (default 100000)")
    ap.add_argument("--rate", type=float, default=10_000.0, help="frames a second, both sides together")
    ap.add_argument("--garbage", type=int, default=20_000, help="valid frames with garbage payloads, afterwards")
    ap.add_argument("--speed", type=float, default=2.0, help="emulator speed (x real time)")
    ap.add_argument("--window", type=float, default=5.0, help="wall seconds of the rate windows before/after")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", default=str(ROOT / "docs" / "results" / "fuzz.md"))
    args = ap.parse_args()
    cmd = (
        f"python scripts/fuzz_mavlink.py --frames {args.frames} --rate {args.rate:g} --garbage {args.garbage} "
        f"--speed {args.speed:g} --window {args.window:g} --seed {args.seed}"
    )

    l1, l2 = open_link_pair()
    probe_link, _ = open_link_pair()
    _.close()
    emu = start_emulator(SCENARIO, l1.endpoint.port, lockstep=False, speed=args.speed)
    fleet = Fleet([WatchedVehicle(0, 1, l1), WatchedVehicle(1, 2, l2)], MonotonicClock())
    probe = WatchedVehicle(0, 1, probe_link)
    loop = Loop(fleet, probe)
    crash = ""
    res: dict[str, Any] = {}
    try:
        e0, e1 = emu.api_port(0), emu.api_port(1)
        fleet.wait_until(lambda: all(v.cache.heartbeat and v.cache.local_position for v in fleet.vehicles), 20.0,
                         "telemetry")  # fmt: skip
        for v in fleet.vehicles:
            fleet.command(v, px4.Cmd.SET_MESSAGE_INTERVAL, (LPN_ID, 1e4), label="LPN at 100 Hz")
        fleet.on_tick = loop.tick
        loop.run_for(1.0)  # the setpoint stream before OFFBOARD (px4-facts §2.1)
        off = px4.Px4Mode.OFFBOARD
        for v in fleet.vehicles:
            fleet.command(v, px4.Cmd.COMPONENT_ARM_DISARM, (1.0,), label="arm")
        for v in fleet.vehicles:
            fleet.command(v, px4.Cmd.DO_SET_MODE, (px4.MODE_FLAG_CUSTOM_MODE_ENABLED, off.main, off.sub))
        fleet.on_tick = None
        loop.run_for(1.0)

        # 1. baseline
        res["rate_before"] = loop.run_for(args.window)

        # 2. broken frames
        st0, vs0 = control(emu, cmd="stats"), vehicle_state(emu)
        tx0 = [v.link.stats.tx_packets for v in fleet.vehicles]
        rx0 = [v.link._decoder.stats.as_dict() for v in fleet.vehicles]
        prx0 = probe_link._decoder.stats.as_dict()
        fg0 = [v.foreign for v in fleet.vehicles]
        acks0 = [dict(v.acks) for v in fleet.vehicles]
        sent0 = loop.sent
        targets = [("emulator v1", e0, "emulator", 1), ("bridge v1", l1.endpoint.port, "bridge", 1),
                   ("emulator v2", e1, "emulator", 2), ("bridge v2", l2.endpoint.port, "bridge", 2),
                   ("bridge probe", probe_link.endpoint.port, "bridge", 1)]  # fmt: skip
        # Both sides get --frames: the emulator's two ports share them, and so do the bridge's three links.
        weights = [("emulator v1", 3), ("bridge v1", 2), ("emulator v2", 3), ("bridge v2", 2), ("bridge probe", 2)]
        rr = [t for name, w in weights for t in targets if t[0] == name for _ in range(w)]
        rep, res["rate_flood"] = flood(rr, 2 * args.frames, args.rate, args.seed, "broken", loop)
        res["rate_after"] = loop.run_for(args.window)
        st1, vs1 = control(emu, cmd="stats"), vehicle_state(emu)
        tx1 = [v.link.stats.tx_packets for v in fleet.vehicles]
        res["broken"] = rep
        res["alive_after_broken"] = emu.proc.poll() is None and control(emu, cmd="ping").get("ok") is True
        res["state_same"] = vs0 == vs1
        res["state_diff"] = [{k: (a[k], b[k]) for k in a if a[k] != b[k]} for a, b in zip(vs0, vs1, strict=True)]
        res["emu_rx"] = [delta(rx_of(st0, i)["rx"], rx_of(st1, i)["rx"]) for i in (0, 1)]
        res["emu_accepted_vs_bridge_sent"] = [(res["emu_rx"][i].get("frames_ok", 0), tx1[i] - tx0[i]) for i in (0, 1)]
        res["emu_counters"] = delta(st0["counters"], st1["counters"])
        res["emu_sp_drops"] = [delta(a, b) for a, b in zip(st0["setpoint_drops"], st1["setpoint_drops"], strict=True)]
        res["emu_sp_accepted"] = [b - a for a, b in zip(st0["setpoints_accepted"], st1["setpoints_accepted"],
                                                        strict=True)]  # fmt: skip
        res["bridge_sent"] = loop.sent - sent0
        res["bridge_rx"] = [delta(rx0[i], v.link._decoder.stats.as_dict()) for i, v in enumerate(fleet.vehicles)]
        res["probe_rx"] = delta(prx0, probe_link._decoder.stats.as_dict())
        res["probe_taken"] = probe_link.stats.rx_packets
        res["marked"] = [v.marked for v in fleet.vehicles] + [probe.marked]
        res["foreign"] = [v.foreign - f for v, f in zip(fleet.vehicles, fg0, strict=True)]
        res["acks_same"] = [dict(v.acks) == a for v, a in zip(fleet.vehicles, acks0, strict=True)]
        res["bridge_modes"] = [(v.cache.heartbeat.value.mode_label, v.cache.heartbeat.value.armed)
                               if v.cache.heartbeat else None for v in fleet.vehicles]  # fmt: skip
        res["probe_cache_empty"] = probe.cache.heartbeat is None and probe.cache.local_position is None

        # 4. valid frames with garbage payloads
        if args.garbage > 0:
            st2, vs2 = control(emu, cmd="stats"), vehicle_state(emu)
            prej0 = probe.cache.rejected
            sent2 = loop.sent
            g_targets = [("emulator v1", e0, "emulator", 1), ("emulator v2", e1, "emulator", 2),
                         ("bridge probe", probe_link.endpoint.port, "bridge", 1)]  # fmt: skip
            grep_, _r = flood(g_targets, args.garbage, args.rate, args.seed + 1, "garbage", loop)
            loop.run_for(0.5)
            st3, vs3 = control(emu, cmd="stats"), vehicle_state(emu)
            res["garbage"] = grep_
            res["g_bridge_sent"] = loop.sent - sent2
            res["g_sp_accepted"] = sum(st3["setpoints_accepted"]) - sum(st2["setpoints_accepted"])
            res["g_alive"] = emu.proc.poll() is None and control(emu, cmd="ping").get("ok") is True
            res["g_counters"] = delta(st2["counters"], st3["counters"])
            res["g_sp_drops"] = [delta(a, b) for a, b in zip(st2["setpoint_drops"], st3["setpoint_drops"],
                                                             strict=True)]  # fmt: skip
            res["g_rx"] = [delta(rx_of(st2, i)["rx"], rx_of(st3, i)["rx"]) for i in (0, 1)]
            res["g_state"] = [(a["armed"], a["mode"], b["armed"], b["mode"],
                               sorted(k for k in b["params"] if b["params"][k] != a["params"][k]))
                              for a, b in zip(vs2, vs3, strict=True)]  # fmt: skip
            q = control(emu, cmd="state")
            res["g_plant_finite"] = all(math.isfinite(x) for x in q["q"] + q["q_dot"])
            c = probe.cache
            lp, sw = c.local_position, c.swing
            arrays = [lp.value.position_ned_m, lp.value.velocity_ned_m_s] if lp else []
            arrays += [e.value for e in (c.attitude_q, c.home_ned_m) if e is not None]
            arrays += [np.array(sw.value.theta + sw.value.theta_dot)] if sw else []
            finite = [bool(np.isfinite(a).all()) for a in arrays]
            res["g_probe"] = {"taken": probe_link.stats.rx_packets - res["probe_taken"], "rejected": c.rejected - prej0,
                              "all_finite": all(bool(f) for f in finite),
                              "filled": [n for n in ("heartbeat", "local_position", "attitude_q", "landed_state",
                                                     "swing", "battery_remaining_pct", "home_ned_m", "global_origin")
                                         if getattr(c, n) is not None]}  # fmt: skip
    except Exception:
        crash = traceback.format_exc()
    finally:
        alive = emu.proc.poll() is None
        code = emu.stop()
        for lk in (l1, l2, probe_link):
            lk.close()
    write_report(Path(args.out), cmd, args, res, crash, alive, code)
    print(Path(args.out).read_text())
    ok = not crash and res.get("alive_after_broken") and res.get("state_same") and not any(res.get("marked", [1]))
    return 0 if ok else 1


def write_report(out: Path, cmd: str, args: argparse.Namespace, r: dict[str, Any], crash: str, alive: bool,
                 code: int) -> None:  # fmt: skip
    L: list[str] = []
    w = L.append
    w("# Fuzzing the MAVLink receivers (emulator and bridge) while a control loop flies\n")
    w(f"Produced by `{cmd}` (scripts/fuzz_mavlink.py; its docstring says what each phase does).\n")
    w(f"Emulator free-running at {args.speed:g}x real time, both vehicles armed in OFFBOARD, the bridge answering "
      "every new pair of LOCAL_POSITION_NED (100 Hz emulator time) with a hover setpoint for each.\n")  # fmt: skip
    if crash:
        w("## CRASH in the bridge-side script\n\n```\n" + crash + "```\n")
    b = r.get("broken", {})
    if b:
        w("## 1. Broken frames\n")
        total = sum(sum(c.values()) for c in b["sent"].values())
        w(f"{total} broken datagrams (one mutated frame each) in {b['seconds']:.1f} s; "
          f"{b['skipped']} mutated datagrams that pymavlink's parser takes as valid (CRC-16 collisions) were "
          "replaced, not sent.\n")  # fmt: skip
        w("| receiver | " + " | ".join(KINDS) + " | total |")
        w("|---|" + "---|" * (len(KINDS) + 1))
        for name, c in b["sent"].items():
            w(f"| {name} | " + " | ".join(str(c.get(k, 0)) for k in KINDS) + f" | {sum(c.values())} |")
        w("")
        w("**Crashes**: " + ("none: " if r.get("alive_after_broken") and not crash else "YES: ")
          + f"emulator process alive and answering sim-control ping: {r.get('alive_after_broken')}; "
          f"bridge loop raised: {bool(crash)}.\n")  # fmt: skip
        acc = r["emu_accepted_vs_bridge_sent"]
        w("**State changes caused by broken frames** (all must be none):\n")
        w(
            f"- emulator vehicle state (armed, mode, user mode, failsafe, every parameter) before == after: "
            f"{r['state_same']}" + ("" if r["state_same"] else f" (changed: {r['state_diff']})")
        )
        w(
            f"- frames the emulator accepted on each API link vs frames the bridge sent it: {acc[0][0]} vs {acc[0][1]} "
            f"(vehicle 1), {acc[1][0]} vs {acc[1][1]} (vehicle 2)"
        )
        w(
            f"- setpoints the emulator accepted: {r['emu_sp_accepted']} vs {r['bridge_sent']} the bridge sent "
            "(both vehicles together); setpoint drops during the flood: "
            f"{r['emu_sp_drops']}; counters that moved: {r['emu_counters']}"
        )
        w(
            f"- messages carrying the flood's marker taken by the bridge (vehicle 1, vehicle 2, probe): {r['marked']}; "
            f"probe link messages taken: {r['probe_taken']}, probe cache still empty: {r['probe_cache_empty']}; "
            f"foreign-system messages: {r['foreign']}; ACK tables unchanged: {r['acks_same']}; "
            f"bridge's view after: {r['bridge_modes']}\n"
        )
        w(
            "**Dropped, by reason** (counter deltas over the flood; a broken frame can count under several "
            "reasons, e.g. a truncated frame and the garbage bytes after it):\n"
        )
        w("| receiver | " + " | ".join(("datagrams", "frames_ok", "truncated", "bad_crc", "unknown_msgid",
                                          "bad_incompat", "invalid", "garbage_bytes")) + " |")  # fmt: skip
        w("|---|" + "---|" * 8)
        rows = [("emulator v1 API", r["emu_rx"][0]), ("emulator v2 API", r["emu_rx"][1]),
                ("bridge v1", r["bridge_rx"][0]), ("bridge v2", r["bridge_rx"][1]),
                ("bridge probe", r["probe_rx"])]  # fmt: skip
        for name, d in rows:
            w(f"| {name} | " + " | ".join(str(d.get(k, 0)) for k in ("datagrams", "frames_ok", "truncated", "bad_crc",
                                                                      "unknown_msgid", "bad_incompat", "invalid",
                                                                      "garbage_bytes")) + " |")  # fmt: skip
        w("")
        ratio = r["rate_flood"] / r["rate_before"] if r.get("rate_before") else float("nan")
        w(f"**Loop rate** (control steps a wall second): {r['rate_before']:.1f} before, {r['rate_flood']:.1f} during "
          f"the flood, {r['rate_after']:.1f} after: during/before = **{ratio:.3f}** "
          f"(after/before = {r['rate_after'] / r['rate_before']:.3f}).\n")  # fmt: skip
    g = r.get("garbage")
    if g:
        w("## 2. Valid frames with garbage payloads\n")
        w(f"Correct CRCs, known ids, random payloads (and COMMAND_LONGs with random commands and NaN/inf/huge "
          f"parameters, SET_ATTITUDE_TARGETs with NaN/inf): {g['sent']}. These are valid frames: what they did "
          "is reported, not forbidden.\n")  # fmt: skip
        w(
            f"- emulator alive and answering ping afterwards: {r['g_alive']}; "
            f"plant state finite: {r['g_plant_finite']}; "
            f"plant refused a command (a bad value got past validation): {r['g_counters'].get('plant_rejected', 0)}"
        )
        w(f"- emulator counters that moved (acks by result, refusals, ignored): {r['g_counters']}")
        w(
            f"- setpoints accepted: {r['g_sp_accepted']}, of which the bridge's own {r['g_bridge_sent']}; "
            f"dropped by reason (vehicle 1, vehicle 2): {r['g_sp_drops']}"
        )
        w(f"- API link receive counters (vehicle 1, vehicle 2): {r['g_rx']}")
        w(f"- vehicle state (armed, mode before -> armed, mode after, parameters changed): {r['g_state']}")
        w(
            f"- bridge probe link: {r['g_probe']['taken']} messages taken, {r['g_probe']['rejected']} refused by the "
            f"telemetry cache (non-finite or impossible), every number in the cache finite: "
            f"{r['g_probe']['all_finite']}; entries filled: {r['g_probe']['filled']}\n"
        )
    w(f"Emulator process alive at the end: {alive}; its exit code on SIGTERM: {code}.")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(L) + "\n")


if __name__ == "__main__":
    raise SystemExit(main())
