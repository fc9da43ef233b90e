"""Property tests of the shared MAVLink codec (``mavlift.link.wire``, which the bridge and the emulator both
use) and the emulator's SET_ATTITUDE_TARGET decoder, against hostile bytes.

Properties: a datagram of any bytes never makes the decoder raise; every frame it rejects is counted under
the reason it failed; it never accepts a frame pymavlink's own decoder rejects; and a valid frame of any
message of the dialect, whatever its payload (NaN, inf, huge numbers, odd enums), decodes to pymavlink's
fields, on the fast path and on pymavlink's.
"""

from __future__ import annotations

import math
import random
import struct
from typing import Any

from hypothesis import given, settings
from hypothesis import strategies as st
from mavlink_mutations import KINDS, KNOWN_IDS, frame_of, mutate, pymavlink_accepts

from mavlift.link import wire
from mavlift.link.transport import FAST_MESSAGES
from sim_plant import wire as sim_wire

mavlink = wire.DIALECT  # pymavlink's reference decoder in the codec's own dialect
FAST_IDS = tuple(wire.spec(n).msg_id for n in FAST_MESSAGES)
_SAT_ID = mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET
#: 200 examples a test, or the profile's count when that is larger (HYPOTHESIS_PROFILE=thorough, conftest).
SETTINGS = settings(max_examples=max(200, settings().max_examples), deadline=None)


def _decoders() -> list[wire.Decoder]:
    """The bridge's decoder (fast path for its telemetry), pymavlink's path alone, and the emulator's."""
    return [wire.Decoder(fast=wire.fast_decoders(FAST_MESSAGES)), wire.Decoder(), sim_wire.Decoder()]


def _same(a: Any, b: Any) -> bool:
    """Equal as pymavlink's fields compare, with NaN equal to NaN (a NaN field must arrive as NaN)."""
    if isinstance(a, float) and isinstance(b, float):
        return (math.isnan(a) and math.isnan(b)) or a == b
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return type(a) is type(b) and a == b


def _counted(st_: wire.RxStats) -> int:
    return st_.dropped_frames + st_.garbage_bytes


payloads = st.binary(min_size=0, max_size=255)
msg_ids = st.one_of(st.sampled_from((*FAST_IDS, _SAT_ID)), st.sampled_from(KNOWN_IDS))


@SETTINGS
@given(data=st.binary(max_size=600))
def test_any_bytes_never_raise_and_the_counters_add_up(data: bytes) -> None:
    for d in _decoders():
        before = wire.RxStats(**{k: v for k, v in d.stats.as_dict().items()})  # type: ignore[arg-type]
        out = d.datagram(data)
        s = d.stats
        assert s.datagrams == before.datagrams + 1 and s.bytes == before.bytes + len(data)
        assert s.frames_ok - before.frames_ok == len(out)
        for m, _ in out:  # whatever got through is a frame pymavlink takes too (the emulator's SAT: below)
            if hasattr(m, "get_msgbuf"):
                assert pymavlink_accepts(m.get_msgbuf()), m


@SETTINGS
@given(msg_id=msg_ids, payload=payloads, seq=st.integers(0, 255), sysid=st.integers(0, 255), compid=st.integers(0, 255))
def test_a_valid_frame_decodes_to_pymavlinks_fields(
    msg_id: int, payload: bytes, seq: int, sysid: int, compid: int
) -> None:
    fr = frame_of(msg_id, payload, seq=seq, sysid=sysid, compid=compid)
    try:
        ref = mavlink.MAVLink(None).decode(bytearray(fr))
    except Exception:  # pymavlink refuses some payloads (e.g. undecodable text): so must we
        ref = None
    for d in _decoders()[:2]:
        out = d.datagram(fr)
        if ref is None:
            assert out == [] and d.stats.invalid == 1
            continue
        [(got, body)] = out
        assert body == fr[10:-2]
        assert (got.get_type(), got.get_srcSystem(), got.get_srcComponent(), got.get_seq()) == (
            ref.get_type(),
            sysid,
            compid,
            seq,
        )
        for name in ref.fieldnames:
            assert _same(getattr(got, name), getattr(ref, name)), (name, getattr(got, name), getattr(ref, name))


