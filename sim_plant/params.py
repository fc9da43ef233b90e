"""The emulated autopilot's PX4 parameters: their definitions (name, type, default, range, read-only), the table
of one vehicle (PX4's names, values derived from the plant where PX4 derives them: MPC_THR_HOVER from the mass),
and the values a vehicle holds (``Params``: typed, range-checked writes). Served over MAVLink by
``sim_plant.handlers.parameters``."""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as _mav

from mavlift.config.files import did_you_mean
from mavlift.errors import FieldError
from mavlift.link.px4 import ParamType
from mavlift.model.params import PlantParams
from sim_plant.flight_control import AutoSettings, PositionGains


@dataclass(frozen=True)
class ParamDef:
    """One parameter: PX4 name (<= 16 chars), type, default, range, meaning [units]; read-only ones describe
    the plant and cannot change at run time."""

    name: str
    ptype: ParamType
    default: float
    min: float
    max: float
    doc: str
    read_only: bool = False

    def __post_init__(self) -> None:
        if not (0 < len(self.name) <= 16):
            raise ValueError(f"param name {self.name!r} must have 1..16 characters")
        if not (self.min <= self.default <= self.max):
            raise ValueError(f"param {self.name}: default {self.default} outside [{self.min}, {self.max}]")


_GAINS = PositionGains()
_AUTO = AutoSettings()


def param_table(index: int, plant_params: PlantParams, vehicle_tau_s: float, vehicle_tilt_max_rad: float,
                hover_thrust_norm: float, max_thrust_n: float, physics_rate_hz: float,
                gains: PositionGains = _GAINS, auto: AutoSettings = _AUTO) -> tuple[ParamDef, ...]:  # fmt: skip
    """Vehicle ``index``'s parameters: PX4 ones it uses (PX4 names, defaults and ranges from
    ``commander_params.c``, ``mc_pos_control_params.c``, ``navigator/mission_params.c``) and the plant's
    settings under SIM_ (read-only: the physics cannot change while it runs)."""
    i32, f32 = ParamType.INT32, ParamType.REAL32
    m_i = plant_params.m1 if index == 0 else plant_params.m2
    l_i = plant_params.l1 if index == 0 else plant_params.l2
    return (
        ParamDef("COM_OF_LOSS_T", f32, 1.0, 0.0, 60.0, "offboard signal timeout [s]"),
        ParamDef("COM_OBL_RC_ACT", i32, 0, 0, 7, "offboard loss action: 0 Position, 1 Altitude, 2 Manual, "
                 "3 Return, 4 Land, 5 Hold, 6 Terminate, 7 Disarm"),
        ParamDef("COM_DISARM_LAND", f32, 2.0, -1.0, 20.0, "auto-disarm this long after landing [s] (<= 0: off)"),
        ParamDef("COM_DISARM_PRFLT", f32, 10.0, -1.0, 30.0, "auto-disarm if no takeoff this long after arming [s]"),
        ParamDef("MAV_SYS_ID", i32, index + 1, 1, 250, "MAVLink system id (takes effect after a restart)"),
        ParamDef("MAV_COMP_ID", i32, 1, 1, 250, "MAVLink component id of the autopilot", read_only=True),
        ParamDef("MAV_TYPE", i32, _mav.MAV_TYPE_QUADROTOR, 0, 100, "MAV_TYPE in HEARTBEAT", read_only=True),
        ParamDef("MIS_TAKEOFF_ALT", f32, auto.takeoff_alt_m, 0.0, 80.0, "takeoff height above the support [m]"),
        ParamDef("MPC_TKO_SPEED", f32, auto.takeoff_speed_m_s, 0.1, 5.0, "takeoff climb rate [m/s]"),
        ParamDef("MPC_LAND_SPEED", f32, auto.land_speed_m_s, 0.1, 5.0, "landing descent rate [m/s]"),
        ParamDef("MPC_TILTMAX_AIR", f32, math.degrees(vehicle_tilt_max_rad), 20.0, 89.0,
                 "tilt limit of the position controller [deg]"),
        # The plant's true hover thrust at start; changing it moves nothing, as in PX4 attitude offboard.
        ParamDef("MPC_THR_HOVER", f32, hover_thrust_norm, 0.1, 0.8, "hover thrust (0..1)"),
        ParamDef("MPC_XY_P", f32, gains.pos_p_xy, 0.0, 2.0, "horizontal position gain [1/s]"),
        ParamDef("MPC_Z_P", f32, gains.pos_p_z, 0.0, 1.5, "vertical position gain [1/s]"),
        ParamDef("MPC_XY_VEL_P_ACC", f32, gains.vel_p_xy, 1.2, 5.0, "horizontal velocity gain [1/s]"),
        ParamDef("MPC_Z_VEL_P_ACC", f32, gains.vel_p_z, 2.0, 15.0, "vertical velocity gain [1/s]"),
        ParamDef("SIM_RATE_HZ", f32, physics_rate_hz, 1.0, 10000.0, "physics rate [Hz]", read_only=True),
        ParamDef("SIM_TAU", f32, vehicle_tau_s, 0.0, 10.0, "attitude lag time constant [s]", read_only=True),
        ParamDef("SIM_TILT_MAX", f32, math.degrees(vehicle_tilt_max_rad), 0.0, 90.0, "inner-loop tilt limit [deg]",
                 read_only=True),
        ParamDef("SIM_HOVER_THR", f32, hover_thrust_norm, 0.0, 1.0, "true hover thrust (0..1) carrying the "
                 "vehicle and half the payload", read_only=True),
        ParamDef("SIM_T_MAX", f32, max_thrust_n, 0.0, 1e6, "thrust at normalised thrust 1 [N] (linear map)",
                 read_only=True),
        ParamDef("SIM_MASS", f32, m_i, 0.0, 1e6, "vehicle mass [kg]", read_only=True),
        ParamDef("SIM_PAY_MASS", f32, plant_params.m3, 0.0, 1e6, "payload mass [kg]", read_only=True),
        ParamDef("SIM_CABLE_LEN", f32, l_i, 0.0, 1e6, "this vehicle's cable length [m]", read_only=True),
        ParamDef("SIM_PAY_L0", f32, plant_params.l0, 0.0, 1e6, "distance between the cables' payload ends [m]",
                 read_only=True),
        ParamDef("SIM_PAY_L3", f32, plant_params.l3, 0.0, 1e6, "half the payload's thickness [m]", read_only=True),
        ParamDef("SIM_GRAVITY", f32, plant_params.g, 0.0, 100.0, "gravity [m/s^2]", read_only=True),
    )  # fmt: skip


