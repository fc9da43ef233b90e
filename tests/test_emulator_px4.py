"""mavlift.link.px4: the PX4 facts both ends of the wire share. Expected numbers are typed in from
the project's shared docs/px4-facts.md (its tables cite px4_custom_mode.h, Commander.cpp, HEARTBEAT.hpp), not
recomputed with the code under test."""

from __future__ import annotations

import math
import struct

import pytest
from pymavlink.dialects.v20 import common as mavlink

from mavlift.link import px4
from mavlift.link.px4 import ParamType, Px4Mode

# px4-facts §1.2, "custom_mode (dec)" column.
CUSTOM_MODES = {
    Px4Mode.MANUAL: 65536,
    Px4Mode.ALTCTL: 131072,
    Px4Mode.POSCTL: 196608,
    Px4Mode.AUTO_READY: 17039360,
    Px4Mode.AUTO_TAKEOFF: 33816576,
    Px4Mode.AUTO_LOITER: 50593792,
    Px4Mode.AUTO_MISSION: 67371008,
    Px4Mode.AUTO_RTL: 84148224,
    Px4Mode.AUTO_LAND: 100925440,
    Px4Mode.ACRO: 327680,
    Px4Mode.OFFBOARD: 393216,
    Px4Mode.STABILIZED: 458752,
    Px4Mode.AUTO_PRECLAND: 151257088,
}


@pytest.mark.parametrize(("mode", "value"), CUSTOM_MODES.items(), ids=lambda x: getattr(x, "name", str(x)))
def test_custom_mode_numbers_match_px4_table(mode: Px4Mode, value: int) -> None:
    assert mode.custom_mode == value
    assert px4.mode_from_custom_mode(value) is mode


def test_custom_mode_decoding_like_mavsdk() -> None:
    # POSCTL's ORBIT sub mode (3, 1) reads as POSCTL: MAVSDK looks at the main mode only, except for AUTO.
    assert px4.mode_from_custom_mode(px4.encode_custom_mode(3, 1)) is Px4Mode.POSCTL
    assert px4.mode_from_custom_mode(px4.encode_custom_mode(4, 7)) is None  # AUTO sub 7 (RTGS) is reserved
    assert px4.decode_custom_mode(393216) == (6, 0)


@pytest.mark.parametrize(
    ("params", "expected"),
    [
        ((1, 6, 0), Px4Mode.OFFBOARD),  # MAVSDK offboard.start() while disarmed
        ((129, 6, 0), Px4Mode.OFFBOARD),  # ... and while armed (SAFETY_ARMED added)
        ((1, 4, 3), Px4Mode.AUTO_LOITER),  # MAVSDK offboard.stop() / hold()
        ((29, 6, 0), Px4Mode.OFFBOARD),  # pymavlink set_mode("OFFBOARD")
        ((1, 4, 0), Px4Mode.AUTO_MISSION),  # AUTO with sub 0 is MISSION
        ((1, 3, 0), Px4Mode.POSCTL),
        ((1, 9, 0), None),  # unknown main mode: nothing named, PX4 accepts and changes nothing
        ((4, 0, 0), Px4Mode.AUTO_MISSION),  # custom bit clear: standard flags
        ((64 | 8, 0, 0), Px4Mode.POSCTL),
        ((64 | 16, 0, 0), Px4Mode.STABILIZED),
        ((64, 0, 0), Px4Mode.MANUAL),
        ((0, 6, 0), None),
    ],
)
def test_do_set_mode_decoding_like_commander(params: tuple[float, float, float], expected: Px4Mode | None) -> None:
    assert px4.mode_from_set_mode(*params) is expected


def test_do_set_mode_rejects_unknown_auto_sub_and_nan() -> None:
    with pytest.raises(px4.UnsupportedModeError):
        px4.mode_from_set_mode(1, 4, 7)
    with pytest.raises(px4.UnsupportedModeError):
        px4.mode_from_set_mode(1, 4, 1)  # AUTO.READY is not in Commander's switch either
    with pytest.raises(ValueError, match="finite"):
        px4.mode_from_set_mode(1, math.nan, 0)


def test_heartbeat_base_mode_like_px4() -> None:
    # px4-facts §1.1: stick modes 81/209, AUTO 29/157, OFFBOARD 17/145, ACRO 65, OFFBOARD body rates 1/129.
    assert px4.base_mode_for(Px4Mode.POSCTL, False) == 81
    assert px4.base_mode_for(Px4Mode.POSCTL, True) == 209
    assert px4.base_mode_for(Px4Mode.AUTO_LOITER, False) == 29
    assert px4.base_mode_for(Px4Mode.AUTO_LAND, True) == 157
    assert px4.base_mode_for(Px4Mode.OFFBOARD, False) == 17
    assert px4.base_mode_for(Px4Mode.OFFBOARD, True) == 145
    assert px4.base_mode_for(Px4Mode.ACRO, False) == 65
    assert px4.base_mode_for(Px4Mode.OFFBOARD, True, offboard_rates=True) == 129


