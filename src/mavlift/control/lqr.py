"""LQR baseline (paper §4): designed with scipy's CARE on a per-UAV reduced linear model.

The paper prints the gains but not the model they came from. These reproduce them (to < 0.5 %): for UAV i,
state x = [e_y, e_y_dot, e_z, e_z_dot, th, th_dot] and input [u_y, u_z];

* horizontally a cart of mass m_i carrying a pendulum of mass m3/2 on a cable of length l_i, linearised
  about hanging straight down (th measured so the bob sits at y_i + l_i sin th);
* vertically a double integrator of mass m_i + m3/2 (the UAV with its half of the payload).

UAV 1 feeds back th1; UAV 2 feeds back -th2, because cable 2's angle is measured the mirrored way
(its payload end sits at y2 - l2 sin th2). See docs/model.md.
"""

from __future__ import annotations

import numpy as np

from mavlift.control.gains import LQRGains, LQRWeights
from mavlift.model.params import FloatArray, PlantParams


def reduced_model(m_uav: float, m3: float, l_cable: float, g: float) -> tuple[FloatArray, FloatArray]:
    """(A, B) of one UAV's reduced model, A (6, 6), B (6, 2)."""
    M = m_uav
    m = m3 / 2
    A = np.zeros((6, 6))
    B = np.zeros((6, 2))
    # Cart-pendulum: (M + m) y'' + m l th'' = u_y ;  m l y'' + m l^2 th'' + m g l th = 0
    A[0, 1] = 1.0
    A[1, 4] = m * g / M
    B[1, 0] = 1.0 / M
    A[4, 5] = 1.0
    A[5, 4] = -(M + m) * g / (M * l_cable)
    B[5, 0] = -1.0 / (M * l_cable)
    # Vertical double integrator with the UAV's half of the payload.
    A[2, 3] = 1.0
    B[3, 1] = 1.0 / (M + m)
    return A, B


def lqr_gain(A: FloatArray, B: FloatArray, Q: FloatArray, R: FloatArray) -> FloatArray:
    """K = R^-1 B^T P with P the stabilising solution of the continuous algebraic Riccati equation."""
    import scipy.linalg  # here, not at the top: scipy costs every CLI start 0.4 s, and most never design an LQR

    P = scipy.linalg.solve_continuous_are(A, B, Q, R)
    return np.linalg.solve(R, B.T @ P)


def design_lqr(p: PlantParams, w: LQRWeights) -> LQRGains:
    """LQR gains for both UAVs from nominal parameters ``p`` and the paper's weights."""
    Q = np.diag(w.Q)
    R = np.diag(w.R)
    k1 = lqr_gain(*reduced_model(p.m1, p.m3, p.l1, p.g), Q, R)
    k2 = lqr_gain(*reduced_model(p.m2, p.m3, p.l2, p.g), Q, R)
    return LQRGains(k_uav1=k1, k_uav2=k2)


def linear_gain_matrix(gains: LQRGains) -> FloatArray:
    """The 4x14 gain on s = [e1..e4, e1_dot..e4_dot, th1..th3, th1_dot..th3_dot] (u_t = -K s)."""
    K = np.zeros((4, 14))
    # Reduced-state column -> index in s, for UAV 1 (axes e1, e2; angle th1) and UAV 2 (e3, e4; -th2).
    cols1 = [0, 4, 1, 5, 8, 11]
    cols2 = [2, 6, 3, 7, 9, 12]
    sign2 = np.array([1, 1, 1, 1, -1, -1], dtype=np.float64)
    for row_in, row_out in ((0, 0), (1, 1)):
        K[row_out, cols1] = gains.k_uav1[row_in]
    for row_in, row_out in ((0, 2), (1, 3)):
        K[row_out, cols2] = gains.k_uav2[row_in] * sign2
    return K
