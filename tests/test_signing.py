"""MAVLink 2 signing (``mavlift.link.signing``) against pymavlink's own implementation, the acceptance rules
(allowlist, bad signature, replay, stale new stream), key files, ``mavlift keygen`` and the bridge's link."""

from __future__ import annotations

import os
import stat
import subprocess
import time
from pathlib import Path

import pytest
from cli_inprocess import mavlift_in_process
from pymavlink.dialects.v20 import common as mavlink

from mavlift.backends.emulator_process import open_link_pair
from mavlift.config import ConfigError, load_mission
from mavlift.link import wire
from mavlift.link.signing import (
    BAD_SIGNATURE,
    NEW_STREAM_WINDOW,
    REPLAY,
    UNSIGNED,
    Signing,
    SigningKeyError,
    new_key,
    read_key_file,
    wall_clock,
    write_key_file,
)
from mavlift.link.transport import MavlinkLink

KEY = bytes(range(1, 33))


def _pymav(key: bytes | None, *, link_id: int = 0, timestamp: int = 0, sysid: int = 245) -> mavlink.MAVLink:
    m = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=190)
    m.robust_parsing = True
    if key is not None:
        m.signing.secret_key = key
        m.signing.sign_outgoing = True
        m.signing.link_id = link_id
        m.signing.timestamp = timestamp
    return m


def _fixed_clock(ts: int) -> Signing:
    return Signing(KEY, link_id=3, clock=lambda: ts)


def _decoder(s: Signing) -> wire.Decoder:
    d = wire.Decoder(fast=wire.fast_decoders(("HEARTBEAT", "ATTITUDE")))
    d.signing = s
    return d


def test_our_frames_are_pymavlinks_frames_and_verify_there() -> None:
    ts = 123_456_789
    ours = _fixed_clock(ts)
    ref = _pymav(KEY, link_id=3, timestamp=ts)  # pymavlink signs with its current timestamp
    s = wire.spec("ATTITUDE")
    payload = s.pack(1000, 0.1, -0.2, 0.3, 0.01, 0.02, 0.03)
    mine = ours.frame(s, payload, 7, 245, 190)
    ref.seq = 7
    theirs = mavlink.MAVLink_attitude_message(1000, 0.1, -0.2, 0.3, 0.01, 0.02, 0.03).pack(ref)
    assert mine == theirs, "same key, link, timestamp and message: the same bytes"
    # pymavlink with the key accepts it; with another key it refuses it.
    rx = _pymav(KEY)
    (msg,) = rx.parse_buffer(mine)
    assert msg.get_type() == "ATTITUDE" and msg.get_signed() and rx.signing.goodsig_count == 1
    wrong = _pymav(new_key())
    with pytest.raises(mavlink.MAVError, match="Invalid signature"):
        wrong.decode(bytearray(mine))
    # ``sign`` of pymavlink's unsigned bytes gives the same frame as ``frame``.
    again = _fixed_clock(ts)
    unsigned = mavlink.MAVLink_attitude_message(1000, 0.1, -0.2, 0.3, 0.01, 0.02, 0.03).pack(_seq(7))
    assert again.sign(unsigned, s.crc_extra) == mine


def _seq(n: int) -> mavlink.MAVLink:
    m = _pymav(None)
    m.seq = n
    return m


def test_pymavlink_signed_frames_verify_here_and_replays_do_not() -> None:
    tx = _pymav(KEY, link_id=2, timestamp=wall_clock()())
    frames = [mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(tx)]
    frames += [mavlink.MAVLink_ping_message(5, i, 0, 0).pack(tx) for i in range(3)]
    d = _decoder(Signing(KEY))
    got = d.datagram(b"".join(frames))
    assert [m.get_type() for m, _ in got] == ["HEARTBEAT", "PING", "PING", "PING"]
    assert d.signing is not None and d.signing.stats.accepted_signed == 4
    # The same frames again: every timestamp is old for its stream. HEARTBEAT is allowlisted, PING is not.
    again = d.datagram(b"".join(frames))
    assert [m.get_type() for m, _ in again] == ["HEARTBEAT"]
    st = d.signing.stats
    assert st.rejected_replay == 3 and st.accepted_unsigned == 1 and d.stats.signature_rejected == 3


