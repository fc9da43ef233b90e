"""The emulator seen by a pymavlink client over real UDP: what PX4 SITL sends, how it answers commands,
parameters, missions and rate changes, how it refuses and how it fails safe. The emulator runs as a
subprocess on ports chosen at run time (tests/emulator_fixtures.py); expected values come from
the project's shared docs/px4-facts.md, not from the emulator's code."""

from __future__ import annotations

import math
import struct
from collections.abc import Iterator
from pathlib import Path

import pytest
from emulator_fixtures import GCS_COMPID, GCS_SYSID, Client, Emulator, rate_hz, start_emulator
from pymavlink.dialects.v20 import common as mavlink

from mavlift.link import px4
from mavlift.link.px4 import Cmd, Px4Mode, Result

pytestmark = pytest.mark.integration

SPEED = 4.0
HOVER_Q = [1.0, 0.0, 0.0, 0.0]
REQUIRED_PARAMS = {"COM_OF_LOSS_T", "COM_OBL_RC_ACT", "MPC_THR_HOVER", "MPC_TILTMAX_AIR", "MIS_TAKEOFF_ALT",
                   "MAV_SYS_ID", "SIM_TAU", "SIM_T_MAX", "SIM_HOVER_THR"}  # fmt: skip


@pytest.fixture(scope="module")
def emu(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Emulator]:
    """One emulator for the tests that leave no state behind (each restores what it changed)."""
    e = start_emulator(tmp_path_factory.mktemp("emu"), clock=SPEED)
    e.connect()
    yield e
    e.stop()


@pytest.fixture
def fresh(tmp_path: Path) -> Iterator[Emulator]:
    """An emulator of its own, for tests that arm, fly or change parameters."""
    e = start_emulator(tmp_path, clock=SPEED, extra="[autopilot.params]\nCOM_DISARM_PRFLT = 30.0\n")
    e.connect()
    yield e
    e.stop()


def _heartbeat(c: Client, pred=lambda m: True, timeout: float = 2.0):  # type: ignore[no-untyped-def]
    return c.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1 and pred(m), timeout=timeout)


def test_each_vehicle_is_a_px4_quadrotor_with_its_own_sysid(emu: Emulator) -> None:
    for i, c in enumerate(emu.clients):
        hb = _heartbeat(c)
        assert hb is not None
        assert (hb.get_srcSystem(), hb.type, hb.autopilot, hb.mavlink_version) == (i + 1, 2, 12, 3)
        assert hb.base_mode == 29 and hb.custom_mode == Px4Mode.AUTO_LOITER.custom_mode  # boots in Hold
        assert hb.system_status == mavlink.MAV_STATE_STANDBY
    # The payload-swing sensor: its own component on vehicle 0's link only, not taken for a vehicle.
    sensor = emu.clients[0].wait("HEARTBEAT", lambda m: m.get_srcComponent() == px4.SWING_COMPONENT_ID)
    assert sensor is not None and sensor.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER and sensor.base_mode == 0
    assert emu.clients[1].drain(0.3) and not any(m.get_srcComponent() == px4.SWING_COMPONENT_ID
                                                 for m in emu.clients[1].take())  # fmt: skip


