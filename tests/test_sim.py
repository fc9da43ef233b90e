"""Independent checks of the simulator (mavlift.sim): batching, accuracy, the paper's first claim,
sampled control, disturbances, and the uncompiled kernels.
"""

from __future__ import annotations

import dataclasses
import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO_ROOT, SpecLaw, scenario_path

from mavlift.control import LAW_NAMES, Law
from mavlift.control.kernels import LAW_ENERGY, pack_energy
from mavlift.control.laws import KernelSpec
from mavlift.model.params import State
from mavlift.sim import Disturbance, Result, simulate, simulate_batch
from mavlift.sim.scenario import Scenario


def _assert_same(a: Result, b: Result, atol: float = 0.0) -> None:
    assert a.status == b.status and a.law == b.law
    for name in ("t", "q", "q_dot", "u", "f", "phi", "a", "V"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape, name
        if atol == 0.0:
            np.testing.assert_array_equal(x, y, err_msg=name)
        else:
            np.testing.assert_allclose(x, y, rtol=0, atol=atol, err_msg=name)
    np.testing.assert_array_equal(a.clip, b.clip)


# --------------------------------------------------------------------------------------------------------
# 13. simulate_batch == N single runs
# --------------------------------------------------------------------------------------------------------


def test_batch_equals_single_runs(group1: Scenario, group2: Scenario, group3: Scenario) -> None:
    T = 12.0
    g1, g2, g3 = (s.with_(duration_s=T) for s in (group1, group2, group3))
    heavier = dataclasses.replace(group1.params, m3=6.5, l1=7.0)
    q_off = group1.start.q.copy()
    q_off[[1, 4, 5, 6]] += [0.3, 0.05, -0.02, 0.04]
    g = group1.gains.energy
    custom = SpecLaw("energy-no-swing-term", KernelSpec(LAW_ENERGY, pack_energy(
        g.k_p, g.k_d, np.zeros(4), (g.k_y, g.k_y1, g.k_y2), (g.k_z, g.k_z1, g.k_z2))))  # fmt: skip
    cases: list[tuple[Scenario, Law | str]] = [
        (g1, "energy"),
        (g2, "pd"),
        (
            g3.with_(
                disturbances=(
                    Disturbance("angle_kick", 4.0, 4.5, (5.0, -5.0, 5.0)),
                    Disturbance("force", 6.0, 8.0, (3.0, 0.0, -2.0, 1.0)),
                )
            ),
            "lqr",
        ),
        (g1.with_(params=heavier, nominal=group1.params), "energy-basic"),  # controller's model is off
        (g2.with_(target=dataclasses.replace(group2.target, y1d=5.0, y2d=9.0)), "energy"),
        (g1.with_(start=State(q_off), disturbances=(Disturbance("angle_torque", 2.0, 2.5, (5.0, 5.0, 0.0)),)), custom),
        (g3.with_(disturbances=(Disturbance("angle_kick", 1.0, 1.0, (2.0, 0.0, -1.0)),)), "pd"),
    ]
    scen = [c[0] for c in cases]
    laws = [c[1] for c in cases]
    batch = simulate_batch(scen, laws, chunk=3)
    assert len(batch) == 7
    singles = [simulate(s, lw) for s, lw in zip(scen, laws, strict=True)]
    for b, s in zip(batch, singles, strict=True):
        assert b.t.size == round(T / g1.output_dt_s) + 1
        _assert_same(b, s, atol=1e-12)
    # The runs really differ from each other (the batch did not fly one scenario seven times).
    finals = np.array([r.q[-1] for r in batch])
    assert len({tuple(np.round(f, 9)) for f in finals}) == 7


def test_batch_rejects_mixed_time_settings(group1: Scenario) -> None:
    with pytest.raises(ValueError, match="time settings"):
        simulate_batch([group1.with_(duration_s=1.0), group1.with_(duration_s=2.0)], "pd")


# --------------------------------------------------------------------------------------------------------
# 14. Compiled RK4 vs scipy DOP853
# --------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("law", LAW_NAMES)
def test_rk4_agrees_with_dop853(law: str, group1: Scenario, group3: Scenario) -> None:
    # 40 s of group 1 covers the whole transient; 35 s of group 3 adds its first kick at 30 s.
    for s in (group1.with_(duration_s=40.0), group3.with_(duration_s=35.0)):
        r = simulate(s, law)
        ref = simulate(s, law, method="DOP853", rtol=1e-10, atol=1e-10)
        assert r.status.name == ref.status.name == "COMPLETE"
        np.testing.assert_allclose(r.t, ref.t, atol=1e-9)
        assert np.abs(r.q[:, :4] - ref.q[:, :4]).max() < 1e-6  # the brief asks 1e-4 m; we see ~1e-8
        assert np.abs(r.q[:, 4:] - ref.q[:, 4:]).max() < 1e-6
        assert np.abs(r.q[:, :4] - s.start.q[:4]).max() > 1.0  # it flew somewhere


# --------------------------------------------------------------------------------------------------------
# 15. The paper's first claim: every law reaches the targets
# --------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("law", LAW_NAMES)
@pytest.mark.parametrize("group", [1, 2])
def test_all_laws_reach_targets(law: str, group: int, group1: Scenario, group2: Scenario) -> None:
    s = group1 if group == 1 else group2
    assert s.duration_s == 100.0
    r = simulate(s, law)
    assert r.status.name == "COMPLETE"
    assert r.t[-1] == pytest.approx(100.0)
    err = r.q[-1, :4] - s.target.as_array()
    assert math.hypot(err[0], err[1]) < 0.01 and math.hypot(err[2], err[3]) < 0.01
    assert np.abs(r.q[-1, 4:]).max() < math.radians(0.5)
    assert np.all(r.clip == 0)  # the configs' limits are generous: the paper's runs are unclipped
    assert r.a.min() > 0  # and Remark 1's denominators stayed positive despite Remark 2's violation


@pytest.mark.parametrize("law", LAW_NAMES)
def test_hover_at_target_is_an_equilibrium_for_unequal_uavs(law: str, group1: Scenario) -> None:
    """At the target, at rest, every law commands u = 0 and Remark 1 hover thrust (m_i + m3/2) g for each
    UAV's own mass, so nothing moves."""
    p = dataclasses.replace(group1.params, m1=8.0, m2=13.0, m3=6.0)
    s = group1.with_(params=p, start=State(np.concatenate([group1.target.as_array(), np.zeros(3)])),
                     duration_s=20.0)  # fmt: skip
    r = simulate(s, law)
    assert np.abs(r.q[:, :4] - s.target.as_array()).max() < 1e-10
    assert np.abs(r.q[:, 4:]).max() < 1e-10
    np.testing.assert_allclose(r.f[-1], [(8.0 + 3.0) * p.g, (13.0 + 3.0) * p.g], rtol=1e-12)


def test_model_mismatch_gives_predicted_offset(group1: Scenario) -> None:
    """The controller maps with its nominal masses; the plant feels its true ones. UAV 1 1 kg heavier than
    the controller believes: the PD law settles where k_p2 e2 = -1 kg * g, i.e. e2 = -9.8 / 3 m."""
    heavy = dataclasses.replace(group1.params, m1=group1.params.m1 + 1.0)
    s = group1.with_(params=heavy, nominal=group1.params)
    r = simulate(s, "pd")
    e = r.q[-1, :4] - s.target.as_array()
    k_p2 = group1.gains.pd.k_p[1]
    np.testing.assert_allclose(e, [0.0, -1.0 * 9.8 / k_p2, 0.0, 0.0], atol=2e-3)


def test_coordination_term_slows_relative_height_convergence(group1: Scenario) -> None:
    """A finding, predicted from the equations: (3) - (5) with m1 = m2 = m give m (z1 - z2)'' = u2 - u4
    exactly (the payload terms cancel), and linearising (13)-(14) with k_z1 = k_z2 = kappa,
    m w'' + (k_d + 2 k_z kappa^2) w' + k_p w = 0 for w = z1 - z2. With the paper's gains the damping
    (2012 N s/m) makes the slow root -k_p / 2012 ~ -0.0025 1/s: a 1 cm height difference between the UAVs
    is still ~78 % there after 100 s. The basic law (damping k_d only) removes it within seconds. The
    paper's groups start both UAVs alike, so this never shows there.
    """
    q = np.concatenate([group1.target.as_array(), np.zeros(3)])
    q[3] += 0.01
    s = group1.with_(start=State(q))
    g = s.gains.energy
    m, kp = s.params.m1, g.k_p[1]
    c = g.k_d[1] + 2 * g.k_z * g.k_z1 * g.k_z2
    lam = (-c + math.sqrt(c * c - 4 * m * kp)) / (2 * m)
    r = simulate(s, "energy")
    w = r.q[:, 1] - r.q[:, 3]
    i50 = int(np.argmin(np.abs(r.t - 50.0)))
    assert w[-1] / w[i50] == pytest.approx(math.exp(lam * (r.t[-1] - r.t[i50])), rel=1e-3)
    assert abs(w[-1]) > 0.7 * 0.01
    rb = simulate(s, "energy-basic")
    assert abs(rb.q[-1, 1] - rb.q[-1, 3]) < 1e-6


# --------------------------------------------------------------------------------------------------------
# 16. Sampled (zero-order hold) control
# --------------------------------------------------------------------------------------------------------


def test_sampled_law_converges_to_continuous(group1: Scenario) -> None:
    # A 1 ms integrator step so that 125, 250 and 500 Hz are all whole numbers of steps; all three are
    # above the 100 Hz where the held coordination term loses stability (see the next test).
    s = group1.with_(duration_s=40.0, dt_s=1e-3, output_dt_s=0.01)
    cont = simulate(s, "energy")
    dev = []
    for hz in (125.0, 250.0, 500.0):
        r = simulate(s.with_(control_rate_hz=hz), "energy")
        dev.append(np.abs(r.q[:, :4] - cont.q[:, :4]).max())
    assert dev[0] > 1e-4  # sampling is not a no-op
    assert dev[2] < dev[1] < dev[0]
    assert dev[2] < 0.7 * dev[1] and dev[1] < 0.7 * dev[0]  # about first order in the period
    # The command really is held: constant over each 8 ms sample at 125 Hz (seen on a 1 ms output grid).
    fine = simulate(s.with_(duration_s=1.0, output_dt_s=1e-3, control_rate_hz=125.0), "energy")
    du = np.abs(np.diff(fine.u, axis=0)).max(axis=1)
    changes = np.nonzero(du > 0)[0] + 1
    assert changes.size > 50 and np.all(changes % 8 == 0)


def test_50hz_hold_is_unstable_for_relative_motion(group1: Scenario) -> None:
    """The notes' claim, measured: the coordination term is a ~200 1/s damper on the UAVs' velocity
    difference (k_z k_z1 (k_z1 + k_z2) / m ~ 2000 / 10 1/s), so a 20 ms hold has a discrete pole near
    1 - 0.02 * 201 = -3: unstable. The atan saturates, so it ends in a bounded limit cycle with u2
    swinging by ~ 2 k_z k_z1 pi/2 peak to peak. At 250 Hz the pole is 1 - 0.8 and nothing of that shows.

    In group 1 exactly, both UAVs move identically and only round-off seeds the mode; a 1 mm offset of
    UAV 2's start makes the seed deterministic.
    """
    q = group1.start.q.copy()
    q[3] += 1e-3
    s = group1.with_(start=State(q), duration_s=60.0, dt_s=2e-3, output_dt_s=0.01)
    out = {}
    for hz in (50.0, 250.0):
        r = simulate(s.with_(control_rate_hz=hz), "energy")
        late = r.t > 30.0
        w = r.q_dot[late, 1] - r.q_dot[late, 3]
        out[hz] = (np.ptp(r.u[late, 1]), np.abs(w).max())
    assert out[50.0][0] > 100.0 and out[50.0][1] > 0.1  # ~240 N peak to peak, 0.24 m/s
    assert out[250.0][0] < 1e-3 and out[250.0][1] < 1e-4


# --------------------------------------------------------------------------------------------------------
# 17. Disturbances
# --------------------------------------------------------------------------------------------------------


def test_angle_kick_jumps_angles_by_amplitude(group1: Scenario) -> None:
    amp = (5.0, -3.0, 2.0)
    s = group1.with_(duration_s=3.0)
    plain = simulate(s, "energy")
    kicked = simulate(s.with_(disturbances=(Disturbance("angle_kick", 1.5, 2.0, amp),)), "energy")
    i = int(np.argmin(np.abs(plain.t - 1.5)))
    assert plain.t[i] == pytest.approx(1.5)
    # Identical up to the kick ...
    np.testing.assert_array_equal(kicked.q[:i], plain.q[:i])
    # ... then the angles jump by exactly the amplitude, nothing else changes at that instant.
    np.testing.assert_allclose(kicked.q[i, 4:] - plain.q[i, 4:], np.radians(amp), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(kicked.q[i, :4], plain.q[i, :4])
    np.testing.assert_array_equal(kicked.q_dot[i], plain.q_dot[i])
    # The kick happens once.
    assert np.abs(kicked.q[-1, 4:] - plain.q[-1, 4:]).max() < np.radians(6.0)


def test_angle_kick_same_in_dop853_path(group1: Scenario) -> None:
    s = group1.with_(duration_s=2.0, disturbances=(Disturbance("angle_kick", 1.0, 1.5, (4.0, -4.0, 4.0)),))
    a, b = simulate(s, "pd"), simulate(s, "pd", method="DOP853")
    assert np.abs(a.q - b.q).max() < 1e-7
    i = int(np.argmin(np.abs(a.t - 1.0)))
    assert b.q[i, 4] - b.q[i - 1, 4] == pytest.approx(math.radians(4.0), abs=1e-3)


@pytest.mark.parametrize(
    ("law", "force", "expected"),
    [
        # PD: k_p1 e1 = F  ->  e1 = 2 / 5 (group 1 PD gains k_p = [5, 3, 4.5, 6]); only UAV 1 pushed.
        ("pd", (2.0, 0.0, 0.0, 0.0), (0.4, 0.0, 0.0, 0.0)),
        # Energy laws: k_p atan(e) = F  ->  e = tan(F / k_p) with k_p = 5; both UAVs pushed alike.
        ("energy", (2.0, -3.0, 2.0, -3.0), (math.tan(0.4), math.tan(-0.6), math.tan(0.4), math.tan(-0.6))),
        ("energy-basic", (2.0, -3.0, 2.0, -3.0), (math.tan(0.4), math.tan(-0.6)) * 2),
        # LQR: at rest with th = 0 only the position gain sqrt(30) acts.
        ("lqr", (2.0, -3.0, 2.0, -3.0), tuple(f / math.sqrt(30.0) for f in (2.0, -3.0, 2.0, -3.0))),
    ],
)
def test_force_disturbance_shifts_equilibrium(law: str, force: tuple[float, ...], expected: tuple[float, ...],
                                              group1: Scenario) -> None:  # fmt: skip
    s = group1.with_(disturbances=(Disturbance("force", 0.0, 1e6, force),))
    r = simulate(s, law)
    e = r.q[-1, :4] - s.target.as_array()
    np.testing.assert_allclose(e, expected, atol=1e-3)
    assert np.abs(r.q_dot[-1]).max() < 1e-3  # settled
    assert np.abs(r.q[-1, 4:]).max() < 1e-3  # the cables hang straight: a force on the UAVs only


def test_angle_torque_holds_the_amplitude(group1: Scenario) -> None:
    """A constant angle_torque of amplitude a on a taut chain balances gravity at th = (a, -a, a)."""
    s = group1.with_(disturbances=(Disturbance("angle_torque", 0.0, 1e6, (5.0, -5.0, 5.0)),))
    r = simulate(s, "energy")
    np.testing.assert_allclose(np.degrees(r.q[-1, 4:]), [5.0, -5.0, 5.0], atol=0.02)
    np.testing.assert_allclose(r.q[-1, :4], s.target.as_array(), atol=1e-3)


def test_force_window_is_respected(group1: Scenario) -> None:
    s = group1.with_(duration_s=4.0)
    plain = simulate(s, "pd")
    pushed = simulate(s.with_(disturbances=(Disturbance("force", 2.0, 3.0, (10.0, 0.0, 0.0, 0.0)),)), "pd")
    before = plain.t <= 2.0
    np.testing.assert_array_equal(pushed.q[before], plain.q[before])
    # A +Y push accelerates UAV 1 towards +Y relative to the undisturbed run.
    i = int(np.argmin(np.abs(plain.t - 3.0)))
    assert pushed.q_dot[i, 0] - plain.q_dot[i, 0] > 0.3


def test_rk4_force_pulse_is_fourth_order(group1: Scenario) -> None:
    """A force pulse on [2, 3) s whose edges sit on the step grid is integrated as accurately as the smooth
    parts (4th order). Regression: the windows used to be tested at each RK4 stage's time, so the step
    ending at 2.0 s saw the force in its last stage and the step ending at 3.0 s did not: the pulse moved
    dt/6 earlier, ~1 mm of position error at dt = 4 ms for a 30 N pulse, halving with dt (first order)."""
    s = group1.with_(duration_s=6.0, disturbances=(Disturbance("force", 2.0, 3.0, (30.0, -20.0, 10.0, 5.0)),))
    ref = simulate(s, "pd", method="DOP853", rtol=1e-11, atol=1e-11)
    err = [np.abs(simulate(s.with_(dt_s=dt), "pd").q - ref.q).max() for dt in (4e-3, 2e-3)]
    assert err[0] < 1e-5 and err[1] < err[0] / 8


# --------------------------------------------------------------------------------------------------------
# 18. MAVLIFT_NO_JIT=1 runs the same source uncompiled
# --------------------------------------------------------------------------------------------------------


def _short_case(s: Scenario) -> Scenario:
    """1.2 s with a taut kick and a force pulse; the child process builds the very same scenario."""
    return s.with_(
        duration_s=1.2, dt_s=2e-3, output_dt_s=0.01,
        disturbances=(Disturbance("angle_kick", 0.5, 0.6, (5.0, -5.0, 5.0)),
                      Disturbance("force", 0.8, 1.0, (1.0, 2.0, -1.0, 0.5))),
    )  # fmt: skip


_CHILD = """
import sys
import numpy as np
sys.path.insert(0, sys.argv[3])
from mavlift import _jit
from mavlift.config import load_scenario
from mavlift.model import forward_dynamics
from mavlift.sim import simulate
import mavlift.sim.integrate as integ
from test_sim import _short_case
assert not _jit.JIT_ENABLED
assert not hasattr(integ.run_kernel, "py_func"), "still compiled"
s = _short_case(load_scenario(sys.argv[1]))
out = {}
for law in ("energy", "lqr"):
    r = simulate(s, law)
    out[law + "_x"] = np.column_stack([r.q, r.q_dot])
    out[law + "_u"] = r.u
r = simulate(s.with_(control_rate_hz=100.0), "pd")
out["pd100_x"] = np.column_stack([r.q, r.q_dot])
rng = np.random.default_rng(0)
q, qd, U = rng.uniform(-1, 1, (3, 5, 7))
out["qdd"] = forward_dynamics(q, qd, U, s.params)
np.savez(sys.argv[2], **out)
"""


def test_uncompiled_kernels_match_compiled(tmp_path: Path, group1: Scenario) -> None:
    env = dict(os.environ, MAVLIFT_NO_JIT="1")
    out = tmp_path / "nojit.npz"
    tests_dir = str(Path(__file__).resolve().parent)
    proc = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(_CHILD), str(scenario_path(1)), str(out), tests_dir],
        env=env, cwd=REPO_ROOT, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    data = np.load(out)
    from mavlift import _jit
    from mavlift.model import forward_dynamics
    from mavlift.sim import integrate

    assert _jit.JIT_ENABLED and hasattr(integrate.run_kernel, "py_func")  # this process is compiled
    s = _short_case(group1)
    for law in ("energy", "lqr"):
        r = simulate(s, law)
        np.testing.assert_allclose(np.column_stack([r.q, r.q_dot]), data[law + "_x"], rtol=0, atol=1e-9)
        np.testing.assert_allclose(r.u, data[law + "_u"], rtol=0, atol=1e-9)
    r = simulate(s.with_(control_rate_hz=100.0), "pd")
    np.testing.assert_allclose(np.column_stack([r.q, r.q_dot]), data["pd100_x"], rtol=0, atol=1e-9)
    rng = np.random.default_rng(0)
    q, qd, U = rng.uniform(-1, 1, (3, 5, 7))
    np.testing.assert_allclose(forward_dynamics(q, qd, U, s.params), data["qdd"], rtol=1e-12, atol=1e-12)
