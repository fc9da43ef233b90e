"""Metrics on hand-made signals whose answers are known without running the code."""

from __future__ import annotations

import numpy as np
import pytest

from mavlift.sim.metrics import compute_metrics, metrics_table, settle_time, storage_monotonic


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
