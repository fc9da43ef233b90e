"""COMMAND_LONG, COMMAND_INT and SET_MODE: addressing as PX4's ``evaluate_target_ok``, the COMMAND_ACKs PX4
sends (one per command; two for a mode change, measured on PX4 SITL: docs/conformance.md), the commands of
docs/emulator.md's table (arm/disarm, modes, takeoff, land, message requests and intervals); anything else is
UNSUPPORTED.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from mavlift.link.px4 import (
    AUTOPILOT_COMPONENT_ID,
    BROADCAST_OK_COMMANDS,
    Cmd,
    Result,
    UnsupportedModeError,
    decode_custom_mode,
    mode_from_set_mode,
)
from sim_plant import wire
from sim_plant.autopilot import SEV_CRITICAL
from sim_plant.links import Stream
from sim_plant.telemetry import BUILDERS, GATE_STREAMS, REQUESTABLE

if TYPE_CHECKING:
    from sim_plant.links import Link
    from sim_plant.server import Server

log = logging.getLogger("sim_plant")
mav = wire.DIALECT
_I32_MAX = 2**31 - 1


@dataclass(frozen=True)
class _Cmd:
    """Addressing of a command made from another message (SET_MODE), shaped like a pymavlink message."""

    target_system: int
    target_component: int
    src_system: int
    src_component: int

    def get_srcSystem(self) -> int:
        return self.src_system

    def get_srcComponent(self) -> int:
        return self.src_component


def reject(srv: Server, i: int, kind: str, why: str) -> None:
    srv.counters[f"rejected_{kind}"] += 1
    srv.warn_once(f"{kind}:{why}", f"vehicle {i}: dropped {kind}: {why}")


def ack(srv: Server, link: Link, command: int, result: Result, msg: Any) -> None:
    payload = wire.spec("COMMAND_ACK").pack(command, int(result), 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
    srv.emit(link, "COMMAND_ACK", payload)
    srv.counters[f"ack_{result.name.lower()}"] += 1


def on_command(srv: Server, i: int, link: Link, msg: Any, params: tuple[float, ...], command: int) -> None:
    tc = msg.target_component
    allow_bcast = command in BROADCAST_OK_COMMANDS
    sn = srv.sensor
    if (sn is not None and i == sn.cfg.vehicle and msg.target_system == srv.sysids[i]
            and tc == sn.cfg.component_id):  # fmt: skip
        # The sensor component answers, as any MAVLink component must, and supports no command.
        payload = wire.spec("COMMAND_ACK").pack(command, int(Result.UNSUPPORTED), 0, 0, msg.get_srcSystem(),
                                                msg.get_srcComponent())  # fmt: skip
        srv.emit(link, "COMMAND_ACK", payload, compid=sn.cfg.component_id)
        return
    if not srv.for_me(i, msg.target_system, tc, allow_bcast):
        # PX4 evaluate_target_ok: ignore silently (no ack), only a log line.
        srv.counters["ignored_commands"] += 1
        log.debug("vehicle %d: ignore command %d for %d/%d", i, command, msg.target_system, tc)
        return
    results = command_results(srv, i, link, command, params)
    answer(srv, i, link, command, results, msg)


def answer(srv: Server, i: int, link: Link, command: int, results: tuple[Result, ...], msg: Any) -> None:
    """Send a command's ACKs and what the autopilot said, in PX4's order: a refusal's STATUSTEXT that PX4's
    commander logs before it answers ("Disarming denied: not landed") goes first, the others after the ACKs."""
    ap = srv.autopilots[i]
    if ap.text_before_ack:
        ap.text_before_ack = False
        srv.report(i)
    for res in results:
        ack(srv, link, command, res, msg)
    srv.report(i)  # the STATUSTEXT reasons (and, with fidelity.heartbeat_on_change, a HEARTBEAT) after the ACKs


def command_results(srv: Server, i: int, link: Link, command: int, p: tuple[float, ...]) -> tuple[Result, ...]:
    """Carry out one command addressed to vehicle i; the results of its COMMAND_ACKs, in order.

    PX4 answers DO_SET_MODE twice (measured on PX4 SITL for every mode, armed and disarmed): ACCEPTED when it
    takes the request, then the outcome: ACCEPTED again, or TEMPORARILY_REJECTED when the mode cannot run now
    (armed, Offboard without a setpoint stream, with "Switching to Offboard is currently not available")."""
    res = command_result(srv, i, link, command, p)
    if command == Cmd.DO_SET_MODE and srv.autopilots[i].mode_request_taken:
        return (Result.ACCEPTED, res)
    return (res,)


def command_result(srv: Server, i: int, link: Link, command: int, p: tuple[float, ...]) -> Result:
    """Carry out one command addressed to vehicle i; its COMMAND_ACK result."""
    ap = srv.autopilots[i]
    t = srv.t
    if command == Cmd.COMPONENT_ARM_DISARM:
        res = ap.command_arm_disarm(p[0], p[1], t, srv.view(i))
        srv.update_vehicle(i, report=False)
        return res
    if command == Cmd.DO_SET_MODE:
        ap.mode_request_taken = False
        try:
            mode = mode_from_set_mode(p[0], p[1], p[2])
        except UnsupportedModeError:
            ap.events.append((SEV_CRITICAL, "Unsupported auto mode"))
            return Result.TEMPORARILY_REJECTED  # Commander: main_ret DENIED -> TEMPORARILY_REJECTED
        except ValueError as exc:
            reject(srv, i, "command", str(exc))
            return Result.DENIED
        res = ap.set_mode(mode, t)
        srv.update_vehicle(i, report=False)
        return res
    if command == Cmd.NAV_TAKEOFF:
        alt = p[6]
        rel: float | None = None
        if math.isfinite(alt):
            rel = alt - srv.home(i)[1][2]  # param7 is an altitude AMSL
            if not 0.1 <= rel <= 1000.0:
                reject(srv, i, "command", f"takeoff altitude {alt:g} m AMSL out of range")
                return Result.DENIED
        elif not math.isnan(alt):
            reject(srv, i, "command", "takeoff altitude is infinite")
            return Result.DENIED
        res = ap.takeoff(rel, t)
        srv.update_vehicle(i, report=False)
        return res
    if command == Cmd.NAV_LAND:
        res = ap.land(t)
        srv.update_vehicle(i, report=False)
        return res
    if command == Cmd.REQUEST_MESSAGE:
        if not (math.isfinite(p[0]) and p[0] == int(p[0])):
            reject(srv, i, "command", f"REQUEST_MESSAGE id {p[0]!r} is not an integer")
            return Result.DENIED
        return request_message(srv, i, link, int(p[0]))
    if command == Cmd.REQUEST_AUTOPILOT_CAPABILITIES:
        return request_message(srv, i, link, wire.spec("AUTOPILOT_VERSION").msg_id)
    if command == Cmd.GET_HOME_POSITION:
        return request_message(srv, i, link, wire.spec("HOME_POSITION").msg_id)
    if command == Cmd.SET_MESSAGE_INTERVAL:
        return set_interval(srv, i, link, p[0], p[1])
    if command == Cmd.GET_MESSAGE_INTERVAL:
        if not math.isfinite(p[0]):
            return Result.DENIED
        name = REQUESTABLE.get(int(p[0]))
        st = link.streams.get(name) if name else None
        interval = -1 if st is None or st.interval == 0 else round(st.interval * 1e6)
        srv.emit(link, "MESSAGE_INTERVAL", wire.spec("MESSAGE_INTERVAL").pack(int(p[0]) & 0xFFFF, interval))
        return Result.ACCEPTED
    srv.counters["unsupported_commands"] += 1
    return Result.UNSUPPORTED


def request_message(srv: Server, i: int, link: Link, msg_id: int) -> Result:
    name = REQUESTABLE.get(msg_id)
    if name is None:
        return Result.DENIED  # PX4: DENIED when no stream can send it
    s = srv.sample(i)
    content = s.ms if name in GATE_STREAMS else -1
    srv.emit(link, name, BUILDERS[name](srv, i, s), content_ms=content)
    return Result.ACCEPTED


def set_interval(srv: Server, i: int, link: Link, msg_id_f: float, interval_f: float) -> Result:
    if not (math.isfinite(msg_id_f) and math.isfinite(interval_f)) or msg_id_f != int(msg_id_f):
        reject(srv, i, "command", "SET_MESSAGE_INTERVAL needs a finite message id and interval")
        return Result.DENIED
    name = REQUESTABLE.get(int(msg_id_f))
    # PX4: FAILED when the stream is unknown, and for HEARTBEAT (a fixed 1 Hz stream; measured on PX4 SITL,
    # docs/conformance.md).
    if name is None or name in ("AUTOPILOT_VERSION", "HEARTBEAT"):
        return Result.FAILED
    st = link.streams.get(name)
    if st is None:
        st = link.streams[name] = Stream(name, 0.0)
    if interval_f == 0:
        st.set_interval(st.default_interval, srv.t)
    elif interval_f < 0:
        if interval_f != -1:
            return Result.DENIED
        st.set_interval(0.0, srv.t)
    else:
        # PX4 caps a stream at the link's loop rate; 1 ms is the emulator's floor.
        st.set_interval(max(interval_f * 1e-6, 1e-3), srv.t)
    link.refresh_due()
    return Result.ACCEPTED


def on_command_long(srv: Server, i: int, link: Link, msg: Any, payload: bytes) -> None:
    p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
    on_command(srv, i, link, msg, p, msg.command)


def on_command_int(srv: Server, i: int, link: Link, msg: Any, payload: bytes) -> None:
    # x/y as PX4 converts them: degE7 for global frames, INT32_MAX = "not set" (NaN).
    glob = msg.frame in (mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_INT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                         mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mav.MAV_FRAME_GLOBAL_TERRAIN_ALT,
                         mav.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT)  # fmt: skip
    x = math.nan if msg.x == _I32_MAX else (msg.x / 1e7 if glob else float(msg.x))
    y = math.nan if msg.y == _I32_MAX else (msg.y / 1e7 if glob else float(msg.y))
    p = (msg.param1, msg.param2, msg.param3, msg.param4, x, y, msg.z)
    on_command(srv, i, link, msg, p, msg.command)


def on_set_mode(srv: Server, i: int, link: Link, msg: Any, payload: bytes) -> None:
    # SET_MODE (#11) becomes DO_SET_MODE(base_mode, main, sub) (mavlink_receiver.cpp); Commander acks it.
    if msg.target_system != srv.sysids[i]:
        return
    main, sub = decode_custom_mode(msg.custom_mode)
    fake = _Cmd(msg.target_system, AUTOPILOT_COMPONENT_ID, msg.get_srcSystem(), msg.get_srcComponent())
    results = command_results(srv, i, link, Cmd.DO_SET_MODE, (float(msg.base_mode), float(main), float(sub))
                              + (math.nan,) * 4)  # fmt: skip
    answer(srv, i, link, Cmd.DO_SET_MODE, results, fake)