@SETTINGS
@given(payload=st.binary(max_size=60), sysid=st.integers(0, 255))
def test_the_emulators_setpoint_decoder_reads_any_payload_as_the_struct_does(payload: bytes, sysid: int) -> None:
    s = wire.spec("SET_ATTITUDE_TARGET")
    body = payload.rstrip(b"\x00") or b"\x00"
    fr = wire.frame(s, body, 0, sysid, 190)
    [(m, raw)] = sim_wire.Decoder().datagram(fr)
    n = sim_wire.SET_ATTITUDE_TARGET_EXT.size
    v = struct.unpack("<I4fffffBBB3f", body[:n].ljust(n, b"\x00"))
    assert raw == body and m.get_srcSystem() == sysid
    assert _same(list(m.q), list(v[1:5])) and _same(list(m.thrust_body), list(v[12:15]))
    assert _same([m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate, m.thrust], list(v[5:9]))
    assert (m.time_boot_ms, m.target_system, m.target_component, m.type_mask) == (v[0], v[9], v[10], v[11])
    if len(body) <= s.struct.size:  # within pymavlink's copy of the message (no thrust_body): its values
        ref = mavlink.MAVLink(None).decode(bytearray(fr))
        assert _same(list(m.q), ref.q) and _same(m.thrust, ref.thrust) and m.type_mask == ref.type_mask


@SETTINGS
@given(msg_id=msg_ids, payload=payloads, kind=st.sampled_from(KINDS), rng=st.randoms(use_true_random=False))
def test_a_mutated_frame_is_dropped_and_counted_by_reason(
    msg_id: int, payload: bytes, kind: str, rng: random.Random
) -> None:
    fr = frame_of(msg_id, payload, seq=rng.randrange(256), sysid=rng.randrange(256), compid=rng.randrange(256))
    bad = mutate(fr, kind, rng)
    for d in _decoders():
        out = d.datagram(bad)
        s = d.stats
        for m, _ in out:
            # Only a CRC-16 collision may pass, and then pymavlink takes the same bytes as a valid frame.
            buf = m.get_msgbuf() if hasattr(m, "get_msgbuf") else None
            assert buf is None or (buf != fr and pymavlink_accepts(buf)), (kind, m)
        if kind == "noise":
            continue
        assert _counted(s) >= 1, (kind, s)
        if kind == "crc":
            assert s.bad_crc >= 1
        elif kind == "truncate":
            assert s.truncated >= 1
        elif kind == "incompat":
            assert s.bad_incompat + s.truncated >= 1
        elif kind == "msgid" and (bad[7] | (bad[8] << 8) | (bad[9] << 16)) not in mavlink.mavlink_map:
            assert s.unknown_msgid >= 1


@SETTINGS
@given(
    msg_id=msg_ids,
    payload=payloads,
    junk=st.binary(max_size=80),
    kind=st.sampled_from(KINDS),
    rng=st.randoms(use_true_random=False),
)
def test_a_valid_frame_after_any_broken_one_in_the_datagram_still_arrives(
    msg_id: int, payload: bytes, junk: bytes, kind: str, rng: random.Random
) -> None:
    good = frame_of(_SAT_ID if msg_id % 2 else FAST_IDS[0], payload, seq=7, sysid=42, compid=1)
    broken = mutate(frame_of(msg_id, payload), kind, rng) + junk
    for d in _decoders():
        out = d.datagram(broken + good)
        tail = [m for m, raw in out if m.get_srcSystem() == 42 and raw == good[10:-2]]
        assert tail, (kind, d.stats)


def test_mavlink1_and_signed_frames_with_bad_crc_are_counted() -> None:
    mav = mavlink.MAVLink(None, srcSystem=3, srcComponent=1)
    v1 = bytearray(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(mav, force_mavlink1=True))
    v1[-1] ^= 0x40
    signer = mavlink.MAVLink(None, srcSystem=3, srcComponent=1)
    signer.signing.secret_key = bytes(range(32))
    signer.signing.sign_outgoing = True
    signed = bytearray(mavlink.MAVLink_ping_message(5, 6, 0, 0).pack(signer))
    signed[-14] ^= 0x01  # the CRC sits before the 13-byte signature
    for d in _decoders():
        assert d.datagram(bytes(v1)) == [] and d.datagram(bytes(signed)) == []
        assert d.stats.bad_crc == 2 and d.stats.signed_unverified == 0
