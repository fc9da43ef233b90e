"""Fleet.command over real UDP against a peer whose ACKs never arrive (as on a lossy link): the vehicle's
own HEARTBEAT showing the result counts, nothing else does."""

from __future__ import annotations

import socket
from functools import partial

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from mavlift.backends.emulator_process import open_link_pair
from mavlift.link import px4
from mavlift.link.clock import MonotonicClock
from mavlift.offboard.fleet import CommandError, Fleet
from mavlift.offboard.mission import _shows
from mavlift.offboard.vehicle import Vehicle


def _fleet_with_armed_peer() -> tuple[Fleet, Vehicle, socket.socket]:
    l1, l2 = open_link_pair()
    l2.close()
    v = Vehicle(0, 1, l1)
    fleet = Fleet([v], MonotonicClock())
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    armed = px4.MODE_FLAG_SAFETY_ARMED | px4.MODE_FLAG_CUSTOM_MODE_ENABLED
    hb = mavlink2.MAVLink_heartbeat_message(2, mavlink2.MAV_AUTOPILOT_PX4, armed, 0, 4, 3).pack(mav)

    def heartbeat() -> None:  # the autopilot took the command; every ACK of it is lost
        peer.sendto(hb, ("127.0.0.1", l1.endpoint.port))

    fleet.watchdogs.append(heartbeat)
    return fleet, v, peer


def test_a_lost_ack_counts_when_the_heartbeat_shows_the_result() -> None:
    fleet, v, peer = _fleet_with_armed_peer()
    try:
        fleet.command(v, px4.Cmd.COMPONENT_ARM_DISARM, (1.0,), label="arm", timeout_s=0.2, done=partial(_shows, v))
        assert v.cache.heartbeat is not None and v.cache.heartbeat.value.armed
        with pytest.raises(CommandError, match="no COMMAND_ACK after 2 tries"):  # without the state check
            fleet.command(v, px4.Cmd.COMPONENT_ARM_DISARM, (1.0,), label="arm", timeout_s=0.1, retries=2)
        off = px4.Px4Mode.OFFBOARD  # armed, but not in OFFBOARD: the state does not show this one
        with pytest.raises(CommandError, match="no COMMAND_ACK"):
            fleet.command(v, px4.Cmd.DO_SET_MODE, (1, off.main, off.sub), timeout_s=0.1, retries=2,
                          done=partial(_shows, v, off))  # fmt: skip
    finally:
        peer.close()
        v.link.close()


class _Autopilot:
    """A bare peer on real UDP that answers COMMAND_LONG by a rule: ``answers[k]`` for its k-th command
    (None: no ACK, as when the ACK is lost), and notes when each command arrived."""

    def __init__(self, sysid: int, port: int, answers: list[int | None]) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.dest = ("127.0.0.1", port)
        self.mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)
        self.answers = answers
        self.arrived: list[float] = []
        hb = mavlink2.MAVLink_heartbeat_message(2, mavlink2.MAV_AUTOPILOT_PX4, 0, 0, 3, 3)
        self.sock.sendto(hb.pack(self.mav), self.dest)  # the udpin link learns where to answer

    def serve(self, now: float) -> None:
        while True:
            try:
                data = self.sock.recv(2048)
            except BlockingIOError:
                return
            for m in mavlink2.MAVLink(None).parse_buffer(data) or []:
                if m.get_type() != "COMMAND_LONG":
                    continue
                k = len(self.arrived)
                self.arrived.append(now)
                result = self.answers[min(k, len(self.answers) - 1)]
                if result is not None:
                    ack = mavlink2.MAVLink_command_ack_message(m.command, result, 0, 0, 0, 0)
                    self.sock.sendto(ack.pack(self.mav), self.dest)


def _two_autopilots(a1: list[int | None], a2: list[int | None]) -> tuple[Fleet, list[_Autopilot]]:
    l1, l2 = open_link_pair()
    fleet = Fleet([Vehicle(0, 1, l1), Vehicle(1, 2, l2)], MonotonicClock())
    aps = [_Autopilot(1, l1.endpoint.port, a1), _Autopilot(2, l2.endpoint.port, a2)]
    fleet.watchdogs.append(lambda: [ap.serve(fleet.clock.now()) for ap in aps])
    fleet.pump()
    return fleet, aps


def _close(fleet: Fleet, aps: list[_Autopilot]) -> None:
    for ap in aps:
        ap.sock.close()
    for v in fleet.vehicles:
        v.link.close()


def test_command_all_sends_to_both_before_waiting_for_either() -> None:
    """Vehicle 1's first ACK is lost; vehicle 2's command still goes out at once, not after vehicle 1's retry.
    Where an answer comes, the wait for it is long (2-5 s, ended by the answer): a busy machine can hold this
    process off the CPU for longer than a few tenths of a second, which would read as a lost ACK."""
    ok = px4.Result.ACCEPTED
    fleet, aps = _two_autopilots([None, ok], [ok])
    try:
        fleet.command_all(fleet.vehicles, px4.Cmd.COMPONENT_ARM_DISARM, (1.0,), label="arm", timeout_s=2.0)
        (a1, a1_retry), (a2,) = aps[0].arrived, aps[1].arrived
        # Order, not a wall-time margin: sent one after the other, vehicle 2's command would follow vehicle 1's
        # retry; sent together, it is read before that retry however long a busy machine takes to read it.
        assert a2 < a1_retry, "both vehicles get the first try before either is retried"
        assert a1_retry - a1 >= 2.0, "vehicle 1 is retried after the timeout"
    finally:
        _close(fleet, aps)


