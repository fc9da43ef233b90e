"""The px4 tier on the 3-D plant: real PX4 SITL (airframe 10016 Iris, external mode) on sim_plant.px4_sim.

* PX4 reaches "Ready for takeoff" on the plant's sensors with EKF2 fusing GNSS, magnetometer and barometer, and
  its estimate agrees with the plant's truth;
* the payload mission (configs/px4_payload.toml) completes through the one command;
* a PX4 instance dying in flight ends the mission named and safe (the other lands and disarms, everything stops).
* the payload mission flown on the swing observer (no cable sensor) completes with the observer within its bound
  of the plant's truth.

Skipped with the reason when no PX4 build is found (MAVLIFT_PX4_BUILD or ../shared/px4-sitl) or mujoco is missing.
Instances are picked free at run time. Each test runs two PX4 instances: about 20 s to 2 min on two cores.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco", reason="the 3-D plant needs the mujoco wheel (pip install '.[payload3d]')")

from mavlift.backends.px4_plant import PLANT_TRUTH, Px4PlantRun
from mavlift.backends.px4_sitl import (
    find_px4_build,
    free_instance_block,
    instance_busy,
    lock_holder,
    why_no_px4_build,
)

pytestmark = [pytest.mark.px4, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "px4_payload.toml"


@pytest.fixture(scope="module")
def build() -> Path:
    b = find_px4_build()
    if b is None:
        pytest.skip(f"no PX4 SITL build: {why_no_px4_build()}")
    return b


def _topic(ulog: object, name: str) -> dict:
    for d in ulog.data_list:  # type: ignore[attr-defined]
        if d.name == name and d.multi_id == 0:
            return d.data
    raise AssertionError(f"no {name} in the ULog")


def test_px4_is_ready_for_takeoff_on_the_plants_sensors(build: Path, tmp_path: Path) -> None:
    pyulog = pytest.importorskip("pyulog")
    k = free_instance_block(2)
    run = Px4PlantRun(CONFIG, build, k, tmp_path)
    try:
        run.start()  # returns once both consoles say "Ready for takeoff"
        time.sleep(3.0)  # a few seconds of estimates to compare with the truth
    finally:
        run.stop()
    for i in range(2):
        console = (tmp_path / f"px4-{k + i}.log").read_text(errors="replace")
        assert "Simulator connected on TCP port" in console and "Ready for takeoff" in console
        u = pyulog.ULog(str(tmp_path / f"px4-{k + i}.ulg"))
        flags = _topic(u, "estimator_status_flags")
        for f in ("cs_tilt_align", "cs_yaw_align", "cs_gnss_pos", "cs_mag_hdg"):
            assert flags[f][-1] == 1, f"EKF2 of instance {k + i}: {f} off"
        assert flags["cs_gps_hgt"][-1] == 1 or flags["cs_baro_hgt"][-1] == 1  # a height source (GNSS by default)
        lp = _topic(u, "vehicle_local_position")
        assert lp["xy_valid"][-1] == 1 and lp["z_valid"][-1] == 1
        status = _topic(u, "vehicle_status")
        assert status["pre_flight_checks_pass"][-1] == 1
        # the estimate against the plant's ground truth (HIL_STATE_QUATERNION), both PX4's local frame
        gt = _topic(u, "vehicle_local_position_groundtruth")
        assert abs(lp["x"][-1] - gt["x"][-1]) < 1.0 and abs(lp["y"][-1] - gt["y"][-1]) < 1.0
        att = _topic(u, "vehicle_attitude")
        q = np.array([att[f"q[{j}]"][-1] for j in range(4)])
        yaw = np.degrees(np.arctan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] ** 2 + q[3] ** 2)))
        assert abs(yaw) < 10.0  # the plant's vehicles stand nose North
    assert instance_busy(k) is None and instance_busy(k + 1) is None  # everything stopped


def _mission(build: Path, out: Path, k: int) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "mavlift", "mission", "run", str(CONFIG), "--px4-sitl", str(build),
         "--px4-instance", str(k), "--out", str(out)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True,
    )  # fmt: skip


def test_the_payload_mission_completes(build: Path, tmp_path: Path) -> None:
    # As a user runs it from a folder of their own: the shipped config by its bare name, the default (relative)
    # run folder runs/<time>-px4_payload; PX4 and the plant start inside it.
    k = free_instance_block(2)
    p = subprocess.Popen(
        [sys.executable, "-m", "mavlift", "mission", "run", CONFIG.name, "--px4-sitl", str(build),
         "--px4-instance", str(k)],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True,
    )  # fmt: skip
    try:
        text, _ = p.communicate(timeout=400)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGINT)
            p.wait(60)
    assert p.returncode == 0, text[-3000:]
    assert "exit status: COMPLETE" in text
    runs = sorted((tmp_path / "runs").iterdir())
    assert len(runs) == 1, f"expected one run folder under runs/, found {runs}"
    out = runs[0]
    for name in (f"px4-{k}.ulg", f"px4-{k + 1}.ulg", PLANT_TRUTH, "control.csv"):
        assert (out / name).stat().st_size > 0, name
    truth = np.genfromtxt(out / PLANT_TRUTH, delimiter=",", names=True)
    # the payload really left the ground (its centre starts l3 = 0.05 m up) and came back down
    assert truth["payload_u"].max() > 1.0 and truth["payload_u"][-1] < 0.2
    assert instance_busy(k) is None and instance_busy(k + 1) is None


def _wait_for_flight(p: subprocess.Popen[str], lines: list[str]) -> None:
    """Read the mission's stdout into ``lines`` until its third status line in the fly phase (about 3 s of
    flight: the payload is off the ground)."""
    assert p.stdout is not None
    deadline = time.monotonic() + 200
    for line in p.stdout:
        lines.append(line)
        if sum("[    fly]" in x for x in lines) >= 3:
            return
        assert time.monotonic() < deadline, "".join(lines[-20:])
    raise AssertionError("the mission ended before it flew:\n" + "".join(lines[-20:]))


def test_a_px4_lost_in_flight_ends_named_and_safe(build: Path, tmp_path: Path) -> None:
    k = free_instance_block(2)
    out = tmp_path / "run"
    p = _mission(build, out, k)
    lines: list[str] = []
    try:
        _wait_for_flight(p, lines)
        pid = lock_holder(k + 1)
        assert pid is not None
        os.kill(pid, signal.SIGKILL)  # PX4 instance k+1 dies in the air: its simulator connection goes
        rest, _ = p.communicate(timeout=300)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGINT)
            p.wait(60)
    text = "".join(lines) + rest
    assert p.returncode == 1, text[-3000:]  # failed safely
    assert "LINK_LOST" in text and f"PX4 instance {k + 1}" in text  # named: what and which
    plant_log = (out / "plant.log").read_text()
    assert f"PX4 instance {k + 1}" in plant_log and "simulator connection lost" in plant_log
    assert instance_busy(k) is None and instance_busy(k + 1) is None  # nothing left running
    # The survivor brought its end of the payload down (mission.on_failsafe = "land"), in PX4's own words: its
    # ULog ends landed and disarmed, not hovering in Hold when PX4 was stopped.
    from pyulog import ULog

    logs = sorted(out.glob(f"px4-{k}*.ulg"))
    assert logs, sorted(f.name for f in out.iterdir())
    u = ULog(str(logs[-1]), ["vehicle_status", "vehicle_land_detected"])
    assert int(_topic(u, "vehicle_land_detected")["landed"][-1]) == 1, "the survivor never landed"
    # The disarmed vehicle_status sample itself may miss the ULog (PX4's logger closes the file at the disarm):
    # then PX4's last HEARTBEAT in the bridge's tlog says it.
    if int(_topic(u, "vehicle_status")["arming_state"][-1]) != 1:
        from pymavlink import mavutil

        log = mavutil.mavlink_connection(str(out / "flight.tlog"))
        armed = None
        while (m := log.recv_match(type="HEARTBEAT")) is not None:
            if m.get_srcSystem() == k + 1 and m.get_srcComponent() == 1:
                armed = bool(m.base_mode & 128)
        assert armed is False, "the survivor is still armed"


def test_the_plant_lost_in_flight_ends_named_and_safe(build: Path, tmp_path: Path) -> None:
    k = free_instance_block(2)
    out = tmp_path / "run"
    p = _mission(build, out, k)
    lines: list[str] = []
    try:
        _wait_for_flight(p, lines)
        first = (out / "plant.log").read_text().splitlines()[0]  # "px4_sim: pid N listening on ..."
        os.kill(int(first.split()[2]), signal.SIGKILL)  # the simulator dies: PX4's world stops
        t0 = time.monotonic()
        rest, _ = p.communicate(timeout=300)
        took = time.monotonic() - t0
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGINT)
            p.wait(60)
    text = "".join(lines) + rest
    assert p.returncode == 1, text[-3000:]
    assert "LINK_LOST" in text and "the 3-D plant exited" in text
    assert took < 60  # no wait for a landing that a frozen world cannot fly
    assert instance_busy(k) is None and instance_busy(k + 1) is None


#: The observer's bound on PX4 SITL + the 3-D plant (docs/observer.md, "Bounds"): RMS error of each angle [deg]
#: over the flight airborne with both cables taut where it gave an estimate (scripts/observer_vs_truth.py).
PX4_OBSERVER_RMS_DEG = 10.0


def test_the_payload_mission_completes_on_the_observer_within_its_bound(build: Path, tmp_path: Path) -> None:
    """``swing = "observer"`` (no cable sensor) on configs/px4_payload.toml through PX4: COMPLETE, and the swing
    the law flew on within ``PX4_OBSERVER_RMS_DEG`` of the plant's truth (plant_truth.csv)."""
    import json
    import re

    cfg = tmp_path / "px4_payload_observer.toml"
    text = CONFIG.read_text()
    assert 'swing = "required"' in text
    cfg.write_text(text.replace('swing = "required"', 'swing = "observer"', 1))
    k = free_instance_block(2)
    out = tmp_path / "run"
    p = subprocess.Popen(
        [sys.executable, "-m", "mavlift", "mission", "run", str(cfg), "--px4-sitl", str(build),
         "--px4-instance", str(k), "--out", str(out)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True,
    )  # fmt: skip
    try:
        log, _ = p.communicate(timeout=400)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGINT)
            p.wait(60)
    assert p.returncode == 0, log[-3000:]
    assert json.loads((out / "summary.json").read_text())["exit_status"] == "COMPLETE", log[-3000:]
    assert "swing=observer" in log
    cmp = subprocess.run([sys.executable, "scripts/observer_vs_truth.py", str(out)], capture_output=True, text=True,
                         cwd=ROOT, timeout=120)  # fmt: skip
    assert cmp.returncode == 0, cmp.stderr
    n = int(re.search(r"; (\d+) of \d+ samples flying", cmp.stdout).group(1))  # type: ignore[union-attr]
    assert n > 100, cmp.stdout  # the observer was valid for a good part of the flight
    rms = [float(m.group(1)) for m in re.finditer(r"^\| th\d \| ([0-9.]+) \|", cmp.stdout, re.M)]
    assert len(rms) == 3 and max(rms) < PX4_OBSERVER_RMS_DEG, cmp.stdout
    assert instance_busy(k) is None and instance_busy(k + 1) is None
