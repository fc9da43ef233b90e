"""The mission's procedures, each one step of the sequence: connect, preflight, origins, arm and OFFBOARD,
take-over (``--resume``), land, hold, disarm on the ground, kill.

A procedure waits through the fleet (every link pumped, the control loop ticking) and raises
``MissionAbortError`` when it cannot go on, or when the control loop has a verdict: the waits of the normal
sequence end on a verdict (``wait``, ``command_all``), and the procedure raises it, here, not from inside
the fleet. The procedures of the abort policy (land, hold, disarm, kill) wait without that, to the end.
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Callable
from typing import TextIO

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from mavlift import px4
from mavlift.offboard import actions
from mavlift.offboard.actions import ActionResult, result_name
from mavlift.offboard.fleet import CommandError, Fleet, WaitTimeoutError, wait_for_heartbeats
from mavlift.offboard.loop import ControlLoop
from mavlift.offboard.settings import MissionConfig
from mavlift.offboard.swing_source import OBSERVER_RATE_HZ
from mavlift.offboard.telemetry import not_flying
from mavlift.offboard.vehicle import Vehicle
from mavlift.rules.status import MissionAbortError, MissionStatus, Phase

#: Streams of PX4's onboard (API) link the bridge never reads; ``mission.quiet_streams`` turns them off on
#: that link (SET_MESSAGE_INTERVAL -1), which spares the link and both ends' CPU. The GCS link keeps them.
#: (HIGHRES_IMU is not among them: the swing observer reads it, docs/observer.md.)
UNUSED_STREAMS: tuple[int, ...] = tuple(
    getattr(mavlink2, f"MAVLINK_MSG_ID_{n}")
    for n in ("ATTITUDE", "GLOBAL_POSITION_INT", "ODOMETRY", "ATTITUDE_TARGET",
              "POSITION_TARGET_LOCAL_NED", "VFR_HUD", "ALTITUDE", "GPS_RAW_INT", "TIMESYNC")
)  # fmt: skip


#: Vehicle seconds at most for the verdict on an OFFBOARD switch (two HEARTBEATs of each vehicle: PX4 sends its
#: state at 1 Hz, so about 2 s; longer only if HEARTBEATs stop).
OFFBOARD_VERDICT_MAX_S = 10.0


def shows(v: Vehicle, mode: px4.Px4Mode | None = None, *, armed: bool | None = True) -> bool:
    """Whether ``v``'s latest HEARTBEAT shows it armed (``armed``; None: either) and in ``mode`` (None: any):
    proof that a command whose ACK was lost took effect."""
    hb = v.cache.heartbeat
    if hb is None or (armed is not None and hb.value.armed != armed):
        return False
    return mode is None or hb.value.mode is mode


def maybe_armed(v: Vehicle) -> bool:
    """Whether ``v`` may be armed: its HEARTBEAT says so, or it ACCEPTED this mission's arm command. PX4 shows
    the arming in its HEARTBEAT only at the next 1 Hz tick (docs/conformance.md), so right after the other
    vehicle refused to arm, the one that accepted still reads disarmed, and would have been left armed."""
    hb = v.cache.heartbeat
    if hb is not None and hb.value.armed:
        return True
    a = v.acks.get(int(px4.Cmd.COMPONENT_ARM_DISARM))
    return a is not None and a.result == px4.Result.ACCEPTED


class Procedures:
    """The steps of one mission on ``fleet``, driven by ``Mission.run``; ``loop`` ticks through their waits."""

    def __init__(self, cfg: MissionConfig, fleet: Fleet, loop: ControlLoop, *, out: TextIO, resume: bool) -> None:
        self.cfg = cfg
        self.m = cfg.mission
        self.fleet = fleet
        self.loop = loop
        self.out = out
        self.resume = resume
        self.killed = False

    @property
    def vehicles(self) -> list[Vehicle]:
        return self.fleet.vehicles

    # --- waits that end on the loop's verdict ------------------------------------------------------------------

    def raise_verdict(self) -> None:
        if (v := self.loop.verdict) is not None:
            raise v.error()

    def wait(self, predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
        """``fleet.wait_until`` that also ends on a verdict of the loop, and raises it."""
        loop = self.loop
        try:
            self.fleet.wait_until(lambda: loop.verdict is not None or predicate(), timeout_s, what)
        finally:
            self.raise_verdict()

    def wait_vehicle_s(self, seconds: float, what: str, until: Callable[[], bool] | None = None) -> None:
        """Wait ``seconds`` of vehicle time (or until ``until()``), so a sped-up emulator does not stretch it
        and a bridge held off the CPU does not shorten it; a wall-clock backstop of 10x + 5 s."""
        loop = self.loop
        t0 = loop.vehicle_now()
        self.wait(lambda: (until is not None and until()) or loop.vehicle_now() - t0 >= seconds, 10 * seconds + 5.0,
                  what)  # fmt: skip

    def act(self, vehicles: list[Vehicle], action: actions.Action, **kw: object) -> None:
        """``Fleet.act`` that gives up waiting on a verdict of the loop, and raises it."""
        try:
            self.fleet.act(vehicles, action, stop_if=lambda: self.loop.verdict is not None, **kw)
        finally:
            self.raise_verdict()

    def command_all(self, vehicles: list[Vehicle], cmd: int, params: tuple[float, ...], **kw: object) -> None:
        """``fleet.command_all`` that gives up waiting on a verdict of the loop, and raises it."""
        try:
            self.fleet.command_all(vehicles, cmd, params, stop_if=lambda: self.loop.verdict is not None,
                                   **kw)  # type: ignore[arg-type]  # fmt: skip
        finally:
            self.raise_verdict()

    # --- the sequence ------------------------------------------------------------------------------------------

    def connect(self) -> None:
        """A HEARTBEAT from every vehicle within ``connect_timeout_s``, saying what it waits for meanwhile."""
        self.loop.phase = Phase.CONNECT
        silent = wait_for_heartbeats(self.fleet, self.m.connect_timeout_s, self.out,
                                     stop_if=lambda: self.loop.verdict is not None)  # fmt: skip
        self.raise_verdict()
        if silent:
            names = ", ".join(v.name for v in silent)
            raise MissionAbortError(MissionStatus.CONNECT_FAILED,
                                    f"{names}: no HEARTBEAT within {self.m.connect_timeout_s:g} s")  # fmt: skip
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
        self.loop.phase = Phase.PREFLIGHT
        m = self.m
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
            self.command_all(self.vehicles, px4.Cmd.SET_MESSAGE_INTERVAL,
                             (mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 1e6 / m.rate_hz),
                             label=f"LOCAL_POSITION_NED at {m.rate_hz:g} Hz")  # fmt: skip
        except CommandError as exc:
            raise MissionAbortError(MissionStatus.PREFLIGHT_FAILED, str(exc)) from None
        if m.quiet_streams:  # best effort: a stream left on costs CPU, not control
            for v in self.vehicles:
                for msg_id in UNUSED_STREAMS:
                    v.send_command(px4.Cmd.SET_MESSAGE_INTERVAL, (msg_id, -1.0))
        # The swing observer's inputs (docs/observer.md: a swing source, the sensor's fallback, what a blind run
        # reports), best effort: without them it says it cannot know.
        for v in self.vehicles:
            for msg_id in (mavlink2.MAVLINK_MSG_ID_HIGHRES_IMU, mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION):
                v.send_command(px4.Cmd.SET_MESSAGE_INTERVAL, (msg_id, 1e6 / OBSERVER_RATE_HZ))
        try:
            self.wait(lambda: all(v.cache.local_position is not None for v in self.vehicles), 3.0, "local position")
        except WaitTimeoutError:
            missing = [v.name for v in self.vehicles if v.cache.local_position is None]
            raise MissionAbortError(MissionStatus.PREFLIGHT_FAILED, f"no LOCAL_POSITION_NED from {missing}") from None
        for v in self.vehicles:  # one moment for both: see Vehicle.sync_time_base
            v.sync_time_base()
        if any(v.origin_from_home for v in self.cfg.vehicles):
            self.resolve_origins()
        self.correct_start_heights()
        if m.swing == "required":
            try:
                self.wait(lambda: self.loop.swing_entry() is not None, 3.0, "swing estimate")
            except WaitTimeoutError:
                raise MissionAbortError(MissionStatus.PREFLIGHT_FAILED,
                                        "no swing estimate (DEBUG_FLOAT_ARRAY 'SWING'); "
                                        "set mission.swing = 'disabled' to fly without one") from None  # fmt: skip
        self.loop.stepping = True

    def resolve_origins(self) -> None:
        """Place each ``origin = "home"`` vehicle's local NED origin in the paper's plane from the vehicles'
        GPS_GLOBAL_ORIGIN: its offset from vehicle 1's origin (PX4's map projection, ``px4.global_to_ned``),
        taken along the plane's axes, added to vehicle 1's configured origin."""
        try:
            self.wait(lambda: all(v.cache.global_origin is not None for v in self.vehicles), 3.0, "GPS_GLOBAL_ORIGIN")
        except WaitTimeoutError:
            missing = [v.name for v in self.vehicles if v.cache.global_origin is None]
            why = f"origin = 'home' needs GPS_GLOBAL_ORIGIN; none from {missing}"
            raise MissionAbortError(MissionStatus.PREFLIGHT_FAILED, why) from None
        ref = self.vehicles[0].cache.global_origin
        assert ref is not None
        lat0, lon0, alt0 = ref.value
        anchor = self.loop.mappings[0]
        out = list(self.loop.mappings)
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
        self.loop.mappings = (out[0], out[1])

    def correct_start_heights(self) -> None:
        """Take each vehicle's height estimate error at its start off its origin: PX4 sets home where the vehicle
        stands when it boots and again when it arms (its start point, on the ground), from its estimate, and
        EKF2 starts 0.4-0.6 m off the truth there (-0.41 / -0.63 m on two SIH instances: docs/conformance.md).
        Two vehicles on one payload that trusted those heights flew 0.2 m apart from the targets' geometry and
        never settled. HOME_POSITION's local z is that error; it is also there for ``--resume`` (set at the
        arming before). Without a HOME_POSITION within 3 s the heights stay as estimated (one warning line)."""
        for v in self.vehicles:
            v.send_command(px4.Cmd.REQUEST_MESSAGE, (float(mavlink2.MAVLINK_MSG_ID_HOME_POSITION),))
        try:
            self.wait(lambda: all(v.cache.home_ned_m is not None for v in self.vehicles), 3.0, "HOME_POSITION")
        except WaitTimeoutError:
            missing = [v.name for v in self.vehicles if v.cache.home_ned_m is None]
            self.out.write(f"mavlift: warning: no HOME_POSITION from {missing}: start heights not corrected\n")
            return
        out = list(self.loop.mappings)
        for i, v in enumerate(self.vehicles):
            home = v.cache.home_ned_m
            assert home is not None
            dz = float(home.value[2])  # local z of home, NED (down): the estimate's error where it stood
            if abs(dz) >= 0.005:
                out[i] = dataclasses.replace(out[i], origin_z_m=out[i].origin_z_m + dz)
                self.out.write(f"mavlift: {v.name}: home at local z {dz:+.3f} m: heights corrected by it\n")
        self.loop.mappings = (out[0], out[1])

    def arm_and_offboard(self) -> None:
        """Stream first, then arm both and switch both to OFFBOARD at once.

        PX4 wants the stream live before OFFBOARD (px4-facts §2.1); arming last keeps the time a vehicle sits
        armed on the ground short (PX4 disarms an armed vehicle that does not take off: COM_DISARM_PRFLT).
        The stream is timed in vehicle time, so a sped-up emulator does not stretch it.
        """
        m = self.m
        loop = self.loop
        if self.resume:
            self.take_over_in_hold()
        loop.phase = Phase.STREAM
        loop.streamer.active = True
        self.wait_vehicle_s(m.stream_before_offboard_s, "setpoint stream")
        if not self.resume:  # resumed vehicles are armed (check_armed_state)
            try:
                self.act(self.vehicles, actions.ARM, done=shows)
            except CommandError as exc:
                raise MissionAbortError(MissionStatus.ARM_REJECTED, str(exc)) from None
        off = px4.Px4Mode.OFFBOARD
        pending = list(self.vehicles)
        for attempt in (1, 2):
            try:
                self.act(pending, actions.OFFBOARD, done=lambda v: shows(v, off))
                refused = self.offboard_verdict()
            except CommandError as exc:
                # PX4's second ACK of the switch, TEMPORARILY_REJECTED, may be the one the command saw: a refusal
                # like any other here (retried once); any other answer is final.
                if exc.result is not ActionResult.TEMPORARILY_REJECTED:
                    raise MissionAbortError(MissionStatus.OFFBOARD_REJECTED, str(exc)) from None
                refused = [str(exc)]
            if not refused:
                break
            # PX4 refuses (its second ACK) or ACKs a switch it cannot make and stays where it was
            # (docs/conformance.md): most often the stream it saw was older than COM_OF_LOSS_T when the switch came
            # (a bridge starved of CPU on a loaded companion computer). Stream again and ask once more; a second
            # refusal is final.
            # Armed by its HEARTBEAT or by the ACK of this mission's arm: PX4 shows the arming at its next 1 Hz tick.
            pending = [v for v in self.vehicles if maybe_armed(v) and not shows(v, off)]
            if attempt == 2 or not pending:
                raise MissionAbortError(MissionStatus.OFFBOARD_REJECTED,
                                        "; ".join(refused) + (" (after a retry)" * (attempt == 2)))  # fmt: skip
            self.out.write(f"mavlift: OFFBOARD not entered ({'; '.join(refused)}): streaming "
                           f"{m.stream_before_offboard_s:g} s again, then one more try\n")  # fmt: skip
            self.wait_vehicle_s(m.stream_before_offboard_s, "setpoint stream")
        if m.tension_up:  # its own budget ends it (LOAD_NOT_FOUND); the wall-clock bound is a backstop only
            loop.start_tension()
            self.wait(lambda: loop.tension_done, 10 * m.tension_timeout_s + 60.0, "tension-up")
        loop.start_flight()

    def offboard_verdict(self) -> list[str]:
        """After the switch's ACKs: the vehicles not flying OFFBOARD, with why (empty: both are).

        An ACK is not the state: believe the HEARTBEATs. PX4 shows the mode at its next 1 Hz tick, so the verdict
        waits for two HEARTBEATs of each vehicle after the ACKs, at most ``OFFBOARD_VERDICT_MAX_S`` of vehicle time
        (a lockstep emulator held by a loaded machine ticks late, and 2 s of wall time once ended a good switch).
        PX4 ACKs a mode change twice, ACCEPTED and then the outcome: a refusal ends the wait."""
        last = {v.index: v.cache.heartbeat for v in self.vehicles}
        ticks = dict.fromkeys(last, 0)

        def decided() -> bool:
            for v in self.vehicles:
                if v.cache.heartbeat is not last[v.index]:
                    last[v.index] = v.cache.heartbeat
                    ticks[v.index] += 1
            return not self.not_flying() or bool(self.mode_refused()) or min(ticks.values()) >= 2

        with contextlib.suppress(WaitTimeoutError):  # HEARTBEATs stopped: the verdict says what the last showed
            self.wait_vehicle_s(OFFBOARD_VERDICT_MAX_S, "both vehicles armed in OFFBOARD", until=decided)
        refused = self.mode_refused()
        if refused:
            return refused
        if self.not_flying():
            # A switch that is ACKed but not made: the vehicle stays where it was.
            return [f"OFFBOARD not entered within two HEARTBEATs: {'; '.join(self.not_flying())}"]
        return []

    def take_over_in_hold(self) -> None:
        """Resume: put each vehicle in Hold first. A user mode change ends a pending offboard-loss failsafe
        (PX4 failsafe.cpp: the user takes over); left pending, the first setpoint would clear it and fly
        OFFBOARD at once, without the > 1 s stream PX4 asks for. Hold also stops a landing in progress."""
        self.loop.phase = Phase.TAKEOVER
        for v in self.vehicles:
            try:
                self.act([v], actions.set_mode(px4.Px4Mode.AUTO_LOITER, "set mode Hold"))
            except CommandError as exc:
                raise MissionAbortError(MissionStatus.OFFBOARD_REJECTED, f"--resume: {exc}") from None

    def mode_refused(self) -> list[str]:
        """Vehicles whose latest DO_SET_MODE ACK refused the switch (PX4's second ACK), with their last texts."""
        out = []
        for v in self.vehicles:
            a = v.acks.get(int(px4.Cmd.DO_SET_MODE))
            if a is not None and a.result != px4.Result.ACCEPTED:
                out.append(str(CommandError(v, "set mode OFFBOARD", ActionResult.of(a.result), result_name(a.result))))
        return out

    def not_flying(self) -> list[str]:
        """Vehicles whose latest HEARTBEAT is not 'armed in OFFBOARD', with what it says instead."""
        return not_flying([(v.name, None if v.cache.heartbeat is None else v.cache.heartbeat.value)
                           for v in self.vehicles])  # fmt: skip

    def fly(self) -> None:
        """Until settled at the targets (the loop judges the flight: a verdict ends it)."""
        self.wait(lambda: self.loop.settled, self.m.timeout_s * 10 + 60, "settling")

    def set_down(self) -> None:
        """Lower the payload to the ground, see the cables slack, move the vehicles apart (the loop judges it)."""
        self.loop.start_set_down()
        self.wait(lambda: self.loop.set_down_done, 10 * self.m.set_down_timeout_s + 60.0, "set-down")

    # --- ending the flight (no verdicts: these run to their end) ---------------------------------------------

    def land_all(self, *, timeout_s: float | None = None) -> list[str]:
        """NAV_LAND to every reachable vehicle (leaving OFFBOARD), then wait for touchdown and disarm."""
        self.loop.phase = Phase.LAND  # first: leaving OFFBOARD is now intended, not a fault for the loop
        problems = self.leave_offboard(px4.Px4Mode.AUTO_LAND)
        limit = self.m.land_timeout_s if timeout_s is None else timeout_s
        loop = self.loop

        def down() -> bool:
            if loop.interrupts >= 2:
                return True
            return all(v.cache.heartbeat is not None and not v.cache.heartbeat.value.armed for v in self.vehicles
                       if v.name not in problems)  # fmt: skip

        try:
            self.fleet.wait_until(down, limit, "landing")
        except WaitTimeoutError:
            problems.append(f"not landed and disarmed within {limit:g} s")
        if loop.interrupts >= 2:
            self.kill_all()
        return problems

    def leave_offboard(self, mode: px4.Px4Mode) -> list[str]:
        """Switch every vehicle to ``mode`` while still streaming; stop the stream once all have answered."""
        failed = []
        for v in self.vehicles:
            try:
                action = actions.LAND if mode is px4.Px4Mode.AUTO_LAND else actions.set_mode(mode)
                self.fleet.act([v], action, done=lambda _v, v=v: shows(v, mode, armed=None))
            except (CommandError, MissionAbortError) as exc:
                failed.append(v.name)
                self.out.write(f"mavlift: warning: {exc}\n")
        self.loop.streamer.active = False
        return failed

    def hold_all(self) -> list[str]:
        """The failsafe in Hold: every vehicle out of OFFBOARD into AUTO.LOITER, where it stays."""
        self.loop.phase = Phase.HOLD
        return self.leave_offboard(px4.Px4Mode.AUTO_LOITER)

    def kill_all(self) -> None:
        self.killed = True
        self.loop.phase = Phase.KILL
        self.out.write("mavlift: second interrupt: KILL, forced disarm of every vehicle\n")
        for v in self.vehicles:
            try:  # short: a kill that waits is no kill; but its ACK says whether the motors stopped
                self.fleet.act([v], actions.KILL, timeout_s=0.2, retries=5)
            except CommandError as exc:
                self.out.write(f"mavlift: warning: {exc}\n")

        # The motors stopped at the ACK; PX4 shows it at its next 1 Hz HEARTBEAT. Wait for that (2 s at most) so
        # the log and the report end on the vehicles' own word, not on the armed state before the kill.
        def shown() -> bool:
            return all(v.cache.heartbeat is not None and not v.cache.heartbeat.value.armed for v in self.vehicles)

        try:
            self.fleet.wait_until(shown, 2.0, "disarmed HEARTBEATs after the kill")
        except WaitTimeoutError:
            still = [v.name for v in self.vehicles if v.cache.heartbeat is None or v.cache.heartbeat.value.armed]
            self.out.write(f"mavlift: warning: {'; '.join(still)}: HEARTBEAT still armed 2 s after the kill\n")

    def disarm_on_ground(self) -> list[str]:
        """Nothing took off: leave OFFBOARD if any got there, then disarm each armed vehicle (land it if the
        autopilot refuses, e.g. because it already left the ground)."""
        self.loop.phase = Phase.DISARM
        any_offboard = any(shows(v, px4.Px4Mode.OFFBOARD, armed=None) for v in self.vehicles)
        problems = self.leave_offboard(px4.Px4Mode.AUTO_LOITER) if any_offboard else []
        self.loop.streamer.active = False
        landing = []
        for v in self.vehicles:
            if not maybe_armed(v):
                continue
            try:
                self.fleet.act([v], actions.DISARM)
            except CommandError:
                # Refused: it already left the ground (in OFFBOARD before the other vehicle refused). Land it.
                try:
                    self.fleet.act([v], actions.LAND)
                    landing.append(v)
                except CommandError as exc:
                    problems.append(str(exc))
        if landing:
            limit = self.m.land_timeout_s

            def down() -> bool:
                return all(v.cache.heartbeat is not None and not v.cache.heartbeat.value.armed for v in landing)

            try:
                self.fleet.wait_until(down, limit, "landing")
            except WaitTimeoutError:
                problems.append(f"not landed and disarmed within {limit:g} s")
        return problems

    def print_dry_run(self, n: int = 5) -> None:
        """Compute setpoints from live telemetry and print them; nothing is armed and nothing is sent."""
        printed = 0
        loop = self.loop
        loop.phase = Phase.DRY_RUN

        def collect() -> bool:
            nonlocal printed
            if loop.last_step is not None and loop.steps > printed:
                sp1, sp2 = loop.last_step.setpoints
                self.out.write(
                    f"setpoint {printed + 1}: UAV1 q={np.round(sp1.q, 4).tolist()} thrust={sp1.thrust_norm:.3f} | "
                    f"UAV2 q={np.round(sp2.q, 4).tolist()} thrust={sp2.thrust_norm:.3f}\n"
                )
                printed = loop.steps
            return printed >= n

        self.wait(collect, 5.0, "telemetry for the dry run")
