"""MAVLink 2 message signing: the one implementation the bridge and the bundled emulator share.

A signed frame (MAVLink 2 guide, "Message signing") has incompatibility flag 0x01 set (so it is inside the
CRC) and 13 bytes after the CRC: ``link_id`` (1), ``timestamp`` (6, little-endian, 10 us units since
2015-01-01 00:00 UTC) and ``signature`` (6): the first 48 bits of SHA-256(key || header || payload || CRC ||
link_id || timestamp). Equality with pymavlink's ``MAVLink.signing`` is tested both ways.

Acceptance (as PX4's ``MavlinkSignControl`` and the MAVLink C library): once a key is set, a frame is taken
if it carries a good signature and its timestamp is newer than the last one seen on its stream
(link_id, sysid, compid); a stream seen for the first time may be at most one minute behind the local
timestamp. Unsigned or badly signed frames are taken only for the messages PX4 allows unsigned
(``UNSIGNED_ALLOWED``). Unlike pymavlink (which records a stream's timestamp before it checks the
signature), a frame moves a stream's timestamp only once its signature is good, so a forged frame cannot
lock a real sender out.

Key files (``mavlift keygen``): 64 hexadecimal digits (32 bytes) on one line, mode 0600. The key is kept in
objects whose ``repr`` does not show it; nothing here logs it.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import secrets
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from mavlift.errors import MavliftError
from mavlift.link.wire import HEADER_LEN_V1, HEADER_LEN_V2, IFLAG_SIGNED, MAGIC_V2, SIGNATURE_LEN, MessageSpec, crc16
from mavlift.link.wire import frame as wire_frame

KEY_LEN = 32
#: 2015-01-01 00:00:00 UTC, the signing timestamp's epoch [unix s].
EPOCH_UNIX_S = 1420070400
#: Timestamp units per second (10 us).
TICKS_PER_S = 100_000
#: How far behind the local timestamp a new stream may start: one minute (MAVLink guide; pymavlink).
NEW_STREAM_WINDOW = 60 * TICKS_PER_S
#: Accepted without a (good) signature: PX4's allowlist (``mavlink_sign_control.cpp``, docs
#: "Unsigned Message Allowlist"): HEARTBEAT, RADIO_STATUS, ADSB_VEHICLE, COLLISION.
UNSIGNED_ALLOWED = frozenset({0, 109, 246, 247})

# Why a frame was refused (the keys of SigningStats' counters).
UNSIGNED = "unsigned"
BAD_SIGNATURE = "bad_signature"
REPLAY = "replay"


class SigningKeyError(MavliftError, ValueError):
    """A key file is missing, unreadable or malformed; one line naming the file."""


def new_key() -> bytes:
    """A fresh random 32-byte key (from the OS's CSPRNG)."""
    return secrets.token_bytes(KEY_LEN)


def parse_key(text: str, where: str) -> bytes:
    """The key in a key file's text (64 hex digits, surrounding whitespace ignored)."""
    s = text.strip()
    if len(s) != 2 * KEY_LEN:
        raise SigningKeyError(f"{where}: a signing key file holds 64 hex digits (32 bytes), found {len(s)} characters")
    try:
        key = bytes.fromhex(s)
    except ValueError:
        raise SigningKeyError(f"{where}: a signing key file holds 64 hex digits, found other characters") from None
    if not any(key):
        # PX4 treats an all-zero key (and zero timestamp) as "signing disabled".
        raise SigningKeyError(f"{where}: the all-zero key means 'no signing'; make a key with mavlift keygen")
    return key


def read_key_file(path: str | Path) -> bytes:
    """Read and validate a key file; raises SigningKeyError (one line)."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise SigningKeyError(f"{p}: cannot read signing key: {exc.strerror or exc}") from None
    try:
        text = raw.decode("ascii")
    except UnicodeDecodeError:
        raise SigningKeyError(f"{p}: a signing key file holds 64 hex digits, found binary data") from None
    return parse_key(text, str(p))


def write_key_file(path: str | Path, key: bytes, *, force: bool = False) -> None:
    """Write ``key`` as a key file readable by its owner only (0600); refuses to replace a file unless ``force``."""
    if len(key) != KEY_LEN:
        raise SigningKeyError(f"{path}: a signing key is {KEY_LEN} bytes, got {len(key)}")
    p = Path(path)
    flags = os.O_WRONLY | os.O_CREAT | (os.O_TRUNC if force else os.O_EXCL)
    try:
        fd = os.open(p, flags, 0o600)
    except FileExistsError:
        raise SigningKeyError(f"{p}: exists; add --force to replace it") from None
    except OSError as exc:
        raise SigningKeyError(f"{p}: cannot write: {exc.strerror or exc}") from None
    try:
        os.fchmod(fd, 0o600)  # O_CREAT's mode does not apply to a file that already existed (--force)
        os.write(fd, (key.hex() + "\n").encode("ascii"))
    finally:
        os.close(fd)


def wall_clock() -> Callable[[], int]:
    """A signing clock: 10 us ticks since 2015-01-01, read from the wall clock once and then advanced by the
    monotonic clock, so a wall-clock step cannot move it backwards."""
    base = int((time.time() - EPOCH_UNIX_S) * TICKS_PER_S)
    m0 = time.monotonic()
    return lambda: base + int((time.monotonic() - m0) * TICKS_PER_S)


@dataclass
class SigningStats:
    """What signing did at one end (counters only grow)."""

    signed_sent: int = 0
    accepted_signed: int = 0
    accepted_unsigned: int = 0  # allowlisted messages without a good signature
    rejected_unsigned: int = 0
    rejected_bad_signature: int = 0
    rejected_replay: int = 0  # timestamp not newer than its stream's, or a new stream too far behind

    @property
    def rejected(self) -> int:
        return self.rejected_unsigned + self.rejected_bad_signature + self.rejected_replay

    def as_dict(self) -> dict[str, int]:
        return {
            "signed_sent": self.signed_sent,
            "accepted_signed": self.accepted_signed,
            "accepted_unsigned": self.accepted_unsigned,
            "rejected_unsigned": self.rejected_unsigned,
            "rejected_bad_signature": self.rejected_bad_signature,
            "rejected_replay": self.rejected_replay,
        }


class Signing:
    """One key in use at one end: signs what it sends, judges what it receives.

    ``timestamp`` is the local signing timestamp: the last one sent or accepted (MAVLink C library rule: a
    newer accepted timestamp moves it forward). Each frame sent takes ``max(timestamp + 1, clock())``.
    ``streams`` maps (link_id, sysid, compid) to the newest timestamp accepted from it.
    """

    __slots__ = ("_clock", "_key", "allow_unsigned", "link_id", "stats", "streams", "timestamp")

    def __init__(self, key: bytes, *, link_id: int = 0, clock: Callable[[], int] | None = None,
                 initial_timestamp: int = 0, allow_unsigned: frozenset[int] = UNSIGNED_ALLOWED,
                 stats: SigningStats | None = None) -> None:  # fmt: skip
        if len(key) != KEY_LEN:
            raise SigningKeyError(f"a signing key is {KEY_LEN} bytes, got {len(key)}")
        if not 0 <= link_id <= 255:
            raise ValueError(f"signing link_id must be 0..255, got {link_id}")
        self._key = bytes(key)
        self.link_id = link_id
        self._clock = clock or wall_clock()
        self.timestamp = max(int(initial_timestamp), 0)
        self.allow_unsigned = allow_unsigned
        self.stats = stats if stats is not None else SigningStats()
        self.streams: dict[tuple[int, int, int], int] = {}

    def __repr__(self) -> str:  # never the key
        return f"Signing(link_id={self.link_id}, timestamp={self.timestamp}, streams={len(self.streams)})"

    def next_timestamp(self) -> int:
        ts = max(self.timestamp + 1, self._clock())
        self.timestamp = ts
        return ts

    def _tail(self, signed_body: bytes, link_id: int) -> bytes:
        # signed_body: header (flag set) + payload + CRC; the 13-byte signature block that follows it.
        block = bytes((link_id,)) + self.next_timestamp().to_bytes(6, "little")
        self.stats.signed_sent += 1
        return block + hashlib.sha256(self._key + signed_body + block).digest()[:6]

    def frame(self, s: MessageSpec, payload: bytes, seq: int, sysid: int, compid: int,
              link_id: int | None = None) -> bytes:  # fmt: skip
        """A signed MAVLink 2 frame of a payload packed by ``s.pack`` (``wire.frame`` with the flag and tail)."""
        body = wire_frame(s, payload, seq, sysid, compid, IFLAG_SIGNED)
        return body + self._tail(body, self.link_id if link_id is None else link_id)

    def sign(self, frame: bytes, crc_extra: int) -> bytes:
        """Sign an unsigned MAVLink 2 frame (e.g. from pymavlink's ``msg.pack``): set the flag, redo the CRC."""
        if frame[0] != MAGIC_V2:
            raise ValueError("only MAVLink 2 frames can be signed")
        plen = frame[1]
        end = HEADER_LEN_V2 + plen
        head = bytearray(frame[:end])
        head[2] |= IFLAG_SIGNED
        crc = crc16(bytes(head[1:]) + bytes((crc_extra,)))
        body = bytes(head) + bytes((crc & 0xFF, crc >> 8))
        return body + self._tail(body, self.link_id)

    def check(self, data: bytes, p: int, end: int, incompat: int, msg_id: int, sysid: int, compid: int) -> str | None:
        """Judge the CRC-checked frame starting at ``data[p]`` whose CRC ends at ``data[end]``: None to accept
        it, else why not (UNSIGNED, BAD_SIGNATURE, REPLAY). Counts the verdict in ``stats``."""
        st = self.stats
        why: str | None = UNSIGNED
        if incompat & IFLAG_SIGNED:
            why = self._verify(data, p, end, sysid, compid)
            if why is None:
                st.accepted_signed += 1
                return None
        if msg_id in self.allow_unsigned:
            st.accepted_unsigned += 1
            return None
        if why == UNSIGNED:
            st.rejected_unsigned += 1
        elif why == BAD_SIGNATURE:
            st.rejected_bad_signature += 1
        else:
            st.rejected_replay += 1
        return why

    def _verify(self, data: bytes, p: int, end: int, sysid: int, compid: int) -> str | None:
        if len(data) < end + SIGNATURE_LEN:
            return BAD_SIGNATURE
        link_id = data[end]
        ts = int.from_bytes(data[end + 1 : end + 7], "little")
        digest = hashlib.sha256(self._key + bytes(data[p : end + 7])).digest()[:6]
        if not hmac.compare_digest(digest, bytes(data[end + 7 : end + 13])):
            return BAD_SIGNATURE
        key = (link_id, sysid, compid)
        last = self.streams.get(key)
        if last is not None:
            if ts <= last:
                return REPLAY
        elif ts + NEW_STREAM_WINDOW < max(self.timestamp, self._clock()):
            return REPLAY
        self.streams[key] = ts
        if ts > self.timestamp:
            self.timestamp = ts
        return None

    def check_frame(self, frame: bytes) -> str | None:
        """``check`` for one whole frame (MAVLink 1 or 2, CRC already checked), as stream parsers give them."""
        if frame[0] == MAGIC_V2:
            end = HEADER_LEN_V2 + frame[1] + 2
            msg_id = frame[7] | (frame[8] << 8) | (frame[9] << 16)
            return self.check(frame, 0, end, frame[2], msg_id, frame[5], frame[6])
        return self.check(frame, 0, HEADER_LEN_V1 + frame[1] + 2, 0, frame[5], frame[3], frame[4])
