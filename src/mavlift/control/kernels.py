"""Compiled kernels of the laws and of Remark 1, shared by the Python laws and the offline simulator.

One source of truth: ``EnergyLaw.update`` and the simulator's inner loop call the same functions.
Two shapes cover every law of the paper:

* ``LAW_ENERGY``: the improved law (13) with the coordination term (14). The basic law (12) is the same
  kernel with K = 0 and k_y = k_z = 0, which is exactly (12).
* ``LAW_LINEAR``: u_t = -K s with s = [e (4), e_dot (4), th (3), th_dot (3)] and K a 4x14 matrix: the PD
  baseline and the LQR baseline.

``LAW_NONE`` is the id of a law that has no kernel (a plain-Python law, docs/laws.md): the kernel writes NaN
for it, so a caller that forgot to run the law's own ``update`` sees it at once.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from mavlift._jit import njit
from mavlift.model.params import FloatArray

LAW_NONE = -1
LAW_ENERGY = 0
LAW_LINEAR = 1
#: Length of the packed gain vector every law fills (a 4x14 linear gain is the largest).
N_GAINS = 56

#: Bits of the clipping flags returned by Remark 1.
CLIP_F1 = 1
CLIP_F2 = 2
CLIP_TILT1 = 4
CLIP_TILT2 = 8


@njit
def law_kernel(law_id: int, gains: FloatArray, x: FloatArray, target: FloatArray, out: FloatArray) -> None:
    """u_t (4,) [N] into ``out`` for state x = [q, q_dot] (14,) and target [y1d, z1d, y2d, z2d] [m]."""
    if law_id == LAW_ENERGY:
        # gains = [k_p(4), k_d(4), k(4), k_y, k_y1, k_y2, k_z, k_z1, k_z2]
        s = x[11] * x[11] + x[12] * x[12] + x[13] * x[13]  # th1_dot^2 + th2_dot^2 + th3_dot^2
        ed1 = x[7]
        ed2 = x[8]
        ed3 = x[9]
        ed4 = x[10]
        k_y = gains[12]
        k_y1 = gains[13]
        k_y2 = gains[14]
        k_z = gains[15]
        k_z1 = gains[16]
        k_z2 = gains[17]
        # Coordination term u_c of (14).
        uc0 = k_y * k_y1 * math.atan(k_y1 * ed1 - k_y2 * ed3)
        uc1 = k_z * k_z1 * math.atan(k_z1 * ed2 - k_z2 * ed4)
        uc2 = k_y * k_y2 * math.atan(k_y2 * ed3 - k_y1 * ed1)
        uc3 = k_z * k_z2 * math.atan(k_z2 * ed4 - k_z1 * ed2)
        for i in range(4):
            e = x[i] - target[i]
            ed = x[7 + i]
            out[i] = -gains[i] * math.atan(e) - gains[4 + i] * math.atan(ed) - gains[8 + i] * math.atan(s * ed)
        out[0] -= uc0
        out[1] -= uc1
        out[2] -= uc2
        out[3] -= uc3
    elif law_id == LAW_LINEAR:
        for i in range(4):
            acc = 0.0
            for j in range(4):
                acc += gains[i * 14 + j] * (x[j] - target[j])
                acc += gains[i * 14 + 4 + j] * x[7 + j]
            for j in range(3):
                acc += gains[i * 14 + 8 + j] * x[4 + j]
                acc += gains[i * 14 + 11 + j] * x[11 + j]
            out[i] = -acc
    else:  # LAW_NONE: no compiled law
        for i in range(4):
            out[i] = math.nan


@njit
def law_kernel_rows(law_id: int, gains: FloatArray, x: FloatArray, target: FloatArray, out: FloatArray) -> None:
    """``law_kernel`` for every state row of x (n, 14) and every gain row of ``gains`` (m, G): row r of ``out``
    (n, 4 m) holds u_t (4,) [N] for gains 0, then for gains 1, ... (the law's terms, ``laws.term_gains``)."""
    u = np.empty(4)
    for r in range(x.shape[0]):
        for k in range(gains.shape[0]):
            law_kernel(law_id, gains[k], x[r], target, u)
            for j in range(4):
                out[r, 4 * k + j] = u[j]


@njit
def _clip(v: float, lo: float, hi: float) -> tuple[float, bool]:
    """v limited to [lo, hi], and whether it had to be."""
    if v > hi:
        return hi, True
    if v < lo:
        return lo, True
    return v, False


@njit
def remark1_kernel(
    u1: float,
    u2: float,
    u3: float,
    u4: float,
    m1: float,
    m2: float,
    m3: float,
    g: float,
    f_min: float,
    f_max1: float,
    f_max2: float,
    tilt_max: float,
) -> tuple[float, float, float, float, int, float, float]:
    """Remark 1: force command -> thrusts f1, f2 [N] and attitudes phi1d, phi2d [rad], limited.

    Returns (f1, f2, phi1, phi2, clip_flags, a1, a2) where a_i = u_{2i} + (m_i + m3/2) g is the vertical
    thrust component [N], the denominator of the atan2 that Remark 2 keeps positive. UAV 2's angle is
    mirrored: u1 = -f1 sin phi1 but u3 = +f2 sin phi2. Tilt beyond ``tilt_max`` is clipped at constant
    thrust magnitude; thrust is clipped to [f_min, f_max_i].
    """
    a1 = u2 + (m1 + 0.5 * m3) * g
    a2 = u4 + (m2 + 0.5 * m3) * g
    f1 = math.sqrt(u1 * u1 + a1 * a1)
    f2 = math.sqrt(u3 * u3 + a2 * a2)
    phi1 = math.atan2(-u1, a1)
    phi2 = math.atan2(u3, a2)
    f1, c1 = _clip(f1, f_min, f_max1)
    f2, c2 = _clip(f2, f_min, f_max2)
    phi1, c3 = _clip(phi1, -tilt_max, tilt_max)
    phi2, c4 = _clip(phi2, -tilt_max, tilt_max)
    flags = (CLIP_F1 if c1 else 0) | (CLIP_F2 if c2 else 0) | (CLIP_TILT1 if c3 else 0) | (CLIP_TILT2 if c4 else 0)
    return f1, f2, phi1, phi2, flags, a1, a2


@njit
def thrust_to_u_kernel(
    f1: float, f2: float, phi1: float, phi2: float, m1: float, m2: float, m3: float, g: float, out: FloatArray
) -> None:
    """The force components u1..u4 of eq. (1) [N] that thrusts f_i at attitudes phi_i produce."""
    out[0] = -f1 * math.sin(phi1)
    out[1] = f1 * math.cos(phi1) - (m1 + 0.5 * m3) * g
    out[2] = f2 * math.sin(phi2)
    out[3] = f2 * math.cos(phi2) - (m2 + 0.5 * m3) * g


def pack_energy(
    k_p: ArrayLike,
    k_d: ArrayLike,
    k: ArrayLike,
    k_y: tuple[float, float, float],
    k_z: tuple[float, float, float],
) -> FloatArray:
    """Packed gain vector of ``LAW_ENERGY``."""
    g = np.zeros(N_GAINS)
    g[0:4] = k_p
    g[4:8] = k_d
    g[8:12] = k
    g[12:15] = k_y
    g[15:18] = k_z
    return g


def pack_linear(K: FloatArray) -> FloatArray:
    """Packed gain vector of ``LAW_LINEAR`` from K (4, 14) acting on [e, e_dot, th, th_dot]."""
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (4, 14):
        raise ValueError(f"linear law gain must be 4x14, got {K.shape}")
    return K.reshape(-1).copy()
