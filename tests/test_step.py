"""The bridge's control step offline: paper state from NED snapshots, setpoints, the out-of-plane hold."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from mavlift.config import load_mission
from mavlift.control.remarks import remark1
from mavlift.frames import quaternion_to_dcm, quaternion_to_plane_angle
from mavlift.offboard.step import LateralHold, SwingSnapshot, VehicleSnapshot, control_step

ROOT = Path(__file__).resolve().parents[1]
CFG = load_mission(ROOT / "configs" / "paper_group1.toml")
S = CFG.scenario
MAPS = (CFG.vehicles[0].mapping, CFG.vehicles[1].mapping)
TMAPS = (CFG.vehicles[0].thrust_map, CFG.vehicles[1].thrust_map)
SWING = SwingSnapshot((0.01, -0.01, 0.01), (0.0, 0.0, 0.0))
HOLD = LateralHold()


def snaps(east1: float = 0.0, ve1: float = 0.0) -> tuple[VehicleSnapshot, VehicleSnapshot]:
    # y_axis = north: the lateral axis is East. Both vehicles at their start (local origin), at rest.
    return (VehicleSnapshot(np.array([0.0, east1, 0.0]), np.array([0.0, ve1, 0.0])),
            VehicleSnapshot(np.zeros(3), np.zeros(3)))  # fmt: skip


def step(east1: float = 0.0, ve1: float = 0.0, hold: LateralHold | None = HOLD):  # type: ignore[no-untyped-def]
    return control_step(snaps(east1, ve1), SWING, MAPS, S.law("energy"), S.target, S.controller_params, S.limits,
                        TMAPS, hold)  # fmt: skip


def force_ned(sp) -> np.ndarray:  # type: ignore[no-untyped-def]
    return quaternion_to_dcm(sp.q) @ np.array([0.0, 0.0, -sp.thrust_n])


def test_state_comes_from_each_vehicles_own_ned_frame() -> None:
    out = step()
    # Each vehicle's local origin is its start position: a zero NED position is the scenario's start.
    assert np.allclose(out.state.q[:4], S.start.q[:4])
    assert np.allclose(out.state.theta, SWING.theta)


def test_on_the_plane_the_hold_changes_nothing() -> None:
    a, b = step(), step(hold=None)
    assert a.lateral_tilt_rad == (0.0, 0.0)
    for sa, sb in zip(a.setpoints, b.setpoints, strict=True):
        assert np.allclose(sa.q, sb.q) and sa.thrust_norm == pytest.approx(sb.thrust_norm)


def test_a_vehicle_off_the_plane_is_pushed_back_and_keeps_its_in_plane_force() -> None:
    out = step(east1=0.5)
    tilt = out.lateral_tilt_rad[0]
    assert tilt == pytest.approx(math.atan2(-HOLD.k_p_1_s2 * 0.5, S.params.g))
    assert out.lateral_tilt_rad[1] == 0.0
    _, lat_from_q = quaternion_to_plane_angle(out.setpoints[0].q, 0, MAPS[0])
    assert lat_from_q == pytest.approx(tilt)
    f = force_ned(out.setpoints[0])
    assert f[1] < 0, "the thrust's East component points back toward the plane"
    ta = remark1(out.command, S.controller_params, S.limits)
    # In-plane force (North = paper Y, Up = -Down) is still Remark 1's: -f1 sin phi1 and f1 cos phi1.
    assert f[0] == pytest.approx(-ta.f1_n * math.sin(ta.phi1_rad), abs=1e-9)
    assert -f[2] == pytest.approx(ta.f1_n * math.cos(ta.phi1_rad), abs=1e-9)


def test_lateral_velocity_is_damped_and_the_tilt_is_limited() -> None:
    assert step(ve1=0.4).lateral_tilt_rad[0] < 0
    assert step(ve1=-0.4).lateral_tilt_rad[0] > 0
    assert step(east1=50.0).lateral_tilt_rad[0] == pytest.approx(-HOLD.tilt_max_rad)


@pytest.mark.parametrize("name", ["energy", "energy-basic", "pd", "lqr"])
def test_law_terms_sum_to_the_law(name: str) -> None:
    from mavlift.control.laws import law_terms
    from mavlift.model.params import State

    rng = np.random.default_rng(3)
    law = S.law(name)
    for _ in range(20):
        st = State(q=rng.uniform(-1, 1, 7) + np.r_[S.start.q[:4], 0, 0, 0], q_dot=rng.normal(size=7))
        terms = law_terms(law, st, S.target)
        total = sum(terms.values())
        assert np.allclose(total, law.update(st, S.target).as_tuple(), atol=1e-12)
    if name == "energy":
        # (13)'s position term is -K_p atan(e), on its own.
        e = st.q[:4] - S.target.as_array()
        assert np.allclose(terms["position"], -np.array(S.gains.energy.k_p) * np.arctan(e))
        assert np.any(terms["coordination"] != 0)
    if name in ("energy-basic", "pd"):
        assert not np.any(terms["swing"]) and not np.any(terms["coordination"])


@pytest.mark.parametrize("name", ["energy", "energy-basic", "pd", "lqr"])
def test_compiled_step_equals_the_pieces_composed(name: str) -> None:
    """The fused kernel is the chain the module documents, each piece called on its own: NED -> paper
    (frames), the law, Remark 1 with the thrust-map-capped limits, the lateral hold, the quaternion and
    the thrust map; at random states off the plane, at a heading, with clipping in some draws."""
    from dataclasses import replace

    from mavlift.control.remarks import ActuatorLimits
    from mavlift.frames import ned_to_paper, ned_velocity_to_paper, plane_angle_to_quaternion
    from mavlift.model.params import State

    rng = np.random.default_rng(11)
    law = S.law(name)
    maps = (replace(MAPS[0], yaw_rad=0.3), replace(MAPS[1], y_axis="east", yaw_rad=-1.0))
    lim = ActuatorLimits((min(S.limits.f_max_n[0], TMAPS[0].max_thrust_n), min(S.limits.f_max_n[1],
                          TMAPS[1].max_thrust_n)), S.limits.tilt_max_rad, S.limits.f_min_n)  # fmt: skip
    for _ in range(50):
        vs = tuple(VehicleSnapshot(rng.normal(0, 3, 3), rng.normal(0, 2, 3)) for _ in range(2))
        sw = SwingSnapshot(tuple(rng.normal(0, 0.2, 3)), tuple(rng.normal(0, 0.5, 3)))
        out = control_step(vs, sw, maps, law, S.target, S.controller_params, S.limits, TMAPS, HOLD)  # type: ignore[arg-type]
        pos = [ned_to_paper(v.position_ned_m, m) for v, m in zip(vs, maps, strict=True)]
        vel = [ned_velocity_to_paper(v.velocity_ned_m_s, m) for v, m in zip(vs, maps, strict=True)]
        st = State(q=[pos[0][0], pos[0][1], pos[1][0], pos[1][1], *sw.theta],
                   q_dot=[vel[0][0], vel[0][1], vel[1][0], vel[1][1], *sw.theta_dot])  # fmt: skip
        np.testing.assert_allclose(out.state.x, st.x, atol=1e-12)
        u = law.update(st, S.target)
        assert out.command.as_tuple() == pytest.approx(u.as_tuple(), abs=1e-9)
        ta = remark1(u, S.controller_params, lim)
        got = out.thrust_attitude
        assert (got.f1_n, got.f2_n, got.phi1_rad, got.phi2_rad, got.a1_n, got.a2_n) == pytest.approx(
            (ta.f1_n, ta.f2_n, ta.phi1_rad, ta.phi2_rad, ta.a1_n, ta.a2_n))  # fmt: skip
        clips = (got.clipped_f1, got.clipped_f2, got.clipped_tilt1, got.clipped_tilt2)
        assert clips == (ta.clipped_f1, ta.clipped_f2, ta.clipped_tilt1, ta.clipped_tilt2)
        for i, (phi, f) in enumerate(((ta.phi1_rad, ta.f1_n), (ta.phi2_rad, ta.f2_n))):
            tilt = HOLD.tilt_rad(pos[i][2], vel[i][2], S.controller_params.g)
            assert out.lateral_tilt_rad[i] == pytest.approx(tilt, abs=1e-12)
            q = plane_angle_to_quaternion(phi, i, maps[i], tilt)
            np.testing.assert_allclose(out.setpoints[i].q, q, atol=1e-12)
            f_sent = f * math.sqrt(1.0 + (math.cos(phi) * math.tan(tilt)) ** 2)
            assert out.setpoints[i].thrust_n == pytest.approx(f_sent)
            assert out.setpoints[i].thrust_norm == pytest.approx(TMAPS[i].to_normalised(f_sent))


@pytest.mark.parametrize("name", ["energy", "pd"])
def test_batched_law_terms_match_law_terms_row_by_row(name: str) -> None:
    """control.csv's term columns come from ``law_kernel_rows`` over a batch of states (the mission's log)."""
    from mavlift.control.kernels import law_kernel_rows
    from mavlift.control.laws import TERM_NAMES, law_terms, term_gains
    from mavlift.model.params import State

    rng = np.random.default_rng(5)
    law = S.law(name)
    states = [State(q=rng.uniform(-1, 1, 7) + np.r_[S.start.q[:4], 0, 0, 0], q_dot=rng.normal(size=7))
              for _ in range(7)]  # fmt: skip
    gains = np.array(list(term_gains(law).values()))
    out = np.empty((len(states), 4 * len(TERM_NAMES)))
    law_kernel_rows(law.kernel_spec().law_id, gains, np.array([st.x for st in states]), S.target.as_array(), out)
    for row, st in zip(out, states, strict=True):
        terms = law_terms(law, st, S.target)
        assert np.allclose(row, np.concatenate([terms[n] for n in TERM_NAMES]), atol=1e-12)


def test_the_output_vector_layout_is_the_step_outputs() -> None:
    """The loop reads the kernel's vector through ``OUT``; ``StepOutput`` is built from the same vector."""
    from mavlift.offboard.step import OUT, pack_snapshot, plan_step, step_vector

    plan = plan_step(MAPS, S.law("energy"), S.target, S.controller_params, S.limits, TMAPS, HOLD)
    v = step_vector(plan, pack_snapshot(snaps(east1=0.3, ve1=0.1), SWING))
    o = step(east1=0.3, ve1=0.1)
    assert np.array_equal(v[OUT.X : OUT.X + 14], o.state.x)
    assert np.array_equal(v[OUT.Q1 : OUT.Q1 + 4], o.setpoints[0].q) and np.array_equal(
        v[OUT.Q2 : OUT.Q2 + 4], o.setpoints[1].q
    )
    assert (v[OUT.THR], v[OUT.THR + 1]) == (o.setpoints[0].thrust_norm, o.setpoints[1].thrust_norm)
    assert v[OUT.TA] == o.thrust_attitude.f1_n and v[OUT.LAT] == o.lateral_m[0] and v[OUT.TILT] == o.lateral_tilt_rad[0]
    assert v[OUT.FLAGS] == 0.0 and o.lateral_tilt_rad[0] != 0.0
