"""The swing observer (mavlift.estimation, docs/observer.md) against known truth.

The geometry against closed forms; the pair's dynamics at its hanging equilibrium (tensions m3 g / (2 cos alpha),
derived here); and the whole filter on offline flights of the 3-D plant (``tests/observer_flights.py``: MuJoCo
stepped offline under a PD position controller, sampled as PX4 streams it, with the plant's SIH-level IMU noise),
judged by the RMS angle error against the plant's own ``swing()`` while airborne with both cables taut. The
bounds are those docs/observer.md states.
"""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mavlift.errors import FieldError
from mavlift.estimation import ObserverParams, SwingObserver, VehicleSample
from mavlift.estimation import geometry as geo
from mavlift.estimation.observer import pair_accelerations
from mavlift.estimation.pair_model import (
    BY,
    BZ,
    D1,
    D2,
    N_STATE,
    TH1,
    TH2,
    TH3,
    V1Y,
    V1Z,
    W1,
    W2,
    W3,
)
from mavlift.frames import PlaneMapping

G = 9.80665
P = ObserverParams(m1=1.5, m2=1.5, m3=0.5, l0=1.2, l1=1.0, l2=1.0, l3=0.05, g=G)

# The bounds of docs/observer.md (RMS over the airborne, both-taut samples the observer calls valid) [deg]
BOUND_IDEAL_DEG = 2.0
BOUND_NOISY_DEG = (5.0, 5.0, 3.0)


# --- geometry -----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("cable", [1, 2])
@pytest.mark.parametrize("theta_deg", [-40.0, -5.0, 0.0, 12.0, 35.0])
def test_the_cable_angle_of_a_pull_is_the_angle_the_pull_was_made_at(cable: int, theta_deg: float) -> None:
    th = math.radians(theta_deg)
    fy, fz = geo.cable_pull(th, 3.0, cable)
    assert fz < 0  # a cable pulls its vehicle down, toward the payload
    # cable 1's end lies toward +Y for th1 > 0, cable 2's toward -Y for th2 > 0 (docs/interfaces.md)
    assert math.copysign(1.0, fy) == (math.copysign(1.0, th) * (1 if cable == 1 else -1)) or theta_deg == 0.0
    assert geo.cable_angle(fy, fz, cable) == pytest.approx(th, abs=1e-12)


def test_the_loop_closure_of_a_level_payload_under_plumb_cables_is_l0_across() -> None:
    dy, dz = geo.loop_closure(0.0, 0.0, 0.0, 1.2, 1.0, 1.0)
    assert (dy, dz) == pytest.approx((1.2, 0.0))
    # the payload tilted by th3 with plumb cables: vehicle 2's hook l0 sin th3 higher
    th3 = math.radians(20)
    dy, dz = geo.loop_closure(0.0, 0.0, th3, 1.2, 1.0, 1.0)
    assert (dy, dz) == pytest.approx((1.2 * math.cos(th3), 1.2 * math.sin(th3)))


def test_the_loop_closure_jacobian_is_its_derivative() -> None:
    th = (0.3, -0.2, 0.15)
    cols = geo.loop_closure_jacobian(*th, 1.2, 1.0, 0.9)
    h = 1e-6
    for k in range(3):
        up = list(th)
        dn = list(th)
        up[k] += h
        dn[k] -= h
        a, b = geo.loop_closure(*up, 1.2, 1.0, 0.9), geo.loop_closure(*dn, 1.2, 1.0, 0.9)
        assert ((a[0] - b[0]) / (2 * h), (a[1] - b[1]) / (2 * h)) == pytest.approx(cols[k], abs=1e-8)


