"""Conformance with pymavlink's ``mavutil`` as the client, as a user's script would use it: vehicle 1 driven in
MAVLink 1 framing (mavutil's default before it hears a MAVLink 2 frame; kept there), vehicle 2 in MAVLink 2.
Each connects (udpout: it talks first), waits for the HEARTBEAT, arms, streams SET_ATTITUDE_TARGET in its own
framing, enters OFFBOARD with ``set_mode("OFFBOARD")``, leaves it and disarms; the vehicle must answer each
step and stay up (the emulator once died of a MAVLink 1 SET_ATTITUDE_TARGET, issue 10.5). Both PX4 and the
emulator answer a MAVLink 1 client in MAVLink 2 (measured), which pymavlink's parser reads in either mode."""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from pymavlink import mavutil

from conformance.conftest import Target
from mavlift.link import px4

pytestmark = pytest.mark.slow

Record = Callable[..., None]

OFFBOARD = px4.Px4Mode.OFFBOARD.custom_mode
#: Normalised thrust that keeps a vehicle on the ground and lets PX4's land detector call it landed (at 0.2 it
#: did not, and PX4 refused to disarm: "not landed"; measured, docs/conformance.md).
GROUND_THRUST = 0.05


@pytest.fixture(scope="module")
def mavutil_conns(target: Target) -> Iterator[list[Any]]:
    """One mavutil connection per vehicle: [MAVLink 1, MAVLink 2]."""
    saved = os.environ.get("MAVLINK20")
    conns: list[Any] = []
    try:
        for i, v2 in enumerate((False, True)):
            # mavutil picks its wire version from MAVLINK20 at connection time (and sets it process-wide on
            # the first MAVLink 2 byte it reads): set it per connection, restore it afterwards.
            if v2:
                os.environ["MAVLINK20"] = "1"
            else:
                os.environ.pop("MAVLINK20", None)
            host, port = target.api_addrs[i]
            c = mavutil.mavlink_connection(f"udpout:{host}:{port}", source_system=245, source_component=190,
                                           dialect="common")  # fmt: skip
            if not v2:
                c.first_byte = False  # stay in MAVLink 1 whatever the vehicle sends
            conns.append(c)
        yield conns
    finally:
        for c in conns:
            try:
                kill = px4.FORCE_ARM_DISARM_MAGIC
                c.mav.command_long_send(c.target_system, 1, px4.Cmd.COMPONENT_ARM_DISARM, 0, 0, kill, 0, 0, 0, 0, 0)
            finally:
                c.close()
        if saved is None:
            os.environ.pop("MAVLINK20", None)
        else:
            os.environ["MAVLINK20"] = saved
        mavutil.set_dialect("ardupilotmega")


def _pump_until(c: Any, pred: Callable[[], bool], timeout: float, every: Callable[[], None] | None = None) -> bool:
    end = time.monotonic() + timeout
    next_hb = 0.0
    while time.monotonic() < end:
        now = time.monotonic()
        if now >= next_hb:
            c.mav.heartbeat_send(6, 8, 0, 0, 4)  # a GCS heartbeat, as mavproxy sends
            next_hb = now + 1.0
        if every is not None:
            every()
        m = c.recv_match(blocking=True, timeout=0.02)
        if m is not None and m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1:
            c.autopilot_heartbeat = m  # mavutil's messages["HEARTBEAT"] is any component's (the swing sensor's too)
        if pred():
            return True
    return False


@pytest.mark.parametrize("which", [1, 2], ids=["mavlink1", "mavlink2"])
def test_mavutil_client_arms_enters_offboard_and_disarms(target: Target, mavutil_conns: list[Any], which: int,
                                                         record: Record) -> None:  # fmt: skip
    c = mavutil_conns[which - 1]
    sysid = target.sysids[which - 1]

    def heard() -> bool:
        hb = getattr(c, "autopilot_heartbeat", None)
        return hb is not None and hb.get_srcSystem() == sysid

    assert _pump_until(c, heard, 10.0), "no HEARTBEAT"
    c.target_system, c.target_component = sysid, 1
    assert c.autopilot_heartbeat.autopilot == 12
    sent_v2 = c.mavlink20()
    assert sent_v2 == (which == 2)
    t_sp = {"next": 0.0}

    def stream() -> None:
        now = time.monotonic()
        if now >= t_sp["next"]:
            t_sp["next"] = now + 0.02
            c.mav.set_attitude_target_send(0, sysid, 1, px4.ATT_MASK_ATTITUDE_THRUST, [1.0, 0.0, 0.0, 0.0],
                                           0.0, 0.0, 0.0, GROUND_THRUST)  # fmt: skip

    def ack_of(cmd: int) -> Callable[[], bool]:
        def got() -> bool:
            a = c.messages.get("COMMAND_ACK")
            return a is not None and a.command == cmd and a.get_srcSystem() == sysid

        return got

    c.messages.pop("COMMAND_ACK", None)
    c.arducopter_arm()
    assert _pump_until(c, ack_of(px4.Cmd.COMPONENT_ARM_DISARM), 3.0, stream), "no ACK to arming"
    assert c.messages["COMMAND_ACK"].result == px4.Result.ACCEPTED
    assert _pump_until(c, c.motors_armed, 2.0, stream), "HEARTBEAT never showed armed"
    _pump_until(c, lambda: False, 0.5, stream)  # the setpoint stream is live
    c.messages.pop("COMMAND_ACK", None)
    t0 = time.monotonic()
    c.set_mode("OFFBOARD")  # DO_SET_MODE 29, 6, 0 (mavutil's px4_map)
    assert _pump_until(c, ack_of(px4.Cmd.DO_SET_MODE), 3.0, stream), "no ACK to DO_SET_MODE"
    assert c.messages["COMMAND_ACK"].result == px4.Result.ACCEPTED
    assert _pump_until(c, lambda: c.autopilot_heartbeat.custom_mode == OFFBOARD, 3.0, stream), c.flightmode
    t_mode = time.monotonic() - t0
    assert c.flightmode == "OFFBOARD"
    _pump_until(c, lambda: False, 1.0, stream)
    assert c.autopilot_heartbeat.custom_mode == OFFBOARD and c.motors_armed()  # the setpoints keep it there
    # Disarm on the ground, still streaming (below hover thrust the land detector says landed), then Hold.
    c.messages.pop("COMMAND_ACK", None)
    c.arducopter_disarm()
    assert _pump_until(c, ack_of(px4.Cmd.COMPONENT_ARM_DISARM), 3.0, stream), "no ACK to disarming"
    assert c.messages["COMMAND_ACK"].result == px4.Result.ACCEPTED
    assert _pump_until(c, lambda: not c.motors_armed(), 3.0, stream), "HEARTBEAT never showed disarmed"
    c.set_mode("LOITER")
    assert _pump_until(c, lambda: c.autopilot_heartbeat.custom_mode != OFFBOARD, 3.0)
    # The framing the vehicle answered in: the magic byte of its newest HEARTBEAT (pymavlink's parser reads
    # both framings whatever it sends).
    magic = c.autopilot_heartbeat.get_msgbuf()[0]
    record(sent=f"MAVLink {2 if sent_v2 else 1}", offboard_heartbeat_s=t_mode,
           received=f"MAVLink {1 if magic == 0xFE else 2}")  # fmt: skip
