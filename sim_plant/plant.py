"""The emulator's physics: mavlift's 7-DOF model (paper eq. (1), regularised) with each vehicle's inner
attitude loop, thrust map, ground support and disturbances, stepped at a fixed rate by one compiled kernel.
The right-hand side and the RK4 stage are mavlift's own (``mavlift.sim.stepper``), the offline integrator's.

What this module adds to the paper's model (docs/emulator_physics.md says why and how it was checked):

* **Inner loop.** A vehicle does not tilt instantly: its actual attitude phi_i follows the commanded one
  through a first-order lag ``phi_dot = (clip(phi_cmd) - phi) / tau`` with the tilt limit applied to the
  command. The command is held over a step, so the lag is integrated in closed form at the RK4 stage times
  (exact for any tau, stable even for tau << dt); tau = 0 applies the command at once.
* **Thrust.** Normalised thrust (SET_ATTITUDE_TARGET.thrust, 0..1) -> newtons through the vehicle's
  ``ThrustMap``; then ``mavlift.control.kernels.thrust_to_u_kernel`` makes u1..u4 of eq. (1).
* **Support.** A vehicle starts disarmed and landed: a support holds it (``qddot_supported_kernel``, held =
  infinite inertia) until the vertical component of its actual thrust exceeds its share of the weight,
  (m_i + m3/2) g, i.e. u_{2i} > 0. A free vehicle that descends to its support height is held again: a
  plastic impact that stops the vehicle and keeps the generalised momentum of the coordinates that stay
  free (the payload keeps swinging). The payload itself never touches anything.
* **Disturbances.** The scenario's own (``mavlift.sim.disturbance``: angle kicks, angle torques, forces, the
  same packed rows and the same timing as the offline integrator), plus a constant wind force and periodic
  gust pulses on (y1, z1, y2, z2).

The plane is planar: the out-of-plane tilt of a commanded quaternion and its yaw are ignored, the lateral
position stays 0, and the reported attitude is the in-plane angle at the mapping's heading.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, NamedTuple

import numpy as np

from mavlift.control.remarks import ActuatorLimits
from mavlift.errors import FieldError, MavliftError
from mavlift.frames import (
    PlaneMapping,
    Quaternion,
    ThrustMap,
    paper_to_ned,
    paper_velocity_to_ned,
    plane_angle_to_quaternion,
    quaternion_product,
    quaternion_to_dcm,
    quaternion_to_plane_angle,
)
from mavlift.model.params import N_Q, N_X, FloatArray, PlantParams, State
from mavlift.sim.disturbance import pack_disturbances
from mavlift.sim.scenario import Scenario
from mavlift.sim.stepper import E_GDUR, E_GPERIOD, E_GSTART, E_GUST, E_WIND, N_EXT
from sim_plant.plant_step import STEP_OK, VEH_TAU, VEH_TILT, VEH_ZSUP, rhs_kernel, step_kernel

#: How far from 1 the norm of a commanded quaternion may be. MAVLink carries float32, whose rounding is
#: ~1e-7; anything much further off is a client bug, and renormalising it would hide that.
QUATERNION_NORM_TOL = 1e-3


class PlantError(MavliftError, RuntimeError):
    """The physics produced a non-finite state (it cannot with validated inputs; this guards the kernel)."""


# --- configuration ---------------------------------------------------------------------------------------


def _finite(owner: str, name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise FieldError(owner, name, f"must be a finite number, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class VehicleModel:
    """One vehicle's inner loop and thrust map.

    Attributes
    ----------
    tau_s : time constant of the first-order attitude lag [s]; 0 = ideal (command applies at once).
    tilt_max_rad : tilt limit of the inner loop [rad] (PX4 MPC_TILTMAX_AIR, default 45 deg).
    hover_thrust_norm : normalised hover thrust (PX4 MPC_THR_HOVER); the linear map then has
        max_thrust_n = (m_i + m3/2) g / hover_thrust_norm, so hover carries the vehicle and half the payload.
    max_thrust_n : maximum thrust [N]; overrides the hover-derived value when given.
    """

    tau_s: float = 0.05
    tilt_max_rad: float = math.radians(45)
    hover_thrust_norm: float = 0.5
    max_thrust_n: float | None = None

    def __post_init__(self) -> None:
        tau = _finite("vehicle", "tau_s", self.tau_s)
        if tau < 0:
            raise FieldError("vehicle", "tau_s", f"must be >= 0, got {tau!r}")
        tilt = _finite("vehicle", "tilt_max_rad", self.tilt_max_rad)
        if not 0 < tilt < math.pi / 2:
            raise FieldError("vehicle", "tilt_max_rad", f"must be in (0, pi/2), got {tilt!r}")
        hover = _finite("vehicle", "hover_thrust_norm", self.hover_thrust_norm)
        if not 0 < hover < 1:
            raise FieldError("vehicle", "hover_thrust_norm", f"must be in (0, 1), got {hover!r}")
        if self.max_thrust_n is not None and not _finite("vehicle", "max_thrust_n", self.max_thrust_n) > 0:
            raise FieldError("vehicle", "max_thrust_n", f"must be positive, got {self.max_thrust_n!r}")

    def thrust_map(self, params: PlantParams, i: int) -> ThrustMap:
        """The normalised <-> newton map of vehicle ``i`` (0 or 1) carrying its share of ``params``' payload."""
        if self.max_thrust_n is not None:
            return ThrustMap(self.max_thrust_n)
        return ThrustMap.from_hover(self.hover_thrust_norm, params.hover_thrust_n[i])