def test_unsigned_bad_signature_and_stale_streams_are_refused() -> None:
    now = wall_clock()()
    s = Signing(KEY, clock=lambda: now)
    d = _decoder(s)
    unsigned = mavlink.MAVLink_ping_message(1, 1, 0, 0).pack(_pymav(None))
    other_key = mavlink.MAVLink_ping_message(1, 2, 0, 0).pack(_pymav(new_key(), timestamp=now))
    stale = mavlink.MAVLink_ping_message(1, 3, 0, 0).pack(_pymav(KEY, link_id=9, timestamp=now - NEW_STREAM_WINDOW - 1))
    fresh = mavlink.MAVLink_ping_message(1, 4, 0, 0).pack(_pymav(KEY, link_id=8, timestamp=now - NEW_STREAM_WINDOW + 5))
    tampered = bytearray(mavlink.MAVLink_ping_message(1, 5, 0, 0).pack(_pymav(KEY, link_id=7, timestamp=now)))
    tampered[-1] ^= 1
    hb_unsigned = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(_pymav(None))
    out = d.datagram(unsigned + other_key + stale + fresh + bytes(tampered) + hb_unsigned)
    assert [(m.get_type(), getattr(m, "seq", None)) for m, _ in out] == [("PING", 4), ("HEARTBEAT", None)]
    st = s.stats
    assert (st.rejected_unsigned, st.rejected_bad_signature, st.rejected_replay) == (1, 2, 1)
    assert st.accepted_signed == 1 and st.accepted_unsigned == 1
    # The judge's verdicts by name, on single frames.
    s2 = Signing(KEY, clock=lambda: now)
    assert s2.check_frame(unsigned) == UNSIGNED
    assert s2.check_frame(other_key) == BAD_SIGNATURE
    assert s2.check_frame(fresh) is None and s2.check_frame(fresh) == REPLAY


def test_a_forged_frame_cannot_move_a_streams_timestamp() -> None:
    # pymavlink records the timestamp before checking the signature; here a bad frame with a far-future
    # timestamp must not lock the real sender out.
    now = wall_clock()()
    s = Signing(KEY, clock=lambda: now)
    forged = mavlink.MAVLink_ping_message(1, 1, 0, 0).pack(_pymav(new_key(), timestamp=now + 10**9))
    real = mavlink.MAVLink_ping_message(1, 2, 0, 0).pack(_pymav(KEY, timestamp=now + 1))
    assert s.check_frame(forged) == BAD_SIGNATURE
    assert s.check_frame(real) is None


def test_outgoing_timestamps_strictly_increase_and_follow_newer_peers() -> None:
    s = Signing(KEY, clock=lambda: 1000)  # a clock that stands still (lockstep, a fast burst)
    spec = wire.spec("HEARTBEAT")
    payload = spec.pack(6, 8, 0, 0, 4, 3)
    stamps = [int.from_bytes(s.frame(spec, payload, 0, 1, 1)[-12:-6], "little") for _ in range(5)]
    assert stamps == [1000, 1001, 1002, 1003, 1004]
    peer = mavlink.MAVLink_ping_message(1, 1, 0, 0).pack(_pymav(KEY, timestamp=50_000))
    assert s.check_frame(peer) is None
    assert int.from_bytes(s.frame(spec, payload, 0, 1, 1)[-12:-6], "little") == 50_001
    # And the wall clock's ticks are 10 us since 2015-01-01.
    expect = (time.time() - 1420070400) * 1e5
    assert abs(wall_clock()() - expect) < 1e5


def test_key_files_round_trip_with_mode_0600_and_bad_ones_are_one_line(tmp_path: Path) -> None:
    p = tmp_path / "k.key"
    key = new_key()
    write_key_file(p, key)
    assert stat.S_IMODE(os.stat(p).st_mode) == 0o600
    assert read_key_file(p) == key
    with pytest.raises(SigningKeyError, match="exists"):
        write_key_file(p, new_key())
    (tmp_path / "short").write_text("abcd\n")
    (tmp_path / "nothex").write_text("zz" * 32)
    (tmp_path / "zero").write_text("00" * 32)
    (tmp_path / "raw").write_bytes(b"\xff" * 32)
    for name, needle in (("short", "found 4 characters"), ("nothex", "other characters"), ("zero", "all-zero"),
                         ("raw", "binary"), ("missing", "cannot read")):  # fmt: skip
        with pytest.raises(SigningKeyError, match=needle) as exc:
            read_key_file(tmp_path / name)
        assert "\n" not in str(exc.value) and name in str(exc.value)


