"""The ``px4`` tier: mavlift against real PX4 SITL (SIH quadrotors), over real UDP, with the shipped config.

Runs when a PX4 build is found (``MAVLIFT_PX4_BUILD``, else ``../shared/px4-sitl`` beside the repository) and is
skipped with the reason otherwise. Instance numbers are chosen free at run time (``free_instance_block``). One
pair of instances is shared by the tests that only need vehicles on the ground (each leaves both landed and
disarmed); the ``--px4-sitl`` launcher path starts its own pair.

What is judged comes from PX4 itself: its HEARTBEATs on a link of the test's own, and its ULog (nav_state,
arming state, offboard_control_mode, failsafe flags) read with pyulog.
"""

from __future__ import annotations

import json
import math
import os
import re
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from mavlift.backends.px4_sitl import (
    Px4Endpoint,
    Px4Sitl,
    Px4StartError,
    find_px4_build,
    free_instance_block,
    lock_holder,
    start_free,
    why_no_px4_build,
)
from mavlift.link import px4
from mavlift.link.clock import MonotonicClock
from mavlift.link.transport import MavlinkLink
from mavlift.offboard.fleet import Fleet
from mavlift.offboard.vehicle import Vehicle

pytestmark = [pytest.mark.px4, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "configs" / "px4_sitl.toml"
LAWS = ("energy", "energy-basic", "pd", "lqr")
NAV_OFFBOARD, NAV_LAND = 14, 18
ARMED = 2  # vehicle_status.arming_state
#: PX4_SIM_SPEED_FACTOR of the shared pair: SIH runs that much faster, and PX4's startup scales COM_OF_LOSS_T
#: and the other loss timeouts by it (the failsafe checks read COM_OF_LOSS_T from the ULog, on PX4's clock).
SPEED = 2.0
HOLD_S = 20.0  # s of vehicle time the fault tests hold at the targets (the fault comes a few s into it)


@pytest.fixture(scope="module")
def px4_build() -> Path:
    build = find_px4_build()
    if build is None:
        pytest.skip(why_no_px4_build())
    pytest.importorskip("pyulog", reason="the px4 tier reads PX4's ULogs (pip install -e '.[test]')")
    return build


@pytest.fixture(scope="module")
def pair(px4_build: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Px4Sitl]:
    """Two SIH instances on a free block, ready; stopped (logs collected) at the end of the module."""
    work = tmp_path_factory.mktemp("px4-pair")
    sitl = start_free(px4_build, work, run_dir=work / "logs", speed_factor=SPEED)
    try:
        sitl.wait_ready(120.0)
        yield sitl
    finally:
        sitl.stop()


def mavlift(*args: str, **kw: object) -> subprocess.Popen[str]:
    # Its own session, as a terminal starts a foreground job: a signal to its group reaches it and its
    # children, never PX4 (which runs in its own sessions).
    return subprocess.Popen([sys.executable, "-m", "mavlift", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True, **kw)  # type: ignore[call-overload]  # fmt: skip


def run_mavlift(*args: str, timeout_s: float = 240.0, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "mavlift", *args], capture_output=True, text=True, timeout=timeout_s,
                          cwd=cwd)  # fmt: skip


class Watch:
    """A link of the test's own to both vehicles (only while no mavlift holds their ports)."""

    def __init__(self, endpoints: list[Px4Endpoint]) -> None:
        self.links = [MavlinkLink(e.url) for e in endpoints]
        self.vehicles = [
            Vehicle(k, e.sysid, link) for k, (e, link) in enumerate(zip(endpoints, self.links, strict=True))
        ]
        self.fleet = Fleet(self.vehicles, MonotonicClock())
        self.fleet.wait_until(lambda: all(v.cache.heartbeat is not None for v in self.vehicles), 15.0, "heartbeats")

    def wait(self, pred: Callable[[], bool], timeout_s: float, what: str) -> None:
        self.fleet.wait_until(pred, timeout_s, what)

    def modes(self) -> list[tuple[px4.Px4Mode | None, bool]]:
        out = []
        for v in self.vehicles:
            hb = v.cache.heartbeat
            out.append((None, False) if hb is None else (hb.value.mode, hb.value.armed))
        return out

    def land_and_disarm(self, timeout_s: float = 90.0) -> None:
        nan = math.nan
        for v in self.vehicles:
            hb = v.cache.heartbeat
            if hb is not None and hb.value.armed:
                self.fleet.command(v, px4.Cmd.NAV_LAND, (0.0, 0.0, 0.0, nan, nan, nan, nan), label="land")
        self.wait(lambda: not any(armed for _, armed in self.modes()), timeout_s, "touchdown and disarm")

    def close(self) -> None:
        for link in self.links:
            link.close()


def wait_for_line(proc: subprocess.Popen[str], pattern: str, timeout_s: float) -> list[str]:
    """Read the process's stderr until a line matches ``pattern``; the lines read. Keeps draining after."""
    assert proc.stderr is not None
    lines: list[str] = []
    deadline = time.monotonic() + timeout_s
    rx = re.compile(pattern)
    while time.monotonic() < deadline:
        r, _, _ = select.select([proc.stderr], [], [], 0.5)
        if r:
            line = proc.stderr.readline()
            if not line:
                break
            lines.append(line)
            if rx.search(line):
                drain = threading.Thread(target=lambda: [lines.append(x) for x in proc.stderr], daemon=True)  # type: ignore[union-attr]
                drain.start()
                return lines
    raise AssertionError(f"no line matching {pattern!r} within {timeout_s:g} s; last: {lines[-5:]}")


def last_heartbeat_armed(run: Path, sysid: int) -> bool:
    """Whether the last autopilot HEARTBEAT of ``sysid`` in the run's tlog says armed (PX4's own word)."""
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(run / "flight.tlog"))
    armed = None
    while (m := log.recv_match(type="HEARTBEAT")) is not None:
        if m.get_srcSystem() == sysid and m.get_srcComponent() == 1:
            armed = bool(m.base_mode & 128)
    assert armed is not None, f"no HEARTBEAT of system {sysid} in the tlog"
    return armed


