"""The mission runner: connect -> preflight -> stream -> arm -> OFFBOARD -> fly the law -> settle -> land.

``Mission.run`` keeps the sequence and the abort policy; the parts live beside it, one responsibility each:
``rules.status`` (phases, outcomes) and ``rules.safety`` (the safety rules, pure), ``loop`` (the tick: steps,
safety, status line), ``streamer`` (the setpoint stream), ``flightlog`` (control.csv), ``preflight`` (connect,
preflight, origins, the dry run), ``procedures`` (arm and OFFBOARD, take-over, land, hold, disarm, kill).

Safety rules every path keeps:

* OFFBOARD is only entered with a setpoint stream already live for ``stream_before_offboard_s`` (> 1 s), and
  the stream is only stopped after each vehicle has left OFFBOARD (a failsafe or landing mode acknowledged):
  no path leaves a vehicle armed in OFFBOARD without setpoints. A vehicle that cannot be reached is left to
  its own offboard-loss failsafe (PX4's COM_OF_LOSS_T), which is what it is for.
* Stale telemetry (``stale_s`` in vehicle time, or ``link_timeout_wall_s`` of silence), a lost swing
  sensor, swing beyond ``swing_limit_deg`` or leaving the geofence: both vehicles to Hold (or Land), and the
  run ends with the named reason.
* Ctrl-C / SIGTERM: the law stops, both vehicles land, the runner waits for touchdown (bounded) and exits.
  A second Ctrl-C kills (forced disarm) after a warning. control.csv goes on through the landing to disarm.
* Armed vehicles are flown only on request (``resume``, after a crashed bridge): then both must be armed,
  arming is skipped, and each is first switched to Hold so that a pending offboard-loss failsafe cannot
  snap back to OFFBOARD on the first setpoint, before the stream has run its > 1 s.
"""

from __future__ import annotations

import gc
import signal
import sys
import time
from dataclasses import dataclass, field
from types import FrameType
from typing import Any, TextIO

import numpy as np

from mavlift.control.kernels import law_kernel_rows
from mavlift.control.laws import term_gains
from mavlift.frames import PlaneMapping
from mavlift.offboard.fleet import Fleet, WaitTimeoutError
from mavlift.offboard.flightlog import EXTRA_COLUMNS, FlightLog, resolved_config
from mavlift.offboard.loop import ControlLoop
from mavlift.offboard.preflight import UNUSED_STREAMS, Preflight
from mavlift.offboard.procedures import Procedures, shows
from mavlift.offboard.realtime import RealtimeScheduling
from mavlift.offboard.settings import MissionConfig
from mavlift.offboard.step import N_SNAPSHOT, run_step
from mavlift.offboard.streamer import SetpointStreamer
from mavlift.offboard.vehicle import Vehicle
from mavlift.rules.status import MissionAbortError, MissionStatus, Phase
from mavlift.runlog.run import RunFolder
from mavlift.sim.metrics import Metrics, blind_swing, mission_metrics
from mavlift.sim.pylaw import LawError

_shows = shows  # its old name here (tests/test_fleet.py); it lives in procedures now

__all__ = ["EXTRA_COLUMNS", "UNUSED_STREAMS", "Mission", "MissionAbortError", "MissionResult", "MissionStatus", "Phase"]


#: Abort reasons that land whatever ``on_failsafe`` says: the operator asked, the flight ran out of time, or the
#: payload's phases failed near the ground (a Hold there leaves the payload hanging low or snagged).
_LAND_ON = (MissionStatus.USER_ABORT, MissionStatus.TIMEOUT, MissionStatus.LOAD_NOT_FOUND,
            MissionStatus.SET_DOWN_FAILED)  # fmt: skip


@dataclass
class MissionResult:
    status: MissionStatus
    reason: str
    summary: dict[str, Any] = field(default_factory=dict)
    metrics: Metrics | None = None


