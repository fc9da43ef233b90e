"""The mission protocol, as far as the emulator speaks it: no missions, fences or rally points. A list
request gets MISSION_COUNT 0 (so QGroundControl finishes connecting), an empty upload or a clear is ACCEPTED,
an upload is UNSUPPORTED, an item request is an INVALID_SEQUENCE."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from sim_plant import wire
from sim_plant.autopilot import SEV_WARNING

if TYPE_CHECKING:
    from sim_plant.links import Link
    from sim_plant.server import Server

mav = wire.DIALECT


def on_mission_request_list(srv: Server, i: int, link: Link, msg: Any, payload: bytes) -> None:
    if not srv.for_me(i, msg.target_system, msg.target_component):
        return
    out = wire.spec("MISSION_COUNT").pack(msg.get_srcSystem(), msg.get_srcComponent(), 0, msg.mission_type, 0)
    srv.emit(link, "MISSION_COUNT", out)


def on_mission_count(srv: Server, i: int, link: Link, msg: Any, payload: bytes) -> None:
    if not srv.for_me(i, msg.target_system, msg.target_component):
        return
    result = mav.MAV_MISSION_ACCEPTED if msg.count == 0 else mav.MAV_MISSION_UNSUPPORTED
    if msg.count:
        srv.statustext(i, SEV_WARNING, "missions are not supported by the emulator")
    _mission_ack(srv, link, msg, result)


def on_mission_clear_all(srv: Server, i: int, link: Link, msg: Any, payload: bytes) -> None:
    if srv.for_me(i, msg.target_system, msg.target_component):
        _mission_ack(srv, link, msg, mav.MAV_MISSION_ACCEPTED)


def on_mission_request(srv: Server, i: int, link: Link, msg: Any, payload: bytes) -> None:
    if srv.for_me(i, msg.target_system, msg.target_component):
        _mission_ack(srv, link, msg, mav.MAV_MISSION_INVALID_SEQUENCE)


def _mission_ack(srv: Server, link: Link, msg: Any, result: int) -> None:
    out = wire.spec("MISSION_ACK").pack(msg.get_srcSystem(), msg.get_srcComponent(), result,
                                        getattr(msg, "mission_type", 0), 0)  # fmt: skip
    srv.emit(link, "MISSION_ACK", out)
