"""The emulator's physics (sim_plant.plant) and its internal flight controller (sim_plant.flight_control).

The central check is the tau = 0 equivalence: driving the plant from Python with mavlift's own law and
Remark 1 at a sampled rate must reproduce the offline simulator (``mavlift.sim.simulate`` with the same
``control_rate_hz`` and ``dt_s = 1/physics_rate_hz``), so the emulator adds nothing to the physics but
what it says it adds (inner-loop lag, thrust map, support, wind).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from mavlift.config import load_scenario
from mavlift.control import ActuatorLimits, remark1
from mavlift.frames import (
    PlaneMapping,
    euler_to_quaternion,
    plane_angle_to_quaternion,
    quaternion_to_euler,
    quaternion_to_plane_angle,
)
from mavlift.model import State, regularised_mass_matrix
from mavlift.sim import Disturbance, simulate
from mavlift.sim.disturbance import pack_disturbances
from mavlift.sim.scenario import Scenario
from sim_plant import flight_control as fc
from sim_plant.plant import GustConfig, Plant, PlantConfig, VehicleModel, default_mappings
from sim_plant.plant_step import STEP_NONFINITE, impact_kernel, step_kernel

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
RATE_HZ = 500.0  # physics
CTRL_HZ = 250.0  # the sampled law of the equivalence runs


@pytest.fixture(scope="module")
def g1() -> Scenario:
    return load_scenario(CONFIGS / "paper_group1.toml")


@pytest.fixture(scope="module")
def g3() -> Scenario:
    return load_scenario(CONFIGS / "paper_group3.toml")


def ideal_config(s: Scenario, **kw: object) -> PlantConfig:
    """tau = 0 and the scenario's own thrust and tilt limits, so the inner loop adds nothing."""
    vm = VehicleModel(tau_s=0.0, tilt_max_rad=s.limits.tilt_max_rad, max_thrust_n=max(s.limits.f_max_n))
    return PlantConfig(physics_rate_hz=RATE_HZ, vehicles=(vm, vm), **kw)  # type: ignore[arg-type]


def sampled(s: Scenario, duration_s: float) -> Scenario:
    """The offline twin of a plant run: same step, same sampled law, outputs at every control sample."""
    return s.with_(dt_s=1 / RATE_HZ, control_rate_hz=CTRL_HZ, output_dt_s=1 / CTRL_HZ, duration_s=duration_s)


def fly_law(plant: Plant, s: Scenario, law_name: str = "energy") -> tuple[np.ndarray, np.ndarray]:
    """Every 1/CTRL_HZ: law.update + Remark 1 (nominal params, scenario limits) -> command_plane -> step.

    Returns the sample times and the states (n, 14) at every sample, the last one included.
    """
    law = s.law(law_name)
    every = s.ctrl_every
    ts, xs = [], []
    for _ in range(s.n_steps // every):
        st = plant.paper_state()
        ts.append(plant.t_s)
        xs.append(st.x)
        ta = remark1(law.update(st, s.target), s.controller_params, s.limits)
        plant.command_plane(0, ta.phi1_rad, ta.f1_n)
        plant.command_plane(1, ta.phi2_rad, ta.f2_n)
        plant.step(every)
    ts.append(plant.t_s)
    xs.append(plant.paper_state().x)
    return np.array(ts), np.array(xs)


# --- configuration and the thrust map ---------------------------------------------------------------------


def test_default_thrust_map_hovers_at_half_with_half_the_payload(g1: Scenario) -> None:
    p = g1.params
    for i, m in enumerate((p.m1, p.m2)):
        tm = VehicleModel().thrust_map(p, i)
        share = (m + p.m3 / 2) * p.g
        assert tm.max_thrust_n == pytest.approx(share / 0.5)
        assert tm.to_newtons(0.5) == pytest.approx(share)
    assert VehicleModel(max_thrust_n=300.0).thrust_map(p, 0).max_thrust_n == 300.0


@pytest.mark.parametrize(
    "kw",
    [{"tau_s": -0.1}, {"tau_s": math.nan}, {"tilt_max_rad": 0.0}, {"tilt_max_rad": 2.0},
     {"hover_thrust_norm": 1.0}, {"hover_thrust_norm": 0.0}, {"max_thrust_n": -1.0}, {"max_thrust_n": math.inf}],
)  # fmt: skip
def test_vehicle_model_rejects_bad_values(kw: dict[str, float]) -> None:
    with pytest.raises(ValueError, match="vehicle"):
        VehicleModel(**kw)  # type: ignore[arg-type]


def test_plant_config_rejects_bad_values() -> None:
    with pytest.raises(ValueError, match="physics_rate_hz"):
        PlantConfig(physics_rate_hz=0.0)
    with pytest.raises(ValueError, match="wind_force_n"):
        PlantConfig(wind_force_n=(0.0, math.nan, 0.0, 0.0))
    with pytest.raises(ValueError, match="wind_force_n"):
        PlantConfig(wind_force_n=(0.0, 0.0))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"gust\.duration_s"):
        GustConfig((1.0, 0.0, 0.0, 0.0), period_s=1.0, duration_s=2.0)
    with pytest.raises(ValueError, match=r"gust\.period_s"):
        GustConfig((1.0, 0.0, 0.0, 0.0), period_s=0.0, duration_s=0.0)


