"""Independent checks of the laws (mavlift.control): LQR design, storage function, Remarks 1 and 2, contract.

Reference formulas are typed in from the paper (see conftest.py); the paper's printed numbers are typed in
from paper.txt §4, never taken from the code's output.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
import sympy as sp
from conftest import (
    SpecLaw,
    basic_law_paper,
    energy_law_paper,
    hover_thrust,
    mirror_q,
    mirror_u,
    pd_law_paper,
)
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from mavlift.config import ConfigError, load_mission
from mavlift.control import (
    LAW_NAMES,
    ActuatorLimits,
    EnergyGains,
    ForceCommand,
    KernelSpec,
    LQRGains,
    LQRLaw,
    LQRWeights,
    Target,
    design_lqr,
    remark1,
    remark2,
)
from mavlift.control.kernels import LAW_ENERGY, pack_energy
from mavlift.control.laws import law_min_rate_hz
from mavlift.model.params import FloatArray, PlantParams, State
from mavlift.sim import simulate
from mavlift.sim.scenario import Scenario

ROOT = Path(__file__).resolve().parents[1]

HYP = settings(
    max_examples=150, deadline=None, database=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)

# --------------------------------------------------------------------------------------------------------
# 7. LQR design against the paper's printed gains
# --------------------------------------------------------------------------------------------------------

# §4, typed in from paper.txt: k1 (u_y row) and k2 (u_z row) on [e_y, e_y_dot, e_z, e_z_dot, th, th_dot].
PRINTED_LQR = {
    1: ([5.4772, 11.7566, 0, 0, 3.3649, 11.6057], [0, 0, 5.4772, 11.9135, 0, 0]),
    2: ([5.4772, 12.2894, 0, 0, 6.5613, 22.1602], [0, 0, 5.4772, 12.5866, 0, 0]),
}
PAPER_Q = (30.0, 5.0, 30.0, 5.0, 5.0, 5.0)
PAPER_R = (1.0, 1.0)


@pytest.mark.parametrize("group", [1, 2])
def test_design_lqr_reproduces_printed_gains(group: int, params1: PlantParams, params2: PlantParams) -> None:
    p = params1 if group == 1 else params2
    K = design_lqr(p, LQRWeights(Q=PAPER_Q, R=PAPER_R))
    printed = np.array(PRINTED_LQR[group])
    for k_uav in (K.k_uav1, K.k_uav2):  # m1 = m2 and l1 = l2: the paper prints one pair for both
        assert k_uav.shape == (2, 6)
        nz = printed != 0
        np.testing.assert_allclose(k_uav[nz], printed[nz], rtol=5e-3)
        assert np.abs(k_uav[~nz]).max() < 1e-6


def _cart_pendulum_lqr(m_uav: float, m_bob: float, length: float, g: float) -> FloatArray:
    """Independent reduced model: a point UAV (y, z) with a point bob m_bob at (y + l sin th, z - l cos th),
    linearised at rest about th = 0 with sympy; inputs (u_y, u_z) on the UAV plus the bob's weight on z.
    """
    y, z, th, yd, zd, thd, uy, uz = sp.symbols("y z th yd zd thd uy uz", real=True)
    bx = y + length * sp.sin(th)
    bz = z - length * sp.cos(th)
    q, qd = sp.Matrix([y, z, th]), sp.Matrix([yd, zd, thd])
    bdot = sp.Matrix([bx, bz]).jacobian(q) * qd
    T = m_uav / 2 * (yd**2 + zd**2) + m_bob / 2 * (bdot[0] ** 2 + bdot[1] ** 2)
    V = g * (m_uav * z + m_bob * bz)
    M = sp.hessian(T, qd)
    rhs = (
        sp.Matrix([uy, uz + (m_uav + m_bob) * g, 0])
        - sp.Matrix([sp.diff(V, v) for v in q])
        - (sp.Matrix([sp.diff(T, v) for v in qd]).jacobian(q) * qd - sp.Matrix([sp.diff(T, v) for v in q]))
    )
    acc = M.LUsolve(rhs)
    x = [y, yd, z, zd, th, thd]  # the paper's state order
    f = [yd, acc[0], zd, acc[1], thd, acc[2]]
    at0 = {v: 0 for v in [*x, uy, uz]}
    A = np.array(sp.Matrix(f).jacobian(x).subs(at0), dtype=float)
    B = np.array(sp.Matrix(f).jacobian([uy, uz]).subs(at0), dtype=float)
    Q, R = np.diag(PAPER_Q), np.diag(PAPER_R)
    P = scipy.linalg.solve_continuous_are(A, B, Q, R)
    return np.linalg.solve(R, B.T @ P)


@pytest.mark.parametrize("group", [1, 2])
def test_design_lqr_matches_independent_reduced_model(group: int, params1: PlantParams,
                                                      params2: PlantParams) -> None:  # fmt: skip
    """The notes' reduced model (cart of mass m_i, pendulum of mass m3/2 on l_i) derived from scratch."""
    p = params1 if group == 1 else params2
    K = design_lqr(p, LQRWeights(Q=PAPER_Q, R=PAPER_R))
    ref = _cart_pendulum_lqr(p.m1, p.m3 / 2, p.l1, p.g)
    np.testing.assert_allclose(K.k_uav1, ref, rtol=1e-7, atol=1e-8)


