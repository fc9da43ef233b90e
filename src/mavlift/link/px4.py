"""PX4 protocol facts that both ends of the wire need: the emulator (``sim_plant``) and the offboard bridge.

One place for them, so the two sides cannot drift apart:

* **Flight modes.** PX4's ``custom_mode`` is a union {uint16 reserved; uint8 main_mode; uint8 sub_mode}, i.e.
  ``main << 16 | sub << 24`` on the wire (PX4 ``src/modules/commander/px4_custom_mode.h``; MAVSDK
  ``cpp/src/mavsdk/core/px4_custom_mode.hpp``). ``Px4Mode`` names the modes; ``mode_from_set_mode`` is
  Commander's DO_SET_MODE decoding (``Commander.cpp handle_command``); ``base_mode_for`` is the HEARTBEAT
  ``base_mode`` PX4 computes from its control-mode flags (``streams/HEARTBEAT.hpp`` with
  ``ModeUtil/control_mode.cpp``).
* **Commands and results.** Typed names for the MAV_CMD ids and MAV_RESULT codes the emulator and the bridge
  use. The numbers come from pymavlink's MAVLink definitions (never typed in twice).
* **Parameters.** PX4 sends int32 parameters *bytewise*: the four bytes of the int32 travel in the float
  field of PARAM_VALUE / PARAM_SET (PX4 ``mavlink_parameters.cpp`` copies the 4 bytes; QGC and MAVSDK decode
  them that way for PX4).
* **Geodesy.** PX4's local <-> global map projection (azimuthal equidistant, ``lib/geo/geo.cpp``
  ``MapProjection::project/reproject``), for GLOBAL_POSITION_INT and HOME_POSITION.
* **The swing-estimate contract.** The payload-swing sensor publishes the paper's angles th1, th2, th3 and
  their rates in a DEBUG_FLOAT_ARRAY named ``"SWING"``; the layout is documented in ``docs/interfaces.md`` and
  encoded/decoded only here.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import Enum, IntEnum
from typing import Any

from pymavlink.dialects.v20 import common as _mav

from mavlift.errors import MavliftError

# --- flight modes ------------------------------------------------------------------------------------------

#: HEARTBEAT.base_mode flags (MAV_MODE_FLAG).
MODE_FLAG_CUSTOM_MODE_ENABLED = _mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED  # 1
MODE_FLAG_AUTO_ENABLED = _mav.MAV_MODE_FLAG_AUTO_ENABLED  # 4
MODE_FLAG_GUIDED_ENABLED = _mav.MAV_MODE_FLAG_GUIDED_ENABLED  # 8
MODE_FLAG_STABILIZE_ENABLED = _mav.MAV_MODE_FLAG_STABILIZE_ENABLED  # 16
MODE_FLAG_HIL_ENABLED = _mav.MAV_MODE_FLAG_HIL_ENABLED  # 32
MODE_FLAG_MANUAL_INPUT_ENABLED = _mav.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED  # 64
MODE_FLAG_SAFETY_ARMED = _mav.MAV_MODE_FLAG_SAFETY_ARMED  # 128

#: PX4 main modes (px4_custom_mode.h PX4_CUSTOM_MAIN_MODE_*).
MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD, MAIN_STABILIZED = 1, 2, 3, 4, 5, 6, 7
#: PX4 AUTO sub modes (PX4_CUSTOM_SUB_MODE_AUTO_*).
SUB_AUTO_READY, SUB_AUTO_TAKEOFF, SUB_AUTO_LOITER, SUB_AUTO_MISSION = 1, 2, 3, 4
SUB_AUTO_RTL, SUB_AUTO_LAND, SUB_AUTO_FOLLOW_TARGET, SUB_AUTO_PRECLAND = 5, 6, 8, 9


def encode_custom_mode(main: int, sub: int = 0) -> int:
    """HEARTBEAT.custom_mode for a PX4 main/sub mode: ``main << 16 | sub << 24`` (uint32)."""
    if not (0 <= main <= 255 and 0 <= sub <= 255):
        raise ValueError(f"PX4 main/sub mode must be bytes, got main={main!r} sub={sub!r}")
    return (main << 16) | (sub << 24)


def decode_custom_mode(custom_mode: int) -> tuple[int, int]:
    """(main, sub) of a PX4 custom_mode."""
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


class Px4Mode(Enum):
    """The PX4 flight modes a client can see or ask for: value = (main, sub)."""

    MANUAL = (MAIN_MANUAL, 0)
    ALTCTL = (MAIN_ALTCTL, 0)
    POSCTL = (MAIN_POSCTL, 0)
    AUTO_READY = (MAIN_AUTO, SUB_AUTO_READY)
    AUTO_TAKEOFF = (MAIN_AUTO, SUB_AUTO_TAKEOFF)
    AUTO_LOITER = (MAIN_AUTO, SUB_AUTO_LOITER)  # "Hold"
    AUTO_MISSION = (MAIN_AUTO, SUB_AUTO_MISSION)
    AUTO_RTL = (MAIN_AUTO, SUB_AUTO_RTL)
    AUTO_LAND = (MAIN_AUTO, SUB_AUTO_LAND)
    AUTO_FOLLOW_TARGET = (MAIN_AUTO, SUB_AUTO_FOLLOW_TARGET)
    AUTO_PRECLAND = (MAIN_AUTO, SUB_AUTO_PRECLAND)
    ACRO = (MAIN_ACRO, 0)
    OFFBOARD = (MAIN_OFFBOARD, 0)
    STABILIZED = (MAIN_STABILIZED, 0)

    @property
    def main(self) -> int:
        return self.value[0]

    @property
    def sub(self) -> int:
        return self.value[1]

    @property
    def custom_mode(self) -> int:
        """HEARTBEAT.custom_mode of this mode."""
        return encode_custom_mode(self.main, self.sub)

    @property
    def is_auto(self) -> bool:
        return self.main == MAIN_AUTO

    @property
    def label(self) -> str:
        """PX4's own name (as ``commander status`` and QGC show it, e.g. ``AUTO.LOITER``)."""
        return self.name.replace("AUTO_", "AUTO.")


