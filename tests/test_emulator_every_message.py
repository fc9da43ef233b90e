"""Every message type the emulator acts on, in MAVLink 1 and MAVLink 2 framing, encoded by pymavlink itself:
the emulator answers or acts as it should and stays alive at its rate; a message its handler cannot take is
dropped, counted and logged once, and the emulator goes on (issue 10 item 5).

MAVLink 1 comes two ways, as clients send it: pymavlink's MAVLink 1 dialect (``dialects.v10``, mavutil's
default, no extension fields at all) and the MAVLink 2 dialect packed with ``force_mavlink1``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from types import ModuleType
from typing import Any

import pytest
from emulator_fixtures import Client, Emulator, rate_hz, start_emulator
from pymavlink.dialects.v10 import common as mavlink1
from pymavlink.dialects.v20 import common as mavlink2

from mavlift.link.px4 import Cmd, Px4Mode, Result, encode_custom_mode, param_id_str
from sim_plant.server import HANDLERS

pytestmark = pytest.mark.integration

SPEED = 4.0
FRAMINGS = ("mavlink1", "mavlink1-v20", "mavlink2")


@pytest.fixture(scope="module")
def emu(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Emulator]:
    extra = "[autopilot.params]\nCOM_DISARM_PRFLT = 30.0\n"
    e = start_emulator(tmp_path_factory.mktemp("every"), clock=SPEED, extra=extra)
    e.connect()
    yield e
    code, _ = e.stop()
    assert code == 0, e.stderr()


def _dialect(framing: str) -> ModuleType:
    return mavlink1 if framing == "mavlink1" else mavlink2


def _send(c: Client, framing: str, msg: Any) -> None:
    """Encode with pymavlink's own encoder in the given framing and send to the emulator."""
    d = _dialect(framing)
    mav = d.MAVLink(None, srcSystem=245, srcComponent=190)
    data = msg.pack(mav, force_mavlink1=True) if framing == "mavlink1-v20" else msg.pack(mav)
    assert data[0] == (0xFE if framing.startswith("mavlink1") else 0xFD)
    c.send_raw(bytes(data))


# Each case: (message type, builder(dialect, k) -> message, check(emulator, client, k, stats before) -> None).
Check = Callable[[Emulator, Client, int, dict[str, Any]], None]


def _ack(c: Client, cmd: int) -> Any:
    ack = c.wait("COMMAND_ACK", lambda m: m.command == cmd)
    assert ack is not None, f"no COMMAND_ACK for command {cmd}"
    assert (ack.target_system, ack.target_component) == (245, 190)
    return ack


def _check_heartbeat(e: Emulator, c: Client, k: int, before: dict[str, Any]) -> None:
    # A client's heartbeat is taken (no answer, no GCS-loss logic): it is decoded and not counted as ignored.
    def frames_ok(stats: dict[str, Any]) -> int:
        return next(lk["rx"]["frames_ok"] for lk in stats["links"] if lk["vehicle"] == 0 and lk["kind"] == "api")

    deadline = time.monotonic() + 30.0
    while frames_ok(after := e.stats()) == frames_ok(before):
        assert time.monotonic() < deadline, "the heartbeat never arrived"
        time.sleep(0.02)
    assert after["counters"].get("ignored_messages", 0) == before["counters"].get("ignored_messages", 0)


def _check_command_long(e: Emulator, c: Client, k: int, before: dict[str, Any]) -> None:
    assert _ack(c, Cmd.REQUEST_MESSAGE).result == Result.ACCEPTED
    av = c.wait("AUTOPILOT_VERSION")
    assert av is not None and av.capabilities & mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2


def _check_command_int(e: Emulator, c: Client, k: int, before: dict[str, Any]) -> None:
    assert _ack(c, Cmd.GET_HOME_POSITION).result == Result.ACCEPTED
    home = c.wait("HOME_POSITION")
    assert home is not None and home.latitude != 0


def _setpoint_counted(e: Emulator, c: Client, k: int, before: dict[str, Any]) -> None:
    deadline = time.monotonic() + 30.0
    while True:
        after = e.stats()
        if after["counters"].get("setpoints", 0) > before["counters"].get("setpoints", 0):
            break
        assert time.monotonic() < deadline, "the setpoint was not taken"
        time.sleep(0.02)
    assert after["setpoint_drops"] == before["setpoint_drops"]


def _param_values(c: Client, name: str | None = None, n: int = 1) -> list[Any]:
    got: list[Any] = []
    deadline = time.monotonic() + 30.0
    while len(got) < n and time.monotonic() < deadline:
        m = c.wait("PARAM_VALUE", lambda m: name is None or param_id_str(m.param_id) == name, timeout=0.2)
        if m is not None:
            got.append(m)
    return got


