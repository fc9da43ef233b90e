"""The mission runner: connect -> preflight -> stream -> arm -> OFFBOARD -> fly the law -> settle -> land.

Safety rules every path keeps:

* OFFBOARD is only entered with a setpoint stream already live for ``stream_before_offboard_s`` (> 1 s), and
  the stream is only stopped after each vehicle has left OFFBOARD (a failsafe or landing mode acknowledged):
  no path leaves a vehicle armed in OFFBOARD without setpoints. A vehicle that cannot be reached is left to
  its own offboard-loss failsafe (PX4's COM_OF_LOSS_T), which is what it is for.
* Stale telemetry (``stale_s`` in vehicle time, or ``link_timeout_wall_s`` of silence), a lost swing
  sensor, swing beyond ``swing_limit_deg`` or leaving the geofence: both vehicles to Hold (or Land), and the
  run ends with the named reason.
* Ctrl-C / SIGTERM: the law stops, both vehicles land, the runner waits for touchdown (bounded) and exits.
  A second Ctrl-C kills (forced disarm) after a warning.
* Armed vehicles are flown only on request (``resume``, after a crashed bridge): then both must be armed,
  arming is skipped, and each is first switched to Hold so that a pending offboard-loss failsafe cannot
  snap back to OFFBOARD on the first setpoint, before the stream has run its > 1 s.
"""

from __future__ import annotations

import collections
import dataclasses
import enum
import gc
import math
import signal
import sys
import time
from dataclasses import dataclass, field
from functools import partial
from types import FrameType
from typing import Any, TextIO

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from mavlift import px4
from mavlift.control.kernels import law_kernel_rows
from mavlift.control.laws import TERM_NAMES, Law, term_gains
from mavlift.errors import MavliftError
from mavlift.frames import PlaneMapping
from mavlift.model.dynamics import storage_function
from mavlift.offboard.fleet import CommandError, Fleet, WaitTimeoutError
from mavlift.offboard.latency import LatencyHistogram
from mavlift.offboard.settings import MissionConfig
from mavlift.offboard.step import (
    N_SNAPSHOT,
    OUT,
    ZERO_SWING,
    LateralHold,
    StepOutput,
    StepPlan,
    SwingSnapshot,
    output_from_vector,
    plan_step,
    run_step,
    snapshot_vector,
    step_vector,
)
from mavlift.offboard.vehicle import Vehicle
from mavlift.runlog.run import RunFolder
from mavlift.sim.metrics import Metrics, compute_metrics
from mavlift.sim.result import CSV_COLUMNS


class MissionStatus(enum.Enum):
    """Why a flown mission ended."""

    COMPLETE = "complete"
    TIMEOUT = "timeout"
    LINK_LOST = "link lost"
    SWING_LOST = "swing sensor lost"
    SWING_LIMIT = "swing limit"
    GEOFENCE = "geofence"
    SATURATED = "thrust or tilt saturated"
    OFFBOARD_REJECTED = "offboard rejected"
    OFFBOARD_LOST = "a vehicle left offboard"
    ARM_REJECTED = "arm rejected"
    PREFLIGHT_FAILED = "preflight failed"
    CONNECT_FAILED = "connect failed"
    USER_ABORT = "user abort"
    KILLED = "killed"
    DRY_RUN = "dry run"

    @property
    def exit_code(self) -> int:
        """0 success, 2 bad input (nothing was armed), 1 failed safely."""
        if self in (MissionStatus.COMPLETE, MissionStatus.DRY_RUN):
            return 0
        if self in (MissionStatus.CONNECT_FAILED, MissionStatus.PREFLIGHT_FAILED):
            return 2
        return 1


class MissionAbortError(MavliftError):
    def __init__(self, status: MissionStatus, reason: str) -> None:
        super().__init__(f"{status.name}: {reason}")
        self.status = status
        self.reason = reason


#: Streams of PX4's onboard (API) link the bridge never reads; ``mission.quiet_streams`` turns them off on
#: that link (SET_MESSAGE_INTERVAL -1), which spares the link and both ends' CPU. The GCS link keeps them.
UNUSED_STREAMS: tuple[int, ...] = tuple(
    getattr(mavlink2, f"MAVLINK_MSG_ID_{n}")
    for n in ("ATTITUDE", "HIGHRES_IMU", "GLOBAL_POSITION_INT", "ODOMETRY", "ATTITUDE_TARGET",
              "POSITION_TARGET_LOCAL_NED", "VFR_HUD", "ALTITUDE", "GPS_RAW_INT", "TIMESYNC")
)  # fmt: skip

#: Extra columns of control.csv after the simulator's (``CSV_COLUMNS``).
EXTRA_COLUMNS: tuple[str, ...] = (
    "y1d", "z1d", "y2d", "z2d", "thrust_norm1", "thrust_norm2",
    "q1_w", "q1_x", "q1_y", "q1_z", "q2_w", "q2_x", "q2_y", "q2_z",
    "lateral1", "lateral2", "age1_s", "age2_s", "swing_age_s",
    # The law's terms (control.laws.law_terms), u_t = sum of them: position, velocity, swing, coordination.
    *(f"u{i}_{term}" for term in TERM_NAMES for i in range(1, 5)),
    "phase",
)  # fmt: skip


@dataclass
class MissionResult:
    status: MissionStatus
    reason: str
    summary: dict[str, Any] = field(default_factory=dict)
    metrics: Metrics | None = None


