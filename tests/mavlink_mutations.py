"""Hostile MAVLink input for the property tests and ``scripts/fuzz_mavlink.py``: one well-formed frame turned
into a broken one in a named way, and valid-CRC frames of known ids whose payload is random bytes.

Each mutation of an unsigned MAVLink 2 frame breaks it in a way a receiver must notice (the CRC, the announced
length or the header no longer fit), so an accepted mutated frame is either a CRC-16 collision (about 1 in
65536 per candidate frame) or a decoder bug; ``pymavlink_accepts`` is the independent judge of which.
"""

from __future__ import annotations

import random

from mavlift.link import wire

mavlink = wire.DIALECT  # the decoder's dialect: what it knows is what counts as a known id

#: Every way ``mutate`` breaks a frame.
KINDS = ("bitflip", "truncate", "extend", "length", "msgid", "crc", "incompat", "noise")

#: Message ids of the dialect, for random valid frames.
KNOWN_IDS = tuple(sorted(mavlink.mavlink_map))


def frame_of(msg_id: int, payload: bytes, *, seq: int = 0, sysid: int = 1, compid: int = 1) -> bytes:
    """A valid unsigned MAVLink 2 frame of ``msg_id`` around ``payload`` (cut to the message's size)."""
    s = wire.MessageSpec(mavlink.mavlink_map[msg_id])
    body = payload[: s.struct.size].rstrip(b"\x00") or b"\x00"
    return wire.frame(s, body, seq, sysid, compid)


def valid_garbage(rng: random.Random, msg_id: int | None = None, *, sysid: int = 1, compid: int = 1) -> bytes:
    """A frame with a correct CRC whose payload is random bytes (NaN, inf, huge values, odd enums...)."""
    mid = rng.choice(KNOWN_IDS) if msg_id is None else msg_id
    size = mavlink.mavlink_map[mid].unpacker.size
    payload = rng.randbytes(rng.randint(1, size))
    return frame_of(mid, payload, seq=rng.randrange(256), sysid=sysid, compid=compid)


def mutate(frame: bytes, kind: str, rng: random.Random) -> bytes:
    """``frame`` (an unsigned MAVLink 2 frame) broken the way ``kind`` names (see ``KINDS``)."""
    b = bytearray(frame)
    plen = b[1]
    if kind == "bitflip":  # 1..3 bits: CRC-16/MCRF4XX detects them all where the framing is unchanged
        for pos in rng.sample(range(len(b) * 8), rng.randint(1, 3)):
            b[pos // 8] ^= 1 << (pos % 8)
        return bytes(b)
    if kind == "truncate":
        return bytes(b[: rng.randint(1, len(b) - 1)])
    if kind == "extend":  # more payload than the CRC covers, the length byte says so
        k = min(rng.randint(1, 40), 255 - plen)
        if k == 0:
            return bytes(b[:-1])
        b[1] = plen + k
        return bytes(b[: 10 + plen] + rng.randbytes(k) + b[10 + plen :])
    if kind == "length":  # the length byte alone changes
        b[1] = rng.choice([v for v in range(256) if v != plen])
        return bytes(b)
    if kind == "msgid":  # another (often unknown) id: the CRC, seeded with the id's crc_extra, breaks
        old = b[7] | (b[8] << 8) | (b[9] << 16)
        new = old
        while new == old:
            new = rng.choice(KNOWN_IDS) if rng.random() < 0.5 else rng.randrange(1 << 24)
        b[7:10] = bytes((new & 0xFF, (new >> 8) & 0xFF, new >> 16))
        return bytes(b)
    if kind == "crc":
        x = rng.randrange(1, 1 << 16)
        b[-2] ^= x & 0xFF
        b[-1] ^= x >> 8
        return bytes(b)
    if kind == "incompat":  # a flag nobody defined (with or without "signed")
        b[2] = rng.randrange(2, 256)
        return bytes(b)
    if kind == "noise":
        return rng.randbytes(rng.randint(1, 300))
    raise ValueError(f"unknown mutation {kind!r} (one of {', '.join(KINDS)})")


def pymavlink_accepts(buf: bytes) -> bool:
    """Whether pymavlink's own decoder takes ``buf`` as exactly one valid, known message."""
    try:
        m = mavlink.MAVLink(None).decode(bytearray(buf))
    except Exception:  # pymavlink raises MAVError and, on some hostile bytes, others
        return False
    return not m.get_type().startswith("UNKNOWN_") and m.get_type() != "BAD_DATA"
