"""``python -m sim_plant.px4_sim``: the 3-D plant as PX4's external simulator for two SITL instances.

Start it first (it listens on TCP 127.0.0.1:4560+K and 4560+K+1), then PX4 instances K and K+1 in external mode
(airframe 10016 none_iris). Exit codes: 0 after SIGINT/SIGTERM or --duration, 2 for bad arguments or a bad config
or a taken port (one line on stderr), 3 when a PX4 connection was lost or never came.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import NoReturn


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="python -m sim_plant.px4_sim", description=__doc__.split("\n\n")[0])
    p.add_argument("config", help='mavlift scenario TOML with a [plant] table (kind = "3d")')
    p.add_argument("--instance", type=int, default=0, metavar="K", help="first PX4 instance (TCP 4560+K, 4560+K+1)")
    p.add_argument("--speed", type=float, default=1.0, metavar="X",
                   help="lockstep pace: X times real time (0: as fast as PX4 answers; default 1)")  # fmt: skip
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S s of PX4 time")
    p.add_argument("--truth-log", default=None, metavar="CSV", help="write the plant's truth here (50 Hz)")
    p.add_argument("--no-swing", action="store_true", help="no swing sensor (docs/interfaces.md)")
    p.add_argument("--swing-port", type=int, default=None, metavar="P",
                   help="send the swing sensor to UDP 127.0.0.1:P (default PX4's payload link 14280+K)")  # fmt: skip
    p.add_argument("--connect-timeout", type=float, default=120.0, metavar="S")
    p.add_argument("--answer-timeout", type=float, default=10.0, metavar="S",
                   help="a PX4 silent this long (wall) counts as lost")  # fmt: skip
    p.add_argument("--busy-poll-us", type=int, default=0, metavar="US",
                   help="look for PX4's answers without sleeping for up to US microseconds (default 0)")  # fmt: skip
    p.add_argument("--rt-priority", type=int, default=None, metavar="N",
                   help="run the loop as SCHED_FIFO N (1-99, 0 off; default: plant.rt_priority)")  # fmt: skip
    p.add_argument("-v", "--verbose", action="store_true")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, stream=sys.stderr,
                        format="px4_sim: %(message)s")  # fmt: skip
    from mavlift.offboard.realtime import RealtimeScheduling
    from sim_plant.plant3d.world import World3d
    from sim_plant.px4_sim.config import PlantConfigError, load_plant
    from sim_plant.px4_sim.server import Px4Simulator, SimSettings, SimulatorError, describe

    try:
        setup = load_plant(args.config)
        settings = SimSettings(
            first_instance=args.instance, speed=args.speed, home=setup.home, noise=setup.noise, seed=setup.seed,
            truth_log=Path(args.truth_log) if args.truth_log else None, swing_enabled=not args.no_swing,
            swing_target=("127.0.0.1", args.swing_port) if args.swing_port else None,
            connect_timeout_s=args.connect_timeout, answer_timeout_s=args.answer_timeout,
            busy_poll_us=args.busy_poll_us,
        )  # fmt: skip
        rt = RealtimeScheduling(setup.rt_priority if args.rt_priority is None else args.rt_priority)
        sim = Px4Simulator(World3d(setup.params, setup.start), settings)
    except (PlantConfigError, SimulatorError, ValueError) as exc:
        print(f"px4_sim: error: {exc}", file=sys.stderr)
        return 2

    def _stop(signum: int, frame: object) -> None:
        sim.stop_requested = True

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    print(f"px4_sim: pid {os.getpid()} listening on TCP 127.0.0.1:{settings.sim_ports[0]} and "
          f":{settings.sim_ports[1]}", flush=True)  # fmt: skip
    try:
        with rt:
            if rt.refusal:
                print(f"px4_sim: warning: {rt.refusal}", file=sys.stderr)
            lost = sim.run(max_sim_s=args.duration)
    except SimulatorError as exc:
        print(f"px4_sim: error: {exc}", file=sys.stderr)
        sim.close()
        return 3
    finally:
        describe(sim)
    sim.close()
    return 3 if lost else 0


if __name__ == "__main__":
    sys.exit(main())