# --- command validation ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("q", "thrust"),
    [([1, 0, 0, 0], math.nan), ([1, 0, 0, 0], -0.01), ([1, 0, 0, 0], 1.01), ([1, 0, 0, 0], math.inf),
     ([0, 0, 0, 0], 0.5), ([2, 0, 0, 0], 0.5), ([0.9, 0, 0, 0], 0.5), ([math.nan, 0, 0, 0], 0.5),
     ([1, 0, 0], 0.5), ([1, 0, 0, math.inf], 0.5)],
)  # fmt: skip
def test_bad_attitude_commands_never_reach_the_physics(g1: Scenario, q: list[float], thrust: float) -> None:
    plant = Plant(g1)
    plant.command_attitude(0, np.array([1.0, 0, 0, 0]), 0.6)  # a good command that must stay in force
    before = plant.thrust_n(0)
    with pytest.raises(ValueError, match="vehicle 0"):
        plant.command_attitude(0, np.array(q, dtype=float), thrust)
    assert plant.thrust_n(0) == before
    plant.step(50)
    assert np.all(np.isfinite(plant.paper_state().x))


@pytest.mark.parametrize(("phi", "f"), [(math.nan, 10.0), (0.0, math.nan), (4.0, 10.0), (0.0, -1.0), (0.0, 1e6)])
def test_bad_plane_commands_raise(g1: Scenario, phi: float, f: float) -> None:
    plant = Plant(g1)
    with pytest.raises(ValueError):
        plant.command_plane(1, phi, f)
    assert plant.thrust_n(1) == 0.0
    with pytest.raises(ValueError, match="vehicle index"):
        plant.command_plane(2, 0.0, 0.0)


def test_command_attitude_maps_quaternions_to_the_mirrored_plane_angles(g1: Scenario) -> None:
    plant = Plant(g1, PlantConfig(vehicles=(VehicleModel(tau_s=0.0), VehicleModel(tau_s=0.0))))
    pitch = math.radians(10)
    # Out-of-plane roll and any yaw are ignored: the model is planar.
    q = euler_to_quaternion(math.radians(7), pitch, 0.0)
    plant.command_attitude(0, q, 0.5)
    plant.command_attitude(1, q, 0.25)
    assert plant.attitude_rad(0) == pytest.approx(pitch, abs=1e-12)
    assert plant.attitude_rad(1) == pytest.approx(-pitch, abs=1e-12)
    assert plant.thrust_n(0) == pytest.approx(0.5 * plant.thrust_maps[0].max_thrust_n)
    assert plant.thrust_n(1) == pytest.approx(0.25 * plant.thrust_maps[1].max_thrust_n)


# --- support: start, idle, release, touchdown -------------------------------------------------------------


