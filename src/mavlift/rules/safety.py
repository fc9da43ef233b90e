"""The mission's safety rules as pure functions and two small trackers: each returns a ``Verdict`` or None.

Nothing here reads a socket or a clock: the control loop hands in ages, positions and flags it has, and the
same rules judge an offline run (``judge_run``), so a simulation can say where the bridge would have stopped.
The rules on what a vehicle's HEARTBEAT says (``offboard.telemetry.offboard_verdict``) sit with the telemetry
they read.
Stopping rules in RotorPy's shape (``simulate.py``: ``safety_exit``, ``time_exit``).

Positions are the paper's plane (Y horizontal, Z up) [m]; ``x`` is the state vector's leading
``[y1, z1, y2, z2, ...]``; angles in radians unless the name says deg.
"""

from __future__ import annotations

import collections
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mavlift.model.dynamics import payload_height_m
from mavlift.model.params import PlantParams
from mavlift.rules.settings import MissionSettings
from mavlift.rules.status import MissionStatus, Verdict

#: Per UAV, ((y_low, y_high), (z_low, z_high)) [m] spanned by where it was at the switch to OFFBOARD and its target.
Box = tuple[tuple[tuple[float, float], tuple[float, float]], ...]


def link_verdict(name: str, age_s: float, silent_s: float, stale_s: float, timeout_wall_s: float) -> Verdict | None:
    """LINK_LOST when a vehicle's position is older than ``stale_s`` (vehicle time) or its link has been silent
    for ``timeout_wall_s`` (real seconds: a dead emulator stops vehicle time too)."""
    if age_s > stale_s:
        return Verdict(MissionStatus.LINK_LOST, f"{name}: position telemetry {age_s:.2f} s old in vehicle time")
    if silent_s > timeout_wall_s:
        return Verdict(MissionStatus.LINK_LOST, f"{name}: position telemetry silent for {silent_s:.1f} s")
    return None


def swing_verdict(theta_rad: Sequence[float], age_s: float, stale_s: float, limit_deg: float) -> Verdict | None:
    """SWING_LOST when the estimate is older than ``stale_s``; SWING_LIMIT when any |theta_i| exceeds the limit."""
    if age_s > stale_s:
        return Verdict(MissionStatus.SWING_LOST, f"swing estimate {age_s:.2f} s old")
    th = [abs(math.degrees(a)) for a in theta_rad]
    if max(th) > limit_deg:
        shown = ", ".join(f"{a:.1f}" for a in th)
        return Verdict(MissionStatus.SWING_LIMIT, f"swing ({shown}) deg beyond {limit_deg:g} deg")
    return None


def fence_verdict(x: Sequence[float], fence_y_m: tuple[float, float], fence_z_m: tuple[float, float],
                  box: Box | None = None, corridor_m: float = math.inf) -> Verdict | None:  # fmt: skip
    """GEOFENCE when a UAV leaves the fence, or (in flight, ``box`` given) strays more than ``corridor_m``
    outside the box from its start to its target (a run-away is stopped early)."""
    (ylo, yhi), (zlo, zhi) = fence_y_m, fence_z_m
    for i in (0, 1):
        y, z = x[2 * i], x[2 * i + 1]
        if not (ylo <= y <= yhi and zlo <= z <= zhi):
            return Verdict(MissionStatus.GEOFENCE, f"UAV {i + 1} at ({y:.2f}, {z:.2f}) left the fence")
        if box is not None:
            (cylo, cyhi), (czlo, czhi) = box[i]
            out = max(cylo - y, y - cyhi, czlo - z, z - czhi)
            if out > corridor_m:
                why = (f"UAV {i + 1} at ({y:.2f}, {z:.2f}) is {out:.1f} m outside the box from its start "
                       f"to its target (corridor_m = {corridor_m:g})")  # fmt: skip
                return Verdict(MissionStatus.GEOFENCE, why)
    return None


