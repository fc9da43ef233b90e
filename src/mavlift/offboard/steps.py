"""What every step of a mission shares (``Steps``): its configuration, the fleet and the control loop, and the
waits that end on the loop's verdict and raise it (``wait``, ``wait_vehicle_s``, ``act``, ``command_all``).

``preflight.Preflight`` (connect, checks, origins, the dry run) and ``procedures.Procedures`` (arm and OFFBOARD,
the flight, the landing, hold, kill) are built on it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TextIO

from mavlift.offboard import actions
from mavlift.offboard.fleet import Fleet
from mavlift.offboard.loop import ControlLoop
from mavlift.offboard.settings import MissionConfig
from mavlift.offboard.vehicle import Vehicle


class Steps:
    """Steps of one mission on ``fleet``, driven by ``Mission.run``; ``loop`` ticks through their waits."""

    def __init__(self, cfg: MissionConfig, fleet: Fleet, loop: ControlLoop, *, out: TextIO, resume: bool) -> None:
        self.cfg = cfg
        self.m = cfg.mission
        self.fleet = fleet
        self.loop = loop
        self.out = out
        self.resume = resume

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