@pytest.mark.parametrize("value", [0, 1, 7, 250, -1, -7, 123456, 2**31 - 1, -(2**31)])
def test_int_params_travel_bytewise_through_a_real_param_value(value: int) -> None:
    wire_value = px4.encode_param_value(value, ParamType.INT32)
    # Bytewise: the float field holds the int32's bytes (PX4 mavlink_parameters.cpp).
    assert struct.pack("<f", wire_value) == struct.pack("<i", value)
    tx = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    frame = mavlink.MAVLink_param_value_message(b"MAV_SYS_ID", wire_value, ParamType.INT32, 30, 3).pack(tx)
    rx = mavlink.MAVLink(None)
    msg = rx.parse_char(frame)
    assert px4.decode_param_value(msg.param_value, ParamType.INT32) == value
    assert px4.param_id_str(msg.param_id) == "MAV_SYS_ID"


def test_float_params_are_float32_and_unencodable_values_refused() -> None:
    assert px4.encode_param_value(0.1, ParamType.REAL32) == struct.unpack("<f", struct.pack("<f", 0.1))[0]
    with pytest.raises(ValueError):
        px4.encode_param_value(math.nan, ParamType.REAL32)
    with pytest.raises(ValueError):
        px4.encode_param_value(1.5, ParamType.INT32)
    with pytest.raises(ValueError):
        px4.encode_param_value(2**31, ParamType.INT32)
    # Bit patterns of a float infinity / signalling NaN would change in a Python float: refused, not garbled.
    for bad in (0x7F800000, 0x7F800001, -4194305):
        with pytest.raises(ValueError):
            px4.encode_param_value(bad, ParamType.INT32)


def test_swing_estimate_round_trips_through_debug_float_array() -> None:
    est = px4.SwingEstimate(time_usec=12_345_678, theta=(0.1, -0.2, 0.05), theta_dot=(0.01, 0.02, -0.3), seq=41)
    tx = mavlink.MAVLink(None, srcSystem=1, srcComponent=px4.SWING_COMPONENT_ID)
    frame = mavlink.MAVLink_debug_float_array_message(*px4.encode_swing(est)).pack(tx)
    msg = mavlink.MAVLink(None).parse_char(frame)
    assert msg.get_type() == px4.SWING_MESSAGE
    got = px4.decode_swing(msg)
    assert got is not None
    assert got.time_usec == est.time_usec and got.seq == 41
    assert got.theta == pytest.approx(est.theta, abs=1e-7)  # float32 on the wire
    assert got.theta_dot == pytest.approx(est.theta_dot, abs=1e-7)
    assert got.flags & px4.SWING_FLAG_TIME_SYNCED


def test_swing_decoder_refuses_what_is_not_a_measurement() -> None:
    class Msg:
        def __init__(self, name: bytes, array_id: int, data: list[float], time_usec: int = 1) -> None:
            self.name, self.array_id, self.data, self.time_usec = name, array_id, data, time_usec

    good = [0.1, 0.2, 0.3, 0.0, 0.0, 0.0, 5.0, 7.0]
    assert px4.decode_swing(Msg(b"SWING", 1, good)) is not None
    assert px4.decode_swing(Msg(b"OTHER", 1, good)) is None
    assert px4.decode_swing(Msg(b"SWING", 2, good)) is None  # another layout version
    assert px4.decode_swing(Msg(b"SWING", 1, [math.nan, *good[1:]])) is None
    assert px4.decode_swing(Msg(b"SWING", 1, [*good[:7], 6.0])) is None  # angles-valid flag clear
    # The sample counter wraps at 2^24, where float32 stops being exact.
    assert px4.SwingEstimate(0, (0, 0, 0), (0, 0, 0), seq=px4.SWING_SEQ_MODULO + 3).seq == 3


def test_map_projection_is_pxs_azimuthal_equidistant() -> None:
    ref = (47.397742, 8.545594)
    one_degree_m = px4.EARTH_RADIUS_M * math.pi / 180.0  # an arc of one degree along a meridian
    lat, lon = px4.ned_to_global(one_degree_m, 0.0, *ref)
    assert lat == pytest.approx(ref[0] + 1.0, abs=1e-9) and lon == pytest.approx(ref[1], abs=1e-12)
    for n, e in ((2.0, 0.0), (-150.0, 320.0), (0.0, 0.0)):
        back = px4.global_to_ned(*px4.ned_to_global(n, e, *ref), *ref)
        assert back == pytest.approx((n, e), abs=1e-6)
