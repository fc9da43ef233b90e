"""The ``payload`` law (docs/laws.md, "The payload law"): a built-in law beyond the paper, with memory.

Offline on the paper's model (group 1) unless said: it reaches the target with the payload level, carries a
payload the model gets 50 % wrong because of its integral (and not without it), removes a height difference
within seconds, and keeps that through 200 ms of latency each way and a 10 Hz loop on the emulator's plant.
Its command stays inside the bound its gains state, checked at load. The bridge steps its memory on vehicle
time and holds it outside the flight; one emulator mission flies a heavier payload than the controller knows.
"""

from __future__ import annotations

import collections
import dataclasses
import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mavlift.config import ConfigError, load_mission, load_scenario
from mavlift.control.laws import BEYOND_PAPER, law_memory
from mavlift.control.payload import PayloadGains, PayloadLaw, payload_bounds
from mavlift.control.registry import law_names
from mavlift.control.remarks import ForceCommand, remark1
from mavlift.model.params import State
from mavlift.offboard.step import N_SNAPSHOT, OUT, plan_step, step_vector
from mavlift.sim import simulate
from mavlift.sim.metrics import result_metrics
from mavlift.sim.scenario import Scenario
from sim_plant.plant import Plant, PlantConfig

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"


@pytest.fixture(scope="module")
def group1() -> Scenario:
    return load_scenario(CONFIGS / "paper_group1.toml")


def with_gains(s: Scenario, **changes: tuple[float, float]) -> Scenario:
    return s.with_(gains=dataclasses.replace(s.gains, payload=dataclasses.replace(s.payload_gains(), **changes)))


def payload_mass_off(s: Scenario, factor: float) -> Scenario:
    """The plant's payload ``factor`` times the controller's (which keeps the nominal m3)."""
    return s.with_(params=dataclasses.replace(s.params, m3=s.params.m3 * factor), nominal=s.params)


# --- the law and its contract ---------------------------------------------------------------------------------


def test_payload_is_a_builtin_stateful_law(group1: Scenario) -> None:
    assert "payload" in BEYOND_PAPER and "payload" in law_names()
    law = group1.law("payload")
    assert isinstance(law, PayloadLaw) and law.gains == group1.gains.payload
    mem = law_memory(law)
    assert mem is not None and law_memory(group1.law("pd")) is None
    st = State(q=group1.start.q + np.array([0.3, -0.2, 0.1, 0.4, 0.05, -0.02, 0.03]))
    # update() is the pure part: a fresh memory's first command, however often it is asked.
    assert law.update(st, group1.target) == law.update(st, group1.target) == mem.step(st, group1.target, 0.0)


def test_scipy_reference_integration_refuses_a_stateful_law(group1: Scenario) -> None:
    with pytest.raises(ValueError, match="keeps state"):
        simulate(group1.with_(duration_s=1.0), "payload", method="DOP853")


def test_memory_integrates_at_the_sample_times_and_holds_and_clamps(group1: Scenario) -> None:
    law = group1.law("payload")
    assert isinstance(law, PayloadLaw)
    low = State(q=np.array([*group1.target.as_array(), 0.0, 0.0, 0.0]) - np.array([0, 1.0, 0, 1.0, 0, 0, 0]))
    mem = law.memory()
    mem.step(low, group1.target, 10.0)
    mem.step(low, group1.target, 10.05)  # 0.05 s at k_i atan(1 m) on Z
    assert mem.w_n[1] == pytest.approx(0.05 * law.gains.k_i[1] * math.atan(1.0))
    mem.step(low, group1.target, 11.0, hold=True)
    assert mem.w_n[1] == pytest.approx(0.05 * law.gains.k_i[1] * math.atan(1.0))  # held: nothing integrated
    held = mem.w_n.copy()
    mem.step(low, group1.target, 12.0, hold=True)
    np.testing.assert_array_equal(mem.w_n, held)
    mem.step(low, group1.target, 50.0)  # after a hold, nothing of the held time counts
    mem.step(low, group1.target, 50.05)
    assert mem.w_n[1] == pytest.approx(held[1] + 0.05 * law.gains.k_i[1] * math.atan(1.0))
    mem.step(low, group1.target, 60.0)  # a 10 s gap counts as max_dt_s only (a stalled link does not wind up)
    assert mem.w_n[1] == pytest.approx(held[1] + (0.05 + mem.max_dt_s) * law.gains.k_i[1] * math.atan(1.0))
    for k in range(2000):
        mem.step(low, group1.target, 60.0 + 0.1 * (k + 1))
    assert mem.w_n[1] == pytest.approx(law.gains.w_max[1])