def test_idle_vehicles_stay_on_their_supports_while_the_payload_swings(g1: Scenario) -> None:
    start = State(q=np.array([0.0, 8.0, 2.0, 8.0, math.radians(4), math.radians(-2), math.radians(3)]))
    plant = Plant(g1.with_(start=start))
    for i in range(2):
        plant.command_plane(i, *fc.idle_command())
    theta0 = plant.swing()[0]
    plant.step(2500)  # 5 s
    st = plant.paper_state()
    assert plant.on_support(0) and plant.on_support(1)
    np.testing.assert_array_equal(st.q[:4], start.q[:4])
    np.testing.assert_array_equal(st.q_dot[:4], 0.0)
    assert not np.allclose(st.theta, theta0, atol=1e-3), "the payload should swing freely below the held UAVs"
    k = plant.kinematics(0)
    assert k.on_support and np.allclose(k.position_ned_m, 0.0) and np.allclose(k.velocity_ned_m_s, 0.0)
    np.testing.assert_allclose(k.specific_force_frd_m_s2, [0.0, 0.0, -g1.params.g], atol=1e-12)
    np.testing.assert_allclose(k.attitude_q, [1.0, 0.0, 0.0, 0.0], atol=1e-12)


def test_release_needs_the_vertical_thrust_above_the_weight_share(g1: Scenario) -> None:
    plant = Plant(g1, PlantConfig(vehicles=(VehicleModel(tau_s=0.0), VehicleModel(tau_s=0.0))))
    share = g1.params.hover_thrust_n
    tilt = math.radians(20)
    # UAV 1: enough thrust, but tilted so that the vertical part is just below its share.
    plant.command_plane(0, tilt, 0.999 * share[0] / math.cos(tilt))
    plant.command_plane(1, 0.0, 1.001 * share[1])
    plant.step(500)
    assert plant.on_support(0)
    assert not plant.on_support(1)
    assert plant.last_release_s(1) == 0.0 and math.isnan(plant.last_release_s(0))
    assert plant.paper_state().q[3] > 8.0


def test_touchdown_stops_the_vehicle_at_its_support_height(g1: Scenario) -> None:
    plant = Plant(g1, PlantConfig(vehicles=(VehicleModel(tau_s=0.0), VehicleModel(tau_s=0.0))))
    share = g1.params.hover_thrust_n
    for i in range(2):
        plant.command_plane(i, 0.0, 1.2 * share[i])
    plant.step(500)
    assert plant.paper_state().q[1] > 8.5
    for i in range(2):
        plant.command_plane(i, 0.0, 0.7 * share[i])  # sink
    for _ in range(5000):
        plant.step(1)
        if plant.on_support(0) and plant.on_support(1):
            break
    st = plant.paper_state()
    assert plant.on_support(0) and plant.on_support(1)
    assert st.q[1] == 8.0 and st.q[3] == 8.0
    np.testing.assert_array_equal(st.q_dot[:4], 0.0)
    assert plant.last_touchdown_s(0) > 1.0
    # Held again: thrust below the share keeps it there.
    plant.step(500)
    assert plant.on_support(0) and plant.paper_state().q[1] == 8.0


def test_touchdown_impulse_conserves_the_free_coordinates_momentum(g1: Scenario) -> None:
    """The plastic impact acts on the landing vehicle's coordinates only: the generalised momentum
    M q_dot of every coordinate that stays free is unchanged, and the landing vehicle stops."""
    rng = np.random.default_rng(3)
    prm = g1.params.as_array()
    for other_held in (False, True):
        for i in (0, 1):
            q = np.concatenate([rng.uniform(-3, 3, 4), rng.uniform(-0.6, 0.6, 3)])
            qd = rng.uniform(-1, 1, 7)
            held = np.array([False, False])
            held[1 - i] = other_held
            if other_held:
                qd[2 * (1 - i) : 2 * (1 - i) + 2] = 0.0
            x = np.concatenate([q, qd])
            impact_kernel(x, i, held, prm)
            M = regularised_mass_matrix(q, g1.params)
            fixed = {2 * i, 2 * i + 1} | ({2 * (1 - i), 2 * (1 - i) + 1} if other_held else set())
            free = [j for j in range(7) if j not in fixed]
            np.testing.assert_allclose((M @ x[7:])[free], (M @ qd)[free], atol=1e-10)
            assert x[7 + 2 * i] == 0.0 and x[8 + 2 * i] == 0.0


