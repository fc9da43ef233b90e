"""One MAVLink link over UDP, TCP or serial, on pymavlink's encoder and parser but not on ``mavutil``.

Why not ``mavutil.mavlink_connection``: it picks the dialect from an environment variable at import, keeps
module-level state, and hides wall-clock timeouts in its ``recv_match``. Here the link only moves bytes:
``poll()`` returns the messages that have arrived, ``send()`` sends one message, and every wait belongs to
the caller, on the caller's clock (``mavlift.link.clock``).

Like PX4 (and MAVSDK), a ``udpin`` link answers to the address its peer's packets come from: the sender of
the newest datagram that held a valid MAVLink frame (junk never moves it; a valid frame from anyone does,
docs/offboard.md "Foreign traffic").

Speed: pymavlink's pure-Python parser costs ~30 us a message and its encoder ~15 us, most of the bridge's
control step. On datagram links the messages the loop reads (``FAST_MESSAGES``) are framed, CRC-checked
and decoded by ``mavlift.link.wire`` instead (same fields, same values; anything else still goes through
pymavlink), and ``send_payload`` frames a payload packed by ``wire.MessageSpec`` (same bytes as pymavlink).
Stream links (TCP, serial) keep pymavlink's parser, which joins frames split across reads.

Signing (``signing_key``, docs/signing.md): everything sent is signed and everything received is judged by
``mavlift.link.signing`` (unsigned frames only for PX4's allowlist, e.g. HEARTBEAT); without a key the send
path is unchanged but for one ``is None`` check.
"""

from __future__ import annotations

import select
import socket
from dataclasses import dataclass, field
from typing import Any

from mavlift.errors import MavliftError
from mavlift.link import wire
from mavlift.link.signing import Signing
from mavlift.link.urls import Endpoint, LinkUrlError, parse_url
from mavlift.runlog.tlog import TlogWriter

mavlink2 = wire.DIALECT  # the decoder's dialect for the parser too: one set of known messages per link

#: The bridge's own identity: a companion computer (MAV_COMP_ID_ONBOARD_COMPUTER) on a GCS-range system id.
DEFAULT_SOURCE_SYSTEM = 245
DEFAULT_SOURCE_COMPONENT = mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER

MavMessage = Any  # pymavlink's MAVLink_message subclasses are generated and untyped

#: What ``Vehicle.handle`` / ``TelemetryCache.update`` read and PX4 streams: decoded by ``wire``, not pymavlink.
FAST_MESSAGES = (
    "LOCAL_POSITION_NED", "DEBUG_FLOAT_ARRAY", "HEARTBEAT", "COMMAND_ACK", "ATTITUDE_QUATERNION",
    "EXTENDED_SYS_STATE", "GPS_GLOBAL_ORIGIN", "STATUSTEXT", "SYS_STATUS", "BATTERY_STATUS", "HOME_POSITION",
    "ATTITUDE", "ALTITUDE",
)  # fmt: skip
_FAST_DECODERS = wire.fast_decoders(FAST_MESSAGES)


class LinkError(MavliftError, ConnectionError):
    """The link could not be opened or used; one line naming the URL."""


@dataclass
class LinkStats:
    rx_packets: int = 0
    rx_bad: int = 0  # corrupt input: broken frames (bad CRC, truncated, ...) + garbage bytes + signing refusals
    rx_unknown: int = 0  # well-formed frames of ids the dialect lacks (e.g. PX4's newest messages): not bad
    tx_packets: int = 0
    tx_unsent: int = 0  # sends before a udpin peer was known
    by_type: dict[str, int] = field(default_factory=dict)


class _Socket:
    """What the socket transports share; each keeps its own recv/send semantics."""

    sock: socket.socket

    def fileno(self) -> int:
        return self.sock.fileno()

    def close(self) -> None:
        self.sock.close()