def test_the_command_never_leaves_its_stated_bound(group1: Scenario) -> None:
    law = group1.law("payload")
    assert isinstance(law, PayloadLaw)
    b = payload_bounds(law.gains, group1.controller_params)
    assert b.satisfied
    rng = np.random.default_rng(3)
    worst = np.zeros(2)
    for _ in range(3000):
        x = rng.normal(0.0, 1.0, 14) * np.r_[np.full(4, 50.0), np.full(3, 0.8), np.full(4, 30.0), np.full(3, 5.0)]
        w = rng.uniform(-1.0, 1.0, 2) * np.array(law.gains.w_max)
        u, _ = law.command(State.from_x(x), group1.target, w)
        worst = np.maximum(worst, np.abs([[u.u1, u.u2], [u.u3, u.u4]]).max(axis=0))
        ta = remark1(u, group1.controller_params, group1.limits)
        assert min(ta.a1_n, ta.a2_n) >= min(b.vertical_margin_n)  # Remark 1's denominator stays positive
        assert max(abs(ta.phi1_rad), abs(ta.phi2_rad)) <= max(b.tilt_max_rad) + 1e-12
    assert (worst < [b.u_y_max_n, b.u_z_max_n]).all()
    assert (worst > 0.8 * np.array([b.u_y_max_n, b.u_z_max_n])).all(), "the random states come near the bound"


# --- closed loop, offline ------------------------------------------------------------------------------------


def test_reaches_the_target_with_the_payload_level(group1: Scenario) -> None:
    s = group1.with_(duration_s=60.0)
    r = simulate(s, "payload")
    m = result_metrics(r, s)
    assert r.status.name == "COMPLETE" and max(m.final_error_m) < 0.01
    assert m.settling_time_5cm_s is not None
    assert np.degrees(np.abs(r.q[r.t > 45.0, 6])).max() < 0.1  # th3 -> 0
    assert m.peak_theta_deg[2] < 3.0 and m.clipped_fraction == 0.0


@pytest.mark.parametrize("factor", [0.5, 1.5])
def test_a_payload_the_model_gets_50_percent_wrong_is_carried_by_the_integral(group1: Scenario, factor: float) -> None:
    s = payload_mass_off(group1, factor).with_(duration_s=60.0)
    r = simulate(s, "payload")
    m = result_metrics(r, s)
    assert r.status.name == "COMPLETE" and max(m.final_error_m) < 0.01
    # Without the integral the same law sags (or floats) by the weight error over its position stiffness.
    off = simulate(with_gains(s, k_i=(0.0, 0.0)), "payload")
    assert max(result_metrics(off, s).final_error_m) > 0.2


def test_a_height_difference_decays_within_5_s(group1: Scenario) -> None:
    q = np.concatenate([group1.target.as_array(), np.zeros(3)])
    q[3] += 0.01
    s = group1.with_(start=State(q), duration_s=20.0)
    r = simulate(s, "payload")
    w = np.abs(r.q[:, 3] - r.q[:, 1])
    assert w[r.t >= 5.0].max() < 0.01 / math.e
    # The trim on the position estimates is what does it on the paper's model (whose angles say nothing
    # about the relative height): without it the difference stays.
    r0 = simulate(with_gains(s, k_t=(0.0, 0.0)), "payload")
    assert abs(r0.q[-1, 3] - r0.q[-1, 1]) > 0.009


def test_the_angles_hold_the_relative_geometry_not_the_position_estimates(group1: Scenario) -> None:
    """The formation loop acts on the relative position the cable angles give: a payload tilted 5 deg (its
    right end high, cables plumb: the vehicles' geometry of a bar l0 long) makes UAV 2 push down and UAV 1
    up, while the position estimates, level and on target, ask for nothing."""
    law = group1.law("payload")
    q = np.array([*group1.target.as_array(), 0.0, 0.0, math.radians(5.0)])
    u = law.update(State(q=q), group1.target)
    assert u.u4 < 0 < u.u2
    blind = with_gains(group1, k_f=(0.0, 0.0)).law("payload").update(State(q=q), group1.target)
    assert abs(blind.u4 - blind.u2) < 0.1 * abs(u.u4 - u.u2)


