"""The flying half of ``mavlift``: ``mission run`` and the per-vehicle commands (status, arm, disarm, kill,
takeoff, land, hold). Bad input (config, URL, sysid) is one line and exit code 2, before anything is armed.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

from mavlift._jit import MISSION_KERNELS, announce_compile
from mavlift.backends.base import Backend, VehiclesBackend
from mavlift.backends.px4_plant import Px4PlantBackend
from mavlift.backends.px4_sitl import PX4_BUILD_ENV
from mavlift.config import load_mission
from mavlift.config.files import plant_kind_of
from mavlift.config.shipped import resolve_config
from mavlift.control.registry import LAW_HELP, law_argument
from mavlift.errors import UsageError
from mavlift.link.clock import MonotonicClock
from mavlift.link.transport import MavlinkLink
from mavlift.link.urls import parse_url
from mavlift.offboard import actions
from mavlift.offboard.fleet import Fleet, WaitTimeoutError, wait_for_heartbeats
from mavlift.offboard.settings import default_url
from mavlift.offboard.vehicle import Vehicle

EPILOG_MISSION = """examples:
  mavlift mission run configs/paper_group1.toml --emulator
  mavlift mission run configs/px4_payload.toml --emulator        # the 3-D plant: emulator_3d.toml
  mavlift mission run configs/px4_payload.toml --emulator configs/emulator_3d.toml --law pd
  mavlift mission run configs/px4_sitl.toml --dry-run
  mavlift mission run configs/paper_group1.toml --url udpin://0.0.0.0:14540 --url udpin://0.0.0.0:14541
  mavlift mission run configs/px4_sitl.toml --resume      # take over vehicles left in the air by a dead run
exit status: 0 success, 1 the mission failed safely (failsafe, abort), 2 bad input (nothing armed)"""
EPILOG_VEHICLE = """examples:
  mavlift status --watch
  mavlift arm --vehicle 1
  mavlift land --all
  mavlift kill --vehicle 2 --yes
  mavlift hold --config configs/px4_sitl.toml
vehicles default to PX4 SITL's API ports: udpin://0.0.0.0:14540 (sysid 1) and :14541 (sysid 2)"""


#: Bad input of a flying command: the CLI's one usage error (one line, exit 2); the old name kept for importers.
FlyUsageError = UsageError


def _one_law(value: str) -> str:
    """``--law`` of a mission: one law (``all`` is for offline runs)."""
    if value == "all":
        raise argparse.ArgumentTypeError("a mission flies one law, not 'all'")
    return law_argument(value)


