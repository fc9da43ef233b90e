"""One control step, as pure functions: a snapshot of both vehicles -> the paper's state -> the law ->
Remark 1 with limits -> per-vehicle attitude quaternion and normalised thrust.

Nothing here talks to the network or keeps time; the loop (``loop.py``) feeds it snapshots and sends what it
returns, so the same step is tested offline and flown.
"""

from __future__ import annotations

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
class StepOutput:
    state: State
    command: ForceCommand
    thrust_attitude: ThrustAttitude
    setpoints: tuple[Setpoint, Setpoint]
    lateral_m: tuple[float, float]  # out-of-plane position of each vehicle (the model holds it at 0)


def paper_state(vehicles: tuple[VehicleSnapshot, VehicleSnapshot], swing: SwingSnapshot,
                mappings: tuple[PlaneMapping, PlaneMapping]) -> tuple[State, tuple[float, float]]:  # fmt: skip
    """Both vehicles' local NED estimates and the swing estimate -> q, q_dot in the paper's plane."""
    q = np.zeros(7)
    qd = np.zeros(7)
    lateral = []
    for i, (v, m) in enumerate(zip(vehicles, mappings, strict=True)):
        y, z, lat = ned_to_paper(v.position_ned_m, m)
        vy, vz, _ = ned_velocity_to_paper(v.velocity_ned_m_s, m)
        q[2 * i], q[2 * i + 1] = y, z
        qd[2 * i], qd[2 * i + 1] = vy, vz
        lateral.append(lat)
    q[4:7] = swing.theta
    qd[4:7] = swing.theta_dot
    return State(q=q, q_dot=qd), (lateral[0], lateral[1])


def control_step(
    vehicles: tuple[VehicleSnapshot, VehicleSnapshot],
    swing: SwingSnapshot,
    mappings: tuple[PlaneMapping, PlaneMapping],
    law: Law,
    target: Target,
    nominal: PlantParams,
    limits: ActuatorLimits,
    thrust_maps: tuple[ThrustMap, ThrustMap],
) -> StepOutput:
    """The whole step. The thrust map's ceiling also bounds the Remark-1 thrust (a vehicle cannot exceed it)."""
    state, lateral = paper_state(vehicles, swing, mappings)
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
    for i, (phi, f) in enumerate(((ta.phi1_rad, ta.f1_n), (ta.phi2_rad, ta.f2_n))):
        q = plane_angle_to_quaternion(phi, i, mappings[i])
        sps.append(Setpoint(q=q, thrust_norm=thrust_maps[i].to_normalised(f), phi_rad=phi, thrust_n=f))
    return StepOutput(state, u, ta, (sps[0], sps[1]), lateral)
