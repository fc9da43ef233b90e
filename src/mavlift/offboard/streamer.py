"""The setpoint stream: both vehicles' SET_ATTITUDE_TARGET, sent together, and the repeat that keeps an
OFFBOARD stream alive through a gap in telemetry (or while the vehicles are taken out of OFFBOARD)."""

from __future__ import annotations

import math
from collections.abc import Sequence

from mavlift.link.clock import Clock
from mavlift.offboard.step import OUT
from mavlift.offboard.vehicle import Vehicle


class SetpointStreamer:
    """Sends a step's output vector (``step.OUT`` layout) to vehicle 1 and 2; ``active`` while streaming."""

    def __init__(self, vehicles: Sequence[Vehicle], clock: Clock) -> None:
        self.vehicles = list(vehicles)
        self.clock = clock
        self.active = False
        self.last_send_s = -math.inf  # bridge clock
        self.last_out: list[float] | None = None  # what was sent last (a repeat sends it again)
        self.resends = 0  # repeats through telemetry gaps in flight (not the keep-alive while aborting)

    def send(self, out: list[float]) -> None:
        """Both setpoints, stamped with the newest vehicle timestamp seen (time_boot_ms).

        The stamp is the vehicles' own time (docs/emulator.md, lockstep), not the bridge-clock vehicle time,
        which is monotonic time and leaves uint32 ms after 49.7 days of host uptime; round(), not int():
        ms / 1e3 * 1e3 can land just below the integer. A repeat (a gap in telemetry, or the stream kept
        alive while aborting) carries the newest stamp too: it is the bridge's answer to everything it has
        seen, "keep this setpoint". With the stamp of its first sending, a lockstep emulator waited for an
        answer that never came, and held the ACKs of the abort's mode commands with it."""
        tb = round(max(v.cache.vehicle_time_s or 0.0 for v in self.vehicles) * 1e3)
        v1, v2 = self.vehicles
        v1.send_attitude_target(out[OUT.Q1 : OUT.Q1_END], out[OUT.THR1], tb)
        v2.send_attitude_target(out[OUT.Q2 : OUT.Q2_END], out[OUT.THR2], tb)
        self.last_out = out
        self.last_send_s = self.clock.now()

    def repeat_if_due(self, now_s: float, period_s: float, *, count: bool) -> None:
        """Send the last setpoint again if nothing went out for ``period_s`` (``count``: a flight resend)."""
        if self.active and self.last_out is not None and now_s - self.last_send_s > period_s:
            self.send(self.last_out)
            self.resends += count
