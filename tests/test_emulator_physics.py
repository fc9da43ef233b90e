"""Physics over the wire: a pymavlink client in lockstep flies mavlift's energy law (paper eq. (13)-(14)) on
group 1 through the emulator, from telemetry and the swing sensor, exactly as the offboard bridge will:
state from LOCAL_POSITION_NED + the SWING array, the law, Remark 1, ``frames.plane_angle_to_quaternion``
and the thrust map, sent as SET_ATTITUDE_TARGET stamped with the newest telemetry time. And the emulator's
own modes: takeoff, hold and land with the payload hanging quietly."""

from __future__ import annotations

import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from emulator_fixtures import SCENARIO, Emulator, start_emulator
from pymavlink.dialects.v20 import common as mavlink

from mavlift import frames
from mavlift.config import load_scenario
from mavlift.control.laws import EnergyLaw
from mavlift.control.remarks import remark1
from mavlift.link import px4
from mavlift.link.px4 import Cmd, Px4Mode, Result
from mavlift.model.params import State

pytestmark = [pytest.mark.integration, pytest.mark.slow]

SC = load_scenario(SCENARIO)
# 250 Hz state and swing: the coordination term's pole near -200 1/s needs a fast loop (docs/paper-notes).
LOCKSTEP_TOML = """
[telemetry.api]
ATTITUDE = 250.0
LOCAL_POSITION_NED = 250.0
ODOMETRY = 0.0
[swing_sensor]
rate_hz = 250.0
[autopilot.params]
COM_DISARM_PRFLT = 30.0
"""


class LawClient:
    """Flies both vehicles with the energy law over their API links (the bridge's job, in miniature)."""

    def __init__(self, emu: Emulator) -> None:
        self.emu = emu
        self.c = emu.clients
        start = SC.start.q
        # The emulator's default placement: paper +Y = North, each local origin at the vehicle's start.
        self.maps = [frames.PlaneMapping(origin_y_m=float(start[2 * i]), origin_z_m=float(start[2 * i + 1]))
                     for i in range(2)]  # fmt: skip
        self.law = EnergyLaw(SC.gains.energy)
        self.lpn: list[object | None] = [None, None]
        self.swing: px4.SwingEstimate | None = None
        self.answered = [-1, -1]
        self.last: list[tuple[float, float]] = [(0.0, 0.0), (0.0, 0.0)]  # each vehicle's last (phi [rad], f [N])
        self.active = False
        self.log: list[tuple[int, tuple[float, ...], tuple[float, ...]]] = []
        t_max = [self._param(i, "SIM_T_MAX") for i in range(2)]
        self.thrust_maps = [frames.ThrustMap(t) for t in t_max]
        self.limits = replace(SC.limits, f_max_n=(t_max[0], t_max[1]))
        # Compile the law's kernels now: a first-call JIT inside a lockstep gate would outlast its timeout.
        remark1(self.law.update(SC.start, SC.target), SC.controller_params, self.limits)

    def _param(self, i: int, name: str) -> float:
        c = self.c[i]
        c.take("PARAM_VALUE")
        c.send(mavlink.MAVLink_param_request_read_message(i + 1, 1, name.encode(), -1))
        m = c.wait("PARAM_VALUE", lambda m: px4.param_id_str(m.param_id) == name)
        assert m is not None
        return float(m.param_value)

    def state(self) -> State:
        q, qd = [], []
        for i in range(2):
            m = self.lpn[i]
            y, z, _ = frames.ned_to_paper(np.array([m.x, m.y, m.z]), self.maps[i])  # type: ignore[attr-defined]
            yd, zd, _ = frames.ned_velocity_to_paper(np.array([m.vx, m.vy, m.vz]), self.maps[i])  # type: ignore[attr-defined]
            q += [y, z]
            qd += [yd, zd]
        assert self.swing is not None
        return State(q=[*q, *self.swing.theta], q_dot=[*qd, *self.swing.theta_dot])

    def pump(self) -> None:
        """Read both links; when both vehicles' newest telemetry is of the same instant and not yet answered,
        answer it: the law (or idle, before ``active``) for both, stamped with that instant."""
        for c in self.c:
            c.pump(0.0)
        for i, c in enumerate(self.c):
            for m in c.take(["LOCAL_POSITION_NED", "DEBUG_FLOAT_ARRAY"]):
                if m.get_type() == "LOCAL_POSITION_NED":
                    self.lpn[i] = m
                else:
                    est = px4.decode_swing(m)
                    if est is not None:
                        self.swing = est
        stamps = [c.newest_ms for c in self.c]
        if None in self.lpn or self.swing is None:
            return
        if stamps[0] != stamps[1]:
            # The two ARMs took effect at different instants (a loaded machine delayed one): the vehicle gated
            # first is held at its state until that is answered, so the pair's newest states never meet. Answer
            # the older one with its last command (as the bridge repeats a setpoint), and they meet again.
            k = 0 if stamps[0] < stamps[1] else 1
            if stamps[k] > self.answered[k]:
                phi, f = self.last[k]
                q = frames.plane_angle_to_quaternion(phi, k, self.maps[k])
                self.c[k].attitude_setpoint(k + 1, q, self.thrust_maps[k].to_normalised(f), stamp_ms=stamps[k])
                self.answered[k] = stamps[k]
            return
        if stamps[0] <= self.answered[0]:
            return
        if self.active:
            st = self.state()
            u = self.law.update(st, SC.target)
            ta = remark1(u, SC.controller_params, self.limits)
            cmds = [(ta.phi1_rad, ta.f1_n), (ta.phi2_rad, ta.f2_n)]
            self.log.append((stamps[0], tuple(st.q), tuple(st.q_dot)))
        else:
            cmds = [(0.0, 0.0), (0.0, 0.0)]  # idle: nothing moves until both vehicles fly OFFBOARD
        for i, (phi, f) in enumerate(cmds):
            q = frames.plane_angle_to_quaternion(phi, i, self.maps[i])
            self.c[i].attitude_setpoint(i + 1, q, self.thrust_maps[i].to_normalised(f), stamp_ms=stamps[i])
        self.answered = stamps
        self.last = cmds

    def run_until(self, pred, timeout: float = 120.0) -> None:  # type: ignore[no-untyped-def]
        # A wait for an event, ended by the event: generous, so a loaded machine's stalls are not a verdict.
        deadline = time.monotonic() + timeout
        while not pred():
            assert time.monotonic() < deadline, "timed out"
            self.pump()
            for c in self.c:
                c.pump(0.002)

    def take_off_in_offboard(self) -> int:
        """Both vehicles OFFBOARD (while disarmed, always allowed), armed, idle; then the law starts at one
        gate. Returns that gate's time [ms]."""
        self.run_until(lambda: min(self.answered) > 0)  # both streams live before OFFBOARD
        for i, c in enumerate(self.c):
            c.command(i + 1, Cmd.DO_SET_MODE, 1, Px4Mode.OFFBOARD.main, 0)
            c.command(i + 1, Cmd.COMPONENT_ARM_DISARM, 1.0)
        acks: list[list[object]] = [[], []]

        def armed_in_offboard() -> bool:
            # Both commands answered, every answer ACCEPTED (PX4 answers a mode change twice: ACCEPTED, then its
            # outcome, which is ACCEPTED too while disarmed).
            for i, c in enumerate(self.c):
                acks[i] += c.take("COMMAND_ACK")
            return all({m.command for m in a} == {Cmd.DO_SET_MODE, Cmd.COMPONENT_ARM_DISARM}  # type: ignore[attr-defined]
                       and all(m.result == Result.ACCEPTED for m in a) for a in acks)  # type: ignore[attr-defined]  # fmt: skip

        self.run_until(armed_in_offboard)
        self.active = True
        self.run_until(lambda: bool(self.log))
        return self.log[0][0]