def test_telemetry_at_boot_is_consistent(emu: Emulator) -> None:
    c0, c1 = emu.clients
    got0, got1 = c0.drain(0.6), c1.drain(0.1)
    c0.inbox, c1.inbox = got0, got1  # keep them for take() below
    lpn = c0.take("LOCAL_POSITION_NED")[-1]
    assert (lpn.x, lpn.y, lpn.z) == (0.0, 0.0, 0.0)  # the local origin is where the vehicle booted
    g0 = c0.take("GLOBAL_POSITION_INT")[-1]
    g1 = c1.take("GLOBAL_POSITION_INT")[-1]
    # Group 1 starts UAV 2 two metres further along +Y = North, 8 m up: 488 m (home) + 8 m AMSL.
    assert (g1.lat - g0.lat) * 1e-7 * px4.EARTH_RADIUS_M * math.pi / 180 == pytest.approx(2.0, abs=0.02)
    assert g0.lon == g1.lon and g0.alt == pytest.approx(496_000, abs=2) and g0.relative_alt == 0
    home = c0.take("HOME_POSITION")
    assert home and (home[-1].latitude, home[-1].longitude) == (g0.lat, g0.lon)
    ess = c0.take("EXTENDED_SYS_STATE")[-1]
    assert ess.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
    ss = c0.take("SYS_STATUS")[-1]
    for bit in (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO, mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL,
                mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG, mavlink.MAV_SYS_STATUS_SENSOR_GPS,
                mavlink.MAV_SYS_STATUS_PREARM_CHECK):  # fmt: skip
        assert ss.onboard_control_sensors_present & bit and ss.onboard_control_sensors_health & bit
    imu = c0.take("HIGHRES_IMU")[-1]
    assert (imu.xacc, imu.yacc) == pytest.approx((0.0, 0.0), abs=1e-6) and imu.zacc == pytest.approx(-9.8, abs=1e-4)
    assert c0.take("BATTERY_STATUS") and c0.take("SYSTEM_TIME") and c0.take("ALTITUDE")
    swing = [px4.decode_swing(m) for m in c0.take("DEBUG_FLOAT_ARRAY")]
    assert swing and all(s is not None and s.theta == (0.0, 0.0, 0.0) for s in swing)


def test_default_rates_are_px4s_onboard_rates(emu: Emulator) -> None:
    msgs = emu.clients[0].drain(3.0 / SPEED * 1.0)
    rates = {k: rate_hz([m for m in msgs if m.get_type() == k]) for k in ("ATTITUDE", "LOCAL_POSITION_NED", "ALTITUDE")}
    assert rates["ATTITUDE"] == pytest.approx(100, rel=0.03)
    assert rates["LOCAL_POSITION_NED"] == pytest.approx(30, rel=0.05)
    assert rates["ALTITUDE"] == pytest.approx(10, rel=0.1)


# (command, params, expected result); params beyond those given are NaN, as MAVSDK fills them for PX4.
COMMANDS = [
    (Cmd.REQUEST_MESSAGE, (148,), Result.ACCEPTED),
    (Cmd.REQUEST_MESSAGE, (242,), Result.ACCEPTED),
    (Cmd.REQUEST_MESSAGE, (9999,), Result.DENIED),  # no stream can send it
    (Cmd.REQUEST_MESSAGE, (397,), Result.DENIED),  # COMPONENT_METADATA: QGC moves on at once
    (Cmd.REQUEST_AUTOPILOT_CAPABILITIES, (1,), Result.ACCEPTED),
    (Cmd.SET_MESSAGE_INTERVAL, (245, 1e6), Result.ACCEPTED),  # what MAVSDK's Action plugin sends
    (Cmd.SET_MESSAGE_INTERVAL, (12345, 1e6), Result.FAILED),  # unknown stream
    (Cmd.GET_MESSAGE_INTERVAL, (30,), Result.ACCEPTED),
    (Cmd.GET_HOME_POSITION, (), Result.ACCEPTED),
    (Cmd.DO_SET_MODE, (1, 4, 3), (Result.ACCEPTED, Result.ACCEPTED)),  # PX4 ACKs a mode change twice (measured)
    (Cmd.DO_SET_MODE, (1, 4, 7), Result.TEMPORARILY_REJECTED),  # "Unsupported auto mode"
    (Cmd.DO_SET_MODE, (1, math.nan, 0), Result.DENIED),
    (31010, (1,), Result.UNSUPPORTED),  # MAV_CMD_USER_1: anything else
    (Cmd.REQUEST_PROTOCOL_VERSION, (1,), Result.UNSUPPORTED),  # no PROTOCOL_VERSION in pymavlink 2.4.50
]


