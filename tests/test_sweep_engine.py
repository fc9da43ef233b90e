"""The sweep engine on a real Dask cluster (one LocalCluster of 2 worker processes for the module, reached over
loopback TCP as a cluster of one's own is): a small sweep end to end through the command (its own
LocalCluster), resume after an interrupted sweep, and a worker SIGKILLed mid-run: there the mission is a real
``mavlift mission run`` subprocess flying the bundled emulator in lockstep."""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import sqlite3
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

pytest.importorskip("distributed")

from mavlift.sweep.engine import run_sweep
from mavlift.sweep.spec import load_sweep_spec
from mavlift.sweep.store import STORE_NAME, ResultStore, RunRow

pytestmark = pytest.mark.integration
REPO = Path(__file__).resolve().parents[1]

# Group 1 with a short flight: the targets 0.4 m from the start, a wide band, a short hold (one mission ~10 s).
SHORT_MISSION = (REPO / "configs" / "paper_group1.toml").read_text().replace(
    "y1d = 2.0\nz1d = 10.0\ny2d = 4.0\nz2d = 10.0", "y1d = 0.4\nz1d = 8.0\ny2d = 2.4\nz2d = 8.0"
) + "\n[mission]\nsettle_band_m = 0.15\nsettle_hold_s = 0.5\nstream_before_offboard_s = 1.1\ntimeout_s = 40.0\n"


@pytest.fixture(scope="module")
def cluster() -> Iterator[str]:
    import dask
    from distributed import LocalCluster

    # A worker that dies hands its task to another: this many times (a scheduler's own setting).
    with dask.config.set({"distributed.scheduler.allowed-failures": 2}):
        lc = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, silence_logs=logging.ERROR,
                          scheduler_kwargs={"dashboard": False})  # fmt: skip
    try:
        yield lc.scheduler_address
    finally:
        lc.close()


def _spec(tmp_path: Path, sweep: str, axes: str) -> Path:
    base = tmp_path / "short.toml"
    base.write_text(SHORT_MISSION)
    p = tmp_path / "sweep.toml"
    p.write_text(f'[sweep]\nbase = "short.toml"\n{sweep}\n[axes]\n{axes}\n')
    return p


def _rows(out: Path) -> list[dict]:
    with ResultStore(out / STORE_NAME) as s:
        return s.rows()


def test_a_small_sweep_end_to_end_through_the_command(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                       cluster: str) -> None:  # fmt: skip
    # `mavlift sweep` as a user runs it (offline: no mission), on the module's LocalCluster through --cluster (a
    # cluster of its own would cost its start and its workers' imports again)
    from mavlift.cli import main

    p = _spec(tmp_path, 'target = "offline"', 'law = ["energy", "pd"]\n"plant.m3" = [4.5, 5.5]')
    out = tmp_path / "out"
    code = main(["sweep", str(p), "--cluster", cluster, "--out", str(out)])
    text = capsys.readouterr().out
    rows = _rows(out)
    assert code == 0 and len(rows) == 4 and all(r["status"] == "done" for r in rows), text
    assert {(r["values"]["law"], r["values"]["plant.m3"]) for r in rows} == {
        (law, m3) for law in ("energy", "pd") for m3 in (4.5, 5.5)
    }
    for r in rows:  # the swing of an offline run: its own trajectory, th1..th3 < 90 deg
        assert r["swing_source"] == "offline" and 0.0 < r["peak_swing_deg"] < 90.0
        assert r["success"] == (r["exit_status"] == "COMPLETE" and r["final_error_m"] < 0.05)
    # the table: a line per axis value, with its share of successful runs
    for law in ("energy", "pd"):
        share = sum(r["success"] for r in rows if r["values"]["law"] == law) / 2
        assert any(line.split()[:5] == ["law", law, "2", "0", f"{share:.0%}"] for line in text.splitlines()), text
    assert (out / "sweep.toml").read_text() == p.read_text()


