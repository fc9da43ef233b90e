"""The control loop's tick: one explicit object the fleet calls between pumps, in every phase of a mission.

At each tick: interrupts and the safety supervisor (in the stream and the flight), then a control step on
every new pair of positions: compute, send (while streaming), log, judge saturation and settling. A broken
rule never raises out of the tick (so never out of a ``Fleet.command`` that happens to be waiting): it is
recorded as ``verdict``, the procedures' waits end on it and ``Mission.run`` applies the abort policy.
Once aborting (``begin_abort``) the tick stops judging, repeats the last setpoint sent while the stream is
still on (the vehicles are being taken out of OFFBOARD), and goes on stepping and logging through the
landing and the disarm.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, TextIO

import numpy as np

from mavlift.control.laws import Law
from mavlift.frames import PlaneMapping
from mavlift.offboard.fleet import Fleet
from mavlift.offboard.flightlog import Ages, FlightLog
from mavlift.offboard.latency import LatencyHistogram
from mavlift.offboard.phases import SetDown, TensionUp
from mavlift.offboard.settings import MissionConfig
from mavlift.offboard.step import (
    OUT,
    ZERO_SWING,
    LateralHold,
    StepOutput,
    StepPlan,
    SwingSnapshot,
    output_from_vector,
    plan_step,
    setpoint_kernel,
    snapshot_vector,
    step_vector,
)
from mavlift.offboard.streamer import SetpointStreamer
from mavlift.offboard.swing_source import THRUST_UNKNOWN, ObserverFeed
from mavlift.offboard.telemetry import HeartbeatInfo, offboard_verdict
from mavlift.offboard.vehicle import Vehicle
from mavlift.rules.safety import (
    Box,
    SaturationWindow,
    SettleTracker,
    fence_verdict,
    flight_box,
    flight_timeout_verdict,
    link_verdict,
    payload_low_verdict,
    settled,
    swing_verdict,
)
from mavlift.rules.status import MissionStatus, Phase, Verdict
from mavlift.sim.pylaw import LawError


def stalest_last(ages_s: Sequence[float], vehicles: Sequence[Vehicle]) -> list[Vehicle]:
    """The vehicles in the order to read their links when confirming a stale verdict: freshest first, stalest
    last, so whatever the emulator sent the stale one before the fresher link's newest data is in by then (read
    first, the stale link was drained before the fresher one's newer data came; seen on a loaded machine as
    LINK_LOST, 0.3-0.7 s "old" in vehicle time, during the stream before OFFBOARD)."""
    return [v for _, v in sorted(zip(ages_s, vehicles, strict=True), key=lambda av: av[0])]


class ControlLoop:
    """The tick of one mission on ``fleet``, flying ``law`` (the mission's, built once by ``Mission``);
    ``phase`` is set by the procedures, read here."""

    def __init__(self, cfg: MissionConfig, fleet: Fleet, law: Law, log: FlightLog, streamer: SetpointStreamer, *,
                 out: TextIO, status_period_s: float = 1.0) -> None:  # fmt: skip
        self.cfg = cfg
        self.m = cfg.mission
        self.fleet = fleet
        self.vehicles: list[Vehicle] = fleet.vehicles
        self.log = log
        self.streamer = streamer
        self.out = out
        self.status_period_s = status_period_s
        self.law = law
        m = cfg.mission
        self.lateral_hold = LateralHold(m.lateral_kp_1_s2, m.lateral_kd_1_s, math.radians(m.lateral_tilt_max_deg))
        self.target_q = cfg.scenario.target_state()
        self._target_list: list[float] = self.target_q.tolist()
        self.mappings = (cfg.vehicles[0].mapping, cfg.vehicles[1].mapping)  # also packs the step (setter)
        self._last_disturbance_end = max((d.end_s for d in cfg.scenario.disturbances), default=-math.inf)
        self.phase = Phase.CONNECT
        self.stepping = False  # no step before preflight has checked the vehicles and their swing sensor
        self.verdict: Verdict | None = None  # the first broken rule, until ``begin_abort``
        self.aborting = False
        self.interrupts = 0
        self.settle = SettleTracker(m.settle_band_m)
        self.saturation = SaturationWindow.for_settings(m)
        self.box: Box | None = None  # the flight's corridor box, from the switch to OFFBOARD
        self.offboard_t: float | None = None  # bridge-clock vehicle time of the switch to OFFBOARD
        self._last_lp_t: list[float | None] = [None, None]
        self._last_safety = -math.inf  # bridge clock of the last safety check
        self._partial_since: float | None = None  # when one vehicle's new position began waiting for the other's
        self._next_status = 0.0
        # The last step's kernel output vector (OUT layout) as a list: the loop reads it, and builds the
        # StepOutput dataclasses only when something asks (``last_step``).
        self.last_vec: list[float] | None = None
        self._last_out: StepOutput | None = None
        self.steps = 0
        self.partial_steps = 0  # steps on one vehicle's new position, the other's having not come in time
        self.latency = LatencyHistogram()  # constant memory: a long hold must not grow the bridge
        # The swing observer (docs/observer.md): the source with swing = "observer", the sensor's fallback, and
        # what a blind run (swing = "disabled") reports.
        self.observer = ObserverFeed(cfg.scenario)
        self.swing_source = {"observer": "observer", "required": "sensor"}.get(m.swing, "disabled")
        # The payload's phases (offboard.phases): their own controller instead of the law's, each built when it
        # starts (the tension-up at the first streamed step, from where the vehicles stand).
        self.params = cfg.scenario.controller_params
        self.tension: TensionUp | None = None
        self.set_down: SetDown | None = None

    # --- the step's inputs -----------------------------------------------------------------------------------

    @property
    def mappings(self) -> tuple[PlaneMapping, PlaneMapping]:
        return self._mappings

    @mappings.setter
    def mappings(self, maps: tuple[PlaneMapping, PlaneMapping]) -> None:
        """Each vehicle's plane mapping; the step's packed inputs are rebuilt with it (origins from home)."""
        self._mappings = maps
        s = self.cfg.scenario
        self.plan: StepPlan = plan_step(
            maps, self.law, s.target, s.controller_params, s.limits,
            (self.cfg.vehicles[0].thrust_map, self.cfg.vehicles[1].thrust_map), self.lateral_hold,
        )  # fmt: skip

    @property
    def last_step(self) -> StepOutput | None:
        """The last control step as ``StepOutput`` (built on first use after each step)."""
        if self.last_vec is None:
            return None
        if self._last_out is None:
            self._last_out = output_from_vector(np.array(self.last_vec))
        return self._last_out

    def vehicle_now(self) -> float:
        """The newest vehicle time of any vehicle, on the bridge clock's base (telemetry of one vehicle can
        freeze while the other's goes on, so staleness is judged against the freshest)."""
        ts = [v.to_bridge_time(v.cache.vehicle_time_s) for v in self.vehicles if v.cache.vehicle_time_s is not None]
        return max(ts) if ts else self.fleet.clock.now()

    def swing_entry(self) -> tuple[Vehicle, Any] | None:
        """The most recently received swing estimate, and the vehicle it came from."""
        best = None
        for v in self.vehicles:
            e = v.cache.swing
            if e is not None and (best is None or e.rx_s > best[1].rx_s):
                best = (v, e)
        return best

    def ages(self) -> Ages:
        """Age [s] of each vehicle's position and of the swing estimate, in vehicle time."""
        now = self.vehicle_now()
        out = []
        for v in self.vehicles:
            lp = v.cache.local_position
            out.append(math.inf if lp is None or lp.vehicle_s is None else now - v.to_bridge_time(lp.vehicle_s))
        sw = self.swing_entry()
        if sw is None:
            swing_age = math.inf
        else:
            v, entry = sw
            swing_age = now - v.to_bridge_time(entry.vehicle_s) if entry.vehicle_s is not None else (
                self.fleet.clock.now() - entry.rx_s)  # fmt: skip
        return out[0], out[1], swing_age

    def _swing(self, sensor_age_s: float | None = None) -> SwingSnapshot | None:
        """The swing the law flies on: the sensor's, or the observer's (``swing = "observer"``, or the sensor
        silent or stale for more than ``stale_s``: the fallback, announced once); None when lost."""
        if self.m.swing == "disabled":
            return ZERO_SWING
        if self.m.swing == "required" and self.swing_source == "sensor":
            age = self.ages()[2] if sensor_age_s is None else sensor_age_s
            sw = self.swing_entry()
            if sw is not None and age <= self.m.stale_s:
                est = sw[1].value
                return SwingSnapshot(est.theta, est.theta_dot)
            # The fallback takes an observer that is sure now (valid): one that is unsure, or that calls the load
            # slack or not carried while the sensor saw a swing, cannot stand in for it.
            last = self.observer.last if self.observer is not None else None
            if last is None or not last.valid:
                return None if sw is None else SwingSnapshot(sw[1].value.theta, sw[1].value.theta_dot)
            self.swing_source = "observer"
            why = "no swing sensor" if sw is None else f"swing sensor {age:.2f} s old"
            self.out.write(f"{why}: flying on the swing observer\n")
            self.out.flush()
        assert self.observer is not None
        if self.observer.lost(self.vehicle_now(), self.m.stale_s) is not None:
            return None
        theta, theta_dot = self.observer.swing()
        return SwingSnapshot(theta, theta_dot)

    # --- judging ---------------------------------------------------------------------------------------------

    def check_safety(self) -> tuple[Verdict | None, Ages]:
        """The supervisor's verdict on stale data, a lost or excessive swing, the geofence and the corridor,
        with ``ages()`` as it judged them."""
        m = self.m
        wall = self.fleet.clock.now()
        a1, a2, a_sw = ages = self.ages()
        # A disabled swing source (age inf) and a sensor the observer stands in for have no age to judge; a sensor
        # flown on is confirmed stale like a position (on links read out of order a starved bridge saw it 0.5 s old).
        if max(a1, a2, a_sw if m.swing == "required" and self.swing_source == "sensor" else 0.0) > m.stale_s:
            # Links are read one after the other, and a bridge descheduled between two reads sees only the later
            # link's newer data: against a free-running sped-up emulator (lockstep outside OFFBOARD, 4x) 75 ms
            # of wall time is 0.3 s of vehicle time. So a stale verdict is confirmed on links read just now.
            self.fleet.pump(ready=stalest_last((a1, a2), self.vehicles))
            a1, a2, a_sw = ages = self.ages()
        for v, age in zip(self.vehicles, (a1, a2), strict=True):
            lp = v.cache.local_position
            silent = wall - (lp.rx_s if lp is not None else -math.inf)
            if verdict := link_verdict(v.name, age, silent, m.stale_s, m.link_timeout_wall_s):
                return verdict, ages
        if m.swing in ("required", "observer"):
            sw = self._swing(a_sw)
            if sw is None:
                why = "no swing estimate received"
                if self.observer is not None and (lost := self.observer.lost(self.vehicle_now(), self.m.stale_s)):
                    why = f"swing sensor and observer lost: {lost}" if m.swing == "required" else lost
                return Verdict(MissionStatus.SWING_LOST, why), ages
            age = a_sw if self.swing_source == "sensor" else 0.0
            if verdict := swing_verdict(sw.theta, age, m.stale_s, m.swing_limit_deg):
                return verdict, ages
        x = self.last_vec  # x = [y1, z1, y2, z2, ...] leads the output vector (OUT.X = 0)
        if x is not None and (verdict := fence_verdict(x, m.geofence_y_m, m.geofence_z_m, self.box, m.corridor_m)):
            return verdict, ages
        return None, ages

    def _heartbeats(self) -> list[tuple[str, HeartbeatInfo | None]]:
        return [(v.name, None if v.cache.heartbeat is None else v.cache.heartbeat.value) for v in self.vehicles]

    def _decide(self, verdict: Verdict) -> None:
        if self.verdict is None:
            self.verdict = verdict

    def begin_abort(self) -> None:
        """The verdict is being acted on: stop judging, keep streaming the last setpoint, keep logging."""
        self.aborting = True
        self.verdict = None

    def start_tension(self) -> None:
        """Both are armed in OFFBOARD: the tension-up climbs (its controller has streamed since the stream began)."""
        self.phase = Phase.TENSION
        if self.tension is None and self.last_vec is not None:
            self.tension = TensionUp(self.m, self.params, self.last_vec[OUT.X : OUT.X_END])
        if self.tension is not None:
            self.tension.start(self.vehicle_now())

    @property
    def tension_done(self) -> bool:
        return self.tension is not None and self.tension.done

    def start_set_down(self) -> None:
        """Settled at the targets: the set-down lowers the payload from where they are."""
        assert self.last_vec is not None
        base = self.tension.record.baseline_n if self.tension is not None else [None, None]
        self.set_down = SetDown(self.m, self.params, self.last_vec[OUT.X : OUT.X_END], self.vehicle_now(), base)
        self.phase = Phase.SET_DOWN

    @property
    def set_down_done(self) -> bool:
        return self.set_down is not None and self.set_down.done

    def _taut(self) -> bool | None:
        """The swing source's word on the cables (both taut), None where it gives none: the sensor's flag, or the
        observer's slack verdict while it is the source (docs/observer.md)."""
        if self.m.swing == "disabled":
            return None
        if self.swing_source == "observer":
            e = self.observer.last if self.observer is not None else None
            return None if e is None or e.reason == THRUST_UNKNOWN else "slack" not in e.reason
        sw = self.swing_entry()
        return None if sw is None else sw[1].value.taut

    def _phase_command(self, t: float, vec: np.ndarray) -> Verdict | None:
        """In the payload's phases, replace the law's force command in ``vec`` by the phase's own and redo the
        setpoints from it (Remark 1, the lateral hold, quaternions, thrust)."""
        ph = self.phase
        ctrl: TensionUp | SetDown | None = None
        if self.m.tension_up and ph in (Phase.STREAM, Phase.TENSION):
            if self.tension is None:
                self.tension = TensionUp(self.m, self.params, vec[OUT.X : OUT.X_END].tolist())
            ctrl = self.tension
        elif ph is Phase.SET_DOWN:
            ctrl = self.set_down
        if ctrl is None:
            return None
        u, verdict = ctrl.update(t, vec[OUT.X : OUT.X_END].tolist(), self._taut())
        vec[OUT.U : OUT.U_END] = u
        p = self.plan
        setpoint_kernel(p.maps, p.prm, p.lim, p.hold, p.max_thrust_n, vec)
        return verdict

    def start_flight(self) -> None:
        """The law takes over in OFFBOARD: the flight's clock, and its corridor box from where they are now."""
        self.phase = Phase.FLY
        self.offboard_t = self.vehicle_now()
        self.box = None if self.last_vec is None else flight_box(self.last_vec, self._target_list)

    @property
    def settled(self) -> bool:
        # A scenario with scheduled disturbances (the emulator applies them in its own time, which its
        # timestamps carry) is only done once the last one is over and the payload has settled again.
        last = self._last_disturbance_end
        if math.isfinite(last):
            vt = self.vehicles[0].cache.vehicle_time_s
            if vt is None or vt <= last:
                return False
            last = self.vehicles[0].to_bridge_time(last)
        return settled(self.settle, self.vehicle_now(), self.m, self.offboard_t, last)

    # --- the tick ----------------------------------------------------------------------------------------------

    def tick(self) -> None:
        """Called between pumps: interrupts, safety, and a control step on every new pair of positions."""
        judging = not self.aborting and self.verdict is None
        if self.interrupts and judging:
            self._decide(Verdict(MissionStatus.USER_ABORT, "interrupted (Ctrl-C / SIGTERM)"))
            return
        lp = [v.cache.local_position for v in self.vehicles]
        new = [
            e is not None and e.vehicle_s is not None and (last is None or e.vehicle_s > last)
            for e, last in zip(lp, self._last_lp_t, strict=True)
        ]
        now = self.fleet.clock.now()
        rate = self.m.rate_hz
        fresh = all(new)
        if any(new) and not fresh and all(e is not None and e.vehicle_s is not None for e in lp):
            # One vehicle's new position without the other's: normally the other's is a moment behind, but on
            # a lossy link it may never come, and a lockstep emulator would wait for an answer that never
            # comes. After two loop periods step on what there is (the other's newest position).
            if self._partial_since is None:
                self._partial_since = now
            fresh = now - self._partial_since > 2.0 / rate
            self.partial_steps += fresh
        ages = None
        if judging:
            # Safety before every step, and at least every 2 ms of wall time between steps (a pass that only
            # took in the first vehicle's position need not judge the same data again).
            if self.phase.supervised and (fresh or now - self._last_safety >= 0.002):
                verdict, ages = self.check_safety()
                self._last_safety = now
                if verdict is not None:
                    self._decide(verdict)
                    return
            if self.phase.in_offboard and (verdict := offboard_verdict(self._heartbeats())):
                self._decide(verdict)
                return
        if fresh:
            self._partial_since = None
            self._last_lp_t = [e.vehicle_s for e in lp]  # type: ignore[union-attr]
            t_rx = max(e.rx_s for e in lp)  # type: ignore[union-attr]
            if self.step(ages, judging=judging):
                # Telemetry taken off the socket -> both setpoints sent (logging comes after the send).
                self.latency.add(self.streamer.last_send_s - t_rx)
            elif not judging:
                # Aborting, still streaming: each new pair is answered at once with the last setpoint sent
                # ("keep this"), as a flying step answers it, so a lockstep emulator's gate is not held up to
                # the repeat period while the mode commands that end OFFBOARD wait for their ACKs.
                self.streamer.repeat_if_due(now, 0.0, count=False)
        elif judging and self._partial_since is None:
            # No new telemetry this period: repeat the last setpoint so the OFFBOARD stream stays alive
            # through a short gap; the staleness check decides when a gap is too long. Not while one vehicle's
            # new position waits for the other's: the partial step comes within two periods with new data,
            # and a repeat first (stamped with that new position's time) would answer its lockstep gate with
            # the old setpoint.
            self.streamer.repeat_if_due(now, 2.0 / rate, count=True)
        if not judging:
            # Aborting: the last setpoint sent keeps the stream alive until each vehicle is out of OFFBOARD.
            self.streamer.repeat_if_due(now, 1.0 / rate, count=False)
        if now >= self._next_status:
            self.print_status()
            self._next_status = now + self.status_period_s

    def step(self, ages: Ages | None = None, *, judging: bool = True) -> bool:
        """One control step on the newest snapshot: compute, send (while streaming and judging), log, and (in
        flight) judge saturation and settling. ``ages``: the data ages the safety check just judged (computed
        here if the log wants them). Returns whether setpoints were sent."""
        if not self.stepping:
            # Positions can arrive before the first swing estimate, and a step then would abort a run not yet
            # begun.
            return False
        a, b = (v.cache.local_position for v in self.vehicles)
        if a is None or b is None:
            return False
        lv = self.last_vec  # the thrust flown since the last step: what the IMU's newest sample felt
        thrust_flown = (lv[OUT.F_SENT1], lv[OUT.F_SENT2]) if lv is not None else (0.0, 0.0)
        sw = self._swing()
        if sw is None:
            if judging:
                self._decide(Verdict(MissionStatus.SWING_LOST, "no swing estimate received"))
                return False
            sw = ZERO_SWING  # aborting: the log goes on, the swing columns read zero
        pa, pb = a.value.ned, b.value.ned
        snap = snapshot_vector(pa[:3], pa[3:], pb[:3], pb[3:], sw.theta, sw.theta_dot)
        t = self.vehicle_now()
        try:
            # A stateful law's memory (the payload law's integral) runs on vehicle time, in the flight only.
            vec = step_vector(self.plan, snap, t, hold=self.phase is not Phase.FLY)
        except LawError as exc:  # a plain-Python law raised or returned no usable command
            if judging:
                self._decide(Verdict(MissionStatus.LAW_FAILED, str(exc)))
            return False
        if not self.phase.law_flies or self.m.tension_up:
            phase_verdict = self._phase_command(t, vec)
            if phase_verdict is not None and judging:
                self._decide(phase_verdict)
        out = vec.tolist()
        if not math.isfinite(sum(out[OUT.X : OUT.X_END])):  # sum, not fsum: fsum raises on overflow
            if not judging:
                return False  # aborting: nothing to log, and nothing of it is sent
            output_from_vector(np.array(out))  # raises ValueError naming the non-finite state
        self.last_vec = out
        self._last_out = None
        self.steps += 1
        sent = judging and self.streamer.active
        if sent:
            self.streamer.send(out)
        if self.observer is not None:
            # After the send: an update costs ~2 ms, which must not delay the setpoints; the law flies on the
            # estimate of the previous IMU sample (20 ms old at most, at OBSERVER_RATE_HZ). The thrust is the
            # bridge's only in OFFBOARD (the tension-up, the flight, the set-down).
            self.observer.update(self.vehicles, self.mappings, thrust_flown, thrust_known=self.phase.in_offboard)
        if ages is None and self.log.wants_ages:
            ages = self.ages()
        self.log.add(t, out, ages, self.phase)
        if judging and self.phase is Phase.FLY:
            self.settle.update(t, out, self._target_list)  # x leads the output vector (OUT.X = 0)
            verdict = self.saturation.add(out[OUT.FLAGS] != 0.0)  # thrust or tilt clipped on either vehicle
            if verdict is None and self.offboard_t is not None:
                verdict = flight_timeout_verdict(t - self.offboard_t, self.m.timeout_s)
            if verdict is None and self.m.tension_up:
                verdict = payload_low_verdict(out, self.params, self.m)
            if verdict is not None:
                self._decide(verdict)
        return sent

    # --- the status line -------------------------------------------------------------------------------------

    def print_status(self) -> None:
        if self.last_step is None and self.phase is Phase.CONNECT:
            return
        self.log.flush()
        line = status_line(self.phase, self.vehicles, self.last_step, self.target_q, self.log.last_V,
                           swing_measured=self.cfg.mission.swing != "disabled")  # fmt: skip
        ctrl = self.tension if self.phase is Phase.TENSION else self.set_down if self.phase is Phase.SET_DOWN else None
        if ctrl is not None:
            loads = ctrl.loads_n()
            line += " | load=(" + ",".join("?" if ld is None else f"{ld:.2f}" for ld in loads) + f")N {ctrl.stage}"
        e = self.observer.last if self.observer is not None else None
        if self.swing_source == "observer":
            line += " | swing=observer" + ("" if e is None or e.valid else f" ({e.reason})")
        elif self.swing_source == "disabled" and e is not None and e.valid:  # blind: what the observer sees
            line += " | observer th=({:+.1f},{:+.1f},{:+.1f})deg".format(*(math.degrees(v) for v in e.theta_rad))
        self.out.write(line + "\n")
        self.out.flush()


def status_line(phase: Phase, vehicles: list[Vehicle], last: StepOutput | None, target_q: np.ndarray,
                V: float | None, *, swing_measured: bool = True) -> str:  # fmt: skip
    """``[  phase] UAV1 <mode> <armed> e=...m | UAV2 ... | th=(th1,th2,th3)deg | V=...``.

    ``e``: each UAV's distance [m] to its target in the paper's plane, while the law is flying them (stream,
    fly); in the other phases (tension-up, set-down, landing, hold, disarm) the target is not what they fly to,
    so the line shows ``z``, the UAV's height [m] in the paper's plane, instead. ``V``: the storage function (10)
    [J] of the last logged step (the energy law keeps it non-increasing). A blind flight (``swing_measured``
    False) shows ``th=n/a``: the law's th = 0 is no measurement."""
    parts = [f"[{phase:>7}]"]
    for i, v in enumerate(vehicles):
        hb = v.cache.heartbeat
        mode = hb.value.mode_label if hb else "?"
        armed = "ARMED" if hb and hb.value.armed else "disarmed"
        err = ""
        if last is not None:
            q = last.state.q
            if phase.law_flies:
                err = f" e={math.hypot(q[2 * i] - target_q[2 * i], q[2 * i + 1] - target_q[2 * i + 1]):.3f}m"
            else:
                err = f" z={q[2 * i + 1]:.2f}m"
        parts.append(f"UAV{i + 1} {mode} {armed}{err}")
    if last is not None:
        th = np.degrees(last.state.theta)
        parts.append(f"th=({th[0]:+.1f},{th[1]:+.1f},{th[2]:+.1f})deg" if swing_measured else "th=n/a (not measured)")
        if V is not None:
            parts.append(f"V={V:.2f}")
    return " | ".join(parts)
