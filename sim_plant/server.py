"""The emulator's MAVLink side: two PX4-like vehicles over real UDP, in one single-threaded loop.

Per vehicle i (MAVLink system ``MAV_SYS_ID`` = i+1, autopilot component 1, MAVLink 2), as PX4 multi-vehicle
SITL (``ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink``): an API link bound to UDP 14580+i sending to
14540+i with the "onboard" stream set, and a GCS link bound to 18570+i sending to 14550 with the "normal"
set raised as SITL raises it. Like PX4 (``mavlink_receiver.cpp``), a link sends to its default remote until
a datagram arrives, then to that first peer. A payload-sensor component publishes the swing estimate.

One loop owns time: it steps the plant to the next instant anything is due (a stream, the autopilot's
control update, a sensor sample, a delayed packet), answers what arrived meanwhile, and sends what is due,
batching each link's messages of one instant into one datagram. The clock paces it (``sim_plant.clock``);
in lockstep it also waits until every vehicle armed in OFFBOARD has answered each position estimate:
before the physics passes that instant, or, pipelined (the default), one position-stream period after it
(docs/emulator.md, "Lockstep").

Bad input never reaches the physics: frames are checked and counted by ``sim_plant.wire``; setpoints and
command parameters are validated here, and what fails is dropped, counted by reason and logged (rate
limited); the plant's own checks stay as a last guard.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import socket
import struct
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from mavlift import frames
from mavlift.config import ConfigError
from mavlift.errors import MavliftError
from mavlift.link.busy import wait_readable
from mavlift.px4 import (
    ATT_IGNORE_ATTITUDE,
    ATT_IGNORE_PITCH_RATE,
    ATT_IGNORE_ROLL_RATE,
    ATT_IGNORE_THROTTLE,
    ATT_MASK_ATTITUDE_THRUST,
    ATT_THRUST_BODY_SET,
    AUTOPILOT_COMPONENT_ID,
    BROADCAST_OK_COMMANDS,
    COMPONENT_ID_ALL,
    POS_FORCE_SET,
    POS_IGNORE_AX,
    POS_IGNORE_AY,
    POS_IGNORE_AZ,
    POS_IGNORE_VX,
    POS_IGNORE_VY,
    POS_IGNORE_VZ,
    POS_IGNORE_X,
    POS_IGNORE_Y,
    POS_IGNORE_Z,
    Cmd,
    ParamType,
    Px4Mode,
    Result,
    SwingEstimate,
    UnsupportedModeError,
    decode_custom_mode,
    encode_swing,
    mode_from_set_mode,
    ned_to_global,
    param_id_str,
)
from mavlift.sim.scenario import Scenario
from sim_plant import wire
from sim_plant.autopilot import (
    SEV_CRITICAL,
    SEV_INFO,
    SEV_WARNING,
    AttitudeCommand,
    AttitudeSetpoint,
    Autopilot,
    Params,
    PlaneCommand,
    PositionSetpoint,
    Setpoint,
    VehicleView,
    VelocitySetpoint,
    param_table,
)
from sim_plant.clock import ClockMode, ClockSettings, Pacer
from sim_plant.config import EmulatorConfig
from sim_plant.faults import DelayLine, FaultState
from sim_plant.plant import QUATERNION_NORM_TOL, Plant, PlantError, default_mappings
from sim_plant.signing import VehicleSigning

log = logging.getLogger("sim_plant")
mav = wire.DIALECT

#: Stream rates [Hz]. "api": PX4's MAVLINK_MODE_ONBOARD defaults (``mavlink_main.cpp
#: configure_streams_to_default``); "gcs": MAVLINK_MODE_NORMAL with the rates px4-rc.mavlink raises in SITL.
DEFAULT_RATES: dict[str, dict[str, float]] = {
    "api": {
        "HEARTBEAT": 1.0, "ATTITUDE": 100.0, "ATTITUDE_QUATERNION": 50.0, "GLOBAL_POSITION_INT": 50.0,
        "HIGHRES_IMU": 50.0, "LOCAL_POSITION_NED": 30.0, "ODOMETRY": 30.0, "TIMESYNC": 10.0, "ALTITUDE": 10.0,
        "ATTITUDE_TARGET": 10.0, "POSITION_TARGET_LOCAL_NED": 10.0, "VFR_HUD": 10.0, "SYS_STATUS": 5.0,
        "EXTENDED_SYS_STATE": 5.0, "GPS_RAW_INT": 5.0, "SYSTEM_TIME": 1.0, "GPS_GLOBAL_ORIGIN": 1.0,
        "BATTERY_STATUS": 0.5, "HOME_POSITION": 0.5,
    },
    "gcs": {
        "HEARTBEAT": 1.0, "ATTITUDE": 50.0, "ATTITUDE_QUATERNION": 50.0, "GLOBAL_POSITION_INT": 50.0,
        "LOCAL_POSITION_NED": 50.0, "ATTITUDE_TARGET": 50.0, "POSITION_TARGET_LOCAL_NED": 50.0, "VFR_HUD": 4.0,
        "ALTITUDE": 1.0, "SYS_STATUS": 1.0, "EXTENDED_SYS_STATE": 1.0, "GPS_RAW_INT": 1.0, "SYSTEM_TIME": 1.0,
        "BATTERY_STATUS": 0.5, "HOME_POSITION": 0.5,
    },
}  # fmt: skip

#: Streams whose content is the vehicle's state: frozen by the telemetry-freeze fault.
STATE_STREAMS = frozenset({
    "ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "ODOMETRY", "GLOBAL_POSITION_INT", "HIGHRES_IMU",
    "ALTITUDE", "VFR_HUD", "GPS_RAW_INT",
})  # fmt: skip
#: The state a lockstep gate waits on an answer to: the position estimate, which a position controller (the
#: bridge, any offboard loop) steps on. Gating on every state stream made the emulator wait for answers to
#: ATTITUDE_QUATERNION datagrams that no position loop gives, until the loop's repeat timer fired (~9 ms
#: stalls on 17 % of steps, 3x the wall time of a lockstep mission).
GATE_STREAM = "LOCAL_POSITION_NED"
GATE_STREAMS = frozenset({GATE_STREAM})

# SYS_STATUS sensor bits: what a healthy PX4 multicopter reports present/enabled/healthy (RC absent).
_SENSORS = (
    mav.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL | mav.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | mav.MAV_SYS_STATUS_SENSOR_GPS
    | mav.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | mav.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mav.MAV_SYS_STATUS_SENSOR_YAW_POSITION | mav.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | mav.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | mav.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mav.MAV_SYS_STATUS_AHRS | mav.MAV_SYS_STATUS_SENSOR_BATTERY
)  # fmt: skip
_PREARM = mav.MAV_SYS_STATUS_PREARM_CHECK

#: AUTOPILOT_VERSION.capabilities: PX4's set (``Mavlink::send_autopilot_capabilities``) without FTP, which
#: the emulator does not serve, and SET_ACTUATOR_TARGET (bit 1024, now RESERVED3 in MAVLink; no actuator
#: setpoints here).
CAPABILITIES = (
    mav.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mav.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mav.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | mav.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
)  # fmt: skip
#: Reported firmware version 1.15.0, type 255 = official ((major<<24)|(minor<<16)|(patch<<8)|type).
FLIGHT_SW_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 255

_EPS_T = 1e-9
_I32_MAX = 2**31 - 1
# Earth magnetic field at the default home, NED [gauss] (for HIGHRES_IMU; no consumer relies on it).
_MAG_NED = (0.216, 0.0, 0.42)


class BindError(MavliftError, OSError):
    """A socket could not be bound; the message names the link and the address."""


# --- the vehicle's state as telemetry reports it ------------------------------------------------------------


def _quat_mul(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float, float]:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return (
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    )


class AttitudeMap:
    """Vehicle i's attitude quaternion and body rate from its paper angle phi, as ``frames`` defines them.

    ``frames.plane_angle_to_quaternion`` costs ~45 us, and telemetry needs it hundreds of times a second.
    For a mapping whose attitudes form a rotation about one fixed body axis (heading along the plane: the
    default), q(phi) = q(0) * [cos(phi/2), sin(phi/2) a] exactly; that form is derived from ``frames`` and
    checked against it on a grid at start (to 1e-12), otherwise every call goes to ``frames``.
    """

    def __init__(self, i: int, m: frames.PlaneMapping) -> None:
        self.i, self.m = i, m
        q0 = tuple(frames.plane_angle_to_quaternion(0.0, i, m))
        d = 0.1
        qd = tuple(frames.plane_angle_to_quaternion(d, i, m))
        r = _quat_mul((q0[0], -q0[1], -q0[2], -q0[3]), qd)
        s = math.sin(d / 2)
        self._q0 = q0
        self._axis = (r[1] / s, r[2] / s, r[3] / s)
        self.fast = all(
            np.allclose(self._fast(phi), _canon(frames.plane_angle_to_quaternion(phi, i, m)), atol=1e-12)
            for phi in np.linspace(-1.4, 1.4, 57)
        )

    def _fast(self, phi: float) -> tuple[float, float, float, float]:
        c, s = math.cos(phi / 2), math.sin(phi / 2)
        ax, ay, az = self._axis
        return _canon(_quat_mul(self._q0, (c, s * ax, s * ay, s * az)))

    def quaternion(self, phi: float) -> tuple[float, float, float, float]:
        if self.fast:
            return self._fast(phi)
        return _canon(frames.plane_angle_to_quaternion(phi, self.i, self.m))

    def body_rate(self, phi: float, phi_dot: float) -> tuple[float, float, float]:
        """Body FRD rate [rad/s] of an attitude moving along phi at phi_dot."""
        if phi_dot == 0.0:
            return (0.0, 0.0, 0.0)
        if self.fast:
            ax, ay, az = self._axis
            return (ax * phi_dot, ay * phi_dot, az * phi_dot)
        h = 1e-6
        q = self.quaternion(phi)
        dq = [(a - b) / (2 * h) for a, b in zip(self.quaternion(phi + h), self.quaternion(phi - h), strict=True)]
        w = _quat_mul((q[0], -q[1], -q[2], -q[3]), tuple(x * phi_dot for x in dq))
        return (2 * w[1], 2 * w[2], 2 * w[3])


def quat_to_euler(q: tuple[float, float, float, float]) -> tuple[float, float, float]:
    """(roll, pitch, yaw) [rad] of a unit q = [w, x, y, z]: ``frames.quaternion_to_euler`` (ZYX) without numpy.

    The same formulas on the same rotation-matrix entries; tests pin the two equal. Telemetry needs this
    hundreds of times per emulated second, where numpy's per-call overhead dominates.
    """
    w, x, y, z = q
    r20 = 2 * (x * z - w * y)
    r21 = 2 * (y * z + w * x)
    r22 = 1 - 2 * (x * x + y * y)
    r10 = 2 * (x * y + w * z)
    r00 = 1 - 2 * (y * y + z * z)
    return math.atan2(r21, r22), math.asin(max(-1.0, min(1.0, -r20))), math.atan2(r10, r00)


def ned_to_body(q: tuple[float, float, float, float], v: tuple[float, float, float]) -> tuple[float, float, float]:
    """R(q)^T v: a NED vector in body FRD (``frames.quaternion_to_dcm(q).T @ v`` without numpy; pinned by tests)."""
    w, x, y, z = q
    vx, vy, vz = v
    return (
        (1 - 2 * (y * y + z * z)) * vx + 2 * (x * y + w * z) * vy + 2 * (x * z - w * y) * vz,
        2 * (x * y - w * z) * vx + (1 - 2 * (x * x + z * z)) * vy + 2 * (y * z + w * x) * vz,
        2 * (x * z + w * y) * vx + 2 * (y * z - w * x) * vy + (1 - 2 * (x * x + y * y)) * vz,
    )


def _canon(q: Any) -> tuple[float, float, float, float]:
    w, x, y, z = (float(v) for v in q)
    return (w, x, y, z) if w >= 0 else (-w, -x, -y, -z)


Quat = tuple[float, float, float, float]
Vec3 = tuple[float, float, float]


class Sample:
    """One vehicle's telemetry values at one instant; each group is computed on first use."""

    __slots__ = ("_acc", "_att", "_geo", "_pos", "i", "ms", "srv", "t", "us")

    def __init__(self, srv: Server, i: int) -> None:
        self.srv = srv
        self.i = i
        self.t = srv.plant.t_s
        self.ms = round(self.t * 1e3) & 0xFFFFFFFF
        self.us = round(self.t * 1e6)
        self._pos: tuple[tuple[float, float, float], tuple[float, float, float], bool, float] | None = None
        self._att: tuple[Quat, Vec3, Vec3] | None = None
        self._acc: tuple[float, float, float] | None = None
        self._geo: tuple[float, float, float] | None = None

    def pos(self) -> tuple[tuple[float, float, float], tuple[float, float, float], bool, float]:
        """(position NED [m], velocity NED [m/s], on_support, thrust [N])."""
        if self._pos is None:
            p = self.srv.plant
            k = p.plane_kinematics(self.i)
            m = p.mappings[self.i]
            pn = frames.paper_to_ned(k.y_m, k.z_m, m)
            vn = frames.paper_velocity_to_ned(k.y_dot_m_s, k.z_dot_m_s, m)
            self._pos = (
                (float(pn[0]), float(pn[1]), float(pn[2])),
                (float(vn[0]), float(vn[1]), float(vn[2])),
                p.on_support(self.i),
                p.thrust_n(self.i),
            )
        return self._pos

    def att(self) -> tuple[Quat, Vec3, Vec3]:
        """(q [w, x, y, z], (roll, pitch, yaw) [rad], body rates FRD [rad/s])."""
        if self._att is None:
            p = self.srv.plant
            amap = self.srv.attitude_maps[self.i]
            phi = p.attitude_rad(self.i)
            q = amap.quaternion(phi)
            self._att = (q, quat_to_euler(q), amap.body_rate(phi, p.attitude_rate_rad_s(self.i)))
        return self._att

    def acc(self) -> tuple[float, float, float]:
        """Acceleration NED [m/s^2]."""
        if self._acc is None:
            a = self.srv.accelerations()
            m = self.srv.plant.mappings[self.i]
            an = frames.paper_velocity_to_ned(float(a[2 * self.i]), float(a[2 * self.i + 1]), m)
            self._acc = (float(an[0]), float(an[1]), float(an[2]))
        return self._acc

    def geo(self) -> tuple[float, float, float]:
        """(lat [deg], lon [deg], altitude AMSL [m]) from the vehicle's local origin (where it booted)."""
        if self._geo is None:
            (n, e, d), _, _, _ = self.pos()
            lat0, lon0, alt0 = self.srv.origins[self.i]
            lat, lon = ned_to_global(n, e, lat0, lon0)
            self._geo = (lat, lon, alt0 - d)
        return self._geo


