"""The conditions a speed figure was measured under: CPUs, load, busy polling on or off.

The same code measured on a busy 2-core machine took 7.2-7.8 s for 100 s of lockstep flight, 4.2-4.5 s on a
quiet one (issue 13), so every benchmark (``scripts/bench_*.py``) prints these with its figures, before and
after the run, and the figures in README and docs name them.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from mavlift.link.busy import BUSY_POLL_OK, cpus_available

#: A machine counts as busy when its 1-minute load average is above this share of its available CPUs.
BUSY_LOAD_PER_CPU = 0.5


@dataclass(frozen=True)
class Conditions:
    cpu_count: int  # CPUs of the machine
    cpus_available: int  # CPUs this process may run on
    load_avg: tuple[float, float, float]  # 1, 5, 15 min (nan where the OS has none)
    busy_poll_us: float | None  # the busy-poll budget in effect [us]: 0 = off, None = no sockets in this bench

    @property
    def busy(self) -> bool:
        return self.load_avg[0] > BUSY_LOAD_PER_CPU * self.cpus_available

    def describe(self) -> str:
        """One line, e.g. ``2 CPUs (2 available), load average 0.31/0.40/0.52 (quiet), busy polling on
        (300 us)``."""
        l1, l5, l15 = self.load_avg
        if self.busy_poll_us is None:
            poll = "busy polling n/a (no sockets)"
        elif self.busy_poll_us > 0:
            poll = f"busy polling on ({self.busy_poll_us:g} us)"
        else:
            poll = "busy polling off" + ("" if BUSY_POLL_OK else " (a single CPU)")
        quiet = "busy" if self.busy else "quiet"
        return (f"{self.cpu_count} CPUs ({self.cpus_available} available), load average {l1:.2f}/{l5:.2f}/{l15:.2f} "
                f"(1/5/15 min: {quiet}), {poll}")  # fmt: skip


def conditions(busy_poll_us: float | None = None) -> Conditions:
    """The machine now. ``busy_poll_us``: the budget the benchmark configures (mission.busy_poll_us and the
    emulator's clock.lockstep_busy_poll_us); it is off on a single CPU whatever is configured."""
    try:
        load = os.getloadavg()
    except (AttributeError, OSError):
        load = (float("nan"),) * 3
    effective = None if busy_poll_us is None else (busy_poll_us if BUSY_POLL_OK else 0.0)
    return Conditions(os.cpu_count() or 1, cpus_available(), (load[0], load[1], load[2]), effective)
