"""One control step, as pure functions: a snapshot of both vehicles -> the paper's state -> the law ->
Remark 1 with limits -> per-vehicle attitude quaternion and normalised thrust.

Nothing here talks to the network or keeps time; the loop (``loop.py``) feeds it snapshots and sends what it
returns, so the same step is tested offline and flown.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mavlift.control.laws import Law, Target
from mavlift.control.remarks import ActuatorLimits, ForceCommand, ThrustAttitude, remark1
from mavlift.frames import (
    PlaneMapping,
    Quaternion,
    ThrustMap,
    ned_to_paper,
    ned_velocity_to_paper,
    plane_angle_to_quaternion,
)
from mavlift.model.params import FloatArray, PlantParams, State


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
        a = -(self.k_p_1_s2 * lateral_m + self.k_d_1_s * lateral_dot_m_s)
        return max(-self.tilt_max_rad, min(self.tilt_max_rad, math.atan2(a, g)))


@dataclass(frozen=True)
class StepOutput:
    state: State
    command: ForceCommand
    thrust_attitude: ThrustAttitude
    setpoints: tuple[Setpoint, Setpoint]
    lateral_m: tuple[float, float]  # out-of-plane position of each vehicle (the model holds it at 0)
    lateral_tilt_rad: tuple[float, float] = (0.0, 0.0)  # the out-of-plane hold's tilt, per vehicle


def paper_state(
    vehicles: tuple[VehicleSnapshot, VehicleSnapshot], swing: SwingSnapshot, mappings: tuple[PlaneMapping, PlaneMapping]
) -> tuple[State, tuple[float, float], tuple[float, float]]:
    """Both vehicles' local NED estimates and the swing estimate -> q, q_dot in the paper's plane, plus each
    vehicle's lateral (out-of-plane) position [m] and velocity [m/s]."""
    q = np.zeros(7)
    qd = np.zeros(7)
    lateral, lateral_dot = [], []
    for i, (v, m) in enumerate(zip(vehicles, mappings, strict=True)):
        y, z, lat = ned_to_paper(v.position_ned_m, m)
        vy, vz, lat_dot = ned_velocity_to_paper(v.velocity_ned_m_s, m)
        q[2 * i], q[2 * i + 1] = y, z
        qd[2 * i], qd[2 * i + 1] = vy, vz
        lateral.append(lat)
        lateral_dot.append(lat_dot)
    q[4:7] = swing.theta
    qd[4:7] = swing.theta_dot
    return State(q=q, q_dot=qd), (lateral[0], lateral[1]), (lateral_dot[0], lateral_dot[1])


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
    """The whole step. The thrust map's ceiling also bounds the Remark-1 thrust (a vehicle cannot exceed it);
    ``lateral_hold`` adds the out-of-plane hold (None: the thrust stays in the plane)."""
    state, lateral, lateral_dot = paper_state(vehicles, swing, mappings)
    u = law.update(state, target)
    lim = ActuatorLimits(
        f_max_n=(
            min(limits.f_max_n[0], thrust_maps[0].max_thrust_n),
            min(limits.f_max_n[1], thrust_maps[1].max_thrust_n),
        ),
        tilt_max_rad=limits.tilt_max_rad,
        f_min_n=limits.f_min_n,
    )
    ta = remark1(u, nominal, lim)
    sps = []
    tilts = []
    for i, (phi, f) in enumerate(((ta.phi1_rad, ta.f1_n), (ta.phi2_rad, ta.f2_n))):
        lat_tilt = 0.0 if lateral_hold is None else lateral_hold.tilt_rad(lateral[i], lateral_dot[i], nominal.g)
        q = plane_angle_to_quaternion(phi, i, mappings[i], lat_tilt)
        # The thrust axis now has an out-of-plane part up*tan(lat) besides its unit in-plane part (sin, cos phi):
        # scale the thrust so the in-plane force is still Remark 1's.
        f_sent = f * math.sqrt(1.0 + (math.cos(phi) * math.tan(lat_tilt)) ** 2)
        sps.append(Setpoint(q=q, thrust_norm=thrust_maps[i].to_normalised(f_sent), phi_rad=phi, thrust_n=f_sent))
        tilts.append(lat_tilt)
    return StepOutput(state, u, ta, (sps[0], sps[1]), lateral, (tilts[0], tilts[1]))