def _fly(tmp_path: Path, seconds: float) -> tuple[list[tuple[int, tuple[float, ...], tuple[float, ...]]], dict]:
    tmp_path.mkdir(parents=True, exist_ok=True)
    # A gate waits 30 s for the client's answer, not 0.5: "no gate timed out" must say the client answered every
    # state, not that the machine was quiet (three test workers on two cores stalled this client past 5 s).
    emu = start_emulator(tmp_path, clock="lockstep", extra=LOCKSTEP_TOML + "[clock]\nlockstep_timeout_s = 30.0\n")
    try:
        emu.connect()
        client = LawClient(emu)
        t0 = client.take_off_in_offboard()
        client.run_until(lambda: client.log[-1][0] - t0 >= seconds * 1e3, timeout=300.0)
        stats = emu.stats()
    finally:
        emu.stop()
    return [(t - t0, q, qd) for t, q, qd in client.log], stats


def test_energy_law_in_lockstep_drives_both_vehicles_to_their_targets(tmp_path: Path) -> None:
    log, stats = _fly(tmp_path, 6.0)
    target = SC.target.as_array()
    q0 = np.array(log[0][1])
    q_end = np.array(log[-1][1])
    assert np.allclose(q0[:4] - target, -2.0, atol=0.02)  # group 1 starts 2 m short on every axis
    err = np.abs(q_end[:4] - target)
    # The offline simulator (continuous law) is within 0.5 m on every axis after 5 s; 6 s allows the
    # attitude lag, the support start and the 250 Hz sampling.
    assert err.max() < 0.6, err
    theta_max = max(np.abs(np.array(q[4:7])).max() for _, q, _ in log)
    assert math.degrees(theta_max) < 4.0  # the payload stays quiet (offline: 2.1 deg peak)
    # Lockstep held: every gate answered in time, every setpoint valid, 250 answers per emulated second.
    assert stats["lockstep"]["timeouts"] == 0 and stats["counters"].get("plant_rejected", 0) == 0
    assert all(not d for d in stats["setpoint_drops"])
    stamps = [t for t, _, _ in log]
    assert np.diff(stamps).max() == 4 and len(stamps) >= 6.0 * 250