# --- the tau = 0 equivalence with the offline simulator -------------------------------------------------


def test_ideal_plant_reproduces_the_offline_simulation_group1(g1: Scenario) -> None:
    """Group 1, 100 s, energy law sampled at 250 Hz, RK4 at 500 Hz: positions within 1 mm (measured: 0).

    The plant starts as an emulated vehicle does, on its supports; the law's first command has
    u2 = u4 = -k_p2 atan(8 - 10) = +5.5 N > 0, so both are released before the first step and the 7-DOF
    model holds from t = 0, exactly as offline. Neither comes back down to its support (z >= 8 m).
    """
    s = sampled(g1, g1.duration_s)
    ref = simulate(s, "energy")
    plant = Plant(s, ideal_config(s))
    assert plant.on_support(0) and plant.on_support(1)
    ts, xs = fly_law(plant, s)
    assert plant.last_release_s(0) == 0.0 and plant.last_release_s(1) == 0.0
    assert math.isnan(plant.last_touchdown_s(0)) and math.isnan(plant.last_touchdown_s(1))
    assert ref.t.shape == ts.shape
    np.testing.assert_allclose(ts, ref.t, atol=1e-9)
    pos_err = np.abs(xs[:, :4] - ref.q[:, :4]).max()
    ang_err = np.abs(xs[:, 4:7] - ref.q[:, 4:]).max()
    assert pos_err < 1e-3, f"plant vs offline: max position error {pos_err * 1e3:.3g} mm"
    assert ang_err < 1e-4
    # The run is not trivial: it reaches the targets with the paper's swing.
    np.testing.assert_allclose(xs[-1, :4], s.target.as_array(), atol=1e-3)
    assert np.abs(xs[:, 4:7]).max() > math.radians(1)


def test_ideal_plant_reproduces_the_group3_kicks_airborne(g3: Scenario) -> None:
    """Group 3's angle kick at 30 s lands at the same instant as offline (start free, as offline)."""
    s = sampled(g3, 32.0)
    ref = simulate(s, "energy")
    plant = Plant(s, ideal_config(s, start_on_support=False))
    _, xs = fly_law(plant, s)
    assert np.abs(xs - np.column_stack([ref.q, ref.q_dot])).max() < 1e-9
    k30 = round(30.0 * CTRL_HZ)
    assert xs[k30, 4] - xs[k30 - 1, 4] > math.radians(4), "the 5 deg kick must show at t = 30 s"


def test_wind_and_gusts_are_the_offline_force_disturbances(g1: Scenario) -> None:
    """A constant wind equals a 'force' disturbance over the whole run; each gust pulse equals one.

    The pulse edges sit between RK stage times (0.1 ms off the 1 ms grid) so that the two ways of writing
    the same window cannot round an edge differently; on the grid they may differ by one stage.
    """
    dur = 6.0
    wind = (3.0, -2.0, 1.0, 0.5)
    gust = GustConfig(force_n=(8.0, 0.0, -4.0, 2.0), period_s=2.0, duration_s=0.5003, start_s=0.8011)
    rows = [Disturbance("force", 0.0, 1e9, wind)]
    rows += [Disturbance("force", t0, t0 + 0.5003, gust.force_n) for t0 in (0.8011, 2.8011, 4.8011)]
    s = sampled(g1, dur)
    ref = simulate(s.with_(disturbances=tuple(rows)), "energy")
    plant = Plant(s, ideal_config(s, wind_force_n=wind, gust=gust, start_on_support=False))
    _, xs = fly_law(plant, s)
    no_wind = simulate(s, "energy")
    assert np.abs(no_wind.q - ref.q).max() > 1e-2, "the disturbance must matter"
    assert np.abs(xs[:, :7] - ref.q).max() < 1e-9


