"""mavlift.link.wire on the bridge's side: fast decoding and packing must agree with pymavlink, the reference.

Every message the bridge decodes on the fast path is packed by pymavlink and must come out of
``wire.Decoder`` with pymavlink's fields, values and types; every SET_ATTITUDE_TARGET the bridge packs must be
the bytes pymavlink makes for the same message and sequence number, and pymavlink's parser must read it back.
"""

from __future__ import annotations

import socket
import time
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from mavlift.link import px4, wire
from mavlift.link.transport import FAST_MESSAGES, MavlinkLink
from mavlift.offboard.vehicle import Vehicle

_INT_BASE = {"uint8_t": 200, "int8_t": -100, "uint16_t": 60000, "int16_t": -30000, "uint32_t": 4_000_000_000,
             "int32_t": -2_000_000_000, "uint64_t": 2**63 + 5, "int64_t": -(2**62)}  # fmt: skip


def _args(cls: Any, zeros: bool = False) -> list[Any]:
    """Distinct, in-range values for every field of ``cls`` in declaration order (or all zeros)."""
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    out: list[Any] = []
    for i, (name, t) in enumerate(zip(cls.fieldnames, cls.fieldtypes, strict=True)):
        n = lengths[name]
        if t == "char":
            out.append(b"" if zeros else b"SWING\x00xy"[: n or 1])
            continue
        if t in ("float", "double"):
            vals = [0.0 if zeros else 0.25 * (i + 1) * (-1) ** k + k for k in range(max(n, 1))]
        else:
            base = _INT_BASE[t]
            vals = [0 if zeros else base - (k if base > 0 else -k) for k in range(max(n, 1))]
        out.append(vals if n else vals[0])
    return out


def _pymavlink_frame(msg: Any, seq: int, sysid: int = 1, compid: int = 1) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.seq = seq
    return bytes(msg.pack(mav))


def _decoder() -> wire.Decoder:
    return wire.Decoder(fast=wire.fast_decoders(FAST_MESSAGES))


@pytest.mark.parametrize("zeros", [False, True])
@pytest.mark.parametrize("name", FAST_MESSAGES)
def test_fast_decode_gives_pymavlinks_fields(name: str, zeros: bool) -> None:
    cls = getattr(mavlink, f"MAVLink_{name.lower()}_message")
    fr = _pymavlink_frame(cls(*_args(cls, zeros)), 77, sysid=3, compid=25)
    ref = mavlink.MAVLink(None).decode(bytearray(fr))
    d = _decoder()
    [(got, payload)] = d.datagram(fr)
    assert isinstance(got, wire.FastMessage), "this message must take the fast path"
    assert (got.get_type(), got.get_srcSystem(), got.get_srcComponent(), got.get_seq()) == (name, 3, 25, 77)
    assert got.get_msgbuf() == fr and payload == fr[10:-2]
    for field in cls.fieldnames:
        a, b = getattr(got, field), getattr(ref, field)
        assert type(a) is type(b) and a == b, field


