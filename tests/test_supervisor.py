"""The mission's safety supervisor as pure functions: no socket, no emulator, no clock.

Each rule is fed the numbers the control loop would hand it and must return the verdict the mission ends
with (or None); the same rules judge an offline run (``judge_run``), and the settle tracker must agree with
the offline metric's definition of settling.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from mavlift.config import load_mission
from mavlift.link import px4
from mavlift.offboard.telemetry import HeartbeatInfo, not_flying, offboard_verdict
from mavlift.rules.safety import (
    SaturationWindow,
    SettleTracker,
    fence_verdict,
    flight_box,
    flight_timeout_verdict,
    judge_run,
    link_verdict,
    settled,
    swing_verdict,
)
from mavlift.rules.settings import MissionSettings
from mavlift.rules.status import MissionStatus, Phase
from mavlift.sim.metrics import settle_time

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def hb(mode: px4.Px4Mode, *, armed: bool) -> HeartbeatInfo:
    base = px4.MODE_FLAG_CUSTOM_MODE_ENABLED | (px4.MODE_FLAG_SAFETY_ARMED if armed else 0)
    return HeartbeatInfo(2, 12, base, mode.custom_mode, 4)


def test_link_rule_judges_vehicle_time_then_wall_silence() -> None:
    assert link_verdict("vehicle 1", 0.29, 1.9, stale_s=0.3, timeout_wall_s=2.0) is None
    v = link_verdict("vehicle 2", 0.41, 0.0, stale_s=0.3, timeout_wall_s=2.0)
    assert v is not None and v.status is MissionStatus.LINK_LOST
    assert v.reason == "vehicle 2: position telemetry 0.41 s old in vehicle time"
    # A dead emulator stops vehicle time too: only the wall-clock silence can tell.
    v = link_verdict("vehicle 1", 0.0, 2.5, stale_s=0.3, timeout_wall_s=2.0)
    assert v is not None and v.status is MissionStatus.LINK_LOST and "silent for 2.5 s" in v.reason


def test_swing_rule_stale_estimate_then_limit() -> None:
    assert swing_verdict((0.1, -0.2, 0.3), 0.1, stale_s=0.3, limit_deg=30.0) is None
    v = swing_verdict((0.0, 0.0, 0.0), 0.5, stale_s=0.3, limit_deg=30.0)
    assert v is not None and v.status is MissionStatus.SWING_LOST and "0.50 s old" in v.reason
    v = swing_verdict((0.0, math.radians(-31.0), 0.0), 0.0, stale_s=0.3, limit_deg=30.0)
    assert v is not None and v.status is MissionStatus.SWING_LIMIT and "31.0" in v.reason and "30 deg" in v.reason


def test_fence_and_corridor() -> None:
    fence = ((-50.0, 50.0), (0.0, 60.0))
    start, target = [0.0, 8.0, 2.0, 8.0], [2.0, 10.0, 4.0, 10.0]
    box = flight_box(start, target)
    assert box == (((0.0, 2.0), (8.0, 10.0)), ((2.0, 4.0), (8.0, 10.0)))
    assert fence_verdict([1.0, 9.0, 3.0, 9.0], *fence, box, 5.0) is None
    v = fence_verdict([1.0, 61.0, 3.0, 9.0], *fence, box, 5.0)
    assert v is not None and v.status is MissionStatus.GEOFENCE and "UAV 1" in v.reason and "left the fence" in v.reason
    # UAV 2 climbs 6 m above its box: a run-away, stopped long before the fence's ceiling.
    v = fence_verdict([1.0, 9.0, 3.0, 16.0], *fence, box, 5.0)
    assert v is not None and "UAV 2" in v.reason and "6.0 m outside" in v.reason and "corridor_m = 5" in v.reason
    assert fence_verdict([1.0, 9.0, 3.0, 16.0], *fence) is None, "without a box only the fence is judged"


def test_heartbeats_say_who_left_offboard() -> None:
    off, hold = px4.Px4Mode.OFFBOARD, px4.Px4Mode.AUTO_LOITER
    flying = [("vehicle 1", hb(off, armed=True)), ("vehicle 2", hb(off, armed=True))]
    assert not_flying(flying) == [] and offboard_verdict(flying) is None
    v = offboard_verdict([("vehicle 1", hb(hold, armed=True)), ("vehicle 2", None)])
    assert v is not None and v.status is MissionStatus.OFFBOARD_LOST
    assert v.reason == "vehicle 1 is AUTO.LOITER, armed; vehicle 2 is no heartbeat"
    assert not_flying([("vehicle 2", hb(off, armed=False))]) == ["vehicle 2 is OFFBOARD, disarmed"]


def test_saturation_window_trips_on_more_than_its_share_of_a_full_window() -> None:
    w = SaturationWindow(10, 0.5, 0.04)
    assert all(w.add(True) is None for _ in range(9)), "not judged before the window is full"
    v = w.add(True)
    assert v is not None and v.status is MissionStatus.SATURATED and "100 %" in v.reason and "0.04 s" in v.reason
    w = SaturationWindow(10, 0.5, 0.04)
    verdicts = [w.add(k % 2 == 0) for k in range(100)]  # exactly half clipped: not more than the share
    assert verdicts == [None] * 100
    assert w.add(True) is None and w.add(True) is not None  # 6 of the last 10


def test_saturation_window_from_settings() -> None:
    m = MissionSettings(rate_hz=250.0, saturation_window_s=0.5, saturation_share=0.5)
    w = SaturationWindow.for_settings(m)  # 0.5 s at 250 Hz: judged once 125 steps are in
    out = [w.add(True) for _ in range(125)]
    assert out[:124] == [None] * 124 and out[124] is not None


def test_settle_tracker_agrees_with_the_offline_settling_time() -> None:
    rng = np.random.default_rng(1)
    t = np.arange(0.0, 20.0, 0.004)
    target = np.array([2.0, 10.0, 4.0, 10.0])
    # A decaying oscillation with noise: enters and leaves the 5 cm band several times before it stays.
    e = (0.5 * np.exp(-t / 3.0) * np.cos(2.0 * t))[:, None] * np.array([1.0, -0.7, 0.4, 0.9])
    e += 0.002 * rng.standard_normal(e.shape)
    x = target + e
    tr = SettleTracker(0.05)
    entries = 0
    for tk, xk in zip(t, x, strict=True):
        before = tr.since
        tr.update(float(tk), xk.tolist(), target.tolist())
        entries += before is None and tr.since is not None
    assert entries > 1, "the series must enter the band more than once to test 'for good'"
    assert tr.since == pytest.approx(settle_time(t, e, 0.05))


def test_settled_needs_the_hold_the_flight_time_and_the_last_disturbance() -> None:
    m = MissionSettings(settle_band_m=0.05, settle_hold_s=2.0, hold_s=5.0)
    tr = SettleTracker(0.05)
    tr.update(3.0, [0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0])
    assert not settled(tr, 4.9, m, 0.0, -math.inf), "in the band for less than settle_hold_s"
    assert not settled(tr, 4.99, m, 0.0, -math.inf), "less than hold_s since OFFBOARD"
    assert settled(tr, 5.0, m, 0.0, -math.inf)
    assert not settled(tr, 6.0, m, None, -math.inf), "never in OFFBOARD"
    assert not settled(tr, 30.0, m, 0.0, 3.5), "settled before the last disturbance ended"
    tr.update(3.1, [0.06, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0])
    assert tr.since is None and not settled(tr, 30.0, m, 0.0, -math.inf)


def test_flight_timeout() -> None:
    assert flight_timeout_verdict(150.0, 150.0) is None
    v = flight_timeout_verdict(150.01, 150.0)
    assert v is not None and v.status is MissionStatus.TIMEOUT and "150 s" in v.reason


def test_phase_values_are_the_logged_names() -> None:
    assert [p.value for p in Phase if p.supervised] == ["stream", "tension", "fly", "set-down"]
    assert [p.value for p in Phase if p.in_offboard] == ["tension", "fly", "set-down"]
    assert f"[{Phase.LAND:>7}]" == "[   land]" and Phase.FLY == "fly"


def _run(n: int = 2000, dt: float = 0.004) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = np.arange(n) * dt
    q = np.zeros((n, 7))
    q[:, :4] = [0.0, 8.0, 2.0, 8.0]
    return t, q, np.zeros(n, dtype=int)


def test_judge_run_finds_where_the_mission_would_have_stopped() -> None:
    m = MissionSettings()
    target = [2.0, 10.0, 4.0, 10.0]
    t, q, clip = _run()
    assert judge_run(t, q, clip, target, m).verdict is None
    clip[1000:] = 1  # clipped from 4 s on: more than half of the last 0.5 s (125 samples) after 63 samples
    j = judge_run(t, q, clip, target, m)
    assert j.verdict is not None and j.verdict.status is MissionStatus.SATURATED
    assert j.t_s == pytest.approx(t[1000 + 62])
    assert j.describe() == f"SATURATED at {t[1062]:.2f} s"
    t, q, clip = _run()
    q[500:, 6] = math.radians(35.0)
    j = judge_run(t, q, clip, target, m)
    assert j.verdict is not None and j.verdict.status is MissionStatus.SWING_LIMIT and j.t_s == pytest.approx(2.0)
    assert judge_run(t, q, clip, target, MissionSettings(swing="disabled")).verdict is None


def test_judge_run_passes_the_paper_group1_offline_run() -> None:
    from mavlift.sim import simulate

    cfg = load_mission(CONFIGS / "paper_group1.toml")
    r = simulate(cfg.scenario, cfg.mission.law)
    j = judge_run(r.t, r.q, r.clip, cfg.scenario.target_state(), cfg.mission)
    assert j.verdict is None, j.verdict


def _judge_step_by_step(t: np.ndarray, q: np.ndarray, clip: np.ndarray, target: list[float],
                        m: MissionSettings) -> tuple[float | None, object]:  # fmt: skip
    """The rules applied one sample after the other, as the flown loop applies them."""
    rate = (t.size - 1) / (t[-1] - t[0])
    sat = SaturationWindow.for_settings(m, rate)
    box = flight_box(q[0, :4], target)
    for k in range(t.size):
        v = (
            fence_verdict(q[k, :4], m.geofence_y_m, m.geofence_z_m, box, m.corridor_m)
            or swing_verdict(q[k, 4:7], 0.0, m.stale_s, m.swing_limit_deg)
            or sat.add(bool(clip[k]))
            or flight_timeout_verdict(float(t[k] - t[0]), m.timeout_s)
        )
        if v is not None:
            return float(t[k]), v
    return None, None


@pytest.mark.parametrize("seed", range(8))
def test_judge_run_equals_the_rules_applied_step_by_step(seed: int) -> None:
    rng = np.random.default_rng(seed)
    m = MissionSettings(corridor_m=1.0, swing_limit_deg=20.0, timeout_s=7.0)
    target = [2.0, 10.0, 4.0, 10.0]
    t, q, clip = _run()
    q[:, :4] += np.cumsum(rng.normal(0.0, 0.03, (t.size, 4)), axis=0)  # a random walk: may leave the corridor
    q[:, 4:7] = np.radians(np.cumsum(rng.normal(0.0, 0.5, (t.size, 3)), axis=0))
    clip[:] = rng.random(t.size) < rng.uniform(0.2, 0.7)
    j = judge_run(t, q, clip, target, m)
    t_ref, v_ref = _judge_step_by_step(t, q, clip, target, m)
    assert (j.t_s, j.verdict) == (t_ref, v_ref)