def summary(run: Path) -> dict[str, object]:
    data: dict[str, object] = json.loads((run / "summary.json").read_text())
    return data


def live_ulogs(sitl: Px4Sitl, instance: int) -> list[Path]:
    return sitl.ulogs(instance)


def read_topics(path: Path) -> dict[str, object]:
    from mavlift.backends.px4_ulog import read_ulog

    return read_ulog(path, ("vehicle_status", "offboard_control_mode", "vehicle_land_detected"))  # type: ignore[return-value]


def com_of_loss_t(path: Path) -> float:
    from pyulog import ULog

    return float(ULog(str(path), ["vehicle_status"]).initial_parameters["COM_OF_LOSS_T"])


# --- status and dry run ----------------------------------------------------------------------------------------


def test_status_and_dry_run(pair: Px4Sitl) -> None:
    k = pair.first_instance
    st = run_mavlift("status", "--px4-instance", str(k), timeout_s=60)
    assert st.returncode == 0, st.stderr
    lines = [ln for ln in st.stdout.splitlines() if ln.startswith("vehicle ")]
    assert len(lines) == 2 and all("disarmed" in ln and "NED" in ln for ln in lines), st.stdout
    for ln, e in zip(lines, pair.endpoints, strict=True):  # each line is the instance it names
        assert f"sysid {e.sysid}, {e.url}" in ln, ln
    dry = run_mavlift("mission", "run", str(CONFIG), "--px4-instance", str(k), "--dry-run", timeout_s=90)
    assert dry.returncode == 0, dry.stderr[-2000:]
    assert "DRY_RUN" in dry.stdout
    w = Watch(pair.endpoints)  # nothing armed by a dry run
    try:
        assert not any(armed for _, armed in w.modes())
    finally:
        w.close()


def test_busy_instance_is_one_line_and_exit_2(pair: Px4Sitl, px4_build: Path, tmp_path: Path) -> None:
    k = pair.first_instance  # taken by the pair
    r = run_mavlift("mission", "run", str(CONFIG), "--px4-sitl", str(px4_build), "--px4-instance", str(k),
                    "--out", str(tmp_path / "run"), timeout_s=60)  # fmt: skip
    assert r.returncode == 2
    err = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(err) == 1 and f"instance {k}" in err[0] and "Traceback" not in r.stderr, r.stderr


# --- a full mission per law ------------------------------------------------------------------------------------


@pytest.mark.parametrize("law", LAWS)
def test_mission_complete(pair: Px4Sitl, law: str, tmp_path: Path) -> None:
    run = tmp_path / "run"
    r = run_mavlift("mission", "run", str(CONFIG), "--px4-instance", str(pair.first_instance), "--law", law,
                    "--out", str(run))  # fmt: skip
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    s = summary(run)
    assert s["exit_status"] == "COMPLETE", s.get("reason")
    w = Watch(pair.endpoints)  # PX4's own word: both landed and disarmed
    try:
        modes = w.modes()
        assert not any(armed for _, armed in modes), (modes, r.stderr[-3000:])
    finally:
        w.close()


