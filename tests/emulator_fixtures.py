"""Helpers for the emulator's tests: start ``python -m sim_plant`` as a real subprocess on loopback ports
chosen at run time (with mavlift's one launcher, ``mavlift.backends.emulator_process``), and talk to it as a client
would (pymavlink over UDP) or through its JSON control socket (the launcher's one sim-control client).

No port is assumed free: the clients bind first (port 0, the OS picks) and the emulator is told to send to
them; the emulator binds its own ports as 0 too and prints them, and the tests read them from its ready
lines. Nothing is mocked: every test talks to the real process over real sockets.
"""

from __future__ import annotations

import math
import signal
import socket
import subprocess
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from mavlift.backends.emulator_process import EmulatorError, EmulatorProcess, emulator_config_toml
from mavlift.backends.emulator_process import free_udp_port as free_udp_port  # re-exported: tests import it from here
from mavlift.backends.emulator_process import start_emulator as launch
from sim_plant.settings import FAST_FIDELITY_TOML

REPO = Path(__file__).resolve().parents[1]
SCENARIO = REPO / "configs" / "paper_group1.toml"
GCS_SYSID, GCS_COMPID = 245, 190  # MAVSDK's defaults, which the emulator's ACKs must address


class Client:
    """A MAVLink client on its own UDP socket (like pymavlink's ``udpin``): it learns the emulator's address
    from the first datagram and keeps every decoded message, in order, with its arrival time."""

    def __init__(self, sysid: int = GCS_SYSID, compid: int = GCS_COMPID) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.setblocking(False)
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        self.peer: tuple[str, int] | None = None
        self.peers: dict[int, tuple[str, int]] = {}  # by sysid: a GCS socket hears several vehicles
        self.inbox: list[Any] = []
        self.newest_ms = -1  # newest autopilot timestamp seen [ms of emulator time]
        self.datagrams = 0

    @property
    def port(self) -> int:
        return int(self.sock.getsockname()[1])

    def close(self) -> None:
        self.sock.close()

    # -- receive --

    def pump(self, timeout: float = 0.0) -> int:
        """Read every datagram available (waiting up to ``timeout`` s for the first); returns how many."""
        import select

        n = 0
        r, _, _ = select.select([self.sock], [], [], timeout)
        while r:
            try:
                data, addr = self.sock.recvfrom(65535)
            except BlockingIOError:
                break
            self.peer = addr
            self.datagrams += 1
            n += 1
            for m in self.mav.parse_buffer(data) or []:
                if m.get_type() == "BAD_DATA":
                    continue
                self.peers[m.get_srcSystem()] = addr
                self.inbox.append(m)
                stamp = _stamp_ms(m)
                if stamp is not None and m.get_srcComponent() == 1:
                    self.newest_ms = max(self.newest_ms, stamp)
        return n

    def take(self, kinds: str | Iterable[str] | None = None) -> list[Any]:
        """Remove and return the received messages of these types (all types if None)."""
        if kinds is None:
            out, self.inbox = self.inbox, []
            return out
        ks = {kinds} if isinstance(kinds, str) else set(kinds)
        out = [m for m in self.inbox if m.get_type() in ks]
        self.inbox = [m for m in self.inbox if m.get_type() not in ks]
        return out

    def wait(self, kind: str, pred: Callable[[Any], bool] = lambda m: True, timeout: float = 3.0) -> Any | None:
        """First message of type ``kind`` satisfying ``pred`` (searching what arrived, then waiting); it is
        removed from the inbox, the others stay."""
        deadline = time.monotonic() + timeout
        while True:
            for k, m in enumerate(self.inbox):
                if m.get_type() == kind and pred(m):
                    del self.inbox[k]
                    return m
            rem = deadline - time.monotonic()
            if rem <= 0:
                return None
            self.pump(min(rem, 0.05))

    def drain(self, seconds: float) -> list[Any]:
        """Everything that arrives in the next ``seconds`` of wall time (plus what is waiting)."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.pump(min(0.02, max(end - time.monotonic(), 0.0)))
        return self.take()

    def wait_connected(self, timeout: float = 10.0) -> Any:
        hb = self.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1, timeout=timeout)
        assert hb is not None, "no HEARTBEAT from the emulator's autopilot"
        return hb

    # -- send --

    def send(self, msg: Any, to_sysid: int | None = None) -> None:
        """Send to the emulator (to the vehicle ``to_sysid``'s address on a shared GCS socket)."""
        dest = self.peers[to_sysid] if to_sysid is not None else self.peer
        assert dest is not None, "no datagram from the emulator yet"
        self.sock.sendto(msg.pack(self.mav), dest)

    def send_raw(self, data: bytes) -> None:
        assert self.peer is not None
        self.sock.sendto(data, self.peer)

    def command(self, target: int, cmd: int, *params: float, comp: int = 1, confirmation: int = 0) -> None:
        p = list(params) + [math.nan] * (7 - len(params))
        self.send(mavlink.MAVLink_command_long_message(target, comp, cmd, confirmation, *p))

    def command_ack(self, target: int, cmd: int, *params: float, timeout: float = 10.0, comp: int = 1) -> Any | None:
        """Send a COMMAND_LONG and wait for its COMMAND_ACK (the first one for that command). The wait ends at the
        ACK; its 10 s are for a starved emulator (2 s went by without one once, three test workers and a CPU-heavy
        job on two cores), a check that expects no answer passes its own short timeout."""
        self.take("COMMAND_ACK")
        self.command(target, cmd, *params, comp=comp)
        return self.wait("COMMAND_ACK", lambda m: m.command == cmd, timeout=timeout)

    def attitude_setpoint(self, target: int, q: Iterable[float], thrust: float, mask: int = 7,
                          stamp_ms: int | None = None) -> None:  # fmt: skip
        ms = self.newest_ms if stamp_ms is None else stamp_ms
        self.send(mavlink.MAVLink_set_attitude_target_message(max(ms, 0), target, 1, mask, list(q), 0.0, 0.0, 0.0,
                                                              thrust))  # fmt: skip


def _stamp_ms(m: Any) -> int | None:
    if hasattr(m, "time_boot_ms"):
        return int(m.time_boot_ms)
    if hasattr(m, "time_usec") and m.get_type() in ("ODOMETRY", "HIGHRES_IMU", "ALTITUDE", "GPS_RAW_INT"):
        return int(m.time_usec // 1000)
    return None


@dataclass
class Emulator:
    """A running ``python -m sim_plant`` (the library's launcher, ``mavlift.backends.emulator_process``) and the two API
    clients it sends to."""

    process: EmulatorProcess
    clients: tuple[Client, Client]
    extra_clients: list[Client] = field(default_factory=list)
    folder: Path | None = None  # its log folder (emulator.log, emulator.err, plant_truth.csv)

    @property
    def proc(self) -> subprocess.Popen[str]:
        return self.process.proc

    @property
    def lines(self) -> list[str]:
        """Its output up to its ready line."""
        return self.process.wait_ready()

    @property
    def api_ports(self) -> tuple[int, int]:
        return self.process.api_port(0), self.process.api_port(1)

    def control(self, **req: Any) -> dict[str, Any]:
        return self.process.control(req, timeout_s=3.0)

    def state(self) -> dict[str, Any]:
        return self.control(cmd="state")

    def stats(self) -> dict[str, Any]:
        return self.control(cmd="stats")

    def connect(self, timeout: float = 10.0) -> None:
        """Wait for both autopilots' HEARTBEAT on the two clients (so the clients know where to send)."""
        for c in self.clients:
            c.wait_connected(timeout)

    def stderr(self) -> str:
        note = f"[teardown: {self.process.stop_note}]\n" if self.process.stop_note else ""
        return note + self.process.stderr()

    def stop(self, sig: int = signal.SIGINT, timeout: float = 30.0) -> tuple[int, float]:
        """Signal the process and wait; returns (exit code, seconds it took). The wait is generous: on a loaded
        machine (PX4 SITL's real-time threads beside it) a healthy emulator can get little CPU for seconds; one
        that still needs SIGKILL says why in ``stderr()``."""
        t0 = time.monotonic()
        code = self.process.stop(timeout, sig)
        for c in (*self.clients, *self.extra_clients):
            c.close()
        return code, time.monotonic() - t0


def emulator_config(api_remote: tuple[int, int], *, gcs: bool = False, gcs_remote: int | None = None,
                    extra: str = "") -> str:  # fmt: skip
    """TOML for an emulator bound to any free ports, sending vehicle i's API link to ``api_remote[i]``."""
    return emulator_config_toml(api_remote, gcs_remote=(gcs_remote or 14550) if gcs else None, extra=extra)


def start_emulator(tmp_path: Path, *, clock: str | float = "lockstep", extra: str = "",
                   gcs_client: Client | None = None, api_remote: tuple[int, int] | None = None,
                   scenario: Path = SCENARIO, timeout: float = 60.0, emulator_config: Path | None = None,
                   px4_like: bool = False) -> Emulator:  # fmt: skip
    """Start the emulator as a subprocess and wait for its ready line.

    ``clock``: "lockstep", "realtime" or a speed factor. ``extra``: more TOML tables. ``api_remote``: send the
    API links to these ports instead of two fresh ``Client`` sockets (for MAVSDK, which binds its own).
    ``emulator_config``: an emulator TOML put first (with ``[plant] model = "3d"`` the 3-D plant writes
    ``plant_truth.csv`` into the emulator's folder, ``Emulator.folder``).
    ``px4_like``: keep the emulator's PX4-like defaults of ``[fidelity]`` (1 Hz-only HEARTBEAT, PX4's land
    detector and landing, the failsafe's descent, EKF2's start heights); else their fast switches
    (``FAST_FIDELITY_TOML``), unless ``extra`` or ``emulator_config`` has a ``[fidelity]`` table of its own.
    """
    own = emulator_config is not None and "[fidelity]" in Path(emulator_config).read_text()
    if not px4_like and "[fidelity]" not in extra and not own:
        extra = FAST_FIDELITY_TOML + extra
    clients = (Client(), Client())
    remote = api_remote if api_remote is not None else (clients[0].port, clients[1].port)
    out = tmp_path / f"emulator_{time.monotonic_ns()}"  # kept after stop: a failing test shows its stderr
    out.mkdir()
    process = launch(scenario, remote, lockstep=clock == "lockstep",
                     speed=None if clock in ("lockstep", "realtime") else float(clock), extra_toml=extra,
                     log_dir=out, gcs_remote=gcs_client.port if gcs_client else None, separate_stderr=True,
                     cwd=REPO, emulator_config=emulator_config)  # fmt: skip
    try:
        process.wait_ready(timeout)
    except EmulatorError as exc:
        process.stop()
        for c in clients:
            c.close()
        raise RuntimeError(f"emulator did not get ready: {exc}: {process.stderr()}") from None
    extra_clients = [gcs_client] if gcs_client else []
    return Emulator(process, clients, extra_clients, out)


def rate_hz(msgs: list[Any]) -> float:
    """Rate of a message stream measured in emulator time (from its own timestamps) [Hz]."""
    stamps = sorted({_stamp_ms(m) for m in msgs if _stamp_ms(m) is not None})  # type: ignore[type-var]
    if len(stamps) < 2:
        return 0.0
    return (len(stamps) - 1) / ((stamps[-1] - stamps[0]) / 1e3)


def fast_emulator_3d(tmp_path: Path) -> Path:
    """configs/emulator_3d.toml with the fast switches of its ``[fidelity]`` table (``FAST_FIDELITY_TOML``'s keys),
    for the payload-phase missions. With every PX4-like default on, 2 of 5 phase runs on a heavily loaded machine
    rolled both vehicles over at the start of the tension-up (the 3-D plant's truth; each default alone: 4 of 4 fine;
    docs/results/liftoff.md): open, and no verdict of these tests should hang on it."""
    from sim_plant.settings import FAST_FIDELITY_TOML

    text = (REPO / "configs" / "emulator_3d.toml").read_text()
    assert "[fidelity]\n" in text
    fast = [ln for ln in FAST_FIDELITY_TOML.strip().splitlines()[1:] if ln.split("=")[0].strip() not in text]
    path = tmp_path / "emulator_3d_fast.toml"
    path.write_text(text.replace("[fidelity]\n", "[fidelity]\n" + "\n".join(fast) + "\n", 1))
    return path
