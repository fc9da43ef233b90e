"""One control step, as pure functions: a snapshot of both vehicles -> the paper's state -> the law ->
Remark 1 with limits -> per-vehicle attitude quaternion and normalised thrust.

Nothing here talks to the network or keeps time; the mission runner (``mission.py``) feeds it snapshots and
sends what it returns, so the same step is tested offline and flown.

Speed: the step runs at every telemetry snapshot (250 Hz, and as fast as the emulator in lockstep). It is
one compiled kernel, ``step_kernel``, over what ``plan_step`` packs once per mission (mappings, gains,
limits, thrust maps); the kernel calls the very kernels the rest of mavlift uses (``law_kernel``,
``remark1_kernel``, ``frames.plane_thrust_ned``/``thrust_axis_quaternion``, ``lateral_tilt_kernel``,
``frames.thrust_to_normalised``), so no formula has a second copy. ``control_step`` is plan + run in one
call, for tests and one-off use. A plain-Python law (no kernel, docs/laws.md) runs between the kernel's two
halves, ``plane_state_kernel`` and ``setpoint_kernel``, through its own ``update``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from mavlift._jit import njit
from mavlift.control.kernels import law_kernel, remark1_kernel
from mavlift.control.laws import NO_KERNEL, Law, Target, compiled_spec
from mavlift.control.remarks import ActuatorLimits, ForceCommand, ThrustAttitude
from mavlift.frames import (
    PlaneMapping,
    Quaternion,
    ThrustMap,
    ned_to_paper_kernel,
    plane_thrust_ned,
    thrust_axis_quaternion,
    thrust_to_normalised,
)
from mavlift.model.params import FloatArray, PlantParams, State
from mavlift.sim.pylaw import law_command


@dataclass(frozen=True)
class VehicleSnapshot:
    """One vehicle's estimate in its own local NED frame: position [m], velocity [m/s]."""

    position_ned_m: FloatArray
    velocity_ned_m_s: FloatArray


@dataclass(frozen=True)
class SwingSnapshot:
    """th1, th2, th3 [rad] and rates [rad/s] in the paper's convention (docs/interfaces.md)."""

    theta: tuple[float, float, float]
    theta_dot: tuple[float, float, float]