_MODE_BY_MAIN_SUB: dict[tuple[int, int], Px4Mode] = {m.value: m for m in Px4Mode}


def mode_from_custom_mode(custom_mode: int) -> Px4Mode | None:
    """Decode a HEARTBEAT custom_mode as MAVSDK does (``flight_mode.cpp``): AUTO by its sub mode, every
    other main mode by the main mode alone (POSCTL's ORBIT sub mode reads as POSCTL). None if unknown."""
    main, sub = decode_custom_mode(custom_mode)
    if main == MAIN_AUTO:
        return _MODE_BY_MAIN_SUB.get((main, sub))
    return _MODE_BY_MAIN_SUB.get((main, 0))


class UnsupportedModeError(MavliftError, ValueError):
    """DO_SET_MODE named an AUTO sub mode PX4 does not know ("Unsupported auto mode")."""


def mode_from_set_mode(base_mode: float, main_mode: float, sub_mode: float) -> Px4Mode | None:
    """The mode MAV_CMD_DO_SET_MODE (p1 base_mode, p2 main, p3 sub) asks for, decoded like PX4's Commander.

    PX4 casts each parameter to uint8 and looks only at ``base_mode & CUSTOM_MODE_ENABLED``. With it set,
    main 1/2/3/5/6/7 give MANUAL/ALTCTL/POSCTL/ACRO/OFFBOARD/STABILIZED and main 4 the AUTO sub mode
    (sub 0 = MISSION); with it clear, the standard flags decide (AUTO -> MISSION, MANUAL_INPUT with GUIDED
    -> POSCTL, with STABILIZE -> STABILIZED, else MANUAL). Returns None when no mode is named (PX4 then
    answers ACCEPTED and changes nothing). Raises UnsupportedModeError for an unknown AUTO sub mode, and
    ValueError for a non-finite parameter (PX4's float -> uint8 cast is undefined there).
    """
    for name, v in (("base_mode", base_mode), ("main_mode", main_mode), ("sub_mode", sub_mode)):
        if not math.isfinite(v):
            raise ValueError(f"DO_SET_MODE: {name} must be finite, got {v!r}")
    base, main, sub = (int(v) & 0xFF for v in (base_mode, main_mode, sub_mode))
    if base & MODE_FLAG_CUSTOM_MODE_ENABLED:
        if main == MAIN_AUTO:
            if sub == 0:
                return Px4Mode.AUTO_MISSION
            mode = _MODE_BY_MAIN_SUB.get((main, sub))
            if mode is None or mode is Px4Mode.AUTO_READY:
                raise UnsupportedModeError(f"Unsupported auto mode (sub mode {sub})")
            return mode
        return _MODE_BY_MAIN_SUB.get((main, 0))
    if base & MODE_FLAG_AUTO_ENABLED:
        return Px4Mode.AUTO_MISSION
    if base & MODE_FLAG_MANUAL_INPUT_ENABLED:
        if base & MODE_FLAG_GUIDED_ENABLED:
            return Px4Mode.POSCTL
        if base & MODE_FLAG_STABILIZE_ENABLED:
            return Px4Mode.STABILIZED
        return Px4Mode.MANUAL
    return None