def test_keygen_cli(tmp_path: Path) -> None:
    p = tmp_path / "v1.key"

    def run(*args: str) -> subprocess.CompletedProcess[str]:
        return mavlift_in_process("keygen", *args)

    r = run(str(p))
    assert r.returncode == 0, r.stderr
    key = read_key_file(p)
    assert stat.S_IMODE(os.stat(p).st_mode) == 0o600
    assert key.hex() not in r.stdout + r.stderr, "keygen never prints the key"
    r = run(str(p))
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "--force" in r.stderr
    assert read_key_file(p) == key, "a refused keygen leaves the old key"
    os.chmod(p, 0o644)
    r = run(str(p), "--force")
    assert r.returncode == 0 and read_key_file(p) != key
    assert stat.S_IMODE(os.stat(p).st_mode) == 0o600
    # `mavlift keygen keys/uav1.key` on a fresh clone: missing folders are created (issue 13).
    deep = tmp_path / "no" / "such" / "dir.key"
    r = run(str(deep))
    assert r.returncode == 0, r.stderr
    assert len(read_key_file(deep)) == 32 and stat.S_IMODE(os.stat(deep).st_mode) == 0o600
    # A folder that cannot be made (a file is in the way) is one line, exit 2.
    r = run(str(p / "under_a_file.key"))
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr, r.stderr


def test_signing_links_talk_to_each_other_and_refuse_others() -> None:
    server, spare = open_link_pair()  # a udpin link on a port found free by binding it
    spare.close()
    server.enable_signing(KEY)
    port = server.endpoint.port
    with server, MavlinkLink(f"udpout://127.0.0.1:{port}", source_system=7, signing_key=KEY, link_id=1) as good, \
                MavlinkLink(f"udpout://127.0.0.1:{port}", source_system=8) as plain, \
                MavlinkLink(f"udpout://127.0.0.1:{port}", source_system=9, signing_key=new_key()) as wrong:  # fmt: skip
        for link in (good, plain, wrong):
            link.send(mavlink.MAVLink_ping_message(1, 1, 0, 0))
            s = wire.spec("COMMAND_LONG")
            link.send_payload(s, s.pack(1, 1, 400, 0, 1.0, 0, 0, 0, 0, 0, 0))
            link.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
        got: list[tuple[int, str]] = []
        deadline = time.monotonic() + 30.0
        while len(got) < 5 and time.monotonic() < deadline:
            server.wait_readable(0.05)
            got += [(m.get_srcSystem(), m.get_type()) for m in server.poll()]
    assert sorted(got) == sorted([(7, "PING"), (7, "COMMAND_LONG"), (7, "HEARTBEAT"), (8, "HEARTBEAT"),
                                  (9, "HEARTBEAT")])  # fmt: skip
    assert server.signing is not None
    st = server.signing.stats
    assert st.rejected_unsigned == 2 and st.rejected_bad_signature == 2 and st.accepted_signed == 3
    assert server.stats.rx_bad == 4


def test_mission_config_reads_signing_key_files_relative_to_itself(tmp_path: Path) -> None:
    root = Path(__file__).resolve().parents[1]
    base = (root / "configs" / "paper_group1.toml").read_text()
    write_key_file(tmp_path / "a.key", KEY)
    cfg = tmp_path / "m.toml"
    cfg.write_text(base + '\n[[vehicle]]\nsigning_key_file = "a.key"\n')
    m = load_mission(cfg)
    assert m.vehicles[0].signing_key == KEY and m.vehicles[1].signing_key is None
    assert KEY.hex() not in repr(m) and repr(KEY) not in repr(m), "the key stays out of reprs"
    cfg.write_text(base + '\n[[vehicle]]\nsigning_key_file = "missing.key"\n')
    with pytest.raises(ConfigError, match=r"vehicle\[0\]\.signing_key_file: .*missing\.key: cannot read") as exc:
        load_mission(cfg)
    assert "\n" not in str(exc.value)
