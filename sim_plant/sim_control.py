"""The sim-control socket: JSON objects over loopback UDP, one reply each (docs/emulator.md "Sim control"):
``ping``, ``state`` (paper state and per-vehicle autopilot state), ``stats`` (every counter), ``fault``
(change the fault layer at run time). A bad request gets ``{"ok": false, "error": ...}`` and changes nothing.
"""

from __future__ import annotations

import contextlib
import json
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from sim_plant.server import Server


def serve(srv: Server) -> None:
    """Answer the requests waiting on the control socket (at most 64 per call)."""
    sock = srv.control_sock
    assert sock is not None
    for _ in range(64):
        try:
            data, addr = sock.recvfrom(65535)
        except (BlockingIOError, InterruptedError, OSError):
            return
        try:
            req = json.loads(data.decode("utf-8"))
            if not isinstance(req, dict):
                raise ValueError("request must be a JSON object")
            reply = answer(srv, req)
        except (ValueError, UnicodeDecodeError) as exc:
            reply = {"ok": False, "error": str(exc)}
        except Exception as exc:  # a bad request never takes the emulator down
            srv.counters["control_errors"] += 1
            reply = {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
        with contextlib.suppress(OSError):
            sock.sendto(json.dumps(reply).encode("utf-8"), addr)


def answer(srv: Server, req: dict[str, Any]) -> dict[str, Any]:
    """Answer one sim-control request: ping, state, stats, fault. Raises ValueError for a bad one."""
    cmd = req.get("cmd")
    if cmd == "ping":
        return {"ok": True, "t_s": srv.t}
    if cmd == "state":
        return {"ok": True, **state(srv)}
    if cmd == "stats":
        return {"ok": True, **stats(srv)}
    if cmd == "fault":
        return {"ok": True, "faults": srv.faults.apply(req)}
    raise ValueError(f"unknown cmd {cmd!r} (ping, state, stats, fault)")


def state(srv: Server) -> dict[str, Any]:
    plant = srv.plant
    st = plant.paper_state()
    vehicles = []
    for i in range(2):
        ap = srv.autopilots[i]
        vehicles.append({
            "sysid": srv.sysids[i], "armed": ap.armed, "mode": ap.nav_mode.label,
            "user_mode": ap.user_mode.label, "failsafe": ap.in_failsafe, "on_support": plant.on_support(i),
            "phi_rad": plant.attitude_rad(i), "thrust_n": plant.thrust_n(i),
            "params": {n: ap.params[n] for n in ap.params.names},
        })  # fmt: skip
    return {"t_s": srv.t, "q": st.q.tolist(), "q_dot": st.q_dot.tolist(), "vehicles": vehicles}


def stats(srv: Server) -> dict[str, Any]:
    wall = srv.pacer.wall_elapsed()
    return {
        "t_s": srv.t,
        "steps": srv.steps,
        "wall_s": wall,
        "speed": srv.t / wall if wall > 0 else 0.0,
        "overruns": srv.pacer.overruns,
        "counters": dict(srv.counters),
        "setpoint_drops": [dict(c) for c in srv.setpoint_drops],
        "handler_errors": dict(srv.handler_errors),
        "setpoints_accepted": [ap.setpoints_accepted for ap in srv.autopilots],
        "links": [
            {"vehicle": lk.vehicle, "kind": lk.kind, "rx": lk.decoder.stats.as_dict(), "tx_frames": lk.tx_frames,
             "tx_datagrams": lk.tx_datagrams, "tx_errors": lk.tx_errors,
             "partner": list(lk.partner) if lk.partner else None}
            for links in srv.links for lk in links
        ],
        "lockstep": {"released": list(srv.lockstep.released), "timeouts": srv.counters.get("lockstep_timeouts", 0),
                     "pipeline": srv.clock.lockstep_pipeline},
        "swing_sent": srv.sensor.sent if srv.sensor else 0,
        "signing": [sg.describe() for sg in srv.signing],
        "faults": srv.faults.describe(),
    }  # fmt: skip