@pytest.mark.parametrize(("cmd", "params", "result"), COMMANDS, ids=[f"{c}-{p}" for c, p, _ in COMMANDS])
def test_every_command_gets_its_acks(emu: Emulator, cmd: int, params: tuple[float, ...],
                                    result: Result | tuple[Result, ...]) -> None:  # fmt: skip
    c = emu.clients[1]
    c.take()
    c.command(2, cmd, *params)
    got = c.drain(0.5)  # MAVSDK's ack timeout, wall time
    acks = [m for m in got if m.get_type() == "COMMAND_ACK"]
    results = result if isinstance(result, tuple) else (result,)
    assert len(acks) == len(results), acks
    for a, res in zip(acks, results, strict=True):
        assert (a.command, a.result, a.target_system, a.target_component, a.get_srcSystem(),
                a.get_srcComponent()) == (cmd, res, GCS_SYSID, GCS_COMPID, 2, 1)  # fmt: skip
    if (cmd == Cmd.REQUEST_MESSAGE and params[0] == 148) or cmd == Cmd.REQUEST_AUTOPILOT_CAPABILITIES:
        (av,) = [m for m in got if m.get_type() == "AUTOPILOT_VERSION"]
        assert av.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        assert av.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        assert av.flight_sw_version >> 24 == 1 and av.uid != 0
    if cmd == Cmd.GET_MESSAGE_INTERVAL:
        (mi,) = [m for m in got if m.get_type() == "MESSAGE_INTERVAL"]
        assert (mi.message_id, mi.interval_us) == (30, 10000)


def test_vehicles_have_distinct_uids(emu: Emulator) -> None:
    uids = []
    for i, c in enumerate(emu.clients):
        c.take()
        c.command(i + 1, Cmd.REQUEST_MESSAGE, 148)
        av = c.wait("AUTOPILOT_VERSION")
        assert av is not None
        uids.append(av.uid)
    assert uids[0] != uids[1]  # shared UIDs made MAVSDK merge SITL instances (MAVSDK #353)


def test_commands_for_another_system_are_ignored(emu: Emulator) -> None:
    c = emu.clients[0]
    c.take()
    c.command(2, Cmd.COMPONENT_ARM_DISARM, 1.0)  # vehicle 2's sysid, on vehicle 1's link
    c.command(7, Cmd.COMPONENT_ARM_DISARM, 1.0)
    c.command(1, Cmd.COMPONENT_ARM_DISARM, 1.0, comp=100)  # another component of this system
    got = c.drain(0.5)
    assert not [m for m in got if m.get_type() == "COMMAND_ACK"]
    assert all(not (m.base_mode & 128) for m in got if m.get_type() == "HEARTBEAT")
    c.send(mavlink.MAVLink_param_set_message(2, 1, b"COM_OF_LOSS_T", 5.0, mavlink.MAV_PARAM_TYPE_REAL32))
    assert not [m for m in c.drain(0.3) if m.get_type() == "PARAM_VALUE"]
    # PX4 accepts these two with target_system 0.
    assert c.command_ack(0, Cmd.REQUEST_AUTOPILOT_CAPABILITIES, 1).result == Result.ACCEPTED


def test_mission_lists_are_empty(emu: Emulator) -> None:
    c = emu.clients[0]
    for mtype in (mavlink.MAV_MISSION_TYPE_MISSION, mavlink.MAV_MISSION_TYPE_FENCE, mavlink.MAV_MISSION_TYPE_RALLY):
        c.take()
        c.send(mavlink.MAVLink_mission_request_list_message(1, 1, mtype))
        mc = c.wait("MISSION_COUNT")
        assert mc is not None and (mc.count, mc.mission_type, mc.target_system) == (0, mtype, GCS_SYSID)


