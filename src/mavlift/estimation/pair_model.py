"""The planar pair's constrained dynamics as the swing observer's compiled kernels (docs/observer.md): the state's
layout, the seven-equation solve of the pair with both cables taut, and the filter's prediction and measurement
Jacobians by finite differences, each one kernel (numba) so an update costs a fraction of a millisecond."""

from __future__ import annotations

import math

import numpy as np

from mavlift._jit import njit
from mavlift.model.params import FloatArray

#: State indices: the angles [rad], vehicle 1's velocity [m/s], the angles' rates [rad/s], the position bias [m],
#: each vehicle's thrust-axis tilt error in the plane [rad] (its attitude estimate's, docs/observer.md).
TH1, TH2, TH3, V1Y, V1Z, W1, W2, W3, BY, BZ, D1, D2 = range(12)
N_STATE = 12


@njit
def pair_solve(th1: float, th2: float, th3: float, w1: float, w2: float, w3: float, v1y: float, v1z: float,
               u1y: float, u1z: float, u2y: float, u2z: float, m1: float, m2: float, m3: float, l0: float, l1: float,
               l2: float, l3: float, g: float, c: float, i3: float) -> FloatArray:  # fmt: skip
    """The kernel of ``pair_accelerations`` on scalars (compiled): [a1y, a1z, th1dd, th2dd, th3dd, T1, T2]."""
    s1, c1, s2, c2, s3, c3 = math.sin(th1), math.cos(th1), math.sin(th2), math.cos(th2), math.sin(th3), math.cos(th3)
    d1y, d1z, t1y, t1z = s1, -c1, c1, s1  # cable 1 toward the payload, and d d1 / d th1
    d2y, d2z, t2y, t2z = -s2, -c2, -c2, s2  # cable 2 toward the payload, and d d2 / d th2
    e3y, e3z, e3py, e3pz = c3, s3, -s3, c3  # the payload's axis (end 1 -> end 2), and d / d th3
    n3y, n3z, n3py, n3pz = s3, -c3, c3, s3  # the attachments' midpoint -> centre, and d / d th3
    # velocities (for drag): vehicle 2's hook and the payload's centre
    e1dy, e1dz = v1y + l1 * t1y * w1, v1z + l1 * t1z * w1
    v2y, v2z = e1dy + l0 * e3py * w3 - l2 * t2y * w2, e1dz + l0 * e3pz * w3 - l2 * t2z * w2
    vcy = e1dy + (0.5 * l0 * e3py + l3 * n3py) * w3
    vcz = e1dz + (0.5 * l0 * e3pz + l3 * n3pz) * w3
    # Accelerations as (rows) @ [a1y, a1z, th1dd, th2dd, th3dd] + velocity terms (d d_j / d th_j = t_j, d t_j / d th_j
    # = -d_j, likewise for e3, n3): e1dd = a1 + l1 (t1 th1dd - d1 w1^2), e2dd = e1dd + l0 (e3p th3dd - e3 w3^2),
    # h2dd = e2dd - l2 (t2 th2dd - d2 w2^2), cdd = e1dd + (l0/2 e3p + l3 n3p) th3dd - (l0/2 e3 + l3 n3) w3^2.
    k_h2y = -l1 * d1y * w1 * w1 - l0 * e3y * w3 * w3 + l2 * d2y * w2 * w2
    k_h2z = -l1 * d1z * w1 * w1 - l0 * e3z * w3 * w3 + l2 * d2z * w2 * w2
    k_cy = -l1 * d1y * w1 * w1 - (0.5 * l0 * e3y + l3 * n3y) * w3 * w3
    k_cz = -l1 * d1z * w1 * w1 - (0.5 * l0 * e3z + l3 * n3z) * w3 * w3
    A = np.zeros((7, 7))
    b = np.zeros(7)
    # vehicle 1: m1 a1 - T1 d1 = u1 + m1 g - c v1
    A[0, 0] = m1
    A[1, 1] = m1
    A[0, 5] = -d1y
    A[1, 5] = -d1z
    b[0] = u1y - c * v1y
    b[1] = u1z - m1 * g - c * v1z
    # vehicle 2: m2 (J_h2 z + k_h2) - T2 d2 = u2 + m2 g - c v2, J_h2 = [I, l1 t1, -l2 t2, l0 e3p]
    A[2, 0] = m2
    A[3, 1] = m2
    A[2, 2], A[3, 2] = m2 * l1 * t1y, m2 * l1 * t1z
    A[2, 3], A[3, 3] = -m2 * l2 * t2y, -m2 * l2 * t2z
    A[2, 4], A[3, 4] = m2 * l0 * e3py, m2 * l0 * e3pz
    A[2, 6], A[3, 6] = -d2y, -d2z
    b[2] = u2y - c * v2y - m2 * k_h2y
    b[3] = u2z - m2 * g - c * v2z - m2 * k_h2z
    # payload: m3 (J_c z + k_c) + T1 d1 + T2 d2 = m3 g - c vc, J_c = [I, l1 t1, 0, l0/2 e3p + l3 n3p]
    A[4, 0] = m3
    A[5, 1] = m3
    A[4, 2], A[5, 2] = m3 * l1 * t1y, m3 * l1 * t1z
    A[4, 4], A[5, 4] = m3 * (0.5 * l0 * e3py + l3 * n3py), m3 * (0.5 * l0 * e3pz + l3 * n3pz)
    A[4, 5], A[5, 5] = d1y, d1z
    A[4, 6], A[5, 6] = d2y, d2z
    b[4] = -c * vcy - m3 * k_cy
    b[5] = -m3 * g - c * vcz - m3 * k_cz
    # rotation: I3 th3dd - torque(T1, T2) = 0, the torque linear in the tensions (geometry.payload_torque: the
    # payload feels -d_j T_j at r_j = l3 (-s3, c3) -/+ (l0 / 2)(c3, s3) from its centre)
    A[6, 4] = i3
    A[6, 5] = -((l3 * d1y + 0.5 * l0 * d1z) * c3 + (l3 * d1z - 0.5 * l0 * d1y) * s3)
    A[6, 6] = -((l3 * d2y - 0.5 * l0 * d2z) * c3 + (l3 * d2z + 0.5 * l0 * d2y) * s3)
    return np.linalg.solve(A, b)


