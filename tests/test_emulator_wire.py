"""sim_plant.wire (the emulator's own MAVLink packing and framing) and the scalar attitude helpers of
sim_plant.server: each must agree exactly with the library or module it stands in for (pymavlink, frames)."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from mavlift import frames
from sim_plant import wire
from sim_plant.server import AttitudeMap, ned_to_body, quat_to_euler

finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, width=32)


def _pymavlink_frame(msg: object, seq: int, sysid: int = 1, compid: int = 1) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.seq = seq
    return msg.pack(mav)  # type: ignore[attr-defined]


@settings(max_examples=60, deadline=None)
@given(ms=st.integers(0, 2**32 - 1), vals=st.lists(finite, min_size=6, max_size=6), seq=st.integers(0, 255))
def test_attitude_frames_equal_pymavlinks(ms: int, vals: list[float], seq: int) -> None:
    s = wire.spec("ATTITUDE")
    ref = _pymavlink_frame(mavlink.MAVLink_attitude_message(ms, *vals), seq)
    assert wire.frame(s, s.pack(ms, *vals), seq, 1, 1) == ref


@pytest.mark.parametrize(
    ("name", "args"),
    [
        ("HEARTBEAT", (2, 12, 157, 393216, 4, 3)),
        ("STATUSTEXT", (2, b"Arming denied: No offboard signal", 0, 0)),
        ("COMMAND_ACK", (400, 1, 0, 0, 245, 190)),
        ("DEBUG_FLOAT_ARRAY", (123456789, b"SWING", 1, [0.1, -0.2, 0.3, 0.0, 0.0, 0.0, 5.0, 7.0] + [0.0] * 50)),
        ("AUTOPILOT_VERSION", (8192 | 8, 0x010F00FF, 0x010F00FF, 0, 0, list(range(8)), [1] * 8, [0] * 8, 0, 0,
                               0x4D41564C49460001, [0] * 18)),
        ("PARAM_VALUE", (b"COM_OF_LOSS_T", 1.0, 9, 27, 3)),
        ("HOME_POSITION", (473977420, 85455940, 496000, 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 5)),
    ],
)  # fmt: skip
def test_frames_equal_pymavlinks(name: str, args: tuple) -> None:
    s = wire.spec(name)
    cls = getattr(mavlink, f"MAVLink_{name.lower()}_message")
    assert wire.frame(s, s.pack(*args), 42, 1, 25) == _pymavlink_frame(cls(*args), 42, compid=25)


def _sat(mav: mavlink.MAVLink, thrust_body: tuple[float, float, float] | None = None, **kw: float) -> bytes:
    m = mavlink.MAVLink_set_attitude_target_message(1234, 1, 1, kw.get("mask", 7), [1.0, 0.0, 0.0, 0.0], 0.0, 0.0,
                                                    0.0, kw.get("thrust", 0.55))  # fmt: skip
    if thrust_body is None:
        return m.pack(mav)
    # pymavlink 2.4.50 lacks the thrust_body extension: append it and re-frame with our own packer.
    payload = m.unpacker.pack(1234, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, kw.get("thrust", 0.55), 1, 1, kw.get("mask", 7))
    return wire.frame(wire.spec("SET_ATTITUDE_TARGET"), payload + struct.pack("<3f", *thrust_body), 0, 245, 190)


def test_decoder_counts_every_kind_of_bad_input_and_keeps_the_good_frames() -> None:
    mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    good = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(mav)
    bad_crc = bytearray(mavlink.MAVLink_ping_message(1, 2, 0, 0).pack(mav))
    bad_crc[-1] ^= 0xFF
    unknown = bytes((0xFD, 2, 0, 0, 0, 245, 190, 0x39, 0x30, 0x00, 1, 2, 0, 0))  # msg id 12345
    incompat = bytearray(mavlink.MAVLink_ping_message(1, 2, 0, 0).pack(mav))
    incompat[2] = 0x02  # an incompatibility flag nobody defined: the frame must be dropped
    v1 = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    v1.WIRE_PROTOCOL_VERSION = "1.0"
    sat_bad = bytearray(_sat(mav))
    sat_bad[-2] ^= 0x55
    d = wire.Decoder()
    out = d.datagram(b"\x00\x01\x02" + good + bytes(bad_crc) + unknown + bytes(incompat) + bytes(sat_bad) + _sat(mav)
                     + good[:-4])  # fmt: skip
    assert [m.get_type() for m, _ in out] == ["HEARTBEAT", "SET_ATTITUDE_TARGET"]
    s = d.stats
    assert s.garbage_bytes >= 3 and s.bad_crc == 2 and s.unknown_msgid == 1 and s.bad_incompat == 1
    assert s.truncated == 1 and s.frames_ok == 2 and s.dropped_frames == 5


def test_decoder_reads_mavlink1_and_signed_frames() -> None:
    mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    v1 = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(mav, force_mavlink1=True)
    signer = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    signer.signing.secret_key = bytes(range(32))
    signer.signing.sign_outgoing = True
    signer.signing.link_id = 1
    signer.signing.timestamp = 1000
    signed = mavlink.MAVLink_ping_message(5, 6, 0, 0).pack(signer)
    d = wire.Decoder()
    out = d.datagram(v1 + signed)
    assert [m.get_type() for m, _ in out] == ["HEARTBEAT", "PING"]
    assert d.stats.signed_unverified == 1


def test_fast_set_attitude_target_decoding_matches_pymavlink_and_reads_thrust_body() -> None:
    mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    d = wire.Decoder()
    ((fast, _),) = d.datagram(_sat(mav, thrust=0.61, mask=7))
    ref = mavlink.MAVLink(None).parse_char(_sat(mav, thrust=0.61, mask=7))
    for f in ("time_boot_ms", "target_system", "target_component", "type_mask", "thrust", "body_yaw_rate"):
        assert getattr(fast, f) == getattr(ref, f)
    assert list(fast.q) == list(ref.q)
    assert (fast.get_srcSystem(), fast.get_srcComponent()) == (245, 190)
    ((ext, _),) = d.datagram(_sat(mav, thrust_body=(0.0, 0.0, -0.7), mask=7 | 32))
    assert ext.thrust_body == pytest.approx((0.0, 0.0, -0.7))
    assert fast.thrust_body == (0.0, 0.0, 0.0)  # absent extension reads as zeros (MAVLink 2 truncation)


_quats = st.lists(st.floats(-1, 1, allow_nan=False), min_size=4, max_size=4).filter(
    lambda v: sum(x * x for x in v) > 0.01
)


@settings(max_examples=200, deadline=None)
@given(q=_quats, v=st.lists(st.floats(-100, 100, allow_nan=False), min_size=3, max_size=3))
def test_scalar_attitude_helpers_equal_frames(q: list[float], v: list[float]) -> None:
    qn = np.array(q) / np.linalg.norm(q)
    qt = tuple(float(x) for x in qn)
    # Away from gimbal lock, where roll and yaw are atan2 of rounding noise in both implementations.
    assume(abs(frames.quaternion_to_dcm(qn)[2, 0]) < 1 - 1e-6)
    assert quat_to_euler(qt) == pytest.approx(frames.quaternion_to_euler(qn), abs=1e-9)  # type: ignore[arg-type]
    assert ned_to_body(qt, tuple(v)) == pytest.approx(tuple(frames.quaternion_to_dcm(qn).T @ np.array(v)), abs=1e-9)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "mapping",
    [frames.PlaneMapping(), frames.PlaneMapping(y_axis="east", origin_y_m=2.0),
     frames.PlaneMapping(yaw_rad=math.radians(30)), frames.PlaneMapping(y_axis="east", yaw_rad=math.radians(-70))],
)  # fmt: skip
@pytest.mark.parametrize("vehicle", [0, 1])
def test_attitude_map_equals_frames_for_every_mapping(mapping: frames.PlaneMapping, vehicle: int) -> None:
    amap = AttitudeMap(vehicle, mapping)
    for phi in np.linspace(-1.0, 1.0, 21):
        q = np.array(amap.quaternion(float(phi)))
        ref = frames.plane_angle_to_quaternion(float(phi), vehicle, mapping)
        assert abs(abs(float(q @ ref)) - 1.0) < 1e-12  # the same rotation (q and -q are one attitude)
        # The body rate reproduces the attitude's derivative: q(phi + h) = q(phi) * exp(omega h / 2).
        h = 1e-5
        w = amap.body_rate(float(phi), 1.0)
        ahead = frames.plane_angle_to_quaternion(float(phi) + h, vehicle, mapping)
        dq = (ahead * np.sign(ahead @ q) - q) / h
        omega = 2 * np.array(_conj_mul(q, dq))[1:]
        assert omega == pytest.approx(w, abs=1e-4)
    if mapping.yaw_rad == 0.0:
        assert amap.fast  # the default placement must take the fast path


def _conj_mul(a: np.ndarray, b: np.ndarray) -> tuple[float, float, float, float]:
    w1, x1, y1, z1 = a[0], -a[1], -a[2], -a[3]
    w2, x2, y2, z2 = b
    return (w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2)  # fmt: skip