def base_mode_for(mode: Px4Mode, armed: bool, offboard_rates: bool = False) -> int:
    """HEARTBEAT.base_mode PX4 sends for a multicopter in ``mode`` (px4-facts §1.1).

    CUSTOM_MODE_ENABLED always; MANUAL_INPUT + STABILIZE for the stick modes (ACRO: MANUAL_INPUT only);
    AUTO + GUIDED + STABILIZE for AUTO.*; STABILIZE for OFFBOARD with attitude/position setpoints (nothing
    more with body-rate setpoints); SAFETY_ARMED when armed. E.g. 81/209 POSCTL, 29/157 AUTO, 17/145 OFFBOARD.
    """
    flags = MODE_FLAG_CUSTOM_MODE_ENABLED
    if mode in (Px4Mode.MANUAL, Px4Mode.STABILIZED, Px4Mode.ALTCTL, Px4Mode.POSCTL):
        flags |= MODE_FLAG_MANUAL_INPUT_ENABLED | MODE_FLAG_STABILIZE_ENABLED
    elif mode is Px4Mode.ACRO:
        flags |= MODE_FLAG_MANUAL_INPUT_ENABLED
    elif mode.is_auto:
        flags |= MODE_FLAG_AUTO_ENABLED | MODE_FLAG_GUIDED_ENABLED | MODE_FLAG_STABILIZE_ENABLED
    elif mode is Px4Mode.OFFBOARD and not offboard_rates:
        flags |= MODE_FLAG_STABILIZE_ENABLED
    if armed:
        flags |= MODE_FLAG_SAFETY_ARMED
    return flags


# --- commands, results, addressing ------------------------------------------------------------------------


class Cmd(IntEnum):
    """MAV_CMD ids the emulator answers and the bridge sends."""

    NAV_LAND = _mav.MAV_CMD_NAV_LAND  # 21
    NAV_TAKEOFF = _mav.MAV_CMD_NAV_TAKEOFF  # 22
    DO_SET_MODE = _mav.MAV_CMD_DO_SET_MODE  # 176
    COMPONENT_ARM_DISARM = _mav.MAV_CMD_COMPONENT_ARM_DISARM  # 400
    GET_HOME_POSITION = _mav.MAV_CMD_GET_HOME_POSITION  # 410
    GET_MESSAGE_INTERVAL = _mav.MAV_CMD_GET_MESSAGE_INTERVAL  # 510
    SET_MESSAGE_INTERVAL = _mav.MAV_CMD_SET_MESSAGE_INTERVAL  # 511
    REQUEST_MESSAGE = _mav.MAV_CMD_REQUEST_MESSAGE  # 512
    REQUEST_PROTOCOL_VERSION = _mav.MAV_CMD_REQUEST_PROTOCOL_VERSION  # 519
    REQUEST_AUTOPILOT_CAPABILITIES = _mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES  # 520


class Result(IntEnum):
    """MAV_RESULT codes of COMMAND_ACK."""

    ACCEPTED = _mav.MAV_RESULT_ACCEPTED  # 0
    TEMPORARILY_REJECTED = _mav.MAV_RESULT_TEMPORARILY_REJECTED  # 1
    DENIED = _mav.MAV_RESULT_DENIED  # 2
    UNSUPPORTED = _mav.MAV_RESULT_UNSUPPORTED  # 3
    FAILED = _mav.MAV_RESULT_FAILED  # 4
    IN_PROGRESS = _mav.MAV_RESULT_IN_PROGRESS  # 5


#: COMPONENT_ARM_DISARM param2 that forces the action (Commander.cpp). Over MAVLink it skips no arming check
#: (``arm(reason, cmd.from_external || !forced)``); on disarm it skips the landed check: a "kill".
FORCE_ARM_DISARM_MAGIC = 21196

