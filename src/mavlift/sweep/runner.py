"""One run of a sweep, as a worker executes it, and what is measured from its folder.

A mission target's run is ``python -m mavlift mission run SCENARIO --out RUN_DIR`` with the target's flags
(``--emulator EMULATOR_TOML``, ``--px4-sitl [BUILD]``): the very code path a user runs, in a subprocess in a session
(process group) of its own that dies with the worker (``backends.process.die_with_parent``), stopped by the one
process-group stopper on the run's timeout. So a run that hangs or dies never takes the worker with it, and no
emulator, plant or PX4 is left behind: each stops with the mission process that started it.

An attempt that ends without the run's own verdict (no summary.json: a crash, a timeout, a PX4 that did not
boot) is tried again, up to the sweep's ``retries``; a worker that died mid-run (SIGKILL) has its task given to
another worker by Dask, and the new attempt finds the dead one's folder (kept, renamed ``RUN_ID.attemptK``) and
its line in ``attempts/RUN_ID``. The run folders live in the sweep folder as the worker sees it (a shared
filesystem, or each host's own: docs/sweep.md).

An offline chunk (target ``offline``) runs its scenarios in the worker itself through ``sim.simulate``: a
deterministic computation of mavlift's own, with no process to leave behind; a worker that dies in it loses
the chunk, which Dask runs again elsewhere.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mavlift.sweep.store import RunRow

#: The exit codes of ``mavlift mission run`` that carry a verdict of the run's own (0 COMPLETE, 1 failed safely).
VERDICT_EXITS: frozenset[int] = frozenset({0, 1})


@dataclass(frozen=True)
class RunTask:
    """What a worker needs for one run, self-contained (no path of the client's machine but ``out_dir``, the
    sweep folder as the workers see it): the configs as TOML text, the target, the limits."""

    run_id: str
    values: Mapping[str, Any]
    target: str
    scenario_toml: str
    emulator_toml: str | None
    law: str
    out_dir: str
    timeout_s: float
    retries: int
    px4_build: str = ""


def host_name() -> str:
    return socket.gethostname()


def _note_attempt(out: Path, key: str) -> int:
    """Append this attempt to ``out/attempts/KEY`` (host, pid, time); return its number (1 for the first)."""
    d = out / "attempts"
    d.mkdir(parents=True, exist_ok=True)
    path = d / key
    with path.open("a") as fh:
        fh.write(f"{host_name()} {os.getpid()} {time.time():.3f}\n")
    return len(path.read_text().splitlines())


def _set_aside(run_dir: Path) -> None:
    """A folder left by an earlier attempt (a killed worker, a timeout) becomes ``RUN_ID.attemptK``: kept as the
    record of what happened; ``mission run`` never flies into a folder that holds a flight."""
    if not run_dir.exists():
        return
    k = 1
    while (aside := run_dir.with_name(f"{run_dir.name}.attempt{k}")).exists():
        k += 1
    run_dir.rename(aside)


PX4_TARGETS = ("px4-sih", "px4-3d")


def mission_command(task: RunTask, scenario: Path, emulator: Path | None, run_dir: Path,
                    px4_instance: int | None = None) -> list[str]:  # fmt: skip
    """The ``mavlift mission run`` command line of a run (a PX4 target's on instances ``px4_instance`` and the
    next: ``_attempt`` claims them on this host)."""
    cmd = [sys.executable, "-m", "mavlift", "mission", "run", str(scenario), "--out", str(run_dir)]
    if task.target in ("emulator", "emulator-3d"):
        cmd += ["--emulator", str(emulator)] if emulator is not None else ["--emulator"]
    elif task.target in PX4_TARGETS:
        cmd += ["--px4-sitl", task.px4_build] if task.px4_build else ["--px4-sitl"]
        if px4_instance is not None:
            cmd += ["--px4-instance", str(px4_instance)]
    return cmd


def _attempt(task: RunTask, run_dir: Path, inputs: Path) -> tuple[int | None, str]:
    """One attempt: (exit code, None on timeout; the last line it printed)."""
    from mavlift.backends.process import die_with_parent, stop_process_group
    from mavlift.backends.px4_claim import claimed_block

    scenario = inputs / "scenario.toml"
    emulator = inputs / "emulator.toml" if task.emulator_toml is not None else None
    log = inputs / "mission.log"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    with log.open("ab") as fh:
        # Two workers on one host picked the same free PX4 pair before either's PX4 had started: a lost attempt.
        # The claim lasts until this run's PX4 holds its instances (or the mission has exited).
        with claimed_block(2) if task.target in PX4_TARGETS else contextlib.nullcontext() as claim:
            cmd = mission_command(task, scenario, emulator, run_dir, None if claim is None else claim.first)
            proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=fh, stderr=subprocess.STDOUT, env=env,
                                    start_new_session=True, preexec_fn=die_with_parent)  # fmt: skip
            if claim is not None:
                claim.wait_held(lambda: proc.poll() is None, timeout_s=min(120.0, task.timeout_s))
        try:
            code: int | None = proc.wait(timeout=task.timeout_s)
        except subprocess.TimeoutExpired:
            code = None
        finally:
            # SIGINT first: the mission lands both vehicles and stops its backend; SIGKILL to the group after 20 s.
            stop_process_group(proc, timeout_s=20.0, sig=signal.SIGINT)
    return code, _last_line(log)


def _last_line(path: Path) -> str:
    try:
        lines = [ln for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    return lines[-1][:300] if lines else ""


def execute_run(task: RunTask) -> RunRow:
    """Fly one run (its attempts: module docstring) and measure it. Never raises for a run that fails: the row
    says why (``status`` "failed", ``reason``)."""
    out = Path(task.out_dir)
    run_dir = out / "runs" / task.run_id
    inputs = out / "inputs" / task.run_id
    inputs.mkdir(parents=True, exist_ok=True)
    (inputs / "scenario.toml").write_text(task.scenario_toml)
    if task.emulator_toml is not None:
        (inputs / "emulator.toml").write_text(task.emulator_toml)
    t0 = time.monotonic()
    reason = ""
    attempts = 0
    for _ in range(task.retries + 1):
        attempts = _note_attempt(out, task.run_id)
        if attempts > task.retries + 1:
            reason = reason or "its earlier attempts' workers died"
            break  # earlier attempts (workers that died) used up the limit
        _set_aside(run_dir)
        try:
            code, last = _attempt(task, run_dir, inputs)
        except Exception as exc:  # e.g. no free PX4 instance block on this host right now
            code, last = -1, f"{type(exc).__name__}: {exc}"
        summary = _summary(run_dir)
        if summary is not None and code in VERDICT_EXITS:
            m = run_metrics(run_dir, summary)
            status = str(summary.get("exit_status"))
            return RunRow(task.run_id, task.values, "done", exit_status=status, success=status == "COMPLETE",
                          reason=str(summary.get("reason", "")), metrics=m, wall_s=time.monotonic() - t0,
                          host=host_name(), run_dir=str(run_dir), attempts=attempts)  # fmt: skip
        if code is None:
            reason = f"timeout: no verdict within {task.timeout_s:g} s of wall time (its process group stopped)"
        elif code == 2 and task.target not in ("px4-sih", "px4-3d"):
            # bad input the command named in one line: trying again gives the same answer
            return RunRow(task.run_id, task.values, "failed", reason=f"exit 2: {last}", wall_s=time.monotonic() - t0,
                          host=host_name(), run_dir=str(run_dir), attempts=attempts)  # fmt: skip
        else:
            reason = f"exit {code} without a verdict: {last}"
    return RunRow(task.run_id, task.values, "failed", reason=f"{reason} (after {attempts} attempts)",
                  wall_s=time.monotonic() - t0, host=host_name(), run_dir=str(run_dir),
                  attempts=attempts)  # fmt: skip


def _summary(run_dir: Path) -> dict[str, Any] | None:
    try:
        d = json.loads((run_dir / "summary.json").read_text())
    except (OSError, ValueError):
        return None
    return d if isinstance(d, dict) and d.get("exit_status") else None


# --- metrics ------------------------------------------------------------------------------------------------


def _finite(x: Any) -> float | None:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def swing_from_angles(th_rad: np.ndarray) -> tuple[float | None, float | None, float | None]:
    """(peak of max |th_i|, RMS of the per-sample RMS of th1..th3, peak |th3|) [deg] of an (n, 3) array [rad]."""
    if th_rad.size == 0:
        return None, None, None
    deg = np.degrees(th_rad)
    peak = float(np.max(np.abs(deg)))
    rms = float(np.sqrt(np.mean(deg**2)))
    return peak, rms, float(np.max(np.abs(deg[:, 2])))


def _read_columns(path: Path, names: Sequence[str]) -> dict[str, np.ndarray] | None:
    import csv

    try:
        with path.open(newline="") as fh:
            r = csv.reader(fh)
            head = next(r)
            idx = [head.index(n) for n in names]
            rows = [[row[i] for i in idx] for row in r if len(row) == len(head)]
    except (OSError, StopIteration, ValueError):
        return None
    cols: dict[str, np.ndarray] = {}
    for j, n in enumerate(names):
        try:
            cols[n] = np.array([float(row[j]) for row in rows])
        except ValueError:
            cols[n] = np.array([row[j] for row in rows])
    return cols


def run_metrics(run_dir: Path, summary: Mapping[str, Any]) -> dict[str, Any]:
    """A mission run's metrics: from its summary.json (verdict, final error, settling) and its swing from the
    3-D plant's truth log (plant_truth.csv: while a vehicle is armed and both cables carry load), else from the
    bridge's control.csv (the flight phase)."""
    m = summary.get("metrics") or {}
    fe = summary.get("final_error_m") or m.get("final_error_m")
    out: dict[str, Any] = {
        "final_error_m": max(fe) if fe else None,
        "settle_s": _finite(m.get("settling_time_band_s")),
        "peak_theta_deg": summary.get("peak_theta_deg"),
        "failsafe_at_s": summary.get("failsafe_at_s"),
        "steps": summary.get("steps"),
        "resent_setpoints": summary.get("resent_setpoints"),
        "mission_wall_time_s": summary.get("wall_time_s"),
        "would_stop": m.get("would_stop"),
    }
    truth = _read_columns(run_dir / "plant_truth.csv", ("th1", "th2", "th3", "cable1_tension_n", "cable2_tension_n",
                                                         "uav0_armed", "uav1_armed"))  # fmt: skip
    if truth is not None and truth["th1"].size:
        # the payload hangs: both cables carry load (on the ground the slack cables' angles mean nothing)
        taut = (truth["cable1_tension_n"] > 0) & (truth["cable2_tension_n"] > 0)
        keep = taut & ((truth["uav0_armed"] > 0) | (truth["uav1_armed"] > 0))
        th = np.column_stack([truth["th1"], truth["th2"], truth["th3"]])[keep]
        src = "truth"
    else:
        ctl = _read_columns(run_dir / "control.csv", ("theta1", "theta2", "theta3", "phase"))
        th = np.empty((0, 3))
        if ctl is not None and ctl["theta1"].size:
            fly = ctl["phase"] == "fly"
            th = np.column_stack([ctl["theta1"], ctl["theta2"], ctl["theta3"]])[fly]
        src = "bridge"
    peak, rms, peak3 = swing_from_angles(th)
    out.update(peak_swing_deg=peak, rms_swing_deg=rms, peak_th3_deg=peak3, swing_source=src)
    return out


