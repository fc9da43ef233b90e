"""The small link services: TIMESYNC and PING answers, SETUP_SIGNING (``sim_plant.signing``), and clients'
HEARTBEATs (taken, no GCS-loss failsafe: NAV_DLL_ACT is not emulated)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from sim_plant import wire
from sim_plant.autopilot import SEV_INFO, SEV_WARNING

if TYPE_CHECKING:
    from sim_plant.links import Link
    from sim_plant.server import Server


def on_timesync(srv: Server, i: int, link: Link, msg: Any, payload: bytes) -> None:
    if msg.tc1 == 0:  # a request: answer with our time [ns] (PX4 MavlinkTimesync)
        out = wire.spec("TIMESYNC").pack(round(srv.t * 1e9), msg.ts1)
        srv.emit(link, "TIMESYNC", out)


def on_ping(srv: Server, i: int, link: Link, msg: Any, payload: bytes) -> None:
    if msg.target_system == 0 and msg.target_component == 0:
        out = wire.spec("PING").pack(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent())
        srv.emit(link, "PING", out)


def on_setup_signing(srv: Server, i: int, link: Link, msg: Any, payload: bytes) -> None:
    # PX4 applies it only if broadcast or addressed to it (docs "Key Provisioning"); it sends no ACK.
    if not srv.for_me(i, msg.target_system, msg.target_component, allow_broadcast=True):
        return
    text = srv.signing[i].setup_signing(msg, srv.autopilots[i].armed)
    srv.counters["setup_signing"] += 1
    srv.statustext(i, SEV_WARNING if "rejected" in text else SEV_INFO, text)


def on_heartbeat(srv: Server, i: int, link: Link, msg: Any, payload: bytes) -> None:
    """A client's heartbeat: nothing to do."""
