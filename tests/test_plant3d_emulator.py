"""The 3-D plant (MuJoCo) behind the bundled emulator (``[plant] kind = "3d"``, docs/plant3d.md): its PX4-like
attitude controller and mixer on the real world, a real emulator process on free ports answering a MAVLink
client, a whole mission with the energy law, and bad input.

Skipped (with the reason) only when the mujoco wheel is missing; CI installs it (the payload3d extra).
"""

from __future__ import annotations

import csv
import itertools
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco", reason="the 3-D plant needs the mujoco wheel (pip install -e '.[payload3d]')")

from emulator_fixtures import fast_emulator_3d, start_emulator
from pymavlink.dialects.v20 import common as mavlink

from mavlift.frames import PlaneMapping, plane_angle_to_quaternion, quaternion_to_euler, quaternion_to_plane_angle
from sim_plant.plant3d.attitude_control import AttitudeController, Mixer
from sim_plant.plant3d.iris import IrisParams, omega_command, rotor_wrench_frd
from sim_plant.plant3d.model import Plant3dParams, Start3d
from sim_plant.plant3d.truth_log import TRUTH_COLUMNS
from sim_plant.plant3d.world import World3d

REPO = Path(__file__).resolve().parents[1]
SCENARIO = REPO / "configs" / "px4_payload.toml"
EMULATOR_3D = REPO / "configs" / "emulator_3d.toml"


def run(*args: str, timeout: float = 400.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, cwd=REPO, timeout=timeout)


# --- the attitude controller and the mixer on the world -------------------------------------------------------


def test_the_attitude_controller_settles_a_step_in_the_plane_on_the_3d_world() -> None:
    # Both vehicles hover with the payload hanging (hook at the centre of mass: the cable pulls through it and
    # adds no torque, so this is the loop alone); vehicle 0 is asked for a 10 deg step of its paper angle.
    # PX4's attitude loop is a P of MC_PITCH_P = 4 /s over a much faster rate loop: a time constant of ~0.25 s,
    # so the angle, read from MuJoCo's body orientation, should be within 1 deg of the step after about 3 of them.
    p = Plant3dParams(m3=0.5, l0=1.2, l1=1.0, l2=1.0, l3=0.05, hook_below_m=0.0)
    w = World3d(p, Start3d.hanging(0.0, 3.0, p))
    hover = p.iris.hover_command(p.m3 / 2, p.g)
    for i in range(2):
        w.set_rotor_speeds(i, np.full(4, p.iris.omega_max_rad_s * math.sqrt(hover)))
    ctrl = [AttitudeController(p.iris, 0.004) for _ in range(2)]
    m = PlaneMapping()
    step, t_step = math.radians(10.0), 0.1
    t, phi, yaw = [], [], []
    while w.time_s < 1.6:
        for i in range(2):
            q, om = w.attitude_and_rate(i)
            target = step if (i == 0 and w.time_s >= t_step - 1e-9) else 0.0
            w.set_motor_commands(i, ctrl[i].update(q, om, plane_angle_to_quaternion(target, i, m), hover, True, False))
        w.step(4)  # 250 Hz, PX4 SITL's rate
        q0, _ = w.attitude_and_rate(0)
        t.append(w.time_s)
        phi.append(quaternion_to_plane_angle(q0, 0, m)[0])
        yaw.append(quaternion_to_euler(q0)[2])
    t_a, err = np.array(t), np.abs(np.array(phi) - step)
    outside = t_a[(err > math.radians(1.0)) & (t_a >= t_step)]
    settle = float(outside[-1]) - t_step
    assert 0.25 < settle < 0.75, f"settled within 1 deg {settle:.3f} s after the step"
    assert max(phi) < step + math.radians(1.0)  # no overshoot beyond the band
    assert max(abs(y) for y in yaw) < math.radians(0.5)  # the heading held


