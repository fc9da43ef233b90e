"""The parameter protocol: PARAM_REQUEST_LIST, PARAM_REQUEST_READ, PARAM_SET, answered with PARAM_VALUE as PX4
(``mavlink_parameters.cpp``), int32 parameters bytewise. The parameters themselves are the autopilot's
(``sim_plant.params.Params``: defaults, ranges, read-only ones)."""

from __future__ import annotations

import struct
from typing import TYPE_CHECKING, Any

from mavlift.link.px4 import ParamType, param_id_str
from sim_plant import wire
from sim_plant.autopilot import SEV_WARNING

if TYPE_CHECKING:
    from sim_plant.links import Link
    from sim_plant.server import Server


def param_value(srv: Server, link: Link, i: int, name: str) -> None:
    """Send PARAM_VALUE of vehicle i's parameter ``name`` on ``link``."""
    params = srv.autopilots[i].params
    d = params.defs[name]
    v = params[name]
    pid = name.encode("ascii")
    if d.ptype is ParamType.INT32:
        # Bytewise, exactly: the int32's bytes in the float field (PX4), packed without a float detour.
        head = struct.pack("<iHH16sB", int(v), len(params), params.index(name), pid, int(d.ptype))
        payload = head.rstrip(b"\x00") or b"\x00"
    else:
        payload = wire.spec("PARAM_VALUE").pack(pid, float(v), int(d.ptype), len(params), params.index(name))
    srv.emit(link, "PARAM_VALUE", payload)


def on_param_request_list(srv: Server, i: int, link: Link, msg: Any, payload: bytes) -> None:
    if not srv.for_me(i, msg.target_system, msg.target_component):
        return
    for name in srv.autopilots[i].params.names:
        param_value(srv, link, i, name)


def on_param_request_read(srv: Server, i: int, link: Link, msg: Any, payload: bytes) -> None:
    if not srv.for_me(i, msg.target_system, msg.target_component):
        return
    params = srv.autopilots[i].params
    if msg.param_index >= 0:
        if msg.param_index < len(params):
            param_value(srv, link, i, params.names[msg.param_index])
        return
    name = param_id_str(msg.param_id)
    if name in params:
        param_value(srv, link, i, name)
    else:
        srv.counters["unknown_param_reads"] += 1


def on_param_set(srv: Server, i: int, link: Link, msg: Any, payload: bytes) -> None:
    if not srv.for_me(i, msg.target_system, msg.target_component):
        return
    params = srv.autopilots[i].params
    name = param_id_str(msg.param_id)
    if name not in params:
        srv.statustext(i, SEV_WARNING, f"unknown param: {name}")
        return
    d = params.defs[name]
    # Decode from the raw bytes (PARAM_SET's float comes first on the wire), so any int32 survives.
    raw = payload[:4].ljust(4, b"\x00")
    value = struct.unpack("<i", raw)[0] if d.ptype is ParamType.INT32 else struct.unpack("<f", raw)[0]
    err = params.set(name, value)
    if err:
        srv.counters["rejected_param_sets"] += 1
        srv.statustext(i, SEV_WARNING, err[:50])
    # PX4 answers every PARAM_SET of a known parameter with PARAM_VALUE (the new value, or the old one).
    param_value(srv, link, i, name)
    if not err and name == "MAV_SYS_ID":
        srv.statustext(i, SEV_WARNING, "MAV_SYS_ID applies after a restart")
