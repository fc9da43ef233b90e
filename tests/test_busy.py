"""Waiting for datagrams: busy polling before select (mavlift.link.busy), the fleet's ready-link polling, and
the settings that set both ends' budgets."""

from __future__ import annotations

import resource
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from mavlift.backends.emulator_process import open_link_pair
from mavlift.config import ConfigError, load_mission
from mavlift.link import busy
from mavlift.link.clock import ManualClock, MonotonicClock
from mavlift.offboard.fleet import Fleet
from mavlift.offboard.vehicle import Vehicle
from sim_plant.config import emulator_config_from_dict

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"


def _pair() -> tuple[socket.socket, socket.socket]:
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.connect(rx.getsockname())
    return rx, tx


def _voluntary_switches() -> int:
    """This thread's voluntary context switches: each sleep in select is one."""
    return resource.getrusage(resource.RUSAGE_THREAD).ru_nvcsw


def test_busy_polling_does_not_sleep_and_still_sees_the_datagram() -> None:
    rx, tx = _pair()
    try:
        # Nothing arrives: for the whole budget the thread looks without ever sleeping...
        before = _voluntary_switches()
        assert busy.poll_without_sleeping([rx], 0.05) == []
        polled = _voluntary_switches() - before
        # ... while a plain wait sleeps in select.
        before = _voluntary_switches()
        assert busy.wait_readable([rx], 0.02) == []
        slept = _voluntary_switches() - before
        assert slept >= 1 and polled < slept, (polled, slept)
        # A datagram sent while it polls is seen.
        t = threading.Timer(0.01, lambda: tx.send(b"x"))
        t.start()
        assert busy.poll_without_sleeping([rx], 1.0) == [rx]
        t.join()
    finally:
        rx.close()
        tx.close()


def test_wait_readable_returns_what_is_ready_and_times_out_empty() -> None:
    rx, tx = _pair()
    other, _tx2 = _pair()
    try:
        tx.send(b"x")
        time.sleep(0.01)
        for b in (0.0, 0.001):
            assert busy.wait_readable([other, rx], 0.5, busy_s=b) == [rx]
        rx.recv(16)
        t0 = time.perf_counter()
        assert busy.wait_readable([other, rx], 0.02, busy_s=0.01) == []
        assert time.perf_counter() - t0 >= 0.02
    finally:
        for s in (rx, tx, other, _tx2):
            s.close()


def test_busy_polling_is_off_on_a_single_cpu() -> None:
    code = ("import os; os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]}); "
            "import mavlift.link.busy as b; print(b.BUSY_POLL_OK, b.cpus_available())")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False", "1"]


def test_the_fleet_polls_only_the_links_found_readable() -> None:
    l1, l2 = open_link_pair()
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        v1, v2 = Vehicle(0, 1, l1), Vehicle(1, 2, l2)
        fleet = Fleet([v1, v2], MonotonicClock(), busy_poll_s=0.001)
        hb = mavlink2.MAVLink_heartbeat_message(2, mavlink2.MAV_AUTOPILOT_PX4, 0, 0, 3, 3)
        peer.sendto(hb.pack(mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)), ("127.0.0.1", l1.endpoint.port))
        time.sleep(0.01)
        ready = fleet.idle()
        assert ready == [v1]
        peer.sendto(hb.pack(mavlink2.MAVLink(None, srcSystem=2, srcComponent=1)), ("127.0.0.1", l2.endpoint.port))
        time.sleep(0.01)
        fleet.pump(ready)  # vehicle 2's heartbeat is in its socket, but its link was not found readable
        assert v1.cache.heartbeat is not None and v2.cache.heartbeat is None
        fleet.pump()
        assert v2.cache.heartbeat is not None
    finally:
        peer.close()
        l1.close()
        l2.close()


@pytest.mark.parametrize("value", ["-1.0", "20000.0", "true"])
def test_bad_busy_poll_settings_are_named(tmp_path: Path, value: str) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text((CONFIGS / "paper_group1.toml").read_text() + f"\n[mission]\nbusy_poll_us = {value}\n")
    with pytest.raises(ConfigError, match="busy_poll_us"):
        load_mission(cfg)
    with pytest.raises(ConfigError, match=r"clock\.lockstep_busy_poll_us"):
        emulator_config_from_dict({"clock": {"lockstep_busy_poll_us": float(value) if value != "true" else True}},
                                  "emulator.toml")  # fmt: skip


def test_the_mission_takes_its_busy_poll_budget_from_the_config(tmp_path: Path) -> None:
    from mavlift.offboard.mission import Mission

    cfg = tmp_path / "c.toml"
    cfg.write_text((CONFIGS / "paper_group1.toml").read_text() + "\n[mission]\nbusy_poll_us = 120.0\n")
    l1, l2 = open_link_pair()
    try:
        fleet = Fleet([Vehicle(0, 1, l1), Vehicle(1, 2, l2)], MonotonicClock())
        Mission(load_mission(cfg), fleet, None)
        assert fleet.busy_poll_s == pytest.approx(120e-6)
    finally:
        l1.close()
        l2.close()


class _TickingClock(ManualClock):
    """Moves 1 ms at every reading, so each reading the fleet takes is told apart."""

    def now(self) -> float:
        self.advance(0.001)
        return super().now()


def test_each_link_is_stamped_when_it_is_read() -> None:
    """A position's arrival time (the loop latency's start, the data's wall age) is the moment its own link was
    read, not the start of a pass that first took in the other link's messages."""
    l1, l2 = open_link_pair()
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        v1, v2 = Vehicle(0, 1, l1), Vehicle(1, 2, l2)
        fleet = Fleet([v1, v2], _TickingClock())
        for sysid, link in ((1, l1), (2, l2)):
            lp = mavlink2.MAVLink_local_position_ned_message(1000, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0)
            peer.sendto(lp.pack(mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)),
                        ("127.0.0.1", link.endpoint.port))  # fmt: skip
        time.sleep(0.01)
        fleet.pump()
        a, b = v1.cache.local_position, v2.cache.local_position
        assert a is not None and b is not None and b.rx_s > a.rx_s
    finally:
        peer.close()
        l1.close()
        l2.close()