class Mission:
    """One run of ``cfg`` on ``fleet`` (vehicle 0 = the paper's UAV 1); logs into ``run`` if given."""

    def __init__(self, cfg: MissionConfig, fleet: Fleet, run: RunFolder | None, *, out: TextIO = sys.stderr,
                 dry_run: bool = False, resume: bool = False, status_period_s: float = 1.0) -> None:  # fmt: skip
        self.cfg = cfg
        self.resume = resume
        self.fleet = fleet
        fleet.busy_poll_s = cfg.mission.busy_poll_us * 1e-6
        self.run_folder = run
        self.out = out
        self.dry_run = dry_run
        self.status_period_s = status_period_s
        self.law: Law = cfg.scenario.law(cfg.mission.law)
        m = cfg.mission
        self.lateral_hold = LateralHold(m.lateral_kp_1_s2, m.lateral_kd_1_s, math.radians(m.lateral_tilt_max_deg))
        self.mappings = (cfg.vehicles[0].mapping, cfg.vehicles[1].mapping)  # also packs the step (setter)
        # Built once (the gains are frozen) rather than at every logged step: the energy law's position gains
        # as storage_function wants them, and each law term's masked gains for the law's kernel.
        self._k_p = np.array(cfg.scenario.gains.energy.k_p)
        self._term_gains = np.array(list(term_gains(self.law).values()))
        self._target_q = cfg.scenario.target_state()
        self._target_list: list[float] = self._target_q.tolist()
        # Rows not yet written (simulator columns, extra control.csv columns), and how many make a batch.
        self._pending_rows: list[tuple[float, list[float], tuple[float, float, float] | None, str]] = []
        self._log_batch = max(1, round(0.1 * cfg.mission.rate_hz))
        # Load (or, after an install or an edit, compile) the step's kernels now: a first call in flight
        # would stall the setpoint stream for up to seconds.
        run_step(self._plan, np.zeros(N_SNAPSHOT))
        n_terms = 4 * len(self._term_gains)
        law_kernel_rows(self._plan.law_id, self._term_gains, np.zeros((1, 14)), self._target_q, np.empty((1, n_terms)))
        self.phase = "connect"
        self._preflight_done = False
        self._last_lp_t: list[float | None] = [None, None]
        self._last_safety = -math.inf  # bridge clock of the last safety check
        self._partial_since: float | None = None  # when one vehicle's new position began waiting for the other's
        # The last step's kernel output vector (OUT layout) as a list: the loop reads it, and builds the
        # StepOutput dataclasses only when something asks (``_last_step``).
        self._last_vec: list[float] | None = None
        self._last_out: StepOutput | None = None
        self._last_send = -math.inf
        self._streaming = False
        self._settled_since: float | None = None
        self._t0_vehicle: float | None = None
        self._offboard_t: float | None = None
        self._corridor: tuple[tuple[tuple[float, float], tuple[float, float]], ...] | None = None
        # Clip flags of the last saturation_window_s of flight steps, and how many of them are set.
        self._clips: collections.deque[bool] = collections.deque(
            maxlen=max(1, round(cfg.mission.saturation_window_s * cfg.mission.rate_hz)))  # fmt: skip
        self._n_clipped = 0
        self._interrupts = 0
        self._next_status = 0.0
        self.rows: list[list[float]] = []  # only without a run folder (which keeps them in control.csv)
        self.row_phase: list[str] = []
        self._last_V: float | None = None
        self.steps = 0
        self.resends = 0
        self.partial_steps = 0  # steps on one vehicle's new position, the other's having not come in time
        self.clip_steps = 0
        self.min_margin = [math.inf, math.inf]
        self.failsafe_at: float | None = None
        self.metrics: Metrics | None = None
        self.killed = False
        self.latency = LatencyHistogram()  # constant memory: a long hold must not grow the bridge

    @property
    def _last_step(self) -> StepOutput | None:
        """The last control step as ``StepOutput`` (built on first use after each step)."""
        if self._last_vec is None:
            return None
        if self._last_out is None:
            self._last_out = output_from_vector(np.array(self._last_vec))
        return self._last_out

    @property
    def vehicles(self) -> list[Vehicle]:
        return self.fleet.vehicles

    @property
    def mappings(self) -> tuple[PlaneMapping, PlaneMapping]:
        return self._mappings

    @mappings.setter
    def mappings(self, maps: tuple[PlaneMapping, PlaneMapping]) -> None:
        """Each vehicle's plane mapping; the step's packed inputs are rebuilt with it (origins from home)."""
        self._mappings = maps
        s = self.cfg.scenario
        self._plan: StepPlan = plan_step(
            maps, self.law, s.target, s.controller_params, s.limits,
            (self.cfg.vehicles[0].thrust_map, self.cfg.vehicles[1].thrust_map), self.lateral_hold,
        )  # fmt: skip

    # --- time and state ----------------------------------------------------------------------------------

    def vehicle_now(self) -> float:
        """The newest vehicle time of any vehicle, on the bridge clock's base (telemetry of one vehicle can
        freeze while the other's goes on, so staleness is judged against the freshest)."""
        ts = [v.to_bridge_time(v.cache.vehicle_time_s) for v in self.vehicles if v.cache.vehicle_time_s is not None]
        return max(ts) if ts else self.fleet.clock.now()

    def ages(self) -> tuple[float, float, float]:
        """Age [s] of each vehicle's position and of the swing estimate, in vehicle time."""
        now = self.vehicle_now()
        out = []
        for v in self.vehicles:
            lp = v.cache.local_position
            out.append(math.inf if lp is None or lp.vehicle_s is None else now - v.to_bridge_time(lp.vehicle_s))
        sw = self._swing_entry()
        if sw is None:
            swing_age = math.inf
        else:
            v, entry = sw
            swing_age = now - v.to_bridge_time(entry.vehicle_s) if entry.vehicle_s is not None else (
                self.fleet.clock.now() - entry.rx_s)  # fmt: skip
        return out[0], out[1], swing_age

    def _swing_entry(self) -> Any:
        best = None
        for v in self.vehicles:
            e = v.cache.swing
            if e is not None and (best is None or e.rx_s > best[1].rx_s):
                best = (v, e)
        return best

    def _swing(self) -> SwingSnapshot:
        if self.cfg.mission.swing == "disabled":
            return ZERO_SWING
        sw = self._swing_entry()
        if sw is None:
            raise MissionAbortError(MissionStatus.SWING_LOST, "no swing estimate received")
        est = sw[1].value
        return SwingSnapshot(est.theta, est.theta_dot)

    def _snapshot_vector(self) -> np.ndarray | None:
        """Both positions and the swing estimate as the step kernel reads them (None: no position yet)."""
        if not self._preflight_done:
            # No control step before preflight has checked the vehicles and their swing sensor: positions
            # can arrive before the first swing estimate, and a step then would abort a run not yet begun.
            return None
        a, b = (v.cache.local_position for v in self.vehicles)
        if a is None or b is None:
            return None
        sw = self._swing()
        pa, pb = a.value.ned, b.value.ned
        return snapshot_vector(pa[:3], pa[3:], pb[:3], pb[3:], sw.theta, sw.theta_dot)

    # --- safety ----------------------------------------------------------------------------------------------

    def check_safety(self) -> tuple[float, float, float]:
        """Raise MissionAbortError on stale data, a lost or excessive swing, or a geofence breach; returns
        ``ages()`` as it judged them."""
        m = self.cfg.mission
        wall = self.fleet.clock.now()
        a1, a2, a_sw = ages = self.ages()
        if max(a1, a2, a_sw) > m.stale_s:
            # Links are read one after the other, and a bridge descheduled between two reads sees only the later
            # link's newer data: against a free-running sped-up emulator (lockstep outside OFFBOARD, 4x) 75 ms
            # of wall time is 0.3 s of vehicle time. So a stale verdict is confirmed on links read just now.
            self.fleet.pump()
            a1, a2, a_sw = ages = self.ages()
        for v, age in zip(self.vehicles, (a1, a2), strict=True):
            lp = v.cache.local_position
            silent = wall - (lp.rx_s if lp is not None else -math.inf)
            if age > m.stale_s or silent > m.link_timeout_wall_s:
                why = f"{age:.2f} s old in vehicle time" if age > m.stale_s else f"silent for {silent:.1f} s"
                raise MissionAbortError(MissionStatus.LINK_LOST, f"{v.name}: position telemetry {why}")
        if m.swing == "required":
            if a_sw > m.stale_s:
                raise MissionAbortError(MissionStatus.SWING_LOST, f"swing estimate {a_sw:.2f} s old")
            th = [abs(math.degrees(a)) for a in self._swing().theta]
            if max(th) > m.swing_limit_deg:
                shown = ", ".join(f"{a:.1f}" for a in th)
                why = f"swing ({shown}) deg beyond {m.swing_limit_deg:g} deg"
                raise MissionAbortError(MissionStatus.SWING_LIMIT, why)
        if self._last_vec is not None:
            q = self._last_vec  # x = [y1, z1, y2, z2, ...] leads the output vector (OUT.X = 0)
            (ylo, yhi), (zlo, zhi) = m.geofence_y_m, m.geofence_z_m
            for i in (0, 1):
                y, z = q[2 * i], q[2 * i + 1]
                if not (ylo <= y <= yhi and zlo <= z <= zhi):
                    raise MissionAbortError(MissionStatus.GEOFENCE, f"UAV {i + 1} at ({y:.2f}, {z:.2f}) left the fence")
                if self._corridor is not None:
                    (cylo, cyhi), (czlo, czhi) = self._corridor[i]
                    out = max(cylo - y, y - cyhi, czlo - z, z - czhi)
                    if out > m.corridor_m:
                        why = (f"UAV {i + 1} at ({y:.2f}, {z:.2f}) is {out:.1f} m outside the box from its start "
                               f"to its target (corridor_m = {m.corridor_m:g})")  # fmt: skip
                        raise MissionAbortError(MissionStatus.GEOFENCE, why)
        return ages

    # --- the loop ------------------------------------------------------------------------------------------

    def tick(self) -> None:
        """Called between pumps: interrupts, safety, and a control step on every new pair of positions."""
        if self._interrupts:
            raise MissionAbortError(MissionStatus.USER_ABORT, "interrupted (Ctrl-C / SIGTERM)")
        lp = [v.cache.local_position for v in self.vehicles]
        new = [
            e is not None and e.vehicle_s is not None and (last is None or e.vehicle_s > last)
            for e, last in zip(lp, self._last_lp_t, strict=True)
        ]
        now = self.fleet.clock.now()
        fresh = all(new)
        if any(new) and not fresh and all(e is not None and e.vehicle_s is not None for e in lp):
            # One vehicle's new position without the other's: normally the other's is a moment behind, but on
            # a lossy link it may never come, and a lockstep emulator would wait for an answer that never
            # comes. After two loop periods step on what there is (the other's newest position).
            if self._partial_since is None:
                self._partial_since = now
            fresh = now - self._partial_since > 2.0 / self.cfg.mission.rate_hz
            self.partial_steps += fresh
        ages = None
        # Safety before every step, and at least every 2 ms of wall time between steps (a pass that only took
        # in the first vehicle's position need not judge the same data again).
        if self.phase in ("stream", "fly") and (fresh or now - self._last_safety >= 0.002):
            ages = self.check_safety()
            self._last_safety = now
        if self.phase == "fly" and (gone := self._not_flying()):
            # The autopilot left OFFBOARD or disarmed on its own (its failsafe, an operator, a kill).
            raise MissionAbortError(MissionStatus.OFFBOARD_LOST, "; ".join(gone))
        if fresh:
            self._partial_since = None
            self._last_lp_t = [e.vehicle_s for e in lp]  # type: ignore[union-attr]
            t_rx = max(e.rx_s for e in lp)  # type: ignore[union-attr]
            self.step(ages)
            if self._streaming:
                # Telemetry taken off the socket -> both setpoints sent (logging comes after the send).
                self.latency.add(self._last_send - t_rx)
        elif (self._streaming and self._last_vec is not None and self._partial_since is None
              and now - self._last_send > 2.0 / self.cfg.mission.rate_hz):  # fmt: skip
            # No new telemetry this period: repeat the last setpoint so the OFFBOARD stream stays alive
            # through a short gap; the staleness check decides when a gap is too long. Not while one vehicle's
            # new position waits for the other's: the partial step comes within two periods with new data,
            # and a repeat first (stamped with that new position's time) would answer its lockstep gate with
            # the old setpoint.
            self.send(self._last_vec)
            self.resends += 1
        if now >= self._next_status:
            self.print_status()
            self._next_status = now + self.status_period_s

    def step(self, ages: tuple[float, float, float] | None = None) -> None:
        """One control step on the newest snapshot: compute, send (while streaming), log, check settling.
        ``ages``: the data ages the safety check just judged (computed here if not given)."""
        snap = self._snapshot_vector()
        if snap is None:
            return
        out = step_vector(self._plan, snap).tolist()
        if not math.isfinite(sum(out[OUT.X : OUT.X + 14])):  # sum, not fsum: fsum raises on overflow
            output_from_vector(np.array(out))  # raises ValueError naming the non-finite state
        self._last_vec = out
        self._last_out = None
        self.steps += 1
        if self._streaming:
            self.send(out)
        self.log(out, ages)
        if self.phase == "fly":
            self.check_saturation(out)
            self.check_settled(out)

    def check_saturation(self, out: list[float]) -> None:
        """SATURATED when Remark 1's limits clipped thrust or tilt in more than ``saturation_share`` of the
        last ``saturation_window_s`` of flight. The paper's runs never clip; a law that is unstable (the
        improved law on a slow link: its coordination term chatters the thrust between its limits,
        docs/results/faults.md) clips almost every step, and is stopped here before it climbs away."""
        clipped = out[OUT.FLAGS] != 0.0  # thrust or tilt clipped on either vehicle
        q = self._clips
        if len(q) == q.maxlen:
            self._n_clipped -= q[0]
        q.append(clipped)
        self._n_clipped += clipped
        m = self.cfg.mission
        if len(q) == q.maxlen and self._n_clipped > m.saturation_share * len(q):
            why = (f"thrust or tilt clipped in {100 * self._n_clipped / len(q):.0f} % of the last "
                   f"{m.saturation_window_s:g} s: the law is not in control (on a slow link the improved "
                   "law's coordination term is unstable; law = 'energy-basic' tolerates it)")  # fmt: skip
            raise MissionAbortError(MissionStatus.SATURATED, why)

    def send(self, out: list[float]) -> None:
        """Both setpoints, stamped with the newest vehicle timestamp seen (time_boot_ms).

        The stamp is the vehicles' own time (docs/emulator.md, lockstep), not the bridge-clock vehicle_now(),
        which is monotonic time and leaves uint32 ms after 49.7 days of host uptime; round(), not int():
        ms / 1e3 * 1e3 can land just below the integer. A repeat (a gap in telemetry, or the stream kept
        alive while aborting) carries the newest stamp too: it is the bridge's answer to everything it has
        seen, "keep this setpoint". With the stamp of its first sending, a lockstep emulator waited for an
        answer that never came, and held the ACKs of the abort's mode commands with it."""
        tb = round(max(v.cache.vehicle_time_s or 0.0 for v in self.vehicles) * 1e3)
        v1, v2 = self.vehicles
        v1.send_attitude_target(out[OUT.Q1 : OUT.Q1 + 4], out[OUT.THR], tb)
        v2.send_attitude_target(out[OUT.Q2 : OUT.Q2 + 4], out[OUT.THR + 1], tb)
        self._last_send = self.fleet.clock.now()

    def log(self, out: list[float], ages: tuple[float, float, float] | None = None) -> None:
        """Queue one control.csv row (or, without a run folder, one row of ``self.rows``): the step's output
        vector, its time and data ages. ``flush_log`` turns a batch of them into rows, with V (eq. (10)) and
        the law's terms computed for the whole batch at once; a batch goes out every 0.1 s of flight and at
        every status line."""
        t = self.vehicle_now()
        if self._t0_vehicle is None:
            self._t0_vehicle = t
        if self.run_folder is not None and ages is None:
            ages = self.ages()
        self._pending_rows.append((t - self._t0_vehicle, out, ages, self.phase))
        if len(self._pending_rows) >= self._log_batch:
            self.flush_log()

    def flush_log(self) -> None:
        """Turn the pending steps into rows (V and the law terms vectorised over the batch) and hand them to
        control.csv in one write."""
        pend = self._pending_rows
        if not pend:
            return
        block = np.array([o for _, o, _, _ in pend])
        # Contiguous, as the kernel was loaded for in __init__: a strided slice is another numba signature,
        # compiled at its first use (a 0.45 s stall of the setpoint stream after every install or edit).
        x = np.ascontiguousarray(block[:, OUT.X : OUT.X + 14])
        q, q_dot = x[:, :7], x[:, 7:]
        V = np.atleast_1d(storage_function(q, q_dot, q[:, :4] - self._target_q, self._k_p, self.cfg.scenario.params))
        self._last_V = float(V[-1])
        flags = block[:, OUT.FLAGS]
        self.clip_steps += int(np.count_nonzero(flags))
        a1, a2 = block[:, OUT.TA + 5].min(), block[:, OUT.TA + 6].min()  # Remark 1's margins
        self.min_margin = [min(self.min_margin[0], float(a1)), min(self.min_margin[1], float(a2))]
        # The simulator's columns: t, x, u_t, then Remark 1 (f1, f2, phi1, phi2, flags, a1, a2) as the output
        # vector lays them out after x and u_t, and V.
        t = np.array([r[0] for r in pend])
        sim = np.column_stack((t, block[:, : OUT.TA + 7], V))
        if self.run_folder is None:  # with a run folder the history stays on disk (control.csv), not in memory
            self.rows.extend(sim.tolist())
            self.row_phase.extend(r[3] for r in pend)
        else:
            terms = np.empty((len(pend), 4 * len(self._term_gains)))
            law_kernel_rows(self._plan.law_id, self._term_gains, x, self._target_q, terms)
            extra = np.column_stack((
                np.broadcast_to(self._target_q, (len(pend), 4)), block[:, OUT.THR : OUT.THR + 2],
                block[:, OUT.Q1 : OUT.Q1 + 4], block[:, OUT.Q2 : OUT.Q2 + 4], block[:, OUT.LAT : OUT.LAT + 2],
                np.array([r[2] for r in pend]), terms,
            ))  # fmt: skip
            rows = np.hstack((sim, extra)).tolist()
            for row, r in zip(rows, pend, strict=True):
                row.append(r[3])
            self.run_folder.write_rows(rows)
        pend.clear()

    def check_settled(self, out: list[float]) -> None:
        m = self.cfg.mission
        q, tgt = out, self._target_list  # x leads the output vector (OUT.X = 0)
        err = max(abs(q[0] - tgt[0]), abs(q[1] - tgt[1]), abs(q[2] - tgt[2]), abs(q[3] - tgt[3]))
        t = self.vehicle_now()
        if err < m.settle_band_m:
            if self._settled_since is None:
                self._settled_since = t
        else:
            self._settled_since = None
        if self._offboard_t is not None and t - self._offboard_t > m.timeout_s:
            raise MissionAbortError(MissionStatus.TIMEOUT, f"not settled within {m.timeout_s:g} s")

    @property
    def settled(self) -> bool:
        since = self._settled_since
        if since is None:
            return False
        now = self.vehicle_now()
        if now - since < self.cfg.mission.settle_hold_s:
            return False
        if self._offboard_t is None or now - self._offboard_t < self.cfg.mission.hold_s:
            return False
        # A scenario with scheduled disturbances (the emulator applies them in its own time, which its
        # timestamps carry) is only done once the last one is over and the payload has settled again.
        vt = self.vehicles[0].cache.vehicle_time_s
        last = max((d.end_s for d in self.cfg.scenario.disturbances), default=-math.inf)
        return vt is not None and vt > last and since > self.vehicles[0].to_bridge_time(last)

    def print_status(self) -> None:
        if self._last_step is None and self.phase == "connect":
            return
        parts = [f"[{self.phase:>7}]"]
        tgt = self.cfg.scenario.target_state()
        for i, v in enumerate(self.vehicles):
            hb = v.cache.heartbeat
            mode = hb.value.mode_label if hb else "?"
            armed = "ARMED" if hb and hb.value.armed else "disarmed"
            err = ""
            if self._last_step is not None:
                q = self._last_step.state.q
                err = f" e={math.hypot(q[2 * i] - tgt[2 * i], q[2 * i + 1] - tgt[2 * i + 1]):.3f}m"
            parts.append(f"UAV{i + 1} {mode} {armed}{err}")
        if self._last_step is not None:
            th = np.degrees(self._last_step.state.theta)
            parts.append(f"th=({th[0]:+.1f},{th[1]:+.1f},{th[2]:+.1f})deg")
            self.flush_log()
            if self._last_V is not None:
                parts.append(f"V={self._last_V:.2f}")
        self.out.write(" | ".join(parts) + "\n")
        self.out.flush()

    # --- phases --------------------------------------------------------------------------------------------

    def connect(self) -> None:
        self.phase = "connect"
        m = self.cfg.mission
        for v in self.vehicles:

            def seen(v: Vehicle = v) -> bool:
                return v.cache.heartbeat is not None

            try:
                self.fleet.wait_until(seen, m.connect_timeout_s, v.name)
            except WaitTimeoutError:
                raise MissionAbortError(
                    MissionStatus.CONNECT_FAILED, f"{v.name}: no HEARTBEAT within {m.connect_timeout_s:g} s"
                ) from None
        self.check_armed_state()

    def check_armed_state(self) -> None:
        """Armed vehicles only with ``resume``, and then both. Checked before the bridge sends a vehicle anything
        (no stream-rate request either), so a refused run has changed nothing."""
        armed = [v.cache.heartbeat is not None and v.cache.heartbeat.value.armed for v in self.vehicles]
        if not self.resume and any(armed):
            names = ", ".join(v.name for v, a in zip(self.vehicles, armed, strict=True) if a)
            why = f"{names}: already armed (land it first: mavlift land; or take it over in the air: --resume)"
            raise MissionAbortError(MissionStatus.PREFLIGHT_FAILED, why)
        if self.resume and not all(armed):
            names = ", ".join(v.name for v, a in zip(self.vehicles, armed, strict=True) if not a)
            why = f"--resume: {names}: not armed, nothing to resume (run without --resume)"
            raise MissionAbortError(MissionStatus.PREFLIGHT_FAILED, why)

    def preflight(self) -> None:
        self.phase = "preflight"
        m = self.cfg.mission
        problems = []
        for v in self.vehicles:
            hb = v.cache.heartbeat
            assert hb is not None
            if hb.value.autopilot != mavlink2.MAV_AUTOPILOT_PX4:
                problems.append(f"{v.name}: autopilot {hb.value.autopilot} is not PX4")
        if problems:
            raise MissionAbortError(MissionStatus.PREFLIGHT_FAILED, "; ".join(problems))
        # Position at the loop rate: the loop steps on every new pair of positions. Confirmed, with retries:
        # a request lost on a lossy link left that vehicle at PX4's default rate (30 Hz), below what the law
        # needs, and the loop stepping on the other's positions alone.
        try:
            self.fleet.command_all(self.vehicles, px4.Cmd.SET_MESSAGE_INTERVAL,
                                   (mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 1e6 / m.rate_hz),
                                   label=f"LOCAL_POSITION_NED at {m.rate_hz:g} Hz")  # fmt: skip
        except CommandError as exc:
            raise MissionAbortError(MissionStatus.PREFLIGHT_FAILED, str(exc)) from None
        if m.quiet_streams:  # best effort: a stream left on costs CPU, not control
            for v in self.vehicles:
                for msg_id in UNUSED_STREAMS:
                    v.send_command(px4.Cmd.SET_MESSAGE_INTERVAL, (msg_id, -1.0))
        try:
            self.fleet.wait_until(lambda: all(v.cache.local_position is not None for v in self.vehicles), 3.0,
                                  "local position")  # fmt: skip
        except WaitTimeoutError:
            missing = [v.name for v in self.vehicles if v.cache.local_position is None]
            raise MissionAbortError(MissionStatus.PREFLIGHT_FAILED, f"no LOCAL_POSITION_NED from {missing}") from None
        for v in self.vehicles:  # one moment for both: see Vehicle.sync_time_base
            v.sync_time_base()
        if any(v.origin_from_home for v in self.cfg.vehicles):
            self.resolve_origins()
        if m.swing == "required":
            try:
                self.fleet.wait_until(lambda: self._swing_entry() is not None, 3.0, "swing estimate")
            except WaitTimeoutError:
                raise MissionAbortError(MissionStatus.PREFLIGHT_FAILED,
                                        "no swing estimate (DEBUG_FLOAT_ARRAY 'SWING'); "
                                        "set mission.swing = 'disabled' to fly without one") from None  # fmt: skip
        self._preflight_done = True

    def resolve_origins(self) -> None:
        """Place each ``origin = "home"`` vehicle's local NED origin in the paper's plane from the vehicles'
        GPS_GLOBAL_ORIGIN: its offset from vehicle 1's origin (PX4's map projection, ``px4.global_to_ned``),
        taken along the plane's axes, added to vehicle 1's configured origin."""
        try:
            self.fleet.wait_until(lambda: all(v.cache.global_origin is not None for v in self.vehicles), 3.0,
                                  "GPS_GLOBAL_ORIGIN")  # fmt: skip
        except WaitTimeoutError:
            missing = [v.name for v in self.vehicles if v.cache.global_origin is None]
            why = f"origin = 'home' needs GPS_GLOBAL_ORIGIN; none from {missing}"
            raise MissionAbortError(MissionStatus.PREFLIGHT_FAILED, why) from None
        ref = self.vehicles[0].cache.global_origin
        assert ref is not None
        lat0, lon0, alt0 = ref.value
        anchor = self.mappings[0]
        out = list(self.mappings)
        for i, (v, link) in enumerate(zip(self.vehicles, self.cfg.vehicles, strict=True)):
            if not link.origin_from_home:
                continue
            go = v.cache.global_origin
            assert go is not None
            n, e = px4.global_to_ned(go.value[0], go.value[1], lat0, lon0)
            d_ned = np.array([n, e, -(go.value[2] - alt0)])
            dy = float(d_ned @ anchor.y_unit_ned)
            out[i] = dataclasses.replace(link.mapping, origin_y_m=anchor.origin_y_m + dy,
                                         origin_z_m=anchor.origin_z_m - float(d_ned[2]))  # fmt: skip
            self.out.write(f"mavlift: {v.name}: origin from its home: paper ({out[i].origin_y_m:.3f}, "
                           f"{out[i].origin_z_m:.3f}) m\n")  # fmt: skip
        self.mappings = (out[0], out[1])

    def arm_and_offboard(self) -> None:
        """Stream first, then arm both and switch both to OFFBOARD at once.

        PX4 wants the stream live before OFFBOARD (px4-facts §2.1); arming last keeps the time a vehicle sits
        armed on the ground short (PX4 disarms an armed vehicle that does not take off: COM_DISARM_PRFLT).
        The stream is timed in vehicle time, so a sped-up emulator does not stretch it.
        """
        m = self.cfg.mission
        if self.resume:
            self.take_over_in_hold()
        self.phase = "stream"
        self._streaming = True
        t_stream = self.vehicle_now()
        self.fleet.wait_until(lambda: self.vehicle_now() - t_stream >= m.stream_before_offboard_s,
                              10 * m.stream_before_offboard_s + 5.0, "setpoint stream")  # fmt: skip
        if not self.resume:  # resumed vehicles are armed (check_armed_state)
            try:
                self.fleet.command_all(self.vehicles, px4.Cmd.COMPONENT_ARM_DISARM, (1.0,), label="arm", done=_shows)
            except CommandError as exc:
                raise MissionAbortError(MissionStatus.ARM_REJECTED, str(exc)) from None
        off = px4.Px4Mode.OFFBOARD
        try:
            self.fleet.command_all(self.vehicles, px4.Cmd.DO_SET_MODE,
                                   (px4.MODE_FLAG_CUSTOM_MODE_ENABLED, off.main, off.sub), label="set mode OFFBOARD",
                                   done=lambda v: _shows(v, off))  # fmt: skip
        except CommandError as exc:
            raise MissionAbortError(MissionStatus.OFFBOARD_REJECTED, str(exc)) from None
        # An ACK is not the state: believe the HEARTBEATs (PX4 sends one right after a mode change).
        try:
            self.fleet.wait_until(lambda: not self._not_flying(), 2.0, "both vehicles armed in OFFBOARD")
        except WaitTimeoutError:
            raise MissionAbortError(MissionStatus.OFFBOARD_REJECTED, "; ".join(self._not_flying())) from None
        self.phase = "fly"
        self._offboard_t = self.vehicle_now()
        self._corridor = self._flight_box()

    def _flight_box(self) -> tuple[tuple[tuple[float, float], tuple[float, float]], ...] | None:
        """Per UAV, the (y, z) ranges spanned by where it is now and its target, for ``corridor_m``."""
        if self._last_step is None:
            return None
        q, tgt = self._last_step.state.q, self._target_q
        return tuple(
            ((min(q[2 * i], tgt[2 * i]), max(q[2 * i], tgt[2 * i])),
             (min(q[2 * i + 1], tgt[2 * i + 1]), max(q[2 * i + 1], tgt[2 * i + 1])))
            for i in (0, 1)
        )  # fmt: skip

    def take_over_in_hold(self) -> None:
        """Resume: put each vehicle in Hold first. A user mode change ends a pending offboard-loss failsafe
        (PX4 failsafe.cpp: the user takes over); left pending, the first setpoint would clear it and fly
        OFFBOARD at once, without the > 1 s stream PX4 asks for. Hold also stops a landing in progress."""
        self.phase = "takeover"
        hold = px4.Px4Mode.AUTO_LOITER
        for v in self.vehicles:
            try:
                self.fleet.command(v, px4.Cmd.DO_SET_MODE, (px4.MODE_FLAG_CUSTOM_MODE_ENABLED, hold.main, hold.sub),
                                   label="set mode Hold")  # fmt: skip
            except CommandError as exc:
                raise MissionAbortError(MissionStatus.OFFBOARD_REJECTED, f"--resume: {exc}") from None

    def _not_flying(self) -> list[str]:
        """Vehicles whose latest HEARTBEAT is not 'armed in OFFBOARD', with what it says instead."""
        out = []
        for v in self.vehicles:
            hb = v.cache.heartbeat
            if hb is None or not hb.value.armed or hb.value.mode is not px4.Px4Mode.OFFBOARD:
                state = (
                    "no heartbeat"
                    if hb is None
                    else f"{hb.value.mode_label}, {'armed' if hb.value.armed else 'disarmed'}"
                )
                out.append(f"{v.name} is {state}")
        return out

    def fly(self) -> None:
        self.fleet.wait_until(lambda: self.settled, self.cfg.mission.timeout_s * 10 + 60, "settling")

    def land_all(self, *, timeout_s: float | None = None) -> list[str]:
        """NAV_LAND to every reachable vehicle (leaving OFFBOARD), then wait for touchdown and disarm."""
        self.phase = "land"  # first: leaving OFFBOARD is now intended, not a fault for tick() to catch
        problems = self._leave_offboard(px4.Px4Mode.AUTO_LAND)
        limit = self.cfg.mission.land_timeout_s if timeout_s is None else timeout_s

        def down() -> bool:
            if self._interrupts >= 2:
                return True
            return all(v.cache.heartbeat is not None and not v.cache.heartbeat.value.armed for v in self.vehicles
                       if v.name not in problems)  # fmt: skip

        try:
            self.fleet.wait_until(down, limit, "landing")
        except WaitTimeoutError:
            problems.append(f"not landed and disarmed within {limit:g} s")
        if self._interrupts >= 2:
            self.kill_all()
        return problems

    def _leave_offboard(self, mode: px4.Px4Mode) -> list[str]:
        """Switch every vehicle to ``mode`` while still streaming; stop the stream once all have answered."""
        failed = []
        for v in self.vehicles:
            try:
                if mode is px4.Px4Mode.AUTO_LAND:
                    self.fleet.command(v, px4.Cmd.NAV_LAND, (0, 0, 0, math.nan, math.nan, math.nan, math.nan),
                                       label="land", done=partial(_shows, v, mode, armed=None))  # fmt: skip
                else:
                    self.fleet.command(v, px4.Cmd.DO_SET_MODE, (px4.MODE_FLAG_CUSTOM_MODE_ENABLED, mode.main, mode.sub),
                                       label=f"set mode {mode.label}",
                                       done=partial(_shows, v, mode, armed=None))  # fmt: skip
            except (CommandError, MissionAbortError) as exc:
                failed.append(v.name)
                self.out.write(f"mavlift: warning: {exc}\n")
        self._streaming = False
        return failed

    def kill_all(self) -> None:
        self.killed = True
        self.out.write("mavlift: second interrupt: KILL, forced disarm of every vehicle\n")
        for v in self.vehicles:
            try:  # short: a kill that waits is no kill; but its ACK says whether the motors stopped
                self.fleet.command(v, px4.Cmd.COMPONENT_ARM_DISARM, (0.0, float(px4.FORCE_ARM_DISARM_MAGIC)),
                                   label="kill", timeout_s=0.2, retries=5)  # fmt: skip
            except CommandError as exc:
                self.out.write(f"mavlift: warning: {exc}\n")

    # --- the whole run -------------------------------------------------------------------------------------

    def _on_signal(self, signum: int, frame: FrameType | None) -> None:
        self._interrupts += 1
        if self._interrupts == 1:
            self.out.write("\nmavlift: interrupted: landing both vehicles (Ctrl-C again to KILL the motors)\n")
        else:
            self.out.write("\nmavlift: second interrupt: motors will be killed\n")

    def run(self) -> MissionResult:
        status, reason = MissionStatus.COMPLETE, "settled at the targets and landed"
        old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            for s in old:
                signal.signal(s, self._on_signal)
        except ValueError:  # not the main thread: no signal handling
            old = {}
        self.fleet.on_tick = self.tick
        wall0 = time.monotonic()
        if self.run_folder is not None:
            self.run_folder.start_csv([*CSV_COLUMNS, *EXTRA_COLUMNS])
        try:
            self.connect()
            self.preflight()
            if self.dry_run:
                self.print_dry_run()
                status, reason = MissionStatus.DRY_RUN, "connected and computed setpoints; nothing armed or sent"
            else:
                # Everything built so far lives for the whole run: frozen out of the garbage collector's
                # generations (after a collection, so no garbage is kept), a full collection in flight does
                # not scan it: fewer ms-long loop stalls. Unfrozen when the run ends.
                gc.collect()
                gc.freeze()
                self.arm_and_offboard()
                self.fly()
                problems = self.land_all()
                if problems:
                    status, reason = MissionStatus.TIMEOUT, "; ".join(problems)
        except (MissionAbortError, WaitTimeoutError) as exc:
            # A WaitTimeoutError is a wall-clock backstop running out (the vehicle-time checks should have
            # fired first): it ends the mission like a timeout, never as a traceback with vehicles armed.
            abort = exc if isinstance(exc, MissionAbortError) else MissionAbortError(MissionStatus.TIMEOUT, str(exc))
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
            self.fleet.on_tick = None
            for s, h in old.items():
                signal.signal(s, h)
        if self.killed:
            status, reason = MissionStatus.KILLED, "motors killed after a second interrupt"
        self.flush_log()
        summary = self.summary(status, reason, time.monotonic() - wall0)
        if self.run_folder is not None:
            self.run_folder.write_summary(summary)
            if self.metrics is not None:  # the same file, and keys, as `mavlift simulate` writes
                self.run_folder.write_json("metrics.json", {self.cfg.mission.law: self.metrics.as_dict()})
            self.run_folder.close()
        return MissionResult(status, reason, summary, self.metrics)

    def abort_actions(self, status: MissionStatus) -> None:
        """After an abort: land on user abort and timeout, else the configured failsafe mode."""
        self.fleet.on_tick = self._tick_abort
        if status in (MissionStatus.ARM_REJECTED, MissionStatus.OFFBOARD_REJECTED) and not self.resume:
            problems = self._disarm_on_ground()
        elif status in (MissionStatus.USER_ABORT, MissionStatus.TIMEOUT) or self.cfg.mission.on_failsafe == "land":
            problems = self.land_all()
        else:
            self.phase = "hold"
            problems = self._leave_offboard(px4.Px4Mode.AUTO_LOITER)
        for p in problems:
            self.out.write(f"mavlift: warning: {p}\n")

    def _disarm_on_ground(self) -> list[str]:
        """Nothing took off: leave OFFBOARD if any got there, then disarm each armed vehicle (land it if the
        autopilot refuses, e.g. because it already left the ground)."""
        self.phase = "disarm"
        problems = self._leave_offboard(px4.Px4Mode.AUTO_LOITER) if self._any_offboard() else []
        self._streaming = False
        landing = []
        for v in self.vehicles:
            hb = v.cache.heartbeat
            if hb is None or not hb.value.armed:
                continue
            try:
                self.fleet.command(v, px4.Cmd.COMPONENT_ARM_DISARM, (0.0,), label="disarm")
            except CommandError:
                # Refused: it already left the ground (in OFFBOARD before the other vehicle refused). Land it.
                try:
                    self.fleet.command(v, px4.Cmd.NAV_LAND, (0, 0, 0, math.nan, math.nan, math.nan, math.nan),
                                       label="land")  # fmt: skip
                    landing.append(v)
                except CommandError as exc:
                    problems.append(str(exc))
        if landing:
            limit = self.cfg.mission.land_timeout_s

            def down() -> bool:
                return all(v.cache.heartbeat is not None and not v.cache.heartbeat.value.armed for v in landing)

            try:
                self.fleet.wait_until(down, limit, "landing")
            except WaitTimeoutError:
                problems.append(f"not landed and disarmed within {limit:g} s")
        return problems

    def _any_offboard(self) -> bool:
        return any(
            v.cache.heartbeat is not None and v.cache.heartbeat.value.mode is px4.Px4Mode.OFFBOARD
            for v in self.vehicles
        )

    def _tick_abort(self) -> None:
        """While aborting: keep the stream alive until each vehicle is out of OFFBOARD; no safety raises."""
        if self._streaming and self._last_vec is not None:
            now = self.fleet.clock.now()
            if now - self._last_send > 1.0 / self.cfg.mission.rate_hz:
                self.send(self._last_vec)
        now = self.fleet.clock.now()
        if now >= self._next_status:
            self.print_status()
            self._next_status = now + self.status_period_s

    def print_dry_run(self, n: int = 5) -> None:
        """Compute setpoints from live telemetry and print them; nothing is armed and nothing is sent."""
        printed = 0
        self.phase = "dry-run"

        def collect() -> bool:
            nonlocal printed
            if self._last_step is not None and self.steps > printed:
                sp1, sp2 = self._last_step.setpoints
                self.out.write(
                    f"setpoint {printed + 1}: UAV1 q={np.round(sp1.q, 4).tolist()} thrust={sp1.thrust_norm:.3f} | "
                    f"UAV2 q={np.round(sp2.q, 4).tolist()} thrust={sp2.thrust_norm:.3f}\n"
                )
                printed = self.steps
            return printed >= n

        self.fleet.wait_until(collect, 5.0, "telemetry for the dry run")

    def summary(self, status: MissionStatus, reason: str, wall_s: float) -> dict[str, Any]:
        from mavlift.runlog.run import software_versions

        s = self.cfg.scenario
        out: dict[str, Any] = {
            "exit_status": status.name,
            "reason": reason,
            "resumed": self.resume,
            "config": _resolved(self.cfg),
            "software": software_versions(),
            "steps": self.steps,
            "resent_setpoints": self.resends,
            "partial_steps": self.partial_steps,
            "clipped_steps": self.clip_steps,
            "loop_latency_ms": self.latency.summary_ms(),
            "wall_time_s": wall_s,
            "failsafe_at_s": None if self.failsafe_at is None or self._t0_vehicle is None
            else self.failsafe_at - self._t0_vehicle,
            "links": {v.name: vars(v.link.stats) | {"foreign": v.foreign, "rejected": v.cache.rejected}
                      for v in self.vehicles},
        }  # fmt: skip
        if self.run_folder is not None:
            arr = self.run_folder.read_rows(len(CSV_COLUMNS), "fly")
        else:
            arr = np.array([r for r, ph in zip(self.rows, self.row_phase, strict=True) if ph == "fly"])
        if len(arr):
            # Scored like the simulator: from the switch to OFFBOARD to the start of the landing.
            col = {name: k for k, name in enumerate(CSV_COLUMNS)}
            t = arr[:, col["t"]] - arr[0, col["t"]]
            m = compute_metrics(
                t, arr[:, col["y1"] : col["theta3"] + 1], s.target_state(), s.start.q[:4],
                f=arr[:, [col["f1"], col["f2"]]], phi=arr[:, [col["phi1"], col["phi2"]]],
                a=arr[:, [col["a1"], col["a2"]]], clip=arr[:, col["clip_flags"]].astype(int), V=arr[:, col["V"]],
                exit_status=status.name,
            )  # fmt: skip
            self.metrics = m
            out["metrics"] = m.as_dict()
            out["final_error_m"] = list(m.final_error_m)
            out["peak_theta_deg"] = list(m.peak_theta_deg)
        else:
            out["metrics"] = None
            out["final_error_m"] = None
            out["peak_theta_deg"] = None
        return out