def test_lockstep_runs_are_deterministic(tmp_path: Path) -> None:
    a, _ = _fly(tmp_path / "a", 1.0)
    b, _ = _fly(tmp_path / "b", 1.0)
    n = min(len(a), len(b))
    assert n >= 250
    assert a[:n] == b[:n]  # bit for bit: the same telemetry at the same emulated instants


def test_takeoff_hold_and_land_with_the_payload_quiet(tmp_path: Path) -> None:
    emu = start_emulator(tmp_path, clock=10.0)
    try:
        emu.connect()
        c0, c1 = emu.clients
        theta_max = 0.0

        def watch(seconds: float) -> None:
            """Receive on both links for ``seconds`` (wall), tracking the largest swing angle reported."""
            nonlocal theta_max
            end = time.monotonic() + seconds
            while True:
                for c in (c0, c1):
                    c.pump(0.005)
                for m in c0.take("DEBUG_FLOAT_ARRAY"):
                    est = px4.decode_swing(m)
                    assert est is not None
                    theta_max = max(theta_max, *map(abs, est.theta))
                if time.monotonic() >= end:
                    return

        for i, c in enumerate((c0, c1)):
            assert c.command_ack(i + 1, Cmd.COMPONENT_ARM_DISARM, 1.0).result == Result.ACCEPTED
            assert c.command_ack(i + 1, Cmd.NAV_TAKEOFF).result == Result.ACCEPTED  # all NaN: MIS_TAKEOFF_ALT
        deadline = time.monotonic() + 60  # ended by the event; a second at 10x on a quiet machine
        while not all(emu.state()["vehicles"][i]["mode"] == "AUTO.LOITER" for i in range(2)):
            assert time.monotonic() < deadline, emu.state()
            watch(0.05)
        watch(0.3)  # 3 s of Hold
        for c in (c0, c1):
            c.take()
        watch(0.2)
        for c in (c0, c1):
            lpn = [m for m in c.take("LOCAL_POSITION_NED")]
            assert lpn and all(abs(m.z + 2.5) < 0.1 and abs(m.vz) < 0.1 for m in lpn)  # MIS_TAKEOFF_ALT, held
        for i, c in enumerate((c0, c1)):
            assert c.command_ack(i + 1, Cmd.NAV_LAND).result == Result.ACCEPTED
        deadline = time.monotonic() + 60  # ended by the event; a second at 10x on a quiet machine
        while any(v["armed"] for v in emu.state()["vehicles"]):
            assert time.monotonic() < deadline, emu.state()
            watch(0.05)
        st = emu.state()
        assert all(v["on_support"] and v["mode"] == "AUTO.LOITER" for v in st["vehicles"])
        assert math.degrees(theta_max) < 3.0, math.degrees(theta_max)
        assert np.allclose(st["q"][:4], SC.start.q[:4], atol=1e-6)  # back on the supports it took off from
    finally:
        emu.stop()


@pytest.mark.parametrize("pipeline", [True, False])
def test_lockstep_slow_controller_answers_every_state_once(tmp_path: Path, pipeline: bool) -> None:
    """A controller busy for 3 ms of wall time after each answer still answers every 4 ms state, and gets
    them one at a time, in both lockstep forms: pipelined (the physics steps on while it computes and holds
    the next state until the answer is in) and plain (the physics waits for each answer)."""
    # A gate waits 30 s of wall time, not 0.5 s: on a loaded machine this process can be held off the CPU longer
    # than that, and a released gate is the machine's load, not the behaviour checked here.
    pipe = "true" if pipeline else "false"
    extra = LOCKSTEP_TOML + f"[clock]\nlockstep_pipeline = {pipe}\nlockstep_timeout_s = 30.0\n"
    emu = start_emulator(tmp_path, clock="lockstep", extra=extra)
    try:
        emu.connect()
        client = LawClient(emu)
        client.take_off_in_offboard()
        assert emu.stats()["lockstep"]["pipeline"] is pipeline
        batches: list[list[int]] = [[], []]  # how many new states each read brought, per vehicle
        answered: list[list[int]] = [[], []]  # the states answered (time_boot_ms), per vehicle
        start = time.monotonic()
        while time.monotonic() < start + 1.7:
            for i, c in enumerate(emu.clients):
                c.pump(0.001)
                new = [m.time_boot_ms for m in c.take("LOCAL_POSITION_NED")]
                if not new:
                    continue
                # Like the bridge: answer the newest state, then be busy for 3 ms before reading again.
                c.attitude_setpoint(i + 1, frames.plane_angle_to_quaternion(0.0, i, client.maps[i]), 0.5,
                                    stamp_ms=new[-1])  # fmt: skip
                if time.monotonic() > start + 0.2:  # states queued while the run was still free count once
                    batches[i].append(len(new))
                    answered[i].append(new[-1])
            time.sleep(0.003)
        for b, a in zip(batches, answered, strict=True):
            assert len(a) > 50
            assert set(b) == {1}  # one new state per read: the next is held until the answer is in
            assert set(np.diff(a).tolist()) == {4}  # every 4 ms state answered, none skipped
        assert emu.stats()["lockstep"]["timeouts"] == 0
    finally:
        emu.stop()