# --------------------------------------------------------------------------------------------------------
# 8. The storage function (10) along closed-loop trajectories
# --------------------------------------------------------------------------------------------------------


def _max_rel_increase(V: FloatArray) -> float:
    return float(np.diff(V).max() / max(np.abs(V).max(), 1.0))


@pytest.mark.parametrize("law", ["energy", "energy-basic"])
@pytest.mark.parametrize("group", [1, 2])
def test_storage_function_non_increasing(law: str, group: int, group1: Scenario, group2: Scenario) -> None:
    s = group1 if group == 1 else group2
    r = simulate(s, law)
    assert r.status.name == "COMPLETE"
    assert r.V[0] > 10.0 and r.V[-1] < 1e-6 * r.V[0]  # it really decays to ~0 at the target
    assert _max_rel_increase(r.V) < 1e-9


@pytest.mark.parametrize("group", [1, 2])
def test_storage_check_has_teeth(group: int, group1: Scenario, group2: Scenario) -> None:
    """The PD law, or the energy law with one damping gain's sign flipped, do not decrease V."""
    s = group1 if group == 1 else group2
    assert _max_rel_increase(simulate(s, "pd").V) > 1e-5
    g = s.gains.energy
    kd = list(g.k_d)
    kd[0] = -kd[0]
    flipped = SpecLaw("energy-kd1-flipped",
                      KernelSpec(LAW_ENERGY, pack_energy(g.k_p, kd, g.k, (g.k_y, g.k_y1, g.k_y2),
                                                         (g.k_z, g.k_z1, g.k_z2))))  # fmt: skip
    assert _max_rel_increase(simulate(s.with_(duration_s=20.0), flipped).V) > 1e-3


def _states(n_angles_max: float = 1.5) -> st.SearchStrategy[FloatArray]:
    """x = [q, q_dot] with positions within 50 m, speeds within 20, angles within +-1.5 rad."""
    return arrays(np.float64, 14, elements=st.floats(-1.0, 1.0)).map(
        lambda u: u * np.array([50.0] * 4 + [n_angles_max] * 3 + [20.0] * 7)
    )