def _shows(v: Vehicle, mode: px4.Px4Mode | None = None, *, armed: bool | None = True) -> bool:
    """Whether ``v``'s latest HEARTBEAT shows it armed (``armed``; None: either) and in ``mode`` (None: any):
    proof that a command whose ACK was lost took effect."""
    hb = v.cache.heartbeat
    if hb is None or (armed is not None and hb.value.armed != armed):
        return False
    return mode is None or hb.value.mode is mode


def _resolved(cfg: MissionConfig) -> dict[str, Any]:
    from dataclasses import asdict

    s = cfg.scenario
    return {
        "scenario": s.name,
        "params": asdict(s.params),
        "nominal": asdict(s.controller_params),
        "start_q": s.start.q.tolist(),
        "target": asdict(s.target),
        "law": cfg.mission.law,
        "gains": {
            "energy": asdict(s.gains.energy),
            "pd": asdict(s.gains.pd),
            "lqr_weights": asdict(s.gains.lqr_weights),
        },
        "limits": asdict(s.limits),
        "mission": asdict(cfg.mission),
        "vehicles": [
            {
                "url": v.url.url,
                "sysid": v.sysid,
                "mapping": asdict(v.mapping),
                "max_thrust_n": v.thrust_map.max_thrust_n,
                "signing_key_file": v.signing_key_file,  # the path only: the key never enters a run folder
            }
            for v in cfg.vehicles
        ],
    }
