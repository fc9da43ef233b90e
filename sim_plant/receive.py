"""The emulator's inbound path: datagrams from the links' sockets and the control socket, framed and checked by
each link's decoder (``sim_plant.wire``), through the uplink fault layer, to the message handlers
(``sim_plant.handlers``).

Every message is handled inside a guard: a handler that raises loses its message, which is counted by type
(``Server.handler_errors``) and logged once per type and error, and the emulator goes on at its rate.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING, Any

from mavlift.link.busy import wait_readable
from sim_plant import sim_control
from sim_plant.autopilot import SEV_WARNING
from sim_plant.handlers import HANDLERS
from sim_plant.handlers.setpoints import setpoint_for

if TYPE_CHECKING:
    from sim_plant.links import Link
    from sim_plant.server import Server

log = logging.getLogger("sim_plant")
_EPS_T = 1e-9


def poll(srv: Server, timeout: float, busy_s: float = 0.0) -> None:
    """Wait up to ``timeout`` wall seconds for datagrams and handle every one that arrived (looking without
    sleeping for the first ``busy_s``), then send what the answers queued."""
    socks = [lk.sock for links in srv.links for lk in links]
    control = srv.control_sock
    if control is not None:
        socks.append(control)
    try:
        ready = wait_readable(socks, timeout, busy_s)
    except InterruptedError:
        return
    by_sock = srv.link_by_sock
    for sock in ready:
        if sock is control:
            sim_control.serve(srv)
            continue
        link = by_sock[sock]
        for _ in range(256):  # bounded: a flood cannot starve the physics
            try:
                data, addr = sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            datagram(srv, link, data, addr)
    srv.flush_all()


def datagram(srv: Server, link: Link, data: bytes, addr: tuple[str, int]) -> None:
    """One datagram from ``addr`` on ``link``: its partner rule, decoding, the uplink faults, the handlers."""
    if link.partner is None:
        link.partner = (addr[0], addr[1])
        log.info("vehicle %d %s link: partner %s:%d", link.vehicle, link.kind, addr[0], addr[1])
    dstats = link.decoder.stats
    before = dstats.dropped_frames + dstats.garbage_bytes
    msgs = link.decoder.datagram(data)
    if dstats.dropped_frames + dstats.garbage_bytes != before:
        _log_drops(srv, link)
    i = link.vehicle
    if dstats.signature_rejected:
        text = srv.signing[i].report_due()
        if text is not None:
            srv.statustext(i, SEV_WARNING, text)
    faults = srv.faults
    if not faults.up_active[i]:
        for msg, payload in msgs:
            dispatch(srv, i, link, msg, payload)
        return
    t = srv.t
    for msg, payload in msgs:
        dues = faults.deliveries(i, True, t, i)
        if len(dues) == 1 and dues[0] <= t + _EPS_T:
            dispatch(srv, i, link, msg, payload)
            continue
        # Lost, late or doubled. The lockstep gate counts what the client sent: the controller did answer
        # (a lost setpoint still closes its gate; the physics just never sees it), so these faults do not
        # stall a lockstep run; the physics sees the message when it arrives, if ever.
        try:
            sp = setpoint_for(srv, i, msg, payload, credit_gate=True)
        except Exception as exc:  # one message never takes the emulator down
            handler_failed(srv, i, msg, exc)
            continue
        if sp is False:
            continue
        for due in dues:
            srv.uplink.push(due, (i, link, msg, payload))


def _log_drops(srv: Server, link: Link) -> None:
    """Log dropped input at most once a second per link."""
    now = srv.wall_now()
    st = link.decoder.stats
    if now - link.last_drop_log >= 1.0:
        total = st.dropped_frames + st.garbage_bytes
        log.warning("vehicle %d %s link: dropped input (%d frames + %d garbage bytes so far; last: %s)",
                    link.vehicle, link.kind, st.dropped_frames, st.garbage_bytes, st.last_error)  # fmt: skip
        link.last_drop_log = now
        link.logged_drops = total


def deliver_uplink(srv: Server) -> None:
    """Hand over the held messages whose time has come (their lockstep gates were credited on arrival)."""
    for item in srv.uplink.pop_due(srv.t):
        dispatch(srv, *item, late=True)


def dispatch(srv: Server, i: int, link: Link, msg: Any, payload: bytes, late: bool = False) -> None:
    """Handle one received message, inside the guard."""
    handler = HANDLERS.get(msg.get_type())
    if handler is None:
        srv.counters["ignored_messages"] += 1
        return
    srv.late = late
    try:
        handler(srv, i, link, msg, payload)
    except Exception as exc:  # one message never takes the emulator down
        handler_failed(srv, i, msg, exc)
    finally:
        srv.late = False


def handler_failed(srv: Server, i: int, msg: Any, exc: Exception) -> None:
    """A handler raised on a message: drop the message, count it by type, log once per type and error."""
    name = msg.get_type()
    srv.counters["handler_errors"] += 1
    srv.handler_errors[name] += 1
    srv.warn_once(f"handler:{name}:{type(exc).__name__}",
                  f"vehicle {i}: dropped {name}: its handler failed ({type(exc).__name__}: {exc}); "
                  "further ones are counted")  # fmt: skip