# --- the inner loop -----------------------------------------------------------------------------------------


def test_attitude_follows_a_first_order_lag_with_the_tilt_limit(g1: Scenario) -> None:
    tau = 0.05
    vm = VehicleModel(tau_s=tau, tilt_max_rad=math.radians(30))
    plant = Plant(g1, PlantConfig(vehicles=(vm, vm)))
    share = g1.params.hover_thrust_n
    step_rad = math.radians(10)
    plant.command_plane(0, step_rad, share[0])
    plant.command_plane(1, math.radians(80), share[1])  # beyond the limit: the lag aims at 30 deg
    ts, phis = [], []
    for _ in range(100):  # 0.2 s = 4 tau
        plant.step(1)
        ts.append(plant.t_s)
        phis.append((plant.attitude_rad(0), plant.attitude_rad(1)))
    t = np.array(ts)
    phi = np.array(phis)
    expect = 1.0 - np.exp(-t / tau)
    np.testing.assert_allclose(phi[:, 0], step_rad * expect, atol=1e-12)
    np.testing.assert_allclose(phi[:, 1], math.radians(30) * expect, atol=1e-12)
    # Telemetry: the reported attitude and its rate are those of the lag.
    k = plant.kinematics(0)
    assert quaternion_to_plane_angle(k.attitude_q, 0, plant.mappings[0])[0] == pytest.approx(phi[-1, 0], abs=1e-12)
    # UAV 1 with y_axis north and yaw 0: phi1 = pitch, so the body rate is a pitch rate.
    rate = (step_rad - phi[-1, 0]) / tau
    np.testing.assert_allclose(k.angular_rate_frd_rad_s, [0.0, rate, 0.0], atol=1e-6 * abs(rate) + 1e-12)
    k2 = plant.kinematics(1)
    rate2 = (math.radians(30) - phi[-1, 1]) / tau
    np.testing.assert_allclose(k2.angular_rate_frd_rad_s, [0.0, -rate2, 0.0], atol=1e-6 * abs(rate2) + 1e-12)


def test_angular_rate_matches_the_attitude_derivative_at_any_heading(g1: Scenario) -> None:
    maps = (PlaneMapping(yaw_rad=0.7, origin_z_m=8.0), PlaneMapping(y_axis="east", yaw_rad=-2.9, origin_y_m=2.0))
    plant = Plant(g1, PlantConfig(vehicles=(VehicleModel(tau_s=0.2), VehicleModel(tau_s=0.2)), mappings=maps))
    for i in range(2):
        plant.command_plane(i, math.radians(25), 0.0)
    plant.step(5)
    for i in range(2):
        k0 = plant.kinematics(i)
        phi0 = plant.attitude_rad(i)
        rate = plant.attitude_rate_rad_s(i)
        h = 1e-5
        q_a = plane_angle_to_quaternion(phi0 - h * rate, i, maps[i])
        q_b = plane_angle_to_quaternion(phi0 + h * rate, i, maps[i])
        if q_a @ q_b < 0:
            q_b = -q_b
        # omega_frd = 2 vec(conj(q) dq/dt)
        w, x, y, z = k0.attitude_q
        dq = (q_b - q_a) / (2 * h)
        conj = np.array([[w, x, y, z], [-x, w, z, -y], [-y, -z, w, x], [-z, y, -x, w]])  # rows of conj(q) (x) .
        omega = 2 * (conj @ dq)[1:]
        np.testing.assert_allclose(k0.angular_rate_frd_rad_s, omega, atol=1e-6)
        assert np.linalg.norm(omega) > 0.5


