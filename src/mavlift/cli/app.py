"""``mavlift``: offline simulation, gain design, the bundled emulator, plots.

Every error a user can cause (bad config, unknown law, bad arguments) ends in one line on stderr and exit
code 2; a run that fails (diverges) exits 1.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import NoReturn

import numpy as np

from mavlift import __version__
from mavlift._jit import LAW_KERNELS, MONTECARLO_KERNELS, SIMULATE_KERNELS, announce_compile
from mavlift.config import load_scenario
from mavlift.config.shipped import resolve_config
from mavlift.control.laws import LAW_NAMES
from mavlift.control.registry import LAW_HELP, law_argument
from mavlift.control.remarks import remark2
from mavlift.errors import MavliftError, UsageError
from mavlift.sim.result import Result
from mavlift.sim.scenario import Scenario

EPILOG_SIMULATE = """examples:
  mavlift simulate configs/paper_group1.toml
  mavlift simulate configs/paper_group3.toml --law energy --out runs/g3
  mavlift simulate configs/paper_group2.toml --law all --no-plots"""
EPILOG_MONTECARLO = """examples:
  mavlift montecarlo configs/paper_group1.toml --n 1000
  mavlift montecarlo configs/paper_group1.toml --law all --spread m3=0.5,l1=0.3 --n 200"""
EPILOG_GAINS = """examples:
  mavlift gains configs/paper_group1.toml"""
EPILOG_PLOT = """examples:
  mavlift plot runs/20261213-101500-paper_group1
  mavlift plot runs/20261213-101500-px4_payload --fps 15 --frames 150
  mavlift plot runs/20261213-101500-paper_group1 --no-animation