def fly_delayed(s: Scenario, rate_hz: float, latency_s: float, duration_s: float) -> tuple[float, float, bool]:
    """The law on the emulator's plant, sampled at ``rate_hz``, state and command each ``latency_s`` late:
    (peak |th3| [deg], final error [m], any sample clipped)."""
    plant = Plant(s, PlantConfig())
    mem = law_memory(s.law("payload"))
    assert mem is not None
    k = round(plant.config.physics_rate_hz / rate_hz)
    lag = round(latency_s * rate_hz)
    seen: collections.deque[State] = collections.deque()
    sent: collections.deque[tuple[float, float, float, float]] = collections.deque()
    ta0 = remark1(ForceCommand(0.0, 0.0, 0.0, 0.0), s.controller_params, s.limits)
    held, peak, clipped = (ta0.phi1_rad, ta0.f1_n, ta0.phi2_rad, ta0.f2_n), 0.0, False
    for _ in range(int(duration_s * rate_hz)):
        st = plant.paper_state()
        peak = max(peak, abs(math.degrees(st.q[6])))
        seen.append(st)
        if len(seen) > lag:
            ta = remark1(mem.step(seen.popleft(), s.target, plant.t_s), s.controller_params, s.limits)
            clipped |= ta.clipped
            sent.append((ta.phi1_rad, ta.f1_n, ta.phi2_rad, ta.f2_n))
        if len(sent) > lag:
            held = sent.popleft()
        plant.command_plane(0, held[0], held[1])
        plant.command_plane(1, held[2], held[3])
        plant.step(k)
    final = float(np.abs(plant.paper_state().q[:4] - s.target.as_array()).max())
    return peak, final, clipped


@pytest.mark.parametrize(("rate_hz", "latency_s"), [(250.0, 0.2), (10.0, 0.0)])
def test_200_ms_latency_or_a_10_hz_loop_neither_saturates_nor_swings_more(
    group1: Scenario, rate_hz: float, latency_s: float
) -> None:
    s = group1.with_(duration_s=30.0)
    base_peak, _, _ = fly_delayed(s, 250.0, 0.0, 30.0)
    peak, final, clipped = fly_delayed(s, rate_hz, latency_s, 30.0)
    assert not clipped and final < 0.05
    assert abs(peak - base_peak) < 0.5


# --- config: gains validated once, bounds checked at load -----------------------------------------------------


def config_with(tmp: Path, table: str) -> Path:
    text = (CONFIGS / "paper_group1.toml").read_text()
    text = re.sub(r"(?ms)^\[gains\.payload\].*?(?=^\[limits\])", table + "\n", text)
    p = tmp / "g.toml"
    p.write_text(text)
    return p


def test_gains_payload_is_read_and_missing_keys_take_the_scaled_defaults(tmp_path: Path) -> None:
    s = load_scenario(config_with(tmp_path, "[gains.payload]\nk_p = [7.0, 8.0]\n"))
    assert s.payload_gains().k_p == (7.0, 8.0)
    assert s.payload_gains().k_d == PayloadGains().k_d  # group 1 is the 25 kg system the defaults are for
    none = load_scenario(config_with(tmp_path, ""))
    assert none.gains.payload is None and none.payload_gains() == PayloadGains()


@pytest.mark.parametrize(
    ("table", "needle"),
    [
        ("k_p = [1.0]", "gains.payload.k_p: must be a list of 2 numbers"),
        ("k_i = [1.0, -2.0]", "gains.payload.k_i[1]: must be a non-negative"),
        ("u_max = [40.0, 0.0]", "gains.payload.u_max"),
        ("k_typo = [1.0, 1.0]", "k_typo"),
        ("u_max = [40.0, 130.0]", "the payload law's command bound reaches a vehicle's weight share"),
    ],
)
def test_bad_payload_gains_are_one_line(tmp_path: Path, table: str, needle: str) -> None:
    with pytest.raises(ConfigError) as exc:
        load_scenario(config_with(tmp_path, f"[gains.payload]\n{table}\n"))
    assert needle in str(exc.value) and "\n" not in str(exc.value)


