"""A terminal's Ctrl-C lands the vehicles: the backend mavlift starts lives in a process group of its own.

A terminal sends SIGINT to its whole foreground process group. The test starts ``mavlift mission run --emulator``
in a new session (a group of its own, as a shell's job is), waits until it flies, and sends SIGINT to that whole
group with ``os.killpg``. Before the fix the emulator, a member of mavlift's group, died of it at once and the
vehicles were left armed in AUTO.LAND (issue 13). Checked from the outside: the exit status, the run folder's
summary, the tlog's last HEARTBEATs, the complete control log, and no emulator left running.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "paper_group1.toml"
MAV_MODE_FLAG_SAFETY_ARMED = 128


def last_heartbeats(tlog: Path) -> dict[int, object]:
    """The last autopilot HEARTBEAT of each vehicle (system 1 and 2) in a tlog."""
    log = mavutil.mavlink_connection(str(tlog))
    last: dict[int, object] = {}
    while (m := log.recv_match(type="HEARTBEAT")) is not None:
        if m.get_srcComponent() == 1 and m.get_srcSystem() in (1, 2):
            last[m.get_srcSystem()] = m
    return last


def kill_groups(pgids: list[int]) -> None:
    """Leave nothing behind when a test fails: SIGKILL the emulator groups this test saw started."""
    for g in pgids:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(g, signal.SIGKILL)


def group_members(pgid: int) -> list[int]:
    """Pids of the living (not zombie) processes in process group ``pgid`` (from /proc)."""
    pids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            pids.append(int(d.name))
    return pids


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc to find the emulator's process group")
def test_sigint_to_the_whole_group_lands_both_and_stops_the_emulator(tmp_path: Path) -> None:
    out = tmp_path / "run"
    p = subprocess.Popen(
        [sys.executable, "-m", "mavlift", "mission", "run", str(CONFIG), "--emulator", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True, cwd=tmp_path,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )  # fmt: skip
    stderr_lines: list[str] = []

    def read_stderr() -> None:
        assert p.stderr is not None
        for line in p.stderr:
            stderr_lines.append(line)

    def flying() -> bool:
        # 600 control steps (2.4 s of flight at 250 Hz) in the fly phase: well off the ground. Read from the log,
        # not the once-a-wall-second status line: in lockstep on a quiet machine the whole flight takes about two
        # wall seconds.
        csv_path = out / "control.csv"
        return csv_path.exists() and sum(1 for ln in csv_path.open() if ln.endswith(",fly\n")) > 600

    reader = threading.Thread(target=read_stderr, daemon=True)
    reader.start()
    emulator_pids: list[int] = []
    try:
        deadline = time.monotonic() + 120
        while not flying() and time.monotonic() < deadline and p.poll() is None:
            time.sleep(0.05)
        assert flying() and p.poll() is None, "the mission never reached the fly phase:\n" + "".join(stderr_lines[-20:])
        assert os.getpgid(p.pid) == p.pid
        # The emulator is mavlift's child but not in its group: the terminal's SIGINT does not reach it.
        children = [int(c) for c in Path(f"/proc/{p.pid}/task/{p.pid}/children").read_text().split()]
        emulator_pids = [c for c in children if os.getpgid(c) != p.pid]
        assert emulator_pids, "the emulator runs in a process group of its own"
        os.killpg(p.pid, signal.SIGINT)  # as a terminal's Ctrl-C: the whole foreground group
        p.wait(timeout=300)  # stderr belongs to the reader thread: no communicate()
        assert p.stdout is not None
        stdout = p.stdout.read()
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
        kill_groups([g for g in emulator_pids if group_members(g)])
    reader.join(10)
    stderr = "".join(stderr_lines)
    # docs/offboard.md: a user abort ends "failed safely", exit 1, with the status USER_ABORT.
    assert p.returncode == 1, stderr
    assert "exit status: USER_ABORT" in stdout, stdout
    assert "landing both vehicles" in stderr
    assert "LINK_LOST" not in stderr and "abort incomplete" not in stderr, stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["exit_status"] == "USER_ABORT"
    hb = last_heartbeats(out / "flight.tlog")
    assert set(hb) == {1, 2}, "both vehicles heard to the end"
    assert all(not m.base_mode & MAV_MODE_FLAG_SAFETY_ARMED for m in hb.values()), "both landed and disarmed"
    rows = (out / "control.csv").read_text().splitlines()
    assert len(rows) - 1 == summary["steps"], "the control log holds every step"
    # mavlift stopped the emulator after the landing: nothing of its group is left.
    for pid in emulator_pids:
        deadline = time.monotonic() + 30.0
        while group_members(pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not group_members(pid), f"the emulator (pid {pid}) outlived mavlift"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_a_sigkilled_mavlift_leaves_no_emulator_behind(tmp_path: Path) -> None:
    out = tmp_path / "run"
    p = subprocess.Popen(
        [sys.executable, "-m", "mavlift", "mission", "run", str(CONFIG), "--emulator", "--out", str(out)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True, cwd=tmp_path,
    )  # fmt: skip
    children: list[int] = []
    try:
        deadline = time.monotonic() + 120
        while not (out / "emulator.log").exists() or "ready" not in (out / "emulator.log").read_text():
            assert time.monotonic() < deadline and p.poll() is None, "the emulator never got ready"
            time.sleep(0.1)
        children = [int(c) for c in Path(f"/proc/{p.pid}/task/{p.pid}/children").read_text().split()]
        assert children, "mavlift started no emulator"
        p.send_signal(signal.SIGKILL)
        p.wait(10)
        for pid in children:
            deadline = time.monotonic() + 30.0
            while group_members(pid) and time.monotonic() < deadline:
                time.sleep(0.05)
            assert not group_members(pid), f"the emulator (pid {pid}) outlived a SIGKILLed mavlift"
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
        kill_groups([g for g in children if group_members(g)])
