"""Crash safety and recovery: the bridge is SIGKILLed mid-flight, and then a new one takes over.

One lockstep emulator (``python -m sim_plant``) serves the whole module, to keep its start-up cost once. Each
test flies ``mavlift mission run`` as a real subprocess against it, kills it with SIGKILL once both vehicles
are armed in OFFBOARD and off their supports, and checks from the outside: the emulator's own state and
clock through its sim-control socket, and the dead run's files. Then a second bridge recovers: ``mavlift land
--all`` or ``mavlift mission run --resume``.
"""

from __future__ import annotations

import csv
import json
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavutil

from mavlift.backends.emulator_process import EmulatorProcess, open_link_pair, start_emulator

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "paper_group1.toml"
COM_OF_LOSS_T = 1.0  # the emulator's default, as PX4's (docs/emulator.md)
HOLD = "AUTO.LOITER"


class Rig:
    """The emulator and the two UDP ports its vehicles send to, where each bridge in turn listens."""

    def __init__(self, emu: EmulatorProcess, port: int) -> None:
        self.emu = emu
        self.urls = ["--url", f"udpin://127.0.0.1:{port}", "--url", f"udpin://127.0.0.1:{port + 1}"]

    def control(self, **req: Any) -> dict[str, Any]:
        reply = self.emu.control(req)
        assert reply.get("ok"), reply
        return reply

    def state(self) -> dict[str, Any]:
        return self.control(cmd="state")

    def bridge(self, *args: str) -> subprocess.Popen[str]:
        return subprocess.Popen([sys.executable, "-m", "mavlift", *args, *self.urls], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, cwd=ROOT)  # fmt: skip

    def cli(self, *args: str, timeout: float = 90.0) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-m", "mavlift", *args, *self.urls], capture_output=True, text=True,
                              timeout=timeout, cwd=ROOT)  # fmt: skip


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Rig]:
    l1, l2 = open_link_pair()
    port = l1.endpoint.port
    l1.close()
    l2.close()  # each bridge binds them next (a small window; the pair was free a moment ago)
    # COM_OBL_RC_ACT = 5: the offboard-loss failsafe flies Hold (PX4's default 0 is Position).
    emu = start_emulator(CONFIG, port, lockstep=True, extra_toml="\n[autopilot.params]\nCOM_OBL_RC_ACT = 5\n",
                         log_dir=tmp_path_factory.mktemp("emulator"))  # fmt: skip
    try:
        rig = Rig(emu, port)
        deadline = time.monotonic() + 60
        while True:  # its control socket answers once it is up (imports and compiled kernels take seconds)
            emu.check_alive()
            try:
                rig.control(cmd="ping")
                break
            except TimeoutError:
                assert time.monotonic() < deadline, "the emulator never answered on its control socket"
        yield rig
    finally:
        emu.stop()


def fly_rows(csv_path: Path) -> int:
    try:
        return sum(1 for ln in csv_path.open() if ln.endswith(",fly\n"))
    except FileNotFoundError:
        return 0


def kill_in_flight(rig: Rig, out: Path, min_fly_rows: int) -> tuple[float, float, float, dict[str, Any]]:
    """Fly a mission, SIGKILL the bridge once both vehicles are armed, OFFBOARD and airborne, and wait for the
    emulator's failsafe. Returns (emulator time just after the kill, emulator time when both had left OFFBOARD,
    wall seconds that took, the emulator's state then)."""
    p = rig.bridge("mission", "run", str(CONFIG), "--out", str(out))
    try:
        deadline = time.monotonic() + 60
        while True:
            assert time.monotonic() < deadline, "the mission never got both vehicles flying OFFBOARD"
            assert p.poll() is None, p.communicate()[1]
            vs = rig.state()["vehicles"]
            flying = all(v["armed"] and v["mode"] == "OFFBOARD" and not v["on_support"] for v in vs)
            if flying and fly_rows(out / "control.csv") >= min_fly_rows:
                break
            time.sleep(0.05)
        p.send_signal(signal.SIGKILL)
        p.wait(5)
    finally:
        if p.poll() is None:
            p.kill()
        p.communicate()
    wall0 = time.monotonic()
    t_kill = rig.state()["t_s"]
    while True:
        st = rig.state()
        if all(v["mode"] != "OFFBOARD" for v in st["vehicles"]):
            return t_kill, st["t_s"], time.monotonic() - wall0, st
        assert time.monotonic() - wall0 < 60, "the emulator never left OFFBOARD after the bridge died"
        time.sleep(0.005)


