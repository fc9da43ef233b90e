"""``python -m sim_plant``: two PX4-like vehicles around mavlift's plant, over UDP (docs/emulator.md).

Exit codes: 0 after SIGINT/SIGTERM, 2 for bad arguments, a bad config or a busy port (one line on stderr,
no traceback), 1 if the physics itself fails.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import warnings
from collections.abc import Sequence
from typing import NoReturn

from mavlift.config.shipped import resolve_config, shipped_config

DEFAULT_SCENARIO = shipped_config("paper_group1")  # found in a wheel too (the package data)

EPILOG = """examples:
  python -m sim_plant                                   # group 1, real time, PX4 SITL ports
  python -m sim_plant --lockstep --config configs/emulator.toml
  python -m sim_plant --speed 10 --bind 0.0.0.0
connect: MAVSDK udpin://0.0.0.0:14540 (vehicle 0), :14541 (vehicle 1); pymavlink udpin:0.0.0.0:14540;
QGroundControl listens on UDP 14550 (both vehicles, sysid 1 and 2)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def build_parser(prog: str = "sim_plant") -> argparse.ArgumentParser:
    p = _Parser(prog=prog, description="MAVLink plant emulator: two PX4 SITL-like vehicles carrying one payload.",
                epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("--scenario", default=str(DEFAULT_SCENARIO), type=resolve_config,
                   help="mavlift scenario TOML or a shipped name (mavlift configs; default: paper_group1)")  # fmt: skip
    p.add_argument("--config", default=None, type=resolve_config,
                   help="emulator TOML (ports, rates, params, faults; default: built-in)")  # fmt: skip
    g = p.add_mutually_exclusive_group()
    g.add_argument("--speed", type=float, default=None, metavar="X", help="run X times faster than real time")
    g.add_argument("--lockstep", action="store_true", help="step only when the offboard controller has answered")
    p.add_argument("--bind", default=None, help="address to bind the MAVLink links to (default 127.0.0.1)")
    p.add_argument("--log-level", default="warning", choices=["debug", "info", "warning", "error"])
    p.add_argument("--truth-log", default=None, metavar="CSV",
                   help='write the plant\'s ground truth here, 50 Hz (the 3-D plant, [plant] kind = "3d"; '
                        "docs/plant3d.md)")  # fmt: skip
    return p


def emulate_main(argv: Sequence[str] | None = None, prog: str = "sim_plant") -> int:
    """Run the emulator until SIGINT/SIGTERM; returns the process exit code (for ``mavlift emulate``)."""
    args = build_parser(prog).parse_args(list(argv) if argv is not None else None)
    logging.basicConfig(level=getattr(logging, args.log_level.upper()), stream=sys.stderr,
                        format=f"{prog}: %(levelname)s: %(message)s")  # fmt: skip
    # Imports after argument parsing so --help is instant.
    from dataclasses import replace
    from pathlib import Path

    from mavlift.config import ConfigError, load_scenario
    from sim_plant.clock import ClockSettings
    from sim_plant.config import load_emulator_config
    from sim_plant.plant import PlantError
    from sim_plant.server import BindError, Server, build_plant

    def fail(msg: str) -> int:
        sys.stderr.write(f"{prog}: error: {msg}\n")
        return 2

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # geometry warnings of a scenario are the simulator's business
            scenario = load_scenario(args.scenario)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", FutureWarning)  # a deprecated key: one line, as the errors are
            try:
                cfg = load_emulator_config(args.config)
            finally:  # said before the file's next problem, too
                for w in caught:
                    sys.stderr.write(f"{prog}: warning: {w.message}\n")
        if args.bind is not None:
            cfg = replace(cfg, network=replace(cfg.network, bind=args.bind))
        clock = ClockSettings.from_args(args.speed, args.lockstep, cfg.clock)
        if args.truth_log is not None and cfg.plant.model != "3d":
            return fail('--truth-log: only the 3-D plant keeps a truth log ([plant] kind = "3d")')
        truth = Path(args.truth_log) if args.truth_log is not None else None
        server = Server(scenario, cfg, clock, plant=build_plant(scenario, cfg, truth))
    except (ConfigError, ValueError, OSError) as exc:
        return fail(str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
    try:
        ready = server.open()
    except BindError as exc:
        return fail(f"{exc} (is another emulator or PX4 SITL running?)")

    stop = {"flag": False}

    def on_signal(signum: int, frame: object) -> None:
        stop["flag"] = True

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    for line in ready.lines:
        print(line, flush=True)
    print(f"ready: scenario {scenario.name}, clock {clock.mode.value}"
          + (f" x{clock.speed:g}" if clock.mode.value == "speed" else ""), flush=True)  # fmt: skip
    try:
        server.run(lambda: stop["flag"])
    except PlantError as exc:
        sys.stderr.write(f"{prog}: error: {exc}\n")
        return 1
    finally:
        server.close()
    return 0


def main() -> None:
    sys.exit(emulate_main())


if __name__ == "__main__":
    main()
