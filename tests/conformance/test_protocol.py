"""Conformance, the protocol part: what a vehicle says by itself and how it answers requests, on the emulator
and on PX4 SITL with the same assertions (values measured on PX4 first: docs/conformance.md)."""

from __future__ import annotations

import itertools
import select
import time
from collections.abc import Callable
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink

from conformance.conftest import ConfClient, Target, collect, flush, rates, vehicle_times
from mavlift.link import px4, wire

Record = Callable[..., None]

#: The API ("onboard") link's streams that the bridge reads, at PX4's rates (px4-rc.mavlink / mavlink_main.cpp
#: configure_streams, ONBOARD mode; measured on PX4 SITL: docs/conformance.md). PX4 sends more than these
#: (SERVO_OUTPUT_RAW, DISTANCE_SENSOR, ESTIMATOR_STATUS, ... and messages newer than the dialect).
API_STREAMS_HZ = {
    "HEARTBEAT": 1.0, "ATTITUDE": 100.0, "ATTITUDE_QUATERNION": 50.0, "GLOBAL_POSITION_INT": 50.0,
    "HIGHRES_IMU": 50.0, "LOCAL_POSITION_NED": 30.0, "ODOMETRY": 30.0, "TIMESYNC": 10.0, "ALTITUDE": 10.0,
    "ATTITUDE_TARGET": 10.0, "POSITION_TARGET_LOCAL_NED": 10.0, "VFR_HUD": 10.0, "SYS_STATUS": 5.0,
    "EXTENDED_SYS_STATE": 5.0, "SYSTEM_TIME": 1.0, "BATTERY_STATUS": 0.5, "HOME_POSITION": 0.5,
}  # fmt: skip
WINDOW_S = 6.0

AUTO_LOITER = px4.Px4Mode.AUTO_LOITER.custom_mode


def test_heartbeat_fields_and_rate(target: Target, conn: tuple[ConfClient, ConfClient], record: Record) -> None:
    for c in conn:
        # 1 Hz of the vehicle's own clock (vehicle_times): a loaded machine may slow a lockstep PX4 or hold this
        # process off the CPU, but neither changes the gaps the vehicle sent them with.
        timed = [(m, t) for m, t in vehicle_times(collect(c, 5.2)) if m.get_type() == "HEARTBEAT" and t is not None]
        hbs = [m for m, _ in timed]
        assert len(hbs) >= 3, len(hbs)
        gaps = [b - a for (_, a), (_, b) in itertools.pairwise(timed)]
        assert all(0.7 < g < 1.3 for g in gaps), gaps
        h = hbs[-1]
        assert (h.type, h.autopilot, h.mavlink_version) == (2, 12, 3)  # quadrotor, PX4, MAVLink's version 3
        # Booted disarmed, on the ground, in Hold (AUTO.LOITER): base_mode CUSTOM|AUTO|GUIDED|STABILIZE.
        assert (h.base_mode, h.custom_mode, h.system_status) == (29, AUTO_LOITER, 3)
        record(**{f"sysid{c.target}": f"type {h.type} ap {h.autopilot} base {h.base_mode} custom {h.custom_mode} "
                                      f"status {h.system_status}"}, gap_s_max=max(gaps))  # fmt: skip


def test_default_streams_and_rates(target: Target, conn: tuple[ConfClient, ConfClient], record: Record) -> None:
    c = conn[0]
    msgs = collect(c, WINDOW_S)
    r = rates(msgs, WINDOW_S)
    for name, hz in API_STREAMS_HZ.items():
        assert r.get(name, 0.0) == pytest.approx(hz, rel=0.15, abs=1.5 / WINDOW_S), (name, r.get(name))
    extra = sorted(set(r) - set(API_STREAMS_HZ))
    record(streams={k: round(v, 1) for k, v in sorted(r.items())}, beyond_the_checked=extra)


def test_a_command_for_another_system_is_ignored(target: Target, conn: tuple[ConfClient, ConfClient],
                                                record: Record) -> None:  # fmt: skip
    c = conn[0]
    # ARM addressed to a system that is not there (the other vehicle's own socket never sees it).
    ack = c.cmd(px4.Cmd.COMPONENT_ARM_DISARM, 1.0, target=c.target + 100, timeout=1.5)
    assert ack is None  # PX4 ignores it without an ACK (mavlink_receiver evaluate_target_ok)
    hb = c.heartbeat()
    assert hb is not None and not hb.base_mode & px4.MODE_FLAG_SAFETY_ARMED
    record(ack="none", armed=False)