#: The autopilot's component id (MAV_COMP_ID_AUTOPILOT1).
AUTOPILOT_COMPONENT_ID = _mav.MAV_COMP_ID_AUTOPILOT1  # 1
#: target_component meaning "every component" (MAV_COMP_ID_ALL).
COMPONENT_ID_ALL = _mav.MAV_COMP_ID_ALL  # 0

#: Commands PX4 accepts with target_system 0 (``mavlink_receiver.cpp evaluate_target_ok``).
BROADCAST_OK_COMMANDS: frozenset[int] = frozenset({Cmd.REQUEST_AUTOPILOT_CAPABILITIES, Cmd.REQUEST_PROTOCOL_VERSION})

# SET_ATTITUDE_TARGET.type_mask bits (ATTITUDE_TARGET_TYPEMASK).
ATT_IGNORE_ROLL_RATE = _mav.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE  # 1
ATT_IGNORE_PITCH_RATE = _mav.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE  # 2
ATT_IGNORE_YAW_RATE = _mav.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE  # 4
# THRUST_BODY_SET and the thrust_body[3] extension are newer than pymavlink 2.4.50's common.xml copy:
# mavlink common.xml ATTITUDE_TARGET_TYPEMASK_THRUST_BODY_SET = 32; SET_ATTITUDE_TARGET.thrust_body follows
# the base payload (39 bytes) as float[3].
ATT_THRUST_BODY_SET = 32
ATT_IGNORE_THROTTLE = _mav.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE  # 64
ATT_IGNORE_ATTITUDE = _mav.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE  # 128
#: What MAVSDK's Offboard.set_attitude sends: ignore the three body rates (offboard_impl.cpp).
ATT_MASK_ATTITUDE_THRUST = ATT_IGNORE_ROLL_RATE | ATT_IGNORE_PITCH_RATE | ATT_IGNORE_YAW_RATE  # 7

# SET_POSITION_TARGET_LOCAL_NED.type_mask bits (POSITION_TARGET_TYPEMASK).
POS_IGNORE_X, POS_IGNORE_Y, POS_IGNORE_Z = 1, 2, 4
POS_IGNORE_VX, POS_IGNORE_VY, POS_IGNORE_VZ = 8, 16, 32
POS_IGNORE_AX, POS_IGNORE_AY, POS_IGNORE_AZ = 64, 128, 256
POS_FORCE_SET, POS_IGNORE_YAW, POS_IGNORE_YAW_RATE = 512, 1024, 2048
POS_MASK_POSITION = 0b110111111000  # 3576: position only (ignore velocity, acceleration, yaw, yaw rate)
POS_MASK_VELOCITY = 0b110111000111  # 3527: velocity only

# --- parameters ---------------------------------------------------------------------------------------------


class ParamType(IntEnum):
    """MAV_PARAM_TYPE of the parameters PX4 has: int32 and float."""

    INT32 = _mav.MAV_PARAM_TYPE_INT32  # 6
    REAL32 = _mav.MAV_PARAM_TYPE_REAL32  # 9


_F32 = struct.Struct("<f")
_I32 = struct.Struct("<i")


def encode_param_value(value: float, ptype: ParamType) -> float:
    """The float to put in PARAM_VALUE/PARAM_SET.param_value, PX4-style: REAL32 as is (rounded to float32),
    INT32 bytewise (the int32's four bytes read as a float32).

    Many int32 values (all negative ones, e.g. -1) read as a float NaN; quiet NaNs keep their bits through
    Python's float, so they round-trip. Raises ValueError for a non-finite float, an int outside int32, or
    an int whose bits are a float infinity or *signalling* NaN (2139095040..2143289343 and
    -8388608..-4194305): converting those to a Python float sets the quiet bit, so the value would change
    on the way; no PX4 parameter uses them.
    """
    if ptype is ParamType.REAL32:
        v = float(value)
        if not math.isfinite(v):
            raise ValueError(f"param value must be finite, got {value!r}")
        return _F32.unpack(_F32.pack(v))[0]
    iv = int(value)
    if iv != value or not -(2**31) <= iv < 2**31:
        raise ValueError(f"int32 param value must be an integer in int32 range, got {value!r}")
    f = _F32.unpack(_I32.pack(iv))[0]
    if _I32.unpack(_F32.pack(f))[0] != iv or math.isinf(f):
        raise ValueError(f"int32 param value {iv} has the bit pattern of a float inf/signalling NaN; not encodable")
    return f


