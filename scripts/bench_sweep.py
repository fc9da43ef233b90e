"""The sweep engine's throughput, measured in one run: the same small 3-D emulator sweep (the first ``--runs`` runs
of configs/sweep_example.toml) flown

1. serially, one run after another in this process (``engine.serial_sweep``: no Dask at all);
2. on a LocalCluster of 2 workers started by the engine (``mavlift sweep``'s default);
3. on a ``dask scheduler`` and two ``dask worker`` processes started separately, on loopback TCP (the path a
   cluster of many machines takes: ``mavlift sweep --cluster tcp://...``);

and the engine's own overhead per task (empty tasks through the same LocalCluster). Prints a markdown table
(wall time, runs per minute, speed-up over serial), whether the three ways gave the same run ids and verdicts,
and each run's final error (to 1 mm) and peak swing (to 0.1 deg) in the three ways.

Usage: python scripts/bench_sweep.py [--runs 4] [--spec configs/sweep_example.toml]
"""

from __future__ import annotations

import argparse
import logging
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from mavlift.backends.emulator_process import free_udp_port  # noqa: E402
from mavlift.backends.process import stop_process_groups  # noqa: E402
from mavlift.sweep.engine import run_sweep, serial_sweep  # noqa: E402
from mavlift.sweep.spec import SweepSpec, load_sweep_spec  # noqa: E402
from mavlift.sweep.store import STORE_NAME, ResultStore, RunRow  # noqa: E402


def _limited(spec: SweepSpec, n: int) -> SweepSpec:
    """``spec`` whose ``runs()`` are its first ``n``."""
    runs = spec.runs()[:n]

    class Limited(type(spec)):  # type: ignore[misc]
        def runs(self) -> list[Any]:
            return runs

    import dataclasses

    return Limited(**{f.name: getattr(spec, f.name) for f in dataclasses.fields(spec)})


def _key(run_id: str, exit_status: str | None, metrics: dict[str, Any]) -> tuple[Any, ...]:
    fe, sw = metrics.get("final_error_m"), metrics.get("peak_swing_deg")
    return (run_id, exit_status, None if fe is None else round(fe, 3), None if sw is None else round(sw, 1))


def _store_keys(out: Path) -> list[tuple[Any, ...]]:
    with ResultStore(out / STORE_NAME) as s:
        return sorted(_key(r["run_id"], r["exit_status"], r["metrics"]) for r in s.rows())


def _serial_keys(rows: list[RunRow]) -> list[tuple[Any, ...]]:
    return sorted(_key(r.run_id, r.exit_status, dict(r.metrics)) for r in rows)


def engine_overhead(n: int = 200) -> float:
    """Seconds of engine time per task: ``n`` empty tasks through a 2-worker LocalCluster, after its start."""
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, silence_logs=logging.ERROR,
                      scheduler_kwargs={"dashboard": False}) as lc, Client(lc) as c:  # fmt: skip
        c.gather(c.map(_noop, range(10), pure=False))  # warm
        t0 = time.perf_counter()
        c.gather(c.map(_noop, range(n), pure=False))
        return (time.perf_counter() - t0) / n


def _noop(i: int) -> int:
    return i


def tcp_cluster(spec: SweepSpec, out: Path) -> float:
    """The sweep through ``dask scheduler`` + two ``dask worker`` processes on loopback; its wall time [s]."""
    port = free_udp_port()  # a free port number (TCP and UDP share the range; checked by the scheduler's bind)
    dask = shutil.which("dask") or str(Path(sys.executable).parent / "dask")
    cmd = [dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"]
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL, "start_new_session": True}
    procs = [subprocess.Popen(cmd, **quiet)]
    addr = f"tcp://127.0.0.1:{port}"
    try:
        for _ in range(2):
            worker = [dask, "worker", addr, "--nthreads", "1", "--nworkers", "1", "--no-dashboard"]
            procs.append(subprocess.Popen(worker, **quiet))
        from distributed import Client

        with Client(addr, timeout="60s") as c:
            c.wait_for_workers(2, timeout=120)
        t0 = time.perf_counter()
        run_sweep(spec, out, cluster=addr, out=sys.stderr)
        return time.perf_counter() - t0
    finally:
        stop_process_groups(procs[::-1], timeout_s=10.0)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    ap.add_argument("--runs", type=int, default=4, help="runs of the sweep file flown each way (default 4)")
    ap.add_argument("--spec", type=Path, default=ROOT / "configs" / "sweep_example.toml")
    args = ap.parse_args(argv)
    spec = _limited(load_sweep_spec(args.spec), args.runs)
    n = len(spec.runs())
    with tempfile.TemporaryDirectory(prefix="mavlift-bench-sweep-") as tmp_s:
        tmp = Path(tmp_s)
        t0 = time.perf_counter()
        serial_rows = serial_sweep(spec, tmp / "serial")
        serial_s = time.perf_counter() - t0
        sys.stderr.write(f"serial: {n} runs in {serial_s:.1f} s\n")
        t0 = time.perf_counter()
        run_sweep(spec, tmp / "local", workers=2, out=sys.stderr)
        local_s = time.perf_counter() - t0
        tcp_s = tcp_cluster(spec, tmp / "tcp")
        overhead_s = engine_overhead()
        ways = {"serial": _serial_keys(serial_rows), "local": _store_keys(tmp / "local"),
                "tcp": _store_keys(tmp / "tcp")}  # fmt: skip
    print(f"| how ({n} runs of {args.spec.name}, target {spec.target}) | wall [s] | runs/min | vs serial |")
    print("|---|---|---|---|")
    for name, s in (("serial, one process", serial_s), ("LocalCluster, 2 workers (incl. its start and stop)", local_s),
                    ("dask scheduler + 2 dask workers, loopback TCP", tcp_s)):  # fmt: skip
        print(f"| {name} | {s:.1f} | {60 * n / s:.2f} | {serial_s / s:.2f}x |")
    print(f"\nengine overhead per task (200 empty tasks, LocalCluster of 2): {overhead_s * 1e3:.2f} ms")
    verdicts = {k: [r[:2] for r in v] for k, v in ways.items()}
    print(f"run ids and verdicts identical in the three ways: {len({str(v) for v in verdicts.values()}) == 1}; "
          f"rows identical to 1 mm / 0.1 deg: {len({str(v) for v in ways.values()}) == 1}")  # fmt: skip
    print("\n| run | verdict (serial / local / tcp) | final error [m] | peak swing [deg] |\n|---|---|---|---|")
    for a, b, c in zip(ways["serial"], ways["local"], ways["tcp"], strict=True):
        print(f"| {a[0]} | {a[1]} / {b[1]} / {c[1]} | {a[2]} / {b[2]} / {c[2]} | {a[3]} / {b[3]} / {c[3]} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