def test_fast_decoded_telemetry_fills_the_cache_like_pymavlinks() -> None:
    from mavlift.offboard.telemetry import TelemetryCache

    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    est = px4.SwingEstimate(time_usec=123_456, theta=(0.1, -0.2, 0.3), theta_dot=(0.0, 0.01, 0.0), seq=4,
                            flags=px4.SWING_FLAG_ANGLES_VALID | px4.SWING_FLAG_TIME_SYNCED)  # fmt: skip
    msgs = [
        mav.heartbeat_encode(2, 12, 157, 393216, 4),
        mav.local_position_ned_encode(1500, 1.0, -2.0, -3.5, 0.1, 0.2, -0.3),
        mav.attitude_quaternion_encode(1600, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        mav.extended_sys_state_encode(0, 2),
        mav.battery_status_encode(0, 0, 0, 2500, [4000] * 10, 100, 0, 0, 87),
        mav.home_position_encode(0, 0, 0, 1.0, 2.0, 3.0, [1.0, 0, 0, 0], 0, 0, 0),
        mav.gps_global_origin_encode(473977420, 85455940, 488000),
        mav.statustext_encode(6, b"Takeoff detected"),
        mav.debug_float_array_encode(*px4.encode_swing(est)),
    ]
    fast, slow = TelemetryCache(), TelemetryCache()
    pm = mavlink.MAVLink(None)
    d = _decoder()
    for k, m in enumerate(msgs):
        fr = bytes(m.pack(mav))
        [(got, _)] = d.datagram(fr)
        fast.update(got, float(k))
        slow.update(pm.decode(bytearray(fr)), float(k))
    assert fast.heartbeat == slow.heartbeat and fast.landed_state == slow.landed_state
    assert fast.local_position is not None and slow.local_position is not None
    np.testing.assert_array_equal(fast.local_position.value.position_ned_m, slow.local_position.value.position_ned_m)
    assert fast.attitude_q is not None and slow.attitude_q is not None
    np.testing.assert_array_equal(fast.attitude_q.value, slow.attitude_q.value)
    assert fast.battery_remaining_pct == slow.battery_remaining_pct and fast.global_origin == slow.global_origin
    assert list(fast.statustext) == list(slow.statustext) and fast.swing == slow.swing
    assert fast.vehicle_time_s == slow.vehicle_time_s and fast.rejected == slow.rejected == 0


def test_fast_path_drops_and_counts_a_bad_crc() -> None:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    bad = bytearray(mav.local_position_ned_encode(1, 1, 2, 3, 4, 5, 6).pack(mav))
    bad[-1] ^= 0xFF
    d = _decoder()
    assert d.datagram(bytes(bad)) == [] and d.stats.bad_crc == 1


@settings(max_examples=60, deadline=None)
@given(
    ms=st.integers(0, 2**32 - 1),
    q=st.lists(st.floats(-1.0, 1.0, width=32), min_size=4, max_size=4),
    thrust=st.floats(0.0, 1.0, width=32),
    seq=st.integers(0, 255),
    sysid=st.integers(1, 255),
)
def test_fast_packed_setpoint_is_pymavlinks_bytes_and_parses(ms: int, q: list[float], thrust: float, seq: int,
                                                            sysid: int) -> None:  # fmt: skip
    s = wire.spec("SET_ATTITUDE_TARGET")
    args = (ms, sysid, 1, px4.ATT_MASK_ATTITUDE_THRUST, q, 0.0, 0.0, 0.0, thrust)
    fr = wire.frame(s, s.pack(*args), seq, 245, 191)
    assert fr == _pymavlink_frame(mavlink.MAVLink_set_attitude_target_message(*args), seq, 245, 191)
    [m] = mavlink.MAVLink(None).parse_buffer(fr)
    assert m.get_type() == "SET_ATTITUDE_TARGET" and m.get_seq() == seq and m.get_srcSystem() == 245
    assert (m.time_boot_ms, m.target_system, m.type_mask) == (ms, sysid, px4.ATT_MASK_ATTITUDE_THRUST)
    np.testing.assert_array_equal(np.float32(m.q), np.float32(q))
    assert np.float32(m.thrust) == np.float32(thrust)


def test_vehicle_sends_the_setpoint_pymavlink_would() -> None:
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(1.0)
    port = rx.getsockname()[1]
    with MavlinkLink(f"udpout://127.0.0.1:{port}") as link:
        v = Vehicle(1, 2, link)
        for seq in (0, 200):
            link.mav.seq = seq
            q = np.array([0.9, 0.1, -0.2, 0.3])
            assert v.send_attitude_target(q, 1.7, time_boot_ms=2**32 + 5)
            got = rx.recv(512)
            # The reference at the sequence number the frame used; the link then moves on to the next one.
            ref_mav = mavlink.MAVLink(None, srcSystem=link.mav.srcSystem, srcComponent=link.mav.srcComponent)
            ref_mav.seq = seq
            ref = ref_mav.set_attitude_target_encode(5, 2, v.compid, px4.ATT_MASK_ATTITUDE_THRUST, list(q), 0.0, 0.0,
                                                     0.0, 1.0).pack(ref_mav)  # fmt: skip
            assert got == ref
            assert link.mav.seq == (seq + 1) % 256
        with pytest.raises(ValueError, match="non-finite"):
            v.send_attitude_target(np.array([1.0, 0.0, np.nan, 0.0]), 0.5)
        with pytest.raises(ValueError, match="non-finite"):
            v.send_attitude_target(np.array([1.0, 0.0, 0.0]), 0.5)
    rx.close()


def test_link_tlog_holds_every_fast_frame(tmp_path: Any) -> None:
    from mavlift.runlog.tlog import TlogWriter

    path = tmp_path / "t.tlog"
    w = TlogWriter(path)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    frames = [bytes(mav.local_position_ned_encode(k, 1, 2, 3, 4, 5, 6).pack(mav)) for k in range(3)]
    frames.append(bytes(mav.ping_encode(1, 2, 0, 0).pack(mav)))  # one that pymavlink decodes
    with MavlinkLink(f"udpin://127.0.0.1:{port}", tlog=w) as link:
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        tx.sendto(b"".join(frames), ("127.0.0.1", port))
        tx.close()
        end = time.monotonic() + 1.0
        got: list[Any] = []
        while len(got) < 4 and time.monotonic() < end:
            link.wait_readable(0.05)
            got += link.poll()
        assert [m.get_type() for m in got] == ["LOCAL_POSITION_NED"] * 3 + ["PING"]
    w.close()
    data = path.read_bytes()
    assert all(fr in data for fr in frames)
