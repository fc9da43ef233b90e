"""The emulator's compiled physics step (``sim_plant.plant``'s kernels): each vehicle's inner attitude lag, the
support and its release, the plastic touchdown, and RK4 over mavlift's one plant right-hand side
(``mavlift.sim.stepper``). ``sim_plant.plant`` (docs/emulator_physics.md) says what they model and why.
"""

from __future__ import annotations

import math

import numpy as np

from mavlift._jit import njit
from mavlift.control.kernels import thrust_to_u_kernel
from mavlift.model.dynamics import P_G, qddot_supported_kernel
from mavlift.model.params import FloatArray
from mavlift.sim.stepper import RK4_C, apply_kicks, plant_rhs, rk4_finish, rk4_point

#: Kernel status codes.
STEP_OK = 0
STEP_NONFINITE = 1

# Columns of the per-vehicle array the kernel reads: inner-loop time constant [s], tilt limit [rad], support
# height [m].
VEH_TAU, VEH_TILT, VEH_ZSUP = range(3)


@njit
def _lag(phi0: float, target: float, tau: float, s: float) -> float:
    """Exact first-order lag after s seconds toward a constant target (tau = 0: the target at once)."""
    if tau <= 0.0:
        return target
    return target + (phi0 - target) * math.exp(-s / tau)


@njit
def rhs_kernel(t: float, x: FloatArray, phi1: float, phi2: float, f1: float, f2: float, held: np.ndarray,
               prm: FloatArray, dist: FloatArray, ext: FloatArray, U: FloatArray, qdd: FloatArray,
               out: FloatArray) -> None:  # fmt: skip
    """x_dot = [q_dot, q_ddot] for actual attitudes phi_i [rad] and thrusts f_i [N] at time t [s]: the force
    command of eq. (1) (``thrust_to_u_kernel``) into mavlift's one plant right-hand side, ``stepper.plant_rhs``
    (wind, gust and force disturbances gated at ``t``, held vehicles not accelerating)."""
    u = np.empty(4)
    thrust_to_u_kernel(f1, f2, phi1, phi2, prm[0], prm[1], prm[2], prm[6], u)
    plant_rhs(t, x, u, held, prm, dist, ext, U, qdd, out)


@njit
def impact_kernel(x: FloatArray, i: int, held: np.ndarray, prm: FloatArray) -> None:
    """Plastic touchdown of vehicle i: its velocity becomes 0 by an impulse on its own coordinates only.

    With B selecting (y_i, z_i) and W the inverse inertia of the coordinates still free, the impulse
    lambda = (B^T W B)^-1 B^T q_dot gives q_dot+ = q_dot - W B lambda, which conserves the generalised
    momentum of every other free coordinate. W's columns come from mavlift's own forward dynamics:
    with gravity 0 and the angle rates 0, ``qddot_supported_kernel`` returns exactly W U.
    """
    xz = x.copy()
    for j in range(11, 14):
        xz[j] = 0.0
    p0 = prm.copy()
    p0[P_G] = 0.0
    iy = 2 * i
    iz = 2 * i + 1
    e = np.zeros(7)
    cy = np.zeros(7)
    cz = np.zeros(7)
    e[iy] = 1.0
    qddot_supported_kernel(xz, e, p0, held[0], held[1], cy)
    e[iy] = 0.0
    e[iz] = 1.0
    qddot_supported_kernel(xz, e, p0, held[0], held[1], cz)
    a = cy[iy]
    b = 0.5 * (cy[iz] + cz[iy])  # W is symmetric; average the two rounding-level copies
    d = cz[iz]
    vy = x[7 + iy]
    vz = x[7 + iz]
    det = a * d - b * b
    ly = (d * vy - b * vz) / det
    lz = (a * vz - b * vy) / det
    for j in range(7):
        x[7 + j] -= cy[j] * ly + cz[j] * lz
    x[7 + iy] = 0.0
    x[7 + iz] = 0.0