@HYP
@given(x=_states())
def test_energy_laws_satisfy_dissipation_inequality_16(x: FloatArray, group1: Scenario) -> None:
    """(11) and (16): V_dot = sum_i (u_i + k_pi atan e_i) e_i_dot, which the law makes equal to minus the
    dissipation written out in (16), so <= 0 for every state (not only along trajectories)."""
    s, tgt = group1, group1.target
    state = State.from_x(x)
    e = x[:4] - tgt.as_array()
    ed = x[7:11]
    g = s.gains.energy
    kp = np.array(g.k_p)
    w = float(np.sum(x[11:14] ** 2))
    a_y = g.k_y1 * ed[0] - g.k_y2 * ed[2]
    a_z = g.k_z1 * ed[1] - g.k_z2 * ed[3]
    diss16 = (np.sum(np.array(g.k) * ed * np.arctan(w * ed)) + g.k_y * a_y * math.atan(a_y)
              + g.k_z * a_z * math.atan(a_z) + np.sum(np.array(g.k_d) * ed * np.arctan(ed)))  # fmt: skip
    u = np.array(s.law("energy").update(state, tgt).as_tuple())
    vdot = float(np.sum((u + kp * np.arctan(e)) * ed))
    assert vdot == pytest.approx(-diss16, rel=1e-9, abs=1e-9)
    assert vdot <= 1e-9
    ub = np.array(s.law("energy-basic").update(state, tgt).as_tuple())
    vdot_b = float(np.sum((ub + kp * np.arctan(e)) * ed))
    assert vdot_b == pytest.approx(-float(np.sum(np.array(g.k_d) * ed * np.arctan(ed))), rel=1e-9, abs=1e-9)


# --------------------------------------------------------------------------------------------------------
# 9. Every law finite and limited; Remark 1
# --------------------------------------------------------------------------------------------------------


@HYP
@given(x=_states(), law=st.sampled_from(LAW_NAMES), group=st.sampled_from([1, 2]))
def test_every_law_finite_and_remark1_within_limits(x: FloatArray, law: str, group: int, group1: Scenario,
                                                    group2: Scenario) -> None:  # fmt: skip
    s = group1 if group == 1 else group2
    u = s.law(law).update(State.from_x(x), s.target)
    assert isinstance(u, ForceCommand)
    vals = u.as_tuple()
    assert all(isinstance(v, float) and math.isfinite(v) for v in vals)
    if law.startswith("energy"):
        # atan-bounded: |u_i| <= (k_pi + k_di + k_i + coordination gain) pi/2 for ANY state.
        g = s.gains.energy
        coord = [g.k_y * g.k_y1, g.k_z * g.k_z1, g.k_y * g.k_y2, g.k_z * g.k_z2]
        for i, v in enumerate(vals):
            bound = (g.k_p[i] + g.k_d[i] + (g.k[i] + coord[i] if law == "energy" else 0.0)) * math.pi / 2
            assert abs(v) <= bound * (1 + 1e-12)
    lim = s.limits
    ta = remark1(u, s.params, lim)
    for f, fmax in ((ta.f1_n, lim.f_max_n[0]), (ta.f2_n, lim.f_max_n[1])):
        assert lim.f_min_n <= f <= fmax
    assert abs(ta.phi1_rad) <= lim.tilt_max_rad and abs(ta.phi2_rad) <= lim.tilt_max_rad


LIMITS = ActuatorLimits(f_max_n=(300.0, 250.0), tilt_max_rad=math.radians(40.0), f_min_n=5.0)


@HYP
@given(
    f1=st.floats(5.001, 299.99),
    f2=st.floats(5.001, 249.99),
    phi1=st.floats(-0.698, 0.698),
    phi2=st.floats(-0.698, 0.698),
)  # strictly inside LIMITS: 5..300/250 N, 40 deg
def test_remark1_round_trip_from_thrust_and_attitude(f1: float, f2: float, phi1: float, phi2: float,
                                                     params1: PlantParams) -> None:  # fmt: skip
    p = params1
    u = ForceCommand(-f1 * math.sin(phi1), f1 * math.cos(phi1) - hover_thrust(p.m1, p.m3, p.g),
                     f2 * math.sin(phi2), f2 * math.cos(phi2) - hover_thrust(p.m2, p.m3, p.g))  # fmt: skip
    ta = remark1(u, p, LIMITS)
    assert not ta.clipped
    assert ta.f1_n == pytest.approx(f1, rel=1e-12)
    assert ta.f2_n == pytest.approx(f2, rel=1e-12)
    assert ta.phi1_rad == pytest.approx(phi1, abs=1e-12)
    assert ta.phi2_rad == pytest.approx(phi2, abs=1e-12)
    assert ta.a1_n == pytest.approx(f1 * math.cos(phi1), rel=1e-12)
    assert ta.a2_n == pytest.approx(f2 * math.cos(phi2), rel=1e-12)


