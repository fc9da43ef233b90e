"""PX4's 10016 "Generic Iris Quadrotor SITL" airframe as a rigid body with four rotors.

Sources (docs/plant3d.md):
* rotor positions and yaw-moment coefficients: the airframe's CA_ROTOR{0..3}_{PX,PY,KM} (body FRD, metres;
  KM is PX4's moment coefficient, yaw torque / thrust [m], positive for a counter-clockwise rotor);
* mass 1.5 kg and inertia diag(0.029125, 0.029125, 0.055225) kg m^2, the motor constant 5.84e-6 N/(rad/s)^2,
  the maximum rotor speed 1100 rad/s and the motor time constants 0.0125 s up / 0.025 s down: the Gazebo Classic
  Iris model (PX4-SITL_gazebo-classic ``models/iris/iris.sdf``), the simulator airframe 10016 was set up for.

The ESC maps PX4's normalised motor command u in [0, 1] to a rotor speed command omega_max * sqrt(u), so thrust
is linear in u, as PX4's control allocation assumes at its default THR_MDL_FAC = 0. Then the hover command is
m g / (4 k_f omega_max^2) = 1.5 * 9.80665 / 28.26 = 0.52 for the bare Iris, next to PX4's default
MPC_THR_HOVER = 0.5 (its hover-thrust estimator learns the rest).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mavlift.model.params import FloatArray

G_M_S2 = 9.80665  # CONSTANTS_ONE_G, PX4's gravity


def _ro(a: list[list[float]] | list[float]) -> FloatArray:
    v = np.array(a, dtype=np.float64)
    v.flags.writeable = False
    return v


@dataclass(frozen=True)
class IrisParams:
    """One quadrotor: rigid body, rotor geometry (FRD, from CA_ROTOR*) and motors.

    Attributes
    ----------
    mass_kg, inertia_kg_m2 : body mass and principal inertia (FRD x, y, z) [kg, kg m^2].
    rotor_pos_frd_m : (4, 3) rotor positions in body FRD [m] (CA_ROTORi_PX, PY, PZ = 0).
    rotor_km_m : (4,) CA_ROTORi_KM: yaw torque about body z (FRD) = KM * thrust [m].
    k_f : thrust constant, thrust = k_f omega^2 [N/(rad/s)^2].
    omega_max_rad_s : rotor speed at u = 1 [rad/s].
    tau_up_s, tau_down_s : first-order motor lag, spinning up / down [s].
    """

    mass_kg: float = 1.5
    inertia_kg_m2: FloatArray = field(default_factory=lambda: _ro([0.029125, 0.029125, 0.055225]))
    rotor_pos_frd_m: FloatArray = field(
        default_factory=lambda: _ro(
            [[0.1515, 0.245, 0.0], [-0.1515, -0.1875, 0.0], [0.1515, -0.245, 0.0], [-0.1515, 0.1875, 0.0]]
        )
    )
    rotor_km_m: FloatArray = field(default_factory=lambda: _ro([0.05, 0.05, -0.05, -0.05]))
    k_f: float = 5.84e-6
    omega_max_rad_s: float = 1100.0
    tau_up_s: float = 0.0125
    tau_down_s: float = 0.025

    def __post_init__(self) -> None:
        for name in ("mass_kg", "k_f", "omega_max_rad_s", "tau_up_s", "tau_down_s"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"iris.{name}: must be a positive finite number, got {v!r}")
        for name, shape in (("inertia_kg_m2", (3,)), ("rotor_pos_frd_m", (4, 3)), ("rotor_km_m", (4,))):
            a = np.array(getattr(self, name), dtype=np.float64)
            if a.shape != shape or not np.all(np.isfinite(a)):
                raise ValueError(f"iris.{name}: must be finite with shape {shape}, got {a.shape}")
            a.flags.writeable = False
            object.__setattr__(self, name, a)
        if np.any(self.inertia_kg_m2 <= 0):
            raise ValueError("iris.inertia_kg_m2: must be positive")

    @property
    def rotor_max_thrust_n(self) -> float:
        """Thrust of one rotor at u = 1 [N]."""
        return self.k_f * self.omega_max_rad_s**2

    @property
    def max_thrust_n(self) -> float:
        """All four rotors at u = 1 [N] (the vehicle's ``max_thrust_n`` in a mavlift config)."""
        return 4.0 * self.rotor_max_thrust_n

    def hover_command(self, carried_kg: float = 0.0, g: float = G_M_S2) -> float:
        """The motor command u (all four equal) that holds the airframe plus ``carried_kg`` at rest."""
        return (self.mass_kg + carried_kg) * g / self.max_thrust_n


def omega_command(u: FloatArray, p: IrisParams) -> FloatArray:
    """ESC: rotor speed command [rad/s] for motor commands u (clipped to [0, 1]); thrust linear in u."""
    return p.omega_max_rad_s * np.sqrt(np.clip(u, 0.0, 1.0))


def motor_step(omega: FloatArray, omega_cmd: FloatArray, dt_s: float, p: IrisParams) -> FloatArray:
    """One exact step of the first-order motor lag (separate time constants up and down) [rad/s]."""
    tau = np.where(omega_cmd >= omega, p.tau_up_s, p.tau_down_s)
    return omega_cmd + (omega - omega_cmd) * np.exp(-dt_s / tau)


def rotor_wrench_frd(omega: FloatArray, p: IrisParams) -> tuple[FloatArray, FloatArray]:
    """(force, torque) on the body in FRD [N, N m] of four rotors at speeds omega [rad/s].

    Each rotor pushes along -z (FRD) with T = k_f omega^2 at its position r; torque r x (0, 0, -T) plus the
    drag reaction KM * T about z, the model of PX4's ActuatorEffectivenessRotors.
    """
    thrust = p.k_f * np.square(omega)
    force = np.array([0.0, 0.0, -float(np.sum(thrust))])
    r = p.rotor_pos_frd_m
    torque = np.array(
        [float(np.sum(-r[:, 1] * thrust)), float(np.sum(r[:, 0] * thrust)), float(np.sum(p.rotor_km_m * thrust))]
    )
    return force, torque