def test_timesync_and_ping_are_answered(emu: Emulator) -> None:
    c = emu.clients[0]
    c.take()
    c.send(mavlink.MAVLink_timesync_message(0, 123456789))
    ts = c.wait("TIMESYNC", lambda m: m.ts1 == 123456789)
    assert ts is not None and ts.tc1 > 0
    c.send(mavlink.MAVLink_ping_message(42, 7, 0, 0))
    ping = c.wait("PING", lambda m: m.seq == 7)
    assert ping is not None
    assert (ping.target_system, ping.target_component, ping.time_usec) == (GCS_SYSID, GCS_COMPID, 42)


def test_set_message_interval_changes_the_observed_rate(emu: Emulator) -> None:
    c = emu.clients[1]
    assert c.command_ack(2, Cmd.SET_MESSAGE_INTERVAL, 32, 100_000).result == Result.ACCEPTED  # 10 Hz
    c.drain(0.1)
    lpn = [m for m in c.drain(0.8) if m.get_type() == "LOCAL_POSITION_NED"]
    assert rate_hz(lpn) == pytest.approx(10.0, rel=0.03)
    assert c.command_ack(2, Cmd.SET_MESSAGE_INTERVAL, 32, -1).result == Result.ACCEPTED  # off
    c.drain(0.1)
    assert not [m for m in c.drain(0.5) if m.get_type() == "LOCAL_POSITION_NED"]
    assert c.command_ack(2, Cmd.SET_MESSAGE_INTERVAL, 32, 0).result == Result.ACCEPTED  # back to the default
    c.drain(0.1)
    lpn = [m for m in c.drain(0.8) if m.get_type() == "LOCAL_POSITION_NED"]
    assert rate_hz(lpn) == pytest.approx(30.0, rel=0.05)
    # The other vehicle's link keeps its own rates (PX4 streams are per link).
    other = [m for m in emu.clients[0].drain(0.5) if m.get_type() == "LOCAL_POSITION_NED"]
    assert rate_hz(other) == pytest.approx(30.0, rel=0.05)


def _params(c: Client, sysid: int) -> dict[str, object]:
    c.take()
    c.send(mavlink.MAVLink_param_request_list_message(sysid, 1))
    got: dict[int, object] = {}
    count = None
    for _ in range(200):
        m = c.wait("PARAM_VALUE", timeout=2.0)
        if m is None:
            break
        got[m.param_index] = m
        count = m.param_count
        if len(got) == count:
            break
    assert count is not None and len(got) == count and sorted(got) == list(range(count))
    return {px4.param_id_str(m.param_id): m for m in got.values()}  # type: ignore[attr-defined]