# --- links ---------------------------------------------------------------------------------------------------


class Stream:
    """A periodic message on one link: its interval [s] (0 = off) and when it is next due [emulator s]."""

    __slots__ = ("default_interval", "interval", "name", "next_due")

    def __init__(self, name: str, rate_hz: float) -> None:
        self.name = name
        self.default_interval = 1.0 / rate_hz if rate_hz > 0 else 0.0
        self.interval = self.default_interval
        self.next_due = 0.0

    def set_interval(self, interval_s: float, now: float) -> None:
        self.interval = interval_s
        self.next_due = now if interval_s > 0 else math.inf


class Link:
    """One UDP link of one vehicle: socket, peer, streams, sequence numbers, outgoing queue, decoder."""

    def __init__(self, kind: str, vehicle: int, sock: socket.socket, remote: tuple[str, int], rates: dict[str, float],
                 batch: bool) -> None:  # fmt: skip
        self.kind = kind
        self.vehicle = vehicle
        self.sock = sock
        self.default_remote = remote
        self.partner: tuple[str, int] | None = None
        self.streams = {name: Stream(name, r) for name, r in rates.items() if name in _BUILDERS}
        for s in self.streams.values():
            if s.interval == 0.0:
                s.next_due = math.inf
        self.decoder = wire.Decoder()
        self.link_id = 0  # its MAVLink signing link_id (the index among its vehicle's links, as PX4's instance)
        self.batch = batch
        self._seq: dict[int, int] = {}
        self.out: list[tuple[bytes, int]] = []  # (frame, content time [ms] or -1 if not a state message)
        self.delayed: DelayLine[tuple[bytes, int]] = DelayLine()
        self.stream_due = 0.0
        self.refresh_due()
        self.tx_datagrams = 0
        self.tx_frames = 0
        self.tx_errors = 0
        self.last_drop_log = 0.0
        self.logged_drops = 0

    @property
    def local_port(self) -> int:
        return int(self.sock.getsockname()[1])

    @property
    def remote(self) -> tuple[str, int]:
        return self.partner or self.default_remote

    def seq(self, compid: int) -> int:
        s = self._seq.get(compid, 0)
        self._seq[compid] = (s + 1) & 0xFF
        return s

    def refresh_due(self) -> None:
        """Recompute when the next stream is due (after sending or changing streams)."""
        self.stream_due = min((s.next_due for s in self.streams.values()), default=math.inf)

    def next_due(self) -> float:
        d = self.delayed.next_due()
        return self.stream_due if d is None else min(self.stream_due, d)

    def flush(self) -> int:
        """Send what is queued; returns the newest state-content time [ms] sent (-1 if none)."""
        if not self.out:
            return -1
        newest = -1
        dest = self.remote
        chunks: list[bytes] = []
        size = 0
        for fr, content_ms in self.out:
            newest = max(newest, content_ms)
            if chunks and (not self.batch or size + len(fr) > wire.MAX_DATAGRAM):
                self._send(b"".join(chunks), dest)
                chunks, size = [], 0
            chunks.append(fr)
            size += len(fr)
        if chunks:
            self._send(b"".join(chunks), dest)
        self.tx_frames += len(self.out)
        self.out.clear()
        return newest

    def _send(self, data: bytes, dest: tuple[str, int]) -> None:
        try:
            self.sock.sendto(data, dest)
            self.tx_datagrams += 1
        except OSError:
            # Nobody listening (ICMP port unreachable) or a full buffer: PX4 drops and goes on too.
            self.tx_errors += 1


# --- message builders: (server, vehicle, sample) -> payload ---------------------------------------------------

Builder = Callable[["Server", int, Sample], bytes]
_BUILDERS: dict[str, Builder] = {}


def _builder(name: str) -> Callable[[Builder], Builder]:
    def deco(fn: Builder) -> Builder:
        _BUILDERS[name] = fn
        return fn

    return deco


def _nan_to_zero(v: float) -> float:
    return v if math.isfinite(v) else 0.0


@_builder("HEARTBEAT")
def _b_heartbeat(srv: Server, i: int, s: Sample) -> bytes:
    base, custom, status = srv.autopilots[i].heartbeat()
    return wire.spec("HEARTBEAT").pack(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, base, custom, status, 3)


@_builder("SYS_STATUS")
def _b_sys_status(srv: Server, i: int, s: Sample) -> bytes:
    health = _SENSORS | (_PREARM if srv.autopilots[i].prearm_ok(s.t) else 0)
    present = _SENSORS | _PREARM
    errors = min(srv.links_of(i)[0].decoder.stats.dropped_frames, 0xFFFF)
    return wire.spec("SYS_STATUS").pack(present, present, health, 250, 16200, 1000 if srv.autopilots[i].armed else 0,
                                        100, 0, errors, 0, 0, 0, 0, 0, 0, 0)  # fmt: skip


@_builder("SYSTEM_TIME")
def _b_system_time(srv: Server, i: int, s: Sample) -> bytes:
    return wire.spec("SYSTEM_TIME").pack(srv.unix_epoch_us + s.us, s.ms)


