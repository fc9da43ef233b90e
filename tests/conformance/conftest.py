"""One conformance suite, two targets (issue 10.4): every check runs against the bundled emulator and against
two real PX4 SITL instances (SIH), black-box over UDP, with the same assertions.

Targets are module-scoped (one emulator, one PX4 pair per test module: PX4 boots in ~3-10 s and each instance
costs a good part of a core). Both are reached the same way: a client binds any free port and sends to the
vehicle's API port first; PX4 (``mavlink_receiver.cpp``: the first localhost sender becomes the link's
partner) and the emulator (its links answer their first peer) then send to that client. That is also why
each module opens exactly one client socket per vehicle (``conn``): a second socket would never hear back.
It works for every PX4 instance number: instances above 9 send their API link to 14549, all of them
(``px4-rc.mavlink``), so listening on 14540+i does not.

The PX4 target is skipped with the reason when no PX4 build is found (``MAVLIFT_PX4_BUILD``, else
``../shared/px4-sitl`` beside the repository). Free instance numbers are chosen at run time, within
``MAVLIFT_PX4_INSTANCES`` ("LO-HI", default 0-39) when set. ``MAVLIFT_CONFORMANCE_OUT=path.json`` writes
each check's measured numbers per target (``docs/conformance.md`` is made from them).
"""

from __future__ import annotations

import fcntl
import json
import math
import os
import socket
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
from emulator_fixtures import Client, start_emulator
from pymavlink.dialects.v20 import common as mavlink

from mavlift.backends import px4_sitl
from mavlift.link import px4

TARGETS = ("emulator", "px4")

#: How long after a command its answers are collected [s]: PX4's come within 0.06 s (its second DO_SET_MODE
#: ACK included, measured); generous for a loaded machine, short of the next state change a check makes.
ANSWER_WINDOW_S = 1.5
#: An answer: ("ACK", result name) or ("TEXT", severity, text), as the vehicle sent it (PX4 ends a text with a tab).
Answer = tuple[Any, ...]


def _instance_range() -> tuple[int, int]:
    text = os.environ.get("MAVLIFT_PX4_INSTANCES", "")
    if not text:
        return 0, px4_sitl.MAX_INSTANCES
    lo, _, hi = text.partition("-")
    return int(lo), int(hi) + 1


class ConfClient(Client):
    """A client of one vehicle: sends first (to the vehicle's API port), keeps each message's arrival time."""

    def __init__(self, addr: tuple[str, int], sysid: int, *, src_sysid: int = 245, src_compid: int = 190) -> None:
        super().__init__(src_sysid, src_compid)
        self.peer = addr
        self.target = sysid
        self.next_hb = 0.0
        self.received = 0  # messages so far: each gets its arrival number (``_n``), to order what one read took in

    def pump(self, timeout: float = 0.0) -> int:
        k = len(self.inbox)
        n = super().pump(timeout)
        now = time.monotonic()
        for m in self.inbox[k:]:
            m._rx = now
            m._n = self.received
            self.received += 1
        if now >= self.next_hb:  # a GCS-like 1 Hz heartbeat keeps the link's partner alive
            self.next_hb = now + 1.0
            self.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
        return n

    def mine(self, kind: str, pred: Callable[[Any], bool] = lambda m: True) -> Callable[[Any], bool]:
        return lambda m: m.get_srcSystem() == self.target and m.get_srcComponent() == 1 and pred(m)

    def wait_for(self, kind: str, pred: Callable[[Any], bool] = lambda m: True, timeout: float = 3.0) -> Any | None:
        return self.wait(kind, self.mine(kind, pred), timeout)

    def heartbeat(self, timeout: float = 3.0) -> Any | None:
        """The next HEARTBEAT from the autopilot (older ones are dropped)."""
        self.take("HEARTBEAT")
        return self.wait_for("HEARTBEAT", timeout=timeout)

    def cmd(self, command: int, *params: float, target: int | None = None, timeout: float = 2.0) -> Any | None:
        """COMMAND_LONG to the autopilot; its COMMAND_ACK (None if none within ``timeout``)."""
        self.take("COMMAND_ACK")
        p = [*params] + [0.0] * (7 - len(params))
        tgt = self.target if target is None else target
        self.send(mavlink.MAVLink_command_long_message(tgt, 1, command, 0, *p))
        return self.wait("COMMAND_ACK", lambda m: m.command == command, timeout)

    def set_mode(self, mode: px4.Px4Mode, timeout: float = 2.0) -> Any | None:
        return self.cmd(px4.Cmd.DO_SET_MODE, px4.MODE_FLAG_CUSTOM_MODE_ENABLED, mode.main, mode.sub, timeout=timeout)

    def answers(self, command: int, *params: float, window: float = ANSWER_WINDOW_S) -> list[Answer]:
        """COMMAND_LONG to the autopilot; every COMMAND_ACK of it and every STATUSTEXT of the autopilot in the
        next ``window`` seconds, in arrival order (``answers_of``)."""
        flush(self)
        p = [*params] + [0.0] * (7 - len(params))
        self.send(mavlink.MAVLink_command_long_message(self.target, 1, command, 0, *p))
        return answers_of(self.drain(window), self.target, command)

    def wait_heartbeat_until(self, pred: Callable[[Any], bool], timeout: float) -> Any | None:
        return self.wait_for("HEARTBEAT", pred, timeout)


