"""The emulated autopilot's own position controller: Hold, Takeoff, Land and idle, per vehicle.

A PX4-like cascade in the paper's plane (Y horizontal, Z up), per axis:

    v_sp = clip(K_pos (target - position), velocity limits)        (MPC_XY_P, MPC_Z_P)
    a_sp = clip(K_vel (v_sp - velocity), acceleration limits)      (MPC_XY_VEL_P_ACC, MPC_Z_VEL_P_ACC)
    force = (m_i + m3/2) a_sp                                      (the hover share, as MPC_THR_HOVER does)

then the force becomes attitude and thrust through mavlift's Remark 1 (``remark1_kernel``, the same
function the offboard laws use), with its limits. The horizontal acceleration is limited first so that the
tilt stays inside ``tilt_max`` at the vertical thrust asked for: like PX4, vertical thrust has priority, so
a tilt limit never makes the vehicle sink.

The controller knows nothing of the payload's swing (PX4 does not); it keeps the swing small by moving
gently. Every function is pure: the autopilot keeps the targets (where Hold was entered, where Land began).
It has no integrator, so a constant wind force F [N] leaves a steady offset F / ((m_i + m3/2) K_vel K_pos).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mavlift.control.kernels import remark1_kernel
from mavlift.control.remarks import ActuatorLimits
from mavlift.model.params import PlantParams
from sim_plant.plant import PlaneKinematics

__all__ = [
    "AutoSettings",
    "PlaneKinematics",
    "PositionGains",
    "hold_command",
    "idle_command",
    "land_command",
    "takeoff_command",
    "takeoff_done",
    "takeoff_target",
    "velocity_command",
]


def _positive(owner: str, name: str, value: float) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
        raise ValueError(f"{owner}.{name}: must be a positive finite number, got {value!r}")


@dataclass(frozen=True)
class PositionGains:
    """Cascade gains and limits; defaults are PX4's multicopter position-control defaults.

    Velocities in m/s, accelerations in m/s^2, gains in 1/s.
    """

    pos_p_xy: float = 0.95  # MPC_XY_P
    vel_p_xy: float = 1.8  # MPC_XY_VEL_P_ACC
    pos_p_z: float = 1.0  # MPC_Z_P
    vel_p_z: float = 4.0  # MPC_Z_VEL_P_ACC
    vel_max_xy: float = 12.0  # MPC_XY_VEL_MAX
    vel_max_up: float = 3.0  # MPC_Z_VEL_MAX_UP
    vel_max_down: float = 1.5  # MPC_Z_VEL_MAX_DN
    acc_max_xy: float = 3.0  # MPC_ACC_HOR
    acc_max_up: float = 4.0  # MPC_ACC_UP_MAX
    acc_max_down: float = 3.0  # MPC_ACC_DOWN_MAX

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            _positive("flight_gains", name, getattr(self, name))


@dataclass(frozen=True)
class AutoSettings:
    """The automatic modes' parameters (PX4 names and defaults)."""

    takeoff_alt_m: float = 2.5  # MIS_TAKEOFF_ALT: height above the support to climb to [m]
    takeoff_speed_m_s: float = 1.5  # MPC_TKO_SPEED: climb rate of the takeoff [m/s]
    land_speed_m_s: float = 0.7  # MPC_LAND_SPEED: descent rate of the landing [m/s]
    takeoff_tol_m: float = 0.1  # takeoff counts as done within this of its height [m]

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            _positive("auto", name, getattr(self, name))


def _clip(v: float, lo: float, hi: float) -> float:
    return min(max(v, lo), hi)