def test_parameter_list_read_and_set_round_trip(fresh: Emulator) -> None:
    c0, c1 = fresh.clients
    p0 = _params(c0, 1)
    assert set(p0) >= REQUIRED_PARAMS
    assert list(p0) == sorted(p0)  # in index order == name order
    sys_id = p0["MAV_SYS_ID"]
    assert sys_id.param_type == mavlink.MAV_PARAM_TYPE_INT32  # type: ignore[attr-defined]
    assert px4.decode_param_value(sys_id.param_value, px4.ParamType.INT32) == 1  # type: ignore[attr-defined]
    assert px4.decode_param_value(_params(c1, 2)["MAV_SYS_ID"].param_value, px4.ParamType.INT32) == 2  # type: ignore[attr-defined]
    assert p0["COM_OF_LOSS_T"].param_value == pytest.approx(1.0)  # type: ignore[attr-defined]

    def set_param(name: str, value: float, ptype: int) -> object:
        c0.take()
        c0.send(mavlink.MAVLink_param_set_message(1, 1, name.encode(), value, ptype))
        return c0.wait("PARAM_VALUE", lambda m: px4.param_id_str(m.param_id) == name)

    echo = set_param("COM_OF_LOSS_T", 2.5, mavlink.MAV_PARAM_TYPE_REAL32)
    assert echo is not None and echo.param_value == 2.5  # type: ignore[attr-defined]
    wire = px4.encode_param_value(5, px4.ParamType.INT32)
    echo = set_param("COM_OBL_RC_ACT", wire, mavlink.MAV_PARAM_TYPE_INT32)
    assert px4.decode_param_value(echo.param_value, px4.ParamType.INT32) == 5  # type: ignore[attr-defined]
    # Read back by name and by index.
    c0.take()
    c0.send(mavlink.MAVLink_param_request_read_message(1, 1, b"COM_OF_LOSS_T", -1))
    assert c0.wait("PARAM_VALUE").param_value == 2.5
    idx = p0["COM_OBL_RC_ACT"].param_index  # type: ignore[attr-defined]
    c0.send(mavlink.MAVLink_param_request_read_message(1, 1, b"", idx))
    back = c0.wait("PARAM_VALUE")
    assert px4.param_id_str(back.param_id) == "COM_OBL_RC_ACT"
    assert px4.decode_param_value(back.param_value, px4.ParamType.INT32) == 5
    # Refused values: the old value comes back, with a STATUSTEXT saying why.
    for bad in (math.nan, math.inf, 1000.0):
        echo = set_param("COM_OF_LOSS_T", bad, mavlink.MAV_PARAM_TYPE_REAL32)
        assert echo is not None and echo.param_value == 2.5  # type: ignore[attr-defined]
    assert c0.wait("STATUSTEXT", lambda m: "COM_OF_LOSS_T" in m.text) is not None
    echo = set_param("SIM_TAU", 0.2, mavlink.MAV_PARAM_TYPE_REAL32)
    assert echo.param_value == pytest.approx(0.05)  # type: ignore[attr-defined]  # the plant's: read-only
    # Parameters are per vehicle.
    assert _params(c1, 2)["COM_OF_LOSS_T"].param_value == pytest.approx(1.0)  # type: ignore[attr-defined]
    # The emulator's own view agrees.
    assert fresh.state()["vehicles"][0]["params"]["COM_OBL_RC_ACT"] == 5


def _stream_until(c: Client, sysid: int, seconds: float, thrust: float = 0.5) -> None:
    """Stream attitude setpoints (stamped with the newest telemetry time) for ``seconds`` of wall time."""
    import time

    end = time.monotonic() + seconds
    while time.monotonic() < end:
        c.pump(0.01)
        c.attitude_setpoint(sysid, HOVER_Q, thrust)


def test_offboard_refused_while_armed_without_setpoints(fresh: Emulator) -> None:
    c = fresh.clients[0]
    assert c.command_ack(1, Cmd.COMPONENT_ARM_DISARM, 1.0).result == Result.ACCEPTED
    assert _heartbeat(c, lambda m: m.base_mode & 128) is not None  # an extra HEARTBEAT shows it at once
    c.take()
    ack = c.command_ack(1, Cmd.DO_SET_MODE, 129, 6, 0)  # as MAVSDK's offboard.start() while armed
    # As PX4 SITL answers it (measured, docs/conformance.md): ACCEPTED, then TEMPORARILY_REJECTED, not entered,
    # with a text.
    assert ack.result == Result.ACCEPTED
    second = c.wait("COMMAND_ACK", lambda m: m.command == Cmd.DO_SET_MODE)
    assert second is not None and second.result == Result.TEMPORARILY_REJECTED
    why = c.wait("STATUSTEXT", lambda m: "Switching to Offboard is currently not available" in m.text)
    assert why is not None and why.severity <= mavlink.MAV_SEVERITY_CRITICAL
    hb = _heartbeat(c)
    assert hb.custom_mode == Px4Mode.AUTO_LOITER.custom_mode
    # With a live stream the same request is accepted, and the next HEARTBEAT says OFFBOARD.
    _stream_until(c, 1, 0.2)
    assert c.command_ack(1, Cmd.DO_SET_MODE, 129, 6, 0).result == Result.ACCEPTED
    assert _heartbeat(c, lambda m: m.custom_mode == Px4Mode.OFFBOARD.custom_mode, timeout=0.3) is not None
    assert c.command_ack(1, Cmd.COMPONENT_ARM_DISARM, 0.0, 21196.0).result == Result.ACCEPTED