def test_equal_vertical_pulls_hold_the_payload_level_and_a_stronger_cable_2_tilts_it_up_on_its_side() -> None:
    w = 0.5 * 0.5 * G
    assert geo.quasi_static_tilt((0.0, -w), (0.0, -w), 1.2, 0.05) == pytest.approx(0.0, abs=1e-12)
    th3 = geo.quasi_static_tilt((0.0, -w + 0.1), (0.0, -w - 0.1), 1.2, 0.05)
    assert th3 is not None and th3 > 0  # end 2 carried more: it rises, and the centre swings toward +Y
    assert geo.payload_torque(th3, (0.0, -w + 0.1), (0.0, -w - 0.1), 1.2, 0.05) == pytest.approx(0.0, abs=1e-12)
    # cables that push the payload down hold nothing up: no tilt to give
    assert geo.quasi_static_tilt((0.0, w), (0.0, w), 1.2, 0.05) is None


def test_the_pair_hanging_at_rest_under_hover_thrust_does_not_accelerate_and_each_cable_carries_its_share() -> None:
    alpha = math.radians(15)  # the formation wider than l0: both cables splayed by alpha
    x = np.zeros(N_STATE)
    # vehicle 1 at -Y, the ends inward: cable 1's end toward +Y (th1 > 0), cable 2's toward -Y (th2 > 0)
    x[TH1], x[TH2] = alpha, alpha
    tension = P.m3 * G / (2 * math.cos(alpha))
    # each rotor carries its vehicle and its cable's pull: u_i = -m_i g - F_i
    f1 = geo.cable_pull(alpha, tension, 1)
    f2 = geo.cable_pull(alpha, tension, 2)
    u1 = (-f1[0], P.m1 * G - f1[1])
    u2 = (-f2[0], P.m2 * G - f2[1])
    acc, t1, t2 = pair_accelerations(x, u1, u2, P)
    assert np.allclose(acc, 0.0, atol=1e-9)
    assert (t1, t2) == pytest.approx((tension, tension), rel=1e-9)


def test_a_level_payload_on_parallel_cables_swings_back_toward_plumb() -> None:
    x = np.zeros(N_STATE)
    x[TH1], x[TH2] = math.radians(20), -math.radians(20)  # both ends 20 deg toward +Y: a parallelogram
    u = ((0.0, (P.m1 + P.m3 / 2) * G), (0.0, (P.m2 + P.m3 / 2) * G))
    acc, _, _ = pair_accelerations(x, u[0], u[1], P)
    assert acc[2] < 0 and acc[3] > 0  # th1 back down, th2 back up: toward plumb
    # Equal parallel cables pull the attachments alike; with them at the centre's height (l3 -> 0) that is no
    # torque, and the payload does not rotate as it swings.
    flat = ObserverParams(m1=1.5, m2=1.5, m3=0.5, l0=1.2, l1=1.0, l2=1.0, l3=1e-9, payload_inertia_kg_m2=0.06)
    acc, _, _ = pair_accelerations(x, u[0], u[1], flat)
    assert abs(acc[4]) < 1e-6 * abs(acc[2])


def test_bad_observer_parameters_are_named_in_one_line() -> None:
    with pytest.raises(FieldError, match=r"^observer\.l0: must be a positive number, got -1"):
        ObserverParams(m1=1.5, m2=1.5, m3=0.5, l0=-1, l1=1.0, l2=1.0, l3=0.05)
    with pytest.raises(FieldError, match=r"^observer\.lifted_fraction: must be in \(0, 1\]"):
        ObserverParams(m1=1.5, m2=1.5, m3=0.5, l0=1.2, l1=1.0, l2=1.0, l3=0.05, lifted_fraction=2.0)
    with pytest.raises(FieldError, match=r"^observer\.accel_std_m_s2: must be 3 numbers"):
        ObserverParams(m1=1.5, m2=1.5, m3=0.5, l0=1.2, l1=1.0, l2=1.0, l3=0.05, accel_std_m_s2=(1.0,))  # type: ignore[arg-type]