def add_fly_commands(sub: Any, parser_class: type[argparse.ArgumentParser]) -> None:
    fmt = argparse.RawDescriptionHelpFormatter
    m = sub.add_parser("mission", help="fly a mission on two vehicles (or the bundled emulator)")
    msub = m.add_subparsers(dest="mission_command", required=True, parser_class=parser_class)
    r = msub.add_parser("run", help="connect, arm, fly the law to the targets, settle, land", epilog=EPILOG_MISSION,
                        formatter_class=fmt)  # fmt: skip
    r.add_argument("config", type=resolve_config, nargs="?",
                   help="scenario TOML with optional [[vehicle]] and [mission] tables, or a shipped name "
                        "(mavlift configs)")  # fmt: skip
    r.add_argument("--emulator", nargs="?", const=True, default=False, type=resolve_config, metavar="EMULATOR_TOML",
                   help="start the bundled emulator (lockstep) and fly it; EMULATOR_TOML: its settings without "
                        "[network] (e.g. emulator_3d.toml: the 3-D plant, docs/plant3d.md). A config with "
                        '[plant] kind = "3d" gets emulator_3d.toml')  # fmt: skip
    r.add_argument("--url", action="append", metavar="URL", help="vehicle URL (give twice: UAV 1, then UAV 2)")
    r.add_argument("--law", type=_one_law, metavar="LAW", help=f"override mission.law: {LAW_HELP}")
    r.add_argument("--out", help="run folder (default: runs/<time>-<config>)")
    r.add_argument("--dry-run", action="store_true", help="connect and print the setpoints it would send; arm nothing")
    r.add_argument("--resume", action="store_true",
                   help="take over two vehicles already armed (e.g. in Hold after the bridge died): no arming, "
                        "stream, OFFBOARD, fly to the targets, land")  # fmt: skip
    add_px4_arguments(r)
    r.set_defaults(fn=cmd_mission_run)

    for name, hlp in (
        ("status", "mode, armed, position, battery and link of each vehicle"),
        ("arm", "arm"),
        ("disarm", "disarm (refused by the autopilot while flying)"),
        ("kill", "forced disarm: motors stop at once, even in the air (needs --yes)"),
        ("takeoff", "arm if needed, then take off to MIS_TAKEOFF_ALT"),
        ("land", "land where it is"),
        ("hold", "switch to Hold (AUTO.LOITER)"),
    ):
        p = sub.add_parser(name, help=hlp, epilog=EPILOG_VEHICLE, formatter_class=fmt)
        who = p.add_mutually_exclusive_group()
        who.add_argument("--vehicle", type=int, choices=(1, 2), help="only this vehicle (1 or 2)")
        who.add_argument("--all", action="store_true", help="every vehicle (the default)")
        p.add_argument("--config", type=resolve_config,
                       help="take URLs and sysids from this config's [[vehicle]] tables")  # fmt: skip
        p.add_argument("--url", action="append", metavar="URL", help="vehicle URL (repeat for vehicle 2)")
        p.add_argument("--sysid", action="append", type=int, metavar="N", help="expected sysid (repeat)")
        p.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for a heartbeat (default 5)")
        p.add_argument("--px4-instance", type=int, default=None, metavar="K",
                       help="the PX4 SITL instances K and K+1 (URLs and sysids from the instance numbers)")  # fmt: skip
        if name == "status":
            p.add_argument("--watch", action="store_true", help="refresh every second until Ctrl-C")
        if name == "kill":
            p.add_argument("--yes", action="store_true", help="confirm: the vehicle will fall")
        if name == "land":
            p.add_argument("--no-wait", action="store_true", help="return once the autopilot accepted the landing")
            p.add_argument("--land-timeout", type=float, default=120.0,
                           help="seconds to wait for touchdown and disarm (default 120)")  # fmt: skip
        p.set_defaults(fn=cmd_vehicle, action=name)

    from mavlift.backends.px4_cli import add_px4_commands

    add_px4_commands(sub, parser_class)


def add_px4_arguments(r: argparse.ArgumentParser) -> None:
    """``--px4-sitl [BUILD_DIR] [--px4-instance K] [--px4-speed X]`` (docs/px4_sitl.md)."""
    r.add_argument("--px4-sitl", nargs="?", const="", default=None, metavar="BUILD_DIR",
                   help="start two PX4 SITL (SIH) instances from this PX4 build folder (default: $MAVLIFT_PX4_BUILD), "
                        "fly them, stop them afterwards; overrides the config's vehicle url/sysid. A config "
                        "with [plant] kind = \"3d\" runs them in external mode on the 3-D plant "
                        "(docs/plant3d.md)")  # fmt: skip
    r.add_argument("--px4-instance", type=int, default=None, metavar="K",
                   help="PX4 SITL instances K and K+1 (sysids K+1, K+2, API ports 14540+K, 14541+K): with "
                        "--px4-sitl the ones to start (default 0), without it ones already running")  # fmt: skip
    r.add_argument("--px4-speed", type=float, default=None, metavar="X",
                   help="with --px4-sitl: PX4_SIM_SPEED_FACTOR (SIH runs X times real time)")  # fmt: skip


# --- mission run ---------------------------------------------------------------------------------------------


