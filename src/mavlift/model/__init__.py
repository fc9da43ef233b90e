"""The paper's 7-DOF model (§2 and the appendix) and its well-posed version."""

from mavlift.model.dynamics import (
    forward_dynamics,
    kinetic_energy,
    payload_jacobian,
    payload_point,
    qddot_kernel,
    qddot_supported_kernel,
    storage_function,
    swing_potential,
    total_energy,
)
from mavlift.model.matrices import (
    control_vector,
    coriolis_matrix,
    gravity_vector,
    mass_matrix,
    regularised_mass_matrix,
)
from mavlift.model.params import N_Q, N_X, Q_NAMES, FloatArray, PlantParams, State

__all__ = [
    "N_Q",
    "N_X",
    "Q_NAMES",
    "FloatArray",
    "PlantParams",
    "State",
    "control_vector",
    "coriolis_matrix",
    "forward_dynamics",
    "gravity_vector",
    "kinetic_energy",
    "mass_matrix",
    "payload_jacobian",
    "payload_point",
    "qddot_kernel",
    "qddot_supported_kernel",
    "regularised_mass_matrix",
    "storage_function",
    "swing_potential",
    "total_energy",
]