def test_inner_loop_lag_changes_the_closed_loop_swing(g1: Scenario) -> None:
    """The lag is visible in the closed loop: the peak swing of group 1 (first 20 s) moves measurably."""
    s = sampled(g1, 20.0)
    peaks = {}
    for tau in (0.0, 0.05, 0.15):
        vm = VehicleModel(tau_s=tau, tilt_max_rad=s.limits.tilt_max_rad, max_thrust_n=max(s.limits.f_max_n))
        plant = Plant(s, PlantConfig(physics_rate_hz=RATE_HZ, vehicles=(vm, vm)))
        _, xs = fly_law(plant, s)
        assert np.all(np.isfinite(xs))
        peaks[tau] = float(np.abs(xs[:, 4:7]).max())
    assert abs(peaks[0.05] - peaks[0.0]) > 0.01 * peaks[0.0], peaks
    assert abs(peaks[0.15] - peaks[0.0]) > abs(peaks[0.05] - peaks[0.0]), peaks


# --- frames at the telemetry edge ---------------------------------------------------------------------------


def test_default_mappings_put_each_origin_at_its_start(g1: Scenario) -> None:
    plant = Plant(g1, PlantConfig(vehicles=(VehicleModel(tau_s=0.0), VehicleModel(tau_s=0.0))))
    for i in range(2):
        assert plant.mappings[i].y_axis == "north"
        np.testing.assert_array_equal(plant.kinematics(i).position_ned_m, [0.0, 0.0, 0.0])
    share = g1.params.hover_thrust_n
    plant.command_plane(0, math.radians(5), 1.3 * share[0])
    plant.command_plane(1, math.radians(5), 1.3 * share[1])
    plant.step(400)
    st = plant.paper_state()
    for i in range(2):
        k = plant.kinematics(i)
        y, z = st.q[2 * i], st.q[2 * i + 1]
        np.testing.assert_allclose(k.position_ned_m, [y - g1.start.q[2 * i], 0.0, -(z - 8.0)], atol=1e-12)
        np.testing.assert_allclose(k.velocity_ned_m_s, [st.q_dot[2 * i], 0.0, -st.q_dot[2 * i + 1]], atol=1e-12)
        roll, pitch, yaw = quaternion_to_euler(k.attitude_q)
        assert roll == pytest.approx(0.0, abs=1e-12) and yaw == pytest.approx(0.0, abs=1e-12)
        assert pitch == pytest.approx(math.radians(5) if i == 0 else -math.radians(5), abs=1e-12)
        qdd = plant.accelerations()
        np.testing.assert_allclose(k.acceleration_ned_m_s2, [qdd[2 * i], 0.0, -qdd[2 * i + 1]], atol=1e-12)
    # UAV 1 tilted by +phi pushes toward paper -Y, UAV 2 toward +Y (the mirrored convention).
    assert st.q[0] < 0.0 < st.q[2] - 2.0
    east = default_mappings(g1.start, "east", 0.5)
    assert [(m.y_axis, m.origin_y_m, m.origin_z_m, m.yaw_rad) for m in east] == [
        ("east", 0.0, 8.0, 0.5),
        ("east", 2.0, 8.0, 0.5),
    ]


def test_telemetry_is_refreshed_when_either_vehicle_is_commanded(g1: Scenario) -> None:
    """The payload couples the vehicles: a new command to UAV 1 changes UAV 2's acceleration at once."""
    plant = Plant(g1, PlantConfig(start_on_support=False))
    share = g1.params.hover_thrust_n
    plant.command_plane(0, 0.0, share[0])
    plant.command_plane(1, 0.0, share[1])
    a_before = plant.kinematics(1).acceleration_ned_m_s2.copy()
    plant.command_plane(0, 0.0, 1.5 * share[0])
    a_after = plant.kinematics(1).acceleration_ned_m_s2
    # In the model the payload's height is the mean of the UAVs' (minus the chain): UAV 1 speeding up
    # makes the payload's inertia hold UAV 2 back, (m2 + m3/4) z2_ddot = -(m3/4) z1_ddot at theta = 0.
    assert abs(a_after[2] - a_before[2]) > 0.1
    np.testing.assert_allclose(a_after[[0, 2]], [plant.accelerations()[2], -plant.accelerations()[3]], atol=1e-12)


# --- robustness and the uncompiled path -----------------------------------------------------------------