def cmd_mission_run(args: argparse.Namespace) -> int:
    from mavlift.backends.base import BackendStartError, watchdog
    from mavlift.offboard.mission import Mission, MissionAbortError, MissionStatus
    from mavlift.runlog.run import RunFolder, default_run_dir
    from mavlift.sim.metrics import metrics_table

    backend = select_backend(args)  # every flag checked: one line and exit 2 before anything is started or written
    cfg = load_mission(args.config, urls=(args.url[0], args.url[1]) if args.url else (None, None))
    cfg = backend.configure(cfg)
    if args.law:
        cfg = dataclasses.replace(cfg, mission=dataclasses.replace(cfg.mission, law=args.law))
    for w in cfg.rate_warnings():
        sys.stderr.write(f"mavlift: warning: {w}\n")
    run = None
    created = False
    if args.dry_run and args.out:
        sys.stderr.write(f"mavlift: --dry-run writes nothing: --out {args.out} is not used\n")
    if not args.dry_run:
        out = Path(args.out) if args.out else default_run_dir(cfg.scenario.name)
        # A killed run's folder is the record of what happened: a new run (a --resume too) never writes into it.
        # A folder that records no flight (a connect that failed, nothing armed) may be flown into again.
        if holds_a_flight(out):
            raise FlyUsageError(f"--out {out}: already holds a run; give a new folder")
        created = not out.exists()
        run = RunFolder(out, config_file=Path(args.config))
    try:
        try:
            links = backend.start(cfg, run.path if run is not None else None, run.tlog if run is not None else None)
        except BaseException as exc:
            # Nothing was armed: no run folder is left behind that records nothing (its logs, if any, stay).
            if run is not None:
                run.close()
                if created:
                    discard_empty_run(run.path)
            if isinstance(exc, BackendStartError):
                sys.stderr.write(f"mavlift: error: {exc}\n")
                return exc.exit_code
            raise
        fleet = Fleet([Vehicle(i, cfg.vehicles[i].sysid, links[i]) for i in (0, 1)], MonotonicClock())
        announce_compile(MISSION_KERNELS)  # the Mission loads (or compiles) its step's kernels before it connects
        mission = Mission(cfg, fleet, run, out=sys.stderr, dry_run=args.dry_run, resume=args.resume)
        fleet.watchdogs.append(watchdog(backend, lambda why: MissionAbortError(MissionStatus.LINK_LOST, why)))
        result = mission.run()
    finally:
        backend.stop()  # after the mission has landed both (Ctrl-C and errors too); collects its logs
    if result.metrics is not None:
        print(metrics_table({cfg.mission.law: result.metrics}, title=cfg.scenario.name))
    print(f"exit status: {result.status.name} ({result.reason})")
    if run is not None:
        print(f"results in {run.path}")
    return result.status.exit_code


def select_backend(args: argparse.Namespace) -> Backend:
    """The backend ``mission run``'s flags name (``mavlift.backends``), every flag checked first:
    ``--emulator [FILE]``, ``--px4-sitl [BUILD]`` (SIH, or the 3-D plant for a config whose ``[plant]`` is it),
    ``--url`` twice or ``--px4-instance K`` alone (vehicles already running), else the config's own vehicles."""
    from mavlift.backends.base import VehiclesBackend
    from mavlift.backends.emulator import EmulatorBackend

    _config_given_as_build(args)
    if args.config is None:
        if isinstance(args.emulator, str):
            # `mission run --emulator CONFIG`: the optional value of --emulator took the scenario; with no other
            # config given, the value is the scenario and the emulator its default.
            args.config, args.emulator = args.emulator, True
        else:
            raise FlyUsageError("the following arguments are required: config")
    urls = list(args.url or [])
    if args.emulator and urls:
        raise FlyUsageError("--emulator and --url exclude each other")
    if len(urls) not in (0, 2):
        raise FlyUsageError(f"--url must be given twice (UAV 1, UAV 2), got {len(urls)}")
    if args.resume and (args.emulator or args.dry_run):
        raise FlyUsageError("--resume takes over vehicles already flying: not with --emulator (a new one) or --dry-run")
    if (args.px4_sitl is not None or args.px4_instance is not None) and (args.emulator or urls):
        raise FlyUsageError("--px4-sitl / --px4-instance name the vehicles: not with --emulator or --url")
    plant3d = _plant3d(args, urls)  # a [plant] kind = "3d": PX4 in external mode on the 3-D plant
    if plant3d is not None:
        return plant3d
    if args.emulator:
        return EmulatorBackend(Path(args.config), _emulator_config(args))
    if args.px4_sitl is not None:
        from mavlift.backends.px4_run import Px4SihBackend, resolve_build

        # Before the run folder is made: a bad build path is one line and leaves nothing behind.
        build = str(resolve_build(args.px4_sitl))
        first = 0 if args.px4_instance is None else args.px4_instance
        return Px4SihBackend(build, first, args.px4_speed)
    if args.px4_instance is not None:
        return _Px4Instances(args.px4_instance)
    return VehiclesBackend()