def payload_low_verdict(x: Sequence[float], p: PlantParams, m: MissionSettings) -> Verdict | None:
    """PAYLOAD_LOW in flight: the payload's centre (from the state, ``model.dynamics.payload_height_m``) less than
    ``payload_low_m`` above the ground (``ground_z_m``): sinking toward it, e.g. heavier than the model says."""
    h = payload_height_m(x, p) - m.ground_z_m
    if h < m.payload_low_m:
        return Verdict(MissionStatus.PAYLOAD_LOW, f"payload {h:.2f} m above the ground in flight "
                                                  f"(payload_low_m = {m.payload_low_m:g})")  # fmt: skip
    return None


def flight_box(x: Sequence[float], target: Sequence[float]) -> Box:
    """Per UAV, the (y, z) ranges spanned by position ``x`` and ``target`` (both ``[y1, z1, y2, z2, ...]``)."""
    return tuple(
        ((min(x[2 * i], target[2 * i]), max(x[2 * i], target[2 * i])),
         (min(x[2 * i + 1], target[2 * i + 1]), max(x[2 * i + 1], target[2 * i + 1])))
        for i in (0, 1)
    )  # fmt: skip


def flight_timeout_verdict(flight_s: float, timeout_s: float) -> Verdict | None:
    """TIMEOUT when the flight phase has run ``timeout_s`` without settling."""
    if flight_s > timeout_s:
        return Verdict(MissionStatus.TIMEOUT, f"not settled within {timeout_s:g} s")
    return None


class SaturationWindow:
    """SATURATED when Remark 1's limits clipped thrust or tilt in more than ``share`` of the last ``n_steps``.

    The paper's runs never clip; an unstable law (the improved law on a slow link: its coordination term
    chatters the thrust between its limits, docs/results/faults.md) clips almost every step and is stopped
    here before it climbs away."""

    def __init__(self, n_steps: int, share: float, window_s: float) -> None:
        self._clips: collections.deque[bool] = collections.deque(maxlen=max(1, n_steps))
        self._n = 0
        self.share = share
        self.window_s = window_s

    @classmethod
    def for_settings(cls, m: MissionSettings, rate_hz: float | None = None) -> SaturationWindow:
        """The window of ``saturation_window_s`` at ``rate_hz`` steps per second (default: the mission's)."""
        r = m.rate_hz if rate_hz is None else rate_hz
        return cls(round(m.saturation_window_s * r), m.saturation_share, m.saturation_window_s)

    @property
    def n_steps(self) -> int:
        return self._clips.maxlen or 1

    def add(self, clipped: bool) -> Verdict | None:
        q = self._clips
        if len(q) == q.maxlen:
            self._n -= q[0]
        q.append(clipped)
        self._n += clipped
        if len(q) == q.maxlen and self._n > self.share * len(q):
            why = (f"thrust or tilt clipped in {100 * self._n / len(q):.0f} % of the last "
                   f"{self.window_s:g} s: the law is not in control (on a slow link the improved "
                   "law's coordination term is unstable; law = 'energy-basic' tolerates it)")  # fmt: skip
            return Verdict(MissionStatus.SATURATED, why)
        return None


class SettleTracker:
    """When both UAVs entered the ``band_m`` box around their targets for good (max |error| per axis [m]).

    ``since`` is the time of the latest entry (None while outside): the same definition as
    ``mavlift.sim.metrics.settle_time`` (the first time after which the error stays in the band)."""

    def __init__(self, band_m: float) -> None:
        self.band_m = band_m
        self.since: float | None = None

    def update(self, t_s: float, x: Sequence[float], target: Sequence[float]) -> None:
        err = max(abs(x[0] - target[0]), abs(x[1] - target[1]), abs(x[2] - target[2]), abs(x[3] - target[3]))
        if err < self.band_m:
            if self.since is None:
                self.since = t_s
        else:
            self.since = None

    def held(self, now_s: float, hold_s: float) -> bool:
        """In the band without a break for at least ``hold_s`` up to ``now_s``."""
        return self.since is not None and now_s - self.since >= hold_s