def test_time_going_back_is_refused() -> None:
    obs = SwingObserver(P, (PlaneMapping(), PlaneMapping(origin_y_m=1.2)))
    s = VehicleSample((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, -G), (0.0, 0.0, -3.0), (0.0, 0.0, 0.0), P.m1 * G)
    obs.update(1.0, s, s)
    with pytest.raises(ValueError, match="time went back"):
        obs.update(0.5, s, s)


def test_a_vehicle_whose_imu_feels_only_its_rotors_has_a_slack_cable() -> None:
    """Hovering with nothing on the cable: the specific force is the rotors' alone, the pull is 0."""
    obs = SwingObserver(P, (PlaneMapping(), PlaneMapping(origin_y_m=1.2)))
    for k in range(100):
        s = VehicleSample((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, -G), (0.0, 0.0, -3.0), (0.0, 0.0, 0.0), P.m1 * G)
        e = obs.update(0.02 * k, s, s)
    assert not e.valid
    assert e.reason == "cable 1 and 2 slack"
    assert e.tension_n == (0.0, 0.0)


def test_a_misspelt_swing_source_is_one_line_naming_the_key_and_exit_2(tmp_path: Path) -> None:
    cfg = tmp_path / "bad.toml"
    text = (Path(__file__).resolve().parents[1] / "configs" / "px4_payload.toml").read_text()
    cfg.write_text(text.replace('swing = "required"', 'swing = "observe"', 1))
    r = subprocess.run([sys.executable, "-m", "mavlift", "mission", "run", str(cfg), "--emulator"], capture_output=True,
                       text=True, timeout=120)  # fmt: skip
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "mission.swing: must be one of 'required', 'disabled', 'observer'" in lines[0], r.stderr
    assert "did you mean 'observer'" in lines[0]


# --- offline flights of the 3-D plant ------------------------------------------------------------------------

mujoco = pytest.importorskip("mujoco", reason="the 3-D plant needs the mujoco wheel (pip install '.[payload3d]')")

from observer_flights import GROUND_S, Flight, Noise, fly  # noqa: E402


def _airborne(f: Flight) -> np.ndarray:
    """Airborne with both cables taut, after the lift-off (the payload's centre 0.3 m up)."""
    return f.truth_taut & (f.payload_z_m > 0.3)


def _rms_deg(f: Flight, mask: np.ndarray) -> np.ndarray:
    err = np.degrees(f.theta - f.truth_theta)[mask]
    return np.sqrt((err**2).mean(axis=0))


@pytest.fixture(scope="module")
def ideal() -> Flight:
    return fly(21.0, Noise.none())


@pytest.fixture(scope="module")
def noisy() -> Flight:
    return fly(21.0, Noise(), seed=1)


@pytest.fixture(scope="module")
def biased() -> Flight:
    return fly(21.0, Noise(z_bias_vehicle2_m=0.5), seed=2)


@pytest.mark.slow
def test_on_ideal_sensors_the_angles_are_within_the_ideal_bound(ideal: Flight) -> None:
    m = _airborne(ideal) & ideal.valid
    assert m.sum() > 0.5 * _airborne(ideal).sum(), "the observer called most of the airborne flight invalid"
    rms = _rms_deg(ideal, m)
    assert np.all(rms < BOUND_IDEAL_DEG), f"RMS error (th1, th2, th3) {rms.round(2)} deg beyond {BOUND_IDEAL_DEG}"
    t_err = np.sqrt(((ideal.tension - ideal.truth_tension)[m] ** 2).mean(axis=0))
    assert np.all(t_err < 0.1 * P.m3 * G / 2), f"tension RMS error {t_err.round(3)} N"


@pytest.mark.slow
def test_with_px4_like_imu_noise_the_angles_are_within_the_stated_bound(noisy: Flight) -> None:
    m = _airborne(noisy) & noisy.valid
    assert m.sum() > 0.5 * _airborne(noisy).sum(), "the observer called most of the airborne flight invalid"
    rms = _rms_deg(noisy, m)
    assert np.all(rms < BOUND_NOISY_DEG), f"RMS error (th1, th2, th3) {rms.round(2)} deg beyond {BOUND_NOISY_DEG}"


