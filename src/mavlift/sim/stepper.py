"""One plant right-hand side and one RK4 stepper, for the offline integrator and the emulator alike.

``plant_rhs`` is x_dot = [q_dot, q_ddot] of eq. (1) for a force command u_t (4,) [N], plus the external forces
(the emulator's wind and gust pulses, ``ext``; all zero offline) and the scenario's force disturbances, with
either vehicle optionally held by its support (``held``: the emulator's landed vehicles; never offline).

The classical RK4 step is written once, as its stage points (``rk4_point`` with ``RK4_C``) and its final
combination (``rk4_finish``), so that a driver can give each stage its own command: the offline integrator
evaluates the law at every stage's state (a continuous-time controller) or holds it, the emulator gives each
stage the attitude its inner-loop lag has reached, and a plain-Python law (``sim.pylaw``) is evaluated
between stages from Python (``rk4_stage``). The stage points and weights live only here.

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
    if ext[E_GDUR] > 0.0:  # no gust (offline): no modulo per stage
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
def rk4_point(x: FloatArray, k: FloatArray, h: float, xs: FloatArray) -> None:
    """The next stage's point xs = x + h k, h = c dt with c from ``RK4_C``."""
    for i in range(14):
        xs[i] = x[i] + h * k[i]


@njit
def rk4_finish(x: FloatArray, k1: FloatArray, k2: FloatArray, k3: FloatArray, k4: FloatArray, dt: float) -> None:
    """The step itself: x += dt/6 (k1 + 2 k2 + 2 k3 + k4), in place."""
    for i in range(14):
        x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@njit
def rk4_stage(s: int, t_win: float, dt: float, x: FloatArray, xs: FloatArray, k1: FloatArray, k2: FloatArray,
              k3: FloatArray, k4: FloatArray, u4: FloatArray, held: np.ndarray, prm: FloatArray, dist: FloatArray,
              ext: FloatArray, U: FloatArray, qdd: FloatArray) -> None:  # fmt: skip
    """Stage ``s`` (0..3) of one RK4 step, for a driver that must act between stages (a Python law).

    ``xs`` holds the stage's point on entry (``xs = x`` before stage 0); the stage's slope goes into k1 .. k4,
    ``xs`` becomes the next stage's point, and the last stage advances ``x`` (and leaves ``xs = x``). The
    compiled drivers (``integrate.run_kernel``, the emulator's ``step_kernel``) write the same four stages
    out in line with ``plant_rhs``, ``rk4_point`` and ``rk4_finish``: a stage loop with a branch per stage
    measured 1.5x slower in the emulator.
    """
    if s == 0:
        plant_rhs(t_win, xs, u4, held, prm, dist, ext, U, qdd, k1)
        rk4_point(x, k1, RK4_C[1] * dt, xs)
    elif s == 1:
        plant_rhs(t_win, xs, u4, held, prm, dist, ext, U, qdd, k2)
        rk4_point(x, k2, RK4_C[2] * dt, xs)
    elif s == 2:
        plant_rhs(t_win, xs, u4, held, prm, dist, ext, U, qdd, k3)
        rk4_point(x, k3, RK4_C[3] * dt, xs)
    else:
        plant_rhs(t_win, xs, u4, held, prm, dist, ext, U, qdd, k4)
        rk4_finish(x, k1, k2, k3, k4, dt)
        for i in range(14):
            xs[i] = x[i]


@njit
def apply_kicks(t: float, x: FloatArray, dist: FloatArray, kicked: np.ndarray) -> None:
    """Add every angle kick due by time ``t`` [s] (t >= t0, to 1e-12 s) and not yet applied to q, once."""
    for r in range(dist.shape[0]):
        if dist[r, 0] == KIND_KICK and not kicked[r] and t >= dist[r, 1] - 1e-12:
            kicked[r] = True
            for i in range(7):
                x[i] += dist[r, 3 + i]
