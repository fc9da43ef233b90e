"""``mavlift sweep SPEC.toml [--workers N] [--cluster ADDRESS] [--out DIR] [--resume] [--timeout S]``: its parser
and command (``mavlift.cli`` only registers them). Bad input (the sweep file, the flags) is one line and exit 2."""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import Any

from mavlift.errors import UsageError

EPILOG_SWEEP = """examples:
  mavlift sweep configs/sweep_example.toml                  # a LocalCluster of 2 workers on this machine
  mavlift sweep my_sweep.toml --workers 4 --out runs/sweep1
  mavlift sweep my_sweep.toml --out runs/sweep1 --resume    # go on after a Ctrl-C or a crash: finished runs skipped
  mavlift sweep my_sweep.toml --cluster tcp://10.0.0.5:8786 # a scheduler's workers (dask scheduler / dask worker)
  mavlift plot runs/sweep1                                  # distributions per axis, the worst runs
exit status: 0 every run ended with a verdict, 1 some run failed to, 2 bad input, 130 interrupted (docs/sweep.md)"""


def add_sweep_command(sub: Any, parser_class: type[argparse.ArgumentParser]) -> None:
    s = sub.add_parser("sweep", help="many missions or simulations over axes of values, on Dask (docs/sweep.md)",
                       epilog=EPILOG_SWEEP, formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    s.add_argument("spec", help="the sweep file (e.g. configs/sweep_example.toml)")
    s.add_argument("--workers", type=int, default=2, metavar="N",
                   help="workers of the LocalCluster the sweep starts (default 2; one run each at once)")  # fmt: skip
    s.add_argument("--cluster", metavar="ADDRESS", help="submit to this Dask scheduler (tcp://host:8786) instead")
    s.add_argument("--out", help="the sweep folder (default: runs/<time>-<sweep>-sweep)")
    s.add_argument("--resume", action="store_true", help="go on with the sweep in --out: skip its finished runs")
    s.add_argument("--timeout", type=float, default=None, metavar="S",
                   help="one run's wall-time limit [s] (default: the file's sweep.timeout_s)")  # fmt: skip
    s.set_defaults(fn=cmd_sweep)


def cmd_sweep(args: argparse.Namespace) -> int:
    from mavlift.sweep.engine import require_dask, run_sweep
    from mavlift.sweep.report import axis_table, worst_table
    from mavlift.sweep.spec import load_sweep_spec
    from mavlift.sweep.store import STORE_NAME, ResultStore

    if not 1 <= args.workers <= 256:
        raise UsageError(f"--workers must be between 1 and 256, got {args.workers}")
    if args.timeout is not None and not (math.isfinite(args.timeout) and args.timeout > 0):
        raise UsageError(f"--timeout must be a positive number of seconds, got {args.timeout}")
    if args.cluster is not None and "://" not in args.cluster:
        raise UsageError(f"--cluster must be a scheduler address like tcp://host:8786, got {args.cluster!r}")
    if args.resume and not args.out:
        raise UsageError("--resume goes on with a sweep folder: give it with --out")
    spec = load_sweep_spec(args.spec)  # ConfigError: one line, exit 2
    require_dask()
    out = Path(args.out) if args.out else Path("runs") / f"{time.strftime('%Y%m%d-%H%M%S')}-{spec.name}-sweep"
    if args.resume and not (out / STORE_NAME).exists():
        raise UsageError(f"--resume: {out} holds no sweep ({STORE_NAME})")
    (out).mkdir(parents=True, exist_ok=True)
    spec_copy = out / "sweep.toml"
    if not spec_copy.exists():
        spec_copy.write_text(Path(args.spec).read_text())
    try:
        outcome = run_sweep(spec, out, workers=args.workers, cluster=args.cluster, resume=args.resume,
                            timeout_s=args.timeout)  # fmt: skip
    except KeyboardInterrupt:
        sys.stderr.write(f"mavlift: sweep interrupted; finished runs are in {out / STORE_NAME} "
                         f"(go on: mavlift sweep {args.spec} --out {out} --resume)\n")  # fmt: skip
        return 130
    with ResultStore(out / STORE_NAME) as store:
        rows = [r for r in store.rows() if r["run_id"] in {x.run_id for x in spec.runs()}]
    print(axis_table(rows, [a.name for a in spec.axes]))
    print(worst_table(rows))
    failed = sum(r["status"] == "failed" for r in rows)
    print(f"{len(rows)} runs ({outcome.skipped} finished before), {failed} failed, in {outcome.wall_s:.1f} s")
    print(f"results in {out} ({STORE_NAME}; mavlift plot {out})")
    return 1 if failed else 0