@HYP
@given(u=arrays(np.float64, 4, elements=st.floats(-400.0, 400.0)))
def test_remark1_limits_and_flags(u: FloatArray, params1: PlantParams) -> None:
    p = params1
    ta = remark1(ForceCommand(*map(float, u)), p, LIMITS)
    a1 = u[1] + hover_thrust(p.m1, p.m3, p.g)
    a2 = u[3] + hover_thrust(p.m2, p.m3, p.g)
    fm1, fm2 = LIMITS.f_max_n
    cases = ((-u[0], a1, ta.f1_n, ta.phi1_rad, ta.clipped_f1, ta.clipped_tilt1, fm1),
             (u[2], a2, ta.f2_n, ta.phi2_rad, ta.clipped_f2, ta.clipped_tilt2, fm2))  # fmt: skip
    for horiz, vert, f, phi, cf, ct, fmax in cases:
        f_raw = math.sqrt(horiz * horiz + vert * vert)
        phi_raw = math.atan2(horiz, vert)
        # Which limits bind, computed here from the paper's formulas.
        assert cf == (f_raw > fmax or f_raw < LIMITS.f_min_n)
        assert ct == (abs(phi_raw) > LIMITS.tilt_max_rad)
        assert f == pytest.approx(min(max(f_raw, LIMITS.f_min_n), fmax), rel=1e-12)
        assert phi == pytest.approx(max(-LIMITS.tilt_max_rad, min(LIMITS.tilt_max_rad, phi_raw)), abs=1e-12)
    assert ta.a1_n == pytest.approx(a1, rel=1e-12, abs=1e-9)
    assert ta.a2_n == pytest.approx(a2, rel=1e-12, abs=1e-9)
    if not ta.clipped:  # unclipped: the commanded force is reproduced exactly
        h1, h2 = hover_thrust(p.m1, p.m3, p.g), hover_thrust(p.m2, p.m3, p.g)
        back = [
            -ta.f1_n * math.sin(ta.phi1_rad),
            ta.f1_n * math.cos(ta.phi1_rad) - h1,
            ta.f2_n * math.sin(ta.phi2_rad),
            ta.f2_n * math.cos(ta.phi2_rad) - h2,
        ]
        np.testing.assert_allclose(back, u, atol=1e-9)