def test_an_acknowledged_bound_loads(tmp_path: Path) -> None:
    s = load_scenario(config_with(tmp_path, "[gains.payload]\nu_max = [40.0, 130.0]\nacknowledge_bounds = true\n"))
    assert not payload_bounds(s.payload_gains(), s.controller_params).satisfied


@pytest.mark.slow
def test_cli_refuses_bad_payload_gains_with_exit_2_and_flies_good_ones(tmp_path: Path) -> None:
    bad = config_with(tmp_path, "[gains.payload]\nk_d = [1.0, nan]\n")
    r = subprocess.run([sys.executable, "-m", "mavlift", "simulate", str(bad), "--law", "payload", "--no-plots"],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)  # fmt: skip
    assert r.returncode == 2 and "gains.payload.k_d" in r.stderr and "Traceback" not in r.stderr
    good = tmp_path / "short.toml"
    good.write_text(re.sub(r"(?m)^duration_s\s*=.*$", "duration_s = 4.0", (CONFIGS / "paper_group1.toml").read_text()))
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "mavlift", "simulate", str(good), "--law", "payload", "--no-plots",
                        "--out", str(out)], capture_output=True, text=True, cwd=ROOT, timeout=120)  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert (out / "payload.csv").is_file()


# --- the bridge ----------------------------------------------------------------------------------------------


def test_the_bridge_steps_the_memory_on_vehicle_time_and_holds_it_outside_the_flight() -> None:
    cfg = load_mission(CONFIGS / "paper_group1.toml")
    s = cfg.scenario
    law = s.law("payload")
    maps = (cfg.vehicles[0].mapping, cfg.vehicles[1].mapping)
    tmaps = (cfg.vehicles[0].thrust_map, cfg.vehicles[1].thrust_map)
    plan = plan_step(maps, law, s.target, s.controller_params, s.limits, tmaps)
    assert plan.python_memory is not None
    snap = np.zeros(N_SNAPSHOT)  # both vehicles at their NED origins: below the targets
    first = step_vector(plan, snap, 100.0, hold=True)
    for t in (101.0, 102.0):
        held = step_vector(plan, snap, t, hold=True)
    np.testing.assert_array_equal(held[OUT.U : OUT.U_END], first[OUT.U : OUT.U_END])
    step_vector(plan, snap, 102.02)
    flown = step_vector(plan, snap, 102.04)
    assert plan.python_memory.w_n[1] > 0  # the payload is low: the integral pushes up
    assert flown[OUT.U2] > first[OUT.U2] and flown[OUT.U4] > first[OUT.U4]
    # A fresh plan has a fresh memory: the law's pure part.
    again = plan_step(maps, law, s.target, s.controller_params, s.limits, tmaps)
    np.testing.assert_array_equal(step_vector(again, snap, 0.0)[OUT.U : OUT.U_END], first[OUT.U : OUT.U_END])


@pytest.mark.integration
@pytest.mark.slow
def test_an_emulator_mission_carries_a_payload_heavier_than_the_controller_knows(tmp_path: Path) -> None:
    base = (CONFIGS / "paper_group1.toml").read_text()
    heavy = re.sub(r"(?m)^m3 = 5\.0 .*$", "m3 = 7.5", base, count=1)  # the plant's payload (the emulator's)
    assert heavy != base
    nominal = "\n[nominal]\nm1 = 10.0\nm2 = 10.0\nm3 = 5.0\nl0 = 2.0\nl1 = 8.0\nl2 = 8.0\nl3 = 3.0\n"
    cfg = tmp_path / "heavy.toml"
    cfg.write_text(heavy + nominal + '\n[mission]\nlaw = "payload"\n')
    run = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "mavlift", "mission", "run", str(cfg), "--emulator", "--out",
                        str(run)], capture_output=True, text=True, cwd=ROOT, timeout=600)  # fmt: skip
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    summary = json.loads((run / "summary.json").read_text())
    assert summary["exit_status"] == "COMPLETE"
    assert max(summary["final_error_m"]) < 0.05


