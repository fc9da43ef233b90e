"""The mission's procedures from the arming on, each one step of the sequence: arm and OFFBOARD, take-over
(``--resume``), the flight and the set-down, land, hold, disarm on the ground, kill (``preflight``: the steps
before the arming; ``steps``: the waits they share).

A procedure waits through the fleet (every link pumped, the control loop ticking) and raises
``MissionAbortError`` when it cannot go on, or when the control loop has a verdict: the waits of the normal
sequence end on a verdict (``wait``, ``command_all``), and the procedure raises it, here, not from inside
the fleet. The procedures of the abort policy (land, hold, disarm, kill) wait without that, to the end.
"""

from __future__ import annotations

import contextlib
from typing import TextIO

from mavlift.link import px4
from mavlift.offboard import actions
from mavlift.offboard.actions import ActionResult, result_name
from mavlift.offboard.fleet import CommandError, Fleet, WaitTimeoutError
from mavlift.offboard.loop import ControlLoop
from mavlift.offboard.settings import MissionConfig
from mavlift.offboard.steps import Steps
from mavlift.offboard.telemetry import not_flying
from mavlift.offboard.vehicle import Vehicle
from mavlift.rules.status import MissionAbortError, MissionStatus, Phase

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


class Procedures(Steps):
    """The steps from the arming on: arm and OFFBOARD, the flight, the set-down, and the endings (land, hold,
    disarm on the ground, kill); ``preflight.Preflight`` has the steps before."""

    def __init__(self, cfg: MissionConfig, fleet: Fleet, loop: ControlLoop, *, out: TextIO, resume: bool) -> None:
        super().__init__(cfg, fleet, loop, out=out, resume=resume)
        self.killed = False

    # --- the sequence ------------------------------------------------------------------------------------------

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
