"""HIL_SENSOR / HIL_GPS / HIL_STATE_QUATERNION fields from the 3-D plant's truth, with noise.

Units are PX4's (``SimulatorMavlink::update_sensors`` / ``handle_message_hil_gps``): accelerometer specific force
[m/s^2] and gyro [rad/s] in body FRD, magnetometer [gauss] in FRD, abs_pressure [hPa], pressure_alt [m],
temperature [degC]; HIL_GPS lat/lon [degE7], alt [mm], eph/epv [cm], velocities [cm/s], cog [cdeg].

Default noise is SIH's (``simulator_sih/sih.cpp reconstruct_sensors_signals``, ``sensor_{baro,mag,gps}_sim``):
accelerometer std (0.5, 1.7, 1.4) m/s^2 and gyro (0.14, 0.07, 0.03) rad/s while the rotors push, (0.1, 0.1, 0.1)
and (0.01, 0.01, 0.01) at rest; magnetometer (0.02, 0.02, 0.03) G; barometer 1 Pa; GPS 0.2 m horizontal, 0.5 m
vertical, velocity (0.06, 0.077, 0.158) m/s. Biases default to 0 (configurable).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mavlift.frames import quaternion_to_dcm
from mavlift.link import px4
from mavlift.model.params import FloatArray
from sim_plant.plant3d.world import VehicleTruth

#: HIL_SENSOR.fields_updated bits PX4 reads (SimulatorMavlink.hpp SensorSource): accel, gyro, mag, and the baro
#: group (abs_pressure | pressure_alt | temperature).
FIELDS_ACCEL = 0b111
FIELDS_GYRO = 0b111000
FIELDS_MAG = 0b111000000
FIELDS_BARO = 0b1101000000000
FIELDS_ALL = FIELDS_ACCEL | FIELDS_GYRO | FIELDS_MAG | FIELDS_BARO

GPS_FIX_3D = 3


@dataclass(frozen=True)
class Home:
    """Where the world's origin (ENU 0, 0, 0 on the ground) is on Earth, and the magnetic field there.

    Defaults: SIH's home (SIH_LOC_LAT0, SIH_LOC_LON0, SIH_LOC_H0: Zurich) and the field there (declination 3 deg,
    inclination 63.5 deg, 0.48 G, close to PX4's world magnetic model tables, which EKF2 checks it against).
    """

    lat_deg: float = 47.397742
    lon_deg: float = 8.545594
    alt_m: float = 489.4
    mag_declination_deg: float = 3.0
    mag_inclination_deg: float = 63.5
    mag_strength_gauss: float = 0.48

    def mag_ned_gauss(self) -> FloatArray:
        dec, inc = math.radians(self.mag_declination_deg), math.radians(self.mag_inclination_deg)
        h = self.mag_strength_gauss * math.cos(inc)
        return np.array([h * math.cos(dec), h * math.sin(dec), self.mag_strength_gauss * math.sin(inc)])


@dataclass(frozen=True)
class SensorNoise:
    """Standard deviations (white) and constant biases of the simulated sensors; ``zero()`` for none."""

    accel_std_flying_m_s2: tuple[float, float, float] = (0.5, 1.7, 1.4)
    accel_std_rest_m_s2: tuple[float, float, float] = (0.1, 0.1, 0.1)
    gyro_std_flying_rad_s: tuple[float, float, float] = (0.14, 0.07, 0.03)
    gyro_std_rest_rad_s: tuple[float, float, float] = (0.01, 0.01, 0.01)
    accel_bias_m_s2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gyro_bias_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mag_std_gauss: tuple[float, float, float] = (0.02, 0.02, 0.03)
    baro_std_pa: float = 1.0
    gps_pos_std_m: tuple[float, float] = (0.2, 0.5)  # horizontal, vertical
    gps_vel_std_m_s: tuple[float, float, float] = (0.06, 0.077, 0.158)

    @classmethod
    def zero(cls) -> SensorNoise:
        z3 = (0.0, 0.0, 0.0)
        return cls(z3, z3, z3, z3, z3, z3, z3, 0.0, (0.0, 0.0), z3)


def isa_pressure_pa(alt_msl_m: float) -> tuple[float, float]:
    """(pressure [Pa], temperature [K]) of the ISA troposphere, as PX4's SensorBaroSim computes them."""
    t_local = 288.0 - 0.0065 * alt_msl_m
    return 101325.0 / (288.0 / t_local) ** 5.256, t_local


