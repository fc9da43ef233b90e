"""What the bridge knows of one vehicle, with the age of every piece.

Each entry keeps the bridge-clock time it arrived (``rx_s``) and, where the message carries one, the
vehicle's own timestamp (``vehicle_s``, from time_boot_ms / time_usec), so staleness can be judged in vehicle
time: against a sped-up or lockstep emulator the vehicle clock is the one that matters.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, Generic, TypeVar

import numpy as np

from mavlift.link import px4
from mavlift.model.params import FloatArray
from mavlift.rules.status import MissionStatus, Verdict

T = TypeVar("T")

#: MAV_LANDED_STATE values (EXTENDED_SYS_STATE.landed_state).
LANDED_UNDEFINED, LANDED_ON_GROUND, LANDED_IN_AIR, LANDED_TAKEOFF, LANDED_LANDING = range(5)


@dataclass(frozen=True)
class Stamped(Generic[T]):
    value: T
    rx_s: float  # bridge clock when received
    vehicle_s: float | None  # the vehicle's timestamp of the data [s], if the message has one


@dataclass(frozen=True)
class HeartbeatInfo:
    mav_type: int
    autopilot: int
    base_mode: int
    custom_mode: int
    system_status: int

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & px4.MODE_FLAG_SAFETY_ARMED)

    @cached_property
    def mode(self) -> px4.Px4Mode | None:  # cached: the loop asks at every pass
        if not self.base_mode & px4.MODE_FLAG_CUSTOM_MODE_ENABLED:
            return None
        return px4.mode_from_custom_mode(self.custom_mode)

    @property
    def mode_label(self) -> str:
        m = self.mode
        return m.label if m is not None else f"custom_mode {self.custom_mode}"


@dataclass(frozen=True)
class LocalPosition:
    """LOCAL_POSITION_NED: position [m] and velocity [m/s] in the vehicle's own local NED frame.

    Kept as the message's six floats (x, y, z, vx, vy, vz), which is what the control step packs; the arrays
    are made only when asked for."""

    ned: tuple[float, float, float, float, float, float]

    @cached_property
    def position_ned_m(self) -> FloatArray:
        return np.array(self.ned[:3])

    @cached_property
    def velocity_ned_m_s(self) -> FloatArray:
        return np.array(self.ned[3:])


#: HIGHRES_IMU.fields_updated's bit for pressure_alt (HIGHRES_IMU_UPDATED_PRESSURE_ALT); PX4 sets the baro group's
#: bits only in a message that carries a new barometer sample (the value is held in between).
HIGHRES_IMU_PRESSURE_ALT = 1 << 11


@dataclass
class TelemetryCache:
    """Latest telemetry of one vehicle; ``update`` takes every message from it."""

    heartbeat: Stamped[HeartbeatInfo] | None = None
    local_position: Stamped[LocalPosition] | None = None
    attitude_q: Stamped[FloatArray] | None = None
    landed_state: Stamped[int] | None = None
    swing: Stamped[px4.SwingEstimate] | None = None
    imu: Stamped[tuple[float, float, float]] | None = None  # HIGHRES_IMU specific force, body FRD [m/s^2]
    baro_alt_m: float | None = None  # HIGHRES_IMU pressure_alt [m] of the newest IMU sample that had one
    battery_remaining_pct: Stamped[int] | None = None
    home_ned_m: Stamped[FloatArray] | None = None
    global_origin: Stamped[tuple[float, float, float]] | None = None  # local NED origin: lat, lon [deg], alt [m]
    vehicle_time_s: float | None = None  # the newest vehicle timestamp seen in any message
    vehicle_time_rx_s: float | None = None  # bridge-clock time that newest timestamp arrived
    statustext: deque[tuple[float, int, str]] = field(default_factory=lambda: deque(maxlen=50))
    rejected: int = 0  # messages with non-finite or impossible fields, dropped
    stale_copies: int = 0  # state messages no newer than the one held (duplicated or reordered), dropped
    _now: float = 0.0

    def _vt(self, t: float | None) -> float | None:
        if t is not None and (self.vehicle_time_s is None or t > self.vehicle_time_s):
            self.vehicle_time_s = t
            self.vehicle_time_rx_s = self._now
        return t

    def _older(self, entry: Stamped[Any] | None, t: float | None) -> bool:
        """Whether a sample stamped ``t`` is no newer than ``entry``'s: a duplicate or a late reordered copy
        must never replace newer data (the loop steps on new samples only, the age checks on the newest)."""
        if entry is None or entry.vehicle_s is None or t is None or t > entry.vehicle_s:
            return False
        self.stale_copies += 1
        return True

    def update(self, msg: Any, now_s: float) -> None:
        """Fold one message (already known to come from this vehicle) into the cache."""
        self._now = now_s
        t = msg.get_type()
        if t == "HEARTBEAT":
            self.heartbeat = Stamped(
                HeartbeatInfo(msg.type, msg.autopilot, msg.base_mode, msg.custom_mode, msg.system_status), now_s, None
            )
        elif t == "LOCAL_POSITION_NED":
            vals = (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz)
            if not all(map(math.isfinite, vals)):
                self.rejected += 1
                return
            tb = msg.time_boot_ms / 1e3
            if self._older(self.local_position, tb):
                return
            self.local_position = Stamped(LocalPosition(vals), now_s, self._vt(tb))
        elif t == "ATTITUDE_QUATERNION":
            q = np.array([msg.q1, msg.q2, msg.q3, msg.q4])
            n = float(np.linalg.norm(q)) if np.all(np.isfinite(q)) else 0.0
            if not 0.5 < n < 1.5:
                self.rejected += 1
                return
            tb = msg.time_boot_ms / 1e3
            if self._older(self.attitude_q, tb):
                return
            self.attitude_q = Stamped(q / n, now_s, self._vt(tb))
        elif t == "HIGHRES_IMU":
            acc = (msg.xacc, msg.yacc, msg.zacc)
            if not all(map(math.isfinite, acc)):
                self.rejected += 1
                return
            tu = msg.time_usec / 1e6
            if self._older(self.imu, tu):
                return
            self.imu = Stamped(acc, now_s, self._vt(tu))
            if msg.fields_updated & HIGHRES_IMU_PRESSURE_ALT and math.isfinite(msg.pressure_alt):
                self.baro_alt_m = float(msg.pressure_alt)
        elif t == "EXTENDED_SYS_STATE":
            self.landed_state = Stamped(int(msg.landed_state), now_s, None)
        elif t == px4.SWING_MESSAGE:
            est = px4.decode_swing(msg)
            if est is None:
                if px4.param_id_str(getattr(msg, "name", b"")) == px4.SWING_ARRAY_NAME:
                    self.rejected += 1
                return
            synced = bool(est.flags & px4.SWING_FLAG_TIME_SYNCED)
            t_est = est.time_usec / 1e6 if synced else None
            if self._older(self.swing, t_est):
                return
            self.swing = Stamped(est, now_s, t_est)
        elif t == "BATTERY_STATUS":
            self.battery_remaining_pct = Stamped(int(msg.battery_remaining), now_s, None)
        elif t == "HOME_POSITION":
            home = (msg.x, msg.y, msg.z)
            if all(math.isfinite(v) for v in home):
                self.home_ned_m = Stamped(np.array(home), now_s, None)
        elif t == "GPS_GLOBAL_ORIGIN":
            lat, lon, alt = msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1e3
            if abs(lat) <= 90 and abs(lon) <= 180 and math.isfinite(alt):
                self.global_origin = Stamped((lat, lon, alt), now_s, None)
        elif t == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode("ascii", "replace")
            # PX4 ends its texts with a tab (docs/conformance.md): not part of what a message says.
            self.statustext.append((now_s, int(msg.severity), text.rstrip("\x00").rstrip()))
        elif t in ("ATTITUDE", "SYSTEM_TIME", "ALTITUDE", "ODOMETRY"):
            tb = getattr(msg, "time_boot_ms", None)
            if tb is not None:
                self._vt(tb / 1e3)
            elif t == "ODOMETRY":
                self._vt(msg.time_usec / 1e6)

    def age_s(self, entry: Stamped[Any] | None, now_s: float) -> float:
        """Age [s] on the bridge clock; infinite if never received."""
        return math.inf if entry is None else now_s - entry.rx_s


def not_flying(heartbeats: Sequence[tuple[str, HeartbeatInfo | None]]) -> list[str]:
    """Each named vehicle whose latest HEARTBEAT is not 'armed in OFFBOARD', with what it says instead."""
    out = []
    for name, hb in heartbeats:
        if hb is None or not hb.armed or hb.mode is not px4.Px4Mode.OFFBOARD:
            state = "no heartbeat" if hb is None else f"{hb.mode_label}, {'armed' if hb.armed else 'disarmed'}"
            out.append(f"{name} is {state}")
    return out


def offboard_verdict(heartbeats: Sequence[tuple[str, HeartbeatInfo | None]]) -> Verdict | None:
    """OFFBOARD_LOST in flight when a vehicle left OFFBOARD or disarmed on its own (failsafe, operator, kill)."""
    gone = not_flying(heartbeats)
    return Verdict(MissionStatus.OFFBOARD_LOST, "; ".join(gone)) if gone else None