def test_nonfinite_state_is_reported_by_the_kernel(g1: Scenario) -> None:
    x = g1.start.x.copy()
    x[5] = math.nan
    status, done = step_kernel(
        10, 0, 0.002, x, np.zeros(2), np.array([False, False]), np.array([0.0, 0.0, 100.0, 100.0]),
        np.array([[0.0, 1.0, 8.0], [0.0, 1.0, 8.0]]), g1.params.as_array(), pack_disturbances((), g1.params),
        np.zeros(1, dtype=np.bool_), np.array([0.0] * 9 + [1.0, 0.0]), np.zeros((2, 2)),
    )  # fmt: skip
    assert status == STEP_NONFINITE and done == 1


_NO_JIT_SCRIPT = """
import json, math, sys
from mavlift.config import load_scenario
from sim_plant.plant import Plant, PlantConfig, VehicleModel, GustConfig
s = load_scenario(sys.argv[1])
p = Plant(s, PlantConfig(gust=GustConfig((4.0, 0.0, 0.0, 1.0), 0.1, 0.03)))
share = s.params.hover_thrust_n
p.command_plane(0, 0.1, 1.2 * share[0]); p.command_plane(1, -0.05, 1.1 * share[1])
p.step(150)
p.command_plane(0, 0.0, 0.5 * share[0]); p.command_plane(1, 0.0, 0.0)
p.step(400)
print(json.dumps([p.paper_state().x.tolist(), [p.on_support(0), p.on_support(1)], p.last_touchdown_s(1)]))
"""


def test_uncompiled_kernels_give_the_same_answer() -> None:
    """MAVLIFT_NO_JIT=1 runs the same kernel source as plain Python: same numbers, same events."""
    cfg = str(CONFIGS / "paper_group3.toml")
    out = {}
    for flag in ("0", "1"):
        env = {**os.environ, "MAVLIFT_NO_JIT": flag}
        r = subprocess.run([sys.executable, "-c", _NO_JIT_SCRIPT, cfg], env=env, capture_output=True, text=True,
                           timeout=120, check=True)  # fmt: skip
        out[flag] = json.loads(r.stdout.strip().splitlines()[-1])
    np.testing.assert_allclose(out["0"][0], out["1"][0], atol=1e-12)
    assert out["0"][1] == out["1"][1] == [True, True]
    assert out["0"][2] == out["1"][2]


# --- the internal flight controller ---------------------------------------------------------------------


@dataclass(frozen=True)
class Mission:
    """What a takeoff-hold-land run did: the plant at the end and what was seen on the way."""

    plant: Plant
    peak_swing: float  # max |theta| [rad]
    z_max: float  # highest UAV [m]
    finite: bool
    t_hold: float  # [s]
    t_land: float  # [s]
    land_vz: np.ndarray  # z_dot of the free vehicles while landing [m/s]
    phase: str


def fly_mission(s: Scenario, cfg: PlantConfig, *, hold_s: float = 20.0, rate_hz: float = 50.0) -> Mission:
    """Takeoff -> Hold ``hold_s`` -> Land -> idle once on the support, as the emulated autopilot sequences it."""
    plant = Plant(s, cfg)
    lim = plant.flight_limits()
    gains, auto = fc.PositionGains(), fc.AutoSettings()
    every = round(cfg.physics_rate_hz / rate_hz)
    tko = [fc.takeoff_target(plant.plane_kinematics(i).y_m, plant.support_height_m(i), auto) for i in range(2)]
    phase, t_phase = "takeoff", 0.0
    peak_swing, z_max, land_vz = 0.0, -math.inf, []
    finite = True
    t_hold = t_land = math.nan
    while plant.t_s < 60.0:
        for i in range(2):
            k = plant.plane_kinematics(i)
            if phase == "takeoff":
                cmd = fc.takeoff_command(i, k, tko[i], s.params, gains, lim, auto)
            elif phase == "hold":
                cmd = fc.hold_command(i, k, tko[i], s.params, gains, lim)
            elif plant.on_support(i):
                cmd = fc.idle_command()
            else:
                cmd = fc.land_command(i, k, tko[i][0], s.params, gains, lim, auto)
                land_vz.append(k.z_dot_m_s)
            plant.command_plane(i, *cmd)
        plant.step(every)
        x = plant.paper_state().x
        finite &= bool(np.all(np.isfinite(x)))
        peak_swing = max(peak_swing, float(np.abs(x[4:7]).max()))
        z_max = max(z_max, x[1], x[3])
        if phase == "takeoff" and all(fc.takeoff_done(plant.plane_kinematics(i), tko[i], auto) for i in range(2)):
            phase, t_phase, t_hold = "hold", plant.t_s, plant.t_s
        elif phase == "hold" and plant.t_s - t_phase >= hold_s:
            phase, t_land = "land", plant.t_s
        elif phase == "land" and plant.on_support(0) and plant.on_support(1):
            plant.step(round(2.0 * cfg.physics_rate_hz))  # idle on the support for 2 s more
            break
    return Mission(plant, peak_swing, float(z_max), finite, t_hold, t_land, np.array(land_vz), phase)