class _Udp(_Socket):
    def __init__(self, ep: Endpoint) -> None:
        self.sock = socket.socket(socket.AF_INET6 if ":" in ep.host else socket.AF_INET, socket.SOCK_DGRAM)
        self.peer: tuple[Any, ...] | None = None
        try:
            if ep.kind == "udpin":
                self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 0)
                self.sock.bind((ep.host, ep.port))
            else:
                self.peer = socket.getaddrinfo(ep.host, ep.port, type=socket.SOCK_DGRAM)[0][4]
                self.sock.bind(("::" if ":" in ep.host else "0.0.0.0", 0))
        except OSError as exc:
            self.sock.close()
            raise LinkError(f"{ep.url}: cannot open: {exc.strerror or exc}") from None
        self.sock.setblocking(False)
        self.listen = ep.kind == "udpin"

    def recv(self) -> list[tuple[bytes, tuple[Any, ...]]]:
        out: list[tuple[bytes, tuple[Any, ...]]] = []
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return out
            except OSError:  # e.g. ICMP port unreachable surfacing on a udpout socket
                return out
            out.append((data, addr))

    def heard_from(self, addr: tuple[Any, ...]) -> None:
        """A datagram holding a valid frame came from ``addr``: a udpin link answers there from now on."""
        if self.listen:
            self.peer = addr

    def send(self, data: bytes) -> bool:
        if self.peer is None:
            return False
        try:
            self.sock.sendto(data, self.peer)
        except OSError:
            return False
        return True


class _Tcp(_Socket):
    def __init__(self, ep: Endpoint) -> None:
        try:
            self.sock = socket.create_connection((ep.host, ep.port), timeout=2.0)
        except OSError as exc:
            raise LinkError(f"{ep.url}: cannot connect: {exc.strerror or exc}") from None
        self.sock.setblocking(False)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

    def recv(self) -> list[bytes]:
        out: list[bytes] = []
        while True:
            try:
                data = self.sock.recv(65535)
            except (BlockingIOError, InterruptedError):
                return out
            except OSError:
                return out
            if not data:
                return out
            out.append(data)

    def send(self, data: bytes) -> bool:
        try:
            self.sock.sendall(data)
        except OSError:
            return False
        return True


class _Serial:
    def __init__(self, ep: Endpoint) -> None:
        try:
            import serial  # pyserial, installed with pymavlink
        except ImportError:
            raise LinkError(f"{ep.url}: serial links need pyserial (pip install pyserial)") from None
        try:
            self.port = serial.Serial(ep.device, ep.baud, timeout=0, write_timeout=0.1)
        except (OSError, ValueError) as exc:
            raise LinkError(f"{ep.url}: cannot open serial device: {exc}") from None

    def fileno(self) -> int:
        return int(self.port.fileno())

    def recv(self) -> list[bytes]:
        n = self.port.in_waiting
        return [self.port.read(n)] if n else []

    def send(self, data: bytes) -> bool:
        try:
            self.port.write(data)
        except OSError:
            return False
        return True

    def close(self) -> None:
        self.port.close()


