"""Honest link counters (issue 10.6): a well-formed frame of an id the dialect lacks (PX4 streams several newer
than any dialect pymavlink ships: ids 8, 380, 410, 411 seen) is one *unknown* frame, skipped whole, and never
"bad"; corrupt input (bad CRC, truncated, bad flags, garbage bytes, an unknown id that does not frame) is.

The unknown frames are built by hand with MAVLink's real layout: header, payload, CRC-16/MCRF4XX over
header[1:] + payload + a CRC_EXTRA byte (which a receiver without the message's definition cannot know).
"""

from __future__ import annotations

import re
import socket
import subprocess
import sys
import threading
import time

from mavlift.link import wire
from mavlift.link.transport import MavlinkLink
from sim_plant import wire as sim_wire

mavlink = wire.DIALECT


def _unknown_v2(msg_id: int, payload: bytes, *, crc_extra: int = 0x5A, seq: int = 3, signed: bool = False) -> bytes:
    """A MAVLink 2 frame of ``msg_id`` (not in the dialect) with a correct CRC for ``crc_extra``."""
    assert msg_id not in mavlink.mavlink_map
    head = bytes((0xFD, len(payload), 0x01 if signed else 0, 0, seq, 1, 1, msg_id & 0xFF, (msg_id >> 8) & 0xFF,
                  msg_id >> 16))  # fmt: skip
    crc = wire.crc16(head[1:] + payload + bytes((crc_extra,)))
    sig = bytes(13) if signed else b""  # link id, 48-bit timestamp, 6 bytes of SHA-256: opaque to a keyless reader
    return head + payload + bytes((crc & 0xFF, crc >> 8)) + sig


def _unknown_v1(msg_id: int, payload: bytes, *, crc_extra: int = 0x21) -> bytes:
    assert msg_id not in mavlink.mavlink_map
    head = bytes((0xFE, len(payload), 0, 1, 1, msg_id))
    crc = wire.crc16(head[1:] + payload + bytes((crc_extra,)))
    return head + payload + bytes((crc & 0xFF, crc >> 8))


def _known(mav: mavlink.MAVLink, kind: str) -> bytes:
    if kind == "hb":
        return mavlink.MAVLink_heartbeat_message(2, 12, 81, 0, 3, 3).pack(mav)
    return mavlink.MAVLink_ping_message(123, 4, 0, 0).pack(mav)


def _decoders() -> list[wire.Decoder]:
    """The bridge's (fast path for its telemetry), pymavlink's path alone, and the emulator's."""
    from mavlift.link.transport import FAST_MESSAGES

    return [wire.Decoder(fast=wire.fast_decoders(FAST_MESSAGES)), wire.Decoder(), sim_wire.Decoder()]


def test_the_dialect_is_pymavlinks_newest_that_px4_uses_and_knows_current_mode() -> None:
    # development.xml (what PX4 SITL speaks) is a superset of common.xml with the same CRC_EXTRA per message.
    from pymavlink.dialects.v20 import common

    assert mavlink.__name__.endswith(".development")
    assert all(mavlink.mavlink_map[i].crc_extra == c.crc_extra for i, c in common.mavlink_map.items())
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    fr = mavlink.MAVLink_current_mode_message(0, 393216, 393216).pack(mav)  # id 436, which PX4 streams
    for d in _decoders():
        [(m, _)] = d.datagram(fr)
        assert m.get_type() == "CURRENT_MODE" and m.custom_mode == 393216
        assert d.stats.unknown_msgid == 0


def test_a_valid_frame_of_unknown_id_is_one_unknown_frame_and_nothing_bad() -> None:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    hb, ping = _known(mav, "hb"), _known(mav, "ping")
    # A PX4-like datagram: frames back to back, unknown ones between and at the end (ids PX4 sends).
    datagram = (hb + _unknown_v2(380, bytes(range(20))) + ping + _unknown_v2(8, b"\xfd\xfe\x00\x07")
                + _unknown_v1(8, b"\x01\x02\x03") + hb + _unknown_v2(411, b"\x09" * 6, signed=True)
                + _unknown_v2(410, bytes(range(200, 255))))  # fmt: skip
    for d in _decoders():
        out = d.datagram(datagram)
        assert [m.get_type() for m, _ in out] == ["HEARTBEAT", "PING", "HEARTBEAT"]
        s = d.stats
        assert s.unknown_msgid == 5
        assert s.corrupt_frames == 0 and s.garbage_bytes == 0
        assert s.frames_ok == 3 and s.dropped_frames == 5


