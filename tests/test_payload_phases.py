"""The payload's phases (``offboard.phases``, docs/offboard.md "Tension-up and set-down"): the pure pieces, the
config keys, and missions on the 3-D plant behind a real emulator process (lockstep) whose own truth log
(``plant_truth.csv``, written by the plant, not by the bridge) judges them: the tension-up's named stop when it
never sees the load, PAYLOAD_LOW when the payload sinks toward the ground in flight, and Ctrl-C in the tension-up.
The whole mission with both phases is ``test_plant3d_emulator.py``'s payload mission.
"""

from __future__ import annotations

import csv
import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from emulator_fixtures import fast_emulator_3d

from mavlift.config import ConfigError, load_mission
from mavlift.link import px4
from mavlift.model.dynamics import payload_height_m
from mavlift.model.params import PlantParams
from mavlift.offboard.phases import (
    DEBOUNCE_S,
    Latch,
    VerticalHold,
    load_share_n,
    plumb_positions,
    taut_height_m,
)
from mavlift.rules.settings import MissionSettings
from mavlift.rules.status import MissionStatus, Phase

REPO = Path(__file__).resolve().parents[1]
SCENARIO = REPO / "configs" / "px4_payload.toml"


# --- pure pieces ----------------------------------------------------------------------------------------------


def test_the_plumb_positions_put_the_vehicles_over_the_payloads_ends() -> None:
    # The payload lies midway between the vehicles' start positions (-0.35 and 1.55: its centre at 0.6); its
    # attachments are l0 = 1.2 m apart, so plumb cables hang from 0.0 and 1.2, in either order of the vehicles.
    assert plumb_positions((-0.35, 1.55), 1.2) == pytest.approx((0.0, 1.2))
    assert plumb_positions((1.55, -0.35), 1.2) == pytest.approx((1.2, 0.0))
    p = PlantParams(m1=1.5, m2=1.5, m3=0.5, l0=1.2, l1=1.0, l2=0.8, l3=0.05, g=9.80665)
    assert load_share_n(p) == pytest.approx(0.5 * 0.5 * 9.80665)
    # a cable goes taut when its vehicle is its length above the attachments, 2 l3 above the ground
    assert taut_height_m(p, 0, 0.0) == pytest.approx(1.1) and taut_height_m(p, 1, 0.2) == pytest.approx(1.1)


def test_the_payload_height_is_the_models_payload_point() -> None:
    from mavlift.model.dynamics import payload_point

    p = PlantParams(m1=1.5, m2=1.5, m3=0.5, l0=1.2, l1=1.0, l2=1.0, l3=0.05, g=9.80665)
    rng = np.random.default_rng(2)
    for _ in range(20):
        q = np.concatenate([rng.uniform(-2, 2, 4), rng.uniform(-0.8, 0.8, 3)])
        assert payload_height_m(q.tolist(), p) == pytest.approx(float(payload_point(q, p)[1]), abs=1e-12)


def test_the_vertical_hold_carries_the_weight_it_is_given_and_no_more() -> None:
    # At rest, on its reference and not climbing, the hold asks exactly each vehicle's own weight (u_z is the force
    # beyond (m_i + m3/2) g, so -m3 g / 2), or with ``carrying`` its weight and its share of the payload's.
    p = PlantParams(m1=1.5, m2=1.4, m3=0.5, l0=1.2, l1=1.0, l2=1.0, l3=0.05, g=9.80665)
    x = [0.0, 2.0, 1.2, 2.0, 0.0, 0.0, 0.0] + [0.0] * 7
    free = VerticalHold(p).u(0.01, x, (0.0, 0.0), (0.0, 1.2))
    assert free == pytest.approx([0.0, -load_share_n(p), 0.0, -load_share_n(p)], abs=1e-12)
    carrying = VerticalHold(p, carrying=True).u(0.01, x, (0.0, 0.0), (0.0, 1.2))
    assert carrying == pytest.approx([0.0, 0.0, 0.0, 0.0], abs=1e-12)
    # asked to climb it pushes up, and a vehicle off its horizontal reference is pushed back toward it
    u = VerticalHold(p).u(0.01, x, (0.2, 0.2), (0.5, 1.0))
    assert u[1] > -load_share_n(p) and u[3] > -load_share_n(p)
    assert u[0] > 0 and u[2] < 0


def test_a_latch_believes_a_condition_only_after_it_held_without_a_break() -> None:
    la = Latch()
    assert la.update(0.0, [True, False]) == [False, False]
    assert la.update(DEBOUNCE_S * 0.9, [False, True]) == [False, False]  # vehicle 0's broke: starts again
    assert la.update(DEBOUNCE_S * 1.8, [True, True]) == [False, False]
    assert la.update(DEBOUNCE_S * 2.0, [True, True]) == [False, True]
    assert la.update(DEBOUNCE_S * 3.0, [True, False]) == [True, True]  # latched: a later break does not undo it


