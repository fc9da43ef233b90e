"""The paper's model exactly as printed: M_c(q), V_c(q, q_dot), G(q) (appendix and eq. (1)).

These are the transcription that tests hold against an independent Lagrangian derivation. They are
batched over leading axes: ``q`` of shape (..., 7) gives matrices of shape (..., 7, 7).
The forward dynamics (``dynamics.py``) uses the closed form M_c = diag(m1, m1, m2, m2, 0, 0, 0) + m3 J^T J
instead, which tests show to be the same matrix.
"""

from __future__ import annotations

import numpy as np

from mavlift.model.params import FloatArray, PlantParams


def _angles(q: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    q = np.asarray(q, dtype=np.float64)
    return q[..., 4], q[..., 5], q[..., 6]


def mass_matrix(q: FloatArray, p: PlantParams) -> FloatArray:
    """Inertia matrix M_c(q) of the appendix, (..., 7, 7). Singular (rank <= 6): see docs/model.md."""
    th1, th2, th3 = _angles(q)
    m1, m2, m3, l1, l2, l3 = p.m1, p.m2, p.m3, p.l1, p.l2, p.l3
    C1, S1, C2, S2, C3, S3 = np.cos(th1), np.sin(th1), np.cos(th2), np.sin(th2), np.cos(th3), np.sin(th3)
    M = np.zeros((*np.shape(th1), 7, 7))
    M[..., 0, 0] = M[..., 1, 1] = m1 + m3 / 4
    M[..., 2, 2] = M[..., 3, 3] = m2 + m3 / 4
    M[..., 4, 4] = m3 * l1**2 / 4
    M[..., 5, 5] = m3 * l2**2 / 4
    M[..., 6, 6] = m3 * l3**2
    # m_c21 = m_c32 = m_c41 = m_c43 = 0
    M[..., 2, 0] = M[..., 3, 1] = m3 / 4  # m_c31, m_c42
    M[..., 4, 0] = M[..., 4, 2] = m3 * l1 * C1 / 4  # m_c51, m_c53
    M[..., 4, 1] = M[..., 4, 3] = m3 * l1 * S1 / 4  # m_c52, m_c54
    M[..., 5, 0] = M[..., 5, 2] = -m3 * l2 * C2 / 4  # m_c61, m_c63
    M[..., 5, 1] = M[..., 5, 3] = m3 * l2 * S2 / 4  # m_c62, m_c64
    M[..., 5, 4] = -m3 * l1 * l2 * np.cos(th1 + th2) / 4  # m_c65
    M[..., 6, 0] = M[..., 6, 2] = m3 * l3 * C3 / 2  # m_c71, m_c73
    M[..., 6, 1] = M[..., 6, 3] = m3 * l3 * S3 / 2  # m_c72, m_c74
    M[..., 6, 4] = m3 * l1 * l3 * np.cos(th1 - th3) / 2  # m_c75
    M[..., 6, 5] = -m3 * l2 * l3 * np.cos(th2 + th3) / 2  # m_c76
    lower = np.tril(M, -1)
    return M + np.swapaxes(lower, -1, -2)  # the appendix calls M_c symmetric and prints its lower half


def coriolis_matrix(q: FloatArray, q_dot: FloatArray, p: PlantParams) -> FloatArray:
    """Centripetal-Coriolis matrix V_c(q, q_dot) of the appendix, (..., 7, 7); unlisted entries are 0."""
    th1, th2, th3 = _angles(q)
    q_dot = np.asarray(q_dot, dtype=np.float64)
    d1, d2, d3 = q_dot[..., 4], q_dot[..., 5], q_dot[..., 6]
    m3, l1, l2, l3 = p.m3, p.l1, p.l2, p.l3
    C1, S1, C2, S2, C3, S3 = np.cos(th1), np.sin(th1), np.cos(th2), np.sin(th2), np.cos(th3), np.sin(th3)
    V = np.zeros((*np.shape(th1), 7, 7))
    V[..., 0, 4] = V[..., 2, 4] = -m3 * l1 * S1 * d1 / 4  # v_c15, v_c35
    V[..., 0, 5] = V[..., 2, 5] = m3 * l2 * S2 * d2 / 4  # v_c16, v_c36
    V[..., 0, 6] = V[..., 2, 6] = -m3 * l3 * S3 * d3 / 2  # v_c17, v_c37
    V[..., 1, 4] = V[..., 3, 4] = m3 * l1 * C1 * d1 / 4  # v_c25, v_c45
    V[..., 1, 5] = V[..., 3, 5] = m3 * l2 * C2 * d2 / 4  # v_c26, v_c46
    V[..., 1, 6] = V[..., 3, 6] = m3 * l3 * C3 * d3 / 2  # v_c27, v_c47
    V[..., 4, 5] = m3 * l1 * l2 * np.sin(th1 + th2) * d2 / 4  # v_c56
    V[..., 5, 4] = m3 * l1 * l2 * np.sin(th1 + th2) * d1 / 4  # v_c65
    V[..., 4, 6] = m3 * l1 * l3 * np.sin(th1 - th3) * d3 / 2  # v_c57
    V[..., 6, 4] = -m3 * l1 * l3 * np.sin(th1 - th3) * d1 / 2  # v_c75
    V[..., 5, 6] = m3 * l2 * l3 * np.sin(th2 + th3) * d3 / 2  # v_c67
    V[..., 6, 5] = m3 * l2 * l3 * np.sin(th2 + th3) * d2 / 2  # v_c76
    return V


def gravity_vector(q: FloatArray, p: PlantParams) -> FloatArray:
    """Gravity vector G(q) of eq. (1), (..., 7). The UAVs' weight and half the payload's are in U instead."""
    th1, th2, th3 = _angles(q)
    G = np.zeros((*np.shape(th1), 7))
    G[..., 4] = p.m3 * p.g * p.l1 * np.sin(th1) / 2
    G[..., 5] = p.m3 * p.g * p.l2 * np.sin(th2) / 2
    G[..., 6] = p.m3 * p.g * p.l3 * np.sin(th3)
    return G


def regularised_mass_matrix(q: FloatArray, p: PlantParams) -> FloatArray:
    """M_c(q) + eps * diag(0, 0, 0, 0, m_c55, m_c66, m_c77): the well-posed inertia (docs/model.md)."""
    M = mass_matrix(q, p)
    reg = p.eps * np.array([p.m3 * p.l1**2 / 4, p.m3 * p.l2**2 / 4, p.m3 * p.l3**2])
    idx = np.arange(4, 7)
    M[..., idx, idx] += reg
    return M


def control_vector(u_t: FloatArray) -> FloatArray:
    """U = [u1 u2 u3 u4 0 0 0] of eq. (1) from the four force components u_t [N], batched (..., 4)."""
    u_t = np.asarray(u_t, dtype=np.float64)
    U = np.zeros((*u_t.shape[:-1], 7))
    U[..., :4] = u_t
    return U
