"""Faults the emulator can inject: per direction packet loss, one-way latency, jitter, duplicated and
reordered packets; a vehicle's telemetry frozen; the swing sensor stopped. Set from the config at start and
changed at run time through the sim-control socket (``FaultState.apply``, docs/emulator.md).

Every random draw comes from a generator seeded per vehicle and direction, so a lockstep run with faults is
reproducible (the downlink's draws do not depend on how many packets the client happened to send). Times
are emulator time (a 50 ms latency is 50 ms of the vehicle's clock at any speed).

Order: latency and jitter keep a link's packets in order (a packet never arrives before the one sent ahead
of it: a queue with a variable delay, as a radio link or a single network path behaves); only ``reorder``
lets later packets overtake one, by holding it back ``reorder_delay_s``. So each effect can be measured
alone.
"""

from __future__ import annotations

import heapq
import math
import random
from collections.abc import Hashable
from dataclasses import asdict, replace
from typing import Any, Generic, TypeVar

from sim_plant.settings import LINK_FAULT_KEYS, FaultConfig, LinkFault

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
        self.jitter_dist = cfg.jitter_dist
        self.reorder_delay_s = cfg.reorder_delay_s
        self.duplicate_delay_s = cfg.duplicate_delay_s
        # One generator per (vehicle, direction): down 0, 1 then up 0, 1.
        self._rngs = [random.Random(f"{cfg.seed}:{d}:{i}") for d in ("down", "up") for i in range(2)]
        self._fifo: dict[Hashable, float] = {}  # per queue: the latest due time of an in-order packet
        self.dropped_down = [0, 0]
        self.dropped_up = [0, 0]
        self.duplicated = {"down": [0, 0], "up": [0, 0]}
        self.reordered = {"down": [0, 0], "up": [0, 0]}
        self.down_active = [False, False]
        self.up_active = [False, False]
        self._refresh()

    def _refresh(self) -> None:
        # Flags per vehicle so the send and receive paths cost nothing while no fault is set.
        self.down_active = [any(lf.down()) for lf in self.links]
        self.up_active = [any(lf.up()) for lf in self.links]
        self._params = [lf.down() for lf in self.links] + [lf.up() for lf in self.links]

    def deliveries(self, i: int, up: bool, t: float, queue: Hashable) -> tuple[float, ...]:
        """When one packet sent at emulator time ``t`` on vehicle i's link (uplink if ``up``) arrives: ``()``
        if lost, two times if duplicated. ``queue`` names the in-order queue it travels in (downlink: one per
        link; uplink: one per vehicle, shared by its links): latency and jitter never let a packet pass one sent
        before it on the same queue."""
        k = i + 2 * up
        loss, lat, jit, dup, reo = self._params[k]
        rng = self._rngs[k]
        if loss > 0.0 and (loss >= 1.0 or rng.random() < loss):
            if up:
                self.dropped_up[i] += 1
            else:
                self.dropped_down[i] += 1
            return ()
        due = t + lat
        if jit > 0.0:
            due += rng.uniform(0.0, jit) if self.jitter_dist == "uniform" else abs(rng.gauss(0.0, jit))
        direction = "up" if up else "down"
        if reo > 0.0 and rng.random() < reo:
            due += self.reorder_delay_s  # held back, and not a bound on the packets behind it: they overtake
            self.reordered[direction][i] += 1
        else:
            due = max(due, self._fifo.get(queue, -math.inf))
            self._fifo[queue] = due
        if dup > 0.0 and rng.random() < dup:
            self.duplicated[direction][i] += 1
            return due, due + self.duplicate_delay_s
        return (due,)

    def apply(self, req: dict[str, Any]) -> dict[str, Any]:
        """Change faults from a control request; returns the resulting state. Raises ValueError on a bad one.

        Keys (all optional): ``vehicle`` (0, 1 or omitted for both) with any ``LinkFault`` field
        (``loss_down``, ``latency_up_s``, ``jitter_down_s``, ``duplicate_up``, ``reorder_down``, ...);
        ``freeze`` (bool, for ``vehicle``); ``freeze_mode`` ("stale" or "silent"); ``swing_sensor_stopped``
        (bool); ``jitter_dist`` ("uniform" or "gauss"); ``reorder_delay_s``, ``duplicate_delay_s``;
        ``clear`` (true: remove every fault).
        """
        known = {"cmd", "vehicle", *LINK_FAULT_KEYS, "freeze", "freeze_mode", "swing_sensor_stopped", "clear",
                 "jitter_dist", "reorder_delay_s", "duplicate_delay_s"}  # fmt: skip
        unknown = sorted(set(req) - known)
        if unknown:
            raise ValueError(f"unknown fault key {unknown[0]!r}")
        v = req.get("vehicle")
        if v is not None and (isinstance(v, bool) or v not in (0, 1)):
            raise ValueError(f"vehicle must be 0 or 1, got {v!r}")
        targets = [0, 1] if v is None else [int(v)]
        link_keys = {k: req[k] for k in LINK_FAULT_KEYS if k in req}
        for key, val in link_keys.items():
            if isinstance(val, bool) or not isinstance(val, int | float):
                raise ValueError(f"{key} must be a number, got {val!r}")
        if "freeze" in req and not isinstance(req["freeze"], bool):
            raise ValueError(f"freeze must be true or false, got {req['freeze']!r}")
        if "freeze_mode" in req and req["freeze_mode"] not in ("stale", "silent"):
            raise ValueError(f"freeze_mode must be 'stale' or 'silent', got {req['freeze_mode']!r}")
        if "swing_sensor_stopped" in req and not isinstance(req["swing_sensor_stopped"], bool):
            raise ValueError("swing_sensor_stopped must be true or false")
        if "jitter_dist" in req and req["jitter_dist"] not in ("uniform", "gauss"):
            raise ValueError(f"jitter_dist must be 'uniform' or 'gauss', got {req['jitter_dist']!r}")
        for key in ("reorder_delay_s", "duplicate_delay_s"):
            if key in req:
                val = req[key]
                if isinstance(val, bool) or not isinstance(val, int | float) or not 0.0 <= val <= 10.0:
                    raise ValueError(f"{key} must be a number in [0, 10] s, got {val!r}")
        # Everything validated: now apply, so a bad request changes nothing.
        base = [LinkFault(), LinkFault()] if req.get("clear") else self.links
        new = {i: replace(base[i], **{k: float(x) for k, x in link_keys.items()}) for i in range(2)}
        new = {i: (lf if i in targets else base[i]) for i, lf in new.items()}  # LinkFault validated each
        if req.get("clear"):
            self.freeze = [False, False]
            self.swing_stopped = False
        self.links = [new[0], new[1]]
        if "freeze" in req:
            for i in targets:
                self.freeze[i] = req["freeze"]
        if "freeze_mode" in req:
            self.freeze_mode = req["freeze_mode"]
        if "swing_sensor_stopped" in req:
            self.swing_stopped = req["swing_sensor_stopped"]
        if "jitter_dist" in req:
            self.jitter_dist = req["jitter_dist"]
        if "reorder_delay_s" in req:
            self.reorder_delay_s = float(req["reorder_delay_s"])
        if "duplicate_delay_s" in req:
            self.duplicate_delay_s = float(req["duplicate_delay_s"])
        self._refresh()
        return self.describe()

    def describe(self) -> dict[str, Any]:
        return {
            "links": [asdict(lf) for lf in self.links],
            "freeze": list(self.freeze),
            "freeze_mode": self.freeze_mode,
            "swing_sensor_stopped": self.swing_stopped,
            "jitter_dist": self.jitter_dist,
            "reorder_delay_s": self.reorder_delay_s,
            "duplicate_delay_s": self.duplicate_delay_s,
            "dropped_down": list(self.dropped_down),
            "dropped_up": list(self.dropped_up),
            "duplicated": {k: list(v) for k, v in self.duplicated.items()},
            "reordered": {k: list(v) for k, v in self.reordered.items()},
        }
