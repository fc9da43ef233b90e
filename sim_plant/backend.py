"""The seam between the plant (physics stepping and its clock) and the PX4 imitation over MAVLink.

``sim_plant.server.Server`` drives any object of the ``PlantBackend`` shape: it steps it (``step``), reads
each vehicle's state for telemetry and the autopilot, and commands it (``command_attitude`` from offboard
attitude setpoints, ``command_plane`` from the autopilot's own position controller). Two plants offer it, chosen by
the emulator config's ``[plant] model`` (``sim_plant.server.build_plant``): ``sim_plant.plant.Plant`` (the paper's
planar 7-DOF model, the default) and ``sim_plant.plant3d.backend.Plant3dBackend`` (the 3-D MuJoCo plant, its state
seen in each vehicle's paper plane where the autopilot, which flies that plane, needs it: ``plane_kinematics``,
``attitude_rad``, ``command_plane``).

Optional members the server uses when a plant has them: ``vehicle_models`` (the ``VehicleModel`` pair reported as
SIM_* parameters, instead of the config's), ``local_state(i)`` (the full state in the vehicle's local NED for
telemetry: a plant that is not planar), ``set_armed(i, armed)`` (a plant that runs its motors itself) and
``close()`` (files it writes).

Conventions: vehicle index i in {0, 1}; times in emulator seconds; the paper plane maps into vehicle i's local
NED frame through ``mappings[i]`` (``mavlift.frames``); quaternions [w, x, y, z], body FRD relative to NED.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from mavlift.frames import PlaneMapping, ThrustMap
from mavlift.model.params import PlantParams, State
from sim_plant.plant import PlaneKinematics


@runtime_checkable
class PlantBackend(Protocol):
    """What the emulator's MAVLink side needs from a plant of two vehicles and their payload."""

    # -- time: the plant's step count times its step is emulator time --
    dt_s: float
    params: PlantParams  # physical parameters (g, masses, cable lengths): reported as SIM_* parameters
    mappings: tuple[PlaneMapping, PlaneMapping]  # vehicle i's paper plane in its local NED frame
    thrust_maps: tuple[ThrustMap, ThrustMap]  # normalised thrust <-> N, per vehicle

    @property
    def t_s(self) -> float: ...

    @property
    def step_count(self) -> int: ...

    def step(self, n: int = 1) -> None:
        """Advance n physics steps, commands held (zero-order hold)."""

    # -- state --
    def plane_kinematics(self, i: int) -> PlaneKinematics:
        """Vehicle i's position and velocity in the paper plane [m, m/s]."""

    def accelerations(self) -> np.ndarray:
        """Paper-plane accelerations [m/s^2] of both vehicles: (y1, z1, y2, z2, ...)."""

    def attitude_rad(self, i: int) -> float:
        """Vehicle i's actual (lagged) paper attitude angle phi [rad]."""

    def attitude_rate_rad_s(self, i: int) -> float: ...

    def thrust_n(self, i: int) -> float: ...

    def on_support(self, i: int) -> bool:
        """Whether vehicle i stands on its support (landed)."""

    def swing(self) -> tuple[np.ndarray, np.ndarray]:
        """The payload's true swing angles and rates (3,), (3,) [rad, rad/s] for the swing sensor."""

    def paper_state(self) -> State:
        """The full paper state (q, q_dot), reported by the sim-control socket."""

    # -- commands --
    def command_attitude(self, i: int, q_ned_frd: np.ndarray | tuple[float, ...], thrust_norm: float) -> None:
        """An offboard attitude setpoint: attitude quaternion and normalised thrust 0..1. ValueError if invalid."""

    def command_plane(self, i: int, phi_rad: float, thrust_n: float) -> None:
        """The autopilot's own command: paper angle [rad] and thrust [N]. ValueError if invalid."""
