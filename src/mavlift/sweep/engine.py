"""The sweep's runs on Dask distributed: a ``LocalCluster`` started and stopped here (processes, one thread each),
or the workers of a scheduler already running (``--cluster tcp://host:8786``: ``dask scheduler`` and ``dask worker``
started by hand, on this machine or many; docs/sweep.md).

Each mission run is one task (``runner.execute_run``); offline runs go in chunks of many per task
(``runner.execute_offline_chunk``) so that the engine's overhead stays small against the work. PX4 targets ask
for the worker resource ``px4=1``: a worker runs one PX4 pair at a time (the LocalCluster gives each worker one;
``dask worker --resources px4=1`` on other hosts). A task whose worker dies is given to another worker by Dask,
up to ``retries`` + 1 deaths (the scheduler's ``allowed-failures``, for a LocalCluster started here; a
scheduler of one's own has its own setting); after that the run is recorded failed with the reason.

The driving process alone writes the store, one transaction per finished run. Ctrl-C cancels the futures not
yet finished, closes the client and the cluster (the workers' runs stop with them: each run's process group dies
with its worker) and leaves every row written so far whole; ``--resume`` goes on from there.
"""

from __future__ import annotations

import importlib.util
import logging
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import IO, Any

from mavlift.errors import MavliftError
from mavlift.sweep.runner import RunTask, execute_offline_chunk, execute_run, host_name
from mavlift.sweep.spec import Run, SweepSpec
from mavlift.sweep.store import STORE_NAME, ResultStore, RunRow
from mavlift.sweep.toml import materialise

#: Offline chunks: about this many tasks per worker (enough to balance, few enough that the engine's per-task
#: overhead, a few ms, stays under 5 % of a chunk's work), at most ``MAX_CHUNK`` runs each.
TASKS_PER_WORKER = 4
MAX_CHUNK = 500


class SweepEngineError(MavliftError):
    """The engine could not run the sweep (no Dask, a cluster that cannot be reached, no px4 resource)."""


@dataclass(frozen=True)
class SweepOutcome:
    """What ``run_sweep`` did: runs in the sweep, skipped as finished (resume), recorded done / failed now, the
    wall time [s], the dashboard's address (None without bokeh), whether it was interrupted."""

    total: int
    skipped: int
    done: int
    failed: int
    wall_s: float
    dashboard: str | None
    interrupted: bool = False


def require_dask() -> None:
    if importlib.util.find_spec("distributed") is None:
        raise SweepEngineError("mavlift sweep needs Dask distributed: pip install 'mavlift[sweep]'")


def make_tasks(spec: SweepSpec, runs: Sequence[Run], out_dir: str, timeout_s: float | None = None) -> list[RunTask]:
    """The runs as self-contained tasks (their configs as TOML text)."""
    tasks = []
    for run in runs:
        rc = materialise(spec, run.values)
        tasks.append(RunTask(run_id=run.run_id, values=dict(run.values), target=spec.target,
                             scenario_toml=rc.scenario_toml(), emulator_toml=rc.emulator_toml(), law=rc.law,
                             out_dir=out_dir, timeout_s=timeout_s or spec.timeout_s, retries=spec.retries,
                             px4_build=spec.px4_build))  # fmt: skip
    return tasks


def chunk_size(spec: SweepSpec, n_runs: int, n_workers: int) -> int:
    if spec.chunk:
        return spec.chunk
    return max(1, min(MAX_CHUNK, math.ceil(n_runs / max(1, n_workers * TASKS_PER_WORKER))))


def axis_values(spec: SweepSpec, values: dict[str, Any]) -> dict[str, Any]:
    return {a.column: values.get(a.name) for a in spec.axes}


class Progress:
    """The progress line on ``out``: runs done / failed of the total, the ETA from the mean pace so far."""

    def __init__(self, total: int, out: IO[str] | None, dashboard: str | None) -> None:
        self.total = total
        self.out = out
        self.t0 = time.monotonic()
        self.done = 0
        self.failed = 0
        self.dashboard = dashboard

    def start(self, skipped: int, where: str) -> None:
        self._say(f"sweep: {self.total} runs to go ({skipped} finished before, skipped) on {where}"
                  + (f"; dashboard {self.dashboard}" if self.dashboard else ""))  # fmt: skip

    def update(self, row: RunRow, label: str) -> None:
        if row.status == "done":
            self.done += 1
        else:
            self.failed += 1
        n = self.done + self.failed
        el = time.monotonic() - self.t0
        eta = el / n * (self.total - n) if n else float("nan")
        what = row.exit_status if row.status == "done" else f"FAILED ({row.reason})"
        self._say(f"sweep: {n}/{self.total} ({self.done} done, {self.failed} failed), ETA {_dur(eta)} | "
                  f"{row.run_id} {label}: {what}")  # fmt: skip

    def _say(self, text: str) -> None:
        if self.out is not None:
            self.out.write(text + "\n")
            self.out.flush()


