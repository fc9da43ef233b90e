"""Faults the emulator can inject: packet loss per direction, one-way latency, a vehicle's telemetry
frozen, the swing sensor stopped. Set from the config at start and changed at run time through the
sim-control socket (``FaultState.apply``, docs/emulator.md).

Loss is decided per MAVLink packet with a seeded generator, so a lockstep run with faults is still
reproducible. Latency is in emulator time (a 50 ms latency is 50 ms of the vehicle's clock at any speed).
"""

from __future__ import annotations

import heapq
import random
from dataclasses import replace
from typing import Any, Generic, TypeVar

from sim_plant.config import FaultConfig, LinkFault

T = TypeVar("T")


class DelayLine(Generic[T]):
    """Items released in due-time order (FIFO among equal times) once emulator time reaches them."""

    def __init__(self) -> None:
        self._heap: list[tuple[float, int, T]] = []
        self._n = 0

    def push(self, due_s: float, item: T) -> None:
        heapq.heappush(self._heap, (due_s, self._n, item))
        self._n += 1

    def pop_due(self, now_s: float) -> list[T]:
        out = []
        while self._heap and self._heap[0][0] <= now_s + 1e-12:
            out.append(heapq.heappop(self._heap)[2])
        return out

    def next_due(self) -> float | None:
        return self._heap[0][0] if self._heap else None

    def __len__(self) -> int:
        return len(self._heap)


class FaultState:
    """The faults in force now (mutable: the control socket changes them)."""

    def __init__(self, cfg: FaultConfig) -> None:
        self.links: list[LinkFault] = list(cfg.links)
        self.freeze: list[bool] = list(cfg.freeze)
        self.freeze_mode = cfg.freeze_mode
        self.swing_stopped = cfg.swing_sensor_stopped
        self._rng = random.Random(cfg.seed)
        self.dropped_down = [0, 0]
        self.dropped_up = [0, 0]
        self.down_active = [False, False]
        self._refresh()

    def _refresh(self) -> None:
        # A flag per vehicle so the send path costs nothing while no downlink fault is set.
        self.down_active = [lf.loss_down > 0 or lf.latency_down_s > 0 for lf in self.links]

    def drop_down(self, i: int) -> bool:
        """Whether to drop one packet sent to vehicle i's clients (counted)."""
        p = self.links[i].loss_down
        if p > 0.0 and (p >= 1.0 or self._rng.random() < p):
            self.dropped_down[i] += 1
            return True
        return False

    def drop_up(self, i: int) -> bool:
        """Whether to drop one packet received from vehicle i's clients (counted)."""
        p = self.links[i].loss_up
        if p > 0.0 and (p >= 1.0 or self._rng.random() < p):
            self.dropped_up[i] += 1
            return True
        return False

    def latency_down(self, i: int) -> float:
        return self.links[i].latency_down_s

    def latency_up(self, i: int) -> float:
        return self.links[i].latency_up_s

    def apply(self, req: dict[str, Any]) -> dict[str, Any]:
        """Change faults from a control request; returns the resulting state. Raises ValueError on a bad one.

        Keys (all optional): ``vehicle`` (0, 1 or omitted for both) with ``loss_down``, ``loss_up``,
        ``latency_down_s``, ``latency_up_s``; ``freeze`` (bool, for ``vehicle``); ``freeze_mode``
        ("stale" or "silent"); ``swing_sensor_stopped`` (bool); ``clear`` (true: remove every fault).
        """
        known = {"cmd", "vehicle", "loss_down", "loss_up", "latency_down_s", "latency_up_s", "freeze",
                 "freeze_mode", "swing_sensor_stopped", "clear"}  # fmt: skip
        unknown = sorted(set(req) - known)
        if unknown:
            raise ValueError(f"unknown fault key {unknown[0]!r}")
        if req.get("clear"):
            self.links = [LinkFault(), LinkFault()]
            self.freeze = [False, False]
            self.swing_stopped = False
        v = req.get("vehicle")
        if v is not None and (isinstance(v, bool) or v not in (0, 1)):
            raise ValueError(f"vehicle must be 0 or 1, got {v!r}")
        targets = [0, 1] if v is None else [int(v)]
        link_keys = {k: req[k] for k in ("loss_down", "loss_up", "latency_down_s", "latency_up_s") if k in req}
        for key, val in link_keys.items():
            if isinstance(val, bool) or not isinstance(val, int | float):
                raise ValueError(f"{key} must be a number, got {val!r}")
        if link_keys:
            new = {i: replace(self.links[i], **{k: float(x) for k, x in link_keys.items()}) for i in targets}
            for i, lf in new.items():  # validated by LinkFault before any is applied
                self.links[i] = lf
        if "freeze" in req:
            if not isinstance(req["freeze"], bool):
                raise ValueError(f"freeze must be true or false, got {req['freeze']!r}")
            for i in targets:
                self.freeze[i] = req["freeze"]
        if "freeze_mode" in req:
            if req["freeze_mode"] not in ("stale", "silent"):
                raise ValueError(f"freeze_mode must be 'stale' or 'silent', got {req['freeze_mode']!r}")
            self.freeze_mode = req["freeze_mode"]
        if "swing_sensor_stopped" in req:
            if not isinstance(req["swing_sensor_stopped"], bool):
                raise ValueError("swing_sensor_stopped must be true or false")
            self.swing_stopped = req["swing_sensor_stopped"]
        self._refresh()
        return self.describe()

    def describe(self) -> dict[str, Any]:
        return {
            "links": [
                {"loss_down": lf.loss_down, "loss_up": lf.loss_up, "latency_down_s": lf.latency_down_s,
                 "latency_up_s": lf.latency_up_s}
                for lf in self.links
            ],
            "freeze": list(self.freeze),
            "freeze_mode": self.freeze_mode,
            "swing_sensor_stopped": self.swing_stopped,
            "dropped_down": list(self.dropped_down),
            "dropped_up": list(self.dropped_up),
        }  # fmt: skip
