"""Where the 7-DOF model's cables are, and the force each one carries (docs/model.md, "Cable tensions").

The model (eq. (1), the appendix) is two point-mass UAVs and a point-mass payload m3 at the payload point p
(``dynamics.payload_point``) held by massless links: cable 1 from UAV 1 at (y1, z1) to its payload end
e1 = (y1 + l1 sin th1, z1 - l1 cos th1), cable 2 (measured the mirrored way) to e2 = (y2 - l2 sin th2,
z2 - l2 cos th2), and the payload point l3 from the ends' midpoint along th3. The printed M_c is
diag(m1, m1, m2, m2, 0, 0, 0) + m3 J^T J with J = dp/dq, whose position columns are 1/2: rows 1-4 of eq. (1) read

    m_i a_i = (thrust_i - m_i g e_z) - (m3 / 2) (p_ddot + g e_z),

so the load pulls each UAV with f_i = -(m3 / 2)(p_ddot + g e_z). The model does not log it; it is computed here
from the logged state: p_dot = J(q) q_dot exactly, p_ddot by differentiating p_dot over the logged times.
"""

from __future__ import annotations

import numpy as np

from mavlift.model.dynamics import payload_jacobian
from mavlift.model.params import FloatArray, PlantParams


def cable_directions(q: FloatArray) -> FloatArray:
    """Unit vectors (..., 2, 2) from each UAV along its cable toward the payload, (Y, Z) per cable."""
    q = np.asarray(q, dtype=np.float64)
    th1, th2 = q[..., 4], q[..., 5]
    c1 = np.stack([np.sin(th1), -np.cos(th1)], axis=-1)
    c2 = np.stack([-np.sin(th2), -np.cos(th2)], axis=-1)  # cable 2's angle is measured the mirrored way
    return np.stack([c1, c2], axis=-2)


def cable_ends(q: FloatArray, p: PlantParams) -> FloatArray:
    """The cables' payload ends e1, e2 (..., 2, 2) [m]: row i is (Y, Z) of cable i's lower end."""
    q = np.asarray(q, dtype=np.float64)
    uav = np.stack([q[..., 0:2], q[..., 2:4]], axis=-2)
    return uav + np.array([p.l1, p.l2])[:, None] * cable_directions(q)


def load_force_on_uavs(t_s: FloatArray, q: FloatArray, q_dot: FloatArray, p: PlantParams) -> FloatArray:
    """f_i = -(m3 / 2)(p_ddot + g e_z) [N], (n, 2): the force (Y, Z) the load exerts on each UAV (the same on both:
    each carries half of it by the model's construction). ``t_s`` (n,) strictly increasing, ``q``, ``q_dot`` (n, 7);
    p_ddot is the second-order finite difference of p_dot = J q_dot (exact for p_dot linear in time)."""
    t_s = np.asarray(t_s, dtype=np.float64)
    if len(t_s) < 2:
        raise ValueError("load_force_on_uavs: at least two samples are needed to differentiate p_dot")
    if np.any(np.diff(t_s) <= 0):
        raise ValueError("load_force_on_uavs: times must be strictly increasing")
    p_dot = np.einsum("nij,nj->ni", payload_jacobian(q, p), np.asarray(q_dot, dtype=np.float64))
    p_ddot = np.gradient(p_dot, t_s, axis=0, edge_order=2 if len(t_s) > 2 else 1)
    return -0.5 * p.m3 * (p_ddot + np.array([0.0, p.g]))


def cable_tensions(t_s: FloatArray, q: FloatArray, q_dot: FloatArray, p: PlantParams) -> FloatArray:
    """Tension T_i = f_i . c_i [N] of each cable, (n, 2), c_i the unit vector from UAV i along its cable: positive
    when the cable pulls the UAV toward the payload. Negative means the model's rigid link pushes, where a real
    cable would be slack. At rest T_i = m3 g / 2 (plumb cables: the model's only equilibrium)."""
    f = load_force_on_uavs(t_s, q, q_dot, p)
    return np.einsum("nj,nij->ni", f, cable_directions(q))


__all__ = ["cable_directions", "cable_ends", "cable_tensions", "load_force_on_uavs"]