def test_remark1_mirrored_attitude_sign(params1: PlantParams) -> None:
    """u1 = -f1 sin phi1 but u3 = +f2 sin phi2: pushing both UAVs towards +Y tilts them oppositely."""
    ta = remark1(ForceCommand(10.0, 0.0, 10.0, 0.0), params1, LIMITS)
    assert ta.phi1_rad < 0 < ta.phi2_rad
    assert ta.phi1_rad == pytest.approx(-ta.phi2_rad, rel=1e-14)
    assert math.tan(ta.phi2_rad) == pytest.approx(10.0 / hover_thrust(params1.m2, params1.m3, params1.g))
    # Hover command: full hover thrust, level.
    ta0 = remark1(ForceCommand(0.0, 0.0, 0.0, 0.0), params1, LIMITS)
    assert ta0.f1_n == pytest.approx(hover_thrust(10.0, 5.0, 9.8)) and ta0.phi1_rad == 0.0
    assert ta0.f2_n == pytest.approx(hover_thrust(10.0, 5.0, 9.8)) and ta0.phi2_rad == 0.0
    # Thrust below f_min is raised to f_min and reported (UAV 1 only; UAV 2 hovers).
    low = remark1(ForceCommand(1.0, 2.0 - hover_thrust(10.0, 5.0, 9.8), 0.0, 0.0), params1, LIMITS)
    assert low.clipped_f1 and not low.clipped_f2 and not low.clipped_tilt1
    assert low.f1_n == LIMITS.f_min_n
    assert low.phi1_rad == pytest.approx(math.atan2(-1.0, 2.0))
    # Thrust above f_max is cut to f_max and reported (UAV 2 only).
    high = remark1(ForceCommand(0.0, 0.0, 0.0, 400.0), params1, LIMITS)
    assert high.clipped_f2 and not high.clipped_f1 and high.f2_n == LIMITS.f_max_n[1]
    # Tilt clipping keeps the thrust magnitude.
    big = remark1(ForceCommand(-200.0, 0.0, 0.0, 0.0), params1, LIMITS)
    assert big.clipped_tilt1 and not big.clipped_f1 and not big.clipped_tilt2
    assert big.phi1_rad == pytest.approx(LIMITS.tilt_max_rad)
    assert big.f1_n == pytest.approx(math.hypot(200.0, hover_thrust(10.0, 5.0, 9.8)))


# --------------------------------------------------------------------------------------------------------
# 10. Remark 2
# --------------------------------------------------------------------------------------------------------


def test_paper_gains_violate_remark2(group1: Scenario, group2: Scenario, params1: PlantParams,
                                     params2: PlantParams) -> None:  # fmt: skip
    for s, p, bound_printed in ((group1, params1, 78.0), (group2, params2, 87.3)):
        chk = remark2(s.gains.energy, p)
        # k_p2 + k_d2 + k_2 + k_z k_z1 = 5 + 12 + 5 + 10 * 10 = 122 N (and the same for UAV 2).
        assert chk.sums_n == pytest.approx((122.0, 122.0))
        assert chk.bounds_n[0] == pytest.approx((2 * p.m1 + p.m3) * p.g / math.pi, rel=1e-14)
        assert chk.bounds_n[1] == pytest.approx((2 * p.m2 + p.m3) * p.g / math.pi, rel=1e-14)
        assert chk.bounds_n == pytest.approx((bound_printed, bound_printed), abs=0.05)
        assert not chk.satisfied and all(m < 0 for m in chk.margins_n)
        # The basic law's u2 has only k_p2 + k_d2 = 17 N: it satisfies the bound.
        assert remark2(s.gains.energy, p, basic=True).sums_n == pytest.approx((17.0, 17.0))
        assert remark2(s.gains.energy, p, basic=True).satisfied


def test_paper_gains_can_invert_thrust(group1: Scenario) -> None:
    """The violation is real: some state drives Remark 1's denominator a1 below zero."""
    s = group1
    x = np.zeros(14)
    x[:4] = s.target.as_array() + np.array([0.0, 100.0, 0.0, 0.0])  # far above the target ...
    x[8], x[10] = 100.0, -100.0  # ... climbing, while UAV 2 sinks; swinging fast
    x[11:14] = 5.0
    u = s.law("energy").update(State.from_x(x), s.target)
    ta = remark1(u, s.params, s.limits)
    assert ta.a1_n < 0