class Params:
    """A vehicle's parameter values, listed in name order (as PX4 lists them)."""

    def __init__(self, defs: tuple[ParamDef, ...], overrides: dict[str, float] | None = None) -> None:
        self.defs = {d.name: d for d in sorted(defs, key=lambda d: d.name)}
        self.names = list(self.defs)
        self._values: dict[str, float] = {d.name: self._typed(d, d.default) for d in self.defs.values()}
        self.version = 0
        for name, value in (overrides or {}).items():
            d = self.defs.get(name)
            if d is None:
                hint = did_you_mean(name, self.defs)
                near = f" (did you mean {hint}?)" if hint else ""
                raise FieldError("autopilot.params", name, f"unknown parameter{near}")
            err = self._check(d, value)
            if err:
                raise FieldError("autopilot.params", name, err)
            self._values[name] = self._typed(d, value)

    @staticmethod
    def _typed(d: ParamDef, v: float) -> float:
        return float(int(v)) if d.ptype is ParamType.INT32 else float(v)

    @staticmethod
    def _check(d: ParamDef, v: float) -> str:
        if not math.isfinite(v):
            return f"must be finite, got {v!r}"
        if d.ptype is ParamType.INT32 and v != int(v):
            return f"must be an integer, got {v!r}"
        if not d.min <= v <= d.max:
            return f"must be in [{d.min:g}, {d.max:g}], got {v:g}"
        return ""

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def __contains__(self, name: str) -> bool:
        return name in self._values

    def __len__(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        return self.names.index(name)

    def set(self, name: str, value: float) -> str:
        """Set a value; returns "" if done, else why not (unknown, read-only, non-finite, out of range).

        PX4 itself accepts out-of-range values (the ranges are GCS metadata); the emulator refuses them, and
        NaN/inf, because these numbers feed its physics and its controllers.
        """
        d = self.defs.get(name)
        if d is None:
            return f"unknown parameter {name}"
        if d.read_only:
            return f"{name} is read-only in the emulator"
        err = self._check(d, value)
        if err:
            return f"{name} {err}"
        self._values[name] = self._typed(d, value)
        self.version += 1
        return ""