@dataclass(frozen=True)
class GustConfig:
    """Periodic rectangular gust pulses: ``force_n`` on (y1, z1, y2, z2) [N] for ``duration_s`` out of every
    ``period_s``, the first starting at ``start_s`` [s]."""

    force_n: tuple[float, float, float, float]
    period_s: float
    duration_s: float
    start_s: float = 0.0

    def __post_init__(self) -> None:
        f = tuple(_finite("gust", "force_n", v) for v in self.force_n)
        if len(f) != 4:
            raise FieldError("gust", "force_n", f"must have 4 entries (y1, z1, y2, z2), got {self.force_n!r}")
        object.__setattr__(self, "force_n", f)
        if not _finite("gust", "period_s", self.period_s) > 0:
            raise FieldError("gust", "period_s", f"must be positive, got {self.period_s!r}")
        if not 0 <= _finite("gust", "duration_s", self.duration_s) <= self.period_s:
            raise FieldError("gust", "duration_s", f"must be in [0, period_s], got {self.duration_s!r}")
        if _finite("gust", "start_s", self.start_s) < 0:
            raise FieldError("gust", "start_s", f"must be >= 0, got {self.start_s!r}")


@dataclass(frozen=True)
class PlantConfig:
    """Emulator physics settings.

    Attributes
    ----------
    physics_rate_hz : fixed RK4 rate [Hz]; the step is 1/physics_rate_hz.
    vehicles : the two vehicles' inner loops and thrust maps.
    mappings : paper plane -> each vehicle's local NED. None: paper +Y = North, yaw 0, and each vehicle's
        local origin at its own start position (PX4 puts the origin where the vehicle booted).
    wind_force_n : constant generalised force on (y1, z1, y2, z2) [N].
    gust : periodic gust pulses, added to the wind; None for none.
    start_on_support : True (default): both vehicles start landed, held by their supports, velocities 0.
        False: they start free (airborne) in the scenario's start state, as the offline simulator does.
    """

    physics_rate_hz: float = 500.0
    vehicles: tuple[VehicleModel, VehicleModel] = field(default_factory=lambda: (VehicleModel(), VehicleModel()))
    mappings: tuple[PlaneMapping, PlaneMapping] | None = None
    wind_force_n: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    gust: GustConfig | None = None
    start_on_support: bool = True

    def __post_init__(self) -> None:
        rate = _finite("plant", "physics_rate_hz", self.physics_rate_hz)
        if rate <= 0:
            raise FieldError("plant", "physics_rate_hz", f"must be positive, got {rate!r}")
        if len(self.vehicles) != 2 or not all(isinstance(v, VehicleModel) for v in self.vehicles):
            raise FieldError("plant", "vehicles", "must be two VehicleModel")
        if self.mappings is not None and (
            len(self.mappings) != 2 or not all(isinstance(m, PlaneMapping) for m in self.mappings)
        ):
            raise FieldError("plant", "mappings", "must be None or two PlaneMapping")
        w = tuple(_finite("plant", "wind_force_n", v) for v in self.wind_force_n)
        if len(w) != 4:
            raise FieldError(
                "plant", "wind_force_n", f"must have 4 entries (y1, z1, y2, z2), got {self.wind_force_n!r}"
            )
        object.__setattr__(self, "wind_force_n", w)

    @property
    def dt_s(self) -> float:
        """Physics step [s]."""
        return 1.0 / self.physics_rate_hz


