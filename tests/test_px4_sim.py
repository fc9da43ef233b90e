"""sim_plant.px4_sim: the sensor messages' units and frames, and the lockstep over real TCP.

The lockstep tests play PX4's side of ``simulator_mavlink`` (connect as the TCP client, answer each HIL_SENSOR with
HIL_ACTUATOR_CONTROLS) so the gate can be held shut on purpose; PX4 itself is in the px4 tier
(tests/test_px4_payload.py). Expected values are derived here (ISA, map projection, m g), not read from the code.
"""

from __future__ import annotations

import math
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco", reason="the 3-D plant needs the mujoco wheel (pip install '.[payload3d]')")

from pymavlink.dialects.v20 import common as mavlink2

from mavlift.backends.px4_sitl import free_instance_block
from sim_plant.plant3d.model import Plant3dParams, Start3d
from sim_plant.plant3d.world import World3d
from sim_plant.px4_sim import sensors
from sim_plant.px4_sim.sensors import Home, SensorNoise
from sim_plant.px4_sim.server import Px4Simulator, SimSettings

G = 9.80665
ROOT = Path(__file__).resolve().parents[1]


def _world() -> World3d:
    p = Plant3dParams()
    return World3d(p, Start3d.on_ground(-0.35, 1.55, p))


def test_hil_sensor_at_rest_on_the_ground() -> None:
    w = _world()
    w.step(1000)  # let the contact settle
    home = Home()
    f = sensors.hil_sensor(4000, w.vehicle(0), False, home, SensorNoise.zero(), np.random.default_rng(0))
    # standing level: the accelerometer feels the ground's push, -g along body z (FRD); no rotation
    assert (f["xacc"], f["yacc"]) == pytest.approx((0.0, 0.0), abs=1e-3) and f["zacc"] == pytest.approx(-G, abs=1e-3)
    assert (f["xgyro"], f["ygyro"], f["zgyro"]) == pytest.approx((0.0, 0.0, 0.0), abs=1e-6)
    # nose North, level: the body sees the earth field as NED: horizontal part along x (and a 3 deg declination)
    inc, dec = math.radians(63.5), math.radians(3.0)
    assert f["xmag"] == pytest.approx(0.48 * math.cos(inc) * math.cos(dec), abs=1e-6)
    assert f["ymag"] == pytest.approx(0.48 * math.cos(inc) * math.sin(dec), abs=1e-6)
    assert f["zmag"] == pytest.approx(0.48 * math.sin(inc), abs=1e-6)
    alt = home.alt_m + 0.1  # the centre stands 0.1 m above the ground
    t = 288.0 - 0.0065 * alt
    assert f["abs_pressure"] == pytest.approx(1013.25 * (t / 288.0) ** 5.256, rel=1e-5)  # hPa
    assert f["pressure_alt"] == pytest.approx(alt, abs=1e-3)
    assert f["temperature"] == pytest.approx(t - 273.15, abs=1e-3)
    # PX4 reads accel (bits 0-2), gyro (3-5), mag (6-8) and the baro group (abs pressure 9, alt 11, temp 12)
    assert f["fields_updated"] == (1 << 0 | 1 << 1 | 1 << 2 | 1 << 3 | 1 << 4 | 1 << 5 | 1 << 6 | 1 << 7 | 1 << 8
                                   | 1 << 9 | 1 << 11 | 1 << 12)  # fmt: skip


def test_hil_gps_places_the_vehicle_about_home() -> None:
    w = _world()
    home = Home()
    f = sensors.hil_gps(0, w.vehicle(1), home, SensorNoise.zero(), np.random.default_rng(0))
    north = 1.55  # vehicle 2 stands 1.55 m North of the world origin
    lat = home.lat_deg + math.degrees(north / 6371000.0)
    assert f["lat"] == round(lat * 1e7) and f["lon"] == round(home.lon_deg * 1e7)
    assert f["alt"] == round((home.alt_m + 0.1) * 1000)  # mm
    assert f["fix_type"] == 3 and f["satellites_visible"] >= 6 and f["eph"] < 300 and f["epv"] < 500


