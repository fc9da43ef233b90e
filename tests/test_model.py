"""Independent checks of the model (mavlift.model): the printed matrices, the regularised dynamics, energy.

The reference for the printed appendix is a sympy Lagrangian derived here, not the code: two point-mass
UAVs m1 at (y1, z1), m2 at (y2, z2) and a point-mass payload m3 at

    p_y = (y1 + l1 sin th1 + y2 - l2 sin th2)/2 + l3 sin th3
    p_z = (z1 + z2 - l1 cos th1 - l2 cos th2)/2 - l3 cos th3.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
import scipy.integrate
import sympy as sp
from conftest import deg, energy_law_paper, hover_thrust, mirror_q, random_params, random_state

from mavlift.control.kernels import LAW_LINEAR, N_GAINS
from mavlift.model import (
    coriolis_matrix,
    forward_dynamics,
    gravity_vector,
    kinetic_energy,
    mass_matrix,
    payload_point,
    regularised_mass_matrix,
    storage_function,
    swing_potential,
    total_energy,
)
from mavlift.model.params import N_X, FloatArray, PlantParams
from mavlift.sim import Disturbance, simulate
from mavlift.sim.disturbance import pack_disturbances
from mavlift.sim.integrate import N_CMD, run_kernel
from mavlift.sim.scenario import Scenario

# --------------------------------------------------------------------------------------------------------
# The independent symbolic model
# --------------------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Lagrangian:
    """Numeric functions lambdified from the sympy derivation; every one takes (q, q_dot, prm)."""

    M: Callable[..., Any]  # Hessian of T wrt q_dot
    c: Callable[..., Any]  # velocity-product terms C(q, q_dot) q_dot of the Euler-Lagrange equations
    grad_pot: Callable[..., Any]  # gradient of the full potential g (m1 z1 + m2 z2 + m3 p_z)
    M_dot: Callable[..., Any]  # dM/dt along q_dot


def _prm(p: PlantParams) -> tuple[float, ...]:
    return (p.m1, p.m2, p.m3, p.l1, p.l2, p.l3, p.g)


@pytest.fixture(scope="module")
def lag() -> Lagrangian:
    q = sp.symbols("y1 z1 y2 z2 th1 th2 th3", real=True)
    qd = sp.symbols("yd1 zd1 yd2 zd2 thd1 thd2 thd3", real=True)
    m1, m2, m3, l1, l2, l3, g = sp.symbols("m1 m2 m3 l1 l2 l3 g", positive=True)
    y1, z1, y2, z2, t1, t2, t3 = q
    py = (y1 + l1 * sp.sin(t1) + y2 - l2 * sp.sin(t2)) / 2 + l3 * sp.sin(t3)
    pz = (z1 + z2 - l1 * sp.cos(t1) - l2 * sp.cos(t2)) / 2 - l3 * sp.cos(t3)
    qv, qdv = sp.Matrix(q), sp.Matrix(qd)
    p_dot = sp.Matrix([py, pz]).jacobian(qv) * qdv
    T = (
        m1 / 2 * (qd[0] ** 2 + qd[1] ** 2)
        + m2 / 2 * (qd[2] ** 2 + qd[3] ** 2)
        + m3 / 2 * (p_dot[0] ** 2 + p_dot[1] ** 2)
    )
    V = g * (m1 * z1 + m2 * z2 + m3 * pz)
    M = sp.hessian(T, qd)
    dT_dqd = sp.Matrix([sp.diff(T, v) for v in qd])
    dT_dq = sp.Matrix([sp.diff(T, v) for v in q])
    # d/dt (dT/dq_dot) = M q_ddot + (d(dT/dq_dot)/dq) q_dot, so the velocity-product terms are:
    c = dT_dqd.jacobian(qv) * qdv - dT_dq
    grad_pot = sp.Matrix([sp.diff(V, v) for v in q])
    M_dot = sum((sp.diff(M, q[k]) * qd[k] for k in range(7)), sp.zeros(7, 7))
    args = (q, qd, (m1, m2, m3, l1, l2, l3, g))
    return Lagrangian(
        M=sp.lambdify(args, M, "numpy"),
        c=sp.lambdify(args, c, "numpy"),
        grad_pot=sp.lambdify(args, grad_pot, "numpy"),
        M_dot=sp.lambdify(args, M_dot, "numpy"),
    )


def _cases(n: int, seed: int) -> list[tuple[PlantParams, FloatArray, FloatArray]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        p = random_params(rng)
        q, qd = random_state(rng)
        out.append((p, q, qd))
    return out


def _scale(p: PlantParams) -> float:
    """A force scale for the tolerances: the largest inertia entry times a typical acceleration."""
    return (p.m1 + p.m2 + p.m3) * max(p.l1, p.l2, p.l3) ** 2 * 10.0


# --------------------------------------------------------------------------------------------------------
# 1. The printed M_c, V_c, G against the Lagrangian
# --------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("p", "q", "qd"), _cases(12, seed=1))
def test_mass_matrix_is_hessian_of_kinetic_energy(lag: Lagrangian, p: PlantParams, q: FloatArray,
                                                  qd: FloatArray) -> None:  # fmt: skip
    M_ref = np.array(lag.M(q, qd, _prm(p)), dtype=float)
    M = mass_matrix(q, p)
    assert M.shape == (7, 7)
    np.testing.assert_allclose(M, M_ref, rtol=0, atol=1e-12 * np.abs(M_ref).max())
    np.testing.assert_array_equal(M, M.T)


@pytest.mark.parametrize(("p", "q", "qd"), _cases(12, seed=2))
def test_coriolis_times_qdot_matches_velocity_terms(lag: Lagrangian, p: PlantParams, q: FloatArray,
                                                    qd: FloatArray) -> None:  # fmt: skip
    c_ref = np.array(lag.c(q, qd, _prm(p)), dtype=float).ravel()
    c = coriolis_matrix(q, qd, p) @ qd
    np.testing.assert_allclose(c, c_ref, rtol=0, atol=1e-12 * max(1.0, np.abs(c_ref).max()))


@pytest.mark.parametrize(("p", "q", "qd"), _cases(12, seed=3))
def test_printed_coriolis_makes_mdot_minus_2v_skew(lag: Lagrangian, p: PlantParams, q: FloatArray,
                                                   qd: FloatArray) -> None:  # fmt: skip
    """The property the energy proof (11) uses; M_dot is the symbolic time derivative (not the code's)."""
    M_dot = np.array(lag.M_dot(q, qd, _prm(p)), dtype=float)
    N = M_dot - 2.0 * coriolis_matrix(q, qd, p)
    scale = np.abs(M_dot).max() + 1.0
    np.testing.assert_allclose(N + N.T, 0.0, atol=1e-12 * scale)
    # Also against finite differences of the code's own M along q_dot (central, step h).
    h = 1e-6
    M_dot_fd = (mass_matrix(q + h * qd, p) - mass_matrix(q - h * qd, p)) / (2 * h)
    np.testing.assert_allclose(M_dot_fd, M_dot, atol=1e-6 * scale)


def test_skew_check_has_teeth(lag: Lagrangian, params1: PlantParams) -> None:
    """A V_c with one entry's sign flipped still can't pass the skew test (sanity of the check above)."""
    rng = np.random.default_rng(4)
    q, qd = random_state(rng)
    V = coriolis_matrix(q, qd, params1)
    V[4, 5] = -V[4, 5]
    N = np.array(lag.M_dot(q, qd, _prm(params1)), dtype=float) - 2 * V
    assert np.abs(N + N.T).max() > 1e-3


@pytest.mark.parametrize(("p", "q", "qd"), _cases(12, seed=5))
def test_gravity_vector_is_angle_part_of_potential_gradient(lag: Lagrangian, p: PlantParams, q: FloatArray,
                                                            qd: FloatArray) -> None:  # fmt: skip
    """The paper's G holds only the angle entries of grad V (V = g (m1 z1 + m2 z2 + m3 p_z)).

    The position entries of grad V are (0, (m1 + m3/2) g, 0, (m2 + m3/2) g): the UAVs' weight and half the
    payload's, which the paper moves into U (u2 = f1 cos phi1 - (m1 + m3/2) g). So G's position entries
    are 0 and the angle entries must match exactly.
    """
    grad = np.array(lag.grad_pot(q, qd, _prm(p)), dtype=float).ravel()
    G = gravity_vector(q, p)
    np.testing.assert_allclose(G[4:], grad[4:], rtol=1e-13, atol=1e-12)
    np.testing.assert_array_equal(G[:4], 0.0)
    expected_pos = [0.0, hover_thrust(p.m1, p.m3, p.g), 0.0, hover_thrust(p.m2, p.m3, p.g)]
    np.testing.assert_allclose(grad[:4], expected_pos, rtol=1e-14)


# --------------------------------------------------------------------------------------------------------
# 2. The expanded equations (2)-(8), typed in from the paper
# --------------------------------------------------------------------------------------------------------


def paper_equations_2_to_8(q: FloatArray, qd: FloatArray, qdd: FloatArray, p: PlantParams) -> FloatArray:
    """Left-hand sides of (2)-(8) exactly as printed (rows (6)-(8) include their gravity terms)."""
    m1, m2, m3, l1, l2, l3, g = p.m1, p.m2, p.m3, p.l1, p.l2, p.l3, p.g
    _, _, _, _, t1, t2, t3 = q
    ay1, az1, ay2, az2, a1, a2, a3 = qdd
    w1, w2, w3 = qd[4], qd[5], qd[6]
    C1, C2, C3, S1, S2, S3 = (math.cos(t1), math.cos(t2), math.cos(t3),
                              math.sin(t1), math.sin(t2), math.sin(t3))  # fmt: skip
    C1p2, S1p2 = math.cos(t1 + t2), math.sin(t1 + t2)
    C1m3, S1m3 = math.cos(t1 - t3), math.sin(t1 - t3)
    C2p3, S2p3 = math.cos(t2 + t3), math.sin(t2 + t3)
    hor = ay1 + ay2 + l1 * C1 * a1 - l2 * C2 * a2 + 2 * l3 * C3 * a3 - l1 * S1 * w1**2 + l2 * S2 * w2**2 \
        - 2 * l3 * S3 * w3**2  # fmt: skip
    ver = az1 + az2 + l1 * S1 * a1 + l2 * S2 * a2 + 2 * l3 * S3 * a3 + l1 * C1 * w1**2 + l2 * C2 * w2**2 \
        + 2 * l3 * C3 * w3**2  # fmt: skip
    e2 = m1 * ay1 + m3 / 4 * hor
    e3 = m1 * az1 + m3 / 4 * ver
    e4 = m2 * ay2 + m3 / 4 * hor
    e5 = m2 * az2 + m3 / 4 * ver
    e6 = m3 * l1 / 4 * (C1 * ay1 + S1 * az1 + C1 * ay2 + S1 * az2 + l1 * a1 - l2 * C1p2 * a2
                        + 2 * l3 * C1m3 * a3 + l2 * S1p2 * w2**2 + 2 * l3 * S1m3 * w3**2) \
        + m3 * g * l1 * S1 / 2  # fmt: skip
    e7 = m3 * l2 / 4 * (-C2 * ay1 + S2 * az1 - C2 * ay2 + S2 * az2 - l1 * C1p2 * a1 + l2 * a2
                        - 2 * l3 * C2p3 * a3 + l1 * S1p2 * w1**2 + 2 * l3 * S2p3 * w3**2) \
        + m3 * g * l2 * S2 / 2  # fmt: skip
    e8 = m3 * l3 / 2 * (C3 * ay1 + S3 * az1 + C3 * ay2 + S3 * az2 + l1 * C1m3 * a1 - l2 * C2p3 * a2
                        + 2 * l3 * a3 - l1 * S1m3 * w1**2 + l2 * S2p3 * w2**2) \
        + m3 * g * l3 * S3  # fmt: skip
    return np.array([e2, e3, e4, e5, e6, e7, e8])


@pytest.mark.parametrize(("p", "q", "qd"), _cases(15, seed=6))
def test_expanded_equations_match_matrix_form(p: PlantParams, q: FloatArray, qd: FloatArray) -> None:
    qdd = np.random.default_rng(int(abs(q[0]) * 1e6)).uniform(-5, 5, 7)
    lhs_matrix = mass_matrix(q, p) @ qdd + coriolis_matrix(q, qd, p) @ qd + gravity_vector(q, p)
    lhs_paper = paper_equations_2_to_8(q, qd, qdd, p)
    np.testing.assert_allclose(lhs_matrix, lhs_paper, rtol=0, atol=1e-11 * _scale(p))


def test_expanded_equations_match_lagrangian(lag: Lagrangian) -> None:
    """(2)-(8) are the Euler-Lagrange equations (with U's gravity offset moved to the right-hand side)."""
    for p, q, qd in _cases(8, seed=7):
        qdd = np.random.default_rng(8).uniform(-5, 5, 7)
        prm = _prm(p)
        M = np.array(lag.M(q, qd, prm), dtype=float)
        el = M @ qdd + np.array(lag.c(q, qd, prm), dtype=float).ravel() + np.array(
            lag.grad_pot(q, qd, prm), dtype=float).ravel()  # fmt: skip
        offset = np.array([0, hover_thrust(p.m1, p.m3, p.g), 0, hover_thrust(p.m2, p.m3, p.g), 0, 0, 0])
        np.testing.assert_allclose(paper_equations_2_to_8(q, qd, qdd, p), el - offset, atol=1e-11 * _scale(p))


# --------------------------------------------------------------------------------------------------------
# 3. Regularised forward dynamics; the printed M_c is singular
# --------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("eps", [1e-2, 1e-4])
def test_forward_dynamics_solves_regularised_equation(eps: float) -> None:
    rng = np.random.default_rng(9)
    for _ in range(4):
        p = random_params(rng, eps=eps)
        q, qd = random_state(rng, (3, 4))
        U = rng.uniform(-50, 50, (3, 4, 7))
        qdd = forward_dynamics(q, qd, U, p)
        assert qdd.shape == (3, 4, 7)
        Mr = regularised_mass_matrix(q, p)
        rhs = U - np.einsum("...ij,...j->...i", coriolis_matrix(q, qd, p), qd) - gravity_vector(q, p)
        ref = np.linalg.solve(Mr, rhs[..., None])[..., 0]
        # Residual of the equation itself, and agreement with the dense solve.
        res = np.einsum("...ij,...j->...i", Mr, qdd) - rhs
        assert np.abs(res).max() <= 1e-9 * (np.abs(rhs).max() + _scale(p) * 1e-3)
        np.testing.assert_allclose(qdd, ref, rtol=1e-7, atol=1e-7 * np.abs(ref).max())


def test_regularisation_is_the_documented_angle_inertia(lag: Lagrangian) -> None:
    for p, q, qd in _cases(5, seed=10):
        M_ref = np.array(lag.M(q, qd, _prm(p)), dtype=float)
        M_ref[4, 4] *= 1 + p.eps  # m_c55 = m3 l1^2/4 etc.: eps times the diagonal angle entries
        M_ref[5, 5] *= 1 + p.eps
        M_ref[6, 6] *= 1 + p.eps
        np.testing.assert_allclose(regularised_mass_matrix(q, p), M_ref, atol=1e-12 * np.abs(M_ref).max())


def test_printed_mass_matrix_is_singular(params1: PlantParams) -> None:
    rng = np.random.default_rng(11)
    p = params1
    for _ in range(10):
        q, _ = random_state(rng)
        M = mass_matrix(q, p)
        s = np.linalg.svd(M, compute_uv=False)
        assert s[-1] / s[0] < 1e-14  # rank <= 6
        assert s[-2] / s[0] > 1e-6  # rank exactly 6 generically
        # The null vector: position part 0, angle part orthogonal to both rows of J_theta.
        t1, t2, t3 = q[4:]
        jy = np.array([p.l1 * math.cos(t1) / 2, -p.l2 * math.cos(t2) / 2, p.l3 * math.cos(t3)])
        jz = np.array([p.l1 * math.sin(t1) / 2, p.l2 * math.sin(t2) / 2, p.l3 * math.sin(t3)])
        v = np.concatenate([np.zeros(4), np.cross(jy, jz)])
        assert np.abs(M @ v).max() < 1e-12 * np.abs(M).max() * np.abs(v).max()
    # At th = 0: rank 5 (three angles move one point horizontally only).
    q0 = np.array([1.0, 2.0, 3.0, 4.0, 0.0, 0.0, 0.0])
    s0 = np.linalg.svd(mass_matrix(q0, p), compute_uv=False)
    assert s0[-2] / s0[0] < 1e-14
    assert s0[-3] / s0[0] > 1e-6
    # ... while the regularised matrix is well conditioned enough to solve.
    assert np.linalg.cond(regularised_mass_matrix(q0, p)) < 1e6


# --------------------------------------------------------------------------------------------------------
# Energies and the payload point
# --------------------------------------------------------------------------------------------------------


def test_energies_and_payload_point(lag: Lagrangian) -> None:
    for p, q, qd in _cases(6, seed=12):
        t1, t2, t3 = q[4:]
        py = (q[0] + p.l1 * math.sin(t1) + q[2] - p.l2 * math.sin(t2)) / 2 + p.l3 * math.sin(t3)
        pz = (q[1] + q[3] - p.l1 * math.cos(t1) - p.l2 * math.cos(t2)) / 2 - p.l3 * math.cos(t3)
        np.testing.assert_allclose(payload_point(q, p), [py, pz], rtol=1e-14, atol=1e-13)
        M_reg = np.array(lag.M(q, qd, _prm(p)), dtype=float)
        M_reg[4:, 4:] += p.eps * np.diag(np.diag(M_reg)[4:])
        T = 0.5 * qd @ M_reg @ qd
        np.testing.assert_allclose(kinetic_energy(q, qd, p), T, rtol=1e-12)
        # Swing potential: the full potential's payload part above the UAVs' midpoint, zero at th = 0.
        swing = p.m3 * p.g * (pz - (q[1] + q[3]) / 2) + p.m3 * p.g * ((p.l1 + p.l2) / 2 + p.l3)
        np.testing.assert_allclose(swing_potential(q, p), swing, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(total_energy(q, qd, p), T + swing, rtol=1e-12)
        # Storage function (10) adds sum k_pi (e atan e - log(1 + e^2)/2).
        e = np.array([0.5, -2.0, 3.0, 0.0])
        k_p = np.array([5.0, 4.0, 3.0, 2.0])
        shaping = sum(k * (x * math.atan(x) - 0.5 * math.log(1 + x * x)) for k, x in zip(k_p, e, strict=True))
        np.testing.assert_allclose(storage_function(q, qd, e, k_p, p), T + swing + shaping, rtol=1e-12)


# --------------------------------------------------------------------------------------------------------
# Mirror symmetry: the sign conventions of cable 2 and UAV 2
# --------------------------------------------------------------------------------------------------------


def test_forward_dynamics_is_mirror_symmetric(params1: PlantParams) -> None:
    """Reflecting the plane (y -> -y) and swapping the UAVs maps solutions to solutions when m1 = m2, l1 = l2.

    Fails if cable 2's or the payload's sign convention is wrong anywhere in the forward dynamics.
    """
    rng = np.random.default_rng(13)
    p = params1
    q, qd = random_state(rng, (20,))
    U = rng.uniform(-40, 40, (20, 7))
    U[:, 4:] = rng.uniform(-5, 5, (20, 3))
    qdd = forward_dynamics(q, qd, U, p)
    # The reflection is a linear orthogonal map R of q, so velocities, accelerations and generalised
    # forces all transform with the same R.
    qdd_m = forward_dynamics(mirror_q(q), mirror_q(qd), mirror_q(U), p)
    np.testing.assert_allclose(qdd_m, mirror_q(qdd), atol=1e-9 * np.abs(qdd).max())
    # The same with the printed matrices (M_c is singular there, so compare the residual form).
    qdd_any = rng.uniform(-3, 3, (20, 7))
    lhs = np.einsum("...ij,...j->...i", mass_matrix(q, p), qdd_any) + np.einsum(
        "...ij,...j->...i", coriolis_matrix(q, qd, p), qd) + gravity_vector(q, p)  # fmt: skip
    qm, qdm, qddm = mirror_q(q), mirror_q(qd), mirror_q(qdd_any)
    lhs_m = np.einsum("...ij,...j->...i", mass_matrix(qm, p), qddm) + np.einsum(
        "...ij,...j->...i", coriolis_matrix(qm, qdm, p), qdm) + gravity_vector(qm, p)  # fmt: skip
    np.testing.assert_allclose(lhs_m, mirror_q(lhs), atol=1e-10 * _scale(p))


# --------------------------------------------------------------------------------------------------------
# 6. Batched shapes
# --------------------------------------------------------------------------------------------------------


def test_functions_accept_leading_batch_axes(params1: PlantParams) -> None:
    rng = np.random.default_rng(14)
    p = params1
    q, qd = random_state(rng, (2, 3))
    U = rng.uniform(-10, 10, (2, 3, 7))
    M, V, G = mass_matrix(q, p), coriolis_matrix(q, qd, p), gravity_vector(q, p)
    assert M.shape == (2, 3, 7, 7) and V.shape == (2, 3, 7, 7) and G.shape == (2, 3, 7)
    assert regularised_mass_matrix(q, p).shape == (2, 3, 7, 7)
    fd = forward_dynamics(q, qd, U, p)
    assert fd.shape == (2, 3, 7)
    assert payload_point(q, p).shape == (2, 3, 2)
    assert kinetic_energy(q, qd, p).shape == (2, 3)
    assert total_energy(q, qd, p).shape == (2, 3)
    for i in range(2):
        for j in range(3):
            np.testing.assert_array_equal(M[i, j], mass_matrix(q[i, j], p))
            np.testing.assert_array_equal(V[i, j], coriolis_matrix(q[i, j], qd[i, j], p))
            np.testing.assert_array_equal(G[i, j], gravity_vector(q[i, j], p))
            np.testing.assert_allclose(fd[i, j], forward_dynamics(q[i, j], qd[i, j], U[i, j], p), rtol=1e-15)
            E_ij = float(total_energy(q[i, j], qd[i, j], p))
            assert E_ij == pytest.approx(float(total_energy(q, qd, p)[i, j]), rel=1e-14)
    # Broadcasting: one state, many forces.
    fb = forward_dynamics(q[0, 0], qd[0, 0], U, p)
    assert fb.shape == (2, 3, 7)
    np.testing.assert_allclose(fb[1, 2], forward_dynamics(q[0, 0], qd[0, 0], U[1, 2], p), rtol=1e-15)


# --------------------------------------------------------------------------------------------------------
# 4. Energy conservation with U = 0
# --------------------------------------------------------------------------------------------------------


def _free_flight(p: PlantParams, x0: FloatArray, duration: float, dt: float) -> tuple[FloatArray, FloatArray]:
    """run_kernel with a zero linear law and unreachable thrust limits, so Remark 1 gives U = 0 exactly."""
    n = round(duration / dt)
    out_every = round(0.2 / dt)
    n_out = n // out_every + 1
    out_t, out_x, out_cmd = np.zeros(n_out), np.zeros((n_out, N_X)), np.zeros((n_out, N_CMD))
    ctrl = np.array([p.m1, p.m2, p.m3, p.g])
    lim = np.array([0.0, 1e12, 1e12, 1.5])
    status, k = run_kernel(x0, p.as_array(), ctrl, np.zeros(4), LAW_LINEAR, np.zeros(N_GAINS), lim,
                           pack_disturbances((), p), dt, n, out_every, 0, out_t, out_x, out_cmd)  # fmt: skip
    assert status == 0 and k == n_out
    # The command really is zero: law output 0, hover thrust, level attitude, nothing clipped.
    np.testing.assert_array_equal(out_cmd[:, 0:4], 0.0)
    np.testing.assert_array_equal(out_cmd[:, 4], hover_thrust(p.m1, p.m3, p.g))
    np.testing.assert_array_equal(out_cmd[:, 5], hover_thrust(p.m2, p.m3, p.g))
    np.testing.assert_array_equal(out_cmd[:, 6:9], 0.0)
    return out_t, out_x


@pytest.mark.parametrize("which", ["config default", "2 ms", "unequal UAVs"])
def test_energy_conserved_without_input(which: str, params1: PlantParams, group1: Scenario) -> None:
    """U = 0: total_energy is conserved by the integrator at the shipped step (the config's dt_s, now 4 ms)
    and at the 2 ms of the original brief; eps = 1e-2, the default. The unequal-UAV plant also checks that
    Remark 1 and the thrust map use each UAV's own mass (else U != 0 and energy would drift)."""
    p = params1
    assert p.eps == group1.params.eps == 1e-2
    dt = group1.dt_s if which == "config default" else 2e-3
    if which == "unequal UAVs":
        p = dataclasses.replace(params1, m1=8.0, m2=13.0, l2=6.5)
    x0 = np.array([0.3, 8.0, 2.1, 8.2, 0.25, -0.2, 0.3, 0.5, -0.3, 0.2, 0.4, 0.3, -0.2, 0.25])
    _, x = _free_flight(p, x0, duration=100.0, dt=dt)
    E = total_energy(x[:, :7], x[:, 7:], p)
    assert E[0] > 10.0  # a non-trivial state: kinetic plus swing energy of tens of joules
    assert np.abs(E - E[0]).max() / E[0] < 1e-6
    # Non-trivial motion happened: the angles moved and energy sloshed between kinetic and potential.
    assert np.ptp(x[:, 4]) > 0.2
    assert np.ptp(swing_potential(x[:, :7], p)) > 0.1 * E[0]


# --------------------------------------------------------------------------------------------------------
# 5. Convergence as eps -> 0, against an independent taut-manifold model
# --------------------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Reduced:
    """The 5-DOF taut model r = [y1, z1, y2, z2, phi]: a pendulum of length L below the UAVs' midpoint."""

    M: Callable[..., Any]
    bias: Callable[..., Any]


@pytest.fixture(scope="module")
def reduced() -> Reduced:
    r = sp.symbols("y1 z1 y2 z2 phi", real=True)
    rd = sp.symbols("yd1 zd1 yd2 zd2 phid", real=True)
    m1, m2, m3, L, g = sp.symbols("m1 m2 m3 L g", positive=True)
    y1, z1, y2, z2, phi = r
    py = (y1 + y2) / 2 + L * sp.sin(phi)
    pz = (z1 + z2) / 2 - L * sp.cos(phi)
    rv, rdv = sp.Matrix(r), sp.Matrix(rd)
    p_dot = sp.Matrix([py, pz]).jacobian(rv) * rdv
    T = m1 / 2 * (rd[0] ** 2 + rd[1] ** 2) + m2 / 2 * (rd[2] ** 2 + rd[3] ** 2) + m3 / 2 * (
        p_dot[0] ** 2 + p_dot[1] ** 2)  # fmt: skip
    V = g * (m1 * z1 + m2 * z2 + m3 * pz)
    M = sp.hessian(T, rd)
    dT_drd = sp.Matrix([sp.diff(T, v) for v in rd])
    bias = dT_drd.jacobian(rv) * rdv - sp.Matrix([sp.diff(T, v) for v in r]) + sp.Matrix(
        [sp.diff(V, v) for v in r])  # fmt: skip
    args = (r, rd, (m1, m2, m3, L, g))
    return Reduced(M=sp.lambdify(args, M, "numpy"), bias=sp.lambdify(args, bias, "numpy"))


def run_reduced(red: Reduced, s: Scenario, t_eval: FloatArray, kick_at: float | None = None,
                kick_rad: float = 0.0) -> FloatArray:  # fmt: skip
    """Energy law on the taut model (solve_ivp DOP853); returns the 7 coordinates th = (phi, -phi, phi)."""
    p = s.params
    L = (p.l1 + p.l2) / 2 + p.l3
    prm = (p.m1, p.m2, p.m3, L, p.g)
    tgt = s.target.as_array()
    hover = np.array([0.0, hover_thrust(p.m1, p.m3, p.g), 0.0, hover_thrust(p.m2, p.m3, p.g)])
    th0 = s.start.q[4:]
    assert th0[0] == -th0[1] == th0[2]  # a taut start

    def f(_t: float, x: FloatArray) -> FloatArray:
        r, rd = x[:5], x[5:]
        u = energy_law_paper(r[:4] - tgt, rd[:4], np.array([rd[4], -rd[4], rd[4]]), s)
        Q = np.concatenate([u + hover, [0.0]])
        rdd = np.linalg.solve(np.array(red.M(r, rd, prm), dtype=float),
                              Q - np.array(red.bias(r, rd, prm), dtype=float).ravel())  # fmt: skip
        return np.concatenate([rd, rdd])

    x = np.concatenate([s.start.q[:4], [th0[0]], s.start.q_dot[:4], [s.start.q_dot[4]]])
    pieces = []
    edges = [0.0, t_eval[-1]] if kick_at is None else [0.0, kick_at, t_eval[-1]]
    for a, b in itertools.pairwise(edges):
        if a == kick_at:
            x[4] += kick_rad
        last = b == edges[-1]
        te = t_eval[(t_eval >= a - 1e-9) & ((t_eval < b - 1e-9) | last)]
        sol = scipy.integrate.solve_ivp(f, (a, b), x, method="DOP853", t_eval=te, rtol=1e-10, atol=1e-10,
                                        dense_output=True)  # fmt: skip
        assert sol.success
        pieces.append(sol.y.T)
        x = sol.sol(b).copy()
    y = np.concatenate(pieces)
    return np.column_stack([y[:, :4], y[:, 4], -y[:, 4], y[:, 4]])


def _with_eps(s: Scenario, eps: float, dt: float) -> Scenario:
    return s.with_(params=dataclasses.replace(s.params, eps=eps), dt_s=dt, output_dt_s=0.01)


EPS_DT = ((1e-2, 2e-3), (1e-3, 1e-3), (1e-4, 5e-4))


def test_regularisation_converges_to_taut_model_group1(reduced: Reduced, group1: Scenario) -> None:
    s = group1.with_(duration_s=40.0)
    t = np.arange(round(40.0 / 0.01) + 1) * 0.01
    ref = run_reduced(reduced, s, t)
    dist, runs = [], []
    for eps, dt in EPS_DT:
        r = simulate(_with_eps(s, eps, dt), "energy")
        assert r.status.name == "COMPLETE" and np.all(r.clip == 0)
        np.testing.assert_allclose(r.t, t, atol=1e-9)
        runs.append(r)
        dist.append(np.abs(r.q[:, :4] - ref[:, :4]).max())
        # The angles follow the taut manifold th1 = -th2 = th3 ever more closely.
        assert np.abs(r.q[:, 4:] - ref[:, 4:]).max() < 1.0 * eps
    # Distances to the eps -> 0 model shrink roughly linearly with eps ...
    assert dist[0] < 2e-3
    assert dist[1] < 0.3 * dist[0]
    assert dist[2] < 0.3 * dist[1]
    assert dist[2] < 1e-4
    # ... and so do the differences between successive eps.
    d01 = np.abs(runs[0].q[:, :4] - runs[1].q[:, :4]).max()
    d12 = np.abs(runs[1].q[:, :4] - runs[2].q[:, :4]).max()
    assert d12 < 0.3 * d01


def test_regularisation_converges_with_taut_kick(reduced: Reduced, group3: Scenario) -> None:
    """Group 3's disturbance (one configured kick, moved to 15 s to keep the run short)."""
    kick = dataclasses.replace(group3.disturbances[0], start_s=15.0, end_s=15.5)
    amp = kick.values
    # The configured kick keeps the chain taut: (th1, th2, th3) += (a, -a, a).
    assert kick.kind == "angle_kick" and amp[0] == -amp[1] == amp[2] != 0
    s = group3.with_(duration_s=40.0, disturbances=(kick,))
    t = np.arange(4001) * 0.01
    ref = run_reduced(reduced, s, t, kick_at=15.0, kick_rad=deg(amp[0]))
    runs = [simulate(_with_eps(s, eps, dt), "energy") for eps, dt in EPS_DT]
    d = [np.abs(r.q[:, :4] - ref[:, :4]).max() for r in runs]
    assert d[1] < 0.3 * d[0] and d[2] < 0.3 * d[1] and d[2] < 1e-4
    d01 = np.abs(runs[0].q - runs[1].q).max()
    d12 = np.abs(runs[1].q - runs[2].q).max()
    assert d12 < 0.3 * d01
    # The kick excited a real swing that the law then removes.
    assert np.abs(runs[2].q[t > 15.0, 6]).max() > deg(0.8 * amp[0])


def test_literal_kinked_kick_is_eps_sensitive(group3: Scenario) -> None:
    """Why the taut reading matters: kicking th1 and th2 alone by (5, 5, 0) deg leaves the chain kinked
    (th1 + th2 = 10 deg), exciting internal modes that no law damps, and the UAV trajectories then depend on
    eps far more than after a taut kick (there is no eps -> 0 limit for a slack chain).
    """
    base = group3.with_(duration_s=40.0)
    ratio = {}
    for amp in ((5.0, 5.0, 0.0), (5.0, -5.0, 5.0)):
        sc = base.with_(disturbances=(Disturbance("angle_kick", 15.0, 15.5, amp),))
        r = [simulate(_with_eps(sc, eps, dt), "energy") for eps, dt in EPS_DT]
        after = r[0].t >= 15.0
        d01 = np.abs(r[0].q[after, :4] - r[1].q[after, :4]).max()
        d12 = np.abs(r[1].q[after, :4] - r[2].q[after, :4]).max()
        ratio[amp] = d12 / d01
    assert ratio[(5.0, -5.0, 5.0)] < 0.2  # taut: converges about linearly in eps
    assert ratio[(5.0, 5.0, 0.0)] > 0.5  # kinked: successive differences barely shrink
