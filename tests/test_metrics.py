"""Metrics on hand-made signals whose answers are known without running the code."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from mavlift.sim.metrics import compute_metrics, metrics_table, settle_time, storage_monotonic, storage_rise


def test_settle_time_is_first_time_inside_band_for_good() -> None:
    t = np.arange(0, 10.0, 0.5)
    err = np.where(t < 3.0, 1.0, 0.01)
    err[10] = 1.0  # leaves the band at t = 5.0 once more
    assert settle_time(t, err, 0.05) == 5.5
    assert settle_time(t, np.zeros_like(t), 0.05) == 0.0
    assert settle_time(t, np.ones_like(t), 0.05) is None


def test_settle_time_needs_every_column() -> None:
    t = np.arange(5.0)
    err = np.array([[1, 0], [0, 1], [0, 1], [0, 0], [0, 0]], dtype=float)
    assert settle_time(t, err, 0.5) == 3.0


def test_storage_monotonic_ignores_disturbance_windows_only() -> None:
    t = np.arange(0, 10.0, 1.0)
    V = 10.0 - t
    assert storage_monotonic(t, V)
    V2 = V.copy()
    V2[5] += 3.0  # a rise at t = 5
    assert not storage_monotonic(t, V2)
    assert storage_monotonic(t, V2, breaks=[(5.0, 5.0)])
    assert not storage_monotonic(t, V2, breaks=[(7.0, 7.5)])


def test_compute_metrics_on_a_known_trajectory() -> None:
    t = np.linspace(0, 20, 2001)
    q = np.zeros((t.size, 7))
    target = np.array([2.0, 10.0, 4.0, 10.0])
    start = np.array([0.0, 8.0, 2.0, 8.0])
    # Every axis approaches its target as exp(-t): inside 2 % of a 2 m step (4 cm) when exp(-t) < 0.02.
    q[:, :4] = target - (target - start) * np.exp(-t)[:, None]
    q[:, 6] = np.radians(3.0) * np.exp(-t / 2) * np.cos(t)
    q[t >= 12, 6] = np.radians(1.0)  # a "disturbance" at 12 s that never decays
    m = compute_metrics(t, q, target, start, disturbances=[(12.0, 12.5)])
    assert abs(m.settling_time_2pct_s - np.log(50)) < 0.011  # type: ignore[operator]
    assert abs(m.settling_time_5cm_s - np.log(2 / 0.05)) < 0.011  # type: ignore[operator]
    assert m.peak_theta_deg[2] == pytest.approx(3.0)
    assert m.th3_recovery_s == (None,)
    assert m.final_error_m[0] < 1e-7
    table = metrics_table({"a": m, "b": m}, markdown=True)
    assert "not settled" in table and "\\|th3\\|" in table


def test_settling_in_the_mission_band_is_its_own_row_and_the_5cm_row_is_labelled_extra() -> None:
    """Issue 17.3: a flown mission is judged by its own band (``mission.settle_band_m``); the table says which,
    and the 5 cm figure stays only as a labelled extra row where the band is another."""
    t = np.linspace(0, 20, 2001)
    q = np.zeros((t.size, 7))
    target = np.array([2.0, 10.0, 4.0, 10.0])
    start = np.array([0.0, 8.0, 2.0, 8.0])
    q[:, :4] = target - (target - start) * np.exp(-t)[:, None]
    wide = compute_metrics(t, q, target, start, settle_band_m=0.3)
    assert wide.settle_band_m == 0.3
    assert abs(wide.settling_time_band_s - np.log(2 / 0.3)) < 0.011  # type: ignore[operator]
    assert abs(wide.settling_time_5cm_s - np.log(2 / 0.05)) < 0.011  # type: ignore[operator]
    text = metrics_table({"a": wide})
    assert "settling, mission band 0.3 m [s]" in text
    assert "settling 5 cm (extra, tighter than the mission's band) [s]" in text
    tight = compute_metrics(t, q, target, start)
    assert tight.settle_band_m == 0.05 and tight.settling_time_band_s == tight.settling_time_5cm_s
    text = metrics_table({"a": tight})
    assert "settling, mission band 0.05 m [s]" in text and "extra" not in text


def test_storage_rise_tolerates_sampling_noise_but_not_a_real_rise() -> None:
    """Issue 13.6: "V non-increasing" means the same flown and offline: V never rises more than 0.1 % of its
    scale above its lowest earlier value. A flown energy-law run rises ~1e-5 of its scale (a 50 ms inner loop
    and a 250 Hz step); PD and LQR rise 1.5-11 % offline."""
    t = np.arange(0.0, 10.0, 0.004)
    V = 28.0 * np.exp(-t)
    noisy = V + 28.0 * 5e-6 * np.sin(40.0 * t)  # ripples of 1e-5 of the scale, up and down
    assert storage_rise(t, V) == 0.0 and storage_monotonic(t, noisy) and storage_rise(t, noisy) < 1e-4
    bump = V.copy()
    bump[t > 5.0] += 0.28  # 1 % of the scale
    assert not storage_monotonic(t, bump) and storage_rise(t, bump) == pytest.approx(0.01, rel=1e-2)
    assert storage_monotonic(t, bump, breaks=[(4.99, 5.01)]), "a disturbance's steps are excused"


def test_a_short_run_says_why_the_residual_swing_is_missing() -> None:
    t = np.linspace(0.0, 6.0, 601)
    q = np.zeros((t.size, 7))
    m = compute_metrics(t, q, np.zeros(4), np.zeros(4), V=np.zeros(t.size))
    assert m.residual_swing_deg is None and m.not_available["residual_swing_deg"] == "the run lasted 6.0 s, not 10"
    d = json.loads(json.dumps(m.as_dict()))
    assert d["residual_swing_deg"] is None and "residual_swing_deg" in d["not_available"]
    table = metrics_table({"energy": m})
    assert "n/a (the run lasted 6.0 s, not 10)" in table and "nan" not in table
    assert "settling: from the law's start" in table


def test_flown_rows_and_an_offline_result_are_scored_by_one_definition() -> None:
    """The mission scores control.csv's flight rows with the same function as ``simulate`` scores a Result:
    an offline run written out as flight rows gives the same metrics."""
    from mavlift.config import load_mission
    from mavlift.sim import simulate
    from mavlift.sim.metrics import mission_metrics, result_metrics

    cfg = load_mission(Path(__file__).resolve().parents[1] / "configs" / "paper_group3.toml")
    s = cfg.scenario
    r = simulate(s, "energy")
    offline = result_metrics(r, s, cfg.mission)
    flown = mission_metrics(r.table(), s, cfg.mission, r.status.name, [(d.start_s, d.end_s) for d in s.disturbances])
    assert flown == offline
    assert offline.v_monotonic is True and offline.would_stop == "none"
