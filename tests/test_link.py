"""The bridge's link layer on real loopback sockets: URLs, send/receive, bad bytes, tlog, run folder."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink import mavutil

from mavlift.link.transport import LinkError, MavlinkLink
from mavlift.link.urls import LinkUrlError, parse_url
from mavlift.runlog.run import RunFolder
from mavlift.runlog.tlog import TlogWriter


def free_udp_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.parametrize(
    ("url", "kind", "host", "port"),
    [
        ("udpin://0.0.0.0:14540", "udpin", "0.0.0.0", 14540),
        ("udp://:14541", "udpin", "0.0.0.0", 14541),
        ("udpout://127.0.0.1:14580", "udpout", "127.0.0.1", 14580),
        ("tcp://localhost:5760", "tcp", "localhost", 5760),
        ("udpin://[::1]:14540", "udpin", "::1", 14540),
    ],
)
def test_good_urls(url: str, kind: str, host: str, port: int) -> None:
    ep = parse_url(url)
    assert (ep.kind, ep.host, ep.port) == (kind, host, port)


def test_serial_url() -> None:
    ep = parse_url("serial:///dev/ttyACM0:57600")
    assert (ep.kind, ep.device, ep.baud) == ("serial", "/dev/ttyACM0", 57600)


@pytest.mark.parametrize(
    ("url", "needle"),
    [
        ("14540", "not a link URL"),
        ("udpin://0.0.0.0", "expected udpin://HOST:PORT"),
        ("udpin://0.0.0.0:99999", "1..65535"),
        ("udpin://0.0.0.0:port", "port must be a number"),
        ("ftp://host:21", "unknown scheme 'ftp'"),
        ("udpout://:14540", "a host is needed"),
        ("serial:///dev/ttyACM0", "DEVICE:BAUD"),
        ("serial:///dev/ttyACM0:fast", "baud must be a positive number"),
        ("tcp://bad host!:5760", "not a host name"),
    ],
)
def test_bad_urls_one_line(url: str, needle: str) -> None:
    with pytest.raises(LinkUrlError) as info:
        parse_url(url)
    assert needle in str(info.value) and "\n" not in str(info.value)


@given(st.text(max_size=40))
@settings(max_examples=300, deadline=None)
def test_any_string_parses_or_fails_cleanly(text: str) -> None:
    try:
        ep = parse_url(text)
    except LinkUrlError as exc:
        assert "\n" not in str(exc)
    else:
        assert ep.kind in ("udpin", "udpout", "tcp", "serial")


def test_udp_round_trip_replies_to_the_sender() -> None:
    port = free_udp_port()
    with MavlinkLink(f"udpin://127.0.0.1:{port}") as server, \
            MavlinkLink(f"udpout://127.0.0.1:{port}", source_system=7, source_component=1) as client:  # fmt: skip
        assert not server.send(server.mav.heartbeat_encode(2, 12, 0, 0, 3)), "udpin has no peer before one talks"
        client.send(client.mav.heartbeat_encode(2, 12, 0, 0, 3))
        got = _recv(server)
        assert [m.get_type() for m in got] == ["HEARTBEAT"] and got[0].get_srcSystem() == 7
        assert server.send(server.mav.ping_encode(1, 2, 7, 1))  # now it knows where to answer
        back = _recv(client)
        assert [m.get_type() for m in back] == ["PING"] and back[0].get_srcSystem() == 245


def test_garbage_is_counted_and_skipped() -> None:
    import socket

    port = free_udp_port()
    with MavlinkLink(f"udpin://127.0.0.1:{port}") as server, \
            MavlinkLink(f"udpout://127.0.0.1:{port}", source_system=7) as client:  # fmt: skip
        raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        good = client.mav.heartbeat_encode(2, 12, 0, 0, 3).pack(client.mav)
        bad_crc = bytearray(good)
        bad_crc[-1] ^= 0xFF
        for blob in (os.urandom(64), bytes(bad_crc), good[:7], b"\xfd" * 20, good):
            raw.sendto(blob, ("127.0.0.1", port))
        raw.close()
        time.sleep(0.05)
        msgs = server.poll()
        assert [m.get_type() for m in msgs] == ["HEARTBEAT"]
        assert server.stats.rx_bad >= 2


def test_busy_port_is_a_one_line_link_error() -> None:
    port = free_udp_port()
    with (
        MavlinkLink(f"udpin://127.0.0.1:{port}"),
        pytest.raises(LinkError, match=f"udpin://127.0.0.1:{port}: cannot open"),
    ):
        MavlinkLink(f"udpin://127.0.0.1:{port}")


def _recv(link: MavlinkLink, timeout_s: float = 1.0) -> list:  # type: ignore[type-arg]
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        link.wait_readable(0.05)
        got = link.poll()
        if got:
            return got
    return []


def test_tlog_is_read_by_pymavlink_including_a_cut_tail(tmp_path: Path) -> None:
    mav = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    path = tmp_path / "flight.tlog"
    w = TlogWriter(path)
    for k in range(20):
        w.write(mav.heartbeat_encode(2, 12, 0, k, 3).pack(mav), t_unix_s=1_700_000_000 + k * 0.1)
    w.close()
    with path.open("ab") as fh:  # a killed writer can leave half a record
        fh.write(b"\x00\x01\x02\xfd\x09")
    log = mavutil.mavlink_connection(str(path))
    msgs = []
    while (m := log.recv_match()) is not None:
        msgs.append(m)
    assert [m.custom_mode for m in msgs] == list(range(20))
    assert abs(msgs[3]._timestamp - (1_700_000_000 + 0.3)) < 1e-3


def test_run_folder_survives_kill_9(tmp_path: Path) -> None:
    script = textwrap.dedent(f"""
        import sys, time
        sys.path.insert(0, {str(Path(__file__).resolve().parents[1] / "src")!r})
        from pathlib import Path
        from mavlift.runlog.run import RunFolder
        rf = RunFolder(Path({str(tmp_path / "run")!r}))
        rf.start_csv(["t", "x"])
        i = 0
        while True:
            rf.row([i * 0.01, float(i)])
            if i == 200:
                print("ready", flush=True)
            i += 1
            time.sleep(0.0005)
    """)
    p = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    assert p.stdout is not None and p.stdout.readline().strip() == "ready"
    os.kill(p.pid, signal.SIGKILL)
    p.wait(timeout=10)
    lines = (tmp_path / "run" / "control.csv").read_text().splitlines()
    assert lines[0] == "t,x" and len(lines) > 200
    rows = [ln.split(",") for ln in lines[1:]]
    complete = [r for r in rows if len(r) == 2]
    assert len(complete) >= len(rows) - 1, "at most the very last line may be cut"
    assert [float(r[1]) for r in complete] == [float(i) for i in range(len(complete))]


def test_summary_is_atomic_and_nan_is_null(tmp_path: Path) -> None:
    import json

    rf = RunFolder(tmp_path / "r")
    rf.write_summary({"exit_status": "COMPLETE", "x": float("nan"), "v": (1.0, 2.0)})
    rf.close()
    data = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert data == {"exit_status": "COMPLETE", "x": None, "v": [1.0, 2.0]}
    assert not list((tmp_path / "r").glob("*.tmp"))


def test_every_sent_frame_takes_the_next_sequence_number() -> None:
    port = free_udp_port()
    with MavlinkLink(f"udpin://127.0.0.1:{port}") as server, \
            MavlinkLink(f"udpout://127.0.0.1:{port}", source_system=7) as client:  # fmt: skip
        got = []
        for k in range(300):
            client.send(client.mav.heartbeat_encode(2, 12, 0, 0, 3))
            if k % 20 == 19:  # drain as we go: a 300-datagram burst can overflow the socket's buffer
                server.wait_readable(0.05)
                got += server.poll()
        end = time.monotonic() + 30.0
        while len(got) < 300 and time.monotonic() < end:
            server.wait_readable(0.05)
            got += server.poll()
        seqs = [m.get_seq() for m in got]
        assert len(seqs) == 300 and seqs == [k % 256 for k in range(300)]