def settled(tracker: SettleTracker, now_s: float, m: MissionSettings, offboard_s: float | None,
            last_disturbance_end_s: float) -> bool:  # fmt: skip
    """Done flying: in the band for ``settle_hold_s``, flown at least ``hold_s`` since OFFBOARD, and (with
    scheduled disturbances) settled again after the last one ended (all times on one clock)."""
    if not tracker.held(now_s, m.settle_hold_s):
        return False
    if offboard_s is None or now_s - offboard_s < m.hold_s:
        return False
    assert tracker.since is not None
    return now_s > last_disturbance_end_s and tracker.since > last_disturbance_end_s


@dataclass(frozen=True)
class Judgement:
    """An offline run judged by the mission's rules: the first verdict and when [s], or none."""

    t_s: float | None
    verdict: Verdict | None

    def describe(self) -> str:
        if self.verdict is None:
            return "none"
        return f"{self.verdict.status.name} at {self.t_s:.2f} s"


def judge_run(t: np.ndarray, q: np.ndarray, clip: np.ndarray, target: Sequence[float], m: MissionSettings) -> Judgement:
    """Replay the in-flight rules a flown mission applies at every step over a run's samples: geofence and
    corridor (the box from the first sample to the target), swing limit, saturation window (at the run's own
    sample rate) and the flight timeout. Link and heartbeat rules have nothing to judge offline.

    ``t`` (n,) [s] from the start of the flight; ``q`` (n, 7) positions and angles; ``clip`` (n,) Remark-1
    flags. Scheduled disturbances are judged like any other moment: the mission does not excuse them either.
    Vectorised to find the first sample each rule trips at; the verdict there comes from the rule itself."""
    t = np.asarray(t, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    n = t.size
    if n == 0:
        return Judgement(None, None)
    rate = (n - 1) / (t[-1] - t[0]) if n > 1 and t[-1] > t[0] else m.rate_hz
    box = flight_box(q[0, :4], target)
    (ylo, yhi), (zlo, zhi) = m.geofence_y_m, m.geofence_z_m
    y, z = q[:, 0:4:2], q[:, 1:4:2]
    lo_y, hi_y = np.array([b[0][0] for b in box]), np.array([b[0][1] for b in box])
    lo_z, hi_z = np.array([b[1][0] for b in box]), np.array([b[1][1] for b in box])
    out = np.maximum.reduce([lo_y - y, y - hi_y, lo_z - z, z - hi_z])
    fence = ~((y >= ylo) & (y <= yhi) & (z >= zlo) & (z <= zhi)) | (out > m.corridor_m)
    trips = [fence.any(axis=1)]
    if m.swing == "required":
        trips.append(np.degrees(np.abs(q[:, 4:7])).max(axis=1) > m.swing_limit_deg)
    sat = SaturationWindow.for_settings(m, rate)
    w = sat.n_steps
    cs = np.concatenate(([0], np.cumsum(np.asarray(clip) != 0)))
    k = np.arange(n)
    count = cs[k + 1] - cs[np.maximum(k + 1 - w, 0)]
    trips.append((k >= w - 1) & (count > sat.share * w))
    trips.append(t - t[0] > m.timeout_s)
    first = [int(np.argmax(x)) if x.any() else n for x in trips]
    k0 = min(first)
    if k0 == n:
        return Judgement(None, None)
    row = q[k0]
    rule = first.index(k0)  # ties go to the first rule, as a flown step judges them in this order
    if rule == 0:
        v = fence_verdict(row[:4], m.geofence_y_m, m.geofence_z_m, box, m.corridor_m)
    elif m.swing == "required" and rule == 1:
        v = swing_verdict(row[4:7], 0.0, m.stale_s, m.swing_limit_deg)
    elif rule == len(trips) - 1:
        v = flight_timeout_verdict(float(t[k0] - t[0]), m.timeout_s)
    else:
        for c in np.asarray(clip)[max(k0 + 1 - w, 0) : k0 + 1]:
            v = sat.add(bool(c))
    assert v is not None
    return Judgement(float(t[k0]), v)