def tlog_records(path: Path) -> int:
    """Walk the tlog record by record (8-byte timestamp + one MAVLink frame); it must end on a record's end."""
    data = path.read_bytes()
    pos = n = 0
    while pos < len(data):
        magic = data[pos + 8]
        length = data[pos + 9]
        if magic == 0xFD:
            size = 12 + length + (13 if data[pos + 10] & 1 else 0)
        else:
            assert magic == 0xFE, f"record {n} at byte {pos}: no MAVLink frame"
            size = 8 + length
        pos += 8 + size
        n += 1
    assert pos == len(data), f"the last record is cut: {pos - len(data)} bytes missing"
    return n


def check_killed_run_logs(out: Path) -> None:
    text = (out / "control.csv").read_text()
    assert text.endswith("\n"), "every control.csv line is whole"
    rows = list(csv.reader(text.splitlines()))
    head, body = rows[0], rows[1:]
    assert head[0] == "t" and head[-1] == "phase"
    assert body and all(len(r) == len(head) for r in body), "every row has every column"
    assert "fly" in {r[-1] for r in body}
    [float(x) for x in body[-1][:-1]]  # the last row parses as numbers
    records = tlog_records(out / "flight.tlog")
    log = mavutil.mavlink_connection(str(out / "flight.tlog"))
    count = 0
    while log.recv_msg() is not None:
        count += 1
    assert count > 0 and count == records, (count, records)
    assert not (out / "summary.json").exists(), "a SIGKILLed run writes no summary"


def test_sigkill_failsafe_logs_stay_valid_refuse_then_land_all(rig: Rig, tmp_path: Path) -> None:
    assert all(not v["armed"] and v["on_support"] for v in rig.state()["vehicles"])
    timeouts0 = rig.control(cmd="stats")["lockstep"]["timeouts"]
    out = tmp_path / "run1"
    t_kill, t_fs, wall_s, st = kill_in_flight(rig, out, min_fly_rows=250)
    # The failsafe fires COM_OF_LOSS_T after the last setpoint, in emulator time: lockstep waited for the dead
    # bridge (time stood still) until its gate timed out, then ran free into the offboard-loss failsafe.
    assert COM_OF_LOSS_T - 0.1 <= t_fs - t_kill <= COM_OF_LOSS_T + 0.2, (t_kill, t_fs)
    # A dead bridge does not stall the emulator: its lockstep gate timed out (wall time, 0.5 s) and it ran on
    # (kill_in_flight waited for that with a generous bound; how long it took is the machine's load).
    assert rig.control(cmd="stats")["lockstep"]["timeouts"] > timeouts0, f"no gate timed out ({wall_s:.1f} s)"
    for v in st["vehicles"]:
        assert v["armed"] and v["mode"] == HOLD and v["failsafe"] and not v["on_support"], v
    check_killed_run_logs(out)

    # Without --resume a mission refuses armed vehicles: one line, exit 2, nothing sent to them.
    accepted0 = rig.control(cmd="stats")["setpoints_accepted"]
    r = rig.cli("mission", "run", str(CONFIG), "--out", str(tmp_path / "refused"))
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and "already armed" in r.stderr and "--resume" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    after = rig.state()["vehicles"]
    assert all(v["armed"] and v["mode"] == HOLD for v in after), after
    assert rig.control(cmd="stats")["setpoints_accepted"] == accepted0
    # The dead run's folder is never written into by a new run.
    r = rig.cli("mission", "run", str(CONFIG), "--resume", "--out", str(out))
    assert r.returncode == 2 and "already holds a run" in r.stderr, r.stderr

    r = rig.cli("land", "--all")
    assert r.returncode == 0, r.stderr
    assert r.stdout.count("landed and disarmed") == 2, r.stdout
    assert all(not v["armed"] and v["on_support"] for v in rig.state()["vehicles"])