ZERO_SWING = SwingSnapshot((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


@dataclass(frozen=True)
class Setpoint:
    """What one vehicle is sent: attitude q [w, x, y, z] (NED -> FRD) and normalised thrust 0..1."""

    q: Quaternion
    thrust_norm: float
    phi_rad: float
    thrust_n: float


@dataclass(frozen=True)
class LateralHold:
    """Keeps each vehicle on the paper's plane: the model has no out-of-plane axis, a real vehicle does.

    A PD on the lateral position gives a lateral acceleration a = -(k_p y_lat + k_d y_lat_dot) [m/s^2],
    flown as a tilt out of the plane atan(a / g) (limited to ``tilt_max_rad``); the thrust is raised so
    the in-plane force stays what Remark 1 asked for. The yaw is held by the mapping's heading.
    """

    k_p_1_s2: float = 1.0
    k_d_1_s: float = 1.8
    tilt_max_rad: float = math.radians(10.0)

    def tilt_rad(self, lateral_m: float, lateral_dot_m_s: float, g: float) -> float:
        return float(lateral_tilt_kernel(self.k_p_1_s2, self.k_d_1_s, self.tilt_max_rad, lateral_m, lateral_dot_m_s, g))


@njit
def lateral_tilt_kernel(k_p: float, k_d: float, tilt_max_rad: float, lateral_m: float, lateral_dot_m_s: float,
                        g: float) -> float:  # fmt: skip
    """``LateralHold.tilt_rad``: atan(-(k_p y_lat + k_d y_lat_dot) / g), limited to +-tilt_max [rad]."""
    a = -(k_p * lateral_m + k_d * lateral_dot_m_s)
    return max(-tilt_max_rad, min(tilt_max_rad, math.atan2(a, g)))


@dataclass(frozen=True)
class StepOutput:
    state: State
    command: ForceCommand
    thrust_attitude: ThrustAttitude
    setpoints: tuple[Setpoint, Setpoint]
    lateral_m: tuple[float, float]  # out-of-plane position of each vehicle (the model holds it at 0)
    lateral_tilt_rad: tuple[float, float] = (0.0, 0.0)  # the out-of-plane hold's tilt, per vehicle


# Layout of the snapshot vector the kernel reads: per vehicle (NED position [m], NED velocity [m/s]), then
# th1..th3 [rad] and their rates [rad/s].
N_SNAPSHOT = 18
# Layout of the kernel's output vector.
_X, _U, _TA, _LAT, _LAT_DOT, _TILT, _Q1, _Q2, _THR, _F_SENT = 0, 14, 18, 25, 27, 29, 31, 35, 39, 41
N_STEP_OUT = 43


class OUT:
    """Where each quantity sits in the kernel's output vector (``step_vector``), for readers of the raw vector:
    x = [q (7), q_dot (7)], u_t (4), Remark 1 (f1, f2, phi1, phi2, clip flags, a1, a2), lateral position (2),
    lateral velocity (2), lateral tilt (2), q1 and q2 [w, x, y, z] (4 each), thrust_norm (2), thrust sent [N] (2).
    """

    X, U, TA, LAT, LAT_DOT, TILT, Q1, Q2, THR, F_SENT = _X, _U, _TA, _LAT, _LAT_DOT, _TILT, _Q1, _Q2, _THR, _F_SENT
    FLAGS = _TA + 4


@dataclass(frozen=True)
class StepPlan:
    """What a control step needs besides the snapshot, packed once for ``step_kernel``.

    ``maps`` (2, 7): ``PlaneMapping.kernel_row`` per vehicle; ``gains``, ``law_id``: the law's
    ``kernel_spec``; ``target`` (4,) [m]; ``prm``: m1, m2, m3 [kg], g [m/s^2]; ``lim``: f_min, f_max1,
    f_max2 [N] (each also capped by its thrust map), tilt_max [rad]; ``hold``: k_p [1/s^2], k_d [1/s],
    tilt_max [rad], on (1) / off (0); ``max_thrust_n`` (2,): the thrust maps. ``python_law``: a law without a
    kernel (then ``law_id`` is LAW_NONE), run through its ``update`` with ``python_target``.
    """

    maps: FloatArray
    law_id: int
    gains: FloatArray
    target: FloatArray
    prm: FloatArray
    lim: FloatArray
    hold: FloatArray
    max_thrust_n: FloatArray
    python_law: Law | None = None
    python_target: Target | None = None


def plan_step(
    mappings: tuple[PlaneMapping, PlaneMapping],
    law: Law,
    target: Target,
    nominal: PlantParams,
    limits: ActuatorLimits,
    thrust_maps: tuple[ThrustMap, ThrustMap],
    lateral_hold: LateralHold | None = None,
) -> StepPlan:
    """Pack a mission's fixed inputs. The thrust map's ceiling also bounds the Remark-1 thrust (a vehicle cannot
    exceed it); ``lateral_hold`` adds the out-of-plane hold (None: the thrust stays in the plane)."""
    spec = compiled_spec(law)
    lim = ActuatorLimits(
        f_max_n=(
            min(limits.f_max_n[0], thrust_maps[0].max_thrust_n),
            min(limits.f_max_n[1], thrust_maps[1].max_thrust_n),
        ),
        tilt_max_rad=limits.tilt_max_rad,
        f_min_n=limits.f_min_n,
    )  # validates the combination
    hold = (0.0, 0.0, 0.0, 0.0) if lateral_hold is None else (
        lateral_hold.k_p_1_s2, lateral_hold.k_d_1_s, lateral_hold.tilt_max_rad, 1.0)  # fmt: skip
    return StepPlan(
        maps=np.array([mappings[0].kernel_row, mappings[1].kernel_row], dtype=np.float64),
        law_id=int((spec or NO_KERNEL).law_id),
        gains=np.ascontiguousarray((spec or NO_KERNEL).gains, dtype=np.float64),
        target=target.as_array(),
        prm=np.array([nominal.m1, nominal.m2, nominal.m3, nominal.g]),
        lim=np.array([lim.f_min_n, lim.f_max_n[0], lim.f_max_n[1], lim.tilt_max_rad]),
        hold=np.array(hold, dtype=np.float64),
        max_thrust_n=np.array([thrust_maps[0].max_thrust_n, thrust_maps[1].max_thrust_n]),
        python_law=law if spec is None else None,
        python_target=target if spec is None else None,
    )


@njit
def plane_state_kernel(snap: FloatArray, maps: FloatArray, out: FloatArray) -> None:
    """The first part of the step: the snapshot in the paper's plane, x = [q, q_dot] and the lateral position
    and velocity of each vehicle, into ``out``."""
    for i in range(2):
        yn, ye, ln, le, oy, oz = maps[i, 0], maps[i, 1], maps[i, 2], maps[i, 3], maps[i, 4], maps[i, 5]
        n, e, d = snap[6 * i], snap[6 * i + 1], snap[6 * i + 2]
        vn, ve, vd = snap[6 * i + 3], snap[6 * i + 4], snap[6 * i + 5]
        y, z, lat = ned_to_paper_kernel(n, e, d, yn, ye, ln, le, oy, oz)
        yd, zd, lat_dot = ned_to_paper_kernel(vn, ve, vd, yn, ye, ln, le, 0.0, 0.0)
        out[_X + 2 * i], out[_X + 2 * i + 1], out[_LAT + i] = y, z, lat
        out[_X + 7 + 2 * i], out[_X + 8 + 2 * i], out[_LAT_DOT + i] = yd, zd, lat_dot
    for k in range(3):
        out[_X + 4 + k] = snap[12 + k]
        out[_X + 11 + k] = snap[15 + k]


@njit
def setpoint_kernel(maps: FloatArray, prm: FloatArray, lim: FloatArray, hold: FloatArray, max_thrust_n: FloatArray,
                    out: FloatArray) -> None:  # fmt: skip
    """The last part of the step, from the law's u_t in ``out``: Remark 1 with limits, the lateral hold, both
    quaternions and the thrusts sent."""
    f1, f2, phi1, phi2, flags, a1, a2 = remark1_kernel(
        out[_U], out[_U + 1], out[_U + 2], out[_U + 3], prm[0], prm[1], prm[2], prm[3], lim[0], lim[1], lim[2], lim[3]
    )
    out[_TA], out[_TA + 1], out[_TA + 2], out[_TA + 3] = f1, f2, phi1, phi2
    out[_TA + 4], out[_TA + 5], out[_TA + 6] = flags, a1, a2
    for i in range(2):
        phi = phi1 if i == 0 else phi2
        f = f1 if i == 0 else f2
        tilt = 0.0
        if hold[3] > 0.0:
            tilt = lateral_tilt_kernel(hold[0], hold[1], hold[2], out[_LAT + i], out[_LAT_DOT + i], prm[3])
        sign = -1.0 if i == 0 else 1.0  # eq. (1): UAV 1's horizontal thrust is -f1 sin phi1
        tn, te, td = plane_thrust_ned(phi, sign, tilt, maps[i, 0], maps[i, 1], maps[i, 2], maps[i, 3])
        w, x, y, z = thrust_axis_quaternion(tn, te, td, maps[i, 6])
        base = _Q1 if i == 0 else _Q2
        out[base], out[base + 1], out[base + 2], out[base + 3] = w, x, y, z
        # The thrust axis now has an out-of-plane part up*tan(lat) besides its unit in-plane part (sin, cos
        # phi): scale the thrust so the in-plane force is still Remark 1's.
        c = math.cos(phi) * math.tan(tilt)
        f_sent = f * math.sqrt(1.0 + c * c)
        out[_TILT + i] = tilt
        out[_F_SENT + i] = f_sent
        out[_THR + i] = thrust_to_normalised(f_sent, max_thrust_n[i])


@njit
def step_kernel(snap: FloatArray, maps: FloatArray, law_id: int, gains: FloatArray, target: FloatArray,
                prm: FloatArray, lim: FloatArray, hold: FloatArray, max_thrust_n: FloatArray,
                out: FloatArray) -> None:  # fmt: skip
    """The whole step into ``out`` (N_STEP_OUT,): x = [q, q_dot] in the paper's plane, u_t (law (12)-(14) or a
    baseline), Remark 1 (f1, f2, phi1, phi2, clip flags, a1, a2), lateral position/velocity/tilt, both
    quaternions [w, x, y, z] (NED -> FRD), normalised thrusts and the thrusts sent [N]."""
    plane_state_kernel(snap, maps, out)
    law_kernel(law_id, gains, out[_X : _X + 14], target, out[_U : _U + 4])
    setpoint_kernel(maps, prm, lim, hold, max_thrust_n, out)


def snapshot_vector(
    position1_ned_m: ArrayLike,
    velocity1_ned_m_s: ArrayLike,
    position2_ned_m: ArrayLike,
    velocity2_ned_m_s: ArrayLike,
    theta_rad: ArrayLike,
    theta_dot_rad_s: ArrayLike,
) -> FloatArray:
    """The kernel's snapshot vector (N_SNAPSHOT,): each vehicle's NED position and velocity, then th1..th3 and
    their rates (the one definition of the layout ``step_kernel`` reads)."""
    # One array from the unpacked values: the loop passes the messages' tuples, and np.concatenate of six
    # small sequences costs three times as much.
    return np.array([*position1_ned_m, *velocity1_ned_m_s, *position2_ned_m, *velocity2_ned_m_s,  # type: ignore[misc]
                     *theta_rad, *theta_dot_rad_s], dtype=np.float64)  # fmt: skip


def pack_snapshot(vehicles: tuple[VehicleSnapshot, VehicleSnapshot], swing: SwingSnapshot) -> FloatArray:
    """``snapshot_vector`` from both vehicles' snapshots and the swing estimate."""
    a, b = vehicles
    return snapshot_vector(a.position_ned_m, a.velocity_ned_m_s, b.position_ned_m, b.velocity_ned_m_s,
                           swing.theta, swing.theta_dot)  # fmt: skip


def step_vector(plan: StepPlan, snap: FloatArray) -> FloatArray:
    """One step of ``plan`` on snapshot vector ``snap`` (``pack_snapshot``), as the kernel's output vector
    (N_STEP_OUT,; layout in ``OUT``). The flight loop reads it directly: building ``StepOutput``'s dataclasses
    costs about as much as the kernel itself. Not checked for finiteness (``output_from_vector`` is)."""
    out = np.empty(N_STEP_OUT)
    if plan.python_law is None:
        step_kernel(snap, plan.maps, plan.law_id, plan.gains, plan.target, plan.prm, plan.lim, plan.hold,
                    plan.max_thrust_n, out)  # fmt: skip
    else:
        # A plain-Python law (docs/laws.md): the step's two compiled halves around the law's own update().
        plane_state_kernel(snap, plan.maps, out)
        law_command(plan.python_law, out[_X : _X + 14], plan.python_target, out[_U : _U + 4])
        setpoint_kernel(plan.maps, plan.prm, plan.lim, plan.hold, plan.max_thrust_n, out)
    return out


def output_from_vector(out: FloatArray) -> StepOutput:
    """``StepOutput`` from a kernel output vector. Raises ValueError (through ``State``) for a non-finite
    state."""
    v = out.tolist()
    state = State(q=out[_X : _X + 7], q_dot=out[_X + 7 : _X + 14])
    ta = ThrustAttitude.from_kernel(*v[_TA : _TA + 7])
    sps = (
        Setpoint(q=out[_Q1 : _Q1 + 4], thrust_norm=v[_THR], phi_rad=v[_TA + 2], thrust_n=v[_F_SENT]),
        Setpoint(q=out[_Q2 : _Q2 + 4], thrust_norm=v[_THR + 1], phi_rad=v[_TA + 3], thrust_n=v[_F_SENT + 1]),
    )
    u = ForceCommand(v[_U], v[_U + 1], v[_U + 2], v[_U + 3])
    return StepOutput(state, u, ta, sps, (v[_LAT], v[_LAT + 1]), (v[_TILT], v[_TILT + 1]))


def run_step(plan: StepPlan, snap: FloatArray) -> StepOutput:
    """One step of ``plan`` on snapshot vector ``snap`` (``pack_snapshot``). Raises ValueError (through
    ``State``) for a non-finite state."""
    return output_from_vector(step_vector(plan, snap))


def control_step(
    vehicles: tuple[VehicleSnapshot, VehicleSnapshot],
    swing: SwingSnapshot,
    mappings: tuple[PlaneMapping, PlaneMapping],
    law: Law,
    target: Target,
    nominal: PlantParams,
    limits: ActuatorLimits,
    thrust_maps: tuple[ThrustMap, ThrustMap],
    lateral_hold: LateralHold | None = None,
) -> StepOutput:
    """The whole step (``plan_step`` then ``run_step``)."""
    plan = plan_step(mappings, law, target, nominal, limits, thrust_maps, lateral_hold)
    return run_step(plan, pack_snapshot(vehicles, swing))