def test_resume_after_an_interrupted_sweep_reruns_no_finished_run(tmp_path: Path, cluster: str) -> None:
    spec = load_sweep_spec(_spec(tmp_path, 'target = "offline"\nchunk = 1',
                                 'law = ["energy", "pd"]\n"plant.m3" = [4.5, 5.0, 5.5]'))  # fmt: skip
    out = tmp_path / "out"
    seen: list[RunRow] = []

    def interrupt_after_two(row: RunRow) -> None:
        seen.append(row)
        if len(seen) == 2:
            raise KeyboardInterrupt  # as a Ctrl-C while the sweep runs

    with pytest.raises(KeyboardInterrupt):
        run_sweep(spec, out, cluster=cluster, out=None, on_row=interrupt_after_two)
    first = {r["run_id"]: r["finished_at"] for r in _rows(out)}
    assert set(first) == {r.run_id for r in seen}  # both recorded, whole; nothing else
    assert sqlite3.connect(out / STORE_NAME).execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    outcome = run_sweep(spec, out, cluster=cluster, out=None, resume=True)
    assert outcome.skipped == 2 and outcome.done == 4
    rows = _rows(out)
    assert sorted(r["run_id"] for r in rows) == sorted(r.run_id for r in spec.runs())
    for run_id, t in first.items():
        again = next(r for r in rows if r["run_id"] == run_id)
        assert again["finished_at"] == t  # not written again ...
        assert len((out / "attempts" / f"offline-{run_id}-1").read_text().splitlines()) == 1  # ... nor run again
    assert run_sweep(spec, out, cluster=cluster, out=None, resume=True).done == 0


def _pids_with(text: str) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            with contextlib.suppress(OSError):
                if text in (d / "cmdline").read_bytes().decode(errors="replace"):
                    out.append(int(d.name))
    return out


def _children(pid: int) -> list[int]:
    with contextlib.suppress(OSError):
        return [int(x) for x in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    return []


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_a_worker_killed_mid_run_ends_with_the_run_retried_and_nothing_left(tmp_path: Path, cluster: str) -> None:
    spec = load_sweep_spec(_spec(tmp_path, 'target = "emulator"\nfast_emulator = true\ntimeout_s = 120\nretries = 2',
                                 'law = ["pd"]'))  # fmt: skip
    out = tmp_path / "out"
    (run,) = spec.runs()
    attempts = out / "attempts" / run.run_id
    killed: dict[str, list[int]] = {}

    def kill_the_worker_once_the_mission_flies() -> None:
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline and not killed:
            if attempts.exists() and (line := attempts.read_text().splitlines()):
                worker = int(line[0].split()[1])
                missions = _pids_with(str(out / "inputs" / run.run_id))
                emulators = [c for m in missions for c in _children(m)]
                # the mission has started its emulator and flies
                if emulators and (out / "runs" / run.run_id / "control.csv").exists():
                    time.sleep(1.0)
                    os.kill(worker, signal.SIGKILL)
                    killed["pids"] = missions + emulators
                    return
            time.sleep(0.1)

    killer = threading.Thread(target=kill_the_worker_once_the_mission_flies, daemon=True)
    killer.start()
    outcome = run_sweep(spec, out, cluster=cluster, out=None)
    killer.join(5.0)
    assert killed, "the run ended before the worker could be killed"
    assert (outcome.done, outcome.failed) == (1, 0)
    (row,) = _rows(out)
    assert row["status"] == "done" and row["attempts"] == 2, row
    import json

    # the row is the second attempt's own record: its verdict and final error from its summary.json
    summary = json.loads((Path(row["run_dir"]) / "summary.json").read_text())
    assert row["exit_status"] == summary["exit_status"] and summary["config"]["law"] == "pd"
    assert row["final_error_m"] == max(summary["final_error_m"])
    assert row["success"] == (summary["exit_status"] == "COMPLETE")
    assert (out / "runs" / f"{run.run_id}.attempt1").is_dir()  # the killed attempt's folder, kept
    # The killed attempt's mission and emulator ended with their worker (they land the vehicles first).
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline and any(_alive(p) for p in killed["pids"]):
        time.sleep(0.2)
    assert not [p for p in killed["pids"] if _alive(p)]
    assert not [p for p in _pids_with(str(out)) if _alive(p)]
