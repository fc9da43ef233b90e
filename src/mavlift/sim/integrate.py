"""The compiled closed-loop integrator: plant (1) + law + Remark 1 + limits, fixed-step RK4.

Default step 4 ms (``Scenario.dt_s``). The improved law's coordination term puts a real closed-loop
eigenvalue near -200 1/s (lambda dt = 0.8, well inside RK4's stability interval of 2.79) and the regularised
angle block has internal modes of 17 rad/s (eps = 1e-2). Measured against DOP853 at rtol 1e-11, positions
agree to 3e-9 m over the paper's three groups and all laws; energy drift with U = 0 over 100 s is < 5e-7
(docs/model.md).

The law is evaluated at every RK stage (a continuous-time controller, as in the paper) unless
``ctrl_every > 0``, in which case the command is computed every ``ctrl_every`` steps and held
(zero-order hold, as a sampled offboard loop would).
"""

from __future__ import annotations

import math

import numpy as np

from mavlift._jit import njit, njit_parallel, prange
from mavlift.control.kernels import law_kernel, remark1_kernel, thrust_to_u_kernel
from mavlift.model.dynamics import qddot_kernel
from mavlift.model.params import FloatArray
from mavlift.sim.disturbance import KIND_FORCE, KIND_KICK

STATUS_COMPLETE = 0
STATUS_NAN_STATE = 1
STATUS_ANGLE_LIMIT = 2

#: Columns of the command record: u_t (4), f1, f2, phi1, phi2, clip flags, a1, a2.
N_CMD = 11


@njit
def command_kernel(
    x: FloatArray,
    law_id: int,
    gains: FloatArray,
    target: FloatArray,
    prm: FloatArray,
    ctrl: FloatArray,
    lim: FloatArray,
    u_applied: FloatArray,
    rec: FloatArray,
) -> None:
    """Law -> Remark 1 (with the controller's nominal masses ``ctrl`` = [m1, m2, m3, g]) -> limits ->
    the force the real plant (``prm``) then receives, written into ``u_applied`` (4,); ``rec`` (N_CMD,)."""
    law_kernel(law_id, gains, x, target, rec)
    f1, f2, phi1, phi2, flags, a1, a2 = remark1_kernel(
        rec[0], rec[1], rec[2], rec[3], ctrl[0], ctrl[1], ctrl[2], ctrl[3], lim[0], lim[1], lim[2], lim[3]
    )
    rec[4] = f1
    rec[5] = f2
    rec[6] = phi1
    rec[7] = phi2
    rec[8] = flags
    rec[9] = a1
    rec[10] = a2
    thrust_to_u_kernel(f1, f2, phi1, phi2, prm[0], prm[1], prm[2], prm[6], u_applied)


@njit
def rhs_kernel(t_win: float, x: FloatArray, u4: FloatArray, dist: FloatArray, prm: FloatArray,
               U: FloatArray, qdd: FloatArray, out: FloatArray) -> None:  # fmt: skip
    """x_dot = [q_dot, q_ddot] with U = [u_t, 0, 0, 0] + the force disturbances active at ``t_win``.

    ``t_win`` only decides which disturbance windows are on. The RK4 loop passes the step's *start* time
    for all four stages, so a pulse whose edges lie on the step grid is constant over each step and is
    integrated to RK4's order. Checking each stage's own time instead delivers the pulse about dt/6
    early, a first-order error.
    """
    for i in range(4):
        U[i] = u4[i]
    for i in range(4, 7):
        U[i] = 0.0
    for r in range(dist.shape[0]):
        if dist[r, 0] == KIND_FORCE and dist[r, 1] <= t_win < dist[r, 2]:
            for i in range(7):
                U[i] += dist[r, 3 + i]
    qddot_kernel(x, U, prm, qdd)
    for i in range(7):
        out[i] = x[7 + i]
        out[7 + i] = qdd[i]