@_builder("ATTITUDE")
def _b_attitude(srv: Server, i: int, s: Sample) -> bytes:
    _, (r, p, y), (wx, wy, wz) = s.att()
    return wire.spec("ATTITUDE").pack(s.ms, r, p, y, wx, wy, wz)


@_builder("ATTITUDE_QUATERNION")
def _b_attitude_q(srv: Server, i: int, s: Sample) -> bytes:
    (w, x, y, z), _, (wx, wy, wz) = s.att()
    return wire.spec("ATTITUDE_QUATERNION").pack(s.ms, w, x, y, z, wx, wy, wz, (0.0, 0.0, 0.0, 0.0))


@_builder("LOCAL_POSITION_NED")
def _b_lpn(srv: Server, i: int, s: Sample) -> bytes:
    (x, y, z), (vx, vy, vz), _, _ = s.pos()
    return wire.spec("LOCAL_POSITION_NED").pack(s.ms, x, y, z, vx, vy, vz)


_NAN21 = [math.nan] * 21


@_builder("ODOMETRY")
def _b_odometry(srv: Server, i: int, s: Sample) -> bytes:
    (x, y, z), (vx, vy, vz), _, _ = s.pos()
    q, _, (wx, wy, wz) = s.att()
    # PX4 ODOMETRY.hpp: NED pose and NED velocity (child LOCAL_NED as EKF2 publishes it), covariances NaN
    # except their diagonals (set to small variances: the emulator's "estimate" is the truth).
    pc = list(_NAN21)
    vc = list(_NAN21)
    for k in (0, 6, 11):
        pc[k] = 1e-4
        vc[k] = 1e-4
    for k in (15, 18, 20):
        pc[k] = 1e-6
        vc[k] = 1e-6
    return wire.spec("ODOMETRY").pack(s.us, mav.MAV_FRAME_LOCAL_NED, mav.MAV_FRAME_LOCAL_NED, x, y, z, q, vx, vy, vz,
                                      wx, wy, wz, pc, vc, 0, mav.MAV_ESTIMATOR_TYPE_AUTOPILOT, 100)  # fmt: skip


@_builder("GLOBAL_POSITION_INT")
def _b_gpi(srv: Server, i: int, s: Sample) -> bytes:
    _, (vx, vy, vz), _, _ = s.pos()
    (_, _, d) = s.pos()[0]
    lat, lon, alt = s.geo()
    _, (_, _, yaw), _ = s.att()
    hdg = round(math.degrees(yaw) % 360.0 * 100) % 36000
    rel = -d - srv.home_up_m(i)
    return wire.spec("GLOBAL_POSITION_INT").pack(
        s.ms, round(lat * 1e7), round(lon * 1e7), round(alt * 1e3), round(rel * 1e3),
        _i16(vx * 100), _i16(vy * 100), _i16(vz * 100), hdg,
    )  # fmt: skip


def _i16(v: float) -> int:
    return max(-32768, min(32767, round(v)))


@_builder("HIGHRES_IMU")
def _b_imu(srv: Server, i: int, s: Sample) -> bytes:
    q, _, (wx, wy, wz) = s.att()
    an = s.acc()
    # The accelerometer reads the specific force R^T (a - g) in body FRD: (0, 0, -g) at rest, level.
    sf = ned_to_body(q, (an[0], an[1], an[2] - srv.plant.params.g))
    mag = ned_to_body(q, _MAG_NED)
    alt = s.geo()[2]
    p_hpa = 1013.25 * (1.0 - 2.25577e-5 * alt) ** 5.25588  # ISA barometric formula
    return wire.spec("HIGHRES_IMU").pack(s.us, sf[0], sf[1], sf[2], wx, wy, wz, mag[0], mag[1], mag[2], p_hpa, 0.0,
                                         alt, 25.0, 0x1FFF, 0)  # fmt: skip


@_builder("EXTENDED_SYS_STATE")
def _b_ext_sys_state(srv: Server, i: int, s: Sample) -> bytes:
    ls = srv.autopilots[i].landed_state(srv.view(i))
    return wire.spec("EXTENDED_SYS_STATE").pack(mav.MAV_VTOL_STATE_UNDEFINED, int(ls))


_CELLS = [4050, 4050, 4050, 4050] + [0xFFFF] * 6


@_builder("BATTERY_STATUS")
def _b_battery(srv: Server, i: int, s: Sample) -> bytes:
    cur = 1000 if srv.autopilots[i].armed else 0
    return wire.spec("BATTERY_STATUS").pack(0, mav.MAV_BATTERY_FUNCTION_ALL, mav.MAV_BATTERY_TYPE_LIPO, 0x7FFF,
                                            _CELLS, cur, -1, -1, 100, 0, mav.MAV_BATTERY_CHARGE_STATE_OK,
                                            [0, 0, 0, 0], 0, 0)  # fmt: skip