def _config_given_as_build(args: argparse.Namespace) -> None:
    """``--px4-sitl CONFIG.toml``: the optional build folder of ``--px4-sitl`` took a config file. With no other
    config given it is the config, flown on the default build (as ``--emulator CONFIG``); next to a config it is
    a mix-up, named in one line."""
    build = args.px4_sitl
    if not build or not build.lower().endswith(".toml"):
        return
    if args.config is None:
        args.config, args.px4_sitl = resolve_config(build), ""
        return
    raise FlyUsageError(f"--px4-sitl {build}: a config file, not a PX4 build folder (bin/px4, etc/); give the build "
                        f"folder after --px4-sitl, or nothing for ${PX4_BUILD_ENV}")  # fmt: skip


def _emulator_config(args: argparse.Namespace) -> Path | None:
    """The emulator settings file of ``--emulator [FILE]``: the one given, else the shipped emulator_3d.toml for a
    config whose ``[plant]`` is the 3-D plant (kind = "3d"), else none (the emulator's defaults)."""
    import tomllib

    from mavlift.backends.emulator_process import EmulatorError, user_emulator_config

    if isinstance(args.emulator, str):
        try:
            user_emulator_config(Path(args.emulator), signing=False)
        except EmulatorError as exc:
            raise FlyUsageError(f"--emulator {exc}") from None
        with contextlib.suppress(OSError, tomllib.TOMLDecodeError, ValueError):  # checked just above
            _, note = plant_kind_of(tomllib.loads(Path(args.emulator).read_text(encoding="utf-8")).get("plant"),
                                    args.emulator)  # fmt: skip
            if note is not None:
                sys.stderr.write(f"mavlift: warning: {note}\n")
        return Path(args.emulator)

    from mavlift.config.shipped import shipped_config

    try:
        doc = tomllib.loads(Path(args.config).read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError):
        return None
    try:
        kind, _ = plant_kind_of(doc.get("plant"))  # a deprecated spelling is warned about once, by _plant3d
    except ValueError:
        return None  # _plant3d names it
    if kind == "3d":
        return Path(shipped_config("emulator_3d"))
    return None


def holds_a_flight(out: Path) -> bool:
    """Whether run folder ``out`` records a flight (something may have been armed): its summary says so, or,
    without a summary (a killed run), control.csv has rows or the tlog has traffic."""
    summary = out / "summary.json"
    if summary.exists():
        try:
            status = json.loads(summary.read_text()).get("exit_status")
        except (OSError, ValueError, AttributeError):
            return True
        return status not in ("CONNECT_FAILED", "PREFLIGHT_FAILED", "DRY_RUN")
    csv_path, tlog = out / "control.csv", out / "flight.tlog"
    if csv_path.exists():
        with csv_path.open() as fh:
            if len(fh.readlines(1 << 16)) > 1:
                return True
    return tlog.exists() and tlog.stat().st_size > 0


def discard_empty_run(path: Path) -> None:
    """Remove a run folder this run created that holds only what it wrote before flying (config copy, empty
    tlog, control.csv header); anything else in it is left alone."""
    if holds_a_flight(path):
        return
    for name in ("scenario.toml", "flight.tlog", "control.csv"):
        with contextlib.suppress(FileNotFoundError):
            (path / name).unlink()
    with contextlib.suppress(OSError):
        path.rmdir()  # only if empty


class _Px4Instances(VehiclesBackend):
    """``--px4-instance K`` without ``--px4-sitl``: PX4 SITL instances K and K+1 already running (e.g. started by
    ``mavlift px4 start``), at their API ports and system ids."""

    name = "px4-instances"

    def __init__(self, first_instance: int) -> None:
        self.first_instance = first_instance

    def configure(self, cfg: Any) -> Any:
        from mavlift.backends.px4_run import instance_endpoints, with_endpoints

        return with_endpoints(cfg, instance_endpoints(self.first_instance))


