"""One plant right-hand side and one RK4 stepper, for the offline integrator and the emulator alike.

``plant_rhs`` is x_dot = [q_dot, q_ddot] of eq. (1) for a force command u_t (4,) [N], plus the external forces
(the emulator's wind and gust pulses, ``ext``; all zero offline) and the scenario's force disturbances, with
either vehicle optionally held by its support (``held``: the emulator's landed vehicles; never offline).

``rk4_stage`` is one stage of the classical RK4 step, so that a driver can give each stage its own command:
the offline integrator evaluates the law at every stage's state (a continuous-time controller) or holds it,
the emulator gives each stage the attitude its inner-loop lag has reached, and a plain-Python law
(``sim.pylaw``) is evaluated between stages from Python. The stage points and weights live only here.

Disturbance windows are judged at ``t_win``, the step's *start* time, for all four stages: a pulse whose edges
lie on the step grid is then constant over each step and integrated to RK4's order (checking each stage's
own time delivers it about dt/6 early, a first-order error). ``apply_kicks`` applies the angle kicks due by a
time, between steps.
"""

from __future__ import annotations

import math

import numpy as np

from mavlift._jit import njit
from mavlift.model.dynamics import qddot_supported_kernel
from mavlift.model.params import FloatArray
from mavlift.sim.disturbance import KIND_FORCE, KIND_KICK

#: Layout of the external-force vector ``ext``: wind (4) and gust force (4) on (y1, z1, y2, z2) [N], the gust's
#: start, period and duration [s].
E_WIND, E_GUST, E_GSTART, E_GPERIOD, E_GDUR = 0, 4, 8, 9, 10
N_EXT = 11

#: Stage times of RK4 as fractions of the step (the stage points are x + c dt k_prev).
RK4_C = (0.0, 0.5, 0.5, 1.0)


def no_external_forces() -> FloatArray:
    """An ``ext`` with no wind and a gust that is never on (duration 0): the offline integrator's."""
    ext = np.zeros(N_EXT)
    ext[E_GPERIOD] = 1.0
    return ext


def not_held() -> np.ndarray:
    """A ``held`` vector with both vehicles free."""
    return np.zeros(2, dtype=np.bool_)


@njit
def plant_rhs(t_win: float, x: FloatArray, u4: FloatArray, held: np.ndarray, prm: FloatArray, dist: FloatArray,
              ext: FloatArray, U: FloatArray, qdd: FloatArray, out: FloatArray) -> None:  # fmt: skip
    """x_dot = [q_dot, q_ddot] into ``out`` (14,) for x (14,) and the force command ``u4`` = u_t (4,) [N].

    U = [u_t, 0, 0, 0] + wind + the gust if on at ``t_win`` + the force disturbances on at ``t_win``
    (``t0 <= t_win < t1``); ``U``, ``qdd`` (7,) are scratch. A vehicle with ``held[i]`` does not accelerate.
    """
    for i in range(4):
        U[i] = u4[i] + ext[E_WIND + i]
    for i in range(4, 7):
        U[i] = 0.0
    g_rel = t_win - ext[E_GSTART]
    if g_rel >= 0.0 and g_rel - math.floor(g_rel / ext[E_GPERIOD]) * ext[E_GPERIOD] < ext[E_GDUR]:
        for i in range(4):
            U[i] += ext[E_GUST + i]
    for r in range(dist.shape[0]):
        if dist[r, 0] == KIND_FORCE and dist[r, 1] <= t_win < dist[r, 2]:
            for i in range(7):
                U[i] += dist[r, 3 + i]
    qddot_supported_kernel(x, U, prm, held[0], held[1], qdd)
    for i in range(7):
        out[i] = x[7 + i]
        out[7 + i] = qdd[i]


@njit
def rk4_stage(s: int, t_win: float, dt: float, x: FloatArray, xs: FloatArray, k: FloatArray, u4: FloatArray,
              held: np.ndarray, prm: FloatArray, dist: FloatArray, ext: FloatArray, U: FloatArray,
              qdd: FloatArray) -> None:  # fmt: skip
    """Stage ``s`` (0..3) of one RK4 step of ``dt`` [s] from x, with the command ``u4`` at this stage's point.

    ``xs`` holds the stage's point on entry (the driver sets ``xs = x`` before stage 0 and reads the command
    there); this stage's slope goes into ``k[s]`` (k is (4, 14)) and ``xs`` becomes the next stage's point.
    The last stage advances ``x`` in place, x += dt/6 (k0 + 2 k1 + 2 k2 + k3), and leaves ``xs = x``.
    """
    plant_rhs(t_win, xs, u4, held, prm, dist, ext, U, qdd, k[s])
    if s < 3:
        h = RK4_C[s + 1] * dt
        for i in range(14):
            xs[i] = x[i] + h * k[s, i]
    else:
        for i in range(14):
            x[i] += dt / 6.0 * (k[0, i] + 2.0 * k[1, i] + 2.0 * k[2, i] + k[3, i])
            xs[i] = x[i]


@njit
def apply_kicks(t: float, x: FloatArray, dist: FloatArray, kicked: np.ndarray) -> None:
    """Add every angle kick due by time ``t`` [s] (t >= t0, to 1e-12 s) and not yet applied to q, once."""
    for r in range(dist.shape[0]):
        if dist[r, 0] == KIND_KICK and not kicked[r] and t >= dist[r, 1] - 1e-12:
            kicked[r] = True
            for i in range(7):
                x[i] += dist[r, 3 + i]
