"""Both vehicles together: one pump for their links, waits on the injected clock, commands with ACKs.

A wait (for an ACK, a mode, a landing) keeps pumping *every* link and keeps calling ``on_tick`` (the
setpoint streamer while one is active), so waiting on one vehicle never starves the other or lets an
OFFBOARD stream lapse.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Sequence
from typing import Any, TextIO

from mavlift.errors import MavliftError
from mavlift.link import px4
from mavlift.link.busy import wait_readable
from mavlift.link.clock import Clock
from mavlift.offboard.actions import Action, ActionResult, CommandError, result_name
from mavlift.offboard.vehicle import Ack, Vehicle


class WaitTimeoutError(MavliftError, TimeoutError):
    """A wait for a condition ran out on the bridge clock."""


class Fleet:
    """The vehicles of one mission and the clock every timeout is measured on."""

    def __init__(self, vehicles: Sequence[Vehicle], clock: Clock, *, heartbeat_period_s: float = 1.0,
                 idle_wait_s: float = 0.002, log_flush_s: float = 0.05, busy_poll_s: float = 0.0) -> None:  # fmt: skip
        self.vehicles = list(vehicles)
        self.clock = clock
        self.heartbeat_period_s = heartbeat_period_s
        self.idle_wait_s = idle_wait_s
        #: The tlogs reach the OS at most this often (bridge clock) while a wait runs, and on close; a write per
        #: pass was a system call per control step. A killed bridge loses at most this much of the tlog's tail.
        self.log_flush_s = log_flush_s
        self._next_flush = -math.inf
        self.busy_poll_s = busy_poll_s  # see ``idle``; the mission sets it from mission.busy_poll_us
        self.on_tick: Callable[[], None] | None = None
        #: Called on every pass of every wait; may raise to end it (e.g. "the emulator process died").
        self.watchdogs: list[Callable[[], None]] = []
        self._next_heartbeat = -math.inf
        self.taken_in = 0  # messages taken in by pump(), so a wait can tell that a tick took some in itself

    def pump(self, ready: Sequence[Vehicle] | None = None) -> int:
        """Take in everything that has arrived on every link (or on the links of ``ready``: those ``idle``
        found readable); send the companion heartbeat when due."""
        n = 0
        for v in self.vehicles if ready is None else ready:
            # Stamped when this link is read, not when the pass began: the other link's messages may have
            # taken their time first (the loop's latency and the data ages start at the read).
            now = self.clock.now()
            for msg in v.link.poll():
                v.handle(msg, now)
                n += 1
        self.taken_in += n
        now = self.clock.now()
        if now >= self._next_heartbeat:
            for v in self.vehicles:
                v.send_heartbeat()
            self._next_heartbeat = now + self.heartbeat_period_s
        if self.on_tick is None:
            self.flush_logs(now)
        return n

    def flush_logs(self, now: float | None = None) -> None:
        """Hand every link's queued tlog records to the OS, in one write per file: always without ``now``,
        else when ``log_flush_s`` has passed since the last time."""
        if now is not None:
            if now < self._next_flush:
                return
            self._next_flush = now + self.log_flush_s
        for v in self.vehicles:
            v.link.flush_log()

    def idle(self) -> list[Vehicle] | None:
        """Wait until any link has data, at most ``idle_wait_s`` real seconds (only so loops do not spin).
        Returns the vehicles whose links are readable (None: could not tell, poll them all).

        For the first ``busy_poll_s`` real seconds it looks without sleeping (``link.busy``): a wake-up from
        select costs 30-60 us, on both sides of every lockstep round trip."""
        fds = [v.link.fileno() for v in self.vehicles]
        try:
            r = wait_readable(fds, self.idle_wait_s, self.busy_poll_s)
        except (OSError, ValueError):
            return None
        return [v for v, fd in zip(self.vehicles, fds, strict=True) if fd in r]

    def wait_until(self, predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
        """Pump (and tick) until ``predicate()``; raise WaitTimeoutError naming ``what`` after ``timeout_s``."""
        deadline = self.clock.now() + timeout_s
        ready: list[Vehicle] | None = None  # first pass: every link
        while True:
            self.pump(ready)
            for check in self.watchdogs:
                check()
            if predicate():
                return
            taken_in_tick = False
            if self.on_tick is not None:
                taken = self.taken_in
                self.on_tick()
                # After the tick, not in the pump: the step's setpoints go out before the log is written.
                self.flush_logs(self.clock.now())
                # The tick took messages in itself (a stale-data check confirms on fresh reads): they are no longer
                # on any socket, so a wait for a readable one would hold them up to ``idle_wait_s``; the next pass
                # comes at once (only while messages come: a tick that reads nothing does not spin).
                taken_in_tick = self.taken_in != taken
            if self.clock.now() >= deadline:
                raise WaitTimeoutError(f"{what}: no answer within {timeout_s:g} s")
            ready = None if taken_in_tick else self.idle()

    def command(self, v: Vehicle, cmd: int, params: tuple[float, ...] = (), *, label: str | None = None,
                timeout_s: float = 0.5, retries: int = 5, done: Callable[[], bool] | None = None,
                stop_if: Callable[[], bool] | None = None) -> None:  # fmt: skip
        """Send COMMAND_LONG and wait for its COMMAND_ACK; retry on silence (confirmation counts up).

        ``done``: the vehicle's own state already shows the command took effect (its HEARTBEAT says armed, or
        in the mode asked for). That counts as success when the ACK is lost: on a lossy link the command can
        get through while every ACK of it is dropped, and a retry then only adds an "already armed".

        Raises CommandError when the final verdict is not ACCEPTED (IN_PROGRESS is waited through) or when
        no ACK comes after ``retries`` sends and ``done`` does not hold.
        """
        self.command_all([v], cmd, params, label=label, timeout_s=timeout_s, retries=retries,
                         done=None if done is None else (lambda _v: done()), stop_if=stop_if)  # fmt: skip

    def act(self, vehicles: Sequence[Vehicle], action: Action, **kw: Any) -> None:
        """``action`` (``offboard.actions``) on every vehicle at once: ``command_all`` with its command, parameters
        and name. Raises CommandError (typed ``result``) for the first vehicle that refused or never answered."""
        self.command_all(vehicles, action.cmd, action.params, label=action.label, **kw)

    def command_all(self, vehicles: Sequence[Vehicle], cmd: int, params: tuple[float, ...] = (), *,
                    label: str | None = None, timeout_s: float = 0.5, retries: int = 5,
                    done: Callable[[Vehicle], bool] | None = None,
                    stop_if: Callable[[], bool] | None = None,
                    collect: dict[int, CommandError] | None = None) -> None:  # fmt: skip
        """``command`` to several vehicles at once: each try goes to every vehicle still unanswered before any
        answer is awaited, so a lost ACK of one vehicle does not hold back the others. Two vehicles sharing a
        payload switch to OFFBOARD together; one after the other, a lost ACK left the second on the ground
        for the 0.5 s retry (seconds of a lockstep emulator's time) while the first climbed. ``done(v)``: as
        in ``command``. Raises CommandError for the first vehicle (in order) that refused or never answered;
        a refusal is raised once every vehicle has answered or run out of tries.

        ``stop_if()``: the caller has a reason to stop that outranks the answers (the mission's safety verdict):
        once it holds, the command stops waiting and returns without a verdict of its own; the caller acts.
        ``collect``: filled with every vehicle's CommandError (by index) before the first is raised."""
        name = label or _cmd_name(cmd)
        pending = list(vehicles)
        for v in pending:
            v.acks.pop(int(cmd), None)
        failed: dict[int, CommandError] = {}
        for attempt in range(retries):
            sent_at = self.clock.now()
            for v in pending:
                v.send_command(cmd, params, confirmation=attempt)

            def final_ack(v: Vehicle, sent_at: float = sent_at) -> Ack | None:
                """This try's final answer (IN_PROGRESS is waited through), if it came."""
                a = v.acks.get(int(cmd))
                return a if a is not None and a.rx_s >= sent_at and a.result != px4.Result.IN_PROGRESS else None

            def answered(v: Vehicle) -> bool:
                return final_ack(v) is not None or (done is not None and done(v))

            def all_answered(waiting: list[Vehicle] = pending) -> bool:
                return all(answered(v) for v in waiting) or (stop_if is not None and stop_if())

            with contextlib.suppress(WaitTimeoutError):
                self.wait_until(all_answered, timeout_s, name)
            if stop_if is not None and stop_if():
                return
            still = []
            for v in pending:
                a = final_ack(v)
                if a is None:
                    if not (done is not None and done(v)):
                        still.append(v)
                    continue  # else no ACK, but ``done``: the vehicle's state shows it took effect
                if a.result != px4.Result.ACCEPTED:
                    failed[v.index] = CommandError(v, name, ActionResult.of(a.result), result_name(a.result))
            pending = still
            if not pending:
                break
        for v in pending:
            failed[v.index] = CommandError(v, name, ActionResult.NO_ANSWER,
                                           f"no COMMAND_ACK after {retries} tries of {timeout_s:g} s")  # fmt: skip
        if collect is not None:
            collect.update(failed)
        for v in vehicles:
            if v.index in failed:
                raise failed[v.index]


def wait_for_heartbeats(fleet: Fleet, timeout_s: float, out: TextIO, *, every_s: float = 2.0,
                        stop_if: Callable[[], bool] | None = None) -> list[Vehicle]:  # fmt: skip
    """Wait until every vehicle of ``fleet`` has sent a HEARTBEAT, at most ``timeout_s`` (bridge clock); every
    ``every_s`` say on ``out`` which vehicles it still waits for. Returns the vehicles that never answered
    (empty: all did); ``stop_if()`` ends the wait early (the caller knows why)."""
    t0 = fleet.clock.now()
    next_say = t0 + every_s

    def silent() -> list[Vehicle]:
        return [v for v in fleet.vehicles if v.cache.heartbeat is None]

    def done() -> bool:
        nonlocal next_say
        if not silent() or (stop_if is not None and stop_if()):
            return True
        now = fleet.clock.now()
        if now >= next_say:
            names = " and ".join(v.name for v in silent())
            out.write(f"mavlift: waiting for HEARTBEAT from {names}: {now - t0:.0f} s of {timeout_s:g}\n")
            out.flush()
            next_say = now + every_s
        return False

    with contextlib.suppress(WaitTimeoutError):
        fleet.wait_until(done, timeout_s, "HEARTBEAT")
    return silent()


def _cmd_name(cmd: int) -> str:
    try:
        return px4.Cmd(cmd).name
    except ValueError:
        return f"MAV_CMD {cmd}"
