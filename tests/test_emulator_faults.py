"""Injected faults, from the config and at run time through the sim-control socket: packet loss per
direction, latency per direction, a vehicle's telemetry frozen (stale or silent), the swing sensor stopped."""

from __future__ import annotations

import itertools
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from emulator_fixtures import Emulator, start_emulator

from mavlift.link import px4
from mavlift.link.px4 import Cmd, Result

pytestmark = pytest.mark.integration

SPEED = 4.0


@pytest.fixture
def emu(tmp_path: Path) -> Iterator[Emulator]:
    e = start_emulator(tmp_path, clock=SPEED)
    e.connect()
    yield e
    e.stop()


def _stamps(msgs: list, kind: str, compid: int = 1) -> list[int]:
    return [m.time_boot_ms for m in msgs if m.get_type() == kind and m.get_srcComponent() == compid]


def test_downlink_loss_and_latency_from_the_config(tmp_path: Path) -> None:
    extra = "[faults]\nloss_down = [0.3, 0.0]\nlatency_down_s = [0.0, 0.2]\nseed = 3\n"
    emu = start_emulator(tmp_path, clock=SPEED, extra=extra)
    try:
        emu.connect()
        c0, c1 = emu.clients
        lags = []
        got0: list = []
        end = time.monotonic() + 1.0
        while time.monotonic() < end:  # read both links side by side
            c0.pump(0.005)
            c1.pump(0.0)
            got0 += c0.take()
            c1.take()
            if c0.newest_ms > 500:
                lags.append(c0.newest_ms - c1.newest_ms)
        s0 = _stamps(got0, "ATTITUDE")
        s0 = [s for s in s0 if s > 500]
        expected = (s0[-1] - s0[0]) / 10 + 1  # 100 Hz: one every 10 ms of emulator time
        assert 0.6 < len(s0) / expected < 0.8  # 30 % of the packets lost
        # Vehicle 1's telemetry is complete but 200 ms late: its newest sample trails vehicle 0's.
        lag = sorted(lags)[len(lags) // 2]
        assert 170 <= lag <= 230, lag
        stats = emu.stats()
        assert stats["faults"]["dropped_down"][0] > 0 and stats["faults"]["dropped_down"][1] == 0
    finally:
        emu.stop()


def test_uplink_loss_and_latency_at_run_time(emu: Emulator) -> None:
    c = emu.clients[0]
    assert emu.control(cmd="fault", vehicle=0, loss_up=1.0)["ok"]
    c.take()
    c.command(1, Cmd.REQUEST_MESSAGE, 148)
    assert not [m for m in c.drain(0.4) if m.get_type() == "COMMAND_ACK"]  # the command never arrived
    emu.control(cmd="fault", vehicle=0, loss_up=0.0, latency_up_s=0.3)
    c.drain(0.05)
    sent_at = c.newest_ms
    ack = c.command_ack(1, Cmd.REQUEST_MESSAGE, 148)
    assert ack is not None and ack.result == Result.ACCEPTED
    assert c.newest_ms - sent_at >= 290  # answered 0.3 s (emulator time) after it was sent
    emu.control(cmd="fault", clear=True)
    sent_at = c.newest_ms
    assert c.command_ack(1, Cmd.REQUEST_MESSAGE, 148) is not None and c.newest_ms - sent_at < 100


@pytest.mark.parametrize("mode", ["stale", "silent"])
def test_frozen_telemetry_of_one_vehicle(emu: Emulator, mode: str) -> None:
    c0, c1 = emu.clients
    r = emu.control(cmd="fault", vehicle=1, freeze=True, freeze_mode=mode)
    assert r["ok"] and r["faults"]["freeze"] == [False, True]
    c1.drain(0.1)
    got1 = c1.drain(0.5)
    got0 = c0.drain(0.1)
    lpn1 = _stamps(got1, "LOCAL_POSITION_NED")
    if mode == "stale":
        assert len(lpn1) > 10 and len(set(lpn1)) == 1  # still streaming, one frozen sample
    else:
        assert lpn1 == []
    assert [m for m in got1 if m.get_type() == "HEARTBEAT"]  # the link itself is alive
    assert len(set(_stamps(got0, "ATTITUDE"))) > 5  # the other vehicle is not affected
    emu.control(cmd="fault", vehicle=1, freeze=False)
    c1.drain(0.05)
    assert len(set(_stamps(c1.drain(0.3), "LOCAL_POSITION_NED"))) > 5


def test_swing_sensor_stop_and_restart(emu: Emulator) -> None:
    c0 = emu.clients[0]
    assert px4.decode_swing(c0.wait("DEBUG_FLOAT_ARRAY")) is not None
    emu.control(cmd="fault", swing_sensor_stopped=True)
    c0.drain(0.05)
    got = c0.drain(0.6)  # 2.4 s of emulator time
    assert not [m for m in got if m.get_srcComponent() == px4.SWING_COMPONENT_ID]  # no data, no heartbeat
    emu.control(cmd="fault", swing_sensor_stopped=False)
    est = px4.decode_swing(c0.wait("DEBUG_FLOAT_ARRAY", timeout=1.0))
    assert est is not None


def test_swing_sensor_noise_bias_and_delay_from_the_config(tmp_path: Path) -> None:
    extra = "[swing_sensor]\nnoise_deg = 0.5\nbias_deg = [1.0, -2.0, 0.0]\ndelay_s = 0.05\nrate_hz = 50.0\n"
    emu = start_emulator(tmp_path, clock=SPEED, extra=extra)
    try:
        emu.connect()
        c0 = emu.clients[0]
        got = c0.drain(0.6)
        ests = [(m, px4.decode_swing(m)) for m in got if m.get_type() == "DEBUG_FLOAT_ARRAY"]
        assert len(ests) > 10
        import math

        th1 = [e.theta[0] for _, e in ests]
        th2 = [e.theta[1] for _, e in ests]
        mean1 = sum(th1) / len(th1)
        std1 = math.sqrt(sum((v - mean1) ** 2 for v in th1) / (len(th1) - 1))
        assert math.degrees(mean1) == pytest.approx(1.0, abs=0.35)  # true angle 0 at rest, plus the bias
        assert math.degrees(sum(th2) / len(th2)) == pytest.approx(-2.0, abs=0.35)
        assert 0.3 < math.degrees(std1) < 0.8
        seqs = [e.seq for _, e in ests]
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # no sample lost or reordered
        # Each sample is stamped when taken and sent 50 ms later: it travels with telemetry 50 ms newer.
        newest = -1
        lags = []
        for m in got:
            if m.get_srcComponent() == 1 and hasattr(m, "time_boot_ms"):
                newest = max(newest, m.time_boot_ms)
            if m.get_type() == "DEBUG_FLOAT_ARRAY":
                lags.append(newest - m.time_usec // 1000)
        assert max(lags[2:]) <= 50 and min(lags[2:]) >= 40
    finally:
        emu.stop()


def test_control_socket_refuses_bad_requests(emu: Emulator) -> None:
    assert emu.control(cmd="fault", vehicle=3, loss_up=0.1)["ok"] is False
    assert emu.control(cmd="fault", loss_down=2.0)["ok"] is False
    assert emu.control(cmd="fault", loss_down="lots")["ok"] is False
    assert emu.control(cmd="fault", frobnicate=1)["ok"] is False
    assert emu.control(cmd="nope")["ok"] is False
    r = emu.control(cmd="stats")
    assert r["ok"] and r["faults"]["links"][0]["loss_down"] == 0.0  # nothing half-applied


def test_uplink_loss_does_not_stall_lockstep(tmp_path: Path) -> None:
    """In lockstep a lost setpoint still counts as the controller's answer (the physics never sees it), so
    30 % uplink loss slows nothing and times out no gate. A gate waits 10 s of wall time here, not 0.5 s: a
    loaded machine can hold this process off the CPU for longer than 0.5 s, while a lost setpoint that did not
    count as an answer would stall the vehicle's clock for the whole 1.5 s this test answers for."""
    emu = start_emulator(tmp_path, clock="lockstep", extra="[faults]\nloss_up = 0.3\nseed = 5\n"
                         "[autopilot.params]\nCOM_DISARM_PRFLT = 30.0\n"
                         "[clock]\nlockstep_timeout_s = 10.0\n")  # fmt: skip
    try:
        emu.connect()
        answered = [-1, -1]

        def answer() -> None:
            for i, c in enumerate(emu.clients):
                c.pump(0.001)
                c.take()
                if c.newest_ms > answered[i]:
                    c.attitude_setpoint(i + 1, [1.0, 0.0, 0.0, 0.0], 0.4)
                    answered[i] = c.newest_ms

        for i, c in enumerate(emu.clients):  # commands may be lost too: repeat until acknowledged
            for cmd, params in ((Cmd.DO_SET_MODE, (1, 6, 0)), (Cmd.COMPONENT_ARM_DISARM, (1.0,))):
                for _ in range(50):
                    c.command(i + 1, cmd, *params)
                    end = time.monotonic() + 0.05
                    ack = None
                    while ack is None and time.monotonic() < end:
                        for k, cc in enumerate(emu.clients):
                            cc.pump(0.001)
                            if cc.newest_ms > answered[k]:
                                cc.attitude_setpoint(k + 1, [1.0, 0.0, 0.0, 0.0], 0.4)
                                answered[k] = cc.newest_ms
                        ack = next((m for m in c.take("COMMAND_ACK") if m.command == cmd), None)
                    # TEMPORARILY_REJECTED: the arming check saw the offboard stream lapse (this client, not
                    # the emulator, starved on a busy machine while lockstep ran free at 4x): ask again.
                    if ack is not None and ack.result == Result.ACCEPTED:
                        break
                    assert ack is None or ack.result == Result.TEMPORARILY_REJECTED, ack
        assert all(v["armed"] and v["mode"] == "OFFBOARD" for v in emu.state()["vehicles"])
        t0 = emu.clients[0].newest_ms
        end = time.monotonic() + 1.5
        while time.monotonic() < end:
            answer()
        st = emu.stats()
        assert st["lockstep"]["timeouts"] == 0
        assert min(st["faults"]["dropped_up"]) > 50
        assert emu.clients[0].newest_ms - t0 > 1500  # faster than real time, gated all along
        assert all(v["mode"] == "OFFBOARD" for v in emu.state()["vehicles"])  # 70 % of setpoints kept it alive
    finally:
        emu.stop()


def _inversions(stamps: list[int]) -> int:
    """Packets that arrived after a newer one (out of order)."""
    newest, n = -1, 0
    for s in stamps:
        if s < newest:
            n += 1
        newest = max(newest, s)
    return n


def test_jitter_keeps_order_reorder_and_duplicates_do_not(tmp_path: Path) -> None:
    # Vehicle 0: up to 30 ms of extra delay per packet; vehicle 1: 20 % held back 25 ms, 20 % sent twice.
    extra = ("[faults]\njitter_down_s = [0.03, 0.0]\nreorder_down = [0.0, 0.2]\nduplicate_down = [0.0, 0.2]\n"
             "reorder_delay_s = 0.025\nseed = 11\n")  # fmt: skip
    emu = start_emulator(tmp_path, clock=SPEED, extra=extra)
    try:
        emu.connect()
        c0, c1 = emu.clients
        lags: list[int] = []
        got0: list = []
        got1: list = []
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            c0.pump(0.005)
            c1.pump(0.0)
            got0 += c0.take()
            got1 += c1.take()
            if c1.newest_ms > 500:
                lags.append(c1.newest_ms - c0.newest_ms)
        s0 = [s for s in _stamps(got0, "ATTITUDE") if s > 500]  # 100 Hz
        s1 = [s for s in _stamps(got1, "ATTITUDE") if s > 500]
        assert len(s0) > 200 and len(s1) > 200
        # Jitter delays but never reorders, and loses nothing: one packet per sample, in order.
        assert _inversions(s0) == 0 and len(set(s0)) == len(s0)
        lag = sorted(lags)[len(lags) // 2]
        assert 5 <= lag <= 30, lag  # vehicle 0 trails the clean vehicle 1 by the jitter (uniform 0..30 ms)
        # Reordered and duplicated on vehicle 1.
        inv = _inversions(s1)
        dup = len(s1) - len(set(s1))
        assert 0.1 < inv / len(set(s1)) < 0.35, inv
        assert 0.1 < dup / len(set(s1)) < 0.3, dup
        f = emu.stats()["faults"]
        assert f["reordered"]["down"][1] > 0 and f["duplicated"]["down"][1] > 0
        assert f["reordered"]["down"][0] == 0 and f["duplicated"]["down"][0] == 0
    finally:
        emu.stop()


def test_uplink_duplicate_and_jitter_at_run_time(emu: Emulator) -> None:
    c = emu.clients[0]
    r = emu.control(cmd="fault", vehicle=0, duplicate_up=1.0, jitter_up_s=0.1, jitter_dist="gauss")
    assert r["faults"]["links"][0]["duplicate_up"] == 1.0 and r["faults"]["jitter_dist"] == "gauss"
    assert r["faults"]["links"][1]["duplicate_up"] == 0.0  # only the vehicle asked for
    c.take()
    c.command(1, Cmd.REQUEST_MESSAGE, 148)
    acks = [m for m in c.drain(0.5) if m.get_type() == "COMMAND_ACK"]
    assert len(acks) == 2  # one command, delivered twice
    assert emu.stats()["faults"]["duplicated"]["up"] == [1, 0]
    assert emu.control(cmd="fault", reorder_up=0.5, reorder_delay_s=0.05)["faults"]["reorder_delay_s"] == 0.05
    for bad in ({"jitter_dist": "pareto"}, {"reorder_delay_s": -1}, {"duplicate_down": 1.5}, {"jitter_up_s": "x"}):
        assert emu.control(cmd="fault", **bad)["ok"] is False, bad
    assert emu.stats()["faults"]["jitter_dist"] == "gauss"  # nothing of the refused requests applied


def test_bad_fault_config_is_one_line(tmp_path: Path) -> None:
    import subprocess
    import sys

    from emulator_fixtures import REPO, SCENARIO, emulator_config

    cfg = tmp_path / "bad.toml"
    cfg.write_text(emulator_config((14999, 15000), extra="[faults]\njitter_dist = 'pareto'\n"))
    p = subprocess.run([sys.executable, "-m", "sim_plant", "--scenario", str(SCENARIO), "--config", str(cfg)],
                       capture_output=True, text=True, cwd=REPO, timeout=30)  # fmt: skip
    assert p.returncode == 2 and "jitter_dist" in p.stderr and "Traceback" not in p.stderr, p.stderr


def test_fault_schedule_is_seeded_and_kept_in_order() -> None:
    from sim_plant.faults import FaultState
    from sim_plant.settings import FaultConfig, LinkFault

    lf = LinkFault(loss_down=0.1, latency_down_s=0.02, jitter_down_s=0.01, duplicate_down=0.1, reorder_down=0.1)
    cfg = FaultConfig(links=(lf, LinkFault()), seed=3)

    def schedule(c: FaultConfig) -> list[tuple[float, ...]]:
        fs = FaultState(c)
        return [fs.deliveries(0, False, k * 0.004, "q") for k in range(2000)]

    a = schedule(cfg)
    assert a == schedule(cfg)  # reproducible
    assert a != schedule(FaultConfig(links=(lf, LinkFault()), seed=4))
    firsts = [d[0] for d in a if d]
    assert 0.07 < sum(1 for d in a if not d) / len(a) < 0.13  # lost
    assert 0.07 < sum(1 for d in a if len(d) == 2) / len(a) < 0.13  # duplicated
    late = sum(1 for x, y in itertools.pairwise(firsts) if y < x)
    assert late > 50  # held-back packets are overtaken ...
    fs = FaultState(FaultConfig(links=(LinkFault(jitter_down_s=0.05), LinkFault())))
    due = [fs.deliveries(0, False, k * 0.004, "q")[0] for k in range(500)]
    assert due == sorted(due) and max(b - a for a, b in itertools.pairwise(due)) > 0.004  # ... jitter not
    assert all(d >= k * 0.004 for k, d in enumerate(due))