@_builder("HOME_POSITION")
def _b_home(srv: Server, i: int, s: Sample) -> bytes:
    (hn, he, hd), (lat, lon, alt) = srv.home(i)
    return wire.spec("HOME_POSITION").pack(round(lat * 1e7), round(lon * 1e7), round(alt * 1e3),
                                           hn, he, hd, (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, s.us)  # fmt: skip


@_builder("GPS_GLOBAL_ORIGIN")
def _b_origin(srv: Server, i: int, s: Sample) -> bytes:
    lat, lon, alt = srv.origins[i]
    return wire.spec("GPS_GLOBAL_ORIGIN").pack(round(lat * 1e7), round(lon * 1e7), round(alt * 1e3),
                                               s.us)  # fmt: skip


@_builder("ALTITUDE")
def _b_altitude(srv: Server, i: int, s: Sample) -> bytes:
    (_, _, d), _, _, _ = s.pos()
    amsl = s.geo()[2]
    return wire.spec("ALTITUDE").pack(s.us, -d, amsl, -d, -d - srv.home_up_m(i), math.nan, math.nan)


@_builder("VFR_HUD")
def _b_vfr(srv: Server, i: int, s: Sample) -> bytes:
    _, (vx, vy, vz), _, thrust = s.pos()
    _, (_, _, yaw), _ = s.att()
    gs = math.hypot(vx, vy)
    thr = round(100 * thrust / srv.plant.thrust_maps[i].max_thrust_n)
    return wire.spec("VFR_HUD").pack(gs, gs, round(math.degrees(yaw)) % 360, thr, s.geo()[2], -vz)


@_builder("GPS_RAW_INT")
def _b_gps(srv: Server, i: int, s: Sample) -> bytes:
    _, (vx, vy, _), _, _ = s.pos()
    lat, lon, alt = s.geo()
    gs = math.hypot(vx, vy)
    cog = round(math.degrees(math.atan2(vy, vx)) % 360 * 100) % 36000 if gs > 0.2 else 0xFFFF
    return wire.spec("GPS_RAW_INT").pack(s.us, mav.GPS_FIX_TYPE_3D_FIX, round(lat * 1e7), round(lon * 1e7),
                                         round(alt * 1e3), 90, 120, round(gs * 100), cog, 12,
                                         round(alt * 1e3), 500, 800, 200, 0, 0)  # fmt: skip


@_builder("ATTITUDE_TARGET")
def _b_att_target(srv: Server, i: int, s: Sample) -> bytes:
    q, thrust = srv.last_command[i]
    return wire.spec("ATTITUDE_TARGET").pack(s.ms, ATT_MASK_ATTITUDE_THRUST, q, 0.0, 0.0, 0.0, thrust)


@_builder("POSITION_TARGET_LOCAL_NED")
def _b_pos_target(srv: Server, i: int, s: Sample) -> bytes:
    tgt = srv.autopilots[i].position_target
    if tgt is None:
        return wire.spec("POSITION_TARGET_LOCAL_NED").pack(s.ms, mav.MAV_FRAME_LOCAL_NED, 0xFFF, *([0.0] * 11))
    n, e, d = frames.paper_to_ned(tgt[0], tgt[1], srv.plant.mappings[i])
    mask = 0xFF8 | 0x400 | 0x800  # position only
    return wire.spec("POSITION_TARGET_LOCAL_NED").pack(s.ms, mav.MAV_FRAME_LOCAL_NED, mask, float(n), float(e),
                                                       float(d), *([0.0] * 8))  # fmt: skip


@_builder("TIMESYNC")
def _b_timesync(srv: Server, i: int, s: Sample) -> bytes:
    # PX4 sends its own timesync requests on the onboard link (tc1 = 0, ts1 = its time [ns]).
    return wire.spec("TIMESYNC").pack(0, s.us * 1000)


@_builder("AUTOPILOT_VERSION")
def _b_version(srv: Server, i: int, s: Sample) -> bytes:
    uid = 0x4D41564C49460000 + srv.sysids[i]  # "MAVLIF" + sysid: distinct per vehicle (MAVSDK #353)
    git = [0x6D, 0x61, 0x76, 0x6C, 0x69, 0x66, 0x74, 0x00]
    return wire.spec("AUTOPILOT_VERSION").pack(CAPABILITIES, FLIGHT_SW_VERSION, FLIGHT_SW_VERSION, 0, 0, git, git,
                                               [0] * 8, 0, 0, uid, [0] * 18)  # fmt: skip


#: Messages a client may ask for with REQUEST_MESSAGE, by id.
REQUESTABLE: dict[int, str] = {wire.spec(n).msg_id: n for n in _BUILDERS}


# --- the payload-swing sensor ---------------------------------------------------------------------------------


class SwingSensor:
    """The payload-sensor component: samples the plant's true swing, adds noise and bias, delays, publishes."""

    def __init__(self, srv: Server) -> None:
        cfg = srv.cfg.swing_sensor
        self.cfg = cfg
        self.period = 1.0 / cfg.rate_hz
        self.next_sample = 0.0
        self.next_heartbeat = 0.0
        self.pending: DelayLine[SwingEstimate] = DelayLine()
        self.seq = 0
        self.sent = 0
        self._rng = np.random.default_rng(cfg.seed)
        self._bias = np.radians(np.array(cfg.bias_deg))
        self._noise = math.radians(cfg.noise_deg)
        self._noise_rate = math.radians(cfg.noise_rate_deg_s)

    def next_due(self) -> float:
        d = self.pending.next_due()
        t = min(self.next_sample, self.next_heartbeat)
        return t if d is None else min(t, d)

    def sample(self, theta: np.ndarray, theta_dot: np.ndarray, t: float) -> SwingEstimate:
        th = theta + self._bias
        thd = theta_dot.copy()
        if self._noise > 0:
            th = th + self._rng.normal(0.0, self._noise, 3)
        if self._noise_rate > 0:
            thd = thd + self._rng.normal(0.0, self._noise_rate, 3)
        est = SwingEstimate(time_usec=round(t * 1e6), theta=tuple(th.tolist()), theta_dot=tuple(thd.tolist()),
                            seq=self.seq)  # fmt: skip
        self.seq += 1
        return est


# --- the server -----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Ready:
    """What a started server listens on (printed by __main__, one line per vehicle)."""

    lines: tuple[str, ...]


class Server:
    """Two PX4-like vehicles over UDP around one ``Plant``. ``open()`` binds, ``run(should_stop)`` loops."""

    def __init__(self, scenario: Scenario, cfg: EmulatorConfig, clock: ClockSettings,
                 now: Callable[[], float] = time.monotonic) -> None:  # fmt: skip
        self.scenario = scenario
        self.cfg = cfg
        self.clock = clock
        self._now = now
        setup = cfg.plant
        start = scenario.start.q
        # Each vehicle's local NED origin at its start position, as PX4 puts it where the vehicle booted.
        mappings = default_mappings(scenario.start, setup.y_axis, math.radians(setup.yaw_deg))
        self.plant = Plant(scenario, replace(setup.plant, mappings=mappings))
        self.dt = self.plant.dt_s
        self.attitude_maps = [AttitudeMap(i, self.plant.mappings[i]) for i in range(2)]
        self.unix_epoch_us = int(time.time() * 1e6)
        # Each vehicle's local NED origin (where it boots) as a global position: its start point placed from
        # the paper frame's origin (config [home]) along the mapping, with PX4's map projection.
        self.origins: list[tuple[float, float, float]] = []
        for i in range(2):
            m0 = replace(self.plant.mappings[i], origin_y_m=0.0, origin_z_m=0.0)
            n, e, d = frames.paper_to_ned(float(start[2 * i]), float(start[2 * i + 1]), m0)
            lat, lon = ned_to_global(float(n), float(e), cfg.home.lat_deg, cfg.home.lon_deg)
            self.origins.append((lat, lon, cfg.home.alt_m - float(d)))
        self.sysids = [1, 2]
        self.autopilots: list[Autopilot] = []
        for i in range(2):
            vm = setup.plant.vehicles[i]
            tm = self.plant.thrust_maps[i]
            defs = param_table(i, self.plant.params, vm.tau_s, vm.tilt_max_rad, vm.hover_thrust_norm, tm.max_thrust_n,
                               setup.plant.physics_rate_hz)  # fmt: skip
            try:
                params = Params(defs, cfg.autopilot.params_of(i))
            except ValueError as exc:
                raise ConfigError(f"vehicle {i}: {exc}") from None
            self.sysids[i] = int(params["MAV_SYS_ID"])
            self.autopilots.append(Autopilot(
                index=i, params=params, plant_params=self.plant.params,
                max_thrust_n=(self.plant.thrust_maps[0].max_thrust_n, self.plant.thrust_maps[1].max_thrust_n),
                home_y_m=float(start[2 * i]), home_z_m=float(start[2 * i + 1]),
            ))  # fmt: skip
        if self.sysids[0] == self.sysids[1]:
            raise ConfigError("autopilot.params.MAV_SYS_ID: the two vehicles need different system ids")
        self.faults = FaultState(cfg.faults)
        self.signing = [VehicleSigning(cfg.signing.keys[i], now) for i in range(2)]
        self.sensor = SwingSensor(self) if cfg.swing_sensor.enabled else None
        self.links: list[list[Link]] = [[], []]
        self.control_sock: socket.socket | None = None
        self.last_command: list[tuple[tuple[float, float, float, float], float]] = [
            (self.attitude_maps[i].quaternion(0.0), 0.0) for i in range(2)
        ]
        self._frozen: list[Sample | None] = [None, None]
        self._samples: list[Sample | None] = [None, None]
        self._acc_cache: tuple[int, np.ndarray] | None = None
        self._pcache: dict[tuple[int, str], bytes] = {}
        self._next_ap = 0.0
        self._ap_period = 1.0 / cfg.autopilot.control_rate_hz
        # Received messages the physics sees later (uplink faults, pipelined answers): (vehicle, link, message,
        # payload); their lockstep gates were credited on arrival.
        self._uplink: DelayLine[tuple[int, Link, Any, bytes]] = DelayLine()
        # Lockstep: per vehicle, the gates still waiting for an answer (state time delivered [ms], emulator
        # time the physics may not pass without the answer [s], wall time it began waiting [s]), and whether
        # the vehicle was released after a timeout. Without the pipeline a gate holds the physics at once.
        self.gates: list[list[list[float]]] = [[], []]
        self.released = [False, False]
        self._gate_key = [-1, -1]  # per vehicle, the newest state time [ms] that opened a gate
        self._late = False  # the setpoint being dispatched comes off the uplink DelayLine, its gate credited
        self.counters: Counter[str] = Counter()
        self.setpoint_drops: list[Counter[str]] = [Counter(), Counter()]
        self._warned: set[str] = set()
        self.pacer = Pacer(clock.paced_speed, clock.max_lag_s, now)
        self.steps = 0
        self._gated_prev = False
        self._was_gated = [False, False]

    # -- setup --

    def open(self) -> Ready:
        """Bind every socket; raises BindError naming the link that could not bind."""
        net = self.cfg.network
        lines = []
        try:
            for i in range(2):
                b, r = net.api_ports(i)
                api = Link("api", i, self._bind(net.bind, b, f"vehicle {i} API link"), (net.remote_host, r),
                           {**DEFAULT_RATES["api"], **self.cfg.telemetry.api}, net.batch)  # fmt: skip
                self.links[i].append(api)
                desc = f"api udp {net.bind}:{api.local_port} -> {net.remote_host}:{r}"
                if net.gcs_enabled:
                    b, r = net.gcs_ports(i)
                    gcs = Link("gcs", i, self._bind(net.bind, b, f"vehicle {i} GCS link"), (net.remote_host, r),
                               {**DEFAULT_RATES["gcs"], **self.cfg.telemetry.gcs}, net.batch)  # fmt: skip
                    self.links[i].append(gcs)
                    desc += f", gcs udp {net.bind}:{gcs.local_port} -> {net.remote_host}:{r}"
                for k, lk in enumerate(self.links[i]):
                    lk.link_id = k
                    self.signing[i].attach(lk.decoder)
                if self.signing[i].active is not None:
                    desc += ", signing on"
                lines.append(f"vehicle {i}: sysid {self.sysids[i]} compid 1, {desc}")
            if net.control_port >= 0:
                self.control_sock = self._bind("127.0.0.1", net.control_port, "sim-control socket")
                lines.append(f"control: udp 127.0.0.1:{self.control_sock.getsockname()[1]} (JSON)")
        except BindError:
            self.close()
            raise
        return Ready(tuple(lines))

    @staticmethod
    def _bind(host: str, port: int, what: str) -> socket.socket:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.bind((host, port))
        except OSError as exc:
            s.close()
            reason = "address already in use" if exc.errno == 98 else (exc.strerror or str(exc))
            raise BindError(f"cannot bind UDP {host}:{port} for the {what}: {reason}") from None
        s.setblocking(False)
        with contextlib.suppress(OSError):
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        return s

    def close(self) -> None:
        for links in self.links:
            for link in links:
                link.sock.close()
        if self.control_sock is not None:
            self.control_sock.close()

    def links_of(self, i: int) -> list[Link]:
        return self.links[i]

    # -- state helpers --

    @property
    def t(self) -> float:
        return self.plant.t_s

    def view(self, i: int) -> VehicleView:
        return VehicleView(self.plant.plane_kinematics(i), self.plant.on_support(i))

    def accelerations(self) -> np.ndarray:
        k = self.plant.step_count
        if self._acc_cache is None or self._acc_cache[0] != k:
            self._acc_cache = (k, self.plant.accelerations())
        return self._acc_cache[1]

    def home(self, i: int) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """(home in local NED [m], home global (lat, lon, alt AMSL))."""
        ap = self.autopilots[i]
        n, e, d = (float(v) for v in frames.paper_to_ned(ap.home_y_m, ap.home_z_m, self.plant.mappings[i]))
        lat0, lon0, alt0 = self.origins[i]
        lat, lon = ned_to_global(n, e, lat0, lon0)
        return (n, e, d), (lat, lon, alt0 - d)

    def home_up_m(self, i: int) -> float:
        """Height of vehicle i's home above its local origin [m]."""
        ap = self.autopilots[i]
        return ap.home_z_m - self.plant.mappings[i].origin_z_m

    def sample(self, i: int) -> Sample:
        s = self._samples[i]
        if s is None or s.t != self.plant.t_s:
            s = self._samples[i] = Sample(self, i)
        return s

    # -- sending --

    def _payload(self, i: int, name: str, s: Sample) -> bytes:
        key = (i, name)
        p = self._pcache.get(key)
        if p is None:
            p = self._pcache[key] = _BUILDERS[name](self, i, s)
        return p

    def emit(self, link: Link, name: str, payload: bytes, compid: int = AUTOPILOT_COMPONENT_ID,
             content_ms: int = -1) -> None:  # fmt: skip
        """Queue one message on a link, through the fault layer (loss, latency, jitter, duplicates, reorder)."""
        i = link.vehicle
        faults = self.faults
        dues: tuple[float, ...] | None = None
        if faults.down_active[i]:
            dues = faults.deliveries(i, False, self.t, link)
            if not dues:
                return
        sg = self.signing[i].active
        if sg is None:
            fr = wire.frame(wire.spec(name), payload, link.seq(compid), self.sysids[i], compid)
        else:
            fr = sg.frame(wire.spec(name), payload, link.seq(compid), self.sysids[i], compid, link.link_id)
        if dues is None:
            link.out.append((fr, content_ms))
            return
        t = self.t
        for due in dues:
            if due > t + _EPS_T:
                link.delayed.push(due, (fr, content_ms))
            else:
                link.out.append((fr, content_ms))

    def statustext(self, i: int, severity: int, text: str) -> None:
        payload = wire.spec("STATUSTEXT").pack(severity, text.encode("ascii", "replace")[:50], 0, 0)
        for link in self.links[i]:
            self.emit(link, "STATUSTEXT", payload)
        log.info("vehicle %d: %s", i, text)

    def heartbeat_now(self, i: int) -> None:
        payload = _BUILDERS["HEARTBEAT"](self, i, self.sample(i))
        for link in self.links[i]:
            self.emit(link, "HEARTBEAT", payload)

    def _flush(self, i: int) -> None:
        """Send vehicle i's queued messages (the API link's stay queued while ``_holding``); a delivered state
        datagram on the API link opens a lockstep gate."""
        t = self.t
        hold = self._holding(i)
        for link in self.links[i]:
            if len(link.delayed):
                # Sent before what was queued this instant: delivered ahead of it.
                link.out[:0] = link.delayed.pop_due(t)
            if hold and link.kind == "api":
                continue
            newest = link.flush()
            if newest >= 0 and link.kind == "api":
                self._open_gate(i, link, newest)

    def _gate_due(self, i: int) -> bool:
        """Vehicle i's oldest open gate must be answered before the physics passes now."""
        gates = self.gates[i]
        return bool(gates) and gates[0][1] <= self.t + _EPS_T

    def _holding(self, i: int) -> bool:
        """Pipelined lockstep: vehicle i's API link holds the state of now until the controller has answered
        the previous state (due now), so it sees one new state per answer, never two at once, whatever the
        relative speed of the two processes."""
        return self._gate_due(i) and self.gated(i)

    def _open_gate(self, i: int, link: Link, key_ms: int) -> None:
        """A state datagram reached vehicle i's API link: its answer is due before the physics passes
        ``t`` (no pipeline) or ``t`` plus one period of the position stream (pipeline: the answer is
        applied then, whenever it arrives, so the run stays deterministic)."""
        if self.clock.mode is not ClockMode.LOCKSTEP:
            return
        if key_ms <= self._gate_key[i]:
            # A state no newer than one already delivered (a duplicate, a late reordered copy, a frozen
            # sample): the controller has nothing new to answer.
            return
        self._gate_key[i] = key_ms
        gates = self.gates[i]
        if not self.gated(i):
            gates.clear()  # nothing waits while the vehicle runs free: keep only the newest
        delay = 0.0
        if self.clock.lockstep_pipeline:
            st = link.streams.get(GATE_STREAM)
            delay = st.interval if st is not None and 0.0 < st.interval < 1.0 else 0.0
        gates.append([float(key_ms), self.t + delay, self._now()])

    def flush_all(self) -> None:
        for i in range(2):
            self._flush(i)

    # -- the tick: everything due at the current emulator time --

    def tick(self) -> None:
        t = self.t
        self._pcache.clear()
        self._deliver_uplink()
        if t >= self._next_ap - _EPS_T:
            self._next_ap += self._ap_period
            if self._next_ap <= t:
                self._next_ap = t + self._ap_period
            for i in range(2):
                self.update_vehicle(i)
        if self.sensor is not None:
            self._sensor_tick(t)
        for i in range(2):
            frozen = self.faults.freeze[i]
            if frozen and self._frozen[i] is None:
                self._frozen[i] = self.sample(i)
            elif not frozen:
                self._frozen[i] = None
            for link in self.links[i]:
                if link.stream_due > t + _EPS_T:
                    continue
                for st in link.streams.values():
                    if st.next_due > t + _EPS_T:
                        continue
                    st.next_due += st.interval
                    if st.next_due <= t + _EPS_T:
                        st.next_due = t + st.interval
                    self._send_stream(i, link, st.name)
                link.refresh_due()
            self._flush(i)

    def _send_stream(self, i: int, link: Link, name: str) -> None:
        state = name in STATE_STREAMS
        if state and self.faults.freeze[i]:
            if self.faults.freeze_mode == "silent":
                return
            s = self._frozen[i]
            assert s is not None
            payload = _BUILDERS[name](self, i, s)
            self.emit(link, name, payload, content_ms=s.ms if name in GATE_STREAMS else -1)
            return
        s = self.sample(i)
        self.emit(link, name, self._payload(i, name, s), content_ms=s.ms if name in GATE_STREAMS else -1)

    def _sensor_tick(self, t: float) -> None:
        sn = self.sensor
        assert sn is not None
        cfg = sn.cfg
        links = [lk for lk in self.links[cfg.vehicle] if lk.kind in cfg.links]
        stopped = self.faults.swing_stopped
        if t >= sn.next_heartbeat - _EPS_T:
            sn.next_heartbeat = max(sn.next_heartbeat + 1.0, t + _EPS_T)
            if not stopped:
                hb = wire.spec("HEARTBEAT").pack(mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID, 0, 0,
                                                 mav.MAV_STATE_ACTIVE, 3)  # fmt: skip
                for lk in links:
                    self.emit(lk, "HEARTBEAT", hb, compid=cfg.component_id)
        if t >= sn.next_sample - _EPS_T:
            sn.next_sample += sn.period
            if sn.next_sample <= t:
                sn.next_sample = t + sn.period
            if not stopped:
                th, thd = self.plant.swing()
                sn.pending.push(t + cfg.delay_s, sn.sample(th, thd, t))
        for est in sn.pending.pop_due(t):
            if stopped:
                continue
            payload = wire.spec("DEBUG_FLOAT_ARRAY").pack(*encode_swing(est))
            for lk in links:
                self.emit(lk, "DEBUG_FLOAT_ARRAY", payload, compid=cfg.component_id)
            sn.sent += 1

    def update_vehicle(self, i: int, report: bool = True) -> None:
        """Run vehicle i's autopilot now and apply its command; report what changed (unless a command's
        ACK must go first: then the caller reports after it)."""
        ap = self.autopilots[i]
        cmd = ap.update(self.t, self.view(i))
        if cmd is not None:
            self.apply(i, cmd)
        if report:
            self.report(i)

    def report(self, i: int) -> None:
        ap = self.autopilots[i]
        for sev, text in ap.events:
            self.statustext(i, sev, text)
        ap.events.clear()
        if ap.changed:
            ap.changed = False
            self.heartbeat_now(i)

    def apply(self, i: int, cmd: PlaneCommand | AttitudeCommand) -> None:
        try:
            if isinstance(cmd, AttitudeCommand):
                self.plant.command_attitude(i, cmd.q, cmd.thrust_norm)
                self.last_command[i] = (cmd.q, cmd.thrust_norm)
            else:
                self.plant.command_plane(i, cmd.phi_rad, cmd.thrust_n)
                self.last_command[i] = (self.attitude_maps[i].quaternion(cmd.phi_rad),
                                        self.plant.thrust_maps[i].to_normalised(cmd.thrust_n))  # fmt: skip
        except ValueError as exc:
            # Cannot happen for validated input; the plant's own check is the last guard.
            self.counters["plant_rejected"] += 1
            self._warn_once(f"plant{i}", f"vehicle {i}: plant refused a command: {exc}")

    # -- receiving --

    def poll(self, timeout: float, busy_s: float = 0.0) -> None:
        """Wait up to ``timeout`` wall seconds for datagrams and handle every one that arrived; look without
        sleeping for the first ``busy_s`` of them (a lockstep gate: see ``_wait_gates``)."""
        socks = [lk.sock for links in self.links for lk in links]
        if self.control_sock is not None:
            socks.append(self.control_sock)
        try:
            ready = wait_readable(socks, timeout, busy_s)
        except InterruptedError:
            return
        for sock in ready:
            if sock is self.control_sock:
                self._control()
                continue
            link = self._link_by_sock[sock]
            for _ in range(256):  # bounded: a flood cannot starve the physics
                try:
                    data, addr = sock.recvfrom(65535)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    break
                self._datagram(link, data, addr)
        self.flush_all()

    def _datagram(self, link: Link, data: bytes, addr: tuple[str, int]) -> None:
        if link.partner is None:
            link.partner = (addr[0], addr[1])
            log.info("vehicle %d %s link: partner %s:%d", link.vehicle, link.kind, addr[0], addr[1])
        before = link.decoder.stats.dropped_frames + link.decoder.stats.garbage_bytes
        msgs = link.decoder.datagram(data)
        dropped = link.decoder.stats.dropped_frames + link.decoder.stats.garbage_bytes - before
        if dropped:
            self._log_drops(link)
        i = link.vehicle
        if link.decoder.stats.signature_rejected:
            text = self.signing[i].report_due()
            if text is not None:
                self.statustext(i, SEV_WARNING, text)
        if not self.faults.up_active[i]:
            for msg, payload in msgs:
                self._dispatch(i, link, msg, payload)
            return
        t = self.t
        for msg, payload in msgs:
            dues = self.faults.deliveries(i, True, t, i)
            if len(dues) == 1 and dues[0] <= t + _EPS_T:
                self._dispatch(i, link, msg, payload)
                continue
            # Lost, late or doubled. The lockstep gate counts what the client sent: the controller did answer
            # (a lost setpoint still closes its gate; the physics just never sees it), so these faults do not
            # stall a lockstep run; the physics sees the message when it arrives, if ever.
            sp = self._setpoint_for(i, msg, payload, credit_gate=True)
            if sp is False:
                continue
            for due in dues:
                self._uplink.push(due, (i, link, msg, payload))

    def _log_drops(self, link: Link) -> None:
        now = self._now()
        st = link.decoder.stats
        if now - link.last_drop_log >= 1.0:
            total = st.dropped_frames + st.garbage_bytes
            log.warning("vehicle %d %s link: dropped input (%d frames + %d garbage bytes so far; last: %s)",
                        link.vehicle, link.kind, st.dropped_frames, st.garbage_bytes, st.last_error)  # fmt: skip
            link.last_drop_log = now
            link.logged_drops = total

    def _deliver_uplink(self) -> None:
        """Hand over the held messages whose time has come (their lockstep gates were credited on arrival)."""
        for item in self._uplink.pop_due(self.t):
            self._dispatch(*item, late=True)

    def _dispatch(self, i: int, link: Link, msg: Any, payload: bytes, late: bool = False) -> None:
        name = msg.get_type()
        handler = _HANDLERS.get(name)
        if handler is None:
            self.counters["ignored_messages"] += 1
            return
        self._late = late
        handler(self, i, link, msg, payload)
        self._late = False

    def _for_me(self, i: int, target_system: int, target_component: int, allow_broadcast: bool = False) -> bool:
        ok_sys = target_system == self.sysids[i] or (allow_broadcast and target_system == 0)
        return ok_sys and target_component in (AUTOPILOT_COMPONENT_ID, COMPONENT_ID_ALL)

    def _warn_once(self, key: str, text: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            log.warning("%s", text)

    # -- commands --

    def ack(self, link: Link, command: int, result: Result, msg: Any) -> None:
        payload = wire.spec("COMMAND_ACK").pack(command, int(result), 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
        self.emit(link, "COMMAND_ACK", payload)
        self.counters[f"ack_{result.name.lower()}"] += 1

    def on_command(self, i: int, link: Link, msg: Any, params: tuple[float, ...], command: int) -> None:
        tc = msg.target_component
        allow_bcast = command in BROADCAST_OK_COMMANDS
        sn = self.sensor
        if (sn is not None and i == sn.cfg.vehicle and msg.target_system == self.sysids[i]
                and tc == sn.cfg.component_id):  # fmt: skip
            # The sensor component answers, as any MAVLink component must, and supports no command.
            payload = wire.spec("COMMAND_ACK").pack(command, int(Result.UNSUPPORTED), 0, 0, msg.get_srcSystem(),
                                                    msg.get_srcComponent())  # fmt: skip
            self.emit(link, "COMMAND_ACK", payload, compid=sn.cfg.component_id)
            return
        if not self._for_me(i, msg.target_system, tc, allow_bcast):
            # PX4 evaluate_target_ok: ignore silently (no ack), only a log line.
            self.counters["ignored_commands"] += 1
            log.debug("vehicle %d: ignore command %d for %d/%d", i, command, msg.target_system, tc)
            return
        res = self._command(i, link, command, params, msg)
        self.ack(link, command, res, msg)
        self.report(i)  # the STATUSTEXT reasons and the extra HEARTBEAT after the ack

    def _command(self, i: int, link: Link, command: int, p: tuple[float, ...], msg: Any) -> Result:
        ap = self.autopilots[i]
        t = self.t
        if command == Cmd.COMPONENT_ARM_DISARM:
            res = ap.command_arm_disarm(p[0], p[1], t, self.view(i))
            self.update_vehicle(i, report=False)
            return res
        if command == Cmd.DO_SET_MODE:
            try:
                mode = mode_from_set_mode(p[0], p[1], p[2])
            except UnsupportedModeError:
                ap.events.append((SEV_CRITICAL, "Unsupported auto mode"))
                return Result.TEMPORARILY_REJECTED  # Commander: main_ret DENIED -> TEMPORARILY_REJECTED
            except ValueError as exc:
                self._reject(i, "command", str(exc))
                return Result.DENIED
            res = ap.set_mode(mode, t)
            self.update_vehicle(i, report=False)
            return res
        if command == Cmd.NAV_TAKEOFF:
            alt = p[6]
            rel: float | None = None
            if math.isfinite(alt):
                rel = alt - self.home(i)[1][2]  # param7 is an altitude AMSL
                if not 0.1 <= rel <= 1000.0:
                    self._reject(i, "command", f"takeoff altitude {alt:g} m AMSL out of range")
                    return Result.DENIED
            elif not math.isnan(alt):
                self._reject(i, "command", "takeoff altitude is infinite")
                return Result.DENIED
            res = ap.takeoff(rel, t)
            self.update_vehicle(i, report=False)
            return res
        if command == Cmd.NAV_LAND:
            res = ap.land(t)
            self.update_vehicle(i, report=False)
            return res
        if command == Cmd.REQUEST_MESSAGE:
            if not (math.isfinite(p[0]) and p[0] == int(p[0])):
                self._reject(i, "command", f"REQUEST_MESSAGE id {p[0]!r} is not an integer")
                return Result.DENIED
            return self._request_message(i, link, int(p[0]))
        if command == Cmd.REQUEST_AUTOPILOT_CAPABILITIES:
            return self._request_message(i, link, wire.spec("AUTOPILOT_VERSION").msg_id)
        if command == Cmd.GET_HOME_POSITION:
            return self._request_message(i, link, wire.spec("HOME_POSITION").msg_id)
        if command == Cmd.SET_MESSAGE_INTERVAL:
            return self._set_interval(i, link, p[0], p[1])
        if command == Cmd.GET_MESSAGE_INTERVAL:
            if not math.isfinite(p[0]):
                return Result.DENIED
            name = REQUESTABLE.get(int(p[0]))
            st = link.streams.get(name) if name else None
            interval = -1 if st is None or st.interval == 0 else round(st.interval * 1e6)
            self.emit(link, "MESSAGE_INTERVAL", wire.spec("MESSAGE_INTERVAL").pack(int(p[0]) & 0xFFFF, interval))
            return Result.ACCEPTED
        self.counters["unsupported_commands"] += 1
        return Result.UNSUPPORTED

    def _request_message(self, i: int, link: Link, msg_id: int) -> Result:
        name = REQUESTABLE.get(msg_id)
        if name is None:
            return Result.DENIED  # PX4: DENIED when no stream can send it
        s = self.sample(i)
        content = s.ms if name in GATE_STREAMS else -1
        self.emit(link, name, _BUILDERS[name](self, i, s), content_ms=content)
        return Result.ACCEPTED

    def _set_interval(self, i: int, link: Link, msg_id_f: float, interval_f: float) -> Result:
        if not (math.isfinite(msg_id_f) and math.isfinite(interval_f)) or msg_id_f != int(msg_id_f):
            self._reject(i, "command", "SET_MESSAGE_INTERVAL needs a finite message id and interval")
            return Result.DENIED
        name = REQUESTABLE.get(int(msg_id_f))
        if name is None or name == "AUTOPILOT_VERSION":
            return Result.FAILED  # PX4: FAILED when the stream is unknown
        st = link.streams.get(name)
        if st is None:
            st = link.streams[name] = Stream(name, 0.0)
        if interval_f == 0:
            st.set_interval(st.default_interval, self.t)
        elif interval_f < 0:
            if interval_f != -1:
                return Result.DENIED
            st.set_interval(0.0, self.t)
        else:
            # PX4 caps a stream at the link's loop rate; 1 ms is the emulator's floor.
            st.set_interval(max(interval_f * 1e-6, 1e-3), self.t)
        link.refresh_due()
        return Result.ACCEPTED

    def _reject(self, i: int, kind: str, why: str) -> None:
        self.counters[f"rejected_{kind}"] += 1
        self._warn_once(f"{kind}:{why}", f"vehicle {i}: dropped {kind}: {why}")

    # -- setpoints --

    def _drop_setpoint(self, i: int, reason: str) -> bool:
        self.setpoint_drops[i][reason] += 1
        key = f"sp{i}:{reason}"
        if key not in self._warned:
            self._warned.add(key)
            log.warning("vehicle %d: dropped setpoint (%s); further ones are counted", i, reason)
            if reason != "not for this vehicle":
                self.statustext(i, SEV_WARNING, f"setpoint rejected: {reason}"[:50])
        return False

    def _setpoint_for(self, i: int, msg: Any, payload: bytes, credit_gate: bool) -> Setpoint | bool | None:
        """Validate a setpoint message; None if the message is not a setpoint, False if dropped."""
        name = msg.get_type()
        if name == "SET_ATTITUDE_TARGET":
            sp: Setpoint | bool = self._attitude_setpoint(i, msg, payload)
            stamp = msg.time_boot_ms
        elif name == "SET_POSITION_TARGET_LOCAL_NED":
            sp = self._position_setpoint(i, msg)
            stamp = msg.time_boot_ms
        else:
            return None
        if sp is not False and credit_gate:
            self._credit_gate(i, stamp)
        return sp

    def _credit_gate(self, i: int, stamp_ms: int) -> float:
        """Close every gate of vehicle i that a setpoint stamped ``stamp_ms`` answers; returns the emulator
        time the setpoint takes effect (the newest answered gate's due time; -inf if it answers none)."""
        self.released[i] = False
        gates = self.gates[i]
        due = -math.inf
        while gates and stamp_ms >= gates[0][0]:
            due = gates.pop(0)[1]
        return due

    def _setpoint_target_ok(self, i: int, msg: Any) -> bool:
        # PX4 (mavlink_receiver.cpp): target system and component must match or be 0.
        return msg.target_system in (0, self.sysids[i]) and msg.target_component in (0, AUTOPILOT_COMPONENT_ID)

    def _attitude_setpoint(self, i: int, msg: Any, payload: bytes) -> AttitudeSetpoint | bool:
        if not self._setpoint_target_ok(i, msg):
            return self._drop_setpoint(i, "not for this vehicle")
        mask = msg.type_mask
        w, x, y, z = msg.q
        thrust = msg.thrust
        tb0, tb1, tb2 = msg.thrust_body
        if mask & ATT_IGNORE_ATTITUDE:
            rates = not (mask & ATT_IGNORE_ROLL_RATE) and not (mask & ATT_IGNORE_PITCH_RATE)
            return self._drop_setpoint(i, "body-rate setpoints unsupported" if rates else "no attitude")
        if mask & ATT_THRUST_BODY_SET:
            if not all(math.isfinite(v) for v in (tb0, tb1, tb2)):
                return self._drop_setpoint(i, "non-finite thrust_body")
            thrust = -tb2  # multicopter: collective thrust along body -z (PX4 copies thrust_body)
        elif mask & ATT_IGNORE_THROTTLE:
            return self._drop_setpoint(i, "no thrust (PX4 PR #27627)")
        q = (w, x, y, z)
        if not all(math.isfinite(v) for v in q) or not math.isfinite(thrust):
            return self._drop_setpoint(i, "non-finite attitude or thrust")
        norm = math.sqrt(w * w + x * x + y * y + z * z)
        if abs(norm - 1.0) > QUATERNION_NORM_TOL:
            return self._drop_setpoint(i, "quaternion not unit norm")
        if not 0.0 <= thrust <= 1.0:
            return self._drop_setpoint(i, "thrust outside 0..1")
        return AttitudeSetpoint(q=q, thrust=float(thrust))

    def _position_setpoint(self, i: int, msg: Any) -> PositionSetpoint | VelocitySetpoint | bool:
        if not self._setpoint_target_ok(i, msg):
            return self._drop_setpoint(i, "not for this vehicle")
        mask = msg.type_mask
        frame = msg.coordinate_frame
        if frame not in (mav.MAV_FRAME_LOCAL_NED, mav.MAV_FRAME_BODY_NED):
            return self._drop_setpoint(i, "coordinate frame unsupported")
        use_pos = frame == mav.MAV_FRAME_LOCAL_NED and (mask & (POS_IGNORE_X | POS_IGNORE_Y | POS_IGNORE_Z)) != 7
        vel_bits = POS_IGNORE_VX | POS_IGNORE_VY | POS_IGNORE_VZ
        acc_bits = POS_IGNORE_AX | POS_IGNORE_AY | POS_IGNORE_AZ
        use_vel = (mask & vel_bits) != vel_bits
        use_acc = (mask & acc_bits) != acc_bits
        if use_acc and mask & POS_FORCE_SET:
            return self._drop_setpoint(i, "force setpoints unsupported")
        m = self.plant.mappings[i]
        (cn, ce, cd), (cvn, cve, cvd), _, _ = self.sample(i).pos()
        if use_pos:
            vals = [msg.x, msg.y, msg.z]
            bits = (POS_IGNORE_X, POS_IGNORE_Y, POS_IGNORE_Z)
            cur = (cn, ce, cd)
            ned = [cur[k] if mask & bits[k] else vals[k] for k in range(3)]
            if not all(math.isfinite(v) and abs(v) < 1e4 for v in ned):
                return self._drop_setpoint(i, "position non-finite or out of range")
            y, z, _ = frames.ned_to_paper(np.array(ned), m)
            return PositionSetpoint(y_m=y, z_m=z)
        if use_vel:
            vals = [msg.vx, msg.vy, msg.vz]
            bits = (POS_IGNORE_VX, POS_IGNORE_VY, POS_IGNORE_VZ)
            cur = (cvn, cve, cvd)
            v = [cur[k] if mask & bits[k] else vals[k] for k in range(3)]
            if not all(math.isfinite(c) and abs(c) < 100.0 for c in v):
                return self._drop_setpoint(i, "velocity non-finite or out of range")
            if frame == mav.MAV_FRAME_BODY_NED:  # rotated by the heading only (PX4)
                yaw = m.yaw_rad
                v = [math.cos(yaw) * v[0] - math.sin(yaw) * v[1], math.sin(yaw) * v[0] + math.cos(yaw) * v[1], v[2]]
            yd, zd, _ = frames.ned_velocity_to_paper(np.array(v), m)
            return VelocitySetpoint(y_dot_m_s=yd, z_dot_m_s=zd)
        if use_acc:
            return self._drop_setpoint(i, "acceleration setpoints unsupported")
        return self._drop_setpoint(i, "SET_POSITION_TARGET_LOCAL_NED invalid")

    def on_setpoint(self, i: int, link: Link, msg: Any, payload: bytes) -> None:
        sp = self._setpoint_for(i, msg, payload, credit_gate=False)
        if sp is None or sp is False:
            return
        assert not isinstance(sp, bool)
        if not self._late:  # a late one (uplink faults, pipeline) had its gate credited on arrival
            due = self._credit_gate(i, msg.time_boot_ms)
            if due > self.t + _EPS_T:
                # Pipelined lockstep: the answer to the state of instant t acts one stream period after t.
                self._uplink.push(due, (i, link, msg, payload))
                return
        ap = self.autopilots[i]
        if ap.accept_setpoint(sp, self.t):
            assert isinstance(sp, AttitudeSetpoint)
            self.apply(i, AttitudeCommand(sp.q, sp.thrust))
        self.counters["setpoints"] += 1

    # -- parameters and missions --

    def _param_value(self, link: Link, i: int, name: str, msg: Any | None = None) -> None:
        params = self.autopilots[i].params
        d = params.defs[name]
        v = params[name]
        pid = name.encode("ascii")
        if d.ptype is ParamType.INT32:
            # Bytewise, exactly: the int32's bytes in the float field (PX4), packed without a float detour.
            head = struct.pack("<iHH16sB", int(v), len(params), params.index(name), pid, int(d.ptype))
            payload = head.rstrip(b"\x00") or b"\x00"
        else:
            payload = wire.spec("PARAM_VALUE").pack(pid, float(v), int(d.ptype), len(params), params.index(name))
        self.emit(link, "PARAM_VALUE", payload)

    def on_param_request_list(self, i: int, link: Link, msg: Any, payload: bytes) -> None:
        if not self._for_me(i, msg.target_system, msg.target_component):
            return
        for name in self.autopilots[i].params.names:
            self._param_value(link, i, name)

    def on_param_request_read(self, i: int, link: Link, msg: Any, payload: bytes) -> None:
        if not self._for_me(i, msg.target_system, msg.target_component):
            return
        params = self.autopilots[i].params
        if msg.param_index >= 0:
            if msg.param_index < len(params):
                self._param_value(link, i, params.names[msg.param_index])
            return
        name = param_id_str(msg.param_id)
        if name in params:
            self._param_value(link, i, name)
        else:
            self.counters["unknown_param_reads"] += 1

    def on_param_set(self, i: int, link: Link, msg: Any, payload: bytes) -> None:
        if not self._for_me(i, msg.target_system, msg.target_component):
            return
        params = self.autopilots[i].params
        name = param_id_str(msg.param_id)
        if name not in params:
            self.statustext(i, SEV_WARNING, f"unknown param: {name}")
            return
        d = params.defs[name]
        # Decode from the raw bytes (PARAM_SET's float comes first on the wire), so any int32 survives.
        raw = payload[:4].ljust(4, b"\x00")
        value = struct.unpack("<i", raw)[0] if d.ptype is ParamType.INT32 else struct.unpack("<f", raw)[0]
        err = params.set(name, value)
        if err:
            self.counters["rejected_param_sets"] += 1
            self.statustext(i, SEV_WARNING, err[:50])
        # PX4 answers every PARAM_SET of a known parameter with PARAM_VALUE (the new value, or the old one).
        self._param_value(link, i, name)
        if not err and name == "MAV_SYS_ID":
            self.statustext(i, SEV_WARNING, "MAV_SYS_ID applies after a restart")

    def on_mission_request_list(self, i: int, link: Link, msg: Any, payload: bytes) -> None:
        if not self._for_me(i, msg.target_system, msg.target_component):
            return
        # No missions, fences or rally points: an empty list, so QGC finishes connecting at once.
        out = wire.spec("MISSION_COUNT").pack(msg.get_srcSystem(), msg.get_srcComponent(), 0, msg.mission_type, 0)
        self.emit(link, "MISSION_COUNT", out)

    def on_mission_count(self, i: int, link: Link, msg: Any, payload: bytes) -> None:
        if not self._for_me(i, msg.target_system, msg.target_component):
            return
        result = mav.MAV_MISSION_ACCEPTED if msg.count == 0 else mav.MAV_MISSION_UNSUPPORTED
        if msg.count:
            self.statustext(i, SEV_WARNING, "missions are not supported by the emulator")
        self._mission_ack(link, msg, result)

    def on_mission_clear_all(self, i: int, link: Link, msg: Any, payload: bytes) -> None:
        if self._for_me(i, msg.target_system, msg.target_component):
            self._mission_ack(link, msg, mav.MAV_MISSION_ACCEPTED)

    def on_mission_request(self, i: int, link: Link, msg: Any, payload: bytes) -> None:
        if self._for_me(i, msg.target_system, msg.target_component):
            self._mission_ack(link, msg, mav.MAV_MISSION_INVALID_SEQUENCE)

    def _mission_ack(self, link: Link, msg: Any, result: int) -> None:
        out = wire.spec("MISSION_ACK").pack(msg.get_srcSystem(), msg.get_srcComponent(), result,
                                            getattr(msg, "mission_type", 0), 0)  # fmt: skip
        self.emit(link, "MISSION_ACK", out)

    # -- other messages --

    def on_timesync(self, i: int, link: Link, msg: Any, payload: bytes) -> None:
        if msg.tc1 == 0:  # a request: answer with our time [ns] (PX4 MavlinkTimesync)
            out = wire.spec("TIMESYNC").pack(round(self.t * 1e9), msg.ts1)
            self.emit(link, "TIMESYNC", out)

    def on_ping(self, i: int, link: Link, msg: Any, payload: bytes) -> None:
        if msg.target_system == 0 and msg.target_component == 0:
            out = wire.spec("PING").pack(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent())
            self.emit(link, "PING", out)

    def on_setup_signing(self, i: int, link: Link, msg: Any, payload: bytes) -> None:
        # PX4 applies it only if broadcast or addressed to it (docs "Key Provisioning"); it sends no ACK.
        if not self._for_me(i, msg.target_system, msg.target_component, allow_broadcast=True):
            return
        text = self.signing[i].setup_signing(msg, self.autopilots[i].armed)
        self.counters["setup_signing"] += 1
        self.statustext(i, SEV_WARNING if "rejected" in text else SEV_INFO, text)

    def on_set_mode(self, i: int, link: Link, msg: Any, payload: bytes) -> None:
        # SET_MODE (#11) becomes DO_SET_MODE(base_mode, main, sub) (mavlink_receiver.cpp); Commander acks it.
        if msg.target_system != self.sysids[i]:
            return
        main, sub = decode_custom_mode(msg.custom_mode)
        fake = _Cmd(msg.target_system, AUTOPILOT_COMPONENT_ID, msg.get_srcSystem(), msg.get_srcComponent())
        res = self._command(i, link, Cmd.DO_SET_MODE, (float(msg.base_mode), float(main), float(sub)) + (math.nan,) * 4,
                            fake)  # fmt: skip
        self.ack(link, Cmd.DO_SET_MODE, res, fake)
        self.report(i)

    # -- sim control (JSON over loopback UDP) --

    def _control(self) -> None:
        assert self.control_sock is not None
        for _ in range(64):
            try:
                data, addr = self.control_sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError, OSError):
                return
            try:
                req = json.loads(data.decode("utf-8"))
                if not isinstance(req, dict):
                    raise ValueError("request must be a JSON object")
                reply = self.control(req)
            except (ValueError, UnicodeDecodeError) as exc:
                reply = {"ok": False, "error": str(exc)}
            with contextlib.suppress(OSError):
                self.control_sock.sendto(json.dumps(reply).encode("utf-8"), addr)

    def control(self, req: dict[str, Any]) -> dict[str, Any]:
        """Answer one sim-control request (docs/emulator.md): ping, state, stats, fault."""
        cmd = req.get("cmd")
        if cmd == "ping":
            return {"ok": True, "t_s": self.t}
        if cmd == "state":
            st = self.plant.paper_state()
            vehicles = []
            for i in range(2):
                ap = self.autopilots[i]
                vehicles.append({
                    "sysid": self.sysids[i], "armed": ap.armed, "mode": ap.nav_mode.label,
                    "user_mode": ap.user_mode.label, "failsafe": ap.in_failsafe, "on_support": self.plant.on_support(i),
                    "phi_rad": self.plant.attitude_rad(i), "thrust_n": self.plant.thrust_n(i),
                    "params": {n: ap.params[n] for n in ap.params.names},
                })  # fmt: skip
            return {"ok": True, "t_s": self.t, "q": st.q.tolist(), "q_dot": st.q_dot.tolist(), "vehicles": vehicles}
        if cmd == "stats":
            return {"ok": True, **self.stats()}
        if cmd == "fault":
            return {"ok": True, "faults": self.faults.apply(req)}
        raise ValueError(f"unknown cmd {cmd!r} (ping, state, stats, fault)")

    def stats(self) -> dict[str, Any]:
        wall = self.pacer.wall_elapsed()
        return {
            "t_s": self.t,
            "steps": self.steps,
            "wall_s": wall,
            "speed": self.t / wall if wall > 0 else 0.0,
            "overruns": self.pacer.overruns,
            "counters": dict(self.counters),
            "setpoint_drops": [dict(c) for c in self.setpoint_drops],
            "setpoints_accepted": [ap.setpoints_accepted for ap in self.autopilots],
            "links": [
                {"vehicle": lk.vehicle, "kind": lk.kind, "rx": lk.decoder.stats.as_dict(), "tx_frames": lk.tx_frames,
                 "tx_datagrams": lk.tx_datagrams, "tx_errors": lk.tx_errors,
                 "partner": list(lk.partner) if lk.partner else None}
                for links in self.links for lk in links
            ],
            "lockstep": {"released": list(self.released), "timeouts": self.counters.get("lockstep_timeouts", 0),
                         "pipeline": self.clock.lockstep_pipeline},
            "swing_sent": self.sensor.sent if self.sensor else 0,
            "signing": [sg.describe() for sg in self.signing],
            "faults": self.faults.describe(),
        }  # fmt: skip

    # -- the loop --

    def _next_event(self) -> float:
        t = self._next_ap
        for links in self.links:
            for lk in links:
                t = min(t, lk.next_due())
        if self.sensor is not None:
            t = min(t, self.sensor.next_due())
        d = self._uplink.next_due()
        if d is not None:
            t = min(t, d)
        return t

    def gated(self, i: int) -> bool:
        """Whether lockstep must wait for vehicle i: armed, flying OFFBOARD, not released after a timeout."""
        ap = self.autopilots[i]
        return ap.armed and ap.nav_mode is Px4Mode.OFFBOARD and not self.released[i]

    def run(self, should_stop: Callable[[], bool]) -> None:
        """Run until ``should_stop()`` (checked at least every 50 ms of wall time)."""
        self._link_by_sock = {lk.sock: lk for links in self.links for lk in links}
        lockstep = self.clock.mode is ClockMode.LOCKSTEP
        self.pacer.rebase(self.t)
        self.tick()
        while not should_stop():
            t_next = self._next_event()
            n = max(1, math.ceil((t_next - self.t) / self.dt - 1e-6))
            target = (self.plant.step_count + n) * self.dt
            if lockstep and (self.gated(0) or self.gated(1)):
                self._wait_gates(should_stop)
                self._gated_prev = True
                self.poll(0.0)
                # Answers that take effect now (pipelined gates) act before the physics steps on.
                self._deliver_uplink()
            else:
                self._was_gated = [False, False]
                if self._gated_prev:
                    self._gated_prev = False
                    self.pacer.rebase(self.t)
                self._wait_until(self.pacer.deadline(target), should_stop)
                self.pacer.behind(target)
            self.plant.step(n)
            self.steps += n
            self.tick()

    def _wait_until(self, deadline: float, should_stop: Callable[[], bool]) -> None:
        while True:
            rem = deadline - self._now()
            if rem <= 0:
                self.poll(0.0)
                return
            self.poll(min(rem, 0.05))
            if should_stop():
                return

    def _wait_gates(self, should_stop: Callable[[], bool]) -> None:
        timeout = self.clock.lockstep_timeout_s
        while True:
            now = self._now()
            waiting = []
            for i in range(2):
                g = self.gated(i)
                if g and not self._was_gated[i]:
                    for gate in self.gates[i]:
                        gate[2] = now  # a gate opened before gating began waits from now
                self._was_gated[i] = g
                if g and self._gate_due(i):
                    waiting.append(i)
            if not waiting:
                return
            for i in waiting:
                oldest = self.gates[i][0]
                if now - oldest[2] > timeout:
                    self.released[i] = True
                    self.gates[i].clear()
                    self.counters["lockstep_timeouts"] += 1
                    log.warning("vehicle %d: no setpoint answered telemetry t=%d ms within %.2f s wall; running free "
                                "until its next setpoint", i, oldest[0], timeout)  # fmt: skip
            # The answer usually comes within a fraction of a millisecond: looking for it without sleeping first
            # spares the 30-60 us a wake-up costs, at every gate (mavlift.link.busy).
            self.poll(0.02, self.clock.lockstep_busy_poll_s)
            if should_stop():
                return


@dataclass(frozen=True)
class _Cmd:
    """Addressing of a command made from another message (SET_MODE), shaped like a pymavlink message."""

    target_system: int
    target_component: int
    src_system: int
    src_component: int

    def get_srcSystem(self) -> int:
        return self.src_system

    def get_srcComponent(self) -> int:
        return self.src_component


def _on_command_long(srv: Server, i: int, link: Link, msg: Any, payload: bytes) -> None:
    p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
    srv.on_command(i, link, msg, p, msg.command)


def _on_command_int(srv: Server, i: int, link: Link, msg: Any, payload: bytes) -> None:
    # x/y as PX4 converts them: degE7 for global frames, INT32_MAX = "not set" (NaN).
    glob = msg.frame in (mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_INT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                         mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mav.MAV_FRAME_GLOBAL_TERRAIN_ALT,
                         mav.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT)  # fmt: skip
    x = math.nan if msg.x == _I32_MAX else (msg.x / 1e7 if glob else float(msg.x))
    y = math.nan if msg.y == _I32_MAX else (msg.y / 1e7 if glob else float(msg.y))
    p = (msg.param1, msg.param2, msg.param3, msg.param4, x, y, msg.z)
    srv.on_command(i, link, msg, p, msg.command)


_HANDLERS: dict[str, Callable[[Server, int, Link, Any, bytes], None]] = {
    "COMMAND_LONG": _on_command_long,
    "COMMAND_INT": _on_command_int,
    "SET_ATTITUDE_TARGET": Server.on_setpoint,
    "SET_POSITION_TARGET_LOCAL_NED": Server.on_setpoint,
    "PARAM_REQUEST_LIST": Server.on_param_request_list,
    "PARAM_REQUEST_READ": Server.on_param_request_read,
    "PARAM_SET": Server.on_param_set,
    "MISSION_REQUEST_LIST": Server.on_mission_request_list,
    "MISSION_COUNT": Server.on_mission_count,
    "MISSION_CLEAR_ALL": Server.on_mission_clear_all,
    "MISSION_REQUEST_INT": Server.on_mission_request,
    "MISSION_REQUEST": Server.on_mission_request,
    "TIMESYNC": Server.on_timesync,
    "PING": Server.on_ping,
    "SET_MODE": Server.on_set_mode,
    "SETUP_SIGNING": Server.on_setup_signing,
    "HEARTBEAT": lambda srv, i, link, msg, payload: None,
}

__all__ = ["DEFAULT_RATES", "BindError", "PlantError", "Ready", "Server"]
