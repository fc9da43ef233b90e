"""Claiming PX4 instance numbers on this host for a PX4 that a child process will start.

``free_instance_block`` answers "free right now". Two programs that each pick a block and hand it to a child
(``mavlift sweep``'s workers, each running ``mission run --px4-sitl --px4-instance K``) both pick the first
free one before either child has started PX4, and the second child's PX4 exits as "already running": a lost
attempt. ``claimed_block`` holds one host-wide claim lock from the pick until PX4 holds its own instance locks
(``Claim.wait_held``), so the next claimer's pick sees those instances taken. The claim is a lock, not a file's
contents: a claimer that dies releases it with its last descriptor.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

from mavlift.backends.px4_sitl import MAX_INSTANCES, PX4_LOCK_PREFIX, Px4BusyError, free_instance_block, lock_holder

#: The host-wide claim lock, beside PX4's own instance locks (``/tmp/px4_lock-<i>``).
CLAIM_LOCK = Path(f"{PX4_LOCK_PREFIX}-mavlift-claim")


@dataclass(frozen=True)
class Claim:
    """Instances ``first`` .. ``first + count - 1``, free when claimed."""

    first: int
    count: int

    def wait_held(self, alive: Callable[[], bool], timeout_s: float = 120.0) -> bool:
        """Wait until a PX4 holds every instance lock of the block (True), or until ``alive()`` is False (the
        child that was to start PX4 has exited) or ``timeout_s`` of wall time have passed (False)."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if all(lock_holder(i) is not None for i in range(self.first, self.first + self.count)):
                return True
            if not alive():
                return False
            time.sleep(0.05)
        return False


@contextlib.contextmanager
def claimed_block(count: int = 2, *, lo: int = 0, hi: int = MAX_INSTANCES, timeout_s: float = 300.0,
                  lock: Path = CLAIM_LOCK) -> Iterator[Claim]:  # fmt: skip
    """A free block of ``count`` instances in [lo, hi), claimed on this host for the ``with`` body: start PX4
    (or the child that starts it) there, then ``Claim.wait_held``. Other claimers wait (at most ``timeout_s``;
    then ``Px4BusyError``, as when no block is free)."""
    fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        end = time.monotonic() + timeout_s
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() >= end:
                    raise Px4BusyError(f"{lock}: held by another program for {timeout_s:g} s") from None
                time.sleep(0.05)
        yield Claim(free_instance_block(count, lo, hi), count)
    finally:
        os.close(fd)  # releases the claim