# --- telemetry values --------------------------------------------------------------------------------------


class PlaneKinematics(NamedTuple):
    """One vehicle in the paper's plane: position (Y, Z up) [m] and velocity [m/s]."""

    y_m: float
    z_m: float
    y_dot_m_s: float
    z_dot_m_s: float


@dataclass(frozen=True)
class VehicleKinematics:
    """What telemetry reports for one vehicle, in ITS local NED frame (arrays are read-only).

    ``attitude_q`` is [w, x, y, z], body FRD relative to NED, the actual attitude (after the lag).
    ``specific_force_frd_m_s2`` is what an accelerometer reads: R^T (a_ned - g_ned), (0, 0, -g) at rest.
    ``angular_rate_frd_rad_s`` is the body rate of the in-plane rotation (0 while tau = 0: it jumps).
    """

    position_ned_m: FloatArray
    velocity_ned_m_s: FloatArray
    acceleration_ned_m_s2: FloatArray
    attitude_q: Quaternion
    angular_rate_frd_rad_s: FloatArray
    thrust_n: float
    on_support: bool
    specific_force_frd_m_s2: FloatArray
    phi_rad: float


# --- the plant -------------------------------------------------------------------------------------------


def default_mappings(start: State, y_axis: Literal["north", "east"] = "north",
                     yaw_rad: float = 0.0) -> tuple[PlaneMapping, PlaneMapping]:  # fmt: skip
    """Paper +Y = ``y_axis`` (North by default), heading ``yaw_rad``, each vehicle's local NED origin at its
    own start position (as PX4 puts the origin where the vehicle booted)."""
    q = start.q
    return (
        PlaneMapping(y_axis=y_axis, origin_y_m=float(q[0]), origin_z_m=float(q[1]), yaw_rad=yaw_rad),
        PlaneMapping(y_axis=y_axis, origin_y_m=float(q[2]), origin_z_m=float(q[3]), yaw_rad=yaw_rad),
    )


def _check_vehicle(i: int) -> None:
    if i not in (0, 1):
        raise ValueError(f"vehicle index must be 0 or 1, got {i!r}")