def test_the_swing_sensors_taut_flag_survives_the_wire() -> None:
    for taut in (True, False, None):
        est = px4.SwingEstimate(time_usec=5, theta=(0.1, -0.1, 0.0), theta_dot=(0.0, 0.0, 0.0),
                                flags=px4.swing_flags(taut))  # fmt: skip
        t_us, name, array_id, data = px4.encode_swing(est)

        class Msg:
            pass

        m = Msg()
        m.time_usec, m.name, m.array_id, m.data = t_us, name, array_id, [np.float32(v) for v in data]  # type: ignore[attr-defined]
        back = px4.decode_swing(m)
        assert back is not None and back.taut is taut


def test_the_phases_are_supervised_in_offboard_and_named_in_the_log() -> None:
    assert Phase.TENSION == "tension" and Phase.SET_DOWN == "set-down"
    assert Phase.TENSION.in_offboard and Phase.SET_DOWN.in_offboard and not Phase.STREAM.in_offboard
    assert not Phase.TENSION.law_flies and not Phase.SET_DOWN.law_flies and Phase.FLY.law_flies
    for s in (MissionStatus.LOAD_NOT_FOUND, MissionStatus.PAYLOAD_LOW, MissionStatus.SET_DOWN_FAILED):
        assert s.exit_code == 1


# --- config ---------------------------------------------------------------------------------------------------


def test_the_phases_are_off_by_default_and_where_nothing_lies_on_the_ground(tmp_path: Path) -> None:
    # Off in the shipped payload config too, until they complete on PX4 + the 3-D plant (docs/results/liftoff.md);
    # these tests fly its copy with both on (``phases_on``).
    m = load_mission(SCENARIO).mission
    assert not m.tension_up and not m.set_down
    m = load_mission(phases_on(tmp_path)).mission
    assert m.tension_up and m.set_down
    for name in ("px4_sitl.toml", "paper_group1.toml"):  # airborne from the start: no payload on the ground
        m = load_mission(REPO / "configs" / name).mission
        assert not m.tension_up and not m.set_down
    assert not MissionSettings().tension_up and not MissionSettings().set_down


def phases_on(tmp_path: Path, mission_extra: str = "") -> Path:
    """configs/px4_payload.toml with both phases on (and ``mission_extra`` [mission] keys), written to tmp_path."""
    text = SCENARIO.read_text()
    assert "tension_up = false" in text and "set_down = false" in text
    text = text.replace("tension_up = false", "tension_up = true\n" + mission_extra).replace(
        "set_down = false", "set_down = true"
    )
    path = tmp_path / "payload_phases.toml"
    path.write_text(text)
    return path


def _config(tmp_path: Path, mission_extra: str = "", replace: dict[str, str] | None = None) -> Path:
    text = phases_on(tmp_path, mission_extra).read_text()
    for old, new in (replace or {}).items():
        assert old in text
        text = text.replace(old, new)
    path = tmp_path / "payload.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("extra", "expect"),
    [
        ("tension_load_share = 1.5", "mission.tension_load_share: must be in (0, 1), got 1.5"),
        ("tension_climb_m_s = 2.0", "mission.tension_climb_m_s: must be at most 1 m/s"),
        ("tension_climb_m_s = -0.1", "mission.tension_climb_m_s: must be positive"),
        ("payload_low_m = 0.6", "mission.payload_low_m: 0.6 m must be less than lift_off_m (0.5 m)"),
        ("set_down_slack_share = 0.95", "mission.set_down_slack_share: 0.95 must be less than tension_load_share"),
        ("set_down = 1", "mission.set_down"),
        ("near_ground_ms = 0.05", "mission.near_ground_ms: unknown key (did you mean near_ground_m_s?)"),
    ],
)  # fmt: skip
def test_a_bad_phase_key_is_one_line(tmp_path: Path, extra: str, expect: str) -> None:
    path = _config(tmp_path, extra)
    if extra.startswith("set_down ="):
        path.write_text(path.read_text().replace("set_down = true ", "# "))
    with pytest.raises(ConfigError) as err:
        load_mission(path)
    assert expect in str(err.value) and "\n" not in str(err.value)


def test_a_bad_phase_key_ends_the_mission_with_one_line_and_exit_2(tmp_path: Path) -> None:
    path = _config(tmp_path, "lift_off_m = 0.0")
    r = subprocess.run([sys.executable, "-m", "mavlift", "mission", "run", str(path), "--emulator",
                          str(fast_emulator_3d(tmp_path)), "--out",
                        str(tmp_path / "o")], capture_output=True, text=True, cwd=REPO, timeout=60)  # fmt: skip
    assert r.returncode == 2, r.stdout + r.stderr
    assert "mission.lift_off_m: must be positive" in r.stderr and r.stderr.count("\n") == 1


# --- on the 3-D plant behind the emulator ---------------------------------------------------------------------