def test_corrupt_frames_are_counted_apart_from_unknown_ones() -> None:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    hb = _known(mav, "hb")
    bad_crc = bytearray(_known(mav, "ping"))
    bad_crc[-1] ^= 0x40
    flags = bytearray(_known(mav, "ping"))
    flags[2] = 0x04  # an incompatibility flag nobody defined
    unknown = _unknown_v2(380, b"\x11" * 8)
    for d in _decoders():
        out = d.datagram(b"\x00\x13\x37" + hb + bytes(bad_crc) + unknown + bytes(flags) + hb + hb[:-5])
        assert [m.get_type() for m, _ in out] == ["HEARTBEAT", "HEARTBEAT"]
        s = d.stats
        assert s.bad_crc == 1 and s.bad_incompat == 1 and s.truncated >= 1 and s.garbage_bytes >= 3
        assert s.unknown_msgid == 1 and s.unframed_msgid == 0
        assert s.corrupt_frames == s.bad_crc + s.bad_incompat + s.truncated + s.invalid


def test_an_unknown_id_whose_length_would_swallow_a_valid_frame_is_corrupt_and_the_frame_arrives() -> None:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    hb = _known(mav, "hb")
    unknown = bytearray(_unknown_v2(380, b"\x22" * 4))
    # Its length byte grown so that it ends exactly where the datagram does: a heartbeat inside it.
    unknown[1] = 4 + len(hb)
    ping = _known(mav, "ping")
    for d in _decoders():
        out = d.datagram(bytes(unknown) + hb)
        assert [m.get_type() for m, _ in out] == ["HEARTBEAT"]
        assert d.stats.unframed_msgid == 1 and d.stats.unknown_msgid == 0
    # Its length shrunk so that it ends mid-frame (no magic byte there): corrupt, and the next frame arrives.
    short = bytearray(_unknown_v2(380, b"\x22" * 4))
    short[1] = 2
    for d in _decoders():
        out = d.datagram(bytes(short) + ping)
        assert [m.get_type() for m, _ in out] == ["PING"]
        assert d.stats.unframed_msgid == 1 and d.stats.unknown_msgid == 0 and d.stats.corrupt_frames >= 1


def test_the_links_counters_over_udp_say_unknown_not_bad() -> None:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        tx.bind(("127.0.0.1", 0))
        port = tx.getsockname()[1]
        with MavlinkLink(f"udpout://127.0.0.1:{port}") as link:
            link.send(mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3))  # so the vehicle side learns us
            _, addr = tx.recvfrom(2048)
            for k in range(10):
                tx.sendto(_known(mav, "hb") + _unknown_v2(380 + k % 2 * 31, bytes(12)) + _known(mav, "ping"), addr)
            tx.sendto(b"\xfd\x09\x00garbage", addr)
            got: list[object] = []
            deadline = time.monotonic() + 30.0
            while len(got) < 20 and time.monotonic() < deadline:
                link.wait_readable(0.05)
                got += link.poll()
            time.sleep(0.05)
            got += link.poll()
            assert len(got) == 20
            assert link.stats.rx_unknown == 10
            assert 1 <= link.stats.rx_bad <= len(b"\xfd\x09\x00garbage")
            assert vars(link.stats)["rx_unknown"] == 10  # what summary.json's "links" records


def test_the_status_line_shows_unknown_frames_apart_from_bad_ones() -> None:
    # A stand-in vehicle on a real socket: it answers whoever talks first (as PX4 does) with HEARTBEATs, each
    # followed by a frame of an id newer than the dialect, plus one 3-byte garbage datagram at the start.
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    hb = mavlink.MAVLink_heartbeat_message(2, 12, 29, 50593792, 3, 3).pack(mav)
    stop = threading.Event()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.05)
    port = sock.getsockname()[1]

    def vehicle() -> None:
        peer = None
        while not stop.is_set():
            try:
                _, peer = sock.recvfrom(2048)
                sock.sendto(b"xyz", peer)
                break
            except TimeoutError:
                continue
        while not stop.is_set():
            sock.sendto(hb + _unknown_v2(380, bytes(range(16))), peer)
            time.sleep(0.05)

    t = threading.Thread(target=vehicle, daemon=True)
    t.start()
    try:
        r = subprocess.run([sys.executable, "-m", "mavlift", "status", "--url", f"udpout://127.0.0.1:{port}",
                            "--sysid", "1"], capture_output=True, text=True, timeout=60)  # fmt: skip
    finally:
        stop.set()
        t.join(2.0)
        sock.close()
    assert r.returncode == 0, r.stderr
    line = r.stdout.strip().splitlines()[-1]
    m = re.search(r"link \d+ msg/s, (\d+) bad, (\d+) unknown", line)
    assert m is not None, line
    assert int(m.group(1)) == 3  # the garbage datagram's bytes
    assert int(m.group(2)) >= 10  # one per HEARTBEAT: ~20 a second