@pytest.mark.parametrize(("action", "mode"), [(0, Px4Mode.POSCTL), (5, Px4Mode.AUTO_LOITER)])
def test_offboard_loss_failsafe_after_com_of_loss_t(fresh: Emulator, action: int, mode: Px4Mode) -> None:
    c = fresh.clients[0]
    value = px4.encode_param_value(action, px4.ParamType.INT32)
    c.send(mavlink.MAVLink_param_set_message(1, 1, b"COM_OBL_RC_ACT", value, mavlink.MAV_PARAM_TYPE_INT32))
    _stream_until(c, 1, 0.1)
    assert c.command_ack(1, Cmd.COMPONENT_ARM_DISARM, 1.0).result == Result.ACCEPTED
    assert c.command_ack(1, Cmd.DO_SET_MODE, 129, 6, 0).result == Result.ACCEPTED
    _stream_until(c, 1, 0.3)
    last_sp_ms = c.newest_ms  # the emulator received the last setpoint at about this time
    c.take()
    hb = None
    while hb is None:
        m = c.wait("HEARTBEAT", timeout=3.0)
        assert m is not None
        if m.get_srcComponent() == 1 and m.custom_mode != Px4Mode.OFFBOARD.custom_mode:
            hb = m
    at_ms = c.newest_ms  # telemetry of the failsafe's instant travels in the same datagram
    assert hb.custom_mode == mode.custom_mode and hb.system_status == mavlink.MAV_STATE_CRITICAL and hb.base_mode & 128
    # COM_OF_LOSS_T = 1 s of emulator time after the last setpoint arrived, which is a little after the
    # telemetry instant it answered (the margin covers a loaded machine: 50 ms of wall time at 4x).
    assert 1000 <= at_ms - last_sp_ms <= 1200
    assert c.wait("STATUSTEXT", lambda m: m.text == "Failsafe activated\t") is not None  # PX4's text
    # Setpoints again: the fallback clears and the vehicle is back in OFFBOARD (the user's intention).
    _stream_until(c, 1, 0.1)
    assert _heartbeat(c, lambda m: m.custom_mode == Px4Mode.OFFBOARD.custom_mode
                      and m.system_status == mavlink.MAV_STATE_ACTIVE) is not None  # fmt: skip


def test_command_int_and_set_mode_message_are_handled_like_command_long(fresh: Emulator) -> None:
    c = fresh.clients[1]
    c.take()
    c.send(mavlink.MAVLink_command_int_message(2, 1, mavlink.MAV_FRAME_GLOBAL_INT, Cmd.DO_SET_MODE, 0, 0, 1, 4, 6,
                                               math.nan, 2**31 - 1, 2**31 - 1, math.nan))  # fmt: skip
    ack = c.wait("COMMAND_ACK")
    assert (ack.command, ack.result) == (Cmd.DO_SET_MODE, Result.ACCEPTED)
    assert _heartbeat(c, lambda m: m.custom_mode == Px4Mode.AUTO_LAND.custom_mode) is not None
    c.send(mavlink.MAVLink_set_mode_message(2, 1, Px4Mode.AUTO_LOITER.custom_mode))
    ack = c.wait("COMMAND_ACK")
    assert (ack.command, ack.result) == (Cmd.DO_SET_MODE, Result.ACCEPTED)
    assert _heartbeat(c, lambda m: m.custom_mode == Px4Mode.AUTO_LOITER.custom_mode) is not None