def test_request_message(target: Target, conn: tuple[ConfClient, ConfClient], record: Record) -> None:
    c = conn[0]
    got: dict[str, Any] = {}
    # Not a streamed state message such as ATTITUDE: PX4 answers those ACCEPTED only if a new sample arrived
    # since the stream last sent (MavlinkStream::request_message), else DENIED; both were seen.
    for msg_id, name in ((148, "AUTOPILOT_VERSION"), (242, "HOME_POSITION")):
        flush(c)
        t0 = time.monotonic()
        ack = c.cmd(px4.Cmd.REQUEST_MESSAGE, msg_id)
        assert ack is not None and ack.result == px4.Result.ACCEPTED, (name, ack)
        # Addressed to us (MAVSDK drops ACKs for others).
        assert (ack.target_system, ack.target_component) == (245, 190)
        m = c.wait_for(name, timeout=1.0)
        assert m is not None, name
        got[name] = round(m._rx - t0, 3)
    # An id no stream can send: DENIED, one ACK and nothing said.
    unknown = c.answers(px4.Cmd.REQUEST_MESSAGE, 12345)
    record(reply_s=got, unknown_id_answers=unknown)
    assert unknown == [("ACK", "DENIED")]


def test_set_and_get_message_interval(target: Target, conn: tuple[ConfClient, ConfClient], record: Record) -> None:
    c = conn[1]
    att = mavlink.MAVLINK_MSG_ID_ATTITUDE
    try:
        # Every answer within the window: one ACK, no text (measured on PX4).
        answers = c.answers(px4.Cmd.SET_MESSAGE_INTERVAL, att, 200_000)  # 5 Hz
        assert answers == [("ACK", "ACCEPTED")], answers
        slow = rates(collect(c, 3.0), 3.0).get("ATTITUDE", 0.0)
        assert slow == pytest.approx(5.0, abs=0.7)
        ack = c.cmd(px4.Cmd.GET_MESSAGE_INTERVAL, att)
        mi = c.wait_for("MESSAGE_INTERVAL", timeout=1.0)
        assert ack is not None and ack.result == px4.Result.ACCEPTED
        assert mi is not None and (mi.message_id, mi.interval_us) == (att, 200_000)
        answers = c.answers(px4.Cmd.SET_MESSAGE_INTERVAL, att, -1)  # off
        assert answers == [("ACK", "ACCEPTED")], answers
        assert rates(collect(c, 1.0), 1.0).get("ATTITUDE", 0.0) == 0.0
        # A stream that does not exist: FAILED. HEARTBEAT's rate is fixed at 1 Hz: FAILED too.
        unknown = c.answers(px4.Cmd.SET_MESSAGE_INTERVAL, 12345, 100_000)
        assert unknown == [("ACK", "FAILED")], unknown
        heartbeat = c.answers(px4.Cmd.SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_HEARTBEAT, 50_000)
        assert heartbeat == [("ACK", "FAILED")], heartbeat
    finally:
        ack = c.cmd(px4.Cmd.SET_MESSAGE_INTERVAL, att, 0)  # 0: back to the default rate
    assert ack is not None and ack.result == px4.Result.ACCEPTED
    time.sleep(0.3)
    back = rates(collect(c, 2.0), 2.0).get("ATTITUDE", 0.0)
    assert back == pytest.approx(100.0, rel=0.1)
    record(slowed_hz=round(slow, 2), default_again_hz=round(back, 1))


def _param(c: ConfClient, name: str, timeout: float = 2.0) -> Any:
    return c.wait_for("PARAM_VALUE", lambda p: p.param_id == name, timeout=timeout)


