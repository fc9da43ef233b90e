"""The offboard bridge flying the bundled emulator: real processes, real UDP on loopback, lockstep.

Each test starts ``python -m sim_plant`` on free ports (``mavlift.backends.emulator_process``), flies a mission
with the bridge and checks the outcome from the outside: the run folder, the tlog, the emulator's own
state through its sim-control socket.
"""

from __future__ import annotations

import csv
import json
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from cli_inprocess import mavlift_in_process
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from mavlift.backends.emulator_process import EmulatorProcess, open_link_pair, start_emulator
from mavlift.config import load_mission
from mavlift.control.remarks import remark1
from mavlift.link import px4
from mavlift.link.clock import MonotonicClock
from mavlift.offboard.fleet import Fleet
from mavlift.offboard.mission import Mission, MissionResult, MissionStatus
from mavlift.offboard.vehicle import Vehicle
from mavlift.runlog.run import RunFolder
from mavlift.sim.metrics import metrics_table
from sim_plant.settings import FAST_FIDELITY_TOML, FidelityConfig

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"


def control(emu: EmulatorProcess, req: dict[str, Any]) -> dict[str, Any]:
    reply = emu.control(req)
    assert reply.get("ok"), reply
    return reply


def final_heartbeats(tlog: Path) -> dict[int, Any]:
    """The last autopilot HEARTBEAT of each system in a tlog."""
    log = mavutil.mavlink_connection(str(tlog))
    last: dict[int, Any] = {}
    while (m := log.recv_match(type="HEARTBEAT")) is not None:
        if m.get_srcComponent() == 1 and m.get_srcSystem() in (1, 2):
            last[m.get_srcSystem()] = m
    return last


class Flight:
    """A mission flown in-process against a fresh emulator; ``hooks`` run on every wait pass."""

    def __init__(self, config: Path, tmp: Path, *, extra_toml: str = "", mission_toml: str = "",
                 px4_like: bool = False) -> None:  # fmt: skip
        """``px4_like``: the emulator's PX4-like defaults of ``[fidelity]`` (the flights that check the bridge
        against them: completion, landing, failsafe, start heights); else their fast switches."""
        cfg_path = config
        if mission_toml:
            cfg_path = tmp / config.name
            cfg_path.write_text(config.read_text() + "\n" + mission_toml)
        self.cfg = load_mission(cfg_path)
        self.run = RunFolder(tmp / "run", config_file=cfg_path)
        l1, l2 = open_link_pair(tlog=self.run.tlog)
        if "[clock]" not in extra_toml:
            # Before OFFBOARD the lockstep emulator runs free at clock.free_speed (4x by default): a bridge held
            # off the CPU for 0.25 s of wall time (two test workers, emulators and PX4 on two cores) is then a
            # setpoint stream 1 s old, COM_OF_LOSS_T, and the OFFBOARD switch is refused. 2x halves that risk.
            extra_toml += "\n[clock]\nfree_speed = 2.0\n"
        if not px4_like:
            extra_toml = FAST_FIDELITY_TOML + extra_toml
        self.emu = start_emulator(cfg_path, l1.endpoint.port, lockstep=True, extra_toml=extra_toml, log_dir=tmp)
        self.fleet = Fleet([Vehicle(0, 1, l1), Vehicle(1, 2, l2)], MonotonicClock())
        self.mission = Mission(self.cfg, self.fleet, self.run, out=sys.stderr)

    def hook(self, fn: Callable[[Mission], None]) -> None:
        self.fleet.watchdogs.append(lambda: fn(self.mission))

    def fly(self) -> MissionResult:
        try:
            return self.mission.run()
        finally:
            for v in self.fleet.vehicles:
                v.link.close()

    def close(self) -> None:
        self.emu.stop()


@pytest.fixture
def flight(tmp_path: Path) -> Iterator[Callable[..., Flight]]:
    made: list[Flight] = []

    def make(config: Path, **kw: Any) -> Flight:
        f = Flight(config, tmp_path, **kw)
        made.append(f)
        return f

    yield make
    for f in made:
        f.close()