class Plant:
    """Two vehicles and the payload of ``scenario`` (its real ``params``, start state and disturbances).

    Commands hold until replaced (zero-order hold); ``step(n)`` advances n physics steps in one compiled
    call. Both vehicles start with thrust 0 on their supports (unless ``config.start_on_support`` is
    False), at the scenario's start positions; the payload starts in the scenario's start angles.
    """

    def __init__(self, scenario: Scenario, config: PlantConfig | None = None) -> None:
        config = config if config is not None else PlantConfig()
        self.scenario = scenario
        self.config = config
        self.params: PlantParams = scenario.params
        self.dt_s: float = config.dt_s
        self.mappings: tuple[PlaneMapping, PlaneMapping] = (
            config.mappings if config.mappings is not None else default_mappings(scenario.start)
        )
        self.thrust_maps: tuple[ThrustMap, ThrustMap] = (
            config.vehicles[0].thrust_map(self.params, 0),
            config.vehicles[1].thrust_map(self.params, 1),
        )
        self._prm = self.params.as_array()
        self._x = scenario.start.x.copy()
        self._held = np.array([config.start_on_support] * 2, dtype=np.bool_)
        if config.start_on_support:
            # A vehicle standing on its support does not move, whatever velocity the scenario gave it.
            self._x[N_Q : N_Q + 4] = 0.0
        self._phi = np.zeros(2)  # level at start
        self._cmd = np.zeros(4)  # [phi1_cmd, phi2_cmd, f1, f2]: disarmed, thrust 0
        self._veh = np.array(
            [[v.tau_s, v.tilt_max_rad, float(scenario.start.q[2 * i + 1])] for i, v in enumerate(config.vehicles)]
        )
        self._dist = pack_disturbances(scenario.disturbances, self.params)
        self._kicked = np.zeros(self._dist.shape[0], dtype=np.bool_)
        gust = config.gust
        ext = np.zeros(N_EXT)
        ext[E_WIND : E_WIND + 4] = config.wind_force_n
        if gust is None:
            ext[E_GPERIOD] = 1.0  # duration 0: never active
        else:
            ext[E_GUST : E_GUST + 4] = gust.force_n
            ext[E_GSTART] = gust.start_s
            ext[E_GPERIOD] = gust.period_s
            ext[E_GDUR] = gust.duration_s
        self._ext = ext
        self._events = np.full((2, 2), np.nan)
        self._k = 0
        self._kin_cache: dict[int, tuple[int, VehicleKinematics]] = {}
        self._run(0)  # kicks due at t = 0

    # -- time and state --

    @property
    def t_s(self) -> float:
        """Emulator time [s] (step count times the step, so event times are exact multiples)."""
        return self._k * self.dt_s

    @property
    def step_count(self) -> int:
        return self._k

    def paper_state(self) -> State:
        """The 7-DOF state q, q_dot in paper coordinates (a copy)."""
        return State.from_x(self._x)

    def swing(self) -> tuple[FloatArray, FloatArray]:
        """(theta (3,), theta_dot (3,)) [rad, rad/s]: true cable and payload angles and their rates."""
        return self._x[4:7].copy(), self._x[11:14].copy()

    def plane_kinematics(self, i: int) -> PlaneKinematics:
        """Vehicle i's (y, z, y_dot, z_dot) in the paper's plane [m, m/s]."""
        _check_vehicle(i)
        x = self._x
        return PlaneKinematics(float(x[2 * i]), float(x[2 * i + 1]), float(x[7 + 2 * i]), float(x[8 + 2 * i]))

    def on_support(self, i: int) -> bool:
        """Whether vehicle i is held by its support (landed)."""
        _check_vehicle(i)
        return bool(self._held[i])

    def support_height_m(self, i: int) -> float:
        """Height of vehicle i's support in the paper's plane [m] (its start height)."""
        _check_vehicle(i)
        return float(self._veh[i, VEH_ZSUP])

    def attitude_rad(self, i: int) -> float:
        """Vehicle i's actual paper attitude phi_i [rad] (after the lag and the tilt limit)."""
        _check_vehicle(i)
        return float(self._phi[i])

    def thrust_n(self, i: int) -> float:
        """Vehicle i's actual thrust [N]."""
        _check_vehicle(i)
        return float(self._cmd[2 + i])

    def last_release_s(self, i: int) -> float:
        """Time vehicle i last left its support [s]; NaN if never."""
        _check_vehicle(i)
        return float(self._events[i, 0])

    def last_touchdown_s(self, i: int) -> float:
        """Time vehicle i last touched down [s]; NaN if never."""
        _check_vehicle(i)
        return float(self._events[i, 1])

    def flight_limits(self) -> ActuatorLimits:
        """Limits for the internal flight controller: each vehicle's max thrust, the smaller tilt limit."""
        return ActuatorLimits(
            f_max_n=(self.thrust_maps[0].max_thrust_n, self.thrust_maps[1].max_thrust_n),
            tilt_max_rad=float(min(self._veh[0, VEH_TILT], self._veh[1, VEH_TILT])),
        )

    # -- commands --

    def command_plane(self, i: int, phi_rad: float, thrust_n: float) -> None:
        """Command vehicle i's paper attitude phi_i [rad] and thrust [N] directly (held until replaced).

        Raises ValueError, leaving the previous command in force, for a non-finite value, |phi| > pi or a
        thrust outside [0, max_thrust_n]. Tilt beyond the vehicle's limit is clipped by the inner loop.
        """
        _check_vehicle(i)
        phi = float(phi_rad)
        f = float(thrust_n)
        if not math.isfinite(phi) or abs(phi) > math.pi:
            raise ValueError(f"vehicle {i}: attitude must be a finite angle in [-pi, pi], got {phi_rad!r}")
        f_max = self.thrust_maps[i].max_thrust_n
        if not math.isfinite(f) or not 0.0 <= f <= f_max:
            raise ValueError(f"vehicle {i}: thrust must be in [0, {f_max:g}] N, got {thrust_n!r}")
        self._cmd[i] = phi
        self._cmd[2 + i] = f
        if self._veh[i, VEH_TAU] <= 0.0:
            tilt = self._veh[i, VEH_TILT]
            self._phi[i] = min(max(phi, -tilt), tilt)  # ideal inner loop: the attitude is the command
        self._kin_cache.clear()  # both vehicles: the payload couples their accelerations

    def command_attitude(self, i: int, q_ned_frd: Quaternion, thrust_norm: float) -> None:
        """Command vehicle i from a SET_ATTITUDE_TARGET: quaternion [w, x, y, z] (NED -> FRD) and thrust 0..1.

        The quaternion becomes the paper angle through ``frames.quaternion_to_plane_angle`` with the
        vehicle's mapping; its tilt out of the plane and its yaw are ignored (the model is planar). The
        thrust goes through the vehicle's ThrustMap. Raises ValueError (nothing changes) for a non-finite
        or non-unit quaternion or a thrust outside [0, 1].
        """
        _check_vehicle(i)
        # Scalar checks: this runs for every setpoint (hundreds a second per vehicle, faster in lockstep).
        try:
            w, x, y, z = (float(v) for v in q_ned_frd)
            ok = all(map(math.isfinite, (w, x, y, z)))
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise ValueError(f"vehicle {i}: attitude must be 4 finite numbers [w, x, y, z], got {q_ned_frd!r}")
        norm = math.sqrt(w * w + x * x + y * y + z * z)
        if abs(norm - 1.0) > QUATERNION_NORM_TOL:
            raise ValueError(f"vehicle {i}: attitude quaternion must have unit norm, got norm {norm:g}")
        u = float(thrust_norm)
        if not math.isfinite(u) or not 0.0 <= u <= 1.0:
            raise ValueError(f"vehicle {i}: normalised thrust must be in [0, 1], got {thrust_norm!r}")
        phi, _lateral = quaternion_to_plane_angle((w, x, y, z), i, self.mappings[i])
        self.command_plane(i, phi, self.thrust_maps[i].to_newtons(u))

    # -- stepping --

    def step(self, n: int = 1) -> None:
        """Advance n physics steps of 1/physics_rate_hz with the commands held (one compiled call)."""
        if n < 0:
            raise ValueError(f"step: n must be >= 0, got {n!r}")
        self._run(int(n))

    def _run(self, n: int) -> None:
        status, done = step_kernel(
            n, self._k, self.dt_s, self._x, self._phi, self._held, self._cmd, self._veh, self._prm,
            self._dist, self._kicked, self._ext, self._events,
        )  # fmt: skip
        self._k += done
        self._kin_cache.clear()
        if status != STEP_OK:
            raise PlantError(f"plant: non-finite state at t = {self.t_s:.6f} s: {self._x.tolist()}")

    # -- telemetry --

    def accelerations(self) -> FloatArray:
        """q_ddot (7,) at the current state and commands [m/s^2, rad/s^2]."""
        out = np.zeros(N_X)
        rhs_kernel(
            self.t_s, self._x, self._phi[0], self._phi[1], self._cmd[2], self._cmd[3], self._held, self._prm,
            self._dist, self._ext, np.zeros(7), np.zeros(7), out,
        )  # fmt: skip
        return out[N_Q:]

    def attitude_rate_rad_s(self, i: int) -> float:
        """d phi_i / dt [rad/s] of the lag (0 for an ideal inner loop, whose attitude jumps)."""
        _check_vehicle(i)
        tau = self._veh[i, VEH_TAU]
        if tau <= 0.0:
            return 0.0
        tilt = self._veh[i, VEH_TILT]
        target = min(max(self._cmd[i], -tilt), tilt)
        return float((target - self._phi[i]) / tau)

    def kinematics(self, i: int) -> VehicleKinematics:
        """Vehicle i's position, velocity, acceleration, attitude, body rate, thrust in its local NED frame."""
        _check_vehicle(i)
        cached = self._kin_cache.get(i)
        if cached is not None and cached[0] == self._k:
            return cached[1]
        m = self.mappings[i]
        x = self._x
        acc = self.accelerations()
        phi = float(self._phi[i])
        q = plane_angle_to_quaternion(phi, i, m)
        rate = self.attitude_rate_rad_s(i)
        omega = np.zeros(3)
        if rate != 0.0:
            # Body rate from the attitude's derivative along phi (exact for any heading of the mapping):
            # omega_frd = 2 vec(conj(q) * dq/dt), with a forward difference (error ~1e-7 relative).
            d = 1e-7
            q1 = plane_angle_to_quaternion(phi + d, i, m)
            if float(q1 @ q) < 0.0:  # same hemisphere (dcm_to_quaternion picks w >= 0; yaw 180 deg has w ~ 0)
                q1 = -q1
            omega = 2.0 * np.array(quaternion_product(_quat_conj(q), (q1 - q) * (rate / d)))[1:]
        a_ned = paper_velocity_to_ned(float(acc[2 * i]), float(acc[2 * i + 1]), m)
        R = quaternion_to_dcm(q)
        sf = R.T @ (a_ned - np.array([0.0, 0.0, self.params.g]))
        kin = VehicleKinematics(
            position_ned_m=_ro(paper_to_ned(float(x[2 * i]), float(x[2 * i + 1]), m)),
            velocity_ned_m_s=_ro(paper_velocity_to_ned(float(x[7 + 2 * i]), float(x[8 + 2 * i]), m)),
            acceleration_ned_m_s2=_ro(a_ned),
            attitude_q=_ro(q),
            angular_rate_frd_rad_s=_ro(omega),
            thrust_n=float(self._cmd[2 + i]),
            on_support=bool(self._held[i]),
            specific_force_frd_m_s2=_ro(sf),
            phi_rad=phi,
        )
        self._kin_cache[i] = (self._k, kin)
        return kin


def _ro(a: FloatArray) -> FloatArray:
    a = np.array(a, dtype=np.float64)
    a.flags.writeable = False
    return a


def _quat_conj(q: Quaternion) -> Quaternion:
    return np.array([q[0], -q[1], -q[2], -q[3]])
