"""What the emulator's telemetry says: PX4's default stream sets and rates, one vehicle's state sampled at
one instant (``Sample``), and a builder per message that turns a sample into a MAVLink payload.

Builders are ``(server, vehicle index, sample) -> payload``, registered by name in ``BUILDERS``; a link
streams the names it has rates for, and REQUEST_MESSAGE can ask for any of them (``REQUESTABLE``). Frames
and quaternions come from ``mavlift.frames`` (its scalar fast paths: telemetry runs hundreds of times per
emulated second).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

from mavlift import frames
from mavlift.frames import Quat4, Vec3, ned_to_frd_scalar, quaternion_to_euler_scalar
from mavlift.link.px4 import ATT_MASK_ATTITUDE_THRUST, ned_to_global
from sim_plant import wire

if TYPE_CHECKING:
    from sim_plant.server import Server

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

# Earth magnetic field at the default home, NED [gauss] (for HIGHRES_IMU; no consumer relies on it).
_MAG_NED = (0.216, 0.0, 0.42)


# --- the vehicle's state as telemetry reports it ------------------------------------------------------------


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
        self._att: tuple[Quat4, Vec3, Vec3] | None = None
        self._acc: tuple[float, float, float] | None = None
        self._geo: tuple[float, float, float] | None = None

    def pos(self) -> tuple[tuple[float, float, float], tuple[float, float, float], bool, float]:
        """(position NED [m], velocity NED [m/s], on_support, thrust [N])."""
        if self._pos is None:
            p = self.srv.plant
            dz = self.srv.cfg.fidelity.ekf_z_offset_m[self.i]  # EKF2's height error at boot (estimate - truth)
            if self.srv.local_state is not None:  # a 3-D plant: its full state, lateral axis included
                ls = self.srv.local_state(self.i)
                n, e, d = ls.pos_ned_m
                self._pos = ((n, e, d + dz), ls.vel_ned_m_s, p.on_support(self.i), p.thrust_n(self.i))
                return self._pos
            k = p.plane_kinematics(self.i)
            m = p.mappings[self.i]
            pn = frames.paper_to_ned(k.y_m, k.z_m, m)
            vn = frames.paper_velocity_to_ned(k.y_dot_m_s, k.z_dot_m_s, m)
            self._pos = (
                (float(pn[0]), float(pn[1]), float(pn[2]) + dz),
                (float(vn[0]), float(vn[1]), float(vn[2])),
                p.on_support(self.i),
                p.thrust_n(self.i),
            )
        return self._pos

    def att(self) -> tuple[Quat4, Vec3, Vec3]:
        """(q [w, x, y, z], (roll, pitch, yaw) [rad], body rates FRD [rad/s])."""
        if self._att is None:
            p = self.srv.plant
            if self.srv.local_state is not None:
                ls = self.srv.local_state(self.i)
                self._att = (ls.q, quaternion_to_euler_scalar(ls.q), ls.omega_frd_rad_s)
                return self._att
            amap = self.srv.attitude_maps[self.i]
            phi = p.attitude_rad(self.i)
            q = amap.quaternion(phi)
            self._att = (q, quaternion_to_euler_scalar(q), amap.body_rate(phi, p.attitude_rate_rad_s(self.i)))
        return self._att

    def acc(self) -> tuple[float, float, float]:
        """Acceleration NED [m/s^2]."""
        if self._acc is None:
            if self.srv.local_state is not None:
                self._acc = self.srv.local_state(self.i).acc_ned_m_s2
                return self._acc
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


# --- message builders: (server, vehicle, sample) -> payload ---------------------------------------------------

Builder = Callable[["Server", int, Sample], bytes]
#: Every message the emulator can send from a sample, by name.
BUILDERS: dict[str, Builder] = {}


def _builder(name: str) -> Callable[[Builder], Builder]:
    def deco(fn: Builder) -> Builder:
        BUILDERS[name] = fn
        return fn

    return deco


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
    sf = ned_to_frd_scalar(q, (an[0], an[1], an[2] - srv.plant.params.g))
    mag = ned_to_frd_scalar(q, _MAG_NED)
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
    d = float(d) + srv.cfg.fidelity.ekf_z_offset_m[i]  # in the estimate's frame, as the setpoint came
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
REQUESTABLE: dict[int, str] = {wire.spec(n).msg_id: n for n in BUILDERS}
