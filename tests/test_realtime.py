"""The control loop's real-time scheduling (mission.rt_priority) and the two loop-latency fixes found on PX4:
a disabled swing source is not judged stale (which made every safety check read the links again), and a tick
that read the links itself is not followed by a wait for a socket that has nothing left (up to idle_wait_s)."""

from __future__ import annotations

import os
import resource
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from mavlift.backends.emulator_process import open_link_pair
from mavlift.config import load_mission
from mavlift.config.files import ConfigError
from mavlift.link.clock import MonotonicClock
from mavlift.offboard.fleet import Fleet
from mavlift.offboard.mission import MissionStatus
from mavlift.offboard.realtime import RealtimeScheduling
from mavlift.offboard.vehicle import Vehicle

ROOT = Path(__file__).resolve().parents[1]
POLICY = "import os; print(os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK)"


def _may_fifo() -> bool:
    return os.geteuid() == 0 or resource.getrlimit(resource.RLIMIT_RTPRIO)[0] >= 10


def test_rt_priority_runs_this_thread_fifo_and_children_normal_then_restores() -> None:
    if not _may_fifo():
        pytest.skip("SCHED_FIFO needs root or `ulimit -r 10` here")
    before = os.sched_getscheduler(0)
    with RealtimeScheduling(10) as rt:
        assert rt.granted and rt.refusal is None
        assert os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK == os.SCHED_FIFO
        assert os.sched_getparam(0).sched_priority == 10
        child = subprocess.run([sys.executable, "-c", POLICY], capture_output=True, text=True, check=True)
        assert int(child.stdout) == os.SCHED_OTHER  # an emulator or PX4 started by the mission is not real-time
    assert os.sched_getscheduler(0) == before and rt.describe() == {"asked": 10, "granted": True, "refusal": None}


def test_a_refused_rt_priority_is_one_line_and_flies_at_normal_priority() -> None:
    # A real refusal by the kernel: a process without CAP_SYS_NICE and RLIMIT_RTPRIO 0.
    code = (
        "import os, resource\n"
        "from mavlift.offboard.realtime import RealtimeScheduling\n"
        "if os.geteuid() == 0: os.setgid(65534); os.setuid(65534)\n"
        "resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))\n"
        "with RealtimeScheduling(60) as rt:\n"
        "    print(rt.granted, os.sched_getscheduler(0) == os.SCHED_OTHER)\n"
        "    print(rt.refusal)\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    (granted, normal), refusal = r.stdout.splitlines()[0].split(), r.stdout.splitlines()[1]
    assert granted == "False" and normal == "True"
    assert refusal.startswith("rt_priority = 60: SCHED_FIFO refused") and "ulimit -r 60" in refusal
    assert RealtimeScheduling(0).__enter__().refusal is None  # 0: nothing asked, nothing refused


@pytest.mark.parametrize("value", ["100", "-1", "1.5", "true", '"60"'])
def test_a_bad_rt_priority_is_one_line(tmp_path: Path, value: str) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text((ROOT / "configs/paper_group1.toml").read_text() + f"\n[mission]\nrt_priority = {value}\n")
    with pytest.raises(ConfigError) as e:
        load_mission(cfg)
    assert "rt_priority" in str(e.value) and "\n" not in str(e.value)
    with pytest.raises(ValueError, match="rt_priority"):
        RealtimeScheduling(100)


def test_a_tick_that_read_the_links_is_not_followed_by_a_wait_for_a_socket() -> None:
    l1, l2 = open_link_pair()
    fleet = Fleet([Vehicle(0, 1, l1), Vehicle(1, 2, l2)], MonotonicClock(), idle_wait_s=0.05)
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    hb = mavlink2.MAVLink_heartbeat_message(2, mavlink2.MAV_AUTOPILOT_PX4, 0, 0, 3, 3).pack(mav)
    idles: list[int] = []
    ticks: list[int] = []
    real_idle = fleet.idle

    def idle() -> list[Vehicle] | None:
        idles.append(len(ticks))
        return real_idle()

    def tick() -> None:
        ticks.append(len(ticks))
        if len(ticks) == 1:  # the tick takes in a datagram itself, as a stale-data check confirms on fresh reads
            peer.sendto(hb, ("127.0.0.1", l1.endpoint.port))
            while fleet.vehicles[0].cache.heartbeat is None:
                fleet.pump()

    fleet.idle = idle  # type: ignore[method-assign]
    fleet.on_tick = tick
    try:
        fleet.wait_until(lambda: len(ticks) >= 2, 5.0, "two ticks")
    finally:
        peer.close()
        l1.close()
        l2.close()
    assert 1 not in idles, "after a tick that read the links, the next pass waited on the sockets"


def test_a_disabled_swing_source_is_not_judged_stale(flight_disabled_swing: tuple) -> None:
    result, in_tick_pumps, steps = flight_disabled_swing
    assert result.status is MissionStatus.COMPLETE, result.reason
    # Each stale verdict is confirmed on links read just now; the swing age of a source that is never received
    # reads inf, and was judged: a second read of both links at every safety check (>= one per step).
    assert steps > 500 and in_tick_pumps < 0.05 * steps, (in_tick_pumps, steps)


@pytest.fixture
def flight_disabled_swing(tmp_path: Path) -> tuple:
    sys.path.insert(0, str(Path(__file__).parent))
    from test_mission import Flight

    # No swing sensor at all, as on PX4 SITL: the law flies blind (swing = "disabled").
    f = Flight(ROOT / "configs/paper_group1.toml", tmp_path, mission_toml='[mission]\nswing = "disabled"\n',
               extra_toml="[swing_sensor]\nenabled = false\n")  # fmt: skip
    counts = {"in_tick": 0, "inside": False}
    real_pump, real_tick = f.fleet.pump, f.mission.loop.tick

    def pump(ready: list[Vehicle] | None = None) -> int:
        counts["in_tick"] += counts["inside"]
        return real_pump(ready)

    def tick() -> None:
        counts["inside"] = True
        try:
            real_tick()
        finally:
            counts["inside"] = False

    f.fleet.pump = pump  # type: ignore[method-assign]
    f.mission.loop.tick = tick  # type: ignore[method-assign]
    try:
        result = f.fly()
    finally:
        f.close()
    return result, counts["in_tick"], f.mission.loop.steps


def test_a_stale_verdict_is_confirmed_reading_the_stalest_link_last() -> None:
    """Read first, the stale link was drained before the fresher link's newer data came in (a loaded machine
    saw LINK_LOST, 0.3-0.7 s "old" in vehicle time, in the stream before OFFBOARD): the confirming read takes
    the freshest link first and the stalest last."""
    from mavlift.offboard.loop import stalest_last

    a, b = object(), object()
    assert stalest_last((0.7, 0.0), [a, b]) == [b, a]  # type: ignore[list-item]
    assert stalest_last((0.0, 0.7), [a, b]) == [a, b]  # type: ignore[list-item]
