"""Reading PX4's own flight record (ULog): how well a vehicle held its setpoint, on EKF2's estimate and on SIH's
ground truth. Nothing on the wire carries the ground truth (``vehicle_local_position_groundtruth``), so a hold
is judged from the log PX4 wrote (docs/px4_sitl.md).

Needs ``pyulog`` (the ``test`` extra). Times are PX4's (``timestamp``, microseconds since boot); positions are
local NED [m] of the vehicle's own EKF origin.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

FloatArray = np.ndarray[Any, np.dtype[np.float64]]

#: vehicle_status.nav_state values (PX4 msg/VehicleStatus.msg).
NAV_STATE_AUTO_LOITER = 4
NAV_STATE_OFFBOARD = 14

TOPICS = (
    "vehicle_status",
    "vehicle_local_position",
    "vehicle_local_position_groundtruth",
    "vehicle_local_position_setpoint",
    "vehicle_attitude",
    "vehicle_attitude_groundtruth",
    "vehicle_attitude_setpoint",
    "vehicle_thrust_setpoint",
)


@dataclass(frozen=True)
class Topic:
    """One logged topic: ``t_s`` PX4 time [s] and its fields as arrays."""

    t_s: FloatArray
    fields: dict[str, FloatArray]

    def __getitem__(self, name: str) -> FloatArray:
        return self.fields[name]

    def at(self, name: str, t_s: FloatArray) -> FloatArray:
        """Field ``name`` linearly interpolated at times ``t_s``."""
        return np.interp(t_s, self.t_s, self.fields[name])


def read_ulog(path: str | Path, topics: Iterable[str] = TOPICS) -> dict[str, Topic]:
    """The first instance of each of ``topics`` in the ULog at ``path`` (missing topics are left out)."""
    from pyulog import ULog

    want = list(topics)
    log = ULog(str(path), want)
    out: dict[str, Topic] = {}
    for d in log.data_list:
        if d.name in want and d.multi_id == 0 and d.name not in out:
            data = {k: np.asarray(v, dtype=float) for k, v in d.data.items()}
            out[d.name] = Topic(data["timestamp"] / 1e6, data)
    return out


def segments(status: Topic, nav_state: int, *, armed_only: bool = True) -> list[tuple[float, float]]:
    """[start, end] PX4 times [s] of each stretch ``status`` spent in ``nav_state`` (and armed)."""
    ok = status["nav_state"] == nav_state
    if armed_only:
        ok &= status["arming_state"] == 2  # ARMED (newer VehicleStatus numbering: 1 disarmed, 2 armed)
    out: list[tuple[float, float]] = []
    t = status.t_s
    start = None
    for k in range(len(t)):
        if ok[k] and start is None:
            start = t[k]
        elif not ok[k] and start is not None:
            out.append((start, t[k]))
            start = None
    if start is not None:
        out.append((start, t[-1]))
    return out


@dataclass(frozen=True)
class AxisHold:
    """One axis over the window: std and max |.| of estimate - setpoint and of ground truth - setpoint [m]."""

    est_std_m: float
    est_max_m: float
    gt_std_m: float
    gt_max_m: float


@dataclass(frozen=True)
class Hold:
    """A vehicle's hold over one window, per NED axis (x north, y east, z down)."""

    t0_s: float
    t1_s: float
    axes: dict[str, AxisHold]

    def worst_est_max_m(self) -> float:
        return max(a.est_max_m for a in self.axes.values())


SetpointFn = Callable[[FloatArray], dict[str, FloatArray]]


def logged_setpoint(logs: dict[str, Topic]) -> SetpointFn:
    """The setpoint PX4's own position controller flew (``vehicle_local_position_setpoint``)."""
    sp = logs["vehicle_local_position_setpoint"]
    return lambda t: {k: sp.at(k, t) for k in ("x", "y", "z")}


def fixed_setpoint(ned_m: tuple[float, float, float]) -> SetpointFn:
    """A constant NED setpoint (mavlift's targets in the vehicle's local frame)."""
    return lambda t: {k: np.full_like(t, v) for k, v in zip(("x", "y", "z"), ned_m, strict=True)}


def hold_stats(logs: dict[str, Topic], window: tuple[float, float], setpoint: SetpointFn) -> Hold:
    """How far the estimate and the ground truth stayed from ``setpoint`` in ``window`` (PX4 times [s]).

    Sampled at the ground truth's times (SIH publishes it at 50 Hz), the estimate interpolated to them.
    """
    gt = logs["vehicle_local_position_groundtruth"]
    est = logs["vehicle_local_position"]
    t0, t1 = window
    m = (gt.t_s >= t0) & (gt.t_s <= t1)
    t = gt.t_s[m]
    if len(t) < 10:
        raise ValueError(f"window {t0:.1f}..{t1:.1f} s holds only {len(t)} ground-truth samples")
    sp = setpoint(t)
    axes = {}
    for k in ("x", "y", "z"):
        e = est.at(k, t) - sp[k]
        g = gt[k][m] - sp[k]
        axes[k] = AxisHold(float(np.std(e)), float(np.max(np.abs(e))), float(np.std(g)), float(np.max(np.abs(g))))
    return Hold(float(t0), float(t1), axes)


def last_window(segment: tuple[float, float], window_s: float) -> tuple[float, float]:
    """The last ``window_s`` seconds of ``segment`` (all of it if shorter)."""
    a, b = segment
    return (max(a, b - window_s), b)