def test_sigkill_then_resume_flies_to_the_targets_and_lands(rig: Rig, tmp_path: Path) -> None:
    assert all(not v["armed"] and v["on_support"] for v in rig.state()["vehicles"])
    _, _, _, st = kill_in_flight(rig, tmp_path / "run1", min_fly_rows=600)
    assert all(v["armed"] and v["mode"] == HOLD and not v["on_support"] for v in st["vehicles"]), st
    q_killed = st["q"]
    out = tmp_path / "resumed"
    # mission.hold_s: hold at the targets for 20 s of vehicle time after OFFBOARD (group 1 settles in ~11 s).
    cfg = tmp_path / "hold.toml"
    cfg.write_text(CONFIG.read_text() + "\n[mission]\nhold_s = 20.0\n")
    r = rig.cli("mission", "run", str(cfg), "--resume", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "COMPLETE" in r.stdout
    summary = json.loads((out / "summary.json").read_text())
    assert summary["exit_status"] == "COMPLETE" and summary["resumed"] is True
    target = [2.0, 10.0, 4.0, 10.0]  # paper group 1's targets
    assert all(abs(e) < 0.05 for e in summary["final_error_m"]), summary["final_error_m"]
    assert all(not v["armed"] and v["on_support"] for v in rig.state()["vehicles"]), "landed and disarmed"
    with (out / "control.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    # It took the vehicles over where the failsafe held them, not from the scenario's start on the supports.
    first = [float(rows[0][k]) for k in ("y1", "z1", "y2", "z2")]
    assert all(abs(a - b) < 0.2 for a, b in zip(first, q_killed[:4], strict=True)), (first, q_killed)
    assert first[1] > 8.1 and first[3] > 8.1 and first != target
    # OFFBOARD only after more than 1 s of setpoint stream, and no arming command was sent.
    t_stream = next(float(r["t"]) for r in rows if r["phase"] == "stream")
    t_fly = next(float(r["t"]) for r in rows if r["phase"] == "fly")
    assert t_fly - t_stream > 1.0
    t_land = next(float(r["t"]) for r in rows if r["phase"] == "land")
    # The hold counts from the switch, which the first flight row follows by up to a control period (4 ms).
    assert t_land - t_fly >= 20.0 - 0.004, "landed before mission.hold_s was over"
    log = mavutil.mavlink_connection(str(out / "flight.tlog"))
    arms = setpoints = 0
    newest_ms = 0  # the newest autopilot timestamp the bridge had received
    while (m := log.recv_msg()) is not None:
        if m.get_type() == "SET_ATTITUDE_TARGET":
            # Lockstep's contract: a setpoint carries the vehicle time of the telemetry it answers.
            assert 0 < m.time_boot_ms <= newest_ms, (m.time_boot_ms, newest_ms)
            setpoints += 1
        elif m.get_type() == "COMMAND_LONG":
            arms += m.command == mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM and m.param1 == 1
        elif hasattr(m, "time_boot_ms"):
            newest_ms = max(newest_ms, m.time_boot_ms)
        elif hasattr(m, "time_usec"):
            newest_ms = max(newest_ms, m.time_usec // 1000)
    assert arms == 0, "a resumed mission never arms"
    assert setpoints > 1000


@pytest.mark.parametrize(
    ("mission", "needle"),
    [("hold_s = -1.0", "mission.hold_s: must be a non-negative number"),
     ("hold_s = 200.0", "mission.hold_s: 200 s must be less than timeout_s (150 s)")],
)  # fmt: skip
def test_bad_hold_s_is_one_line_exit_2(tmp_path: Path, mission: str, needle: str) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text(CONFIG.read_text() + f"\n[mission]\n{mission}\n")
    r = subprocess.run([sys.executable, "-m", "mavlift", "mission", "run", str(cfg), "--emulator", "--out",
                        str(tmp_path / "o")], capture_output=True, text=True, timeout=60, cwd=ROOT)  # fmt: skip
    assert r.returncode == 2 and needle in r.stderr and r.stderr.count("\n") == 1, r.stderr
    assert not (tmp_path / "o").exists()
