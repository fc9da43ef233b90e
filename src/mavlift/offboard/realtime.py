"""Real-time scheduling of the control loop (``mission.rt_priority``).

An autopilot's own threads run at real-time priorities: PX4 SITL started by root runs every work queue, its
simulator and its MAVLink threads as SCHED_FIFO 40-99. A bridge at the normal policy (SCHED_OTHER) is preempted
by each of their wake-ups, and on a 2-core machine running two PX4 instances that is most of the loop latency's
tail (docs/offboard.md, "Latency on PX4"). On a companion computer the same holds for whatever else runs there.

``rt_priority = N`` (1-99) runs the control loop's thread as SCHED_FIFO N for the mission, and back at its old
policy afterwards. Only that thread: the scheduling class is per thread on Linux, and SCHED_RESET_ON_FORK keeps
every thread and process it starts (an emulator, PX4 SITL) at the normal policy. It needs CAP_SYS_NICE or an
RLIMIT_RTPRIO of at least N (``ulimit -r N``); where the system refuses, the mission flies at the normal policy and
says so.
The loop sleeps in ``select`` when no datagram is due (after at most ``busy_poll_us`` of looking), so a FIFO
bridge leaves the CPU to others between steps.
"""

from __future__ import annotations

import contextlib
import os
from types import TracebackType

#: Above PX4's MAVLink threads (50) and navigator (55), below its work queues, simulator and commander (74-99).
SUGGESTED_PRIORITY = 60


class RealtimeScheduling:
    """``with RealtimeScheduling(n) as rt:`` runs the calling thread as SCHED_FIFO n inside the block (n = 0: no
    change). ``rt.granted``: whether it does; ``rt.refusal``: the one-line reason when it was asked and refused."""

    def __init__(self, priority: int) -> None:
        if isinstance(priority, bool) or not isinstance(priority, int) or not 0 <= priority <= 99:
            raise ValueError(f"rt_priority: must be an integer in 0..99, got {priority!r}")
        self.priority = priority
        self.granted = False
        self.refusal: str | None = None
        self._old: tuple[int, os.sched_param] | None = None

    def __enter__(self) -> RealtimeScheduling:
        if self.priority == 0:
            return self
        if not hasattr(os, "sched_setscheduler"):
            self.refusal = f"rt_priority = {self.priority}: this system has no SCHED_FIFO; flying at normal priority"
            return self
        try:
            old = (os.sched_getscheduler(0), os.sched_getparam(0))
            os.sched_setscheduler(0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, os.sched_param(self.priority))
        except OSError as exc:
            self.refusal = (f"rt_priority = {self.priority}: SCHED_FIFO refused ({exc.strerror or exc}: needs "
                            f"CAP_SYS_NICE or `ulimit -r {self.priority}`); flying at normal priority")  # fmt: skip
            return self
        self._old = old
        self.granted = True
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:  # fmt: skip
        if self._old is not None:
            policy, param = self._old
            with contextlib.suppress(OSError):  # dropping a real-time policy is always allowed
                os.sched_setscheduler(0, policy, param)
            self._old = None

    def describe(self) -> dict[str, object]:
        """For summary.json: what was asked and what the system granted."""
        return {"asked": self.priority, "granted": self.granted, "refusal": self.refusal}