def _satisfying_gains(raw: list[float], p: PlantParams) -> EnergyGains:
    """Scale random positive gains until k_p2 + k_d2 + k_2 + k_z k_z1 (and index 4) is below 0.99 x bound."""
    kp, kd, k = raw[0:4], raw[4:8], raw[8:12]
    ky, ky1, ky2, kz, kz1, kz2 = raw[12:18]
    s1 = kp[1] + kd[1] + k[1] + kz * kz1
    s2 = kp[3] + kd[3] + k[3] + kz * kz2
    b1 = (2 * p.m1 + p.m3) * p.g / math.pi
    b2 = (2 * p.m2 + p.m3) * p.g / math.pi
    c = min(1.0, 0.99 * b1 / s1, 0.99 * b2 / s2)
    return EnergyGains(k_p=[c * v for v in kp], k_d=[c * v for v in kd], k=[c * v for v in k],
                       k_y=ky, k_y1=ky1, k_y2=ky2, k_z=c * kz, k_z1=kz1, k_z2=kz2)  # fmt: skip


@HYP
@given(raw=st.lists(st.floats(0.05, 40.0), min_size=18, max_size=18), x=_states(),
       heavy=st.booleans())  # fmt: skip
def test_remark2_gains_keep_denominators_positive(raw: list[float], x: FloatArray, heavy: bool,
                                                  params1: PlantParams, params2: PlantParams,
                                                  group1: Scenario) -> None:  # fmt: skip
    p = params2 if heavy else params1
    gains = _satisfying_gains(raw, p)
    chk = remark2(gains, p)
    assert chk.satisfied and all(m > 0 for m in chk.margins_n)
    s = group1.with_(params=p, gains=dataclasses.replace(group1.gains, energy=gains))
    for law in ("energy", "energy-basic"):
        u = s.law(law).update(State.from_x(x), s.target)
        ta = remark1(u, p, s.limits)
        assert ta.a1_n > 0 and ta.a2_n > 0
        assert u.u2 + hover_thrust(p.m1, p.m3, p.g) > 0 and u.u4 + hover_thrust(p.m2, p.m3, p.g) > 0


def test_remark2_margins_for_a_satisfying_set(params1: PlantParams) -> None:
    g = EnergyGains(k_p=(5, 5, 5, 5), k_d=(12, 12, 12, 12), k=(5, 5, 5, 5), k_y=1, k_y1=1, k_y2=1,
                    k_z=3, k_z1=3, k_z2=3)  # fmt: skip
    chk = remark2(g, params1)
    bound = (2 * 10 + 5) * 9.8 / math.pi
    assert chk.satisfied
    assert chk.margins_n == pytest.approx((bound - 31.0, bound - 31.0))


# --------------------------------------------------------------------------------------------------------
# 11. Contract over all laws
# --------------------------------------------------------------------------------------------------------


def _at_rest(q4: FloatArray) -> State:
    return State(q=np.concatenate([q4, np.zeros(3)]))


@pytest.mark.parametrize("law", LAW_NAMES)
@pytest.mark.parametrize("group", [1, 2])
def test_law_contract(law: str, group: int, group1: Scenario, group2: Scenario) -> None:
    s = group1 if group == 1 else group2
    ctl = s.law(law)
    tgt = s.target
    t4 = tgt.as_array()
    u0 = ctl.update(_at_rest(t4), tgt)
    assert isinstance(u0, ForceCommand)
    assert all(isinstance(v, float) for v in u0.as_tuple())
    np.testing.assert_array_equal(u0.as_tuple(), 0.0)
    for axis in range(4):
        for sign in (-1.0, 1.0):
            q4 = t4.copy()
            q4[axis] += sign * 0.7  # displaced along one axis only, at rest
            u = np.array(ctl.update(_at_rest(q4), tgt).as_tuple())
            # Pushes back toward the target along that axis (below target -> up, left -> right) ...
            assert -sign * u[axis] > 0.1
            # ... and for the decoupled laws, along that axis only.
            others = np.delete(u, axis)
            if law in ("energy-basic", "pd", "energy"):
                assert np.abs(others).max() == 0.0
    # Moving away from the target (velocity only) is braked.
    for axis in range(4):
        x = np.concatenate([t4, np.zeros(10)])
        x[7 + axis] = 0.5
        assert ctl.update(State.from_x(x), tgt).as_tuple()[axis] < 0