def test_the_mixer_inverts_the_iris_rotor_effectiveness() -> None:
    # Torque and thrust asked -> motor commands -> the world's own rotor model (iris.rotor_wrench_frd on the ESC's
    # rotor speeds) -> the same torque axes and the collective thrust back, nothing on the other axes.
    ip = IrisParams()
    mixer = Mixer.for_iris(ip)
    rng = np.random.default_rng(3)
    seen = []
    for _ in range(50):
        tau = rng.uniform(-0.05, 0.05, 3)
        thrust = rng.uniform(0.3, 0.7)
        u = mixer.allocate(tau, thrust)
        assert np.all((u > 0) & (u < 1))  # small torques: no saturation, so an exact inverse is expected
        force, torque = rotor_wrench_frd(omega_command(u, ip), ip)
        assert force[2] == pytest.approx(-thrust * 4 * ip.k_f * ip.omega_max_rad_s**2, rel=1e-9)
        seen.append((tau, torque))
    # One physical torque per unit of normalised torque on each axis (PX4's normalised allocation), and no
    # cross-coupling: torque_k = s_k tau_k for every sample with one s_k per axis.
    taus = np.array([s[0] for s in seen])
    torques = np.array([s[1] for s in seen])
    for k in range(3):
        s_k = float(np.linalg.lstsq(taus[:, [k]], torques[:, k], rcond=None)[0][0])
        assert torques[:, k] == pytest.approx(s_k * taus[:, k], abs=1e-9)
        assert s_k > 0
    # PX4 normalises roll and pitch by the RMS of the larger column over half the rotors: that column's RMS is 1.
    rms = [math.sqrt(float(mixer.mix[:, k] @ mixer.mix[:, k]) / 2) for k in (0, 1)]
    assert max(rms) == pytest.approx(1.0, abs=1e-12)
    # Saturation: a huge roll asked at full thrust keeps every command in [0, 1] and still rolls the right way.
    u = mixer.allocate(np.array([5.0, 0.0, 0.0]), 0.95)
    assert np.all((u >= 0) & (u <= 1))
    assert rotor_wrench_frd(omega_command(u, ip), ip)[1][0] > 0


def test_the_backend_starts_on_the_ground_and_its_swing_sensor_reads_plumb_while_the_cables_are_slack() -> None:
    from mavlift.config import load_scenario
    from sim_plant.plant3d.backend import Plant3dBackend

    b = Plant3dBackend(load_scenario(SCENARIO))
    b.step(200)  # 0.2 s, disarmed: everything settles on the ground
    for i in range(2):
        assert b.on_support(i) and b.thrust_n(i) == 0.0
        k = b.plane_kinematics(i)
        assert k.z_m == pytest.approx(0.1, abs=2e-3)  # the Iris's centre above its feet
    # The payload lies between them: its cables run sideways and slack; the true angles say so, the sensor
    # (World3d.swing_sensed, as on PX4) reports the payload plumb at rest.
    assert not (b.world.cable_taut(0) or b.world.cable_taut(1))
    assert abs(b.world.swing().theta_rad[0]) > 1.0
    th, th_dot = b.swing()
    assert np.all(th == 0.0) and np.all(th_dot == 0.0)
    assert b.paper_state().q[4] == pytest.approx(b.world.swing().theta_rad[0])  # the truth keeps the real angle


# --- a real emulator process with the 3-D plant ---------------------------------------------------------------


