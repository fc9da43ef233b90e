"""Offboard setpoints (``mavlink_receiver.cpp handle_message_set_attitude_target`` and
``handle_message_set_position_target_local_ned``): validated here, dropped and counted by reason if bad, handed
to the autopilot if good; in lockstep a valid setpoint answers its vehicle's gates (docs/emulator.md
"Offboard").
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from mavlift import frames
from mavlift.link.px4 import (
    ATT_IGNORE_ATTITUDE,
    ATT_IGNORE_PITCH_RATE,
    ATT_IGNORE_ROLL_RATE,
    ATT_IGNORE_THROTTLE,
    ATT_THRUST_BODY_SET,
    AUTOPILOT_COMPONENT_ID,
    POS_FORCE_SET,
    POS_IGNORE_AX,
    POS_IGNORE_AY,
    POS_IGNORE_AZ,
    POS_IGNORE_VX,
    POS_IGNORE_VY,
    POS_IGNORE_VZ,
    POS_IGNORE_X,
    POS_IGNORE_Y,
    POS_IGNORE_Z,
)
from sim_plant import wire
from sim_plant.autopilot import SEV_WARNING
from sim_plant.plant import QUATERNION_NORM_TOL
from sim_plant.setpoints import AttitudeCommand, AttitudeSetpoint, PositionSetpoint, Setpoint, VelocitySetpoint

if TYPE_CHECKING:
    from sim_plant.links import Link
    from sim_plant.server import Server

mav = wire.DIALECT
_EPS_T = 1e-9


def drop(srv: Server, i: int, reason: str) -> bool:
    """Count a dropped setpoint by reason; the first of each reason is logged and reported in a STATUSTEXT."""
    srv.setpoint_drops[i][reason] += 1
    first = srv.warn_once(f"sp{i}:{reason}", f"vehicle {i}: dropped setpoint ({reason}); further ones are counted")
    if first and reason != "not for this vehicle":
        srv.statustext(i, SEV_WARNING, f"setpoint rejected: {reason}"[:50])
    return False


def setpoint_for(srv: Server, i: int, msg: Any, payload: bytes, credit_gate: bool) -> Setpoint | bool | None:
    """Validate a setpoint message; None if the message is not a setpoint, False if dropped."""
    name = msg.get_type()
    if name == "SET_ATTITUDE_TARGET":
        sp: Setpoint | bool = attitude_setpoint(srv, i, msg)
        stamp = msg.time_boot_ms
    elif name == "SET_POSITION_TARGET_LOCAL_NED":
        sp = position_setpoint(srv, i, msg)
        stamp = msg.time_boot_ms
    else:
        return None
    if sp is not False and credit_gate:
        srv.lockstep.credit(i, stamp)
    return sp


def _target_ok(srv: Server, i: int, msg: Any) -> bool:
    # PX4 (mavlink_receiver.cpp): target system and component must match or be 0.
    return msg.target_system in (0, srv.sysids[i]) and msg.target_component in (0, AUTOPILOT_COMPONENT_ID)


def attitude_setpoint(srv: Server, i: int, msg: Any) -> AttitudeSetpoint | bool:
    """SET_ATTITUDE_TARGET (``wire.AttitudeTargetMessage``, whatever its framing) as a setpoint, or False."""
    if not _target_ok(srv, i, msg):
        return drop(srv, i, "not for this vehicle")
    mask = msg.type_mask
    w, x, y, z = msg.q
    thrust = msg.thrust
    tb0, tb1, tb2 = msg.thrust_body
    if mask & ATT_IGNORE_ATTITUDE:
        rates = not (mask & ATT_IGNORE_ROLL_RATE) and not (mask & ATT_IGNORE_PITCH_RATE)
        return drop(srv, i, "body-rate setpoints unsupported" if rates else "no attitude")
    if mask & ATT_THRUST_BODY_SET:
        if not all(math.isfinite(v) for v in (tb0, tb1, tb2)):
            return drop(srv, i, "non-finite thrust_body")
        thrust = -tb2  # multicopter: collective thrust along body -z (PX4 copies thrust_body)
    elif mask & ATT_IGNORE_THROTTLE:
        return drop(srv, i, "no thrust (PX4 PR #27627)")
    q = (w, x, y, z)
    if not all(math.isfinite(v) for v in q) or not math.isfinite(thrust):
        return drop(srv, i, "non-finite attitude or thrust")
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if abs(norm - 1.0) > QUATERNION_NORM_TOL:
        return drop(srv, i, "quaternion not unit norm")
    if not 0.0 <= thrust <= 1.0:
        return drop(srv, i, "thrust outside 0..1")
    return AttitudeSetpoint(q=q, thrust=float(thrust))


def _masked(
    mask: int, ignore_bits: tuple[int, int, int], given: tuple[float, float, float], current: tuple[float, float, float]
) -> list[float]:
    """The three components of a SET_POSITION_TARGET_LOCAL_NED field: each one its ``type_mask`` ignores keeps
    the vehicle's current value (PX4 fills an ignored axis from its estimate)."""
    return [current[k] if mask & ignore_bits[k] else given[k] for k in range(3)]