@pytest.mark.parametrize("law", LAW_NAMES)
def test_law_matches_paper_formula(law: str, group1: Scenario, group2: Scenario) -> None:
    """Each law against the paper's formula at random states (LQR with the printed gains)."""
    rng = np.random.default_rng(21)
    for s, group in ((group1, 1), (group2, 2)):
        k1, k2 = (np.array(v, dtype=float) for v in PRINTED_LQR[group])
        lqr_printed = LQRLaw(LQRGains(k_uav1=[k1, k2], k_uav2=[k1, k2]))
        ctl = lqr_printed if law == "lqr" else s.law(law)
        for _ in range(30):
            x = rng.uniform(-3, 3, 14)
            x[4:7] *= 0.4
            e, ed, th, thd = x[:4] - s.target.as_array(), x[7:11], x[4:7], x[11:14]
            if law == "energy":
                ref = energy_law_paper(e, ed, thd, s)
            elif law == "energy-basic":
                ref = basic_law_paper(e, ed, s)
            elif law == "pd":
                ref = pd_law_paper(e, ed, s)
            else:
                # UAV 1 feeds back th1; UAV 2 its cable's angle in UAV 1's convention, -th2 (checked by the
                # mirror test below, which fails if the sign were wrong).
                s1 = np.array([e[0], ed[0], e[1], ed[1], th[0], thd[0]])
                s2 = np.array([e[2], ed[2], e[3], ed[3], -th[1], -thd[1]])
                ref = np.array([-k1 @ s1, -k2 @ s1, -k1 @ s2, -k2 @ s2])
            got = np.array(ctl.update(State.from_x(x), s.target).as_tuple())
            np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("law", ["energy", "energy-basic", "lqr"])