def test_an_emulator_on_the_3d_plant_answers_and_flies_a_takeoff_and_hover(tmp_path: Path) -> None:
    # Free-running (4x real time) emulator on free ports; a pymavlink-framed client on each vehicle's API link arms
    # it and sends NAV_TAKEOFF: the emulator's own position controller flies the 3-D plant through the attitude
    # controller, and both vehicles lift the payload between them (each carries half of it, as the hold's thrust
    # feed-forward assumes; the emulator's hold has no integrator, unlike PX4's).
    emu = start_emulator(tmp_path, clock=4.0, extra='[plant]\nkind = "3d"\n', scenario=SCENARIO)
    try:
        emu.connect()
        for i, c in enumerate(emu.clients):
            hb = c.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1)
            assert hb is not None and hb.autopilot == mavlink.MAV_AUTOPILOT_PX4
            ack = c.command_ack(i + 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
            ack = c.command_ack(i + 1, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
            assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
        for c in emu.clients:
            c.drain(1.5)  # 12 s of emulator time in all: climb to MIS_TAKEOFF_ALT (2.5 m) and hold
        for i, c in enumerate(emu.clients):
            z = [m.z for m in c.drain(0.5) if m.get_type() == "LOCAL_POSITION_NED"]
            assert z, f"no position telemetry from vehicle {i}"
            assert np.mean(z) == pytest.approx(-2.5, abs=0.25)  # NED down, from its boot point on the ground
            assert np.ptp(z) < 0.2  # holding, not climbing through
        st = emu.state()
        for i in range(2):
            assert st["vehicles"][i]["armed"] and not st["vehicles"][i]["on_support"]
            # the plant's own truth: the vehicle's centre 2.5 m above where it stood (0.1 m)
            assert st["q"][2 * i + 1] == pytest.approx(2.6, abs=0.25)
    finally:
        code, _ = emu.stop()
    assert code == 0


def phases_on(tmp_path: Path) -> Path:
    """configs/px4_payload.toml with both payload phases on (off in the shipped file until they complete on PX4)."""
    text = SCENARIO.read_text()
    assert "tension_up = false" in text and "set_down = false" in text
    path = tmp_path / "payload_phases.toml"
    path.write_text(
        text.replace("tension_up = false", "tension_up = true").replace("set_down = false", "set_down = true")
    )
    return path


def test_the_energy_law_completes_the_payload_mission_on_the_3d_plant_behind_the_emulator(tmp_path: Path) -> None:
    # A bare --emulator on a config whose [plant] is the 3-D plant: the emulator runs emulator_3d.toml (lockstep).
    out = tmp_path / "run"
    r = run("-m", "mavlift", "mission", "run", str(phases_on(tmp_path)), "--emulator", str(fast_emulator_3d(tmp_path)),
            "--law", "energy", "--out", str(out))  # fmt: skip
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["exit_status"] == "COMPLETE"
    lines = (out / "plant_truth.csv").read_text().splitlines()
    assert lines[0].split(",") == list(TRUTH_COLUMNS)
    rows = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
    col = {name: k for k, name in enumerate(TRUTH_COLUMNS)}
    assert np.allclose(np.diff(rows[:, col["t_s"]]), 0.02, atol=1e-6)  # 50 Hz of plant time, no gap
    # The physics, not the law's model: the payload left the ground (it lies at l3 = 0.05 m) and came back.
    up = rows[:, col["payload_u"]]
    assert up.max() > 1.5 and up[-1] < 0.1
    assert rows[:, col["uav0_armed"]].max() == 1.0 and rows[-1, col["uav0_armed"]] == 0.0
    assert rows[:, col["cable1_tension_n"]].max() > 2.0  # it carried the payload (m3 g / 2 = 2.45 N hanging)
    # The payload's phases (on in this copy of configs/px4_payload.toml), judged by the plant's truth:
    with (out / "control.csv").open() as fh:
        phases = [k for k, _ in itertools.groupby(r["phase"] for r in csv.DictReader(fh))]
    assert phases == ["stream", "tension", "fly", "set-down", "land"]
    share = 0.5 * 0.5 * 9.80665  # m3 g / 2
    tension = np.maximum(rows[:, col["cable1_tension_n"]], rows[:, col["cable2_tension_n"]])
    t = rows[:, col["t_s"]]
    k_lift = int(np.argmax(up > up[0] + 0.05))  # the payload left the ground
    assert tension[t <= t[k_lift] + 2.0].max() <= 2.0 * share  # the lift-off's peak within twice the share
    airborne = up > 0.3
    for j in ("slack1", "slack2"):  # no cable went slack while the payload was in the air
        assert not np.any(np.diff(rows[:, col[j]])[airborne[1:]] > 0)
    # Set-down: the payload was back on the ground with both cables slack before either vehicle touched down, and
    # each vehicle landed outward of the payload's ends (set_down_apart_m = 0.4 m), not on it.
    k_down = int(np.flatnonzero(airborne)[-1])
    k_touch = k_down + int(np.argmax((rows[k_down:, col["uav0_u"]] < 0.2) | (rows[k_down:, col["uav1_u"]] < 0.2)))
    assert k_touch > k_down and up[k_touch] < 0.06 and tension[k_touch] == 0.0
    assert rows[k_touch, col["cable1_len"]] < 0.95 and rows[k_touch, col["cable2_len"]] < 0.95
    ends = sorted((rows[-1, col["end1_n"]], rows[-1, col["end2_n"]]))
    uavs = sorted((rows[-1, col["uav0_n"]], rows[-1, col["uav1_n"]]))
    assert uavs[0] < ends[0] - 0.3 and uavs[1] > ends[1] + 0.3
    rec = summary["phases"]
    assert rec["tension_up"]["outcome"] == "lifted off" and rec["tension_up"]["taut_at_load"] is True
    assert rec["set_down"]["outcome"] == "set down, vehicles apart" and rec["set_down"]["taut_at_load"] is False
    for i in range(2):  # the thrust rise it judged by: each vehicle's share, as the plant's truth carried it
        assert rec["tension_up"]["load_n"][i] == pytest.approx(share, rel=0.15)
    # Where V rises on this plant (docs/offboard.md, "V on the real stack": without the phases, at the lift-off the
    # law flies) the summary says by how much, where, and of which terms, and the terms add up to the rise; with the
    # lift-off out of the law's flight it may not rise at all, and then "V non-increasing" holds.
    m = summary["metrics"]
    rise = m["v_rise"]
    if rise is None:
        assert m["v_monotonic"] is True, m
    else:
        assert rise["phase"] == "fly" and 0.0 <= rise["from_s"] < rise["to_s"]
        assert rise["rise_pct"] == pytest.approx(100 * m["v_max_rise"])
        assert sum(rise["terms_j"].values()) == pytest.approx(rise["rise_j"], rel=1e-4, abs=1e-6)


def _heavier(tmp_path: Path, factor: float) -> Path:
    """px4_payload.toml with the plant's payload ``factor`` times the controller's m3 ([params] stays)."""
    text = SCENARIO.read_text()
    assert 'kind = "3d"' in text and "m3 = 0.5 " in text
    out = tmp_path / "heavier.toml"
    out.write_text(text.replace('kind = "3d"', f'kind = "3d"\nm3 = {0.5 * factor:g}', 1))
    return out


def test_the_3d_plant_behind_the_emulator_carries_its_own_payload_not_the_models(tmp_path: Path) -> None:
    # [plant] m3 = 0.65 (the controller's [params] m3 = 0.5, +30 %): both vehicles take off (the emulator's own
    # Takeoff, 4x real time) and hover with the payload hanging between them. From the plant's truth log, the
    # cables' vertical pulls, T_j (hook_u - end_u) / |cable_j|, carry the payload's weight: the plant's 0.65 kg,
    # not the model's 0.5 kg (4.90 N).
    emu = start_emulator(tmp_path, clock=4.0, scenario=_heavier(tmp_path, 1.3), emulator_config=EMULATOR_3D)
    try:
        emu.connect()
        for i, c in enumerate(emu.clients):
            ack = c.command_ack(i + 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
            ack = c.command_ack(i + 1, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
            assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
        for c in emu.clients:
            c.drain(1.5)  # 12 s of emulator time in all: climb to 2.5 m and hold
    finally:
        code, _ = emu.stop()
    assert code == 0
    assert emu.folder is not None
    lines = (emu.folder / "plant_truth.csv").read_text().splitlines()
    col = {name: k for k, name in enumerate(lines[0].split(","))}
    rows = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
    hover = rows[rows[:, col["t_s"]] >= rows[-1, col["t_s"]] - 2.0]  # the last 2 s of plant time
    assert hover[:, col["payload_u"]].min() > 0.5  # airborne, hanging
    up = sum(
        hover[:, col[f"cable{j}_tension_n"]] * (hover[:, col[f"hook{j}_u"]] - hover[:, col[f"end{j}_u"]])
        / hover[:, col[f"cable{j}_len"]]
        for j in (1, 2)
    )  # fmt: skip
    assert float(np.mean(up)) == pytest.approx(0.65 * 9.80665, rel=0.03)


def test_the_plants_own_payload_and_the_controllers_model_both_reach_the_world_and_the_summary(
    tmp_path: Path,
) -> None:
    from mavlift.config import load_mission
    from mavlift.offboard.flightlog import resolved_config
    from sim_plant.plant3d.backend import Plant3dBackend

    heavy = _heavier(tmp_path, 1.3)
    text = heavy.read_text().replace("m3 = 0.65", "m3 = 0.65\nl2 = 1.1\npayload_inertia_kg_m2 = [0.1, 0.01, 0.1]")
    heavy.write_text(text)
    with pytest.warns(UserWarning, match="z2d - l2 = 1.9 m"):  # the plant's cable 2 is 10 cm longer
        cfg = load_mission(heavy)
    world = Plant3dBackend(cfg.scenario).world
    m = world.model
    payload = world._payload
    assert float(m.body_mass[payload]) == pytest.approx(0.65)
    assert list(m.body_inertia[payload]) == pytest.approx([0.1, 0.01, 0.1])
    assert world.params.l1 == 1.0 and world.params.l2 == 1.1
    summary = resolved_config(cfg)
    assert summary["params"]["m3"] == 0.65 and summary["params"]["l2"] == 1.1  # the plant flown against
    assert summary["nominal"]["m3"] == 0.5 and summary["nominal"]["l2"] == 1.0  # the controller's model
    assert list(summary["plant3d"]["payload_inertia_kg_m2"]) == [0.1, 0.01, 0.1]
    json.dumps(summary)  # as summary.json writes it


# --- bad input ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("table", "expect"),
    [
        ('[plant]\nkind = "3d"\nhook_below = 0.05\n', "plant.hook_below: unknown key (did you mean hook_below_m?)"),
        ('[plant]\nkind = "3D"\n', "plant.kind: must be one of 'paper', '3d', got '3D' (did you mean '3d'?)"),
        ('[plant]\nkind = "3d"\nmodel = "3d"\n', "plant.model: the old name of plant.kind; give only kind"),
        ('[plant]\nkind = "3d"\ntau_s = 0.05\n', 'plant.tau_s: a key of kind = "paper"'),
        ('[plant]\nkind = "3d"\nattitude_rate_hz = 300.0\n', "plant.attitude_rate_hz: must divide"),
        ('[plant]\nattitude_rate_hz = 250.0\n', 'plant.attitude_rate_hz: a key of kind = "3d"'),
    ],
)  # fmt: skip
def test_a_bad_plant_table_is_named_in_one_line(tmp_path: Path, table: str, expect: str) -> None:
    from sim_plant.config import ConfigError, load_emulator_config

    bad = tmp_path / "emu.toml"
    bad.write_text(table)
    with pytest.raises(ConfigError) as err:
        load_emulator_config(bad)
    assert str(err.value).startswith(f"{bad}: ") and expect in str(err.value) and "\n" not in str(err.value)


def test_the_old_plant_key_model_is_read_with_a_deprecation_warning(tmp_path: Path) -> None:
    # Issue 17: the 3-D plant was `[plant] kind = "3d"` in a scenario but `model = "3d"` in an emulator file; kind
    # is the key of both now, model still read, with one warning line.
    from sim_plant.config import load_emulator_config

    old = tmp_path / "emu.toml"
    old.write_text('[plant]\nmodel = "3d"\n')
    with pytest.warns(FutureWarning, match=r'plant\.model is deprecated: write kind = "3d"'):
        assert load_emulator_config(old).plant.model == "3d"
    new = tmp_path / "new.toml"
    new.write_text('[plant]\nkind = "3d"\n')
    assert load_emulator_config(new).plant.model == "3d"
    # The emulator's own command line: the warning in one line, before it stops on the file's next problem.
    old.write_text('[plant]\nmodel = "3d"\nhook_below = 0.05\n')
    r = run("-m", "sim_plant", "--scenario", str(SCENARIO), "--config", str(old), timeout=30)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    lines = r.stderr.splitlines()
    assert len(lines) == 2 and lines[0].startswith("sim_plant: warning: ") and "deprecated" in lines[0], lines
    # ... and through the mission, which says it itself (the emulator's own stderr goes to its log).
    r = run("-m", "mavlift", "mission", "run", str(SCENARIO), "--emulator", str(old), "--out", str(tmp_path / "o"),
            timeout=60)  # fmt: skip
    lines = r.stderr.splitlines()
    assert r.returncode == 2 and len(lines) == 2, r.stderr
    assert lines[0].startswith(f"mavlift: warning: {old}: plant.model is deprecated"), lines


def test_a_bad_plant_key_ends_the_emulator_and_the_mission_with_one_line_and_exit_2(tmp_path: Path) -> None:
    bad = tmp_path / "emu.toml"
    bad.write_text('[plant]\nkind = "3d"\nhook_below = 0.05\n')
    expect = "plant.hook_below: unknown key (did you mean hook_below_m?)"
    r = run("-m", "sim_plant", "--scenario", str(SCENARIO), "--config", str(bad), timeout=30)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and expect in r.stderr and "Traceback" not in r.stderr
    # the same file through the mission: one line, exit 2, nothing flown
    out = tmp_path / "o"
    r = run("-m", "mavlift", "mission", "run", str(SCENARIO), "--emulator", str(bad), "--out", str(out), timeout=60)
    assert r.returncode == 2, r.stdout + r.stderr
    assert r.stderr.count("\n") == 1 and expect in r.stderr and "Traceback" not in r.stderr
    assert not (out / "control.csv").exists() or len((out / "control.csv").read_text().splitlines()) <= 1


def test_a_scenario_the_iris_cannot_fly_is_refused_by_name() -> None:
    # The paper's group 1 (10 kg vehicles, 8 m up) on the 3-D plant, whose vehicles are PX4's 1.5 kg Iris.
    from mavlift.config import load_scenario
    from sim_plant.config import ConfigError, load_emulator_config
    from sim_plant.server import build_plant

    with pytest.raises(ConfigError) as err:
        build_plant(load_scenario(REPO / "configs" / "paper_group1.toml"), load_emulator_config(EMULATOR_3D))
    assert "params.m1: the 3-D plant flies PX4's Iris (1.5 kg): must be 1.5, got 10" in str(err.value)