# --- the launcher: --px4-sitl, and Ctrl-C ----------------------------------------------------------------------


def test_px4_sitl_ctrl_c_lands_both_then_stops_px4(px4_build: Path, tmp_path: Path) -> None:
    # As a user runs it: from a working folder, into the default run folder, which is relative (runs/<time>-...).
    # PX4 is started inside its instance folder, so a relative path to it once failed every PX4 command.
    k = free_instance_block(2)
    proc = mavlift("mission", "run", str(CONFIG), "--px4-sitl", str(px4_build), "--px4-instance", str(k),
                   "--px4-speed", str(SPEED), cwd=tmp_path)  # fmt: skip
    try:
        wait_for_line(proc, IN_AIR, 150.0)
        os.killpg(proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C does: the foreground group
        out, _ = proc.communicate(timeout=400)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 1, out[-2000:]
    runs = sorted((tmp_path / "runs").iterdir())
    assert len(runs) == 1, f"expected one run folder under runs/, found {runs}"
    run = runs[0]
    assert summary(run)["exit_status"] == "USER_ABORT"
    for i in (k, k + 1):
        assert lock_holder(i) is None, f"PX4 instance {i} still runs after mavlift exited"
        assert (run / f"px4-{i}.log").is_file()
        ulogs = sorted(run.glob(f"px4-{i}*.ulg"))
        assert ulogs, f"no ULog of instance {i} in the run folder"
        logs = read_topics(ulogs[-1])
        st = logs["vehicle_status"]
        nav, arm = st["nav_state"], st["arming_state"]  # type: ignore[index]
        flew_offboard = [j for j in range(len(nav)) if nav[j] == NAV_OFFBOARD and arm[j] == ARMED]
        assert flew_offboard, f"instance {i} never flew OFFBOARD"
        after = range(flew_offboard[-1], len(nav))
        assert any(nav[j] == NAV_LAND for j in after), f"instance {i} did not land after the interrupt"
        landed = logs["vehicle_land_detected"]
        assert bool(landed["landed"][-1]), f"instance {i}: PX4's land detector did not say landed"  # type: ignore[index]
        # PX4's logger closes the file at the disarm (SDLOG_MODE 0), so the disarmed vehicle_status sample may be
        # missing from the ULog; PX4's last HEARTBEAT in the bridge's tlog says it too.
        assert arm[-1] != ARMED or not last_heartbeat_armed(run, i + 1), f"instance {i} was still armed at the end"


# --- loss of the bridge: kill -9 and a frozen link -------------------------------------------------------------


def _failsafe_delay_s(path: Path) -> tuple[float, float, float]:
    """(PX4 time of the last offboard setpoint, of the exit from OFFBOARD, COM_OF_LOSS_T) from a ULog."""
    logs = read_topics(path)
    st = logs["vehicle_status"]
    ocm = logs["offboard_control_mode"]
    nav, arm = st["nav_state"], st["arming_state"]  # type: ignore[index]
    t = st.t_s  # type: ignore[attr-defined]
    # The armed OFFBOARD stretch (once disarmed, nav_state returns to the OFFBOARD intent).
    j = max(j for j in range(len(nav)) if nav[j] == NAV_OFFBOARD and arm[j] == ARMED)
    t_exit = float(t[j + 1]) if j + 1 < len(t) else math.inf
    t_last = float(ocm.t_s[ocm.t_s <= t_exit].max())  # type: ignore[attr-defined]
    return t_last, t_exit, com_of_loss_t(path)


#: A status line of the flight phase with both vehicles armed in OFFBOARD and within 0.9 m of their targets:
#: both are in the air (they start ~3.2 m away). A fault before lift-off would be a fault on the ground, where
#: PX4's failsafe disarms instead of holding.
IN_AIR = r"^\[\s*fly\] \| UAV1 OFFBOARD ARMED e=0\.[0-8]\d*m \| UAV2 OFFBOARD ARMED e=0\.[0-8]\d*m"


def _fly_until_flying(pair: Px4Sitl, tmp_path: Path, *extra: str) -> tuple[subprocess.Popen[str], Path]:
    run = tmp_path / "run"
    proc = mavlift("mission", "run", *extra, "--out", str(run))
    wait_for_line(proc, IN_AIR, 150.0)
    return proc, run


def test_kill_9_of_the_bridge_leaves_px4_in_its_failsafe(pair: Px4Sitl, tmp_path: Path) -> None:
    cfg = _config_variant(tmp_path / "hold.toml")
    proc, _ = _fly_until_flying(pair, tmp_path, str(cfg), "--px4-instance", str(pair.first_instance))
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    w = Watch(pair.endpoints)  # the bridge's ports are free again
    try:
        w.wait(lambda: all(m is not px4.Px4Mode.OFFBOARD and m is not None for m, _ in w.modes()), 20.0,
               "both out of OFFBOARD")  # fmt: skip
        modes = w.modes()
        assert all(armed for _, armed in modes), f"a vehicle disarmed in the air: {modes}"
        time.sleep(0.5)
        for i in pair.instance_numbers:
            t_last, t_exit, loss_t = _failsafe_delay_s(live_ulogs(pair, i)[-1])
            # PX4's own clock (its ULog): the last setpoint it got, and the switch to its failsafe mode.
            print(
                f"kill -9: instance {i} left OFFBOARD {t_exit - t_last:.2f} s after its last setpoint "
                f"(COM_OF_LOSS_T {loss_t:g} s); now {modes}"
            )
            assert t_exit - t_last <= loss_t + 1.0, (i, t_last, t_exit, loss_t)
        w.land_and_disarm()
    finally:
        w.close()


class FreezableRelay:
    """A loopback UDP relay between PX4 and mavlift: PX4 sends to ``px4_side`` (its API remote port), mavlift
    listens on ``bridge_port``. ``freeze()`` drops everything mavlift sends from then on; PX4's traffic to
    mavlift still flows (a link that is dead in one direction)."""

    def __init__(self, instance: int) -> None:
        self.px4_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.px4_side.bind(("127.0.0.1", 14540 + instance))
        self.to_bridge = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.to_bridge.bind(("127.0.0.1", 0))
        self.bridge_port = self._free_port()
        self.px4_addr: tuple[str, int] | None = None
        self.frozen = threading.Event()
        self.dropped = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    @staticmethod
    def _free_port() -> int:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            return int(s.getsockname()[1])

    def _run(self) -> None:
        while not self._stop.is_set():
            r, _, _ = select.select([self.px4_side, self.to_bridge], [], [], 0.1)
            for s in r:
                data, addr = s.recvfrom(65536)
                if s is self.px4_side:
                    self.px4_addr = addr
                    self.to_bridge.sendto(data, ("127.0.0.1", self.bridge_port))
                elif self.frozen.is_set():
                    self.dropped += 1
                elif self.px4_addr is not None:
                    self.px4_side.sendto(data, self.px4_addr)

    def freeze(self) -> None:
        self.frozen.set()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.px4_side.close()
        self.to_bridge.close()


def _config_variant(path: Path, *, links: list[tuple[str, int]] | None = None, hold_s: float = HOLD_S) -> Path:
    """The shipped config, holding at the targets for ``hold_s`` (so a fault lands in flight, not after the
    mission settled), with its two vehicles' url and sysid replaced if ``links`` (mavlift behind relays)."""
    text = CONFIG.read_text()
    if links is not None:
        urls = iter(f'url = "{u}"' for u, _ in links)
        sysids = iter(f"sysid = {s}" for _, s in links)
        text = re.sub(r'^url = ".*?"', lambda _: next(urls), text, flags=re.M)
        text = re.sub(r"^sysid = \d+", lambda _: next(sysids), text, flags=re.M)
    text = re.sub(r"^\[mission\]", f"[mission]\nhold_s = {hold_s}", text, flags=re.M)
    path.write_text(text)
    return path


def test_frozen_link_ends_named_and_safe(pair: Px4Sitl, tmp_path: Path) -> None:
    relays = [FreezableRelay(i) for i in pair.instance_numbers]
    links = [(f"udpin://127.0.0.1:{r.bridge_port}", e.sysid) for r, e in zip(relays, pair.endpoints, strict=True)]
    cfg = _config_variant(tmp_path / "relayed.toml", links=links)
    proc = None
    try:
        proc, run = _fly_until_flying(pair, tmp_path, str(cfg))
        for r in relays:
            r.freeze()
        t_freeze = time.monotonic()
        _, err = proc.communicate(timeout=300)
        wall = time.monotonic() - t_freeze
        s = summary(run)
        # Named: PX4 left OFFBOARD for its failsafe when the setpoints stopped, and mavlift says so.
        assert proc.returncode == 1, err[-2000:]
        # SATURATED too: PX4's failsafe descends at once, and the law, still computing from PX4's telemetry,
        # can saturate (0.5 s of vehicle time) before the 1 Hz HEARTBEAT shows the mode change.
        assert s["exit_status"] in ("OFFBOARD_LOST", "LINK_LOST", "SATURATED"), s
        assert s.get("reason"), s
        assert all(r.dropped > 0 for r in relays)
        assert wall < 60.0
    finally:
        if proc is not None and proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        for r in relays:
            r.close()
    w = Watch(pair.endpoints)
    try:
        modes = w.modes()
        # Safe: no vehicle armed in OFFBOARD without setpoints: each is armed in PX4's failsafe mode, or PX4 has
        # already brought it down and disarmed it (then its nav_state returns to the OFFBOARD intent: seen at
        # speed factor 2, where more PX4 time passes before this look).
        assert all(not armed or m is not px4.Px4Mode.OFFBOARD for m, armed in modes), modes
        for i in pair.instance_numbers:
            t_last, t_exit, loss_t = _failsafe_delay_s(live_ulogs(pair, i)[-1])
            print(
                f"frozen link: instance {i} left OFFBOARD {t_exit - t_last:.2f} s after its last setpoint; "
                f"mavlift: {s['exit_status']} ({s.get('reason')}) after {wall:.1f} s; now {modes}"
            )
            assert t_exit - t_last <= loss_t + 1.0, (i, t_last, t_exit, loss_t)
        w.land_and_disarm()
    finally:
        w.close()


# --- mavlift px4 start / stop -----------------------------------------------------------------------------------


def test_px4_start_leaves_it_running_and_stop_collects_its_logs(px4_build: Path, tmp_path: Path) -> None:
    # A relative --dir, given from a working folder, as the --help examples do (runs/px4).
    d = tmp_path / "runs" / "px4"
    k = free_instance_block(1)
    r = run_mavlift("px4", "start", str(px4_build), "--instance", str(k), "--count", "1", "--dir", "runs/px4",
                    timeout_s=150, cwd=tmp_path)  # fmt: skip
    try:
        assert r.returncode == 0, r.stderr
        ep = Px4Endpoint.of(k)
        assert f"instance {k}: sysid {ep.sysid} on {ep.url}" in r.stdout
        holder = lock_holder(k)
        assert holder is not None and holder > 0, "the instance did not outlive `px4 start`"
        st = run_mavlift("status", "--url", ep.url, "--sysid", str(ep.sysid), timeout_s=60)
        assert st.returncode == 0 and "disarmed" in st.stdout, st.stderr
    finally:
        stop = run_mavlift("px4", "stop", "runs/px4", timeout_s=60, cwd=tmp_path)
    assert stop.returncode == 0, stop.stderr
    assert lock_holder(k) is None
    assert (d / f"px4-{k}.log").is_file() and (d / f"px4-{k}.ulg").is_file()
    assert not (d / "px4-sitl.json").exists()


GRACE_S = 30.0


def test_external_mode_waits_for_its_simulator_and_stops_at_once(px4_build: Path, tmp_path: Path) -> None:
    k = free_instance_block(1)
    sitl = Px4Sitl(px4_build, k, 1, "external", tmp_path / "w", run_dir=tmp_path / "run")
    try:
        sitl.start()
        assert lock_holder(k) == sitl.instances[0].proc.pid  # type: ignore[union-attr]
        with pytest.raises(Px4StartError) as info:
            sitl.wait_ready(4.0)  # no simulator listens on TCP 4560+k
        assert f"still waiting for a simulator on TCP 127.0.0.1:{4560 + k}" in str(info.value)
    finally:
        t0 = time.monotonic()
        sitl.stop(term_timeout_s=GRACE_S)
        took = time.monotonic() - t0
    # SIGKILL at once, not SIGTERM and the grace period (PX4 waiting for its simulator does not act on SIGTERM):
    # a long grace makes the two far apart whatever the machine's load.
    code = sitl.instances[0].proc.returncode  # type: ignore[union-attr]
    assert code == -signal.SIGKILL and took < GRACE_S, f"stop took {took:.1f} s (PX4 exit {code}): not SIGKILL at once"
    assert lock_holder(k) is None
    assert (tmp_path / "run" / f"px4-{k}.log").is_file()