def test_laws_are_mirror_symmetric(law: str, group1: Scenario) -> None:
    """Reflecting the plane and swapping the UAVs reflects the command (gains are symmetric in group 1)."""
    s = group1
    ctl = s.law(law)
    t4 = s.target.as_array()
    tgt_m = Target(-t4[2], t4[3], -t4[0], t4[1])
    rng = np.random.default_rng(22)
    for _ in range(30):
        q = rng.uniform(-3, 3, 7) + np.concatenate([t4, np.zeros(3)])
        q[4:] *= 0.3
        qd = rng.uniform(-1, 1, 7)
        u = np.array(ctl.update(State(q, qd), s.target).as_tuple())
        um = np.array(ctl.update(State(mirror_q(q), mirror_q(qd)), tgt_m).as_tuple())
        np.testing.assert_allclose(um, mirror_u(u), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("law", LAW_NAMES)
def test_law_update_is_what_the_simulator_flies(law: str, group3: Scenario) -> None:
    s = group3.with_(duration_s=35.0)  # includes the first kick at 30 s
    r = simulate(s, law)
    ctl = s.law(law)
    for i in range(0, r.t.size, 37):
        u = ctl.update(State(r.q[i], r.q_dot[i]), s.target).as_tuple()
        np.testing.assert_array_equal(u, r.u[i])


# --------------------------------------------------------------------------------------------------------
# 12. Basic law vs energy law; the coordination term
# --------------------------------------------------------------------------------------------------------


def _spec_law(s: Scenario, k: tuple[float, ...], ky: tuple[float, ...], kz: tuple[float, ...]) -> SpecLaw:
    g = s.gains.energy
    return SpecLaw("custom", KernelSpec(LAW_ENERGY, pack_energy(g.k_p, g.k_d, np.array(k), ky, kz)))


def test_basic_law_is_energy_law_without_extra_terms(group1: Scenario) -> None:
    s = group1
    zero = _spec_law(s, (0.0,) * 4, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    basic, energy = s.law("energy-basic"), s.law("energy")
    rng = np.random.default_rng(23)
    differs = 0
    for _ in range(50):
        st_ = State.from_x(rng.uniform(-2, 2, 14))
        ub = basic.update(st_, s.target).as_tuple()
        assert ub == zero.update(st_, s.target).as_tuple()
        e = st_.q[:4] - s.target.as_array()
        np.testing.assert_allclose(ub, basic_law_paper(e, st_.q_dot[:4], s), rtol=1e-13, atol=1e-13)
        differs += not np.allclose(ub, energy.update(st_, s.target).as_tuple())
    assert differs == 50  # with swing and relative motion the improved law does act differently


def test_coordination_term_damps_relative_velocity(group1: Scenario) -> None:
    s = group1
    g = s.gains.energy
    with_c = _spec_law(s, (0.0,) * 4, (g.k_y, g.k_y1, g.k_y2), (g.k_z, g.k_z1, g.k_z2))
    without = _spec_law(s, (0.0,) * 4, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    t4 = s.target.as_array()
    for axis, other in ((0, 2), (1, 3)):
        for v in (-0.3, 0.05, 0.8):
            x = np.concatenate([t4, np.zeros(10)])
            x[7 + axis] = v  # UAV 1 faster than UAV 2 by v along this axis
            uc = -(np.array(with_c.update(State.from_x(x), s.target).as_tuple())
                   - np.array(without.update(State.from_x(x), s.target).as_tuple()))  # fmt: skip
            # u_t = ... - u_c: the term slows UAV 1 and speeds up UAV 2 (opposing the velocity difference).
            assert np.sign(uc[axis]) == np.sign(v) and np.sign(uc[other]) == -np.sign(v)
            kk, k1, k2 = (g.k_y, g.k_y1, g.k_y2) if axis == 0 else (g.k_z, g.k_z1, g.k_z2)
            assert uc[axis] == pytest.approx(kk * k1 * math.atan(k1 * v))
            assert uc[other] == pytest.approx(kk * k2 * math.atan(-k1 * v))
            # Its power on the relative motion is dissipative: -e_dot . u_c < 0.
            assert -(x[7:11] @ uc) < 0
    # Equal velocities: no coordination force at all.
    x = np.concatenate([t4, np.zeros(10)])
    x[7:11] = [0.4, -0.2, 0.4, -0.2]
    np.testing.assert_array_equal(with_c.update(State.from_x(x), s.target).as_tuple(),
                                  without.update(State.from_x(x), s.target).as_tuple())  # fmt: skip


def test_the_slowest_stable_loop_is_a_fact_the_law_states(group1: Scenario, tmp_path: Path) -> None:
    # The paper's group-1 gains and masses: the coordination term's mode (k_d + k_z (k_z1^2 + k_z2^2)) / m
    # = (12 + 10 * 200) / 10 = 201.2 1/s, so a zero-order-hold loop needs more than 100.6 Hz; the basic law's
    # k_d / m = 1.2 1/s, 0.6 Hz. PD and LQR state no limit (the mission does not refuse a slow loop for them).
    p = group1.controller_params
    assert law_min_rate_hz(group1.law("energy"), p) == pytest.approx(100.6)
    assert law_min_rate_hz(group1.law("energy-basic"), p) == pytest.approx(0.6)
    assert law_min_rate_hz(group1.law("pd"), p) is None and law_min_rate_hz(group1.law("lqr"), p) is None
    # The mission's check asks the law: 50 Hz is refused for the energy law, flown for PD.
    base = (ROOT / "configs" / "paper_group1.toml").read_text()
    cfg = tmp_path / "c.toml"
    cfg.write_text(base + '\n[mission]\nrate_hz = 50.0\nlaw = "energy"\n')
    with pytest.raises(ConfigError, match=r"mission.rate_hz: 50 Hz is too slow.*more than 101 Hz"):
        load_mission(cfg)
    cfg.write_text(base + '\n[mission]\nrate_hz = 50.0\nlaw = "pd"\n')
    assert load_mission(cfg).mission.rate_hz == 50.0
