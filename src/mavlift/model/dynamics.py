"""Well-posed forward dynamics of eq. (1), the closed-form structure, and the energies (10).

The appendix's M_c is exactly ``D0 + m3 J^T J`` with ``D0 = diag(m1, m1, m2, m2, 0, 0, 0)`` and J = dp/dq
the Jacobian of the payload point

    p_y = (y1 + l1 sin th1 + y2 - l2 sin th2)/2 + l3 sin th3
    p_z = (z1 + z2 - l1 cos th1 - l2 cos th2)/2 - l3 cos th3,

and ``V_c q_dot = m3 J^T (J_dot q_dot)``. M_c is singular, so the model regularises the angle block with
``eps * diag(m_c55, m_c66, m_c77)`` (docs/model.md). Then ``M = D + m3 J^T J`` with D diagonal and positive,
and the Woodbury identity solves ``M q_ddot = b`` through one 2x2 system:

    q_ddot = D^-1 b - D^-1 J^T S^-1 J D^-1 b,    S = I/m3 + J D^-1 J^T.

The kernels below are scalar code compiled by numba (``mavlift._jit``); the numpy wrappers batch them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from mavlift._jit import njit
from mavlift.model.params import N_Q, N_X, PARAMS, FloatArray, PlantParams

# Offsets of the packed parameter array (PlantParams.as_array), from its table; numba compiles them in.
P_M1, P_M2, P_M3, P_L1, P_L2, P_L3, P_G, P_EPS = (PARAMS.M1, PARAMS.M2, PARAMS.M3, PARAMS.L1, PARAMS.L2, PARAMS.L3,
                                                  PARAMS.G, PARAMS.EPS)  # fmt: skip


@njit
def qddot_kernel(x: FloatArray, U: FloatArray, prm: FloatArray, out: FloatArray) -> None:
    """q_ddot = M(q)^-1 (U - V_c q_dot - G) for one state, written into ``out`` (7,).

    ``x`` = [q, q_dot] (14,), ``U`` the generalised force (7,) of eq. (1) (u1..u4 plus any disturbance on
    the angle equations), ``prm`` the packed PlantParams.
    """
    qddot_supported_kernel(x, U, prm, False, False, out)


@njit
def qddot_supported_kernel(x: FloatArray, U: FloatArray, prm: FloatArray, held1: bool, held2: bool,
                           out: FloatArray) -> None:  # fmt: skip
    """As ``qddot_kernel``, with UAV i rigidly held (on its support, say) when ``held_i``.

    A held UAV acts as infinite inertia: its inverse mass is 0 in the Woodbury solve, so its coordinates
    do not accelerate, whatever U says, while the payload still swings below it. The support's reaction
    is whatever force that takes; it is not computed.
    """
    m1 = prm[P_M1]
    m2 = prm[P_M2]
    m3 = prm[P_M3]
    l1 = prm[P_L1]
    l2 = prm[P_L2]
    l3 = prm[P_L3]
    g = prm[P_G]
    eps = prm[P_EPS]
    th1 = x[4]
    th2 = x[5]
    th3 = x[6]
    d1 = x[11]
    d2 = x[12]
    d3 = x[13]
    C1 = math.cos(th1)
    S1 = math.sin(th1)
    C2 = math.cos(th2)
    S2 = math.sin(th2)
    C3 = math.cos(th3)
    S3 = math.sin(th3)
    # Rows of J = dp/dq; the position columns are the constant 1/2.
    jy4 = 0.5 * l1 * C1
    jy5 = -0.5 * l2 * C2
    jy6 = l3 * C3
    jz4 = 0.5 * l1 * S1
    jz5 = 0.5 * l2 * S2
    jz6 = l3 * S3
    # h = J_dot q_dot, the velocity-product part of the payload point's acceleration.
    hy = -0.5 * l1 * S1 * d1 * d1 + 0.5 * l2 * S2 * d2 * d2 - l3 * S3 * d3 * d3
    hz = 0.5 * l1 * C1 * d1 * d1 + 0.5 * l2 * C2 * d2 * d2 + l3 * C3 * d3 * d3
    # b = U - m3 J^T h - G, with G = m3 g (J_z on the angles only; the rest of the weight is in U).
    fy = -m3 * hy
    fz = -m3 * (hz + g)
    b0 = U[0] + 0.5 * fy
    b1 = U[1] + 0.5 * fz + 0.5 * m3 * g
    b2 = U[2] + 0.5 * fy
    b3 = U[3] + 0.5 * fz + 0.5 * m3 * g
    b4 = U[4] + jy4 * fy + jz4 * fz
    b5 = U[5] + jy5 * fy + jz5 * fz
    b6 = U[6] + jy6 * fy + jz6 * fz
    # D^-1
    i0 = 0.0 if held1 else 1.0 / m1
    i2 = 0.0 if held2 else 1.0 / m2
    i4 = 1.0 / (eps * m3 * l1 * l1 * 0.25)
    i5 = 1.0 / (eps * m3 * l2 * l2 * 0.25)
    i6 = 1.0 / (eps * m3 * l3 * l3)
    w0 = b0 * i0
    w1 = b1 * i0
    w2 = b2 * i2
    w3 = b3 * i2
    w4 = b4 * i4
    w5 = b5 * i5
    w6 = b6 * i6
    # r = J w
    ry = 0.5 * (w0 + w2) + jy4 * w4 + jy5 * w5 + jy6 * w6
    rz = 0.5 * (w1 + w3) + jz4 * w4 + jz5 * w5 + jz6 * w6
    # S = I/m3 + J D^-1 J^T
    s_yy = 1.0 / m3 + 0.25 * (i0 + i2) + jy4 * jy4 * i4 + jy5 * jy5 * i5 + jy6 * jy6 * i6
    s_zz = 1.0 / m3 + 0.25 * (i0 + i2) + jz4 * jz4 * i4 + jz5 * jz5 * i5 + jz6 * jz6 * i6
    s_yz = jy4 * jz4 * i4 + jy5 * jz5 * i5 + jy6 * jz6 * i6
    det = s_yy * s_zz - s_yz * s_yz
    ay = (s_zz * ry - s_yz * rz) / det
    az = (s_yy * rz - s_yz * ry) / det
    out[0] = w0 - i0 * 0.5 * ay
    out[1] = w1 - i0 * 0.5 * az
    out[2] = w2 - i2 * 0.5 * ay
    out[3] = w3 - i2 * 0.5 * az
    out[4] = w4 - i4 * (jy4 * ay + jz4 * az)
    out[5] = w5 - i5 * (jy5 * ay + jz5 * az)
    out[6] = w6 - i6 * (jy6 * ay + jz6 * az)


@njit
def _qddot_batch(x: FloatArray, U: FloatArray, prm: FloatArray, out: FloatArray) -> None:
    for k in range(x.shape[0]):
        qddot_kernel(x[k], U[k], prm, out[k])


def forward_dynamics(q: FloatArray, q_dot: FloatArray, U: FloatArray, p: PlantParams) -> FloatArray:
    """q_ddot (..., 7) of the regularised eq. (1) for states q, q_dot (..., 7) and forces U (..., 7)."""
    q = np.asarray(q, dtype=np.float64)
    q_dot = np.asarray(q_dot, dtype=np.float64)
    U = np.asarray(U, dtype=np.float64)
    shape = np.broadcast_shapes(q.shape, q_dot.shape, U.shape)
    x = np.concatenate([np.broadcast_to(q, shape), np.broadcast_to(q_dot, shape)], axis=-1).reshape(-1, N_X)
    Uf = np.ascontiguousarray(np.broadcast_to(U, shape).reshape(-1, N_Q))
    out = np.empty((x.shape[0], N_Q))
    _qddot_batch(np.ascontiguousarray(x), Uf, p.as_array(), out)
    return out.reshape(shape)


def payload_point(q: FloatArray, p: PlantParams) -> FloatArray:
    """The payload point (p_y, p_z) [m] whose kinetic and potential energy make the model, (..., 2)."""
    q = np.asarray(q, dtype=np.float64)
    y1, z1, y2, z2, th1, th2, th3 = (q[..., i] for i in range(7))
    py = (y1 + p.l1 * np.sin(th1) + y2 - p.l2 * np.sin(th2)) / 2 + p.l3 * np.sin(th3)
    pz = (z1 + z2 - p.l1 * np.cos(th1) - p.l2 * np.cos(th2)) / 2 - p.l3 * np.cos(th3)
    return np.stack([py, pz], axis=-1)


def payload_height_m(x: Sequence[float], p: PlantParams) -> float:
    """The payload's centre height [m] in the paper's plane from the state's leading [y1, z1, y2, z2, th1, th2, th3]
    (``payload_point``'s height, for one state in plain floats: cables taut; with the sensor's plumb angles while
    slack, an upper bound)."""
    z1, z2, th1, th2, th3 = x[1], x[3], x[4], x[5], x[6]
    return 0.5 * (z1 + z2 - p.l1 * math.cos(th1) - p.l2 * math.cos(th2)) - p.l3 * math.cos(th3)


def payload_jacobian(q: FloatArray, p: PlantParams) -> FloatArray:
    """J = dp/dq, (..., 2, 7)."""
    q = np.asarray(q, dtype=np.float64)
    th1, th2, th3 = q[..., 4], q[..., 5], q[..., 6]
    J = np.zeros((*q.shape[:-1], 2, 7))
    J[..., 0, 0] = J[..., 0, 2] = 0.5
    J[..., 1, 1] = J[..., 1, 3] = 0.5
    J[..., 0, 4] = 0.5 * p.l1 * np.cos(th1)
    J[..., 0, 5] = -0.5 * p.l2 * np.cos(th2)
    J[..., 0, 6] = p.l3 * np.cos(th3)
    J[..., 1, 4] = 0.5 * p.l1 * np.sin(th1)
    J[..., 1, 5] = 0.5 * p.l2 * np.sin(th2)
    J[..., 1, 6] = p.l3 * np.sin(th3)
    return J


def kinetic_energy(q: FloatArray, q_dot: FloatArray, p: PlantParams) -> FloatArray:
    """q_dot^T M q_dot / 2 [J] with the regularised M, in closed form, (...)."""
    q = np.asarray(q, dtype=np.float64)
    q_dot = np.asarray(q_dot, dtype=np.float64)
    v_p = np.einsum("...ij,...j->...i", payload_jacobian(q, p), q_dot)
    t_uav = 0.5 * p.m1 * (q_dot[..., 0] ** 2 + q_dot[..., 1] ** 2) + 0.5 * p.m2 * (
        q_dot[..., 2] ** 2 + q_dot[..., 3] ** 2
    )
    a = p.eps * p.m3 * np.array([p.l1**2 / 4, p.l2**2 / 4, p.l3**2])
    t_reg = 0.5 * np.sum(a * q_dot[..., 4:7] ** 2, axis=-1)
    return t_uav + 0.5 * p.m3 * np.sum(v_p**2, axis=-1) + t_reg


def swing_potential(q: FloatArray, p: PlantParams) -> FloatArray:
    """(m3 g l1/2)(1 - cos th1) + (m3 g l2/2)(1 - cos th2) + m3 g l3 (1 - cos th3) [J]: the angle terms of (10)."""
    q = np.asarray(q, dtype=np.float64)
    return (
        p.m3
        * p.g
        * (p.l1 / 2 * (1 - np.cos(q[..., 4])) + p.l2 / 2 * (1 - np.cos(q[..., 5])) + p.l3 * (1 - np.cos(q[..., 6])))
    )


def total_energy(q: FloatArray, q_dot: FloatArray, p: PlantParams) -> FloatArray:
    """Energy conserved by eq. (1) with U = 0 [J]: kinetic plus the swing potential (G = its gradient)."""
    return kinetic_energy(q, q_dot, p) + swing_potential(q, p)


def storage_function(q: FloatArray, q_dot: FloatArray, e: FloatArray, k_p: FloatArray, p: PlantParams) -> FloatArray:
    """Storage function V of eq. (10) [J], (...): total energy plus sum k_pi [e_i atan e_i - log(1+e_i^2)/2].

    ``e`` (..., 4) are the position errors e1..e4 [m], ``k_p`` (4,) the energy law's position gains.
    The kinetic term uses the regularised M, which keeps V_dot <= 0 exact for the regularised model because
    the added inertia is constant (docs/model.md).
    """
    e = np.asarray(e, dtype=np.float64)
    k_p = np.asarray(k_p, dtype=np.float64)
    shaping = np.sum(k_p * (e * np.arctan(e) - 0.5 * np.log1p(e**2)), axis=-1)
    return total_energy(q, q_dot, p) + shaping
