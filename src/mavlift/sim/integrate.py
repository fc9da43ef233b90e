"""The compiled closed-loop integrator: plant (1) + law + Remark 1 + limits, fixed-step RK4.

The plant's right-hand side and the RK4 stage are ``sim.stepper``'s, the emulator's too; this module is the
driver that gives every stage its command.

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
from mavlift.control.remarks import LIMITS
from mavlift.model.dynamics import P_G, P_M1, P_M2, P_M3
from mavlift.model.params import NOMINAL, FloatArray
from mavlift.sim.stepper import E_GPERIOD, N_EXT, RK4_C, apply_kicks, plant_rhs, rk4_finish, rk4_point

# Offsets of ``ctrl`` (PlantParams.nominal_array) and ``lim`` (ActuatorLimits.as_array), from their tables.
_C_M1, _C_M2, _C_M3, _C_G = NOMINAL.M1, NOMINAL.M2, NOMINAL.M3, NOMINAL.G
_F_MIN, _F_MAX1, _F_MAX2, _TILT_MAX = LIMITS.F_MIN, LIMITS.F_MAX1, LIMITS.F_MAX2, LIMITS.TILT_MAX

STATUS_COMPLETE = 0
STATUS_NAN_STATE = 1
STATUS_ANGLE_LIMIT = 2

#: Columns of the command record: u_t (4), f1, f2, phi1, phi2, clip flags, a1, a2.
N_CMD = 11


@njit
def actuate_kernel(prm: FloatArray, ctrl: FloatArray, lim: FloatArray, u_applied: FloatArray, rec: FloatArray) -> None:
    """The law's u_t in ``rec[0:4]`` -> Remark 1 (with the controller's nominal masses ``ctrl`` = [m1, m2, m3,
    g]) -> limits -> the force the real plant (``prm``) then receives, written into ``u_applied`` (4,); the
    rest of the command record ``rec`` (N_CMD,) gets Remark 1's output."""
    f1, f2, phi1, phi2, flags, a1, a2 = remark1_kernel(
        rec[0], rec[1], rec[2], rec[3], ctrl[_C_M1], ctrl[_C_M2], ctrl[_C_M3], ctrl[_C_G],
        lim[_F_MIN], lim[_F_MAX1], lim[_F_MAX2], lim[_TILT_MAX],
    )  # fmt: skip
    rec[4] = f1
    rec[5] = f2
    rec[6] = phi1
    rec[7] = phi2
    rec[8] = flags
    rec[9] = a1
    rec[10] = a2
    thrust_to_u_kernel(f1, f2, phi1, phi2, prm[P_M1], prm[P_M2], prm[P_M3], prm[P_G], u_applied)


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
    """The compiled law at x, then ``actuate_kernel``: ``u_applied`` (4,) and the command record ``rec``."""
    law_kernel(law_id, gains, x, target, rec)
    actuate_kernel(prm, ctrl, lim, u_applied, rec)


@njit
def record_and_check(k: int, t: float, x: FloatArray, rec: FloatArray, out_every: int, n_out: int,
                     out_t: FloatArray, out_x: FloatArray, out_cmd: FloatArray) -> tuple[int, int]:  # fmt: skip
    """Record sample ``n_out`` if step k is an output step, then judge x: (status, samples written)."""
    if k % out_every == 0 and n_out < out_t.shape[0]:
        out_t[n_out] = t
        for i in range(14):
            out_x[n_out, i] = x[i]
        for i in range(N_CMD):
            out_cmd[n_out, i] = rec[i]
        n_out += 1
    for i in range(14):
        if not math.isfinite(x[i]):
            return STATUS_NAN_STATE, n_out
    if abs(x[4]) >= 0.5 * math.pi or abs(x[5]) >= 0.5 * math.pi or abs(x[6]) >= 0.5 * math.pi:
        return STATUS_ANGLE_LIMIT, n_out
    return STATUS_COMPLETE, n_out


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
    k1, k2, k3, k4 = np.zeros(14), np.zeros(14), np.zeros(14), np.zeros(14)
    xs = np.zeros(14)
    u4 = np.zeros(4)
    rec = np.zeros(N_CMD)
    held = np.zeros(2, dtype=np.bool_)
    ext = np.zeros(N_EXT)
    ext[E_GPERIOD] = 1.0  # no wind, no gust offline (stepper.no_external_forces)
    kicked = np.zeros(dist.shape[0], dtype=np.bool_)
    n_out = 0
    status = STATUS_COMPLETE
    continuous = ctrl_every <= 0
    for k in range(n_steps + 1):
        t = k * dt
        apply_kicks(t, x, dist, kicked)
        if continuous or k % ctrl_every == 0:
            command_kernel(x, law_id, gains, target, prm, ctrl, lim, u4, rec)
        status, n_out = record_and_check(k, t, x, rec, out_every, n_out, out_t, out_x, out_cmd)
        if status != STATUS_COMPLETE or k == n_steps:
            break
        # RK4 (sim.stepper); with a continuous law every stage re-evaluates the command at its own state.
        plant_rhs(t, x, u4, held, prm, dist, ext, U, qdd, k1)
        rk4_point(x, k1, RK4_C[1] * dt, xs)
        if continuous:
            command_kernel(xs, law_id, gains, target, prm, ctrl, lim, u4, rec)
        plant_rhs(t, xs, u4, held, prm, dist, ext, U, qdd, k2)
        rk4_point(x, k2, RK4_C[2] * dt, xs)
        if continuous:
            command_kernel(xs, law_id, gains, target, prm, ctrl, lim, u4, rec)
        plant_rhs(t, xs, u4, held, prm, dist, ext, U, qdd, k3)
        rk4_point(x, k3, RK4_C[3] * dt, xs)
        if continuous:
            command_kernel(xs, law_id, gains, target, prm, ctrl, lim, u4, rec)
        plant_rhs(t, xs, u4, held, prm, dist, ext, U, qdd, k4)
        rk4_finish(x, k1, k2, k3, k4, dt)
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