def _truth(out: Path) -> dict[str, np.ndarray]:
    with (out / "plant_truth.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def _phases(out: Path) -> list[str]:
    with (out / "control.csv").open() as fh:
        seen: list[str] = []
        for r in csv.DictReader(fh):
            if not seen or seen[-1] != r["phase"]:
                seen.append(r["phase"])
    return seen


def _fly(config: Path, out: Path, timeout: float = 200.0) -> subprocess.CompletedProcess[str]:
    emu = fast_emulator_3d(out.parent)
    return subprocess.run([sys.executable, "-m", "mavlift", "mission", "run", str(config), "--emulator", str(emu),
                           "--out", str(out)], capture_output=True, text=True, cwd=REPO, timeout=timeout)  # fmt: skip


def _landed_and_disarmed(tr: dict[str, np.ndarray]) -> None:
    for i in range(2):
        assert tr[f"uav{i}_armed"].max() == 1.0 and tr[f"uav{i}_armed"][-1] == 0.0
        assert tr[f"uav{i}_u"][-1] < 0.3  # back on the ground (its centre stands 0.1 m up)


def test_a_tension_up_that_never_sees_the_load_is_a_named_stop_and_lands(tmp_path: Path) -> None:
    pytest.importorskip("mujoco", reason="the 3-D plant needs the mujoco wheel (pip install -e '.[payload3d]')")
    # The cables go taut about 1 m up; a height budget of 0.4 m runs out first.
    out = tmp_path / "run"
    r = _fly(_config(tmp_path, "tension_max_climb_m = 0.4"), out)
    assert r.returncode == 1, r.stderr[-2000:]
    assert "LOAD_NOT_FOUND: tension-up: no payload weight seen after 0.4" in r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["exit_status"] == "LOAD_NOT_FOUND"
    assert summary["phases"]["tension_up"]["outcome"] == "load not found"
    assert _phases(out)[-2:] == ["tension", "land"]  # never handed to the law
    tr = _truth(out)
    assert tr["payload_u"].max() < 0.06  # the payload never left the ground
    assert max(tr["cable1_tension_n"].max(), tr["cable2_tension_n"].max()) == 0.0  # nor did a cable pull
    _landed_and_disarmed(tr)


def test_a_payload_sinking_toward_the_ground_in_flight_is_a_named_stop(tmp_path: Path) -> None:
    pytest.importorskip("mujoco", reason="the 3-D plant needs the mujoco wheel (pip install -e '.[payload3d]')")
    # Targets 1.35 m up hang the payload's centre about 0.25 m above the ground, below payload_low_m = 0.4 m: the
    # law, flying there after the lift-off to 0.5 m, brings it down toward the ground and is stopped on the way.
    cfg = _config(tmp_path, "payload_low_m = 0.4", {"z1d = 3.0": "z1d = 1.35", "z2d = 3.0": "z2d = 1.35"})
    out = tmp_path / "run"
    r = _fly(cfg, out)
    assert r.returncode == 1, r.stderr[-2000:]
    assert "PAYLOAD_LOW: payload 0." in r.stderr and "above the ground in flight (payload_low_m = 0.4)" in r.stderr
    assert _phases(out)[-3:] == ["tension", "fly", "land"]
    tr = _truth(out)
    lifted = np.flatnonzero(tr["payload_u"] > 0.45)
    assert lifted.size, "the payload was never lifted"
    # the plant's own payload really was sinking when the rule fired: below where the lift-off had put it
    assert tr["payload_u"][lifted[0] :].min() < 0.45
    _landed_and_disarmed(tr)


def test_ctrl_c_in_the_tension_up_lands_both(tmp_path: Path) -> None:
    pytest.importorskip("mujoco", reason="the 3-D plant needs the mujoco wheel (pip install -e '.[payload3d]')")
    out = tmp_path / "run"
    cfg = phases_on(tmp_path)
    p = subprocess.Popen([sys.executable, "-m", "mavlift", "mission", "run", str(cfg), "--emulator",
                          str(fast_emulator_3d(tmp_path)), "--out",
                          str(out)], cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)  # fmt: skip
    lines: list[str] = []
    try:
        assert p.stdout is not None
        deadline = time.monotonic() + 120
        for line in p.stdout:
            lines.append(line)
            if line.startswith("[tension]") and "climb" in line and "load=(?" not in line:
                break
            assert time.monotonic() < deadline, "".join(lines[-10:])
        p.send_signal(signal.SIGINT)  # the emulator runs in its own process group: it goes on flying the landing
        rest, _ = p.communicate(timeout=300)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(10)
    text = "".join(lines) + rest
    assert p.returncode == 1, text[-2000:]
    assert "exit status: USER_ABORT" in text
    assert _phases(out)[-2:] == ["tension", "land"]
    tr = _truth(out)
    _landed_and_disarmed(tr)
    assert not math.isnan(tr["payload_u"][-1]) and tr["payload_u"][-1] < 0.06  # still on the ground
