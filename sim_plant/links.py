"""The emulator's UDP links: one per vehicle and role (API, GCS), each with its socket, peer, periodic streams,
sequence numbers and outgoing queue; PX4's partner rule (``mavlink_receiver.cpp``: a link sends to its default
remote until a datagram arrives, then to that first peer for good).

What goes out of a link is queued by the server (through the fault layer) and sent by ``Link.flush``, the
messages of one instant batched into one datagram (at most ``wire.MAX_DATAGRAM`` bytes) unless ``batch`` is off.
"""

from __future__ import annotations

import contextlib
import math
import socket
from collections.abc import Collection

from mavlift.errors import MavliftError
from sim_plant import wire
from sim_plant.faults import DelayLine


class BindError(MavliftError, OSError):
    """A socket could not be bound; the message names the link and the address."""


def bind_udp(host: str, port: int, what: str) -> socket.socket:
    """A non-blocking UDP socket bound to (host, port) with a 1 MiB receive buffer; BindError names ``what``."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind((host, port))
    except OSError as exc:
        s.close()
        reason = "address already in use" if exc.errno == 98 else (exc.strerror or str(exc))
        raise BindError(f"cannot bind UDP {host}:{port} for the {what}: {reason}") from None
    s.setblocking(False)
    with contextlib.suppress(OSError):
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    return s


class Stream:
    """A periodic message on one link: its interval [s] (0 = off) and when it is next due [emulator s]."""

    __slots__ = ("default_interval", "interval", "name", "next_due")

    def __init__(self, name: str, rate_hz: float) -> None:
        self.name = name
        self.default_interval = 1.0 / rate_hz if rate_hz > 0 else 0.0
        self.interval = self.default_interval
        self.next_due = 0.0

    def set_interval(self, interval_s: float, now: float) -> None:
        self.interval = interval_s
        self.next_due = now if interval_s > 0 else math.inf


class Link:
    """One UDP link of one vehicle: socket, peer, streams, sequence numbers, outgoing queue, decoder."""

    def __init__(self, kind: str, vehicle: int, sock: socket.socket, remote: tuple[str, int], rates: dict[str, float],
                 batch: bool, known: Collection[str]) -> None:  # fmt: skip
        """``rates``: stream name -> rate [Hz]; only the ``known`` names (those a builder can send) become streams."""
        self.kind = kind
        self.vehicle = vehicle
        self.sock = sock
        self.default_remote = remote
        self.partner: tuple[str, int] | None = None
        self.streams = {name: Stream(name, r) for name, r in rates.items() if name in known}
        for s in self.streams.values():
            if s.interval == 0.0:
                s.next_due = math.inf
        self.decoder = wire.Decoder()
        self.link_id = 0  # its MAVLink signing link_id (the index among its vehicle's links, as PX4's instance)
        self.batch = batch
        self._seq: dict[int, int] = {}
        self.out: list[tuple[bytes, int]] = []  # (frame, content time [ms] or -1 if not a state message)
        self.delayed: DelayLine[tuple[bytes, int]] = DelayLine()
        self.stream_due = 0.0
        self.refresh_due()
        self.tx_datagrams = 0
        self.tx_frames = 0
        self.tx_errors = 0
        self.last_drop_log = 0.0
        self.logged_drops = 0

    @property
    def local_port(self) -> int:
        return int(self.sock.getsockname()[1])

    @property
    def remote(self) -> tuple[str, int]:
        return self.partner or self.default_remote

    def seq(self, compid: int) -> int:
        s = self._seq.get(compid, 0)
        self._seq[compid] = (s + 1) & 0xFF
        return s

    def refresh_due(self) -> None:
        """Recompute when the next stream is due (after sending or changing streams)."""
        self.stream_due = min((s.next_due for s in self.streams.values()), default=math.inf)

    def next_due(self) -> float:
        d = self.delayed.next_due()
        return self.stream_due if d is None else min(self.stream_due, d)

    def flush(self) -> int:
        """Send what is queued; returns the newest state-content time [ms] sent (-1 if none)."""
        if not self.out:
            return -1
        newest = -1
        dest = self.remote
        chunks: list[bytes] = []
        size = 0
        for fr, content_ms in self.out:
            newest = max(newest, content_ms)
            if chunks and (not self.batch or size + len(fr) > wire.MAX_DATAGRAM):
                self._send(b"".join(chunks), dest)
                chunks, size = [], 0
            chunks.append(fr)
            size += len(fr)
        if chunks:
            self._send(b"".join(chunks), dest)
        self.tx_frames += len(self.out)
        self.out.clear()
        return newest

    def _send(self, data: bytes, dest: tuple[str, int]) -> None:
        try:
            self.sock.sendto(data, dest)
            self.tx_datagrams += 1
        except OSError:
            # Nobody listening (ICMP port unreachable) or a full buffer: PX4 drops and goes on too.
            self.tx_errors += 1