class MavlinkLink:
    """A MAVLink 2 link to one peer (a vehicle's API port), with an optional tlog of all traffic.

    ``source_system``/``source_component`` are the bridge's identity on the wire. Nothing here waits: callers
    poll, and ``wait_readable`` only blocks up to the caller's timeout so a loop does not spin.
    """

    def __init__(
        self,
        url: str | Endpoint,
        *,
        source_system: int = DEFAULT_SOURCE_SYSTEM,
        source_component: int = DEFAULT_SOURCE_COMPONENT,
        tlog: TlogWriter | None = None,
        signing_key: bytes | None = None,
        link_id: int = 0,
    ) -> None:
        self.endpoint = url if isinstance(url, Endpoint) else parse_url(url)
        ep = self.endpoint
        self._io: _Udp | _Tcp | _Serial
        if ep.kind in ("udpin", "udpout"):
            self._io = _Udp(ep)
        elif ep.kind == "tcp":
            self._io = _Tcp(ep)
        elif ep.kind == "serial":
            self._io = _Serial(ep)
        else:  # pragma: no cover - parse_url only makes the kinds above
            raise LinkUrlError(f"{ep.url}: unsupported link kind {ep.kind}")
        self.mav = mavlink2.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
        self.mav.robust_parsing = True
        self.tlog = tlog
        self.stats = LinkStats()
        self._datagrams = ep.kind in ("udpin", "udpout")
        self._decoder = wire.Decoder(fast=_FAST_DECODERS, mav=self.mav)
        self.signing: Signing | None = None
        if signing_key is not None:
            self.enable_signing(signing_key, link_id)

    def enable_signing(self, key: bytes, link_id: int = 0) -> None:
        """Sign everything sent from now on and refuse what is not correctly signed (PX4's allowlist aside)."""
        self.signing = Signing(key, link_id=link_id)
        self._decoder.signing = self.signing

    def _reset_parser(self) -> None:
        # pymavlink keeps a partial frame across parse_buffer calls; these are its own reset values.
        self.mav.buf = bytearray()
        self.mav.buf_index = 0
        self.mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
        self.mav.have_prefix_error = False

    @property
    def url(self) -> str:
        return self.endpoint.url

    def fileno(self) -> int:
        return self._io.fileno()

    def poll(self) -> list[MavMessage]:
        """Every complete message received since the last call (bad bytes are counted and skipped)."""
        if self._datagrams:
            return self._poll_datagrams()
        out: list[MavMessage] = []
        for chunk in self._io.recv():
            try:
                msgs = self.mav.parse_buffer(chunk) or []
            except Exception:  # pymavlink raises bare Exceptions on some malformed frames
                self.stats.rx_bad += 1
                self._reset_parser()
                continue
            for m in msgs:
                t = m.get_type()
                if t.startswith("UNKNOWN_"):
                    self.stats.rx_unknown += 1
                    continue
                if t == "BAD_DATA":
                    self.stats.rx_bad += 1
                    continue
                if self.signing is not None and self.signing.check_frame(m.get_msgbuf()) is not None:
                    self.stats.rx_bad += 1
                    continue
                self._took(m, t)
                out.append(m)
        return out

    def _poll_datagrams(self) -> list[MavMessage]:
        # A UDP datagram holds whole frames: each is framed on its own, never joined to the next.
        out: list[MavMessage] = []
        rx = self._decoder.stats
        io = self._io
        assert isinstance(io, _Udp)
        for chunk, addr in io.recv():
            before = rx.corrupt_frames + rx.signature_rejected + rx.garbage_bytes
            unknown0 = rx.unknown_msgid
            msgs = self._decoder.datagram(chunk)
            for m, _payload in msgs:
                self._took(m, m.get_type())
                out.append(m)
            self.stats.rx_bad += rx.corrupt_frames + rx.signature_rejected + rx.garbage_bytes - before
            self.stats.rx_unknown += rx.unknown_msgid - unknown0
            if msgs:
                # Only a datagram with a valid frame moves the reply address. Regression: one junk datagram
                # from anyone once redirected every setpoint of a udpin link to its sender.
                io.heard_from(addr)
        return out

    def _took(self, m: MavMessage, t: str) -> None:
        self.stats.rx_packets += 1
        self.stats.by_type[t] = self.stats.by_type.get(t, 0) + 1
        if self.tlog is not None:
            self.tlog.write(m.get_msgbuf())

    def send(self, msg: MavMessage) -> bool:
        """Encode and send one message; False if it could not go out (no udpin peer yet, socket error)."""
        buf = msg.pack(self.mav)
        if self.signing is not None:
            buf = self.signing.sign(buf, msg.crc_extra)
        return self._send_frame(buf)

    def send_payload(self, s: wire.MessageSpec, payload: bytes) -> bool:
        """Send a payload packed by ``s.pack``: the same frame pymavlink's ``send`` would make, without it.

        Sequence number and identity are read from ``self.mav`` exactly as ``msg.pack(self.mav)`` in ``send``
        reads them, so a fast send and a pymavlink send of one message are the same bytes.
        """
        mav = self.mav
        if self.signing is not None:
            return self._send_frame(self.signing.frame(s, payload, mav.seq, mav.srcSystem, mav.srcComponent))
        return self._send_frame(wire.frame(s, payload, mav.seq, mav.srcSystem, mav.srcComponent))

    def _send_frame(self, buf: bytes) -> bool:
        # Every frame takes the next sequence number, as pymavlink's MAVLink.send does (msg.pack does not):
        # receivers count gaps in it as lost packets. Regression: the bridge once sent seq 0 only.
        self.mav.seq = (self.mav.seq + 1) % 256
        ok = self._io.send(buf)
        if ok:
            self.stats.tx_packets += 1
            if self.tlog is not None:
                self.tlog.write(buf)
        else:
            self.stats.tx_unsent += 1
        return ok

    def flush_log(self) -> None:
        """Hand the tlog's queued records to the OS (whole records; ``TlogWriter``)."""
        if self.tlog is not None:
            self.tlog.flush()

    def wait_readable(self, timeout_s: float) -> bool:
        """Block until data is ready or ``timeout_s`` (real seconds) passes; only to avoid spinning."""
        try:
            r, _, _ = select.select([self._io.fileno()], [], [], max(timeout_s, 0.0))
        except (OSError, ValueError):
            return False
        return bool(r)

    def close(self) -> None:
        self.flush_log()
        self._io.close()

    def __enter__(self) -> MavlinkLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