def decode_param_value(wire_value: float, ptype: ParamType) -> float | int:
    """Inverse of ``encode_param_value``: the parameter's value from PARAM_VALUE/PARAM_SET.param_value."""
    if ptype is ParamType.REAL32:
        return float(wire_value)
    return _I32.unpack(_F32.pack(wire_value))[0]


def param_id_str(param_id: Any) -> str:
    """A PARAM_* message's param_id as str (pymavlink gives str or NUL-padded bytes; 16 chars max)."""
    if isinstance(param_id, bytes | bytearray):
        param_id = bytes(param_id).split(b"\x00", 1)[0].decode("ascii", errors="replace")
    return str(param_id).split("\x00", 1)[0]


# --- geodesy (PX4 lib/geo MapProjection) ----------------------------------------------------------------------

EARTH_RADIUS_M = 6371000.0  # CONSTANTS_RADIUS_OF_EARTH


def ned_to_global(north_m: float, east_m: float, ref_lat_deg: float, ref_lon_deg: float) -> tuple[float, float]:
    """(lat, lon) [deg] of a local offset (north, east) [m] from a reference point, as PX4's reproject()."""
    ref_lat = math.radians(ref_lat_deg)
    ref_lon = math.radians(ref_lon_deg)
    x = north_m / EARTH_RADIUS_M
    y = east_m / EARTH_RADIUS_M
    c = math.sqrt(x * x + y * y)
    if c == 0.0:
        return ref_lat_deg, ref_lon_deg
    sin_c, cos_c = math.sin(c), math.cos(c)
    sin_r, cos_r = math.sin(ref_lat), math.cos(ref_lat)
    lat = math.asin(cos_c * sin_r + x * sin_c * cos_r / c)
    lon = ref_lon + math.atan2(y * sin_c, c * cos_r * cos_c - x * sin_r * sin_c)
    return math.degrees(lat), math.degrees(lon)


def global_to_ned(lat_deg: float, lon_deg: float, ref_lat_deg: float, ref_lon_deg: float) -> tuple[float, float]:
    """(north, east) [m] of (lat, lon) [deg] from a reference point, as PX4's project()."""
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    ref_lat, ref_lon = math.radians(ref_lat_deg), math.radians(ref_lon_deg)
    sin_r, cos_r = math.sin(ref_lat), math.cos(ref_lat)
    sin_l, cos_l = math.sin(lat), math.cos(lat)
    cos_d = math.cos(lon - ref_lon)
    c = math.acos(min(max(sin_r * sin_l + cos_r * cos_l * cos_d, -1.0), 1.0))
    k = c / math.sin(c) if c != 0.0 else 1.0
    return (
        k * (cos_r * sin_l - sin_r * cos_l * cos_d) * EARTH_RADIUS_M,
        k * cos_l * math.sin(lon - ref_lon) * EARTH_RADIUS_M,
    )


# --- the swing-estimate contract (docs/interfaces.md) ----------------------------------------------------------

#: MAVLink message carrying the estimate, its name field and array_id (layout version).
SWING_MESSAGE = "DEBUG_FLOAT_ARRAY"
SWING_MESSAGE_ID = _mav.MAVLINK_MSG_ID_DEBUG_FLOAT_ARRAY  # 350
SWING_ARRAY_NAME = "SWING"
SWING_ARRAY_ID = 1
#: Default component id of the payload-swing sensor (MAV_COMP_ID_USER1).
SWING_COMPONENT_ID = _mav.MAV_COMP_ID_USER1  # 25
#: Indices into DEBUG_FLOAT_ARRAY.data.
SWING_THETA = slice(0, 3)  # th1, th2, th3 [rad], paper convention (docs/interfaces.md)
SWING_THETA_DOT = slice(3, 6)  # their rates [rad/s]
SWING_SEQ = 6  # sample counter, 0..2^24-1, wraps (exact in float32)
SWING_FLAGS = 7  # bit field, below
SWING_FLAG_ANGLES_VALID = 1
SWING_FLAG_RATES_VALID = 2
SWING_FLAG_TIME_SYNCED = 4  # time_usec is in the autopilot's boot-time base (as its time_boot_ms * 1000)
SWING_FLAG_TENSION_KNOWN = 8  # the sensor knows whether the cables carry load: bit 4 is meaningful
SWING_FLAG_TAUT = 16  # both cables taut (carrying load); only with SWING_FLAG_TENSION_KNOWN
SWING_SEQ_MODULO = 1 << 24
_SWING_DATA_LEN = 58


