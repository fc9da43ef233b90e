"""Time for the emulator: real time, ``--speed X`` and ``--lockstep``.

Emulator time is the plant's step count times its step (``Plant.t_s``): every timestamp on the wire
(time_boot_ms, time_usec) and every PX4-like timeout (COM_OF_LOSS_T, auto-disarm, stream intervals, fault
latencies) is in emulator time, so a sped-up or lockstepped run behaves like a real-time one, only faster.

``Pacer`` decides when, in wall time, an instant of emulator time is due. Real time is speed 1; ``--speed X``
runs X times faster; lockstep (``sim_plant.lockstep``) paces at ``free_speed`` while no vehicle is armed in
OFFBOARD (at ``land_speed`` while every armed vehicle is landing) and not at all while it waits for setpoints.
A pacer that falls behind by more than ``max_lag_s`` (the CPU cannot keep up) re-bases instead of bursting to
catch up, and counts the overrun.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum

from sim_plant.settings import ClockConfig


class ClockMode(Enum):
    REALTIME = "realtime"
    SPEED = "speed"
    LOCKSTEP = "lockstep"


@dataclass(frozen=True)
class ClockSettings:
    """How a run is paced. ``speed`` [x real time] applies to REALTIME (1) and SPEED; lockstep uses
    ``free_speed`` between gates (``land_speed`` while every armed vehicle lands) and ``lockstep_timeout_s``
    [wall s] per gate."""

    mode: ClockMode = ClockMode.REALTIME
    speed: float = 1.0
    free_speed: float = 4.0
    land_speed: float = 8.0
    lockstep_timeout_s: float = 0.5
    max_lag_s: float = 0.25
    lockstep_pipeline: bool = True
    lockstep_busy_poll_s: float = 300e-6

    def __post_init__(self) -> None:
        for name in ("speed", "free_speed", "land_speed", "lockstep_timeout_s", "max_lag_s"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"clock.{name}: must be a positive number, got {v!r}")
        bp = self.lockstep_busy_poll_s
        if not (isinstance(bp, int | float) and 0.0 <= bp <= 0.01):
            raise ValueError(f"clock.lockstep_busy_poll_us: must be in [0, 10000] us, got {bp * 1e6!r}")
        if self.mode is ClockMode.REALTIME and self.speed != 1.0:
            raise ValueError("clock: real time means speed 1")

    @classmethod
    def from_args(cls, speed: float | None, lockstep: bool, cfg: ClockConfig) -> ClockSettings:
        """From the command line (``--speed``/``--lockstep``, exclusive) and the config's [clock] table."""
        common = {
            "free_speed": cfg.free_speed,
            "land_speed": cfg.land_speed,
            "lockstep_timeout_s": cfg.lockstep_timeout_s,
            "max_lag_s": cfg.max_lag_s,
            "lockstep_pipeline": cfg.lockstep_pipeline,
            "lockstep_busy_poll_s": cfg.lockstep_busy_poll_us * 1e-6,
        }
        if lockstep:
            if speed is not None:
                raise ValueError("--speed and --lockstep exclude each other (lockstep free-runs at clock.free_speed)")
            return cls(mode=ClockMode.LOCKSTEP, **common)
        if speed is None or speed == 1.0:
            return cls(mode=ClockMode.REALTIME, **common)
        if not (math.isfinite(speed) and 0 < speed <= 1000):
            raise ValueError(f"--speed must be in (0, 1000], got {speed!r}")
        return cls(mode=ClockMode.SPEED, speed=speed, **common)

    @property
    def paced_speed(self) -> float:
        """Speed while pacing: the run's speed, or lockstep's free-run speed."""
        return self.free_speed if self.mode is ClockMode.LOCKSTEP else self.speed


class Pacer:
    """Wall-clock deadlines for emulator time at a speed factor.

    ``deadline(t)`` = wall time at which emulator time ``t`` [s] is due. ``rebase(t)`` makes "now" the
    moment of ``t`` (after a lockstep wait or an overrun). ``now`` is injectable for tests.
    """

    def __init__(self, speed: float, max_lag_s: float, now: Callable[[], float] = time.monotonic) -> None:
        self._now = now
        self.speed = speed
        self.max_lag_s = max_lag_s
        self._wall0 = now()
        self._t0 = 0.0
        self.overruns = 0
        self._start_wall = self._wall0

    def deadline(self, t_emu: float) -> float:
        return self._wall0 + (t_emu - self._t0) / self.speed

    def rebase(self, t_emu: float) -> None:
        self._wall0 = self._now()
        self._t0 = t_emu

    def set_speed(self, speed: float, t_emu: float) -> None:
        """Change the speed, continuing from emulator time ``t_emu`` now."""
        if speed != self.speed:
            self.speed = speed
            self.rebase(t_emu)

    def behind(self, t_emu: float) -> bool:
        """True (and re-based, counted) if ``t_emu`` should have happened more than max_lag_s ago."""
        if self._now() - self.deadline(t_emu) > self.max_lag_s:
            self.overruns += 1
            self.rebase(t_emu)
            return True
        return False

    def wall_elapsed(self) -> float:
        return self._now() - self._start_wall
