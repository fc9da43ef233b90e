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


def run_cli(*args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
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