def _check_param_list(e: Emulator, c: Client, k: int, before: dict[str, Any]) -> None:
    first = _param_values(c)
    assert first, "no PARAM_VALUE"
    rest = _param_values(c, n=first[0].param_count - 1)
    assert sorted(m.param_index for m in first + rest) == list(range(first[0].param_count))


def _check_param_read(e: Emulator, c: Client, k: int, before: dict[str, Any]) -> None:
    (pv,) = _param_values(c, "COM_OF_LOSS_T")
    assert pv.param_value == pytest.approx(1.0)


def _check_param_set(e: Emulator, c: Client, k: int, before: dict[str, Any]) -> None:
    (pv,) = _param_values(c, "COM_DISARM_PRFLT")
    assert pv.param_value == pytest.approx(20.0 + k)
    assert e.state()["vehicles"][0]["params"]["COM_DISARM_PRFLT"] == pytest.approx(20.0 + k)


def _mission_ack(result: int) -> Check:
    def check(e: Emulator, c: Client, k: int, before: dict[str, Any]) -> None:
        ack = c.wait("MISSION_ACK")
        assert ack is not None and ack.type == result
        assert (ack.target_system, ack.target_component) == (245, 190)

    return check


def _check_mission_request_list(e: Emulator, c: Client, k: int, before: dict[str, Any]) -> None:
    count = c.wait("MISSION_COUNT")
    assert count is not None and count.count == 0 and count.target_system == 245


def _check_timesync(e: Emulator, c: Client, k: int, before: dict[str, Any]) -> None:
    ts = c.wait("TIMESYNC", lambda m: m.ts1 == 777000 + k)
    assert ts is not None and ts.tc1 > 0


def _check_ping(e: Emulator, c: Client, k: int, before: dict[str, Any]) -> None:
    ping = c.wait("PING", lambda m: m.seq == 40 + k)
    assert ping is not None and ping.time_usec == 123456 + k and ping.target_system == 245


def _check_set_mode(e: Emulator, c: Client, k: int, before: dict[str, Any]) -> None:
    assert _ack(c, Cmd.DO_SET_MODE).result == Result.ACCEPTED
    assert e.state()["vehicles"][0]["user_mode"] == Px4Mode.POSCTL.label
    loiter = Px4Mode.AUTO_LOITER
    assert c.command_ack(1, Cmd.DO_SET_MODE, 1, loiter.main, loiter.sub).result == Result.ACCEPTED


def _check_setup_signing(e: Emulator, c: Client, k: int, before: dict[str, Any]) -> None:
    text = c.wait("STATUSTEXT", lambda m: "Signing already disabled" in m.text)
    assert text is not None


POSCTL = encode_custom_mode(Px4Mode.POSCTL.main, Px4Mode.POSCTL.sub)
CASES: dict[str, tuple[Callable[[ModuleType, int], Any], Check]] = {
    "HEARTBEAT": (lambda d, k: d.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3), _check_heartbeat),
    "COMMAND_LONG": (lambda d, k: d.MAVLink_command_long_message(1, 1, Cmd.REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0,
                                                                 0), _check_command_long),
    "COMMAND_INT": (lambda d, k: d.MAVLink_command_int_message(1, 1, 0, Cmd.GET_HOME_POSITION, 0, 0, 0, 0, 0, 0, 0,
                                                               0, 0), _check_command_int),
    "SET_ATTITUDE_TARGET": (lambda d, k: d.MAVLink_set_attitude_target_message(0, 1, 1, 7, [1.0, 0.0, 0.0, 0.0],
                                                                               0.0, 0.0, 0.0, 0.5), _setpoint_counted),
    "SET_POSITION_TARGET_LOCAL_NED": (lambda d, k: d.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, mavlink2.MAV_FRAME_LOCAL_NED, 0xDF8, 0.0, 0.0, -2.0, 0, 0, 0, 0, 0, 0, 0, 0), _setpoint_counted),
    "PARAM_REQUEST_LIST": (lambda d, k: d.MAVLink_param_request_list_message(1, 1), _check_param_list),
    "PARAM_REQUEST_READ": (lambda d, k: d.MAVLink_param_request_read_message(1, 1, b"COM_OF_LOSS_T", -1),
                           _check_param_read),
    "PARAM_SET": (lambda d, k: d.MAVLink_param_set_message(1, 1, b"COM_DISARM_PRFLT", 20.0 + k, 9), _check_param_set),
    "MISSION_REQUEST_LIST": (lambda d, k: d.MAVLink_mission_request_list_message(1, 1), _check_mission_request_list),
    "MISSION_COUNT": (lambda d, k: d.MAVLink_mission_count_message(1, 1, 0), _mission_ack(0)),
    "MISSION_CLEAR_ALL": (lambda d, k: d.MAVLink_mission_clear_all_message(1, 1), _mission_ack(0)),
    "MISSION_REQUEST_INT": (lambda d, k: d.MAVLink_mission_request_int_message(1, 1, 0),
                            _mission_ack(mavlink2.MAV_MISSION_INVALID_SEQUENCE)),
    "MISSION_REQUEST": (lambda d, k: d.MAVLink_mission_request_message(1, 1, 0),
                        _mission_ack(mavlink2.MAV_MISSION_INVALID_SEQUENCE)),
    "TIMESYNC": (lambda d, k: d.MAVLink_timesync_message(0, 777000 + k), _check_timesync),
    "PING": (lambda d, k: d.MAVLink_ping_message(123456 + k, 40 + k, 0, 0), _check_ping),
    "SET_MODE": (lambda d, k: d.MAVLink_set_mode_message(1, mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, POSCTL),
                 _check_set_mode),
    # Message id 256: MAVLink 2 only (no MAVLink 1 frame can carry it; signing is MAVLink 2's).
    "SETUP_SIGNING": (lambda d, k: d.MAVLink_setup_signing_message(1, 1, [0] * 32, 0), _check_setup_signing),
}  # fmt: skip