besides the figures: tensions.png (cable tensions), animation.gif and animation_frame.png (the vehicles, cables
and payload in the paper's plane) from plant_truth.csv (a 3-D plant run) or the 7-DOF state and summary.json"""
EPILOG_KEYGEN = """examples:
  mavlift keygen keys/uav1.key
  mavlift keygen keys/uav1.key --force
the file holds 64 hex digits (32 bytes), mode 0600; name it in a [[vehicle]] table as signing_key_file
and in the emulator's [signing] key_file (docs/signing.md)"""
EPILOG_EMULATE = """examples:
  mavlift emulate --scenario configs/paper_group1.toml
  mavlift emulate --lockstep
  (the same as: python -m sim_plant ...; see python -m sim_plant --help)"""
EPILOG_CONFIGS = """examples:
  mavlift configs                              # the shipped configs and what each is
  mavlift configs copy paper_group1            # writes ./paper_group1.toml to edit
  mavlift configs copy px4_sitl mine/px4.toml
a bare shipped name (paper_group1.toml) also works wherever a config file is expected, when no such file
exists in the current folder: mavlift mission run paper_group1.toml --emulator"""
CONFIG_HELP = "scenario TOML (e.g. configs/paper_group1.toml, or a shipped name: see mavlift configs)"


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        # One line, not argparse's usage dump: the brief's "clear error" rule.
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def _fail(msg: str) -> int:
    sys.stderr.write(f"mavlift: error: {msg}\n")
    return 2


def _load(path: str) -> Scenario:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        scenario = load_scenario(path)
    for w in caught:
        sys.stderr.write(f"mavlift: warning: {w.message}\n")
    return scenario


def _default_out(name: str, kind: str) -> Path:
    return Path("runs") / f"{time.strftime('%Y%m%d-%H%M%S')}-{name}-{kind}"


def cmd_simulate(args: argparse.Namespace) -> int:
    from mavlift.sim import simulate
    from mavlift.sim.metrics import metrics_table, result_metrics
    from mavlift.viz.plots import plot_runs, plots_available

    scenario = _load(args.config)
    laws = list(LAW_NAMES) if args.law == "all" else [args.law]
    for law in dict.fromkeys(laws):
        # Remark 2 bounds the energy laws' gains (eq. (12) or (13)): said only when one of them is flown.
        if law not in ("energy", "energy-basic"):
            continue
        check = remark2(scenario.gains.energy, scenario.controller_params, basic=law == "energy-basic")
        if not check.satisfied:
            sys.stderr.write(f"mavlift: warning: {law}: gains violate Remark 2 (acknowledged in the config): "
                             f"{check.describe()}\n")  # fmt: skip
    out = Path(args.out) if args.out else _default_out(scenario.name, "sim")
    out.mkdir(parents=True, exist_ok=True)
    announce_compile(SIMULATE_KERNELS if args.method == "rk4" else LAW_KERNELS)
    results, metrics = {}, {}
    for law in laws:
        r = simulate(scenario, law, method=args.method)
        r.write_csv(out / f"{r.law}.csv")  # r.law: the law's file-safe name (a law may be named path/file.py:Class)
        results[r.law] = r
        metrics[r.law] = result_metrics(r, scenario)
    (out / "metrics.json").write_text(
        json.dumps({law: m.as_dict() for law, m in metrics.items()}, indent=2, allow_nan=True) + "\n"
    )
    # What the run flew, in summary.json's keys of a mission run (runlog): `mavlift plot` takes the geometry from it.
    summary = {"scenario": scenario.name, "laws": {law: r.status.name for law, r in results.items()},
               "config": {"scenario": scenario.name, "params": dataclasses.asdict(scenario.params),
                          "nominal": dataclasses.asdict(scenario.controller_params),  # the controller's model
                          "start_q": scenario.start.q.tolist(), "target": dataclasses.asdict(scenario.target),
                          "duration_s": scenario.duration_s, "method": args.method}}  # fmt: skip
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(metrics_table(metrics, title=scenario.name))
    if not args.no_plots:
        if plots_available():
            runs = {law: _columns(r) for law, r in results.items()}
            tg = scenario.target
            plot_runs(runs, out, title=scenario.name, targets={"y1": tg.y1d, "z1": tg.z1d, "y2": tg.y2d, "z2": tg.z2d})
        else:
            sys.stderr.write(
                "mavlift: note: plots skipped, matplotlib is not installed (pip install 'mavlift[plots]')\n"
            )
    print(f"results in {out}")
    return 0 if all(r.status.name == "COMPLETE" for r in results.values()) else 1


def _columns(r: Result) -> dict[str, np.ndarray]:
    from mavlift.sim.result import CSV_COLUMNS

    table = r.table()
    return {name: table[:, j] for j, name in enumerate(CSV_COLUMNS)}


def cmd_montecarlo(args: argparse.Namespace) -> int:
    import csv

    from mavlift.sim.montecarlo import SUCCESS_NOTE, parse_spread, run_montecarlo, summarise
    from mavlift.viz.plotdata import montecarlo_samples
    from mavlift.viz.plots import plot_montecarlo, plots_available

    if args.n < 1:
        raise UsageError(f"--n must be at least 1, got {args.n}")
    if args.seed < 0:
        # Regression: numpy's "expected non-negative integer" came after the first law had started.
        raise UsageError(f"--seed must be a non-negative integer, got {args.seed}")
    spread = parse_spread(args.spread)
    scenario = _load(args.config)
    laws = list(LAW_NAMES) if args.law == "all" else [args.law]
    out = Path(args.out) if args.out else _default_out(scenario.name, "montecarlo")
    out.mkdir(parents=True, exist_ok=True)
    announce_compile(MONTECARLO_KERNELS)
    t0 = time.perf_counter()
    by_law = {}
    for law in laws:
        sys.stderr.write(f"{law}: {args.n} runs, spread {spread}, controller {args.controller}\n")
        by_law[law] = run_montecarlo(scenario, law, args.n, spread, seed=args.seed, progress=True,
                                     known_params=args.controller == "known")  # fmt: skip
    wall = time.perf_counter() - t0
    with (out / "samples.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["law", *spread, "status", "success", "settling_5cm_s", "final_error_m", "peak_theta3_deg"])
        for law, samples in by_law.items():
            for x in samples:
                st = "" if x.settling_5cm_s is None else f"{x.settling_5cm_s:.3f}"
                w.writerow([law, *(f"{x.params[k]:.6g}" for k in spread), x.status, int(x.success), st,
                            f"{x.final_error_m:.3e}", f"{x.peak_theta3_deg:.4f}"])  # fmt: skip
    stats = {law: summarise(samples) for law, samples in by_law.items()}
    meta = {"scenario": scenario.name, "n": args.n, "spread": spread, "controller": args.controller,
            "seed": args.seed, "wall_time_s": wall, "laws": stats}  # fmt: skip
    (out / "summary.json").write_text(json.dumps(meta, indent=2) + "\n")
    head = f"{'law':<14}{'success':>9}{'settle p50 [s]':>16}{'settle p90 [s]':>16}"
    head += f"{'|th3| p50 [deg]':>17}{'|th3| p90 [deg]':>17}{'|th3| max [deg]':>17}"
    print(head)

    def f(v: object, fmt: str) -> str:
        return "-" if v is None else format(v, fmt)

    for law, row in stats.items():
        print(f"{law:<14}{f(row['success_rate'], '.1%'):>9}{f(row['settling_5cm_s_median'], '.2f'):>16}"
              f"{f(row['settling_5cm_s_p90'], '.2f'):>16}{f(row['peak_theta3_deg_median'], '.3f'):>17}"
              f"{f(row['peak_theta3_deg_p90'], '.3f'):>17}{f(row['peak_theta3_deg_max'], '.3f'):>17}")  # fmt: skip
    print(SUCCESS_NOTE)
    print("settle: the 5 cm settling time of the runs that settled (p50, p90: their median and 90th percentile); "
          "|th3|: each run's peak payload angle")  # fmt: skip
    print(f"{args.n * len(laws)} runs of {scenario.duration_s:g} s in {wall:.1f} s")
    if not args.no_plots and plots_available():
        plot_montecarlo(montecarlo_samples(out), out, scenario.name)  # from samples.csv, as `mavlift plot` draws it
    print(f"results in {out}")
    return 0


def cmd_gains(args: argparse.Namespace) -> int:
    from mavlift.control.lqr import design_lqr

    s = _load(args.config)
    designed = design_lqr(s.controller_params, s.gains.lqr_weights)
    printed = s.gains.lqr_printed
    print(f"LQR gains for {s.name} (Q = diag{list(s.gains.lqr_weights.Q)}, R = diag{list(s.gains.lqr_weights.R)})")
    print("state: [e_y, e_y_dot, e_z, e_z_dot, th, th_dot]; UAV 2 feeds back -th2 (mirrored angle)")
    for uav, k in (("UAV 1", designed.k_uav1), ("UAV 2", designed.k_uav2)):
        for row, name in ((0, "k1 (u_y)"), (1, "k2 (u_z)")):
            print(f"  {uav} {name} designed: " + " ".join(f"{v:9.4f}" for v in k[row]))
            if printed is not None:
                p = (printed.k_uav1 if uav == "UAV 1" else printed.k_uav2)[row]
                print(f"  {uav} {name} printed:  " + " ".join(f"{v:9.4f}" for v in p))
                rel = [
                    f"{100 * (a - b) / b:+8.3f}%" if abs(b) > 1e-9 else f"{'-':>9}"
                    for a, b in zip(k[row], p, strict=True)
                ]
                print(f"  {uav} {name} diff:     " + " ".join(rel))
    for label, basic in (("energy (13)", False), ("energy-basic (12)", True)):
        c = remark2(s.gains.energy, s.controller_params, basic=basic)
        verdict = "satisfied" if c.satisfied else "VIOLATED"
        print(f"Remark 2, {label}: {verdict}; {c.describe()}")
    if s.acknowledge_remark2:
        print("(the config acknowledges a Remark-2 violation: gains.energy.acknowledge_remark2 = true)")
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    from mavlift.viz.plotdata import folder_kind
    from mavlift.viz.plots import plot_folder, plots_available

    run = Path(args.run_dir)
    folder_kind(run)  # PlotFolderError (a ValueError): one line naming what the folder lacks, exit 2
    if not plots_available():
        raise UsageError("matplotlib is not installed (pip install 'mavlift[plots]')")
    from mavlift.viz.animation import animate_folder, check_format
    from mavlift.viz.animdata import NoAnimationDataError

    if not args.no_animation:
        check_format(args.animation_format)  # before anything is drawn: mp4 without ffmpeg is one line, exit 2
    out = Path(args.out) if args.out else None
    for path in plot_folder(run, out):
        print(path)
    try:
        paths = animate_folder(run, out, animation=not args.no_animation, fps=args.fps, max_frames=args.frames,
                               fmt=args.animation_format)  # fmt: skip
    except NoAnimationDataError as e:  # the figures above are drawn; the folder has no trajectory to animate
        sys.stderr.write(f"mavlift: note: no animation or tension plot: {e}\n")
        return 0
    for path in paths:
        print(path)
    return 0


def _positive_int(name: str, lo: int, hi: int):  # type: ignore[no-untyped-def]
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a whole number, got {text!r}") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"{name} must be between {lo} and {hi}, got {v}")
        return v

    parse.__name__ = name  # argparse names the option's type in its message
    return parse


def cmd_keygen(args: argparse.Namespace) -> int:
    from mavlift.link.signing import new_key, write_key_file

    Path(args.path).parent.mkdir(parents=True, exist_ok=True)  # `mavlift keygen keys/uav1.key` on a fresh clone
    write_key_file(args.path, new_key(), force=args.force)  # SigningKeyError is a ValueError: one line, exit 2
    print(f"wrote a new MAVLink signing key to {args.path} (mode 0600)")
    return 0


def cmd_configs(args: argparse.Namespace) -> int:
    from mavlift.config.shipped import configs_dir, copy_config, shipped_configs

    if args.configs_command == "copy":
        dest = copy_config(args.name, args.dest, force=args.force)
        print(f"wrote {dest}")
        return 0
    configs = shipped_configs()
    width = max((len(c.name) for c in configs), default=0)
    for c in configs:
        print(f"{c.name:<{width}}  {c.description}")
    print(f"(in {configs_dir()}; mavlift configs copy NAME writes one out)")
    return 0


def cmd_emulate(args: argparse.Namespace) -> int:
    # The emulator is a separate program (mavlift never imports sim_plant): replace this process by it,
    # so its signals, exit code and output are the emulator's own. Its messages name it as the user called it.
    run = "import sys; from sim_plant.__main__ import emulate_main; sys.exit(emulate_main(sys.argv[1:], %r))"
    argv = [sys.executable, "-c", run % "mavlift emulate", *args.rest]
    sys.stdout.flush()
    os.execv(sys.executable, argv)
    return 0  # pragma: no cover


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="mavlift",
        description="Cooperative payload transport with two MAVLink vehicles (paper's energy law).",
    )
    p.add_argument("--version", action="version", version=f"mavlift {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    s = sub.add_parser("simulate", help="offline simulation of a scenario, laws side by side",
                       epilog=EPILOG_SIMULATE, formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    s.add_argument("config", type=resolve_config, help=CONFIG_HELP)
    s.add_argument("--law", default="all", type=law_argument, metavar="LAW",
                   help=f"law to fly: all (default; the four built-in laws), {LAW_HELP}")  # fmt: skip
    s.add_argument("--out", help="results folder (default: runs/<time>-<name>-sim)")
    s.add_argument("--method", default="rk4", choices=["rk4", "DOP853", "Radau", "RK45", "LSODA"],
                   help="integrator: compiled fixed-step rk4 (default) or a scipy reference")  # fmt: skip
    s.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    s.set_defaults(fn=cmd_simulate)

    mc = sub.add_parser("montecarlo", help="batched offline runs over plant-parameter uncertainty, gains unchanged",
                        epilog=EPILOG_MONTECARLO, formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    mc.add_argument("config", type=resolve_config, help=CONFIG_HELP)
    mc.add_argument("--n", type=int, default=1000, help="runs per law (default 1000)")
    mc.add_argument(
        "--spread",
        default="m3=0.3,l1=0.2,l2=0.2,l3=0.2",
        help="uniform +-fractions of the plant's parameters (default: m3=0.3,l1=0.2,l2=0.2,l3=0.2)",
    )
    mc.add_argument(
        "--controller",
        default="known",
        choices=["known", "nominal"],
        help="known: the model-based terms (Remark 1) use the drawn plant, the gains stay the paper's "
        "(the paper's group-2 claim); nominal: the controller keeps the scenario's parameters",
    )
    mc.add_argument("--law", default="energy", type=law_argument, metavar="LAW",
                    help=f"law to fly (default energy): all, {LAW_HELP}")  # fmt: skip
    mc.add_argument("--seed", type=int, default=0, help="the same seed draws the same plants for every law")
    mc.add_argument("--out", help="results folder (default: runs/<time>-<name>-montecarlo)")
    mc.add_argument("--no-plots", action="store_true", help="skip the distribution figure (distributions.png)")
    mc.set_defaults(fn=cmd_montecarlo)

    g = sub.add_parser("gains", help="designed LQR gains vs the paper's, and the Remark-2 margins",
                       epilog=EPILOG_GAINS, formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    g.add_argument("config", type=resolve_config, help=CONFIG_HELP)
    g.set_defaults(fn=cmd_gains)

    pl = sub.add_parser("plot", help="figures, cable tensions and an animation of a run folder (mission, simulate, "
                        "montecarlo)",
                        epilog=EPILOG_PLOT, formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    pl.add_argument("run_dir", help="a folder written by mission run, simulate or montecarlo, or a plant_truth.csv's")
    pl.add_argument("--out", help="where to write the PNGs and the animation (default: the run folder)")
    pl.add_argument("--no-animation", action="store_true",
                    help="skip the animation and its still frame (the tension figure is still drawn)")  # fmt: skip
    pl.add_argument("--animation-format", default="gif", choices=["gif", "mp4"],
                    help="animation.gif (Pillow, default) or .mp4 (ffmpeg on PATH or imageio-ffmpeg)")  # fmt: skip
    pl.add_argument("--fps", type=_positive_int("--fps", 1, 60), default=10, metavar="N",
                    help="animation frames per second (1-60, default 10)")  # fmt: skip
    pl.add_argument("--frames", type=_positive_int("--frames", 2, 2000), default=80, metavar="N",
                    help="at most N animation frames, evenly spaced over the run (2-2000, default 80)")  # fmt: skip
    pl.set_defaults(fn=cmd_plot)

    k = sub.add_parser("keygen", help="write a new random MAVLink 2 signing key file (mode 0600)",
                       epilog=EPILOG_KEYGEN, formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    k.add_argument("path", help="key file to create")
    k.add_argument("--force", action="store_true", help="replace the file if it exists")
    k.set_defaults(fn=cmd_keygen)

    e = sub.add_parser("emulate", help="run the bundled two-vehicle PX4-like emulator (python -m sim_plant)",
                       epilog=EPILOG_EMULATE, formatter_class=argparse.RawDescriptionHelpFormatter,
                       add_help=False)  # fmt: skip
    e.add_argument("rest", nargs=argparse.REMAINDER)
    e.set_defaults(fn=cmd_emulate)

    c = sub.add_parser("configs", help="list the shipped configs (paper groups, PX4 SITL, emulator); copy one out",
                       epilog=EPILOG_CONFIGS, formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    csub = c.add_subparsers(dest="configs_command", parser_class=_Parser)
    csub.add_parser("list", help="the shipped configs with their one-line descriptions (the default)")
    cc = csub.add_parser("copy", help="write a shipped config to a file to edit")
    cc.add_argument("name", help="shipped config name, e.g. paper_group1")
    cc.add_argument("dest", nargs="?", help="file or folder to write (default: ./NAME.toml)")
    cc.add_argument("--force", action="store_true", help="replace the file if it exists")
    c.set_defaults(fn=cmd_configs)

    from mavlift.cli.fly import add_fly_commands

    add_fly_commands(sub, _Parser)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args_in = list(sys.argv[1:] if argv is None else argv)
    if args_in[:1] == ["emulate"]:
        # Everything after `emulate` is the emulator's own command line (argparse would eat its options).
        return cmd_emulate(argparse.Namespace(rest=args_in[1:]))
    parser = build_parser()
    args = parser.parse_args(args_in)
    try:
        return int(args.fn(args))
    except MavliftError as exc:
        # Every error mavlift raises on purpose (a bad config, URL, key file, a link that will not open): one line.
        return _fail(str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
    except OSError as exc:
        # An unwritable --out, a full disk: one line naming the path. Regression: it was a traceback.
        where = f"{exc.filename}: " if exc.filename else ""
        return _fail(f"{where}{exc.strerror or exc}")
    except ValueError as exc:
        return _fail(str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
    except KeyboardInterrupt:
        sys.stderr.write("mavlift: interrupted\n")
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