# --- the 3-D plant (MuJoCo) behind its PX4-like attitude loop, in process ------------------------------------


def fly_3d(s: Scenario, duration_s: float, latency_s: float = 0.0, rate_hz: float = 100.0) -> dict[str, np.ndarray]:
    """The payload law flown from the ground on the 3-D plant (``Plant3dBackend``: MuJoCo, two Iris, cables that
    pull but never push, its PX4-like attitude controller), on the swing sensor's angles and the true vehicle
    states, sampled at ``rate_hz``, state and command each ``latency_s`` late. The plant's truth per sample:
    t, the vehicles' (Y, Z) (4), th3 [rad], the payload's height [m]."""
    pytest.importorskip("mujoco", reason="the 3-D plant needs the mujoco wheel (pip install -e '.[payload3d]')")
    from sim_plant.plant3d.backend import Plant3dBackend

    b = Plant3dBackend(s)
    mem = law_memory(s.law("payload"))
    assert mem is not None
    for i in range(2):
        b.set_armed(i, True)
    k = round(1.0 / (rate_hz * b.dt_s))
    lag = round(latency_s * rate_hz)
    seen: collections.deque[State] = collections.deque()
    sent: collections.deque[tuple[float, float, float, float]] = collections.deque()
    rows = []
    for _ in range(int(duration_s * rate_hz)):
        kin = [b.plane_kinematics(i) for i in range(2)]
        th, thd = b.swing()
        seen.append(State(q=np.array([kin[0].y_m, kin[0].z_m, kin[1].y_m, kin[1].z_m, *th]),
                          q_dot=np.array([kin[0].y_dot_m_s, kin[0].z_dot_m_s, kin[1].y_dot_m_s, kin[1].z_dot_m_s,
                                          *thd])))  # fmt: skip
        if len(seen) > lag:
            ta = remark1(mem.step(seen.popleft(), s.target, b.t_s), s.controller_params, s.limits)
            sent.append((ta.phi1_rad, ta.f1_n, ta.phi2_rad, ta.f2_n))
        if len(sent) > lag:
            held = sent.popleft()
            b.command_plane(0, held[0], min(held[1], b.thrust_maps[0].max_thrust_n))
            b.command_plane(1, held[2], min(held[3], b.thrust_maps[1].max_thrust_n))
        b.step(k)
        v = [b.world.vehicle(i).pos_ned_m for i in range(2)]
        rows.append((b.t_s, v[0][0], -v[0][2], v[1][0], -v[1][2], b.world.swing().theta_rad[2],
                     float(b.world.payload_pos_enu_m()[2])))  # fmt: skip
    b.close()
    a = np.array(rows)
    return {"t": a[:, 0], "xi": a[:, 1:5], "th3": a[:, 5], "payload_up": a[:, 6]}


def test_on_the_3d_plant_the_shipped_px4_gains_carry_the_payload_level_without_a_limit_cycle() -> None:
    # configs/px4_payload.toml's gains behind the 3-D plant's attitude loop (~0.25 s lag): from the ground to the
    # target, the payload lifted and level, then held still. Group 1's gains scaled to this mass held the spacing in a
    # +-0.8 m limit cycle here (period 2.6 s, the mission timed out) even without latency; flown with 100 ms each
    # way, the study's latency case (the PX4 SITL link is local; group 1's 200 ms case is the paper plant's).
    s = load_scenario(CONFIGS / "px4_payload.toml")
    r = fly_3d(s, 30.0, latency_s=0.1)
    late = r["t"] > 25.0
    tgt = s.target.as_array()
    xi = r["xi"][late]
    assert r["payload_up"][late].min() > 1.5  # carried, not left on the ground
    # Still: within 5 cm of the targets (true positions), no oscillation of the spacing left.
    assert np.abs(xi - tgt).max() < 0.05
    spacing = xi[:, 2] - xi[:, 0]
    assert np.ptp(spacing) < 0.02 and abs(spacing.mean() - (tgt[2] - tgt[0])) < 0.05
    airborne = r["payload_up"] > 0.1
    assert math.degrees(np.abs(r["th3"][airborne]).max()) < 5.0  # level all the way, lift-off included