def test_takeoff_hold_land_ends_on_the_supports_with_small_swing(g1: Scenario) -> None:
    """Both vehicles take off 2.5 m, hold 20 s under gust pulses (10 N on UAV 1, 1 s in every 10 s), land.

    Measured peak swing 0.84 deg; the bound of 5 deg is the one the brief asks for, with a margin for
    other gusts. The swing is undamped in the model, so what matters is that the controller does not pump it.
    """
    gust = GustConfig(force_n=(10.0, 0.0, 0.0, 0.0), period_s=10.0, duration_s=1.0, start_s=3.0)
    r = fly_mission(g1, PlantConfig(gust=gust))
    plant = r.plant
    assert r.finite and r.phase == "land"
    assert plant.on_support(0) and plant.on_support(1)
    st = plant.paper_state()
    assert st.q[1] == 8.0 and st.q[3] == 8.0
    assert r.z_max == pytest.approx(8.0 + 2.5, abs=0.05)  # MIS_TAKEOFF_ALT above the support
    assert r.peak_swing < math.radians(5)
    assert np.median(r.land_vz) == pytest.approx(-0.7, abs=0.02)  # MPC_LAND_SPEED
    # Horizontal hold under the gusts stays within a few decimetres of the takeoff point.
    assert abs(st.q[0] - 0.0) < 0.5 and abs(st.q[2] - 2.0) < 0.5


def test_the_flight_controller_does_not_pump_an_existing_swing(g1: Scenario) -> None:
    """Start with the payload swinging 3 deg: through takeoff, hold and landing it never grows past it."""
    start = State(q=np.array([0.0, 8.0, 2.0, 8.0, math.radians(3), math.radians(-3), math.radians(3)]))
    r = fly_mission(g1.with_(start=start), PlantConfig(), hold_s=10.0)
    assert r.finite and r.plant.on_support(0) and r.plant.on_support(1)
    assert r.peak_swing <= math.radians(3) * 1.02


def test_hold_controller_output_respects_its_limits(g1: Scenario) -> None:
    lim = ActuatorLimits(f_max_n=(245.0, 245.0), tilt_max_rad=math.radians(45))
    gains = fc.PositionGains()
    for i in range(2):
        phi, f = fc.hold_command(i, (0.0, 8.0, 0.0, 0.0), (100.0, -50.0), g1.params, gains, lim)
        assert abs(phi) <= math.radians(45) + 1e-12 and 0.0 <= f <= 245.0
        # Far toward +Y: UAV 1 tilts to negative phi (thrust toward +Y needs -phi1), UAV 2 to positive.
        assert (phi < 0) if i == 0 else (phi > 0)
        phi, f = fc.hold_command(i, (0.0, 8.0, 0.0, 0.0), (0.0, 8.0), g1.params, gains, lim)
        assert phi == pytest.approx(0.0, abs=1e-12)
        assert f == pytest.approx(g1.params.hover_thrust_n[i])
    with pytest.raises(ValueError):
        fc.hold_command(0, (math.nan, 8.0, 0.0, 0.0), (0.0, 8.0), g1.params, gains, lim)