def _plant3d(args: argparse.Namespace, urls: list[str]) -> Px4PlantBackend | None:
    """The 3-D plant setup if the config asks for one ([plant] kind = "3d") and --px4-sitl is given."""
    import tomllib

    from mavlift.backends.px4_sitl import free_instance_block, require_px4_build

    try:
        doc = tomllib.loads(Path(args.config).read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError):
        return None  # load_mission names the problem
    plant = doc.get("plant")
    if plant is None:
        return None  # --px4-sitl without a [plant]: PX4's SIH (_start_px4)
    try:
        kind, note = plant_kind_of(plant, args.config)
    except ValueError as exc:
        raise FlyUsageError(str(exc)) from None
    if note is not None:
        sys.stderr.write(f"mavlift: warning: {note}\n")
    if not (isinstance(plant, dict) and kind == "3d"):
        return None  # no 3-D plant (kind = "paper": the plant's own payload only): PX4's SIH; load_mission checks it
    if args.emulator and args.px4_sitl is None:
        return None  # the 3-D plant behind the bundled emulator (_emulator_config)
    if args.px4_sitl is None:
        raise FlyUsageError(
            "this config's [plant] is the 3-D plant, PX4's external simulator: give --px4-sitl BUILD_DIR"
        )
    if urls or args.emulator or args.resume:
        raise FlyUsageError("--px4-sitl starts its own vehicles: not with --url, --emulator or --resume")
    if args.px4_speed is not None:
        raise FlyUsageError("--px4-speed is SIH's speed factor; the 3-D plant runs PX4 in lockstep at real time")
    try:
        build = require_px4_build(args.px4_sitl or None)
    except ValueError as exc:
        raise FlyUsageError(f"--px4-sitl {exc}" if args.px4_sitl else str(exc)) from None
    # default: a free pair (the plant's own TCP ports must be free too), not instance 0
    k = args.px4_instance if args.px4_instance is not None else free_instance_block(2)
    swing = (doc.get("mission") or {}).get("swing", "required") != "disabled"
    return Px4PlantBackend(Path(args.config), build, k, swing)


# --- per-vehicle commands ------------------------------------------------------------------------------------


def _targets(args: argparse.Namespace) -> list[tuple[int, str, int, bytes | None]]:
    """(index, url, sysid, signing key) of each vehicle the command is for; the index keeps its number in
    messages. Keys come from ``--config`` only."""
    keys: list[bytes | None] = []
    if args.px4_instance is not None:
        from mavlift.backends.px4_run import instance_endpoints

        if args.config or args.url or args.sysid:
            raise FlyUsageError("--px4-instance names the vehicles: not with --config, --url or --sysid")
        pairs = [(e.url, e.sysid) for e in instance_endpoints(args.px4_instance)]
    elif args.config:
        cfg = load_mission(args.config)
        pairs = [(v.url.url, v.sysid) for v in cfg.vehicles]
        keys = [v.signing_key for v in cfg.vehicles]
    else:
        urls = args.url or [default_url(0).url, default_url(1).url]
        sysids = args.sysid or list(range(1, len(urls) + 1))
        if len(sysids) != len(urls):
            raise FlyUsageError(f"{len(urls)} --url but {len(sysids)} --sysid")
        for u in urls:
            parse_url(u)
        pairs = list(zip(urls, sysids, strict=True))
    indexed = [(i, u, sid, keys[i] if i < len(keys) else None) for i, (u, sid) in enumerate(pairs)]
    if args.vehicle:
        if args.vehicle > len(pairs):
            raise FlyUsageError(f"--vehicle {args.vehicle}: only {len(pairs)} vehicle(s) configured")
        indexed = [indexed[args.vehicle - 1]]
    return indexed


def cmd_vehicle(args: argparse.Namespace) -> int:
    if args.action == "kill" and not args.yes:
        raise FlyUsageError("kill stops the motors at once, in the air too: add --yes to confirm")
    if not (math.isfinite(args.timeout) and args.timeout > 0):
        raise FlyUsageError(f"--timeout must be a positive number of seconds, got {args.timeout}")
    land_timeout = getattr(args, "land_timeout", 1.0)
    if not (math.isfinite(land_timeout) and land_timeout > 0):
        raise FlyUsageError(f"--land-timeout must be a positive number of seconds, got {land_timeout}")
    targets = _targets(args)
    links = [MavlinkLink(u, signing_key=key, link_id=i) for i, u, _, key in targets]
    vehicles = [Vehicle(i, sid, link) for link, (i, _, sid, _) in zip(links, targets, strict=True)]
    fleet = Fleet(vehicles, MonotonicClock())
    try:
        silent = wait_for_heartbeats(fleet, args.timeout, sys.stderr)
        if silent:
            names = ", ".join(v.name for v in silent)
            sys.stderr.write(f"mavlift: error: {names}: no HEARTBEAT within {args.timeout:g} s\n")
            return 2
        if args.action == "status":
            return _status(fleet, watch=args.watch)
        failed = 0
        accepted = []
        for v in vehicles:
            outcomes = _act(fleet, v, args.action)
            if all(o.ok for o in outcomes):
                print(f"{v.name}: {args.action}: accepted")
                accepted.append(v)
            else:
                print(f"mavlift: error: {next(o for o in outcomes if not o.ok).describe()}", file=sys.stderr)
                failed += 1
        if args.action == "land" and not args.no_wait and accepted:
            failed += _wait_disarmed(fleet, accepted, land_timeout)
        return 1 if failed else 0
    finally:
        for link in links:
            link.close()


