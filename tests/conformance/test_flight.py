"""Conformance, the flight part: arming, OFFBOARD (refused without setpoints, entered with them), the
offboard-loss failsafe and its timing, takeoff, land and auto-disarm, on the emulator and on PX4 SITL with the
same assertions (measured on PX4 first: docs/conformance.md). Both vehicles fly together (the emulator's hang
from one payload); every check ends with both disarmed on the ground."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink

from conformance.conftest import ANSWER_WINDOW_S, Answer, ConfClient, Target, answers_of, flush, split
from mavlift.link import px4

pytestmark = pytest.mark.slow

Record = Callable[..., None]
Pair = tuple[ConfClient, ConfClient]

OFFBOARD = px4.Px4Mode.OFFBOARD.custom_mode
LOITER = px4.Px4Mode.AUTO_LOITER.custom_mode
POSCTL = px4.Px4Mode.POSCTL.custom_mode
LAND = px4.Px4Mode.AUTO_LAND.custom_mode
ARMED = px4.MODE_FLAG_SAFETY_ARMED
ON_GROUND = mavlink.MAV_LANDED_STATE_ON_GROUND
#: SET_POSITION_TARGET_LOCAL_NED type_mask: position and yaw only (velocity, acceleration, yaw rate ignored).
POSITION_ONLY = 0x0DF8
SETPOINT_PERIOD_S = 0.02  # 50 Hz, as an offboard loop streams

# What PX4 answers, measured on PX4 SITL (docs/conformance.md): every COMMAND_ACK and STATUSTEXT within
# ANSWER_WINDOW_S of the command, the ACKs in order and the texts in order (``split``: an ACK and a text of one
# instant come in either order). PX4 ends each text with a tab.
INFO, CRITICAL = mavlink.MAV_SEVERITY_INFO, mavlink.MAV_SEVERITY_CRITICAL
OK = ("ACK", "ACCEPTED")
REFUSED = ("ACK", "TEMPORARILY_REJECTED")


def text(severity: int, words: str) -> Answer:
    return ("TEXT", severity, words + "\t")


ARMED_ANSWERS = [OK, text(INFO, "Armed by external command")]
DISARMED_ANSWERS = [OK, text(INFO, "Disarmed by external command")]
MODE_CHANGED = [OK, OK]  # a mode change is ACKed twice
OFFBOARD_NOT_AVAILABLE = [OK, REFUSED, text(CRITICAL, "Switching to Offboard is currently not available")]
# Arming in Offboard without a stream: the text comes in two STATUSTEXT chunks of one id.
ARMING_DENIED = [REFUSED, ("TEXT", CRITICAL, "Arming denied: Resolve system health failures firs"),
                 ("TEXT", CRITICAL, "t\t")]  # fmt: skip
DISARM_NOT_LANDED = [text(CRITICAL, "Disarming denied: not landed"), REFUSED]
LANDING = [OK, text(INFO, "Landing at current position")]
TAKEOFF = [OK, text(INFO, "Using default takeoff altitude: 2.5 m")]


class Fleet:
    """Both vehicles: their clients, the newest of what they said, and setpoints streamed to them."""

    def __init__(self, cs: Pair) -> None:
        self.cs = cs
        self.sp: dict[int, Callable[[ConfClient], Any] | None] = {c.target: None for c in cs}
        self.hb: dict[int, Any] = {}
        self.pos: dict[int, Any] = {}
        self.landed: dict[int, int] = {}
        self.texts: dict[int, list[tuple[float, str]]] = {c.target: [] for c in cs}
        self.seen: dict[int, list[Any]] = {c.target: [] for c in cs}  # COMMAND_ACKs and STATUSTEXTs, in order
        self.last_sp: dict[int, float] = {}
        self._next_sp = 0.0
        self.mark = 0  # the arrival number at the last command's send

    def step(self) -> None:
        now = time.monotonic()
        if now >= self._next_sp:
            self._next_sp = now + SETPOINT_PERIOD_S
            for c in self.cs:
                make = self.sp[c.target]
                if make is not None:
                    c.send(make(c))
                    self.last_sp[c.target] = time.monotonic()
        for c in self.cs:
            c.pump(0.002)
            for m in c.take(("HEARTBEAT", "LOCAL_POSITION_NED", "EXTENDED_SYS_STATE", "STATUSTEXT", "COMMAND_ACK")):
                if m.get_srcSystem() != c.target or m.get_srcComponent() != 1:
                    continue
                t = m.get_type()
                if t in ("COMMAND_ACK", "STATUSTEXT"):
                    self.seen[c.target].append(m)
                if t == "COMMAND_ACK":
                    continue
                if t == "HEARTBEAT":
                    self.hb[c.target] = m
                elif t == "LOCAL_POSITION_NED":
                    self.pos[c.target] = m
                elif t == "EXTENDED_SYS_STATE":
                    self.landed[c.target] = m.landed_state
                else:
                    self.texts[c.target].append((m._rx, m.text))

    def run(self, seconds: float, until: Callable[[], bool] | None = None) -> bool:
        """Stream and listen for ``seconds`` or until ``until()``; whether ``until`` came true."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.step()
            if until is not None and until():
                return True
        return until is None

    def all_(self, pred: Callable[[ConfClient], bool]) -> Callable[[], bool]:
        return lambda: all(pred(c) for c in self.cs)

    def mode(self, c: ConfClient) -> int | None:
        h = self.hb.get(c.target)
        return None if h is None else h.custom_mode

    def armed(self, c: ConfClient) -> bool:
        h = self.hb.get(c.target)
        return h is not None and bool(h.base_mode & ARMED)

    def command(self, c: ConfClient, command: int, *params: float, timeout: float = 2.0) -> Any:
        """COMMAND_LONG while streaming; its first ACK (``answers_since(c, self.mark)`` gives all of them)."""
        p = [*params] + [0.0] * (7 - len(params))
        self.step()
        self.mark = c.received
        c.send(mavlink.MAVLink_command_long_message(c.target, 1, command, 0, *p))
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.step()
            for m in self.seen[c.target]:
                if m._n >= self.mark and m.get_type() == "COMMAND_ACK" and m.command == command:
                    return m
        return None

    def answers_since(self, c: ConfClient, mark: int, command: int) -> list[Answer]:
        """Every ACK of ``command`` and every STATUSTEXT from ``c``'s vehicle since arrival number ``mark``."""
        return answers_of([m for m in self.seen[c.target] if m._n >= mark], c.target, command)

    def answers(self, c: ConfClient, command: int, *params: float, window: float = ANSWER_WINDOW_S) -> list[Answer]:
        """COMMAND_LONG while streaming; its ACKs and the vehicle's STATUSTEXTs over the next ``window`` s."""
        t0 = time.monotonic()
        self.command(c, command, *params, timeout=window)
        mark = self.mark
        self.run(max(t0 + window - time.monotonic(), 0.0))
        return self.answers_since(c, mark, command)

    def set_mode(self, c: ConfClient, mode: px4.Px4Mode) -> Any:
        return self.command(c, px4.Cmd.DO_SET_MODE, px4.MODE_FLAG_CUSTOM_MODE_ENABLED, mode.main, mode.sub)

    def land_and_disarm(self, timeout: float = 40.0) -> None:
        """Make sure both end on the ground, disarmed (NAV_LAND, then a forced disarm if that fails)."""
        for c in self.cs:
            self.sp[c.target] = None
            if self.armed(c):
                self.command(c, px4.Cmd.NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
        ok = self.run(timeout, self.all_(lambda c: not self.armed(c)))
        if not ok:
            for c in self.cs:
                self.command(c, px4.Cmd.COMPONENT_ARM_DISARM, 0.0, px4.FORCE_ARM_DISARM_MAGIC)
        for c in self.cs:
            self.set_mode(c, px4.Px4Mode.AUTO_LOITER)
        assert ok, "a vehicle did not land and disarm"


@pytest.fixture
def fleet(conn: Pair) -> Fleet:
    f = Fleet(conn)
    for c in conn:
        flush(c)
    # HEARTBEAT is 1 Hz: a few of its periods, as the machine may be loaded.
    assert f.run(6.0, f.all_(lambda c: c.target in f.hb and c.target in f.pos)), "no HEARTBEAT and position yet"
    assert not any(f.armed(c) for c in conn), "a vehicle is armed at the start of a check"
    return f


def attitude_sp(thrust: float) -> Callable[[ConfClient], Any]:
    """Level attitude, yaw 0, this normalised thrust: what mavlift streams (attitude + thrust)."""
    return lambda c: mavlink.MAVLink_set_attitude_target_message(
        0, c.target, 1, px4.ATT_MASK_ATTITUDE_THRUST, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, thrust
    )


def position_sp(x: float, y: float, z: float) -> Callable[[ConfClient], Any]:
    return lambda c: mavlink.MAVLink_set_position_target_local_ned_message(
        0, c.target, 1, mavlink.MAV_FRAME_LOCAL_NED, POSITION_ONLY, x, y, z, 0, 0, 0, 0, 0, 0, 0.0, 0.0
    )


def _answers_until_window(fleet: Fleet, c: ConfClient, command: int, t0: float) -> list[Answer]:
    """The rest of ``command``'s answer window (from ``t0``), then all its answers since ``fleet.mark``."""
    mark = fleet.mark
    fleet.run(max(t0 + ANSWER_WINDOW_S - time.monotonic(), 0.0))
    return fleet.answers_since(c, mark, command)


def test_arm_and_disarm(target: Target, fleet: Fleet, record: Record) -> None:
    c = fleet.cs[0]
    arm = px4.Cmd.COMPONENT_ARM_DISARM
    t0 = time.monotonic()
    ack = fleet.command(c, arm, 1.0)
    t_ack = time.monotonic() - t0
    assert ack is not None and ack.result == px4.Result.ACCEPTED
    assert (ack.target_system, ack.target_component) == (245, 190)
    assert fleet.run(1.5, lambda: fleet.armed(c)), "HEARTBEAT never showed armed"
    t_hb = time.monotonic() - t0
    h = fleet.hb[c.target]
    assert (h.base_mode, h.custom_mode, h.system_status) == (29 | ARMED, LOITER, mavlink.MAV_STATE_ACTIVE)
    armed = _answers_until_window(fleet, c, arm, t0)
    t0 = time.monotonic()
    ack = fleet.command(c, arm, 0.0)
    assert ack is not None and ack.result == px4.Result.ACCEPTED
    assert fleet.run(1.5, lambda: not fleet.armed(c)), "HEARTBEAT never showed disarmed"
    t_disarmed = time.monotonic() - t0
    h = fleet.hb[c.target]
    assert (h.base_mode, h.custom_mode, h.system_status) == (29, LOITER, mavlink.MAV_STATE_STANDBY)
    disarmed = _answers_until_window(fleet, c, arm, t0)
    record(arm_ack_s=t_ack, armed_heartbeat_s=t_hb, disarmed_heartbeat_s=t_disarmed, arm_answers=armed,
           disarm_answers=disarmed)  # fmt: skip
    assert split(armed) == split(ARMED_ANSWERS)
    assert split(disarmed) == split(DISARMED_ANSWERS)


def test_offboard_is_refused_without_a_setpoint_stream(target: Target, fleet: Fleet, record: Record) -> None:
    c = fleet.cs[0]
    arm, set_mode = px4.Cmd.COMPONENT_ARM_DISARM, px4.Cmd.DO_SET_MODE
    off, hold = px4.Px4Mode.OFFBOARD, px4.Px4Mode.AUTO_LOITER
    # Armed, no setpoint ever sent: PX4 ACKs the mode change ACCEPTED, then TEMPORARILY_REJECTED ("Switching to
    # Offboard is currently not available") and stays in Hold.
    ack = fleet.command(c, arm, 1.0)
    assert ack is not None and ack.result == px4.Result.ACCEPTED
    assert fleet.run(1.5, lambda: fleet.armed(c))
    t0 = time.monotonic()
    fleet.command(c, set_mode, px4.MODE_FLAG_CUSTOM_MODE_ENABLED, off.main, off.sub)
    mark = fleet.mark
    seen: set[int] = set()
    t_end = t0 + 2.2
    while time.monotonic() < t_end:
        fleet.step()
        seen.add(fleet.mode(c) or 0)
    armed_answers = fleet.answers_since(c, mark, set_mode)
    fleet.command(c, arm, 0.0)
    assert fleet.run(1.5, lambda: not fleet.armed(c))
    # Disarmed: the switch itself is accepted (UserModeIntention), and arming is what is refused.
    disarmed_answers = fleet.answers(c, set_mode, px4.MODE_FLAG_CUSTOM_MODE_ENABLED, off.main, off.sub)
    assert fleet.run(1.5, lambda: fleet.mode(c) == OFFBOARD)
    base_disarmed = fleet.hb[c.target].base_mode
    status_disarmed = fleet.hb[c.target].system_status
    arm_answers = fleet.answers(c, arm, 1.0)
    hold_answers = fleet.answers(c, set_mode, px4.MODE_FLAG_CUSTOM_MODE_ENABLED, hold.main, hold.sub)
    assert fleet.run(1.5, lambda: fleet.mode(c) == LOITER)
    record(armed_answers=armed_answers, disarmed_switch_answers=disarmed_answers,
           disarmed_switch_heartbeat=[base_disarmed, status_disarmed], arm_in_offboard_answers=arm_answers,
           hold_answers=hold_answers)  # fmt: skip
    assert not fleet.armed(c)
    assert split(armed_answers) == split(OFFBOARD_NOT_AVAILABLE)
    assert seen == {LOITER}, seen
    assert disarmed_answers == MODE_CHANGED
    # No setpoint has ever said which kind of control OFFBOARD runs: PX4 sets no control flag (1, not 17); and
    # a mode that cannot arm shows system_status UNINIT (0), not STANDBY.
    assert (base_disarmed, status_disarmed) == (px4.MODE_FLAG_CUSTOM_MODE_ENABLED, mavlink.MAV_STATE_UNINIT)
    assert split(arm_answers) == split(ARMING_DENIED)
    assert hold_answers == MODE_CHANGED


def test_offboard_entry_with_attitude_setpoints(target: Target, fleet: Fleet, record: Record) -> None:
    for c in fleet.cs:
        fleet.sp[c.target] = attitude_sp(0.2)  # below hover: both stay on the ground
    try:
        fleet.run(0.5)
        for c in fleet.cs:
            ack = fleet.command(c, px4.Cmd.COMPONENT_ARM_DISARM, 1.0)
            assert ack is not None and ack.result == px4.Result.ACCEPTED
        t0 = time.monotonic()
        off = px4.Px4Mode.OFFBOARD
        marks = []
        for c in fleet.cs:
            fleet.command(c, px4.Cmd.DO_SET_MODE, px4.MODE_FLAG_CUSTOM_MODE_ENABLED, off.main, off.sub)
            marks.append(fleet.mark)
        assert fleet.run(2.5, fleet.all_(lambda c: fleet.mode(c) == OFFBOARD)), [fleet.mode(c) for c in fleet.cs]
        t_mode = time.monotonic() - t0
        fleet.run(max(t0 + ANSWER_WINDOW_S - time.monotonic(), 0.0))
        answers = [fleet.answers_since(c, k, px4.Cmd.DO_SET_MODE) for c, k in zip(fleet.cs, marks, strict=True)]
        record(offboard_answers=answers)
        # Thrust 0.2 on the ground is no longer "landed" for PX4's land detector: it says so at once.
        assert [split(a) for a in answers] == [split([*MODE_CHANGED, text(INFO, "Takeoff detected")])] * 2
        # Attitude + thrust setpoints: CUSTOM | STABILIZE | ARMED (px4-facts 1.1).
        assert all(fleet.hb[c.target].base_mode == 1 | 16 | ARMED for c in fleet.cs)
        # It stays in OFFBOARD while the stream goes on.
        fleet.run(1.5)
        assert all(fleet.mode(c) == OFFBOARD and fleet.armed(c) for c in fleet.cs)
        record(offboard_heartbeat_s=t_mode)
        # Not landed at that thrust: a disarm is refused, its text before its ACK.
        c = fleet.cs[0]
        refused = fleet.answers(c, px4.Cmd.COMPONENT_ARM_DISARM, 0.0)
        # At 0.05 the land detector calls it landed again, and after the "takeoff" it disarms by itself
        # COM_DISARM_LAND later (PX4: a disarm commanded about 4 s after the drop met "Disarmed by landing").
        fleet.sp[c.target] = attitude_sp(0.05)
        mark = c.received
        t0 = time.monotonic()
        assert fleet.run(15.0, lambda: not fleet.armed(c)), "not disarmed at thrust 0.05 on the ground"
        t_disarmed = time.monotonic() - t0
        low_thrust = fleet.answers_since(c, mark, px4.Cmd.COMPONENT_ARM_DISARM)
        record(disarm_at_0_2=refused, texts_at_0_05=low_thrust, disarmed_at_0_05_s=t_disarmed)
        assert split(refused) == split(DISARM_NOT_LANDED)
        assert low_thrust == [text(INFO, "Landing detected"), text(INFO, "Disarmed by landing")]
    finally:
        for c in fleet.cs:
            fleet.set_mode(c, px4.Px4Mode.AUTO_LOITER)
            fleet.sp[c.target] = None
        fleet.land_and_disarm()


def _climb_in_offboard(fleet: Fleet, climb_m: float = 2.5, timeout: float = 20.0) -> dict[int, float]:
    """Arm both, OFFBOARD with a position setpoint ``climb_m`` above each, until both are 1.5 m up."""
    z0 = {c.target: fleet.pos[c.target].z for c in fleet.cs}
    for c in fleet.cs:
        p = fleet.pos[c.target]
        fleet.sp[c.target] = position_sp(p.x, p.y, p.z - climb_m)
    fleet.run(0.5)
    for c in fleet.cs:
        ack = fleet.command(c, px4.Cmd.COMPONENT_ARM_DISARM, 1.0)
        assert ack is not None and ack.result == px4.Result.ACCEPTED
        ack = fleet.set_mode(c, px4.Px4Mode.OFFBOARD)
        assert ack is not None and ack.result == px4.Result.ACCEPTED
    up = fleet.run(timeout, fleet.all_(lambda c: fleet.pos[c.target].z < z0[c.target] - 1.5))
    assert up, {c.target: (z0[c.target], fleet.pos[c.target].z, fleet.mode(c)) for c in fleet.cs}
    assert all(fleet.mode(c) == OFFBOARD for c in fleet.cs)
    return z0


def test_offboard_loss_failsafe_and_its_timing(target: Target, fleet: Fleet, record: Record) -> None:
    try:
        _climb_in_offboard(fleet)
        fleet.run(1.0)
        for c in fleet.cs:
            fleet.sp[c.target] = None  # the offboard loop dies
            fleet.texts[c.target].clear()
        t_stop = {c.target: fleet.last_sp[c.target] for c in fleet.cs}
        t_mode: dict[int, float] = {}

        def left_offboard() -> bool:
            for c in fleet.cs:
                if c.target not in t_mode and fleet.mode(c) not in (OFFBOARD, None):
                    t_mode[c.target] = fleet.hb[c.target]._rx - t_stop[c.target]
            return len(t_mode) == 2

        assert fleet.run(5.0, left_offboard), "no failsafe within 5 s"
        fleet.run(0.5)
        text_s = {}
        for c in fleet.cs:
            h = fleet.hb[c.target]
            # COM_OBL_RC_ACT 0 (Position), still armed and flying; system_status as PX4 reports it.
            assert h.custom_mode == POSCTL and h.base_mode == 81 | ARMED, (h.custom_mode, h.base_mode)
            fs = [t for t, words in fleet.texts[c.target] if words == "Failsafe activated\t"]  # PX4's words
            assert fs, fleet.texts[c.target]
            text_s[c.target] = fs[0] - t_stop[c.target]
            # COM_OF_LOSS_T = 1 s: the failsafe is announced between 1 s and 2 s after the last setpoint, and
            # the next 1 Hz HEARTBEAT shows the fallback mode.
            assert 0.9 <= text_s[c.target] <= 2.0, text_s
            assert t_mode[c.target] <= text_s[c.target] + 1.3, (t_mode, text_s)
        status = {c.target: fleet.hb[c.target].system_status for c in fleet.cs}
        record(failsafe_text_s=list(text_s.values()), fallback_heartbeat_s=list(t_mode.values()),
               texts=sorted({text.strip() for c in fleet.cs for _, text in fleet.texts[c.target]}),
               system_status=list(status.values()))  # fmt: skip
    finally:
        fleet.land_and_disarm()


def test_takeoff_land_and_auto_disarm(target: Target, fleet: Fleet, record: Record) -> None:
    try:
        z0 = {c.target: fleet.pos[c.target].z for c in fleet.cs}
        takeoff_marks = []
        for c in fleet.cs:
            ack = fleet.command(c, px4.Cmd.COMPONENT_ARM_DISARM, 1.0)
            assert ack is not None and ack.result == px4.Result.ACCEPTED
            ack = fleet.command(c, px4.Cmd.NAV_TAKEOFF, -1, 0, 0, math.nan, math.nan, math.nan, math.nan)
            takeoff_marks.append(fleet.mark)
            assert ack is not None and ack.result == px4.Result.ACCEPTED
        assert fleet.run(
            20.0, fleet.all_(lambda c: fleet.pos[c.target].z < z0[c.target] - 2.0 and fleet.mode(c) == LOITER)
        ), [fleet.mode(c) for c in fleet.cs]
        takeoff = [fleet.answers_since(c, k, px4.Cmd.NAV_TAKEOFF) for c, k in zip(fleet.cs, takeoff_marks, strict=True)]
        t0 = time.monotonic()
        land_marks = []
        for c in fleet.cs:
            ack = fleet.command(c, px4.Cmd.NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
            land_marks.append(fleet.mark)
            assert ack is not None and ack.result == px4.Result.ACCEPTED
        assert fleet.run(3.0, fleet.all_(lambda c: fleet.mode(c) == LAND))
        t_landed: dict[int, float] = {}
        t_disarmed: dict[int, float] = {}

        def down() -> bool:
            for c in fleet.cs:
                if c.target not in t_landed and fleet.landed.get(c.target) == ON_GROUND:
                    t_landed[c.target] = time.monotonic() - t0
                if c.target not in t_disarmed and not fleet.armed(c):
                    t_disarmed[c.target] = time.monotonic() - t0
            return len(t_disarmed) == 2

        assert fleet.run(40.0, down), (t_landed, t_disarmed)
        fleet.run(0.5)
        after = {c.target: fleet.mode(c) for c in fleet.cs}
        landing = [fleet.answers_since(c, k, px4.Cmd.NAV_LAND) for c, k in zip(fleet.cs, land_marks, strict=True)]
        record(landed_s=list(t_landed.values()), disarmed_s=list(t_disarmed.values()),
               mode_after_disarm=list(after.values()), takeoff_answers=takeoff, land_answers=landing)  # fmt: skip
        for c, took_off, landed in zip(fleet.cs, takeoff, landing, strict=True):
            # The ACK and the default altitude, then the land detector's word once airborne.
            assert split(took_off) == split([*TAKEOFF, text(INFO, "Takeoff detected")]), took_off
            # The ACK and "Landing at current position", then the land detector, then the auto-disarm.
            want = [*LANDING, text(INFO, "Landing detected"), text(INFO, "Disarmed by landing")]
            assert split(landed) == split(want), landed
            # PX4's land profile from 2.5 m (slower near the ground, then its land detector: landed 7.5-11.0 s
            # after NAV_LAND, measured) and COM_DISARM_LAND 2 s after it; the fast emulator landed at 4 s. Lower
            # bounds only: a loaded machine slows both targets, never speeds them up; the upper bound is the
            # 40 s wait.
            assert c.target in t_landed and t_landed[c.target] >= 6.0, t_landed
            assert t_disarmed[c.target] - t_landed[c.target] >= 1.5, (t_landed, t_disarmed)
            assert t_landed[c.target] <= t_disarmed[c.target] + 0.3
    finally:
        fleet.land_and_disarm()
