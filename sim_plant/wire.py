"""MAVLink 2 on the emulator's wire: fast packing of outgoing messages, careful framing of incoming datagrams.

Outgoing: pymavlink's encoder builds a message object and computes the checksum per message, which at two
vehicles x PX4's stream rates x a 20x speed-up is most of a CPU. ``MessageSpec`` packs a payload straight
from pymavlink's own per-message ``struct`` and field order (so the format has one source: the MAVLink XML
that pymavlink was generated from), trims trailing zeros like every MAVLink 2 sender, and ``frame()`` adds a
header and the CRC-16/MCRF4XX with pymavlink's CRC (``fastcrc`` when present). A payload packed once can be
framed for several links: only the sequence number differs. Equality with pymavlink's bytes is tested.

Incoming: every UDP datagram is framed on its own (a truncated frame cannot swallow the next datagram),
frames are checked (magic, length, incompatibility flags, known id, CRC) and decoded by pymavlink's
``MAVLink.decode``; everything dropped is counted by reason in ``RxStats``.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

DIALECT = mavlink
MAGIC_V2 = 0xFD
MAGIC_V1 = 0xFE
HEADER_LEN_V2 = 10
HEADER_LEN_V1 = 6
SIGNATURE_LEN = 13
IFLAG_SIGNED = 0x01
#: Largest datagram the emulator sends: below MAVSDK's 2048-byte receive buffer and a 1500-byte MTU.
MAX_DATAGRAM = 1400

_crc_fast = getattr(mavlink, "mcrf4xx", None)


def crc16(data: bytes) -> int:
    """CRC-16/MCRF4XX (MAVLink's X.25) of ``data``, with pymavlink's implementation."""
    if _crc_fast is not None:
        return int(_crc_fast(data, 0xFFFF))
    return int(mavlink.x25crc(data).crc)


class MessageSpec:
    """How to pack one message type, taken from its pymavlink class.

    ``pack(*values)`` takes the fields in pymavlink's declaration order (the order of ``mav.<name>_encode``
    arguments and of ``cls.fieldnames``); array fields as sequences, char arrays as bytes.
    """

    __slots__ = ("_flat", "_wire_from_decl", "crc_extra", "id_bytes", "msg_id", "name", "struct")

    def __init__(self, cls: type) -> None:
        self.name: str = cls.msgname
        self.msg_id: int = cls.id
        self.crc_extra: int = cls.crc_extra
        self.struct: struct.Struct = cls.unpacker
        self.id_bytes = bytes((self.msg_id & 0xFF, (self.msg_id >> 8) & 0xFF, (self.msg_id >> 16) & 0xFF))
        decl = list(cls.fieldnames)
        wire = list(cls.ordered_fieldnames)
        types = dict(zip(decl, cls.fieldtypes, strict=True))
        lengths = dict(zip(wire, cls.array_lengths, strict=True))
        # For each wire-order field: its index in the declaration order, and whether it is a numeric array
        # that struct wants flattened (char arrays are one "Ns" item).
        self._wire_from_decl = tuple(decl.index(n) for n in wire)
        self._flat = tuple(lengths[n] > 0 and types[n] != "char" for n in wire)

    def pack(self, *values: Any) -> bytes:
        """The MAVLink 2 payload (trailing zero bytes trimmed, at least one byte kept)."""
        args: list[Any] = []
        for d, flat in zip(self._wire_from_decl, self._flat, strict=True):
            if flat:
                args.extend(values[d])
            else:
                args.append(values[d])
        return self.struct.pack(*args).rstrip(b"\x00") or b"\x00"


_SPECS: dict[str, MessageSpec] = {}


def spec(name: str) -> MessageSpec:
    """The (cached) MessageSpec of the message called ``name`` (e.g. ``"ATTITUDE"``)."""
    s = _SPECS.get(name)
    if s is None:
        cls = getattr(mavlink, f"MAVLink_{name.lower()}_message", None)
        if cls is None:
            raise KeyError(f"no MAVLink message {name!r} in pymavlink's common dialect")
        s = _SPECS[name] = MessageSpec(cls)
    return s


def frame(s: MessageSpec, payload: bytes, seq: int, sysid: int, compid: int) -> bytes:
    """A complete unsigned MAVLink 2 frame: header, payload, CRC (over header[1:] + payload + crc_extra)."""
    head = bytes((MAGIC_V2, len(payload), 0, 0, seq & 0xFF, sysid, compid)) + s.id_bytes
    body = head + payload
    crc = crc16(body[1:] + bytes((s.crc_extra,)))
    return body + bytes((crc & 0xFF, crc >> 8))


# --- incoming ------------------------------------------------------------------------------------------------

_SAT_ID = mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET
_SAT_CRC_EXTRA = mavlink.MAVLink_set_attitude_target_message.crc_extra
#: SET_ATTITUDE_TARGET payload with the thrust_body[3] extension (newer than pymavlink's common.xml copy).
SET_ATTITUDE_TARGET_EXT = struct.Struct("<I4fffffBBB3f")


class AttitudeTargetMessage:
    """A decoded SET_ATTITUDE_TARGET, the message an offboard controller streams at every control step.

    Decoded here rather than by pymavlink (which costs ~30 us and drops the thrust_body extension): the
    fields a pymavlink message has plus ``thrust_body`` (3,), and the same get_type/get_src* accessors.
    """

    __slots__ = ("_src", "body_pitch_rate", "body_roll_rate", "body_yaw_rate", "q", "target_component",
                 "target_system", "thrust", "thrust_body", "time_boot_ms", "type_mask")  # fmt: skip

    def __init__(self, payload: bytes, src_system: int, src_component: int) -> None:
        n = SET_ATTITUDE_TARGET_EXT.size
        v = SET_ATTITUDE_TARGET_EXT.unpack(payload[:n].ljust(n, b"\x00"))  # MAVLink 2 trims trailing zeros
        self.time_boot_ms = v[0]
        self.q = (v[1], v[2], v[3], v[4])
        self.body_roll_rate, self.body_pitch_rate, self.body_yaw_rate, self.thrust = v[5], v[6], v[7], v[8]
        self.target_system, self.target_component, self.type_mask = v[9], v[10], v[11]
        self.thrust_body = (v[12], v[13], v[14])
        self._src = (src_system, src_component)

    def get_type(self) -> str:
        return "SET_ATTITUDE_TARGET"

    def get_srcSystem(self) -> int:
        return self._src[0]

    def get_srcComponent(self) -> int:
        return self._src[1]


@dataclass
class RxStats:
    """What arrived and what was dropped, by reason (counters only grow)."""

    datagrams: int = 0
    bytes: int = 0
    frames_ok: int = 0
    garbage_bytes: int = 0  # bytes outside any frame (no magic where a frame should start)
    truncated: int = 0  # a frame whose announced length runs past the end of its datagram
    bad_crc: int = 0
    unknown_msgid: int = 0  # a frame with an id the dialect does not have (its CRC cannot be checked)
    bad_incompat: int = 0  # MAVLink 2 incompatibility flags other than "signed"
    invalid: int = 0  # pymavlink could not decode a frame that passed the checks above
    signed_unverified: int = 0  # signed frames accepted without a key (as PX4 without a signing key)
    last_error: str = ""

    def add(self, other: RxStats) -> None:
        for name in ("datagrams", "bytes", "frames_ok", "garbage_bytes", "truncated", "bad_crc",
                     "unknown_msgid", "bad_incompat", "invalid", "signed_unverified"):  # fmt: skip
            setattr(self, name, getattr(self, name) + getattr(other, name))

    @property
    def dropped_frames(self) -> int:
        return self.truncated + self.bad_crc + self.unknown_msgid + self.bad_incompat + self.invalid

    def as_dict(self) -> dict[str, int | str]:
        return {
            "datagrams": self.datagrams,
            "bytes": self.bytes,
            "frames_ok": self.frames_ok,
            "garbage_bytes": self.garbage_bytes,
            "truncated": self.truncated,
            "bad_crc": self.bad_crc,
            "unknown_msgid": self.unknown_msgid,
            "bad_incompat": self.bad_incompat,
            "invalid": self.invalid,
            "signed_unverified": self.signed_unverified,
            "last_error": self.last_error,
        }


class Decoder:
    """Frames and decodes datagrams into pymavlink messages (one per link: pymavlink keeps per-link state)."""

    def __init__(self) -> None:
        self._mav = mavlink.MAVLink(None)
        self._mav.robust_parsing = True
        self.stats = RxStats()

    def datagram(self, data: bytes) -> list[tuple[Any, bytes]]:
        """Every valid message in ``data`` as (pymavlink message, raw payload bytes as received)."""
        st = self.stats
        st.datagrams += 1
        st.bytes += len(data)
        out: list[tuple[Any, bytes]] = []
        n = len(data)
        p = 0
        while p < n:
            magic = data[p]
            if magic == MAGIC_V2:
                if n - p < HEADER_LEN_V2:
                    st.truncated += 1
                    st.last_error = "truncated MAVLink 2 header"
                    break
                plen = data[p + 1]
                incompat = data[p + 2]
                hlen = HEADER_LEN_V2
                total = hlen + plen + 2 + (SIGNATURE_LEN if incompat & IFLAG_SIGNED else 0)
                msg_id = data[p + 7] | (data[p + 8] << 8) | (data[p + 9] << 16)
            elif magic == MAGIC_V1:
                if n - p < HEADER_LEN_V1:
                    st.truncated += 1
                    st.last_error = "truncated MAVLink 1 header"
                    break
                plen = data[p + 1]
                incompat = 0
                hlen = HEADER_LEN_V1
                total = hlen + plen + 2
                msg_id = data[p + 5]
            else:
                st.garbage_bytes += 1
                p += 1
                continue
            if p + total > n:
                st.truncated += 1
                st.last_error = f"truncated frame (msg id {msg_id}): {n - p} of {total} bytes"
                break
            if incompat & ~IFLAG_SIGNED:
                st.bad_incompat += 1
                st.last_error = f"unknown incompat flags 0x{incompat:02x}"
                p += 1  # resynchronise on the next magic byte: this "frame" may be noise
                continue
            if msg_id not in mavlink.mavlink_map:
                st.unknown_msgid += 1
                st.last_error = f"unknown message id {msg_id}"
                p += total  # the CRC cannot be checked; skip what the header announced
                continue
            if msg_id == _SAT_ID and hlen == HEADER_LEN_V2 and not incompat & IFLAG_SIGNED:
                end = p + hlen + plen
                crc = crc16(bytes(data[p + 1 : end]) + bytes((_SAT_CRC_EXTRA,)))
                if crc != data[end] | (data[end + 1] << 8):
                    st.bad_crc += 1
                    st.last_error = f"invalid MAVLink CRC in msgID {msg_id}"
                    p += 1
                    continue
                st.frames_ok += 1
                body = bytes(data[p + hlen : end])
                out.append((AttitudeTargetMessage(body, data[p + 5], data[p + 6]), body))
                p += total
                continue
            fr = bytearray(data[p : p + total])
            try:
                msg = self._mav.decode(fr)
            except mavlink.MAVError as exc:
                text = str(exc)
                if "CRC" in text:
                    st.bad_crc += 1
                else:
                    st.invalid += 1
                st.last_error = text[:120]
                p += 1
                continue
            except Exception as exc:  # pymavlink may raise others on hostile bytes; never let them out
                st.invalid += 1
                st.last_error = f"{type(exc).__name__}: {exc}"[:120]
                p += 1
                continue
            if incompat & IFLAG_SIGNED:
                st.signed_unverified += 1
            st.frames_ok += 1
            out.append((msg, bytes(data[p + hlen : p + hlen + plen])))
            p += total
        return out
