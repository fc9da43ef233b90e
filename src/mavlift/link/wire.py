"""MAVLink 2 on the wire without pymavlink's per-message Python: fast packing, careful framing, fast decoding.

One copy for both ends: the bridge (``mavlift.link.transport``, ``mavlift.offboard.vehicle``) and the
bundled emulator (``sim_plant.wire``, which adds its own SET_ATTITUDE_TARGET decoder) import this module.

Outgoing: pymavlink's encoder builds a message object and computes the checksum per message, which at two
vehicles x PX4's stream rates x a 20x speed-up is most of a CPU. ``MessageSpec`` packs a payload straight
from pymavlink's own per-message ``struct`` and field order (so the format has one source: the MAVLink XML
that pymavlink was generated from), trims trailing zeros like every MAVLink 2 sender, and ``frame()`` adds a
header and the CRC-16/MCRF4XX with pymavlink's CRC (``fastcrc`` when present). A payload packed once can be
framed for several links: only the sequence number differs. Equality with pymavlink's bytes is tested.

Incoming: every UDP datagram is framed on its own (a truncated frame cannot swallow the next datagram),
frames are checked (magic, length, incompatibility flags, known id, CRC) and decoded either by a fast
decoder registered for that message id or by pymavlink's ``MAVLink.decode``; everything dropped is counted
by reason in ``RxStats``. A well-formed frame of an id the dialect lacks (PX4 streams messages newer than any
dialect pymavlink ships, e.g. ids 8, 380, 411) is counted as one *unknown* frame and skipped whole, apart
from corrupt input (``RxStats.corrupt_frames``): its CRC cannot be checked without its CRC_EXTRA, so its
framing is trusted only where it holds up (``_frames_whole``). ``MessageSpec.decode`` gives a ``FastMessage``
with the fields pymavlink would give (same names, same values and types) at a fraction of pymavlink's cost.
With a signing key (``Decoder.signing``, ``mavlift.link.signing``) every frame is also judged by its signature
before it is kept.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

# PX4 SITL speaks the "development" dialect (a superset of common.xml with the same CRC_EXTRA for every
# common message). pymavlink 2.4.50's development.py knows 7 more messages than its common.py, of PX4's
# newer ones CURRENT_MODE (436) but not 8, 380, 411 (measured: docs/conformance.md).
from pymavlink.dialects.v20 import development as mavlink

DIALECT = mavlink
MAGIC_V2 = 0xFD
MAGIC_V1 = 0xFE
HEADER_LEN_V2 = 10
HEADER_LEN_V1 = 6
SIGNATURE_LEN = 13
IFLAG_SIGNED = 0x01
#: Largest datagram the emulator sends: below MAVSDK's 2048-byte receive buffer and a 1500-byte MTU.
MAX_DATAGRAM = 1400

if TYPE_CHECKING:
    from mavlift.link.signing import Signing

_crc_fast = getattr(mavlink, "mcrf4xx", None)

# Field kinds in a decode plan.
_SCALAR, _ARRAY, _CHARS, _STR = 0, 1, 2, 3


def crc16(data: bytes) -> int:
    """CRC-16/MCRF4XX (MAVLink's X.25) of ``data``, with pymavlink's implementation."""
    if _crc_fast is not None:
        return int(_crc_fast(data, 0xFFFF))
    return int(mavlink.x25crc(data).crc)


class FastMessage:
    """A received message decoded by ``MessageSpec.decode``: pymavlink's field attributes and accessors.

    Only what the bridge reads from a pymavlink message is offered (fields, get_type, get_srcSystem,
    get_srcComponent, get_seq, get_msgbuf, to_dict), so code written against pymavlink takes either.
    """

    def __init__(self, name: str, fields: dict[str, Any], src_system: int, src_component: int, seq: int,
                 msgbuf: bytes) -> None:  # fmt: skip
        self.__dict__.update(fields)
        self._type = name
        self._src_system = src_system
        self._src_component = src_component
        self._seq = seq
        self._msgbuf = msgbuf
        self._fields = fields

    def get_type(self) -> str:
        return self._type

    def get_srcSystem(self) -> int:
        return self._src_system

    def get_srcComponent(self) -> int:
        return self._src_component

    def get_seq(self) -> int:
        return self._seq

    def get_msgbuf(self) -> bytes:
        return self._msgbuf

    def to_dict(self) -> dict[str, Any]:
        return {"mavpackettype": self._type, **self._fields}

    def __repr__(self) -> str:
        return f"{self._type} {self._fields}"


class MessageSpec:
    """How to pack and unpack one message type, taken from its pymavlink class.

    ``pack(*values)`` takes the fields in pymavlink's declaration order (the order of ``mav.<name>_encode``
    arguments and of ``cls.fieldnames``); array fields as sequences, char arrays as bytes.
    """

    __slots__ = ("_flat", "_plain", "_plan", "_wire_from_decl", "_wire_names", "crc_extra", "id_bytes", "msg_id",
                 "name", "struct")  # fmt: skip

    def __init__(self, cls: type) -> None:
        self.name: str = cls.msgname  # type: ignore[attr-defined]
        self.msg_id: int = cls.id  # type: ignore[attr-defined]
        self.crc_extra: int = cls.crc_extra  # type: ignore[attr-defined]
        self.struct: struct.Struct = cls.unpacker  # type: ignore[attr-defined]
        self.id_bytes = bytes((self.msg_id & 0xFF, (self.msg_id >> 8) & 0xFF, (self.msg_id >> 16) & 0xFF))
        decl = list(cls.fieldnames)  # type: ignore[attr-defined]
        wire = list(cls.ordered_fieldnames)  # type: ignore[attr-defined]
        types = dict(zip(decl, cls.fieldtypes, strict=True))  # type: ignore[attr-defined]
        lengths = dict(zip(wire, cls.array_lengths, strict=True))  # type: ignore[attr-defined]
        # For each wire-order field: its index in the declaration order, and whether it is a numeric array
        # that struct wants flattened (char arrays are one "Ns" item).
        self._wire_from_decl = tuple(decl.index(n) for n in wire)
        self._flat = tuple(lengths[n] > 0 and types[n] != "char" for n in wire)
        self._wire_names = tuple(wire)
        # Decoding: where each wire-order field starts in struct's flat tuple, how many items it spans, its kind.
        plan: list[tuple[str, int, int, int]] = []
        k = 0
        for n, flat in zip(wire, self._flat, strict=True):
            if flat:
                plan.append((n, k, lengths[n], _ARRAY))
                k += lengths[n]
            else:
                plan.append((n, k, 1, _CHARS if types[n] == "char" else _SCALAR))
                k += 1
        # pymavlink's message classes turn some char arrays into str (up to the first NUL) and leave others
        # bytes: ask the class itself, once, so a decoded field has the type pymavlink's would have.
        sample = cls(*(b"" if types[n] == "char" else [0] * lengths[n] if lengths[n] > 0 else 0 for n in decl))
        self._plan = tuple(
            (n, k0, c, _STR if kind == _CHARS and isinstance(getattr(sample, n), str) else kind)
            for n, k0, c, kind in plan
        )
        self._plain = all(kind == _SCALAR for _, _, _, kind in plan)

    def pack(self, *values: Any) -> bytes:
        """The MAVLink 2 payload (trailing zero bytes trimmed, at least one byte kept)."""
        args: list[Any] = []
        for d, flat in zip(self._wire_from_decl, self._flat, strict=True):
            if flat:
                args.extend(values[d])
            else:
                args.append(values[d])
        return self.struct.pack(*args).rstrip(b"\x00") or b"\x00"

    def unpack(self, payload: bytes) -> dict[str, Any]:
        """The fields of a payload as pymavlink's decoder gives them (zero-extended, extra bytes ignored).

        Numeric arrays come as lists; char arrays as the message class has them: str up to the first NUL where
        pymavlink converts, else bytes without trailing NULs (as ``MAVLink.decode`` leaves them).
        """
        n = self.struct.size
        if len(payload) != n:
            payload = payload[:n].ljust(n, b"\x00")  # MAVLink 2 trims trailing zeros; newer senders add fields
        v = self.struct.unpack(payload)
        if self._plain:
            return dict(zip(self._wire_names, v, strict=True))
        out: dict[str, Any] = {}
        for name, start, count, kind in self._plan:
            if kind == _SCALAR:
                out[name] = v[start]
            elif kind == _ARRAY:
                out[name] = list(v[start : start + count])
            elif kind == _CHARS:
                out[name] = v[start].rstrip(b"\x00")
            else:
                out[name] = v[start].split(b"\x00", 1)[0].decode("ascii", errors="replace")
        return out

    def decode(self, payload: bytes, src_system: int, src_component: int, seq: int, msgbuf: bytes) -> FastMessage:
        """A ``FastMessage`` of this type from its (CRC-checked) payload; ``msgbuf`` is the whole frame."""
        return FastMessage(self.name, self.unpack(payload), src_system, src_component, seq, msgbuf)


_SPECS: dict[str, MessageSpec] = {}


def spec(name: str) -> MessageSpec:
    """The (cached) MessageSpec of the message called ``name`` (e.g. ``"ATTITUDE"``)."""
    s = _SPECS.get(name)
    if s is None:
        cls = getattr(mavlink, f"MAVLink_{name.lower()}_message", None)
        if cls is None:
            raise KeyError(f"no MAVLink message {name!r} in pymavlink's {mavlink.__name__.rsplit('.', 1)[-1]} dialect")
        s = _SPECS[name] = MessageSpec(cls)
    return s


def frame(s: MessageSpec, payload: bytes, seq: int, sysid: int, compid: int, incompat: int = 0) -> bytes:
    """A complete MAVLink 2 frame: header, payload, CRC (over header[1:] + payload + crc_extra). Unsigned, or
    with ``incompat = IFLAG_SIGNED`` the part of a signed frame before its signature (``link.signing``)."""
    head = bytes((MAGIC_V2, len(payload), incompat, 0, seq & 0xFF, sysid, compid)) + s.id_bytes
    body = head + payload
    crc = crc16(body[1:] + bytes((s.crc_extra,)))
    return body + bytes((crc & 0xFF, crc >> 8))


# --- incoming ------------------------------------------------------------------------------------------------

#: A fast decoder for one message id: (payload, src_system, src_component, seq, whole frame) -> message.
FastDecoder = Callable[[bytes, int, int, int, bytes], Any]


@dataclass
class RxStats:
    """What arrived and what was dropped, by reason (counters only grow)."""

    datagrams: int = 0
    bytes: int = 0
    frames_ok: int = 0
    garbage_bytes: int = 0  # bytes outside any frame (no magic where a frame should start)
    truncated: int = 0  # a frame whose announced length runs past the end of its datagram
    bad_crc: int = 0
    unknown_msgid: int = 0  # a well-formed frame of an id the dialect lacks (skipped whole; not corrupt)
    unframed_msgid: int = 0  # an unknown id whose framing does not hold up (e.g. a corrupted id): corrupt
    bad_incompat: int = 0  # MAVLink 2 incompatibility flags other than "signed"
    invalid: int = 0  # pymavlink could not decode a frame that passed the checks above
    signed_unverified: int = 0  # signed frames accepted without a key (as PX4 without a signing key)
    signature_rejected: int = 0  # refused by signing (unsigned, bad signature, replay; see Signing.stats)
    last_error: str = ""

    def add(self, other: RxStats) -> None:
        for name in ("datagrams", "bytes", "frames_ok", "garbage_bytes", "truncated", "bad_crc",
                     "unknown_msgid", "unframed_msgid", "bad_incompat", "invalid", "signed_unverified",
                     "signature_rejected"):  # fmt: skip
            setattr(self, name, getattr(self, name) + getattr(other, name))

    @property
    def corrupt_frames(self) -> int:
        """Frames that are broken (bad CRC, truncated, bad flags, undecodable, unknown id that does not frame)."""
        return self.truncated + self.bad_crc + self.unframed_msgid + self.bad_incompat + self.invalid

    @property
    def dropped_frames(self) -> int:
        """Every frame not delivered: corrupt, of unknown id, or refused by signing."""
        return self.corrupt_frames + self.unknown_msgid + self.signature_rejected

    def as_dict(self) -> dict[str, int | str]:
        return {
            "datagrams": self.datagrams,
            "bytes": self.bytes,
            "frames_ok": self.frames_ok,
            "garbage_bytes": self.garbage_bytes,
            "truncated": self.truncated,
            "bad_crc": self.bad_crc,
            "unknown_msgid": self.unknown_msgid,
            "unframed_msgid": self.unframed_msgid,
            "bad_incompat": self.bad_incompat,
            "invalid": self.invalid,
            "signed_unverified": self.signed_unverified,
            "signature_rejected": self.signature_rejected,
            "last_error": self.last_error,
        }


def fast_decoders(names: tuple[str, ...] | list[str]) -> dict[int, tuple[int, FastDecoder]]:
    """The ``Decoder(fast=...)`` table that decodes the messages ``names`` with their ``MessageSpec``."""
    out: dict[int, tuple[int, FastDecoder]] = {}
    for name in names:
        s = spec(name)
        out[s.msg_id] = (s.crc_extra, s.decode)
    return out


def _frame_total(data: bytes, p: int, n: int) -> tuple[int, int] | None:
    """(total length, msg id) of the frame whose header starts at ``p``, if it has a known MAVLink magic, fits
    in the datagram and has no unknown incompatibility flag; else None."""
    magic = data[p]
    if magic == MAGIC_V2:
        if n - p < HEADER_LEN_V2 or data[p + 2] & ~IFLAG_SIGNED:
            return None
        total = HEADER_LEN_V2 + data[p + 1] + 2 + (SIGNATURE_LEN if data[p + 2] & IFLAG_SIGNED else 0)
        msg_id = data[p + 7] | (data[p + 8] << 8) | (data[p + 9] << 16)
    elif magic == MAGIC_V1:
        if n - p < HEADER_LEN_V1:
            return None
        total = HEADER_LEN_V1 + data[p + 1] + 2
        msg_id = data[p + 5]
    else:
        return None
    return (total, msg_id) if p + total <= n else None


def _valid_known_frame(data: bytes, p: int, n: int) -> bool:
    """Whether a frame of a known id with a correct CRC starts at ``p``."""
    fr = _frame_total(data, p, n)
    if fr is None:
        return False
    _, msg_id = fr
    cls = mavlink.mavlink_map.get(msg_id)
    if cls is None:
        return False
    hlen = HEADER_LEN_V2 if data[p] == MAGIC_V2 else HEADER_LEN_V1
    end = p + hlen + data[p + 1]
    return crc16(bytes(data[p + 1 : end]) + bytes((cls.crc_extra,))) == data[end] | (data[end + 1] << 8)


def _frames_whole(data: bytes, p: int, end: int, n: int) -> bool:
    """Whether the frame of unknown id at ``p`` (announced to end at ``end``) can be skipped whole.

    Its CRC cannot be checked, so its length is trusted only if it frames: it ends at the end of the datagram
    or where another frame begins (a magic byte), and no valid frame of a known id starts inside it (which a
    wrong length would swallow). A PX4 datagram is frames back to back, so PX4's unknown messages pass; a
    corrupted length or a stray magic byte in noise rarely does, and then costs no valid frame.
    """
    if end < n and data[end] not in (MAGIC_V2, MAGIC_V1):
        return False
    q = p + 1
    while True:
        k2, k1 = data.find(MAGIC_V2, q, end), data.find(MAGIC_V1, q, end)
        k = k2 if k1 < 0 else k1 if k2 < 0 else min(k1, k2)
        if k < 0:
            return True
        if _valid_known_frame(data, k, n):
            return False
        q = k + 1


class Decoder:
    """Frames and decodes datagrams into messages (one per link: pymavlink keeps per-link state).

    ``fast`` maps a message id to (crc_extra, decoder): MAVLink 2 frames of those ids are CRC-checked here and
    handed to the decoder; every other frame goes through pymavlink's ``MAVLink.decode``. ``signing``, when
    set (``mavlift.link.signing``), judges every CRC-checked frame before it is returned (on the fast path,
    before it is decoded).
    """

    def __init__(self, fast: Mapping[int, tuple[int, FastDecoder]] | None = None,
                 mav: Any = None) -> None:  # fmt: skip
        if mav is None:
            mav = mavlink.MAVLink(None)
            mav.robust_parsing = True
        self._mav = mav
        self._fast: Mapping[int, tuple[int, FastDecoder]] = fast or {}
        self.stats = RxStats()
        self.signing: Signing | None = None

    def _refused(self, why: str, msg_id: int) -> None:
        self.stats.signature_rejected += 1
        self.stats.last_error = f"signing: {why} (msg id {msg_id})"

    def datagram(self, data: bytes) -> list[tuple[Any, bytes]]:
        """Every valid message in ``data`` as (message, raw payload bytes as received)."""
        st = self.stats
        st.datagrams += 1
        st.bytes += len(data)
        out: list[tuple[Any, bytes]] = []
        n = len(data)
        p = 0
        fast = self._fast
        sig = self.signing
        while p < n:
            magic = data[p]
            if magic == MAGIC_V2:
                if n - p < HEADER_LEN_V2:
                    st.truncated += 1
                    st.last_error = "truncated MAVLink 2 header"
                    p += 1
                    continue
                plen = data[p + 1]
                incompat = data[p + 2]
                hlen = HEADER_LEN_V2
                total = hlen + plen + 2 + (SIGNATURE_LEN if incompat & IFLAG_SIGNED else 0)
                msg_id = data[p + 7] | (data[p + 8] << 8) | (data[p + 9] << 16)
            elif magic == MAGIC_V1:
                if n - p < HEADER_LEN_V1:
                    st.truncated += 1
                    st.last_error = "truncated MAVLink 1 header"
                    p += 1
                    continue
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
                # Resynchronise rather than stop: a stray magic byte announcing more than the datagram holds
                # must not hide (uncounted) the valid frames after it. Regression: it once did.
                st.truncated += 1
                st.last_error = f"truncated frame (msg id {msg_id}): {n - p} of {total} bytes"
                p += 1
                continue
            if incompat & ~IFLAG_SIGNED:
                st.bad_incompat += 1
                st.last_error = f"unknown incompat flags 0x{incompat:02x}"
                p += 1  # resynchronise on the next magic byte: this "frame" may be noise
                continue
            if msg_id not in mavlink.mavlink_map:
                if _frames_whole(data, p, p + total, n):
                    st.unknown_msgid += 1
                    st.last_error = f"unknown message id {msg_id}"
                    p += total
                    continue
                # Its framing does not hold up: skipping what the header announced once hid the valid frames
                # after a corrupted id, uncounted. Count it as corrupt and resynchronise instead.
                st.unframed_msgid += 1
                st.last_error = f"unknown message id {msg_id} in a broken frame"
                p += 1
                continue
            entry = fast.get(msg_id)
            if entry is not None and hlen == HEADER_LEN_V2:
                end = p + hlen + plen
                crc = crc16(bytes(data[p + 1 : end]) + bytes((entry[0],)))
                if crc != data[end] | (data[end + 1] << 8):
                    st.bad_crc += 1
                    st.last_error = f"invalid MAVLink CRC in msgID {msg_id}"
                    p += 1
                    continue
                if sig is not None:
                    why = sig.check(data, p, end + 2, incompat, msg_id, data[p + 5], data[p + 6])
                    if why is not None:
                        self._refused(why, msg_id)
                        p += total
                        continue
                elif incompat:
                    st.signed_unverified += 1
                st.frames_ok += 1
                body = bytes(data[p + hlen : end])
                out.append((entry[1](body, data[p + 5], data[p + 6], data[p + 4], bytes(data[p : p + total])), body))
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
            if sig is not None:
                if hlen == HEADER_LEN_V2:
                    why = sig.check(data, p, p + hlen + plen + 2, incompat, msg_id, data[p + 5], data[p + 6])
                else:
                    why = sig.check(data, p, p + hlen + plen + 2, 0, msg_id, data[p + 3], data[p + 4])
                if why is not None:
                    self._refused(why, msg_id)
                    p += total
                    continue
            elif incompat & IFLAG_SIGNED:
                st.signed_unverified += 1
            st.frames_ok += 1
            out.append((msg, bytes(data[p + hlen : p + hlen + plen])))
            p += total
        return out