def test_command_all_names_the_vehicle_that_refused() -> None:
    fleet, aps = _two_autopilots([px4.Result.ACCEPTED], [px4.Result.DENIED])
    try:
        with pytest.raises(CommandError, match=r"vehicle 2 .*arm: DENIED"):
            fleet.command_all(fleet.vehicles, px4.Cmd.COMPONENT_ARM_DISARM, (1.0,), label="arm", timeout_s=5.0)
        assert len(aps[0].arrived) == 1 and len(aps[1].arrived) == 1  # a refusal is final: no retry
    finally:
        _close(fleet, aps)


def test_a_vehicle_that_accepted_the_arm_is_disarmed_when_the_other_refused() -> None:
    """PX4 shows an arming in its HEARTBEAT only at its next 1 Hz tick. Vehicle 1 ACCEPTS the arm, vehicle 2
    refuses it (TEMPORARILY_REJECTED), and vehicle 1's HEARTBEAT still reads disarmed: the abort must disarm
    vehicle 1 anyway (seen on PX4 SITL: it was left armed, and the next mission found it "already armed")."""
    import io
    from pathlib import Path

    from mavlift.config import load_mission
    from mavlift.offboard.mission import Mission

    ok, no = px4.Result.ACCEPTED, px4.Result.TEMPORARILY_REJECTED
    fleet, aps = _two_autopilots([ok], [no])
    try:
        cfg = load_mission(Path(__file__).resolve().parents[1] / "configs" / "paper_group1.toml")
        mission = Mission(cfg, fleet, None, out=io.StringIO())
        with pytest.raises(CommandError, match="TEMPORARILY_REJECTED"):
            fleet.command_all(fleet.vehicles, px4.Cmd.COMPONENT_ARM_DISARM, (1.0,), label="arm", timeout_s=5.0,
                              retries=1)  # fmt: skip
        assert not fleet.vehicles[0].cache.heartbeat.value.armed  # type: ignore[union-attr]  # PX4's lag
        mission.procedures.disarm_on_ground()
        assert len(aps[0].arrived) == 2, "vehicle 1 (armed, HEARTBEAT not yet showing it) got no disarm"
        assert len(aps[1].arrived) == 1, "vehicle 2 refused the arm: nothing to disarm"
    finally:
        _close(fleet, aps)


# --- typed actions (offboard.actions) ---------------------------------------------------------------------------


def test_perform_answers_each_vehicle_with_a_typed_result_and_the_acks_seen() -> None:
    """One vehicle accepts, the other denies, and a refusal is reported per vehicle, not raised."""
    from mavlift.offboard import actions

    fleet, aps = _two_autopilots([px4.Result.ACCEPTED], [px4.Result.DENIED])
    try:
        out = actions.perform(fleet, fleet.vehicles, actions.ARM, timeout_s=5.0)
        assert [o.result for o in out] == [actions.ActionResult.SUCCESS, actions.ActionResult.DENIED]
        assert [o.acks for o in out] == [("ACCEPTED",), ("DENIED",)]
        assert out[0].ok and not out[1].ok and "vehicle 2" in out[1].describe() and "arm" in out[1].describe()
    finally:
        _close(fleet, aps)


def test_perform_says_no_answer_for_silence_and_the_error_is_typed() -> None:
    from mavlift.offboard import actions

    fleet, aps = _two_autopilots([None], [px4.Result.TEMPORARILY_REJECTED])
    try:
        out = actions.perform(fleet, fleet.vehicles, actions.HOLD, timeout_s=0.1, retries=2)
        assert [o.result for o in out] == [actions.ActionResult.NO_ANSWER, actions.ActionResult.TEMPORARILY_REJECTED]
        assert out[0].acks == () and "no COMMAND_ACK after 2 tries" in out[0].describe()
        assert len(aps[0].arrived) == 2  # retried on silence, as the mission's commands are
        with pytest.raises(CommandError) as info:
            fleet.act([fleet.vehicles[1]], actions.set_mode(px4.Px4Mode.AUTO_LAND), timeout_s=5.0, retries=1)
        assert info.value.result is actions.ActionResult.TEMPORARILY_REJECTED
    finally:
        _close(fleet, aps)


@pytest.mark.parametrize(("mav", "want"), [(0, "SUCCESS"), (1, "TEMPORARILY_REJECTED"), (2, "DENIED"),
                                           (3, "UNSUPPORTED"), (4, "FAILED"), (99, "UNKNOWN")])  # fmt: skip
def test_every_mav_result_has_its_action_result(mav: int, want: str) -> None:
    from mavlift.offboard.actions import ActionResult

    assert ActionResult.of(mav).name == want