@dataclass(frozen=True)
class SwingEstimate:
    """One swing measurement: when it was taken and what it says.

    ``time_usec`` [us] is the time the sample was *taken* (not sent), in the vehicle autopilot's boot-time
    base when ``flags & SWING_FLAG_TIME_SYNCED``; ``theta`` = (th1, th2, th3) [rad] and ``theta_dot`` [rad/s]
    in the paper's convention; ``seq`` counts samples modulo 2^24.
    """

    time_usec: int
    theta: tuple[float, float, float]
    theta_dot: tuple[float, float, float]
    seq: int = 0
    flags: int = SWING_FLAG_ANGLES_VALID | SWING_FLAG_RATES_VALID | SWING_FLAG_TIME_SYNCED

    def __post_init__(self) -> None:
        th = tuple(float(v) for v in self.theta)
        thd = tuple(float(v) for v in self.theta_dot)
        if len(th) != 3 or len(thd) != 3:
            raise ValueError("swing estimate: theta and theta_dot must have 3 entries")
        if not all(math.isfinite(v) for v in th + thd):
            raise ValueError(f"swing estimate: values must be finite, got {th} {thd}")
        if not (isinstance(self.time_usec, int) and 0 <= self.time_usec < 2**64):
            raise ValueError(f"swing estimate: time_usec must be a uint64, got {self.time_usec!r}")
        object.__setattr__(self, "theta", th)
        object.__setattr__(self, "theta_dot", thd)
        object.__setattr__(self, "seq", int(self.seq) % SWING_SEQ_MODULO)

    @property
    def taut(self) -> bool | None:
        """Whether both cables are taut, or None when the sensor does not say (no SWING_FLAG_TENSION_KNOWN)."""
        if not self.flags & SWING_FLAG_TENSION_KNOWN:
            return None
        return bool(self.flags & SWING_FLAG_TAUT)


def swing_flags(taut: bool | None) -> int:
    """A sensor's flags with valid angles, rates and synced time, and the cables' state where it knows it."""
    base = SWING_FLAG_ANGLES_VALID | SWING_FLAG_RATES_VALID | SWING_FLAG_TIME_SYNCED
    if taut is None:
        return base
    return base | SWING_FLAG_TENSION_KNOWN | (SWING_FLAG_TAUT if taut else 0)


def encode_swing(est: SwingEstimate) -> tuple[int, bytes, int, list[float]]:
    """DEBUG_FLOAT_ARRAY fields (time_usec, name, array_id, data[58]) carrying ``est``."""
    data = [0.0] * _SWING_DATA_LEN
    data[SWING_THETA] = est.theta
    data[SWING_THETA_DOT] = est.theta_dot
    data[SWING_SEQ] = float(est.seq)
    data[SWING_FLAGS] = float(est.flags)
    return est.time_usec, SWING_ARRAY_NAME.encode("ascii"), SWING_ARRAY_ID, data


def decode_swing(msg: Any) -> SwingEstimate | None:
    """The estimate in a decoded DEBUG_FLOAT_ARRAY (pymavlink message or anything with its fields).

    None if it is not a swing array (another name or array_id), or if it carries non-finite values or no
    valid angles: a consumer must treat those as "no measurement", never as numbers.
    """
    if param_id_str(getattr(msg, "name", b"")) != SWING_ARRAY_NAME or getattr(msg, "array_id", None) != SWING_ARRAY_ID:
        return None
    data = list(getattr(msg, "data", ()))
    if len(data) < SWING_FLAGS + 1:
        data += [0.0] * (SWING_FLAGS + 1 - len(data))
    flags_f = data[SWING_FLAGS]
    seq_f = data[SWING_SEQ]
    if not (math.isfinite(flags_f) and math.isfinite(seq_f)):
        return None
    flags = int(flags_f)
    if not flags & SWING_FLAG_ANGLES_VALID:
        return None
    try:
        return SwingEstimate(
            time_usec=int(msg.time_usec),
            theta=tuple(data[SWING_THETA]),  # type: ignore[arg-type]
            theta_dot=tuple(data[SWING_THETA_DOT]),  # type: ignore[arg-type]
            seq=int(seq_f),
            flags=flags,
        )
    except ValueError:
        return None