@dataclass
class Target:
    """Two vehicles of one kind, reachable at ``api_addrs``, with system ids ``sysids``."""

    name: str
    sysids: tuple[int, int]
    api_addrs: tuple[tuple[str, int], tuple[str, int]]
    stop: Callable[[], None]
    info: dict[str, Any] = field(default_factory=dict)

    def client(self, i: int, timeout: float = 15.0) -> ConfClient:
        c = ConfClient(self.api_addrs[i], self.sysids[i])
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if c.wait_for("HEARTBEAT", timeout=0.5) is not None:
                return c
        c.close()
        raise RuntimeError(f"{self.name}: no HEARTBEAT from sysid {self.sysids[i]} at {self.api_addrs[i]}")


def _dead_port() -> int:
    """A port nobody listens on: where the emulator sends until a client talks to it."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _start_emulator(tmp: Path) -> Target:
    emu = start_emulator(tmp, clock="realtime", api_remote=(_dead_port(), _dead_port()), px4_like=True)
    for c in emu.clients:  # the fixture's own sockets: not used (the emulator answers whoever talks first)
        c.close()

    def stop() -> None:
        code, _ = emu.stop()
        assert code == 0, emu.stderr()

    addrs = (("127.0.0.1", emu.api_ports[0]), ("127.0.0.1", emu.api_ports[1]))
    return Target("emulator", (1, 2), addrs, stop, {"emu": emu})


def _start_px4(tmp: Path) -> Target:
    build = px4_sitl.find_px4_build()
    if build is None:
        pytest.skip(px4_sitl.why_no_px4_build())
    lo, hi = _instance_range()
    sitl = px4_sitl.start_free(build, tmp / "px4", count=2, lo=lo, hi=hi)
    try:
        t0 = time.monotonic()
        sitl.wait_ready(90.0, check_link=False)
        boot_s = time.monotonic() - t0
    except BaseException:
        sitl.stop()
        raise
    k = sitl.first_instance
    addrs = (("127.0.0.1", 14580 + k), ("127.0.0.1", 14581 + k))
    return Target("px4", (k + 1, k + 2), addrs, sitl.stop, {"sitl": sitl, "boot_s": boot_s, "instances": (k, k + 1)})


@pytest.fixture(scope="module", params=TARGETS, ids=TARGETS)
def target(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Target]:
    tmp = tmp_path_factory.mktemp(f"conf-{request.param}")
    t = _start_emulator(tmp) if request.param == "emulator" else _start_px4(tmp)
    try:
        yield t
    finally:
        t.stop()


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    # The PX4 parameter of every check carries the px4 marker (deselect with -m "not px4").
    for item in items:
        cs = getattr(item, "callspec", None)
        if cs is not None and "target" in cs.params:
            _ITEMS[item.nodeid] = item
        if cs is not None and cs.params.get("target") == "px4":
            item.add_marker(pytest.mark.px4)
        if cs is not None and "target" in cs.params:
            item.add_marker(pytest.mark.integration)


@pytest.fixture(scope="module")
def conn(target: Target) -> Iterator[tuple[ConfClient, ConfClient]]:
    cs = (target.client(0), target.client(1))
    for c in cs:  # a PX4 just "Ready for takeoff" is still busy starting its logger and estimator
        c.drain(2.0)
    try:
        yield cs
    finally:
        for c in cs:
            with _Suppress():
                # Leave no vehicle armed (safety first): a forced disarm, as a kill switch would.
                c.cmd(px4.Cmd.COMPONENT_ARM_DISARM, 0.0, px4.FORCE_ARM_DISARM_MAGIC, timeout=0.5)
            c.close()


class _Suppress:
    def __enter__(self) -> None:
        return None

    def __exit__(self, *exc: object) -> bool:
        return True


# --- measured numbers, per check and target -----------------------------------------------------------------

_RESULTS: dict[str, dict[str, Any]] = {}


@pytest.fixture
def record(request: pytest.FixtureRequest, target: Target) -> Callable[..., None]:
    """``record(key=value, ...)``: numbers this check measured on this target (for docs/conformance.md)."""
    check = _check_name(request.node)
    t0 = time.monotonic()
    entry = _RESULTS.setdefault(check, {}).setdefault(target.name, {})

    def rnd(v: Any) -> Any:
        if isinstance(v, float) and math.isfinite(v):
            return round(v, 3)
        if isinstance(v, list | tuple):
            return [rnd(x) for x in v]
        return v

    def rec(**kv: Any) -> None:
        entry.update({k: rnd(v) for k, v in kv.items()})

    yield rec  # type: ignore[misc]
    entry["duration_s"] = round(time.monotonic() - t0, 2)


def _check_name(item: Any) -> str:
    """A check's name: the test's, with its parameters other than the target (e.g. ``...[mavlink1]``)."""
    cs = getattr(item, "callspec", None)
    ids = [] if cs is None else [p for p in cs.id.split("-") if p not in TARGETS]
    return item.originalname + (f"[{'-'.join(ids)}]" if ids else "")


_ITEMS: dict[str, Any] = {}


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    item = _ITEMS.get(report.nodeid)
    if item is None or (report.when != "call" and not (report.when == "setup" and report.outcome != "passed")):
        return
    outcome = "xfailed" if hasattr(report, "wasxfail") else report.outcome
    _RESULTS.setdefault(_check_name(item), {}).setdefault(item.callspec.params["target"], {})["outcome"] = outcome


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    out = os.environ.get("MAVLIFT_CONFORMANCE_OUT")
    if out and _RESULTS:
        # Each process that ran checks (pytest-xdist workers, when used) merges its own, one at a time (the lock).
        p = Path(out)
        with open(p.with_name(p.name + ".lock"), "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            old: dict[str, Any] = json.loads(p.read_text()) if p.exists() else {}
            for check, per in _RESULTS.items():
                old.setdefault(check, {}).update(per)
            p.write_text(json.dumps(old, indent=1, sort_keys=True) + "\n")


# --- small helpers the checks share --------------------------------------------------------------------------


def answers_of(msgs: Iterable[Any], sysid: int, command: int) -> list[Answer]:
    """The COMMAND_ACKs of ``command`` and the autopilot's STATUSTEXTs among ``msgs``, in arrival order. PX4's
    logger announcing a new ULog ("[logger] ./log/...ulg", at each arming) is left out: the emulator writes no
    ULog (docs/conformance.md)."""
    out: list[tuple[int, Answer]] = []
    for m in msgs:
        if m.get_srcSystem() != sysid or m.get_srcComponent() != 1:
            continue
        if m.get_type() == "COMMAND_ACK" and m.command == command:
            out.append((m._n, ("ACK", px4.Result(m.result).name)))
        elif m.get_type() == "STATUSTEXT" and not m.text.startswith("[logger]"):
            out.append((m._n, ("TEXT", m.severity, m.text)))
    return [a for _, a in sorted(out, key=lambda x: x[0])]


def split(answers: list[Answer]) -> tuple[list[Answer], list[Answer]]:
    """(the ACKs in order, the texts in order). PX4 sends an ACK and the texts of the same instant in either
    order (both seen for one command on PX4 SITL: "Armed by external command" before and after its ACK), so
    the checks compare the two sequences, not how they interleave."""
    return [a for a in answers if a[0] == "ACK"], [a for a in answers if a[0] == "TEXT"]


def stamp_s(m: Any) -> float | None:
    """The autopilot's own time of a message [s] (time_boot_ms, or time_usec of a sensor message), None if it has
    none."""
    if hasattr(m, "time_boot_ms"):
        return float(m.time_boot_ms) / 1e3
    if hasattr(m, "time_usec") and m.get_type() in ("ODOMETRY", "HIGHRES_IMU", "ALTITUDE", "GPS_RAW_INT"):
        return float(m.time_usec) / 1e6
    return None


def vehicle_times(msgs: Iterable[Any]) -> list[tuple[Any, float | None]]:
    """Each message (in arrival order) with the vehicle's time when it was sent: its own stamp, or for one without
    (HEARTBEAT) the newest stamp that arrived before it. A loaded test machine delays when messages are read, never
    the vehicle's clock, so rates and gaps judged on it do not depend on the load."""
    out: list[tuple[Any, float | None]] = []
    newest: float | None = None
    for m in msgs:
        t = stamp_s(m)
        if t is not None:
            newest = t if newest is None else max(newest, t)
        out.append((m, t if t is not None else newest))
    return out


def flush(c: ConfClient) -> None:
    """Drop everything received so far, including what waits in the socket."""
    while c.pump(0.0):
        pass
    c.take()


def collect(c: ConfClient, seconds: float) -> list[Any]:
    """Everything from the autopilot (component 1) of this client's vehicle in the next ``seconds``."""
    flush(c)
    return [m for m in c.drain(seconds) if m.get_srcSystem() == c.target and m.get_srcComponent() == 1]


def rates(msgs: list[Any], seconds: float) -> dict[str, float]:
    """Messages per second of the vehicle's own clock, by type, over a window collected for ``seconds`` of wall time:
    the window's length is the span of the messages' vehicle times (``vehicle_times``), so a test process held off
    the CPU, reading late, does not make a stream look slow; ``seconds`` where the messages carry no time."""
    ts = [t for _, t in vehicle_times(msgs) if t is not None]
    span = (max(ts) - min(ts)) if len(ts) >= 2 else 0.0
    window = span if span > 0.5 * seconds else seconds
    out: dict[str, float] = {}
    for m in msgs:
        out[m.get_type()] = out.get(m.get_type(), 0.0) + 1.0 / window
    return out