class _FakePx4:
    """PX4's side of simulator_mavlink for one instance: TCP client, answers HIL_SENSOR when told to."""

    def __init__(self, port: int, sysid: int) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=5)
        self.sock.settimeout(0.05)
        self.mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)
        self.sensor_times: list[int] = []

    def read(self, wait_s: float) -> None:
        end = time.monotonic() + wait_s
        while time.monotonic() < end:
            try:
                data = self.sock.recv(65536)
            except TimeoutError:
                continue
            if not data:
                return
            for m in self.mav.parse_buffer(data) or []:
                if m.get_type() == "HIL_SENSOR":
                    self.sensor_times.append(m.time_usec)

    def answer(self, controls: list[float], armed: bool) -> None:
        c = controls + [0.0] * (16 - len(controls))
        msg = self.mav.hil_actuator_controls_encode(0, c, 1 | (128 if armed else 0), 1)
        self.sock.sendall(msg.pack(self.mav))


@pytest.fixture()
def simulator():
    k = free_instance_block(2)
    sim = Px4Simulator(_world(), SimSettings(first_instance=k, speed=0.0, swing_enabled=False,
                                             noise=SensorNoise.zero(), answer_timeout_s=30.0))  # fmt: skip
    th = threading.Thread(target=sim.run, daemon=True)
    th.start()
    px = [_FakePx4(p, k + 1 + i) for i, p in enumerate(sim.settings.sim_ports)]
    yield sim, px
    sim.stop_requested = True
    for x in px:
        x.sock.close()
    th.join(5)
    sim.close()


def test_the_world_steps_only_when_both_px4_have_answered(simulator) -> None:
    sim, (a, b) = simulator
    a.read(0.3)
    b.read(0.3)
    u = 0.3
    a.answer([u] * 4, armed=True)
    b.answer([u] * 4, armed=True)  # from now on both are in lockstep
    a.read(0.2)
    b.read(0.2)
    a.answer([u] * 4, armed=True)  # only A answers its newest sensor
    a.read(0.5)
    n_a, t_world = len(a.sensor_times), sim.world.time_s
    a.read(0.5)  # B holds the gate: no new HIL_SENSOR to A, the world stands still
    assert len(a.sensor_times) == n_a and sim.world.time_s == t_world
    b.answer([u] * 4, armed=True)
    a.read(0.3)
    assert len(a.sensor_times) == n_a + 1
    assert a.sensor_times[-1] - a.sensor_times[-2] == 4000  # one 250 Hz step of PX4 time
    assert sim.world.time_s == pytest.approx(t_world + 0.004)
    assert np.allclose(sim.world.motor_cmd, u)  # armed commands reach the motors


def test_disarmed_commands_stop_the_motors_and_a_lost_px4_releases_the_gate(simulator) -> None:
    sim, (a, b) = simulator
    a.read(0.3)
    b.read(0.3)
    a.answer([0.5] * 4, armed=False)  # PX4 sends its outputs unarmed: the motors must not turn
    b.answer([0.5] * 4, armed=True)
    a.read(0.2)
    assert np.allclose(sim.world.motor_cmd[0], 0.0) and np.allclose(sim.world.motor_cmd[1], 0.5)
    b.sock.close()  # PX4 instance B dies
    for _ in range(20):
        a.answer([0.0] * 4, armed=False)
        a.read(0.05)
    lost = [x for x in sim.links if x.lost]
    assert [x.instance for x in lost] == [sim.settings.first_instance + 1]
    assert lost[0].lost and str(sim.settings.first_instance + 1) in lost[0].name  # named: which PX4, and why
    assert np.allclose(sim.world.motor_cmd[1], 0.0)  # its motors stop
    assert len(a.sensor_times) > 10  # A goes on without waiting for B


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True, timeout=300)


def test_bad_plant_config_is_one_line_and_exit_2(tmp_path: Path) -> None:
    good = (ROOT / "configs" / "px4_payload.toml").read_text()
    for bad, named in (
        (good.replace('kind = "3d"', 'kind = "2d"'), "plant.kind"),
        (good.replace("hook_below_m = 0.05", "hook_below_m = -1"), "plant.hook_below_m"),
        (good.replace("y2 = 1.55", "y2 = 0.5"), "start"),
        (good.replace("seed = 1", "seed = 1\nwindd = 3"), "plant.windd"),
    ):
        cfg = tmp_path / "bad.toml"
        cfg.write_text(bad)
        r = _run("-m", "sim_plant.px4_sim", str(cfg), "--instance", "30")
        assert r.returncode == 2, r.stderr
        assert named in r.stderr and "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_a_3d_plant_config_needs_px4_sitl(tmp_path: Path) -> None:
    r = _run(
        "-m", "mavlift", "mission", "run", str(ROOT / "configs" / "px4_payload.toml"), "--out", str(tmp_path / "r")
    )
    assert r.returncode == 2 and "--px4-sitl" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "r").exists()  # nothing started, nothing written