def _dur(s: float) -> str:
    if not math.isfinite(s):
        return "?"
    return f"{int(s // 60)}m{int(s % 60):02d}s" if s >= 60 else f"{s:.0f}s"


def _client(spec: SweepSpec, workers: int, cluster: str | None) -> tuple[Any, Any, str | None]:
    """(client, cluster we started or None, dashboard address or None)."""
    import dask
    from distributed import Client, LocalCluster

    dashboard = importlib.util.find_spec("bokeh") is not None
    if cluster:
        try:
            client = Client(cluster, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise SweepEngineError(f"--cluster {cluster}: cannot reach the scheduler ({exc})") from None
        if spec.is_px4:
            info = client.scheduler_info()
            if not any((w.get("resources") or {}).get("px4") for w in info.get("workers", {}).values()):
                client.close()
                raise SweepEngineError(f"--cluster {cluster}: no worker offers the px4 resource PX4 runs need "
                                       "(start them: dask worker ADDRESS --nthreads 1 --resources px4=1)")  # fmt: skip
        return client, None, client.dashboard_link if dashboard else None
    # A worker that dies takes its task along; the scheduler gives it to another up to this many times.
    dask.config.set({"distributed.scheduler.allowed-failures": spec.retries})
    lc = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                      resources={"px4": 1} if spec.is_px4 else None,
                      dashboard_address=":0", scheduler_kwargs={"dashboard": dashboard},
                      silence_logs=logging.ERROR)  # fmt: skip
    client = Client(lc)
    return client, lc, client.dashboard_link if dashboard else None


def run_sweep(spec: SweepSpec, out_dir: Path, *, workers: int = 2, cluster: str | None = None,
              resume: bool = False, timeout_s: float | None = None, out: IO[str] | None = sys.stderr,
              on_row: Callable[[RunRow], None] | None = None) -> SweepOutcome:  # fmt: skip
    """Run ``spec``'s runs into ``out_dir`` (its store ``sweep.sqlite``, ``runs/RUN_ID`` folders). ``resume``: skip
    the runs the store has as done (without it, a folder that holds a store is refused)."""
    require_dask()
    from distributed import as_completed

    out_dir = Path(out_dir)
    store_path = out_dir / STORE_NAME
    if store_path.exists() and not resume:
        raise SweepEngineError(f"--out {out_dir}: already holds a sweep; --resume to go on with it, or a new folder")
    out_dir.mkdir(parents=True, exist_ok=True)
    runs = spec.runs()
    store = ResultStore(store_path, [a.column for a in spec.axes], sweep=spec.name)
    t0 = time.monotonic()
    try:
        meta = {"source": spec.source, "name": spec.name, "target": spec.target, "base": str(spec.base),
                "axes": [a.name for a in spec.axes], "runs": len(runs)}  # fmt: skip
        store.set_meta("spec", meta)
        finished = store.finished_ids() if resume else set()
        todo = [r for r in runs if r.run_id not in finished]
        by_id = {r.run_id: r for r in runs}
        tasks = make_tasks(spec, todo, str(out_dir.resolve()), timeout_s)
        if not tasks:
            if out is not None:
                out.write(f"sweep: all {len(runs)} runs finished before; nothing to run\n")
            return SweepOutcome(len(runs), len(finished), 0, 0, 0.0, None)
        client, lc, dashboard = _client(spec, workers, cluster)
        progress = Progress(len(tasks), out, dashboard)
        n_workers = max(1, len(client.scheduler_info().get("workers", {})) or workers)
        progress.start(len(runs) - len(todo), "a LocalCluster of " + f"{workers} workers" if lc is not None
                       else f"{cluster} ({n_workers} workers)")  # fmt: skip
        futures: dict[Any, list[RunTask]] = {}
        interrupted = False
        try:
            resources = {"px4": 1} if spec.is_px4 else None
            if spec.is_offline:
                size = chunk_size(spec, len(tasks), n_workers)
                for i in range(0, len(tasks), size):
                    chunk = tasks[i : i + size]
                    key = f"offline-{chunk[0].run_id}-{len(chunk)}"
                    f = client.submit(execute_offline_chunk, chunk, key, key=key, pure=False, retries=spec.retries)
                    futures[f] = chunk
            else:
                for t in tasks:
                    f = client.submit(execute_run, t, key=f"run-{t.run_id}", pure=False, resources=resources,
                                      retries=spec.retries)  # fmt: skip
                    futures[f] = [t]
            for f in as_completed(list(futures)):
                chunk = futures.pop(f)
                rows = _rows_of(f, chunk)
                for row in rows:
                    store.write(row, axis_values(spec, dict(row.values)))
                    progress.update(row, by_id[row.run_id].label())
                    if on_row is not None:
                        on_row(row)
        except KeyboardInterrupt:
            interrupted = True
            client.cancel(list(futures), force=True)
            raise
        finally:
            client.close()
            if lc is not None:
                lc.close()
        return SweepOutcome(len(runs), len(finished), progress.done, progress.failed, time.monotonic() - t0,
                            dashboard, interrupted)  # fmt: skip
    finally:
        store.close()


