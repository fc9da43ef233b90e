"""Lockstep gates (docs/emulator.md "Time"): the physics may not pass the instant of a position estimate that
reached a vehicle's API link until the vehicle's offboard controller has answered it with a setpoint stamped
at least that late; pipelined (the default), the answer is due one position-stream period later and takes
effect then, so physics and controller run in parallel and the run stays deterministic.

Only vehicles armed in OFFBOARD are waited for; one that leaves a gate unanswered for
``lockstep_timeout_s`` of wall time is released (runs free) until its next valid setpoint.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

from mavlift.link.px4 import Px4Mode
from sim_plant.clock import ClockMode, ClockSettings
from sim_plant.telemetry import GATE_STREAM

if TYPE_CHECKING:
    from sim_plant.autopilot import Autopilot
    from sim_plant.links import Link

log = logging.getLogger("sim_plant")
_EPS_T = 1e-9


class Lockstep:
    """Per vehicle, the gates still waiting for an answer: [state time delivered [ms], emulator time the physics
    may not pass without the answer [s], wall time it began waiting [s]]; and whether it was released."""

    def __init__(self, clock: ClockSettings, autopilots: Sequence[Autopilot], counters: Counter[str],
                 now: Callable[[], float]) -> None:  # fmt: skip
        self.enabled = clock.mode is ClockMode.LOCKSTEP
        self.pipeline = clock.lockstep_pipeline
        self.timeout_s = clock.lockstep_timeout_s
        self.busy_poll_s = clock.lockstep_busy_poll_s
        self._clock = clock
        self._autopilots = autopilots
        self._counters = counters
        self._now = now
        self.gates: list[list[list[float]]] = [[], []]
        self.released = [False, False]
        self._gate_key = [-1, -1]  # per vehicle, the newest state time [ms] that opened a gate
        self._was_gated = [False, False]

    def gated(self, i: int) -> bool:
        """Whether lockstep must wait for vehicle i: armed, flying OFFBOARD, not released after a timeout."""
        ap = self._autopilots[i]
        return ap.armed and ap.nav_mode is Px4Mode.OFFBOARD and not self.released[i]

    def free_run_speed(self) -> float:
        """The pace between gates [x real time]: ``land_speed`` while every armed vehicle lands (AUTO.LAND), when
        no stream a client keeps up is at stake; else ``free_speed``, slow enough for a client's wall-clock logic
        (its ACK timeouts, and the setpoint stream between arming and OFFBOARD, which COM_OF_LOSS_T judges in
        emulator time)."""
        armed = [ap for ap in self._autopilots if ap.armed]
        landing = bool(armed) and all(ap.nav_mode is Px4Mode.AUTO_LAND for ap in armed)
        return self._clock.land_speed if landing else self._clock.free_speed

    def any_gated(self) -> bool:
        return self.enabled and (self.gated(0) or self.gated(1))

    def gate_due(self, i: int, t: float) -> bool:
        """Vehicle i's oldest open gate must be answered before the physics passes ``t``."""
        gates = self.gates[i]
        return bool(gates) and gates[0][1] <= t + _EPS_T

    def holding(self, i: int, t: float) -> bool:
        """Pipelined lockstep: vehicle i's API link holds the state of ``t`` until the controller has answered
        the previous state (due now), so it sees one new state per answer, never two at once, whatever the
        relative speed of the two processes."""
        return self.gate_due(i, t) and self.gated(i)

    def open_gate(self, i: int, link: Link, key_ms: int, t: float) -> None:
        """A state datagram reached vehicle i's API link: its answer is due before the physics passes ``t``
        (no pipeline) or ``t`` plus one period of the position stream (pipeline: the answer is applied then,
        whenever it arrives, so the run stays deterministic)."""
        if not self.enabled:
            return
        if key_ms <= self._gate_key[i]:
            # A state no newer than one already delivered (a duplicate, a late reordered copy, a frozen
            # sample): the controller has nothing new to answer.
            return
        self._gate_key[i] = key_ms
        gates = self.gates[i]
        if not self.gated(i):
            gates.clear()  # nothing waits while the vehicle runs free: keep only the newest
        delay = 0.0
        if self.pipeline:
            st = link.streams.get(GATE_STREAM)
            delay = st.interval if st is not None and 0.0 < st.interval < 1.0 else 0.0
        gates.append([float(key_ms), t + delay, self._now()])

    def credit(self, i: int, stamp_ms: int) -> float:
        """Close every gate of vehicle i that a setpoint stamped ``stamp_ms`` answers; returns the emulator
        time the setpoint takes effect (the newest answered gate's due time; -inf if it answers none)."""
        self.released[i] = False
        gates = self.gates[i]
        due = -math.inf
        while gates and stamp_ms >= gates[0][0]:
            due = gates.pop(0)[1]
        return due

    def running_free(self) -> float:
        """The loop steps without waiting: no vehicle is gated now. Returns the pace [x real time]: the run's
        speed, or in lockstep ``free_run_speed``."""
        self._was_gated = [False, False]
        return self.free_run_speed() if self.enabled else self._clock.paced_speed

    def wait(self, t: float, poll: Callable[[float, float], None], should_stop: Callable[[], bool]) -> None:
        """Handle input (``poll(timeout, busy_s)``) until no gated vehicle's gate is due at ``t``, releasing
        the vehicles whose gate times out."""
        timeout = self.timeout_s
        while True:
            now = self._now()
            waiting = []
            for i in range(2):
                g = self.gated(i)
                if g and not self._was_gated[i]:
                    for gate in self.gates[i]:
                        gate[2] = now  # a gate opened before gating began waits from now
                self._was_gated[i] = g
                if g and self.gate_due(i, t):
                    waiting.append(i)
            if not waiting:
                return
            for i in waiting:
                oldest = self.gates[i][0]
                if now - oldest[2] > timeout:
                    self.released[i] = True
                    self.gates[i].clear()
                    self._counters["lockstep_timeouts"] += 1
                    log.warning("vehicle %d: no setpoint answered telemetry t=%d ms within %.2f s wall; running free "
                                "until its next setpoint", i, oldest[0], timeout)  # fmt: skip
            # The answer usually comes within a fraction of a millisecond: looking for it without sleeping first
            # spares the 30-60 us a wake-up costs, at every gate (mavlift.link.busy).
            poll(0.02, self.busy_poll_s)
            if should_stop():
                return