def test_parameters_list_set_and_read_back(target: Target, conn: tuple[ConfClient, ConfClient],
                                          record: Record) -> None:  # fmt: skip
    c = conn[1]
    flush(c)
    t0 = time.monotonic()
    c.send(mavlink.MAVLink_param_request_list_message(c.target, 1))
    seen: dict[int, str] = {}
    count = 0
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline and (count == 0 or len([i for i in seen if i < count]) < count):
        c.pump(0.05)
        for p in c.take("PARAM_VALUE"):
            if p.get_srcSystem() == c.target:
                seen[p.param_index] = p.param_id
                count = p.param_count
    list_s = time.monotonic() - t0
    assert count > 0 and set(range(count)) <= set(seen), (count, len(seen))
    for name in ("COM_OF_LOSS_T", "COM_DISARM_LAND", "MAV_SYS_ID", "COM_OBL_RC_ACT"):
        assert name in seen.values(), name
    # Set, echo, read back (by name and by index), restore.
    flush(c)
    c.send(mavlink.MAVLink_param_request_read_message(c.target, 1, b"COM_OF_LOSS_T", -1))
    p0 = _param(c, "COM_OF_LOSS_T")
    assert p0 is not None and p0.param_value == pytest.approx(1.0) and p0.param_type == mavlink.MAV_PARAM_TYPE_REAL32
    try:
        c.send(mavlink.MAVLink_param_set_message(c.target, 1, b"COM_OF_LOSS_T", 1.5, mavlink.MAV_PARAM_TYPE_REAL32))
        echo = _param(c, "COM_OF_LOSS_T")
        assert echo is not None and echo.param_value == pytest.approx(1.5)
        c.send(mavlink.MAVLink_param_request_read_message(c.target, 1, b"", p0.param_index))
        back = _param(c, "COM_OF_LOSS_T")
        assert back is not None and back.param_value == pytest.approx(1.5) and back.param_index == p0.param_index
        c.send(mavlink.MAVLink_param_request_read_message(c.target, 1, b"MAV_SYS_ID", -1))
        sysid = _param(c, "MAV_SYS_ID")
        assert sysid is not None and sysid.param_type == mavlink.MAV_PARAM_TYPE_INT32
    finally:
        c.send(mavlink.MAVLink_param_set_message(c.target, 1, b"COM_OF_LOSS_T", 1.0, mavlink.MAV_PARAM_TYPE_REAL32))
        restored = _param(c, "COM_OF_LOSS_T")
    assert restored is not None and restored.param_value == pytest.approx(1.0)
    # A parameter that does not exist: no answer.
    c.send(mavlink.MAVLink_param_set_message(c.target, 1, b"NO_SUCH_PARAM", 1.0, mavlink.MAV_PARAM_TYPE_REAL32))
    assert _param(c, "NO_SUCH_PARAM", timeout=1.0) is None
    record(param_count=count, list_s=round(list_s, 2), extra_indices=sorted(i for i in seen if i >= count))


def test_link_counters_call_nothing_bad(target: Target, conn: tuple[ConfClient, ConfClient], record: Record) -> None:
    # The bytes the vehicle sends, through mavlift's own decoder (a vehicle answers its first partner only, so
    # the module's socket is read directly). PX4 sends messages newer than the dialect: unknown, never bad.
    c = conn[0]
    flush(c)
    d = wire.Decoder(fast=wire.fast_decoders(("HEARTBEAT", "ATTITUDE", "LOCAL_POSITION_NED")))
    t_end = time.monotonic() + 4.0
    while time.monotonic() < t_end:
        r, _, _ = select.select([c.sock], [], [], 0.05)
        while r:
            try:
                data, _ = c.sock.recvfrom(65535)
            except BlockingIOError:
                break
            d.datagram(data)
    s = d.stats
    assert s.frames_ok > 500
    assert s.corrupt_frames == 0 and s.garbage_bytes == 0, s
    record(frames_ok=s.frames_ok, unknown=s.unknown_msgid, bad=s.corrupt_frames + s.garbage_bytes)


def test_highres_imu_reads_gravity_at_rest_at_the_rate_asked(target: Target, conn: tuple[ConfClient, ConfClient],
                                                             record: Record) -> None:  # fmt: skip
    """The swing observer's input (docs/observer.md): HIGHRES_IMU's specific force in FRD [m/s^2] and rates at a
    rate the bridge asks for. At rest on the ground it reads -g along body z and nothing else."""
    c = conn[0]
    imu = mavlink.MAVLINK_MSG_ID_HIGHRES_IMU
    try:
        assert c.answers(px4.Cmd.SET_MESSAGE_INTERVAL, imu, 40_000) == [("ACK", "ACCEPTED")]  # 25 Hz
        msgs = [m for m in collect(c, 3.0) if m.get_type() == "HIGHRES_IMU"]
        rate = rates(msgs, 3.0).get("HIGHRES_IMU", 0.0)
        assert rate == pytest.approx(25.0, rel=0.15), rate
        acc = [(m.xacc, m.yacc, m.zacc) for m in msgs]
        gyro = [(m.xgyro, m.ygyro, m.zgyro) for m in msgs]
        mean = [sum(a[k] for a in acc) / len(acc) for k in range(3)]
        assert abs(mean[0]) < 0.5 and abs(mean[1]) < 0.5 and mean[2] == pytest.approx(-9.81, abs=0.5), mean
        assert max(abs(w) for g in gyro for w in g) < 0.1
        record(rate_hz=round(rate, 1), mean_specific_force_frd=[round(x, 2) for x in mean])
    finally:
        ack = c.cmd(px4.Cmd.SET_MESSAGE_INTERVAL, imu, 0)  # back to the default rate
    assert ack is not None and ack.result == px4.Result.ACCEPTED