def _rows_of(f: Any, chunk: list[RunTask]) -> list[RunRow]:
    """The rows a finished future gives; a task that raised (its worker died ``retries`` + 1 times: Dask's
    KilledWorker; or an error of ours) is a failed row for each of its runs, with the reason."""
    if f.status == "finished":
        res = f.result()
        return res if isinstance(res, list) else [res]
    try:
        exc = f.exception()
    except Exception as e:  # a cancelled future
        exc = e
    why = f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}".rstrip(": ")
    if type(exc).__name__ == "KilledWorker":
        why = f"its worker died on every attempt ({why})"
    return [RunRow(t.run_id, t.values, "failed", reason=why, host=host_name()) for t in chunk]


def serial_sweep(spec: SweepSpec, out_dir: Path, runs: Sequence[Run] | None = None) -> list[RunRow]:
    """The same runs one after another in this process, no engine (``scripts/bench_sweep.py``'s baseline)."""
    runs = list(spec.runs() if runs is None else runs)
    tasks = make_tasks(spec, runs, str(Path(out_dir).resolve()))
    if spec.is_offline:
        return execute_offline_chunk(tasks, "serial")
    return [execute_run(replace(t)) for t in tasks]


# --- chunks of one computation (mavlift montecarlo) --------------------------------------------------------


def map_chunks(fn: Callable[[Any], Any], chunks: Sequence[Any], *, workers: int | None = None,
               cluster: str | None = None, on_done: Callable[[int, int], None] | None = None) -> list[Any]:  # fmt: skip
    """``fn(chunk)`` for each of ``chunks`` on the engine; the results in the chunks' order. ``workers`` None: one
    worker thread in this process (a Dask cluster of its own, no process started: a compiled batch is parallel
    already); N: a LocalCluster of N processes; ``cluster``: a scheduler's workers. ``on_done(done, total)``
    after each chunk. Ctrl-C cancels what is left."""
    require_dask()
    from distributed import Client, LocalCluster, as_completed

    if cluster:
        try:
            client, lc = Client(cluster, timeout="10s"), None
        except (OSError, TimeoutError) as exc:
            raise SweepEngineError(f"--cluster {cluster}: cannot reach the scheduler ({exc})") from None
    else:
        lc = LocalCluster(n_workers=workers or 1, threads_per_worker=1, processes=workers is not None,
                          dashboard_address=None, scheduler_kwargs={"dashboard": False},
                          silence_logs=logging.ERROR)  # fmt: skip
        client = Client(lc)
    try:
        futures = [client.submit(fn, c, pure=False) for c in chunks]
        index = {f.key: i for i, f in enumerate(futures)}
        out: list[Any] = [None] * len(futures)
        try:
            for n, f in enumerate(as_completed(futures), start=1):
                out[index[f.key]] = f.result()
                if on_done is not None:
                    on_done(n, len(futures))
        except KeyboardInterrupt:
            client.cancel(futures, force=True)
            raise
        return out
    finally:
        client.close()
        if lc is not None:
            lc.close()


def montecarlo_on_engine(s: Any, law: str, n: int, spread: dict[str, float], *, seed: int = 0,
                         known_params: bool = True, workers: int | None = None, cluster: str | None = None,
                         out: IO[str] | None = sys.stderr) -> list[Any]:  # fmt: skip
    """``sim.montecarlo.run_montecarlo`` through the engine: the same draws, the same samples in the same order,
    the batch cut into chunks (one, in this process, by default: as fast as before; about 4 per worker on a
    cluster). Without Dask installed and no cluster asked for: ``run_montecarlo`` itself."""
    from functools import partial

    from mavlift.sim.montecarlo import draw_runs, run_montecarlo, samples_of

    if workers is None and cluster is None and importlib.util.find_spec("distributed") is None:
        return run_montecarlo(s, law, n, spread, seed=seed, known_params=known_params, progress=out is not None)
    runs = draw_runs(s, n, spread, seed, known_params=known_params)
    if workers is None and cluster is None:
        fn = partial(samples_of, law=law, spread_keys=tuple(spread), progress=out is not None)
        return map_chunks(fn, [runs])[0]
    per = max(1, math.ceil(n / (TASKS_PER_WORKER * (workers or 2))))
    chunks = [runs[i : i + per] for i in range(0, n, per)]

    def done(k: int, total: int) -> None:
        if out is not None:
            out.write(f"  {k}/{total} chunks of {per} runs\n")
            out.flush()

    fn = partial(samples_of, law=law, spread_keys=tuple(spread))
    return [x for part in map_chunks(fn, chunks, workers=workers, cluster=cluster, on_done=done) for x in part]