def test_param_int_values_are_exact_on_the_wire(fresh: Emulator) -> None:
    """The emulator packs int32 parameters' bytes directly (no float detour), so even values whose bytes
    are a float NaN (every negative int) arrive exactly."""
    c = fresh.clients[0]
    c.take()
    c.send(mavlink.MAVLink_param_request_read_message(1, 1, b"COM_DISARM_PRFLT", -1))
    m = c.wait("PARAM_VALUE")
    assert m is not None and m.param_value == pytest.approx(30.0)
    c.take()
    c.send(mavlink.MAVLink_param_request_read_message(1, 1, b"MAV_TYPE", -1))
    m = c.wait("PARAM_VALUE")
    assert struct.unpack("<i", struct.pack("<f", m.param_value))[0] == mavlink.MAV_TYPE_QUADROTOR


def test_custom_sysids_from_the_config(tmp_path: Path) -> None:
    e = start_emulator(tmp_path, clock=SPEED, extra="[autopilot.params]\nMAV_SYS_ID = [2, 3]\n")
    try:
        e.connect()
        assert [_heartbeat(c).get_srcSystem() for c in e.clients] == [2, 3]
        assert e.clients[0].command_ack(2, Cmd.REQUEST_MESSAGE, 148).result == Result.ACCEPTED
        assert e.clients[1].command_ack(3, Cmd.REQUEST_MESSAGE, 148).result == Result.ACCEPTED
    finally:
        e.stop()


def test_a_ground_station_on_the_shared_gcs_port_connects_to_both_vehicles(tmp_path: Path) -> None:
    """What QGroundControl does on UDP 14550 (InitialConnectStateMachine): both vehicles on one socket, told
    apart by sysid; AUTOPILOT_VERSION, component metadata (refused at once), the full parameter list and
    empty mission, fence and rally lists, each answered by the right vehicle."""
    gcs = Client(sysid=255, compid=190)
    e = start_emulator(tmp_path, clock=SPEED, gcs_client=gcs)
    try:
        gcs.drain(0.5)
        assert set(gcs.peers) >= {1, 2} and gcs.peers[1] != gcs.peers[2]
        for sysid in (1, 2):
            gcs.take()
            gcs.send(mavlink.MAVLink_command_long_message(sysid, 1, Cmd.REQUEST_MESSAGE, 0, 148, *[math.nan] * 6),
                     to_sysid=sysid)  # fmt: skip
            assert gcs.wait("AUTOPILOT_VERSION", lambda m, s=sysid: m.get_srcSystem() == s) is not None
            assert gcs.wait("COMMAND_ACK", lambda m, s=sysid: m.get_srcSystem() == s).result == Result.ACCEPTED
            gcs.send(mavlink.MAVLink_command_long_message(sysid, 1, Cmd.REQUEST_MESSAGE, 0, 397, *[math.nan] * 6),
                     to_sysid=sysid)  # fmt: skip
            ack = gcs.wait("COMMAND_ACK", lambda m, s=sysid: m.get_srcSystem() == s)
            assert ack.result == Result.DENIED and ack.target_system == 255
            gcs.send(mavlink.MAVLink_param_request_list_message(sysid, 1), to_sysid=sysid)
            values = []
            while (m := gcs.wait("PARAM_VALUE", lambda m, s=sysid: m.get_srcSystem() == s, timeout=1.0)) is not None:
                values.append(m)
                if len(values) == m.param_count:
                    break
            assert values and len({v.param_index for v in values}) == values[0].param_count
            for mtype in (0, 1, 2):
                gcs.send(mavlink.MAVLink_mission_request_list_message(sysid, 1, mtype), to_sysid=sysid)
                mc = gcs.wait("MISSION_COUNT", lambda m, s=sysid: m.get_srcSystem() == s)
                assert mc is not None and mc.count == 0 and mc.mission_type == mtype
        # The GCS link streams the "normal" set as PX4 SITL raises it: ATTITUDE at 50 Hz.
        att = [m for m in gcs.drain(0.5) if m.get_type() == "ATTITUDE" and m.get_srcSystem() == 1]
        assert rate_hz(att) == pytest.approx(50.0, rel=0.05)
    finally:
        e.stop()