def position_setpoint(srv: Server, i: int, msg: Any) -> PositionSetpoint | VelocitySetpoint | bool:
    """SET_POSITION_TARGET_LOCAL_NED as a position or velocity setpoint in the paper plane, or False."""
    if not _target_ok(srv, i, msg):
        return drop(srv, i, "not for this vehicle")
    mask = msg.type_mask
    frame = msg.coordinate_frame
    if frame not in (mav.MAV_FRAME_LOCAL_NED, mav.MAV_FRAME_BODY_NED):
        return drop(srv, i, "coordinate frame unsupported")
    use_pos = frame == mav.MAV_FRAME_LOCAL_NED and (mask & (POS_IGNORE_X | POS_IGNORE_Y | POS_IGNORE_Z)) != 7
    vel_bits = POS_IGNORE_VX | POS_IGNORE_VY | POS_IGNORE_VZ
    acc_bits = POS_IGNORE_AX | POS_IGNORE_AY | POS_IGNORE_AZ
    use_vel = (mask & vel_bits) != vel_bits
    use_acc = (mask & acc_bits) != acc_bits
    if use_acc and mask & POS_FORCE_SET:
        return drop(srv, i, "force setpoints unsupported")
    m = srv.plant.mappings[i]
    (cn, ce, cd), (cvn, cve, cvd), _, _ = srv.sample(i).pos()
    if use_pos:
        ned = _masked(mask, (POS_IGNORE_X, POS_IGNORE_Y, POS_IGNORE_Z), (msg.x, msg.y, msg.z), (cn, ce, cd))
        if not all(math.isfinite(v) and abs(v) < 1e4 for v in ned):
            return drop(srv, i, "position non-finite or out of range")
        # A setpoint is in the estimate's frame: take off the estimate's height error for the plant's.
        true_ned = (ned[0], ned[1], ned[2] - srv.cfg.fidelity.ekf_z_offset_m[i])
        y, z, _ = frames.ned_to_paper(np.array(true_ned), m)
        return PositionSetpoint(y_m=y, z_m=z)
    if use_vel:
        v = _masked(mask, (POS_IGNORE_VX, POS_IGNORE_VY, POS_IGNORE_VZ), (msg.vx, msg.vy, msg.vz), (cvn, cve, cvd))
        if not all(math.isfinite(c) and abs(c) < 100.0 for c in v):
            return drop(srv, i, "velocity non-finite or out of range")
        if frame == mav.MAV_FRAME_BODY_NED:  # rotated by the heading only (PX4)
            yaw = m.yaw_rad
            v = [math.cos(yaw) * v[0] - math.sin(yaw) * v[1], math.sin(yaw) * v[0] + math.cos(yaw) * v[1], v[2]]
        yd, zd, _ = frames.ned_velocity_to_paper(np.array(v), m)
        return VelocitySetpoint(y_dot_m_s=yd, z_dot_m_s=zd)
    if use_acc:
        return drop(srv, i, "acceleration setpoints unsupported")
    return drop(srv, i, "SET_POSITION_TARGET_LOCAL_NED invalid")


def on_setpoint(srv: Server, i: int, link: Link, msg: Any, payload: bytes) -> None:
    sp = setpoint_for(srv, i, msg, payload, credit_gate=False)
    if sp is None or sp is False:
        return
    assert not isinstance(sp, bool)
    if not srv.late:  # a late one (uplink faults, pipeline) had its gate credited on arrival
        due = srv.lockstep.credit(i, msg.time_boot_ms)
        if due > srv.t + _EPS_T:
            # Pipelined lockstep: the answer to the state of instant t acts one stream period after t.
            srv.uplink.push(due, (i, link, msg, payload))
            return
    ap = srv.autopilots[i]
    if ap.accept_setpoint(sp, srv.t):
        assert isinstance(sp, AttitudeSetpoint)
        srv.apply(i, AttitudeCommand(sp.q, sp.thrust))
    srv.counters["setpoints"] += 1