@njit
def _k_solve(x: FloatArray, u: FloatArray, pp: FloatArray) -> FloatArray:
    """``pair_solve`` at state ``x`` with the rotor forces ``u`` = (u1y, u1z, u2y, u2z) [N] turned by each vehicle's
    thrust-axis tilt error d_i (small angle): the rotors push along the true thrust axis, the estimate's turned."""
    d1, d2 = x[D1], x[D2]
    return pair_solve(x[TH1], x[TH2], x[TH3], x[W1], x[W2], x[W3], x[V1Y], x[V1Z], u[0] - d1 * u[1], u[1] + d1 * u[0],
                      u[2] - d2 * u[3], u[3] + d2 * u[2], pp[0], pp[1], pp[2], pp[3], pp[4], pp[5], pp[6], pp[7],
                      pp[8], pp[9])  # fmt: skip


@njit
def _k_derivative(x: FloatArray, u: FloatArray, pp: FloatArray) -> FloatArray:
    z = _k_solve(x, u, pp)
    dx = np.zeros(N_STATE)
    dx[TH1], dx[TH2], dx[TH3] = x[W1], x[W2], x[W3]
    dx[V1Y], dx[V1Z] = z[0], z[1]
    dx[W1], dx[W2], dx[W3] = z[2], z[3], z[4]
    return dx


@njit
def _k_step(x: FloatArray, u: FloatArray, dt: float, pp: FloatArray) -> FloatArray:
    """One midpoint (RK2) step of the pair's dynamics; the biases are constant."""
    k1 = _k_derivative(x, u, pp)
    return x + dt * _k_derivative(x + 0.5 * dt * k1, u, pp)


@njit
def _k_measure(x: FloatArray, u: FloatArray, pp: FloatArray) -> FloatArray:
    """h(x): the pulls the IMUs feel besides the rotors (cable + drag) F1 (2), F2 (2), vehicle 1's velocity (2),
    the loop closure h2 - h1 (2) and its rate (2) (``geometry.loop_closure`` and its Jacobian, ``cable_pull``). The
    pulls are measured against the rotors' force from the attitude estimate (``u``), so they carry the part of the
    rotors' force the tilt errors turn away from it."""
    th1, th2, th3 = x[TH1], x[TH2], x[TH3]
    l0, l1, l2, c = pp[3], pp[4], pp[5], pp[8]
    z = _k_solve(x, u, pp)
    ten1, ten2 = z[5], z[6]
    s1, c1, s2, c2, s3, c3 = math.sin(th1), math.cos(th1), math.sin(th2), math.cos(th2), math.sin(th3), math.cos(th3)
    ly = l1 * s1 + l0 * c3 + l2 * s2
    lz = -l1 * c1 + l0 * s3 + l2 * c2
    vy = l1 * c1 * x[W1] + l2 * c2 * x[W2] - l0 * s3 * x[W3]
    vz = l1 * s1 * x[W1] - l2 * s2 * x[W2] + l0 * c3 * x[W3]
    v1y, v1z = x[V1Y], x[V1Z]
    d1, d2 = x[D1], x[D2]
    h = np.empty(10)
    h[0] = ten1 * s1 - c * v1y - d1 * u[1]
    h[1] = -ten1 * c1 - c * v1z + d1 * u[0]
    h[2] = -ten2 * s2 - c * (v1y + vy) - d2 * u[3]
    h[3] = -ten2 * c2 - c * (v1z + vz) + d2 * u[2]
    h[4], h[5] = v1y, v1z
    h[6], h[7] = ly + x[BY], lz + x[BZ]
    h[8], h[9] = vy, vz
    return h


@njit
def _k_predict(x: FloatArray, u: FloatArray, dt: float, pp: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The state one step on and d(step)/dx by forward differences over the model's states (the biases BY, BZ
    carried as they are)."""
    x1 = _k_step(x, u, dt, pp)
    F = np.eye(N_STATE)
    hd = 1e-6
    for k in range(N_STATE):
        if k in (BY, BZ):
            continue
        xp = x.copy()
        xp[k] += hd
        F[:, k] = (_k_step(xp, u, dt, pp) - x1) / hd
    return x1, F


@njit
def _k_observe(x: FloatArray, u: FloatArray, pp: FloatArray) -> tuple[FloatArray, FloatArray]:
    """h(x) and dh/dx by forward differences over the model's states, exact (1) for the biases."""
    h0 = _k_measure(x, u, pp)
    H = np.zeros((10, N_STATE))
    hd = 1e-6
    for k in range(N_STATE):
        if k in (BY, BZ):
            continue
        xp = x.copy()
        xp[k] += hd
        H[:, k] = (_k_measure(xp, u, pp) - h0) / hd
    H[6, BY] = 1.0
    H[7, BZ] = 1.0
    return h0, H