def offline_peak_th3(config: Path, tau_s: float, rate_hz: float, duration_s: float = 20.0) -> float:
    """Peak |th3| [deg] of the same law, rate and inner-loop lag, flown offline on the emulator's plant."""
    from sim_plant.plant import Plant, PlantConfig, VehicleModel

    cfg = load_mission(config)
    s = cfg.scenario
    plant = Plant(s, PlantConfig(vehicles=(VehicleModel(tau_s=tau_s), VehicleModel(tau_s=tau_s))))
    law = s.law(cfg.mission.law)
    k = round(plant.config.physics_rate_hz / rate_hz)
    peak = 0.0
    for _ in range(int(duration_s * rate_hz)):
        st = plant.paper_state()
        ta = remark1(law.update(st, s.target), s.controller_params, s.limits)
        plant.command_plane(0, ta.phi1_rad, ta.f1_n)
        plant.command_plane(1, ta.phi2_rad, ta.f2_n)
        plant.step(k)
        peak = max(peak, abs(float(np.degrees(plant.swing()[0][2]))))
    return peak


@pytest.mark.slow
def test_group1_mission_completes_like_the_offline_run(flight: Callable[..., Flight]) -> None:
    from mavlift.control.kernels import law_kernel_rows
    from mavlift.offboard.step import step_kernel

    f = flight(CONFIGS / "paper_group1.toml", px4_like=True)
    loaded = (set(step_kernel.signatures), set(law_kernel_rows.signatures))  # by Mission.__init__
    result = f.fly()
    assert result.status is MissionStatus.COMPLETE, result.reason
    # Nothing compiled in flight: a first call with another array layout compiles (a 0.45 s stall).
    assert (set(step_kernel.signatures), set(law_kernel_rows.signatures)) == loaded
    summary = json.loads((f.run.path / "summary.json").read_text())
    assert summary["exit_status"] == "COMPLETE"
    assert max(summary["final_error_m"]) < 0.05
    # Issue 13.6: judged like the offline run (same window, same tolerance), the energy law keeps V
    # non-increasing in flight too (it printed False: a 1e-9 tolerance per sample against a 250 Hz loop).
    assert summary["metrics"]["v_monotonic"] is True, summary["metrics"]["v_max_rise"]
    assert summary["metrics"]["would_stop"] == "none"
    hb = final_heartbeats(f.run.path / "flight.tlog")
    assert set(hb) == {1, 2}
    for m in hb.values():
        assert not m.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED, "both vehicles must end disarmed"
    state = control(f.emu, {"cmd": "state"})
    assert all(v["on_support"] and not v["armed"] for v in state["vehicles"])
    # The same law at the same rate through the same 50 ms inner loop, flown offline: peak swing within 15 %.
    offline = offline_peak_th3(CONFIGS / "paper_group1.toml", tau_s=0.05, rate_hz=f.cfg.mission.rate_hz)
    flown = summary["peak_theta_deg"][2]
    assert abs(flown - offline) <= 0.15 * offline, (flown, offline)
    # control.csv: one row per step, the simulator's columns first, parseable to the end.
    with (f.run.path / "control.csv").open() as fh:
        head = fh.readline().strip().split(",")
        rows = [ln.split(",") for ln in fh]
    assert head[:8] == ["t", "y1", "z1", "y2", "z2", "theta1", "theta2", "theta3"]
    assert len(rows) == summary["steps"] and all(len(r) == len(head) for r in rows)
    # The law's terms are logged and add up to the logged command, u1..u4.
    col = {n: k for k, n in enumerate(head)}
    for r in rows[:: max(1, len(rows) // 50)]:
        for i in range(1, 5):
            parts = sum(float(r[col[f"u{i}_{t}"]]) for t in ("position", "velocity", "swing", "coordination"))
            assert abs(parts - float(r[col[f"u{i}"]])) < 1e-6 * max(1.0, abs(parts))


def test_frozen_telemetry_sends_both_to_hold_link_lost(flight: Callable[..., Flight]) -> None:
    f = flight(CONFIGS / "paper_group1.toml")
    fired: dict[str, float] = {}

    def freeze(m: Mission) -> None:
        if "t" not in fired and m.phase == "fly" and m.vehicle_now() - (m._offboard_t or 0) > 2.0:
            control(f.emu, {"cmd": "fault", "vehicle": 1, "freeze": True})
            fired["t"] = m.vehicle_now()

    f.hook(freeze)
    result = f.fly()
    assert result.status is MissionStatus.LINK_LOST, result.reason
    assert "vehicle 2" in result.reason
    detected = f.mission.failsafe_at
    assert detected is not None and detected - fired["t"] < 0.6, "the stale limit is 0.3 s of vehicle time"
    state = control(f.emu, {"cmd": "state"})
    assert [v["mode"] for v in state["vehicles"]] == ["AUTO.LOITER", "AUTO.LOITER"], state["vehicles"]
    assert state["t_s"] - fired["t"] < 5.0


def _stop_swing_sensor_and_observer(f: Flight, m: Mission) -> None:
    """The swing sensor stops and vehicle 1's HIGHRES_IMU is turned off: the observer the sensor falls back to
    loses its input too."""
    control(f.emu, {"cmd": "fault", "swing_sensor_stopped": True})
    m.fleet.vehicles[0].send_command(px4.Cmd.SET_MESSAGE_INTERVAL, (mavlink2.MAVLINK_MSG_ID_HIGHRES_IMU, -1.0))


def test_a_failsafe_landing_is_logged_to_the_disarm(flight: Callable[..., Flight]) -> None:
    """Issue 13.2: whatever ended the flight, control.csv goes on through the landing and the disarm. Here the
    swing sensor and the observer it falls back to are lost (SWING_LOST) with ``on_failsafe = "land"``: the rows
    go on, on the last estimate."""
    f = flight(CONFIGS / "paper_group1.toml", mission_toml='[mission]\non_failsafe = "land"\n', px4_like=True)

    def stop(m: Mission) -> None:  # 6 s into the flight: up near the 10 m targets
        if m.phase == "fly" and m.vehicle_now() - (m._offboard_t or 0) > 6.0 and not getattr(m, "_stopped", False):
            _stop_swing_sensor_and_observer(f, m)
            m._stopped = True  # type: ignore[attr-defined]

    f.hook(stop)
    result = f.fly()
    assert result.status is MissionStatus.SWING_LOST, result.reason
    state = control(f.emu, {"cmd": "state"})
    assert all(not v["armed"] and v["on_support"] for v in state["vehicles"]), state["vehicles"]
    summary = json.loads((f.run.path / "summary.json").read_text())
    assert len((f.run.path / "control.csv").read_text().splitlines()) - 1 == summary["steps"]
    assert_landing_logged(f.run.path / "control.csv")
    # Issue 13.6: a flight shorter than 10 s has no residual swing: null with the reason, never NaN.
    metrics = summary["metrics"]
    assert metrics["residual_swing_deg"] is None and "not 10" in metrics["not_available"]["residual_swing_deg"]


def test_a_swing_sensor_that_stops_falls_back_to_the_observer(flight: Callable[..., Flight],
                                                               capfd: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    """Issue 19: the sensor silent in flight, the bridge flies on the swing observer (docs/observer.md) to the end,
    and says so on the console and its status line."""
    f = flight(CONFIGS / "paper_group1.toml")

    def stop(m: Mission) -> None:  # 6 s into the flight: the observer has converged (3 s, docs/observer.md)
        if m.phase == "fly" and m.vehicle_now() - (m._offboard_t or 0) > 6.0 and not getattr(m, "_stopped", False):
            control(f.emu, {"cmd": "fault", "swing_sensor_stopped": True})
            m._stopped = True  # type: ignore[attr-defined]

    f.hook(stop)
    result = f.fly()
    assert getattr(f.mission, "_stopped", False), "the sensor was never stopped"
    assert result.status is MissionStatus.COMPLETE, result.reason
    err = capfd.readouterr().err
    assert "s old: flying on the swing observer" in err
    assert "swing=observer" in err


def test_swing_sensor_and_observer_loss_aborts(flight: Callable[..., Flight]) -> None:
    f = flight(CONFIGS / "paper_group1.toml")

    def stop(m: Mission) -> None:
        if m.phase == "fly" and m.vehicle_now() - (m._offboard_t or 0) > 6.0 and not getattr(m, "_stopped", False):
            _stop_swing_sensor_and_observer(f, m)
            m._stopped = True  # type: ignore[attr-defined]

    f.hook(stop)
    result = f.fly()
    assert result.status is MissionStatus.SWING_LOST, result.reason
    assert "observer" in result.reason
    state = control(f.emu, {"cmd": "state"})
    assert all(v["mode"] != "OFFBOARD" for v in state["vehicles"]), "no vehicle is left in OFFBOARD"


def test_offboard_refused_aborts_cleanly(flight: Callable[..., Flight]) -> None:
    # COM_OF_LOSS_T = 0 (PX4 allows 0..60 s): no setpoint is ever young enough, so OFFBOARD is always refused.
    f = flight(CONFIGS / "paper_group1.toml", extra_toml="\n[autopilot.params]\nCOM_OF_LOSS_T = 0.0\n")
    result = f.fly()
    assert result.status is MissionStatus.OFFBOARD_REJECTED, result.reason
    assert "OFFBOARD" in result.reason and "after a retry" in result.reason
    state = control(f.emu, {"cmd": "state"})
    assert all(not v["armed"] and v["on_support"] for v in state["vehicles"]), state["vehicles"]


def test_offboard_refused_once_is_retried_after_streaming_again(flight: Callable[..., Flight]) -> None:
    """A vehicle that ACKs the first OFFBOARD switch but stays in Hold (PX4 saw a stream older than COM_OF_LOSS_T:
    a bridge starved of CPU) gets the stream again and one more switch, and the mission flies."""
    # With a wider settling band than the 5 cm default, as the PX4 configs fly: the verdict and the metrics
    # table judge settling by that one band (issue 17.3).
    f = flight(CONFIGS / "paper_group1.toml", extra_toml="\n[autopilot.params]\nCOM_OF_LOSS_T = 0.0\n",
               mission_toml="[mission]\nsettle_band_m = 0.3\n")  # fmt: skip
    switches: list[int] = []
    for v in f.fleet.vehicles:
        send = v.send_command

        def send_and_heal(cmd: int, params: tuple[float, ...], confirmation: int = 0, v=v, send=send) -> bool:
            ok = send(cmd, params, confirmation)
            if cmd == px4.Cmd.DO_SET_MODE and params[1:2] == (float(px4.Px4Mode.OFFBOARD.main),):
                switches.append(v.index)
                # After the first switch has reached it (in order, on loopback), the vehicle takes streams again.
                v.link.send(v.link.mav.param_set_encode(v.sysid, 1, b"COM_OF_LOSS_T", 1.0,
                                                        mavlink2.MAV_PARAM_TYPE_REAL32))  # fmt: skip
            return ok

        v.send_command = send_and_heal  # type: ignore[method-assign]
    result = f.fly()
    assert result.status is MissionStatus.COMPLETE, result.reason
    assert switches.count(0) >= 2 and switches.count(1) >= 2, f"no second switch: {switches}"
    assert "within 0.3 m" in result.reason
    m = result.metrics
    assert m is not None and m.settle_band_m == 0.3 and m.settling_time_band_s is not None
    table = metrics_table({"energy": m})
    assert "settling, mission band 0.3 m [s]" in table and "extra, tighter than the mission's band" in table


def _start_and_wait_for_flight(out: Path) -> subprocess.Popen[str]:
    p = subprocess.Popen(
        [sys.executable, "-m", "mavlift", "mission", "run", str(CONFIGS / "paper_group1.toml"), "--emulator",
         "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        csv_path = out / "control.csv"
        if csv_path.exists() and sum(1 for ln in csv_path.open() if ln.endswith(",fly\n")) > 600:
            return p
        time.sleep(0.2)
    p.kill()
    pytest.fail("the mission never reached the flight phase")


def test_sigint_during_flight_lands_both_and_keeps_the_log(tmp_path: Path) -> None:
    out = tmp_path / "run"
    p = _start_and_wait_for_flight(out)
    try:
        p.send_signal(signal.SIGINT)
        _stdout, stderr = p.communicate(timeout=300)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 1, stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["exit_status"] == "USER_ABORT"
    hb = final_heartbeats(out / "flight.tlog")
    assert set(hb) == {1, 2} and all(not m.base_mode & 128 for m in hb.values()), "landed and disarmed"
    lines = (out / "control.csv").read_text().splitlines()
    assert len(lines) - 1 == summary["steps"], "the log holds every step"
    assert "landing both vehicles" in stderr
    # Issue 13.2: the log goes on through the landing to the disarm (it once stopped at the last `fly` row).
    assert_landing_logged(out / "control.csv")


def assert_landing_logged(path: Path) -> None:
    """control.csv has the landing: `land` rows after the flight, down to the 8 m supports (landed) at its end."""
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    phases = [r["phase"] for r in rows]
    assert "fly" in phases and phases[-1] == "land", phases[-1]
    land = [r for r in rows[phases.index("fly") :] if r["phase"] == "land"]
    z = [(float(r["z1"]), float(r["z2"])) for r in land]
    # In the air when it began (the flight climbs from the supports at 8 m), logged down to the supports; at
    # MPC_LAND_SPEED = 0.7 m/s that is many rows (the free-running emulator outside OFFBOARD may send fewer
    # than 250 positions per vehicle second under load, so only a floor is asserted).
    assert min(z[0]) > 8.5, f"the landing starts in the air: {z[0]}"
    assert max(z[-1]) < 8.2, f"and is logged down to the supports: {z[-1]}"
    assert len(land) > 100, len(land)


def test_second_sigint_kills_the_motors(tmp_path: Path) -> None:
    out = tmp_path / "run"
    p = _start_and_wait_for_flight(out)
    try:
        p.send_signal(signal.SIGINT)
        # The landing is logged now (issue 13.2), so the last row is the moment of the kill, not the last
        # flight row: the second interrupt comes soon after the first, while both are still well up.
        time.sleep(0.1)
        p.send_signal(signal.SIGINT)
        _stdout, stderr = p.communicate(timeout=300)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 1, stderr
    assert "Ctrl-C again to KILL" in stderr and "KILL, forced disarm" in stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["exit_status"] == "KILLED"
    hb = final_heartbeats(out / "flight.tlog")
    assert all(not m.base_mode & 128 for m in hb.values()), "forced disarm"
    # Killed in the air: the heights logged at the kill are well above the 8 m supports (the log goes on while
    # the bridge waits for the HEARTBEATs to show the disarm: PX4 shows it only at its next 1 Hz tick).
    with (out / "control.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    at_kill = next(r for r in rows if r["phase"] == "kill")
    assert float(at_kill["z1"]) > 8.5 and float(at_kill["z2"]) > 8.5, at_kill


def run_cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "mavlift", *args], capture_output=True, text=True, timeout=timeout,
                          cwd=ROOT)  # fmt: skip


def test_unreachable_vehicle_is_one_line_exit_2(tmp_path: Path) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text((CONFIGS / "paper_group1.toml").read_text() + "\n[mission]\nconnect_timeout_s = 1.0\n")
    r = run_cli("mission", "run", str(cfg), "--url", "udpin://127.0.0.1:1", "--url", "udpin://127.0.0.1:2",
                "--out", str(tmp_path / "o"))  # fmt: skip
    assert r.returncode == 2
    assert "CONNECT_FAILED" in r.stderr and "vehicle 1 (sysid 1" in r.stderr and "Traceback" not in r.stderr


def test_vehicle_commands_take_more_urls_than_two_without_a_traceback() -> None:
    """Three --url and no --config: each gets its own link (no signing key), and silence is one line, exit 2.
    Regression: the keys list had two entries whatever the number of URLs (IndexError)."""
    ports = []
    for _ in range(3):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            ports.append(s.getsockname()[1])
    urls = [a for p in ports for a in ("--url", f"udpin://127.0.0.1:{p}")]
    r = run_cli("status", *urls, "--timeout", "0.5")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert r.stderr.strip().count("\n") == 0 and "no HEARTBEAT" in r.stderr


def test_wrong_sysid_connects_nothing_and_arms_nothing(flight: Callable[..., Flight], tmp_path: Path) -> None:
    f = flight(CONFIGS / "paper_group1.toml", mission_toml="[mission]\nconnect_timeout_s = 3.0\n")
    f.fleet.vehicles[1].sysid = 7  # the config expects sysid 7 where the emulator's vehicle 2 is sysid 2
    result = f.fly()
    assert result.status is MissionStatus.CONNECT_FAILED and "sysid 7" in result.reason
    assert result.status.exit_code == 2
    state = control(f.emu, {"cmd": "state"})
    assert all(not v["armed"] for v in state["vehicles"])


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--url", "udpin://0.0.0.0"], "--url must be given twice"),
        (["--url", "udpin://0.0.0.0:14540", "--url", "bogus"], "--url for vehicle 2: 'bogus': not a link URL"),
        (["--url", "udpin://0.0.0.0:99999", "--url", "udpin://0.0.0.0:14541"], "1..65535"),
        (["--emulator", "--url", "a", "--url", "b"], "exclude each other"),
    ],
)
def test_bad_mission_arguments_one_line_exit_2(args: list[str], needle: str, tmp_path: Path) -> None:
    r = mavlift_in_process("mission", "run", str(CONFIGS / "paper_group1.toml"), *args, "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and needle in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_mission_config_errors_exit_2(tmp_path: Path) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text((CONFIGS / "paper_group1.toml").read_text() + "\n[mission]\nrate_hz = 50.0\n")
    r = mavlift_in_process("mission", "run", str(cfg), "--emulator", "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "mission.rate_hz: 50 Hz is too slow" in r.stderr
    cfg.write_text((CONFIGS / "paper_group1.toml").read_text() + "\n[mission]\ngeofence_z_m = [0.0, 5.0]\n")
    r = mavlift_in_process("mission", "run", str(cfg), "--emulator", "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "outside the geofence" in r.stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
@pytest.mark.parametrize("group", [2, 3])
def test_groups_2_and_3_complete(flight: Callable[..., Flight], group: int) -> None:
    f = flight(CONFIGS / f"paper_group{group}.toml", px4_like=True)
    result = f.fly()
    assert result.status is MissionStatus.COMPLETE, result.reason
    assert max(result.summary["final_error_m"]) < 0.05
    hb = final_heartbeats(f.run.path / "flight.tlog")
    assert set(hb) == {1, 2} and all(not m.base_mode & 128 for m in hb.values()), "landed and disarmed"
    # Group 3 flies through both pulses (30 s, 60 s of emulator time) before it may settle.
    duration = 75.0 if group == 3 else 25.0
    offline = offline_peak_th3(CONFIGS / f"paper_group{group}.toml", 0.05, f.cfg.mission.rate_hz, duration)
    flown = result.summary["peak_theta_deg"][2]
    assert abs(flown - offline) <= 0.15 * offline, (flown, offline)


def test_a_vehicle_leaving_offboard_on_its_own_aborts(flight: Callable[..., Flight]) -> None:
    # Regression: a vehicle auto-disarmed before the switch once flew on "in OFFBOARD" unnoticed. Here vehicle
    # 1's uplink dies, so after COM_OF_LOSS_T its own failsafe takes it out of OFFBOARD: the bridge must see
    # that in its HEARTBEAT, stop, and take the other vehicle out of OFFBOARD too.
    f = flight(CONFIGS / "paper_group1.toml", px4_like=True)
    fired: dict[str, float] = {}

    def cut(m: Mission) -> None:
        if "t" not in fired and m.phase == "fly" and m.steps > 500:
            control(f.emu, {"cmd": "fault", "vehicle": 0, "loss_up": 1.0})
            fired["t"] = m.vehicle_now()

    f.hook(cut)
    result = f.fly()
    assert result.status is MissionStatus.OFFBOARD_LOST, result.reason
    assert "vehicle 1" in result.reason
    state = control(f.emu, {"cmd": "state"})
    # No vehicle is left flying OFFBOARD. Vehicle 1, its uplink dead, is in its own failsafe: PX4's no-RC descent
    # may already have landed and disarmed it, and a disarmed PX4 shows its OFFBOARD intent again (as on PX4 SITL).
    assert all(not (v["armed"] and v["mode"] == "OFFBOARD") for v in state["vehicles"]), state["vehicles"]
    assert state["vehicles"][1]["mode"] == "AUTO.LOITER"


def test_dry_run_prints_setpoints_and_arms_nothing(tmp_path: Path) -> None:
    l1, l2 = open_link_pair()
    port = l1.endpoint.port
    l1.close()
    l2.close()  # the CLI binds them next (a small window; the pair was free a moment ago)
    emu = start_emulator(CONFIGS / "paper_group1.toml", port, lockstep=True, log_dir=tmp_path)
    try:
        r = run_cli("mission", "run", str(CONFIGS / "paper_group1.toml"), "--dry-run",
                    "--url", f"udpin://127.0.0.1:{port}", "--url", f"udpin://127.0.0.1:{port + 1}")  # fmt: skip
        assert r.returncode == 0, r.stderr
        lines = [ln for ln in r.stderr.splitlines() if ln.startswith("setpoint ")]
        assert len(lines) == 5 and "UAV1 q=" in lines[0] and "thrust=" in lines[0]
        assert "DRY_RUN" in r.stdout
        state = control(emu, {"cmd": "state"})
        assert all(not v["armed"] and v["mode"] != "OFFBOARD" for v in state["vehicles"])
        stats = control(emu, {"cmd": "stats"})
        assert stats["setpoints_accepted"] == [0, 0], "a dry run sends no setpoint"
    finally:
        emu.stop()


def test_vehicle_commands_against_the_emulator(tmp_path: Path) -> None:
    l1, l2 = open_link_pair()
    port = l1.endpoint.port
    l1.close()
    l2.close()
    emu = start_emulator(CONFIGS / "paper_group1.toml", port, lockstep=False, speed=4.0, log_dir=tmp_path)
    urls = ["--url", f"udpin://127.0.0.1:{port}", "--url", f"udpin://127.0.0.1:{port + 1}"]
    try:
        r = run_cli("status", *urls)
        assert r.returncode == 0, r.stderr
        assert r.stdout.count("AUTO.LOITER disarmed") == 2 and "NED" in r.stdout
        r = run_cli("takeoff", "--vehicle", "2", *urls)
        assert r.returncode == 0 and "vehicle 2 (sysid 2" in r.stdout and "takeoff: accepted" in r.stdout, r.stderr
        state = control(emu, {"cmd": "state"})
        assert [v["armed"] for v in state["vehicles"]] == [False, True]
        assert state["vehicles"][1]["mode"] in ("AUTO.TAKEOFF", "AUTO.LOITER")
        time.sleep(2.0)  # 8 s of emulator time: up at the takeoff height
        r = run_cli("hold", "--vehicle", "2", *urls)
        assert r.returncode == 0, r.stderr
        assert control(emu, {"cmd": "state"})["vehicles"][1]["mode"] == "AUTO.LOITER"
        r = run_cli("kill", "--vehicle", "2", *urls)
        assert r.returncode == 2 and "--yes" in r.stderr, "kill needs confirmation"
        assert control(emu, {"cmd": "state"})["vehicles"][1]["armed"]
        r = run_cli("land", "--vehicle", "2", *urls)
        assert r.returncode == 0, r.stderr
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline and control(emu, {"cmd": "state"})["vehicles"][1]["armed"]:
            time.sleep(0.2)
        v2 = control(emu, {"cmd": "state"})["vehicles"][1]
        assert not v2["armed"] and v2["on_support"], "landed and auto-disarmed"
        r = run_cli("disarm", "--vehicle", "1", *urls)
        assert r.returncode == 0, r.stderr
    finally:
        emu.stop()


def test_origin_from_home_positions(flight: Callable[..., Flight]) -> None:
    # Vehicle 2's local origin is not configured: the bridge places it from both vehicles' GPS_GLOBAL_ORIGIN.
    # The emulator boots each vehicle at its start position (paper (2, 8) for vehicle 2, 2 m North of
    # vehicle 1), so that is what must come out, and the mission must fly to the right place with it.
    f = flight(CONFIGS / "paper_group1.toml", px4_like=True,
               mission_toml='[[vehicle]]\norigin_m = [0.0, 8.0]\n\n[[vehicle]]\norigin = "home"\n')  # fmt: skip
    result = f.fly()
    assert result.status is MissionStatus.COMPLETE, result.reason
    m2 = f.mission.mappings[1]
    # The height then loses EKF2's start error, which home's local z shows (the emulator copies PX4's).
    z_home = FidelityConfig().ekf_z_offset_m[1]
    assert abs(m2.origin_y_m - 2.0) < 0.05 and abs(m2.origin_z_m - (8.0 + z_home)) < 0.05, m2
    state = control(f.emu, {"cmd": "state"})
    assert max(result.summary["final_error_m"]) < 0.05
    assert abs(state["q"][2] - 4.0) < 0.1, "vehicle 2 ended at its target's Y before landing"


def test_emulator_killed_mid_flight_ends_link_lost_without_hanging(flight: Callable[..., Flight]) -> None:
    # Both links go silent at once, so vehicle time stops too: only the wall-clock silence limit can tell.
    f = flight(CONFIGS / "paper_group1.toml")
    killed: dict[str, float] = {}

    def kill(m: Mission) -> None:
        if "t" not in killed and m.phase == "fly" and m.steps > 400:
            f.emu.proc.kill()
            killed["t"] = time.monotonic()

    f.hook(kill)
    result = f.fly()
    assert result.status is MissionStatus.LINK_LOST and "silent" in result.reason, result.reason
    assert time.monotonic() - killed["t"] < f.cfg.mission.link_timeout_wall_s + 10.0, "nothing hangs"
    summary = json.loads((f.run.path / "summary.json").read_text())
    assert summary["exit_status"] == "LINK_LOST"
    rows = (f.run.path / "control.csv").read_text().splitlines()
    assert len(rows) - 1 == summary["steps"]


def test_lossy_late_link_ends_safe_and_named(flight: Callable[..., Flight]) -> None:
    """Group 1, energy law, 20 % loss both ways plus 50 ms one-way latency both ways (docs/results/faults.md).

    Loss alone is flown through (the loop steps on what arrives, lost ACKs are judged by HEARTBEATs), but the
    law's coordination term has a -200 1/s mode (docs/model.md): 100 ms of round trip is far beyond its delay
    margin, the thrust chatters between its limits and the pair climbs. So the mission cannot COMPLETE; what
    it must do is end in a named safe state, never leave a vehicle armed in OFFBOARD."""
    faults = "[faults]\nloss_down = 0.2\nloss_up = 0.2\nlatency_down_s = 0.05\nlatency_up_s = 0.05\nseed = 7\n"
    f = flight(CONFIGS / "paper_group1.toml", extra_toml=faults, mission_toml="[mission]\ntimeout_s = 60.0\n")
    result = f.fly()
    assert result.status in (MissionStatus.SATURATED, MissionStatus.GEOFENCE, MissionStatus.SWING_LIMIT,
                             MissionStatus.TIMEOUT), result.reason  # fmt: skip
    assert result.status.exit_code == 1 and result.reason
    summary = json.loads((f.run.path / "summary.json").read_text())
    assert summary["exit_status"] == result.status.name and summary["failsafe_at_s"] is not None
    state = control(f.emu, {"cmd": "state"})
    assert not any(v["armed"] and v["mode"] == "OFFBOARD" for v in state["vehicles"]), state["vehicles"]
    faults_seen = control(f.emu, {"cmd": "stats"})["faults"]
    assert min(faults_seen["dropped_down"]) > 20 and min(faults_seen["dropped_up"]) > 20  # the faults were on
    # The chatter is caught as SATURATED within mission.saturation_window_s, and in any case a run-away is
    # stopped near the flight's box (mission.corridor_m = 5 m around start..target), not at the 60 m geofence
    # ceiling it once climbed to.
    with (f.run.path / "control.csv").open(newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r["phase"] == "fly"]
    assert rows
    peak_z = max(max(float(r["z1"]), float(r["z2"])) for r in rows)
    assert peak_z < 10.0 + 5.0 + 1.0, peak_z
    assert result.status is MissionStatus.SATURATED, result.reason  # long before the corridor


def test_a_lost_position_of_one_vehicle_does_not_stall_the_loop(flight: Callable[..., Flight]) -> None:
    """30 % of vehicle 2's telemetry lost, vehicle 1's intact: the bridge steps on vehicle 1's new position
    when vehicle 2's has not come within two loop periods (``partial_steps``). Waiting for the pair instead
    left the lockstep emulator waiting for an answer that never came, 0.5 s of wall time per lost packet."""
    f = flight(CONFIGS / "paper_group1.toml", extra_toml="[faults]\nloss_down = [0.0, 0.3]\nseed = 3\n",
               mission_toml="[mission]\ntimeout_s = 60.0\n")  # fmt: skip
    result = f.fly()
    assert result.status is MissionStatus.COMPLETE, result.reason
    summary = json.loads((f.run.path / "summary.json").read_text())
    assert summary["partial_steps"] > 50
    # The wait for vehicle 2 ends in a step on the new data, not in a repeat of the old setpoint, which
    # (stamped with vehicle 1's new time) would answer vehicle 1's lockstep gate with stale commands.
    assert summary["resent_setpoints"] < summary["partial_steps"] / 10
    assert max(summary["final_error_m"]) < 0.05
    # Waiting for the pair timed out one gate per lost packet (timeouts ~ partial_steps). A gate also times out
    # when a loaded machine holds the bridge off the CPU for 0.5 s, so the verdict is the ratio, not zero.
    timeouts = control(f.emu, {"cmd": "stats"})["lockstep"]["timeouts"]
    assert timeouts < summary["partial_steps"] / 20, (timeouts, summary["partial_steps"])


def test_leaving_the_corridor_ends_geofence_in_hold(flight: Callable[..., Flight]) -> None:
    """``mission.corridor_m``: a UAV more than that outside the box from where it was at the switch to
    OFFBOARD to its target ends the flight (GEOFENCE, both in Hold). Group 1's climb overshoots its target
    height by a few cm, so a 1 cm corridor trips in an otherwise normal flight."""
    f = flight(CONFIGS / "paper_group1.toml", mission_toml="[mission]\ncorridor_m = 0.01\n")
    result = f.fly()
    assert result.status is MissionStatus.GEOFENCE and "corridor_m = 0.01" in result.reason, result.reason
    state = control(f.emu, {"cmd": "state"})
    assert all(v["armed"] and v["mode"] == "AUTO.LOITER" for v in state["vehicles"]), state["vehicles"]