#: The one-shot commands' actions (``offboard.actions``); takeoff arms first where the vehicle is not armed.
_ACTIONS = {"arm": actions.ARM, "disarm": actions.DISARM, "kill": actions.KILL, "takeoff": actions.TAKEOFF,
            "land": actions.LAND, "hold": actions.HOLD}  # fmt: skip


def _act(fleet: Fleet, v: Vehicle, action: str) -> list[actions.ActionOutcome]:
    """The action named on the command line, on vehicle ``v``: its outcomes (takeoff: the arm's first, if any)."""
    if action not in _ACTIONS:  # pragma: no cover - argparse limits the choices
        raise FlyUsageError(f"unknown action {action}")
    done: list[actions.ActionOutcome] = []
    if action == "takeoff":
        hb = v.cache.heartbeat
        if hb is None or not hb.value.armed:
            done += actions.perform(fleet, [v], actions.ARM)
            if not done[-1].ok:
                return done
    return done + actions.perform(fleet, [v], _ACTIONS[action])


def _wait_disarmed(fleet: Fleet, vehicles: list[Vehicle], timeout_s: float) -> int:
    """Wait until every vehicle's HEARTBEAT says disarmed (touched down and auto-disarmed); how many did not."""

    def down() -> bool:
        return all(v.cache.heartbeat is not None and not v.cache.heartbeat.value.armed for v in vehicles)

    with contextlib.suppress(WaitTimeoutError):  # who is still armed is said below, vehicle by vehicle
        fleet.wait_until(down, timeout_s, "touchdown and disarm")
    late = [v for v in vehicles if v.cache.heartbeat is None or v.cache.heartbeat.value.armed]
    for v in vehicles:
        if v in late:
            print(f"mavlift: error: {v.name}: not landed and disarmed within {timeout_s:g} s", file=sys.stderr)
        else:
            print(f"{v.name}: landed and disarmed")
    return len(late)


def _status(fleet: Fleet, *, watch: bool) -> int:
    last = {v.sysid: (v.link.stats.rx_packets, fleet.clock.now()) for v in fleet.vehicles}
    try:
        while True:
            t_end = fleet.clock.now() + 1.0
            while fleet.clock.now() < t_end:
                fleet.pump()
                fleet.idle()
            for v in fleet.vehicles:
                c = v.cache
                hb = c.heartbeat.value if c.heartbeat else None
                lp = c.local_position.value if c.local_position else None
                pos = "no position" if lp is None else "NED " + " ".join(f"{x:+.2f}" for x in lp.position_ned_m) + " m"
                batt = f"battery {c.battery_remaining_pct.value}%" if c.battery_remaining_pct else "battery ?"
                n0, t0 = last[v.sysid]
                now = fleet.clock.now()
                rate = (v.link.stats.rx_packets - n0) / max(now - t0, 1e-9)
                last[v.sysid] = (v.link.stats.rx_packets, now)
                mode = hb.mode_label if hb else "?"
                armed = "ARMED" if hb and hb.armed else "disarmed"
                # "unknown": valid frames of ids newer than the dialect (PX4 sends some), not corruption.
                ls = v.link.stats
                link = f"link {rate:.0f} msg/s, {ls.rx_bad} bad, {ls.rx_unknown} unknown"
                print(f"{v.name}: {mode} {armed} | {pos} | {batt} | {link}")
            sys.stdout.flush()
            if not watch:
                return 0
            time.sleep(0.0)
    except KeyboardInterrupt:
        return 0