# --- offline ------------------------------------------------------------------------------------------------


def execute_offline_chunk(tasks: Sequence[RunTask], key: str) -> list[RunRow]:
    """Simulate each task's scenario (its law) in this worker; one row per run. ``key``: the chunk's name in
    ``attempts/``."""
    from mavlift.config import load_scenario
    from mavlift.sim import simulate
    from mavlift.sim.metrics import result_metrics
    from mavlift.sim.montecarlo import SUCCESS_FINAL_M

    out = Path(tasks[0].out_dir) if tasks else Path(".")
    attempts = _note_attempt(out, key)
    rows = []
    with tempfile.TemporaryDirectory(prefix="mavlift-sweep-") as tmp:
        for task in tasks:
            t0 = time.monotonic()
            path = Path(tmp) / f"{task.run_id}.toml"
            path.write_text(task.scenario_toml)
            try:
                scenario = load_scenario(path)
                r = simulate(scenario, task.law)
                mm = result_metrics(r, scenario)
            except Exception as exc:  # a law that raises on this scenario: the run's own failure, recorded
                rows.append(RunRow(task.run_id, task.values, "failed", reason=f"{type(exc).__name__}: {exc}",
                                   wall_s=time.monotonic() - t0, host=host_name(), attempts=attempts))  # fmt: skip
                continue
            final = max(mm.final_error_m)
            ok = mm.exit_status == "COMPLETE" and final < SUCCESS_FINAL_M and mm.settling_time_5cm_s is not None
            th = r.q[:, 4:7]
            peak, rms, peak3 = swing_from_angles(th)
            metrics = {"final_error_m": final, "settle_s": mm.settling_time_5cm_s, "peak_swing_deg": peak,
                       "rms_swing_deg": rms, "peak_th3_deg": peak3, "swing_source": "offline",
                       "peak_theta_deg": list(mm.peak_theta_deg)}  # fmt: skip
            rows.append(RunRow(task.run_id, task.values, "done", exit_status=mm.exit_status, success=ok,
                               reason="" if ok else _offline_reason(mm.exit_status, final), metrics=metrics,
                               wall_s=time.monotonic() - t0, host=host_name(), attempts=attempts))  # fmt: skip
    return rows


def _offline_reason(status: str, final_m: float) -> str:
    if status != "COMPLETE":
        return status
    return f"not settled in the 5 cm band (final error {final_m:.3g} m)"
