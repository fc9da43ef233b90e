"""Waiting for a datagram: look without sleeping for a moment, then sleep in ``select``.

A process asleep in ``select`` is woken 30-60 us after its datagram is in (scheduler wake-up, context
switch), and a lockstep round trip (the emulator sends a state, the bridge answers) pays that on both sides
at every control step: at 250 Hz with ~200 us of work a side, a third of the wall time. The answer usually
comes within a fraction of a millisecond, so both ends first poll with a zero timeout for a short budget
(``busy_s``) and only then block. Measured in ``scripts/bench_bridge.py`` (docs/offboard.md).

On a single CPU polling only keeps the peer from running, so it is off there (``BUSY_POLL_OK``).
"""

from __future__ import annotations

import os
import select
import time
from collections.abc import Sequence
from typing import Any


def cpus_available() -> int:
    """CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


#: Whether busy polling can pay here: only when the peer has a CPU of its own.
BUSY_POLL_OK = cpus_available() >= 2


def wait_readable(fds: Sequence[Any], timeout_s: float, busy_s: float = 0.0) -> list[Any]:
    """The members of ``fds`` (sockets or file descriptors) readable within ``timeout_s`` real seconds, looking
    without sleeping for the first ``busy_s`` of them (capped by ``timeout_s``; not on a single CPU).
    Raises what ``select.select`` raises."""
    if busy_s > 0.0 and BUSY_POLL_OK:
        r = poll_without_sleeping(fds, min(busy_s, timeout_s))
        if r:
            return r
    r, _, _ = select.select(fds, [], [], max(timeout_s, 0.0))
    return r


def poll_without_sleeping(fds: Sequence[Any], budget_s: float) -> list[Any]:
    """The members of ``fds`` found readable by zero-timeout selects repeated for up to ``budget_s`` real
    seconds ([] if none): the process never sleeps, so it takes a datagram the moment it is in."""
    until = time.perf_counter() + budget_s
    while True:
        r, _, _ = select.select(fds, [], [], 0.0)
        if r or time.perf_counter() >= until:
            return r
