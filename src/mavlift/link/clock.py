"""Clocks. Every timeout in the bridge is measured on an injected clock, never on a hidden ``time.time()``,
so the same code runs against real vehicles, a sped-up emulator or a lockstep one."""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    def now(self) -> float:
        """Seconds on this clock (monotonic)."""
        ...


class MonotonicClock:
    """Wall time (``time.monotonic``): for real vehicles and PX4 SITL in real time."""

    def now(self) -> float:
        return time.monotonic()


class ManualClock:
    """A clock that only moves when told to: for tests and for driving a loop in emulator time."""

    def __init__(self, start: float = 0.0) -> None:
        self._t = start

    def now(self) -> float:
        return self._t

    def advance(self, dt: float) -> None:
        if dt < 0:
            raise ValueError("ManualClock cannot go backwards")
        self._t += dt

    def set(self, t: float) -> None:
        if t < self._t:
            raise ValueError("ManualClock cannot go backwards")
        self._t = t
