"""The bridge's telemetry cache and vehicle clocks, fed real MAVLink frames (packed and parsed by pymavlink)."""

from __future__ import annotations

import math
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from mavlift.link.transport import MavlinkLink
from mavlift.offboard.vehicle import Vehicle


def frames(sysid: int, *msgs: Any) -> list[Any]:
    """Pack messages as system ``sysid``'s autopilot would, then parse them back (real wire bytes)."""
    tx = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)
    rx = mavlink2.MAVLink(None)
    out: list[Any] = []
    for m in msgs:
        out += rx.parse_buffer(m.pack(tx)) or []
    return out


def lpn(t_ms: int, z: float = 0.0) -> Any:
    return mavlink2.MAVLink_local_position_ned_message(t_ms, 0.0, 0.0, z, 0.0, 0.0, 0.0)


def make_vehicle(index: int, sysid: int) -> Vehicle:
    return Vehicle(index, sysid, MavlinkLink("udpout://127.0.0.1:9", source_system=245))


def test_time_bases_agree_for_vehicles_sharing_a_sped_up_clock() -> None:
    # Regression: offsets taken at each vehicle's first message disagree when the vehicles' clock runs 4x
    # faster than the bridge's: vehicle 2, first heard 0.2 s later, looked 0.6 s stale and tripped the failsafe.
    v1, v2 = make_vehicle(0, 1), make_vehicle(1, 2)
    speed = 4.0
    for wall in [0.0, 0.2, 0.4, 0.6, 0.8, 1.0]:
        vt_ms = int(1000 * (10.0 + speed * wall))
        for m in frames(1, lpn(vt_ms)):
            v1.handle(m, wall)
        if wall >= 0.2:  # vehicle 2 is heard from later
            for m in frames(2, lpn(vt_ms)):
                v2.handle(m, wall)
    lag_before = v1.to_bridge_time(v1.cache.vehicle_time_s) - v2.to_bridge_time(v2.cache.vehicle_time_s)  # type: ignore[arg-type]
    assert abs(lag_before - 0.6) < 1e-6, "the failure this guards against"
    v1.sync_time_base()
    v2.sync_time_base()
    lag_after = v1.to_bridge_time(v1.cache.vehicle_time_s) - v2.to_bridge_time(v2.cache.vehicle_time_s)  # type: ignore[arg-type]
    assert abs(lag_after) < 1e-6


def test_messages_of_other_systems_and_components_are_ignored() -> None:
    v = make_vehicle(0, 1)
    for m in frames(2, lpn(1000, z=-5.0)):
        v.handle(m, 0.0)
    assert v.cache.local_position is None and v.foreign == 1
    tx = mavlink2.MAVLink(None, srcSystem=1, srcComponent=100)  # a camera of the same vehicle
    rx = mavlink2.MAVLink(None)
    for m in rx.parse_buffer(lpn(1000, z=-5.0).pack(tx)) or []:
        v.handle(m, 0.0)
    assert v.cache.local_position is None
    for m in frames(1, lpn(1000, z=-5.0)):
        v.handle(m, 0.0)
    assert v.cache.local_position is not None and v.cache.local_position.value.position_ned_m[2] == -5.0


def test_non_finite_telemetry_is_dropped_not_stored() -> None:
    v = make_vehicle(0, 1)
    for m in frames(1, lpn(1000, z=math.nan), mavlink2.MAVLink_attitude_quaternion_message(1000, 0, 0, 0, 0, 0, 0, 0)):
        v.handle(m, 0.0)
    assert v.cache.local_position is None and v.cache.attitude_q is None
    assert v.cache.rejected == 2


def test_command_ack_for_another_gcs_is_not_taken() -> None:
    v = make_vehicle(0, 1)
    ack_other = mavlink2.MAVLink_command_ack_message(400, 0, 0, 0, 99, 190)  # for system 99
    ack_ours = mavlink2.MAVLink_command_ack_message(176, 0, 0, 0, 245, 191)
    for m in frames(1, ack_other, ack_ours):
        v.handle(m, 1.0)
    assert set(v.acks) == {176}


def test_reordered_or_duplicated_state_never_replaces_newer() -> None:
    # A late reordered LOCAL_POSITION_NED (or a duplicate) must not overwrite the newer one: the loop would
    # step on the old position and the age checks would see the vehicle as older than it is.
    v = make_vehicle(0, 1)
    q = (1.0, 0.0, 0.0, 0.0)
    for m in frames(1, lpn(1008, z=-2.0), lpn(1004, z=-1.0), lpn(1008, z=-9.0),
                    mavlink2.MAVLink_attitude_quaternion_message(1008, *q, 0, 0, 0),
                    mavlink2.MAVLink_attitude_quaternion_message(1004, 0.0, 1.0, 0.0, 0.0, 0, 0, 0)):  # fmt: skip
        v.handle(m, 0.0)
    lp = v.cache.local_position
    assert lp is not None and lp.vehicle_s == 1.008 and lp.value.position_ned_m[2] == -2.0
    assert v.cache.attitude_q is not None and v.cache.attitude_q.value[0] == 1.0
    assert v.cache.stale_copies == 3
    for m in frames(1, lpn(1012, z=-3.0)):  # the next new one is taken
        v.handle(m, 0.1)
    assert v.cache.local_position is not None and v.cache.local_position.value.position_ned_m[2] == -3.0
