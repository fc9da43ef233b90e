"""Issue 13.4: a wait for vehicles says what it waits for while it waits, and names every vehicle that did not
answer. Real UDP on loopback: one port hears a real MAVLink HEARTBEAT stream, the other hears nothing."""

from __future__ import annotations

import re
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink2

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"


def free_udp_ports(n: int) -> list[int]:
    socks = []
    for _ in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        socks.append(s)
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


@pytest.fixture
def heartbeats_to() -> Iterator[list[int]]:
    """A PX4-like HEARTBEAT (sysid 1, compid 1) at 10 Hz to every port appended to the yielded list."""
    ports: list[int] = []
    stop = threading.Event()

    def send() -> None:
        mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            while not stop.is_set():
                msg = mavlink2.MAVLink_heartbeat_message(
                    mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, 0, 0, mavlink2.MAV_STATE_STANDBY, 3
                )
                buf = msg.pack(mav)
                for p in ports:
                    s.sendto(buf, ("127.0.0.1", p))
                time.sleep(0.1)

    th = threading.Thread(target=send, daemon=True)
    th.start()
    yield ports
    stop.set()
    th.join(timeout=2)


def run_cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "mavlift", *args], capture_output=True, text=True, timeout=timeout,
                          cwd=ROOT)  # fmt: skip


def test_status_says_what_it_waits_for_and_names_every_silent_vehicle() -> None:
    p1, p2 = free_udp_ports(2)
    r = run_cli("status", "--url", f"udpin://127.0.0.1:{p1}", "--url", f"udpin://127.0.0.1:{p2}", "--timeout", "4.5")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    lines = r.stderr.strip().splitlines()
    waiting = [ln for ln in lines if ln.startswith("mavlift: waiting for HEARTBEAT from ")]
    # One line every 2 s of the 4.5 s: at 2 s and 4 s, each naming both vehicles with their URLs.
    assert len(waiting) == 2, lines
    assert f"vehicle 1 (sysid 1, udpin://127.0.0.1:{p1}) and vehicle 2 (sysid 2, udpin://127.0.0.1:{p2})" in waiting[0]
    assert re.search(r": 2 s of 4\.5$", waiting[0]) and re.search(r": 4 s of 4\.5$", waiting[1]), waiting
    err = lines[-1]
    assert err.startswith("mavlift: error: ") and "vehicle 1 (sysid 1" in err and "vehicle 2 (sysid 2" in err, err
    assert "no HEARTBEAT within 4.5 s" in err


def test_status_names_only_the_vehicle_that_did_not_answer(heartbeats_to: list[int]) -> None:
    p1, p2 = free_udp_ports(2)
    heartbeats_to.append(p1)
    r = run_cli("status", "--url", f"udpin://127.0.0.1:{p1}", "--url", f"udpin://127.0.0.1:{p2}", "--timeout", "2.5")
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    waiting = [ln for ln in lines if "waiting for HEARTBEAT" in ln]
    assert len(waiting) == 1 and "vehicle 2 (sysid 2" in waiting[0] and "vehicle 1" not in waiting[0], lines
    assert "vehicle 2 (sysid 2" in lines[-1] and "vehicle 1" not in lines[-1], lines[-1]


def test_mission_connect_says_what_it_waits_for_and_names_both(tmp_path: Path) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text((CONFIGS / "paper_group1.toml").read_text() + "\n[mission]\nconnect_timeout_s = 2.5\n")
    p1, p2 = free_udp_ports(2)
    r = run_cli("mission", "run", str(cfg), "--url", f"udpin://127.0.0.1:{p1}", "--url", f"udpin://127.0.0.1:{p2}",
                "--out", str(tmp_path / "o"))  # fmt: skip
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    waiting = [ln for ln in r.stderr.splitlines() if "waiting for HEARTBEAT" in ln]
    assert len(waiting) == 1 and "vehicle 1 (sysid 1" in waiting[0] and "vehicle 2 (sysid 2" in waiting[0]
    assert waiting[0].endswith(": 2 s of 2.5"), waiting
    fail = [ln for ln in r.stderr.splitlines() if "CONNECT_FAILED" in ln]
    assert fail and "vehicle 1 (sysid 1" in fail[0] and "vehicle 2 (sysid 2" in fail[0], r.stderr


def test_a_verdict_of_the_loop_ends_a_command_without_raising_inside_the_fleet() -> None:
    """Issue 12.2: the tick is an object that records a broken rule (here: an interrupt) as its verdict; a
    command the fleet is waiting on stops waiting on it and returns, and the procedure raises the verdict,
    not the fleet. Two real loopback links with nobody behind them: no ACK ever comes."""
    from mavlift.backends.emulator_process import open_link_pair
    from mavlift.config import load_mission
    from mavlift.link.clock import MonotonicClock
    from mavlift.offboard.fleet import Fleet
    from mavlift.offboard.mission import Mission, MissionAbortError, MissionStatus
    from mavlift.offboard.vehicle import Vehicle

    l1, l2 = open_link_pair()
    try:
        fleet = Fleet([Vehicle(0, 1, l1), Vehicle(1, 2, l2)], MonotonicClock())
        mission = Mission(load_mission(CONFIGS / "paper_group1.toml"), fleet, None, out=sys.stderr)
        loop = mission.loop
        fleet.on_tick = loop.tick
        loop.interrupts = 1
        loop.tick()  # records, never raises
        assert loop.verdict is not None and loop.verdict.status is MissionStatus.USER_ABORT

        def sends() -> list[int]:
            return [v.link.stats.tx_packets + v.link.stats.tx_unsent for v in fleet.vehicles]

        before = sends()
        fleet.command_all(fleet.vehicles, 400, (1.0,), label="arm", stop_if=lambda: loop.verdict is not None)
        # One try per vehicle (and at most the companion heartbeat), not 5 unanswered tries and a CommandError.
        assert all(b - a <= 2 for a, b in zip(before, sends(), strict=True)), (before, sends())
        with pytest.raises(MissionAbortError) as exc:
            mission.procedures.command_all(fleet.vehicles, 400, (1.0,), label="arm")
        assert exc.value.status is MissionStatus.USER_ABORT
        loop.begin_abort()  # acted on: the loop stops judging, a new interrupt is no new verdict
        loop.tick()
        assert loop.verdict is None
    finally:
        l1.close()
        l2.close()