def _check(i: int, kin: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    if i not in (0, 1):
        raise ValueError(f"vehicle index must be 0 or 1, got {i!r}")
    y, z, yd, zd = (float(v) for v in kin)
    if not all(math.isfinite(v) for v in (y, z, yd, zd)):
        raise ValueError(f"vehicle {i}: kinematics must be finite, got {kin!r}")
    return y, z, yd, zd


def velocity_command(i: int, kin: tuple[float, float, float, float], v_sp: tuple[float, float],
                     params: PlantParams, gains: PositionGains,
                     limits: ActuatorLimits) -> tuple[float, float]:  # fmt: skip
    """(phi_rad, thrust_n) that drive vehicle i's velocity to ``v_sp`` = (y_dot, z_dot) [m/s].

    ``kin`` = (y, z, y_dot, z_dot) [m, m/s] in the paper's plane; ``params`` is what the autopilot believes
    (masses for the hover share). The output is inside ``limits`` (tilt and thrust).
    """
    _, _, yd, zd = _check(i, kin)
    m_share = (params.m1 if i == 0 else params.m2) + 0.5 * params.m3
    g = params.g
    a_z = _clip(gains.vel_p_z * (v_sp[1] - zd), -gains.acc_max_down, gains.acc_max_up)
    # The thrust's vertical part is m (g + a_z) >= 0; tilt then allows |a_y| <= (g + a_z) tan(tilt_max).
    a_z = max(a_z, -g)
    a_y_max = min(gains.acc_max_xy, (g + a_z) * math.tan(limits.tilt_max_rad))
    a_y = _clip(gains.vel_p_xy * (v_sp[0] - yd), -a_y_max, a_y_max)
    f_y = m_share * a_y
    f_z = m_share * a_z
    # Remark 1: UAV 1's u1 = -f1 sin phi1 and UAV 2's u3 = +f2 sin phi2 are both the force along +Y.
    u = (f_y, f_z, 0.0, 0.0) if i == 0 else (0.0, 0.0, f_y, f_z)
    f1, f2, phi1, phi2, _flags, _a1, _a2 = remark1_kernel(
        u[0], u[1], u[2], u[3], params.m1, params.m2, params.m3, g,
        limits.f_min_n, limits.f_max_n[0], limits.f_max_n[1], limits.tilt_max_rad,
    )  # fmt: skip
    return (phi1, f1) if i == 0 else (phi2, f2)


def hold_command(i: int, kin: tuple[float, float, float, float], target: tuple[float, float],
                 params: PlantParams, gains: PositionGains, limits: ActuatorLimits) -> tuple[float, float]:  # fmt: skip
    """(phi_rad, thrust_n) holding vehicle i at ``target`` = (y, z) [m] (Hold / AUTO.LOITER)."""
    y, z, _, _ = _check(i, kin)
    vy = _clip(gains.pos_p_xy * (target[0] - y), -gains.vel_max_xy, gains.vel_max_xy)
    vz = _clip(gains.pos_p_z * (target[1] - z), -gains.vel_max_down, gains.vel_max_up)
    return velocity_command(i, kin, (vy, vz), params, gains, limits)


def takeoff_target(support_y_m: float, support_z_m: float, auto: AutoSettings) -> tuple[float, float]:
    """Where a takeoff from (support_y, support_z) ends: MIS_TAKEOFF_ALT above the support [m]."""
    return (support_y_m, support_z_m + auto.takeoff_alt_m)


def takeoff_command(i: int, kin: tuple[float, float, float, float], target: tuple[float, float],
                    params: PlantParams, gains: PositionGains, limits: ActuatorLimits,
                    auto: AutoSettings) -> tuple[float, float]:  # fmt: skip
    """(phi_rad, thrust_n) climbing vehicle i to ``target`` (see ``takeoff_target``) at MPC_TKO_SPEED at most."""
    y, z, _, _ = _check(i, kin)
    vy = _clip(gains.pos_p_xy * (target[0] - y), -gains.vel_max_xy, gains.vel_max_xy)
    vz = _clip(gains.pos_p_z * (target[1] - z), -gains.vel_max_down, min(auto.takeoff_speed_m_s, gains.vel_max_up))
    return velocity_command(i, kin, (vy, vz), params, gains, limits)


def takeoff_done(kin: tuple[float, float, float, float], target: tuple[float, float], auto: AutoSettings) -> bool:
    """Whether a takeoff toward ``target`` has reached its height (then the autopilot switches to Hold)."""
    return abs(float(kin[1]) - target[1]) <= auto.takeoff_tol_m


def land_command(i: int, kin: tuple[float, float, float, float], hold_y_m: float, params: PlantParams,
                 gains: PositionGains, limits: ActuatorLimits, auto: AutoSettings) -> tuple[float, float]:  # fmt: skip
    """(phi_rad, thrust_n) descending vehicle i at MPC_LAND_SPEED above ``hold_y_m`` [m].

    Keeps descending until the support holds the vehicle (``Plant.on_support``): then the autopilot reports
    landed, and after its auto-disarm it commands ``idle_command``. Pushing down on the support is harmless:
    it only keeps u_{2i} < 0, so the support keeps holding.
    """
    y, _, _, _ = _check(i, kin)
    vy = _clip(gains.pos_p_xy * (hold_y_m - y), -gains.vel_max_xy, gains.vel_max_xy)
    return velocity_command(i, kin, (vy, -auto.land_speed_m_s), params, gains, limits)


def idle_command() -> tuple[float, float]:
    """Disarmed or idle: level, thrust 0 (a vehicle on its support stays there)."""
    return (0.0, 0.0)