def hil_sensor(t_usec: int, v: VehicleTruth, flying: bool, home: Home, noise: SensorNoise,
               rng: np.random.Generator) -> dict[str, float | int]:  # fmt: skip
    """HIL_SENSOR fields (pymavlink's keyword names) for one vehicle at one instant."""
    n = noise
    acc_std = np.asarray(n.accel_std_flying_m_s2 if flying else n.accel_std_rest_m_s2)
    gyr_std = np.asarray(n.gyro_std_flying_rad_s if flying else n.gyro_std_rest_rad_s)
    acc = v.specific_force_frd_m_s2 + np.asarray(n.accel_bias_m_s2) + acc_std * rng.standard_normal(3)
    gyr = v.omega_frd_rad_s + np.asarray(n.gyro_bias_rad_s) + gyr_std * rng.standard_normal(3)
    r = quaternion_to_dcm(v.q_ned_frd)  # v_ned = r v_frd
    mag = r.T @ home.mag_ned_gauss() + np.asarray(n.mag_std_gauss) * rng.standard_normal(3)
    alt = home.alt_m - float(v.pos_ned_m[2])
    p_pa, t_k = isa_pressure_pa(alt)
    p_pa += n.baro_std_pa * float(rng.standard_normal())
    return {
        "time_usec": t_usec,
        "xacc": float(acc[0]), "yacc": float(acc[1]), "zacc": float(acc[2]),
        "xgyro": float(gyr[0]), "ygyro": float(gyr[1]), "zgyro": float(gyr[2]),
        "xmag": float(mag[0]), "ymag": float(mag[1]), "zmag": float(mag[2]),
        "abs_pressure": p_pa / 100.0,  # hPa
        "diff_pressure": 0.0,
        "pressure_alt": alt,
        "temperature": t_k - 273.15,
        "fields_updated": FIELDS_ALL,
        "id": 0,
    }  # fmt: skip


def hil_gps(t_usec: int, v: VehicleTruth, home: Home, noise: SensorNoise,
            rng: np.random.Generator) -> dict[str, float | int]:  # fmt: skip
    """HIL_GPS fields: a 3-D fix with 16 satellites, SIH's eph 0.9 m / epv 1.78 m."""
    h_std, v_std = noise.gps_pos_std_m
    north = float(v.pos_ned_m[0]) + h_std * float(rng.standard_normal())
    east = float(v.pos_ned_m[1]) + h_std * float(rng.standard_normal())
    lat, lon = px4.ned_to_global(north, east, home.lat_deg, home.lon_deg)
    alt = home.alt_m - float(v.pos_ned_m[2]) + v_std * float(rng.standard_normal())
    vel = v.vel_ned_m_s + np.asarray(noise.gps_vel_std_m_s) * rng.standard_normal(3)
    ground = math.hypot(vel[0], vel[1])
    cog = math.degrees(math.atan2(vel[1], vel[0])) % 360.0
    return {
        "time_usec": t_usec,
        "fix_type": GPS_FIX_3D,
        "lat": round(lat * 1e7), "lon": round(lon * 1e7), "alt": round(alt * 1000.0),
        "eph": 90, "epv": 178,
        "vel": round(ground * 100.0),
        "vn": round(vel[0] * 100.0), "ve": round(vel[1] * 100.0), "vd": round(vel[2] * 100.0),
        "cog": round(cog * 100.0) % 36000,
        "satellites_visible": 16,
        "id": 0,
        "yaw": 0,
    }  # fmt: skip


def hil_state_quaternion(t_usec: int, v: VehicleTruth, home: Home) -> dict[str, object]:
    """HIL_STATE_QUATERNION fields: PX4 publishes them as ground truth (vehicle_*_groundtruth), noise-free."""
    lat, lon = px4.ned_to_global(float(v.pos_ned_m[0]), float(v.pos_ned_m[1]), home.lat_deg, home.lon_deg)
    # MAVLink documents xacc in mG, but PX4 reads xacc / 1000 as m/s^2 (handle_message_hil_state_quaternion): PX4
    # is what listens, so send mm/s^2.
    acc_mg = v.acc_ned_m_s2 * 1000.0
    return {
        "time_usec": t_usec,
        "attitude_quaternion": [float(x) for x in v.q_ned_frd],
        "rollspeed": float(v.omega_frd_rad_s[0]), "pitchspeed": float(v.omega_frd_rad_s[1]),
        "yawspeed": float(v.omega_frd_rad_s[2]),
        "lat": round(lat * 1e7), "lon": round(lon * 1e7), "alt": round((home.alt_m - float(v.pos_ned_m[2])) * 1000.0),
        "vx": round(v.vel_ned_m_s[0] * 100.0), "vy": round(v.vel_ned_m_s[1] * 100.0),
        "vz": round(v.vel_ned_m_s[2] * 100.0),
        "ind_airspeed": 0, "true_airspeed": 0,
        "xacc": int(np.clip(acc_mg[0], -32768, 32767)), "yacc": int(np.clip(acc_mg[1], -32768, 32767)),
        "zacc": int(np.clip(acc_mg[2], -32768, 32767)),
    }  # fmt: skip