def test_the_cases_cover_every_message_the_emulator_handles() -> None:
    assert set(CASES) == set(HANDLERS)


#: Every (message, framing) a client can send: SETUP_SIGNING (id 256) has no MAVLink 1 frame, so it is sent in
#: MAVLink 2 only.
FRAMED_CASES = [(name, framing) for name in sorted(CASES) for framing in FRAMINGS
                if name != "SETUP_SIGNING" or framing == "mavlink2"]  # fmt: skip


@pytest.mark.parametrize(("name", "framing"), FRAMED_CASES)
def test_each_message_is_answered_in_each_framing(emu: Emulator, name: str, framing: str) -> None:
    build, check = CASES[name]
    d = _dialect(framing)
    assert hasattr(d, f"MAVLink_{name.lower()}_message")
    c = emu.clients[0]
    c.pump(0.0)
    c.take()
    before = emu.stats()
    k = FRAMINGS.index(framing)
    _send(c, framing, build(d, k))
    check(emu, c, k, before)
    after = emu.stats()
    assert after["handler_errors"] == before["handler_errors"]
    assert emu.proc.poll() is None, emu.stderr()


def _alive_at_rate(emu: Emulator) -> None:
    c = emu.clients[0]
    c.take()
    t_wall, t_emu = time.monotonic(), c.newest_ms
    got = c.drain(1.0)
    assert emu.proc.poll() is None, emu.stderr()
    assert rate_hz([m for m in got if m.get_type() == "ATTITUDE"]) == pytest.approx(100.0, rel=0.03)
    speed = (c.newest_ms - t_emu) / 1e3 / (time.monotonic() - t_wall)
    assert speed > 0.7 * SPEED


def test_still_alive_at_its_rate_after_every_message(emu: Emulator) -> None:
    _alive_at_rate(emu)


def test_a_message_its_handler_cannot_take_is_dropped_counted_and_logged_once(emu: Emulator) -> None:
    # SETUP_SIGNING's initial_timestamp is a uint64 on the wire, but a signature carries 48 bits: with this one
    # every frame the vehicle sent afterwards would fail to pack. The handler refuses it by raising; the
    # emulator must drop that message, count it, log it once, keep the vehicle's signing as it was, go on.
    c = emu.clients[0]
    before = emu.stats()
    mav = mavlink2.MAVLink(None, srcSystem=245, srcComponent=190)
    bad = mavlink2.MAVLink_setup_signing_message(1, 1, list(range(1, 33)), 2**64 - 1).pack(mav)
    for _ in range(5):
        c.send_raw(bytes(bad))
    deadline = time.monotonic() + 30.0
    while emu.stats()["handler_errors"].get("SETUP_SIGNING", 0) < 5:
        assert time.monotonic() < deadline, emu.stats()["handler_errors"]
        time.sleep(0.02)
    after = emu.stats()
    assert after["handler_errors"]["SETUP_SIGNING"] - before["handler_errors"].get("SETUP_SIGNING", 0) == 5
    assert after["counters"]["handler_errors"] - before["counters"].get("handler_errors", 0) == 5
    assert after["signing"] == before["signing"]  # the message was dropped: signing still off
    lines = [ln for ln in emu.stderr().splitlines() if "SETUP_SIGNING" in ln and "handler failed" in ln]
    assert len(lines) == 1 and "ValueError" in lines[0], emu.stderr()
    assert "Traceback" not in emu.stderr()
    _alive_at_rate(emu)
    # Unsigned messages are still taken (the vehicle did not start signing).
    assert c.command_ack(1, Cmd.REQUEST_MESSAGE, 148).result == Result.ACCEPTED
    assert math.isfinite(after["t_s"])
