"""Fleet.command over real UDP against a peer whose ACKs never arrive (as on a lossy link): the vehicle's
own HEARTBEAT showing the result counts, nothing else does."""

from __future__ import annotations

import socket
from functools import partial

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from mavlift import px4
from mavlift.emulator_process import open_link_pair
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