@njit
def run_kernel(
    x0: FloatArray,
    prm: FloatArray,
    ctrl: FloatArray,
    target: FloatArray,
    law_id: int,
    gains: FloatArray,
    lim: FloatArray,
    dist: FloatArray,
    dt: float,
    n_steps: int,
    out_every: int,
    ctrl_every: int,
    out_t: FloatArray,
    out_x: FloatArray,
    out_cmd: FloatArray,
) -> tuple[int, int]:
    """Integrate one closed loop for ``n_steps`` of ``dt`` seconds; record every ``out_every`` steps.

    Returns (status, number of samples written). Stops early on a non-finite state (NAN_STATE) or on an
    angle leaving (-pi/2, pi/2), where Assumption 1 and the model stop holding (ANGLE_LIMIT).
    """
    x = x0.copy()
    U = np.zeros(7)
    qdd = np.zeros(7)
    k1 = np.zeros(14)
    k2 = np.zeros(14)
    k3 = np.zeros(14)
    k4 = np.zeros(14)
    xs = np.zeros(14)
    u4 = np.zeros(4)
    rec = np.zeros(N_CMD)
    kicked = np.zeros(dist.shape[0], dtype=np.bool_)
    n_out = 0
    status = STATUS_COMPLETE
    continuous = ctrl_every <= 0
    half = 0.5 * dt
    for k in range(n_steps + 1):
        t = k * dt
        for r in range(dist.shape[0]):
            if dist[r, 0] == KIND_KICK and not kicked[r] and t >= dist[r, 1] - 1e-12:
                kicked[r] = True
                for i in range(7):
                    x[i] += dist[r, 3 + i]
        if continuous or k % ctrl_every == 0:
            command_kernel(x, law_id, gains, target, prm, ctrl, lim, u4, rec)
        if k % out_every == 0 and n_out < out_t.shape[0]:
            out_t[n_out] = t
            for i in range(14):
                out_x[n_out, i] = x[i]
            for i in range(N_CMD):
                out_cmd[n_out, i] = rec[i]
            n_out += 1
        bad = False
        for i in range(14):
            if not math.isfinite(x[i]):
                bad = True
        if bad:
            status = STATUS_NAN_STATE
            break
        if abs(x[4]) >= 0.5 * math.pi or abs(x[5]) >= 0.5 * math.pi or abs(x[6]) >= 0.5 * math.pi:
            status = STATUS_ANGLE_LIMIT
            break
        if k == n_steps:
            break
        # RK4; with a continuous law every stage re-evaluates the command at its own state.
        rhs_kernel(t, x, u4, dist, prm, U, qdd, k1)
        for i in range(14):
            xs[i] = x[i] + half * k1[i]
        if continuous:
            command_kernel(xs, law_id, gains, target, prm, ctrl, lim, u4, rec)
        rhs_kernel(t, xs, u4, dist, prm, U, qdd, k2)
        for i in range(14):
            xs[i] = x[i] + half * k2[i]
        if continuous:
            command_kernel(xs, law_id, gains, target, prm, ctrl, lim, u4, rec)
        rhs_kernel(t, xs, u4, dist, prm, U, qdd, k3)
        for i in range(14):
            xs[i] = x[i] + dt * k3[i]
        if continuous:
            command_kernel(xs, law_id, gains, target, prm, ctrl, lim, u4, rec)
        rhs_kernel(t, xs, u4, dist, prm, U, qdd, k4)
        for i in range(14):
            x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    return status, n_out


@njit_parallel
def run_batch_kernel(
    x0: FloatArray,
    prm: FloatArray,
    ctrl: FloatArray,
    target: FloatArray,
    law_id: np.ndarray,
    gains: FloatArray,
    lim: FloatArray,
    dist: FloatArray,
    dt: float,
    n_steps: int,
    out_every: int,
    ctrl_every: int,
    out_t: FloatArray,
    out_x: FloatArray,
    out_cmd: FloatArray,
    status: np.ndarray,
    n_written: np.ndarray,
) -> None:
    """``run_kernel`` over a leading batch axis of every per-scenario input, in parallel."""
    for b in prange(x0.shape[0]):
        s, n = run_kernel(
            x0[b], prm[b], ctrl[b], target[b], law_id[b], gains[b], lim[b], dist[b],
            dt, n_steps, out_every, ctrl_every, out_t[b], out_x[b], out_cmd[b],
        )  # fmt: skip
        status[b] = s
        n_written[b] = n