@pytest.mark.slow
def test_a_height_estimate_0_5_m_off_does_not_tilt_the_payload_estimate(biased: Flight) -> None:
    # From the relative position alone a 0.5 m disagreement reads asin(0.5 / 1.2) = 25 deg of tilt.
    m = _airborne(biased) & biased.valid & (biased.t_s > 8.0)  # the bias learned while the cables carry
    assert m.sum() > 0.3 * _airborne(biased).sum()
    rms = _rms_deg(biased, m)
    assert rms[2] < BOUND_NOISY_DEG[2], f"th3 RMS error {rms[2]:.2f} deg with a 0.5 m height bias"
    assert np.all(rms < BOUND_NOISY_DEG), f"RMS error (th1, th2, th3) {rms.round(2)} deg"


@pytest.mark.slow
def test_on_the_ground_the_cables_are_slack_and_the_observer_says_so(noisy: Flight) -> None:
    ground = noisy.t_s < GROUND_S  # standing on the ground, the cables slack
    assert not noisy.truth_taut[ground].any()
    assert not noisy.valid[ground].any()
    reasons = {r for r, g in zip(noisy.reasons, ground, strict=True) if g}
    assert reasons and all("slack" in r for r in reasons), reasons


@pytest.mark.slow
def test_while_the_payload_still_rests_on_the_ground_the_estimate_is_invalid(ideal: Flight) -> None:
    # taut cables with the payload's centre below 0.1 m: the ground still carries part of it (lift-off)
    lifting = ideal.truth_taut & (ideal.payload_z_m < 0.06)
    assert lifting.any(), "the flight has no lift-off with taut cables"
    assert not ideal.valid[lifting].any()


def test_state_indices_cover_the_state() -> None:
    assert sorted((TH1, TH2, TH3, V1Y, V1Z, W1, W2, W3, BY, BZ, D1, D2)) == list(range(N_STATE))


# --- flown on the observer: the 3-D plant behind the emulator --------------------------------------------------

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.slow
@pytest.mark.integration
def test_the_payload_mission_completes_on_the_observer_and_its_swing_meets_the_plant_truth(tmp_path: Path) -> None:
    """``swing = "observer"`` on configs/px4_payload.toml, the 3-D plant behind the emulator: COMPLETE, and the
    swing the law flew on within the issue's 2 deg RMS of the plant's truth (plant_truth.csv), judged by
    scripts/observer_vs_truth.py over the flight airborne with both cables taut."""
    cfg = tmp_path / "px4_payload_observer.toml"
    text = (REPO / "configs" / "px4_payload.toml").read_text()
    assert 'swing = "required"' in text
    cfg.write_text(text.replace('swing = "required"', 'swing = "observer"', 1))
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "mavlift", "mission", "run", str(cfg), "--emulator", "--out", str(out)],
                       capture_output=True, text=True, cwd=REPO, timeout=300)  # fmt: skip
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    assert json.loads((out / "summary.json").read_text())["exit_status"] == "COMPLETE"
    assert "swing=observer" in r.stderr
    cmp = subprocess.run([sys.executable, "scripts/observer_vs_truth.py", str(out)], capture_output=True, text=True,
                         cwd=REPO, timeout=120)  # fmt: skip
    assert cmp.returncode == 0, cmp.stderr
    n = int(re.search(r"; (\d+) of \d+ samples flying", cmp.stdout).group(1))  # type: ignore[union-attr]
    assert n > 100, cmp.stdout  # the observer was valid for a good part of the flight
    rms = [float(m.group(1)) for m in re.finditer(r"^\| th\d \| ([0-9.]+) \|", cmp.stdout, re.M)]
    assert len(rms) == 3 and max(rms) < 2.0, cmp.stdout