@njit
def step_kernel(n: int, k0: int, dt: float, x: FloatArray, phi: FloatArray, held: np.ndarray, cmd: FloatArray,
                veh: FloatArray, prm: FloatArray, dist: FloatArray, kicked: np.ndarray, ext: FloatArray,
                events: FloatArray) -> tuple[int, int]:  # fmt: skip
    """Advance the plant ``n`` RK4 steps of ``dt`` [s] from step index ``k0`` (time k0 dt), in place.

    ``x`` model state (14,); ``phi`` actual attitudes (2,) [rad]; ``held`` support flags (2,);
    ``cmd`` = [phi1_cmd, phi2_cmd, f1, f2] held over the call; ``veh`` (2, 3) = [tau, tilt_max, z_support];
    ``dist``/``kicked`` the packed scenario disturbances and which kicks were applied; ``ext`` wind and
    gust; ``events`` (2, 2) gets the time of each vehicle's last release and last touchdown.
    Returns (status, steps done). Angle kicks apply as soon as the time reaches their start, so the state
    at time t includes every kick with t0 <= t, as in the offline integrator.
    """
    U = np.zeros(7)
    qdd = np.zeros(7)
    k1, k2, k3, k4 = np.zeros(14), np.zeros(14), np.zeros(14), np.zeros(14)
    xs = np.zeros(14)
    u = np.zeros(4)
    half = 0.5 * dt
    c1 = min(max(cmd[0], -veh[0, VEH_TILT]), veh[0, VEH_TILT])
    c2 = min(max(cmd[1], -veh[1, VEH_TILT]), veh[1, VEH_TILT])
    f1 = cmd[2]
    f2 = cmd[3]
    tau1 = veh[0, VEH_TAU]
    tau2 = veh[1, VEH_TAU]
    apply_kicks(k0 * dt, x, dist, kicked)
    for s in range(n):
        t = (k0 + s) * dt
        if tau1 <= 0.0:
            phi[0] = c1
        if tau2 <= 0.0:
            phi[1] = c2
        # Release: the support lets go once the actual thrust's vertical part exceeds the vehicle's share
        # of the weight (u_{2i} > 0); the same kernel as the dynamics says what u is.
        if held[0] or held[1]:
            thrust_to_u_kernel(f1, f2, phi[0], phi[1], prm[0], prm[1], prm[2], prm[6], u)
            for i in range(2):
                if held[i] and u[2 * i + 1] > 0.0:
                    held[i] = False
                    events[i, 0] = t
        # The attitudes the lag has reached at each RK4 stage's time (stepper.RK4_C: 0, dt/2, dt/2, dt), and
        # the force each stage's attitudes give; the stages themselves are mavlift's (sim.stepper).
        p1h = _lag(phi[0], c1, tau1, half)
        p2h = _lag(phi[1], c2, tau2, half)
        p1e = _lag(phi[0], c1, tau1, dt)
        p2e = _lag(phi[1], c2, tau2, dt)
        thrust_to_u_kernel(f1, f2, phi[0], phi[1], prm[0], prm[1], prm[2], prm[6], u)
        plant_rhs(t, x, u, held, prm, dist, ext, U, qdd, k1)
        rk4_point(x, k1, RK4_C[1] * dt, xs)
        thrust_to_u_kernel(f1, f2, p1h, p2h, prm[0], prm[1], prm[2], prm[6], u)
        plant_rhs(t, xs, u, held, prm, dist, ext, U, qdd, k2)
        rk4_point(x, k2, RK4_C[2] * dt, xs)
        plant_rhs(t, xs, u, held, prm, dist, ext, U, qdd, k3)  # the same attitudes as stage 2: the same force
        rk4_point(x, k3, RK4_C[3] * dt, xs)
        thrust_to_u_kernel(f1, f2, p1e, p2e, prm[0], prm[1], prm[2], prm[6], u)
        plant_rhs(t, xs, u, held, prm, dist, ext, U, qdd, k4)
        rk4_finish(x, k1, k2, k3, k4, dt)
        phi[0] = p1e
        phi[1] = p2e
        t = (k0 + s + 1) * dt
        # Touchdown: a free vehicle that reached its support height is stopped there and held.
        for i in range(2):
            if not held[i] and x[2 * i + 1] <= veh[i, VEH_ZSUP] and x[7 + 2 * i + 1] < 0.0:
                x[2 * i + 1] = veh[i, VEH_ZSUP]
                impact_kernel(x, i, held, prm)
                held[i] = True
                events[i, 1] = t
        apply_kicks(t, x, dist, kicked)
        for i in range(14):
            if not math.isfinite(x[i]):
                return STEP_NONFINITE, s + 1
    return STEP_OK, n