class Mission:
    """One run of ``cfg`` on ``fleet`` (vehicle 0 = the paper's UAV 1); logs into ``run`` if given.

    The vehicles' links and sysids come in with ``fleet`` (a backend, the emulator or the CLI's ``--url``,
    builds them); ``cfg`` says how to fly them."""

    def __init__(self, cfg: MissionConfig, fleet: Fleet, run: RunFolder | None, *, out: TextIO = sys.stderr,
                 dry_run: bool = False, resume: bool = False, status_period_s: float = 1.0) -> None:  # fmt: skip
        self.cfg = cfg
        self.resume = resume
        self.fleet = fleet
        fleet.busy_poll_s = cfg.mission.busy_poll_us * 1e-6
        self.rt = RealtimeScheduling(cfg.mission.rt_priority)  # entered for the run only
        self.run_folder = run
        self.out = out
        self.dry_run = dry_run
        law = cfg.scenario.law(cfg.mission.law)  # the one build of the law for this mission
        # Built once (the gains are frozen) rather than at every logged step: each law term's masked gains.
        gains = np.array(list(term_gains(law).values()))
        target_q = cfg.scenario.target_state()
        self.streamer = SetpointStreamer(fleet.vehicles, fleet.clock)
        self.log = FlightLog(cfg, run, gains, target_q)
        self.loop = ControlLoop(cfg, fleet, law, self.log, self.streamer, out=out, status_period_s=status_period_s)
        # The law's kernel id as the step planned it (LAW_NONE for a plain-Python law), for the logged terms.
        self.log.law_id = self.loop.plan.law_id
        self.preflight = Preflight(cfg, fleet, self.loop, out=out, resume=resume)
        self.procedures = Procedures(cfg, fleet, self.loop, out=out, resume=resume)
        # Load (or, after an install or an edit, compile) the step's kernels now: a first call in flight
        # would stall the setpoint stream for up to seconds. (A stateful law's memory is held: no flight yet.)
        run_step(self.loop.plan, np.zeros(N_SNAPSHOT), hold=True)
        law_kernel_rows(self.log.law_id, gains, np.zeros((1, 14)), target_q, np.empty((1, 4 * len(gains))))
        self.failsafe_at: float | None = None
        self.metrics: Metrics | None = None

    # --- what tests, scripts and the CLI read ------------------------------------------------------------------

    @property
    def vehicles(self) -> list[Vehicle]:
        return self.fleet.vehicles

    @property
    def phase(self) -> Phase:
        return self.loop.phase

    @property
    def steps(self) -> int:
        return self.loop.steps

    @property
    def mappings(self) -> tuple[PlaneMapping, PlaneMapping]:
        return self.loop.mappings

    @property
    def killed(self) -> bool:
        return self.procedures.killed

    @property
    def settled(self) -> bool:
        return self.loop.settled

    @property
    def _offboard_t(self) -> float | None:  # the bridge-clock vehicle time of the switch to OFFBOARD
        return self.loop.offboard_t

    @property
    def _t0_vehicle(self) -> float | None:  # the vehicle time of control.csv's t = 0
        return self.log.t0_vehicle_s

    def vehicle_now(self) -> float:
        return self.loop.vehicle_now()

    # --- the whole run -------------------------------------------------------------------------------------

    def _on_signal(self, signum: int, frame: FrameType | None) -> None:
        self.loop.interrupts += 1
        if self.loop.interrupts == 1:
            self.out.write("\nmavlift: interrupted: landing both vehicles (Ctrl-C again to KILL the motors)\n")
        else:
            self.out.write("\nmavlift: second interrupt: motors will be killed\n")

    def fly(self) -> None:
        """The flight phase: the law flies both until settled (or a verdict ends it)."""
        self.procedures.fly()

    def run(self) -> MissionResult:
        band = self.cfg.mission.settle_band_m
        status, reason = MissionStatus.COMPLETE, f"settled within {band:g} m of the targets and landed"
        p = self.procedures
        old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            for s in old:
                signal.signal(s, self._on_signal)
        except ValueError:  # not the main thread: no signal handling
            old = {}
        self.fleet.on_tick = self.loop.tick  # for the whole run: the loop's own state says what a tick does
        wall0 = time.monotonic()
        self.log.start()
        if self.cfg.mission.swing == "disabled":
            limit = self.cfg.mission.swing_limit_deg
            self.out.write(f'mavlift: note: mission.swing = "disabled": the swing is not measured, the law flies '
                           f"with th = 0 and the swing limit ({limit:g} deg) cannot act\n")  # fmt: skip
        if self.rt.__enter__().refusal:
            self.out.write(f"mavlift: warning: {self.rt.refusal}\n")
        try:
            self.preflight.connect()
            self.preflight.check()
            if self.dry_run:
                self.preflight.print_dry_run()
                status, reason = MissionStatus.DRY_RUN, "connected and computed setpoints; nothing armed or sent"
            else:
                # Everything built so far lives for the whole run: frozen out of the garbage collector's
                # generations (after a collection, so no garbage is kept), a full collection in flight does
                # not scan it: fewer ms-long loop stalls. Unfrozen when the run ends.
                gc.collect()
                gc.freeze()
                p.arm_and_offboard()
                self.fly()
                if self.cfg.mission.set_down:
                    p.set_down()
                self.loop.begin_abort()  # the flight is over: nothing more to judge, the landing is logged
                problems = p.land_all()
                if problems:
                    status, reason = MissionStatus.TIMEOUT, "; ".join(problems)
                elif self.loop.interrupts:
                    status, reason = MissionStatus.USER_ABORT, "interrupted (Ctrl-C / SIGTERM) while landing"
        except (MissionAbortError, WaitTimeoutError, LawError) as exc:
            # A WaitTimeoutError is a wall-clock backstop running out (the vehicle-time checks should have
            # fired first): it ends the mission like a timeout, never as a traceback with vehicles armed. A
            # plain-Python law that raised ends it as LAW_FAILED (the loop's verdict, or, outside a tick, here).
            abort = exc if isinstance(exc, MissionAbortError) else MissionAbortError(
                MissionStatus.LAW_FAILED if isinstance(exc, LawError) else MissionStatus.TIMEOUT, str(exc))  # fmt: skip
            status, reason = abort.status, abort.reason
            self.failsafe_at = self.vehicle_now()
            self.out.write(f"mavlift: {status.name}: {reason}\n")
            if status not in (MissionStatus.CONNECT_FAILED, MissionStatus.PREFLIGHT_FAILED):
                try:
                    self.abort_actions(status)
                except (MissionAbortError, WaitTimeoutError) as again:  # e.g. the link died while landing
                    self.out.write(f"mavlift: warning: abort incomplete: {again}\n")
        finally:
            gc.unfreeze()
            self.rt.__exit__(None, None, None)
            self.fleet.on_tick = None
            for s, h in old.items():
                signal.signal(s, h)
        if self.killed:
            status, reason = MissionStatus.KILLED, "motors killed after a second interrupt"
        self.log.flush()
        summary = self.summary(status, reason, time.monotonic() - wall0)
        if self.run_folder is not None:
            self.run_folder.write_summary(summary)
            if self.metrics is not None:  # the same file, and keys, as `mavlift simulate` writes
                self.run_folder.write_json("metrics.json", {self.cfg.mission.law: self.metrics.as_dict()})
            self.run_folder.close()
        return MissionResult(status, reason, summary, self.metrics)

    def abort_actions(self, status: MissionStatus) -> None:
        """After an abort: land on user abort and timeout, else the configured failsafe mode."""
        self.loop.begin_abort()
        p = self.procedures
        if status in (MissionStatus.ARM_REJECTED, MissionStatus.OFFBOARD_REJECTED) and not self.resume:
            problems = p.disarm_on_ground()
        elif status in _LAND_ON or self.cfg.mission.on_failsafe == "land":
            problems = p.land_all()
        else:
            problems = p.hold_all()
        for msg in problems:
            self.out.write(f"mavlift: warning: {msg}\n")

    def _flight_disturbances(self, fly_rows: np.ndarray) -> list[tuple[float, float]]:
        """The scenario's disturbance windows on the flight's time axis (t = 0 at the first ``fly`` row): the
        emulator applies them in its own time, which each vehicle's time base maps to the bridge clock."""
        v0, t0 = self.vehicles[0], self.log.t0_vehicle_s
        if t0 is None or v0.time_base_s is None:
            return []
        start = t0 + float(fly_rows[0, 0])  # bridge-clock vehicle time of the first flight row
        return [(v0.to_bridge_time(d.start_s) - start, v0.to_bridge_time(d.end_s) - start)
                for d in self.cfg.scenario.disturbances]  # fmt: skip

    def _time_origin_vehicle_s(self) -> list[float] | None:
        """Each vehicle's own time [s] at control.csv's t = 0 (summary.json's ``time_origin_vehicle_s``): what puts
        a log in vehicle or plant time (the 3-D plant's truth: PX4's clock in lockstep) on control.csv's axis."""
        t0 = self.log.t0_vehicle_s
        if t0 is None or any(v.time_base_s is None for v in self.vehicles):
            return None
        return [t0 + float(v.time_base_s or 0.0) for v in self.vehicles]

    def _truth_swing_peak(self, fly_rows: np.ndarray) -> tuple[float, float, float] | None:
        """A blind flight's swing from the 3-D plant's truth log in the run folder, over the flight's rows (plant
        time = vehicle 1's time); None without one."""
        from mavlift.viz.animdata import TRUTH_FILE, truth_swing_peak_deg
        from mavlift.viz.plotdata import read_csv

        origin = self._time_origin_vehicle_s()
        if self.run_folder is None or origin is None or not len(fly_rows):
            return None
        path = self.run_folder.path / TRUTH_FILE
        if not path.is_file():
            return None
        p = self.cfg.scenario.params
        cols, _ = read_csv(path)
        t0, t1 = origin[0] + float(fly_rows[0, 0]), origin[0] + float(fly_rows[-1, 0])
        return truth_swing_peak_deg(cols, t0, t1, (p.l1, p.l2))

    def summary(self, status: MissionStatus, reason: str, wall_s: float) -> dict[str, Any]:
        from mavlift.runlog.run import software_versions

        loop, log = self.loop, self.log
        t0 = log.t0_vehicle_s
        out: dict[str, Any] = {
            "exit_status": status.name,
            "reason": reason,
            "resumed": self.resume,
            "config": resolved_config(self.cfg),
            "software": software_versions(),
            "steps": loop.steps,
            "resent_setpoints": self.streamer.resends,
            "partial_steps": loop.partial_steps,
            "clipped_steps": log.clip_steps,
            "loop_latency_ms": loop.latency.summary_ms(),
            "rt_priority": self.rt.describe(),
            "wall_time_s": wall_s,
            "failsafe_at_s": None if self.failsafe_at is None or t0 is None else self.failsafe_at - t0,
            "links": {v.name: vars(v.link.stats) | {"foreign": v.foreign, "rejected": v.cache.rejected}
                      for v in self.vehicles},
        }  # fmt: skip
        arr = log.phase_rows(Phase.FLY)
        m = None
        if len(arr):
            m = mission_metrics(arr, self.cfg.scenario, self.cfg.mission, status.name, self._flight_disturbances(arr))
        if m is not None and self.cfg.mission.swing == "disabled":
            m = blind_swing(m, self._truth_swing_peak(arr))  # the angles logged are th = 0, not a measurement
        origin = self._time_origin_vehicle_s()
        out["time_origin_vehicle_s"] = origin
        self.metrics = m
        out["metrics"] = None if m is None else m.as_dict()
        out["final_error_m"] = None if m is None else list(m.final_error_m)
        out["peak_theta_deg"] = None if m is None or m.peak_theta_deg is None else list(m.peak_theta_deg)
        if m is not None and m.peak_theta_deg is None:  # a blind flight: why, and the truth where there is one
            out["peak_theta_deg_not_available"] = m.not_available["peak_theta_deg"]
            out["truth_peak_theta_deg"] = None if m.truth_peak_theta_deg is None else list(m.truth_peak_theta_deg)
        out["phases"] = self._phase_records(t0)
        out["swing_source"] = loop.swing_source  # "observer" after the sensor's fallback (docs/observer.md)
        out["observer"] = loop.observer.summary() if loop.observer is not None else None
        return out

    def _phase_records(self, t0: float | None) -> dict[str, Any]:
        """The tension-up's and the set-down's records, times on control.csv's axis (None: not configured)."""
        out: dict[str, Any] = {}
        for name, ctrl, on in (("tension_up", self.loop.tension, self.cfg.mission.tension_up),
                               ("set_down", self.loop.set_down, self.cfg.mission.set_down)):  # fmt: skip
            if not on:
                out[name] = None
                continue
            rec = {"outcome": "not run"} if ctrl is None else ctrl.record.as_dict()
            for k in ("t_start_s", "t_load_s", "t_end_s"):
                if rec.get(k) is not None and t0 is not None:
                    rec[k] = rec[k] - t0
            out[name] = rec
        return out
