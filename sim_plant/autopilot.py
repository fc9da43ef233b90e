"""A PX4-like autopilot per vehicle: arming and its checks, modes, the offboard watchdog and its failsafe,
auto-disarm, and PX4 parameters. It owns no socket and no physics: ``sim_plant.server`` feeds it commands,
setpoints and the vehicle's kinematics and applies what it returns to the plant.

What follows PX4 (sources in docs/emulator.md):

* Mode changes (``Commander.cpp handle_command`` DO_SET_MODE, ``UserModeIntention.cpp``): always accepted
  while disarmed; while armed a mode that cannot run is ACKed ACCEPTED and then not entered, with
  "Switching to <mode> is currently not available" (measured on PX4 SITL for Manual, Stabilized, Altitude,
  Position, Mission, Offboard and Acro: docs/conformance.md).
* Mode requirements (``ModeUtil/mode_requirements.cpp``, ``checks/modeCheck.cpp``): OFFBOARD needs a live
  offboard signal; MANUAL, STABILIZED, ALTCTL, POSCTL and ACRO need stick input (the emulator has none);
  Land and Return prevent arming; Mission needs a mission (the emulator has none).
* Arming (``Commander::arm``): the checks run for every MAVLink request, forced (21196) or not. Disarming
  needs "landed" unless forced (kill). Auto-disarm after COM_DISARM_LAND once landed after a flight, or
  COM_DISARM_PRFLT after arming if the vehicle never took off. After a disarm the mode returns to the last
  mode that allows arming (``UserModeIntention::onDisarm``).
* Offboard signal (``checks/offboardCheck.cpp``): any valid setpoint younger than COM_OF_LOSS_T; no minimum
  streaming time. Loss while armed in OFFBOARD is a mode-fallback failsafe (``failsafe.cpp
  checkModeFallback``): the action of COM_OBL_RC_ACT, system_status CRITICAL while it lasts, cleared when
  the signal returns (the user's OFFBOARD intention is kept) or on a user mode change.

Where it differs: a failsafe may fly a stick mode (POSCTL holds position as with centred sticks: PX4 SITL
without RC falls back to Position after an offboard loss, though a user cannot switch to it); the land
detector is the plant's support contact (no 1-2 s land-detector hysteresis); Return flies to home at the
current height and lands; Terminate disarms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import IntEnum

from pymavlink.dialects.v20 import common as _mav

from mavlift.control.remarks import ActuatorLimits
from mavlift.link.px4 import (
    FORCE_ARM_DISARM_MAGIC,
    MODE_FLAG_CUSTOM_MODE_ENABLED,
    MODE_FLAG_SAFETY_ARMED,
    Px4Mode,
    Result,
    base_mode_for,
)
from mavlift.model.params import PlantParams
from sim_plant.flight_control import (
    AutoSettings,
    PlaneKinematics,
    PositionGains,
    hold_command,
    idle_command,
    land_command,
    takeoff_command,
    takeoff_done,
    velocity_command,
)
from sim_plant.land_detector import LandDetector
from sim_plant.params import Params
from sim_plant.setpoints import (
    AttitudeCommand,
    AttitudeSetpoint,
    PlaneCommand,
    PositionSetpoint,
    Setpoint,
    VelocitySetpoint,
)
from sim_plant.settings import FidelityConfig

# MAV_SEVERITY for STATUSTEXT.
SEV_CRITICAL = _mav.MAV_SEVERITY_CRITICAL
SEV_WARNING = _mav.MAV_SEVERITY_WARNING
SEV_NOTICE = _mav.MAV_SEVERITY_NOTICE
SEV_INFO = _mav.MAV_SEVERITY_INFO


class LandedState(IntEnum):
    """EXTENDED_SYS_STATE.landed_state (MAV_LANDED_STATE)."""

    UNDEFINED = _mav.MAV_LANDED_STATE_UNDEFINED
    ON_GROUND = _mav.MAV_LANDED_STATE_ON_GROUND
    IN_AIR = _mav.MAV_LANDED_STATE_IN_AIR
    TAKEOFF = _mav.MAV_LANDED_STATE_TAKEOFF
    LANDING = _mav.MAV_LANDED_STATE_LANDING


class SystemStatus(IntEnum):
    """HEARTBEAT.system_status (MAV_STATE) values PX4 uses."""

    UNINIT = _mav.MAV_STATE_UNINIT
    STANDBY = _mav.MAV_STATE_STANDBY
    ACTIVE = _mav.MAV_STATE_ACTIVE
    CRITICAL = _mav.MAV_STATE_CRITICAL
    FLIGHT_TERMINATION = _mav.MAV_STATE_FLIGHT_TERMINATION


#: Modes that need stick input (mode_req_manual_control). PX4 SITL (no RC) refuses a switch to POSCTL too.
NEEDS_STICKS = frozenset({Px4Mode.MANUAL, Px4Mode.STABILIZED, Px4Mode.ALTCTL, Px4Mode.POSCTL, Px4Mode.ACRO})
#: PX4's user-facing mode names, as its "Switching to <name> is currently not available" says them.
PX4_MODE_NAMES: dict[Px4Mode, str] = {
    Px4Mode.MANUAL: "Manual", Px4Mode.STABILIZED: "Stabilized", Px4Mode.ALTCTL: "Altitude",
    Px4Mode.POSCTL: "Position", Px4Mode.ACRO: "Acro", Px4Mode.OFFBOARD: "Offboard", Px4Mode.AUTO_MISSION: "Mission",
    Px4Mode.AUTO_LOITER: "Hold", Px4Mode.AUTO_TAKEOFF: "Takeoff", Px4Mode.AUTO_LAND: "Land",
    Px4Mode.AUTO_RTL: "Return", Px4Mode.AUTO_FOLLOW_TARGET: "Follow Target", Px4Mode.AUTO_PRECLAND: "Precision Land",
}  # fmt: skip
#: Modes that prevent arming (mode_req_prevent_arming).
PREVENTS_ARMING = frozenset({Px4Mode.AUTO_LAND, Px4Mode.AUTO_RTL, Px4Mode.AUTO_FOLLOW_TARGET, Px4Mode.AUTO_PRECLAND})
#: Modes the emulator cannot run at all (no mission, no follow target, no precision-landing beacon).
NEVER_RUNS = frozenset({Px4Mode.AUTO_MISSION, Px4Mode.AUTO_FOLLOW_TARGET, Px4Mode.AUTO_PRECLAND, Px4Mode.AUTO_READY})

#: COM_OBL_RC_ACT -> the mode the failsafe flies (failsafe.cpp fromOffboardLossActParam; 6 Terminate and
#: 7 Disarm handled apart).
OBL_ACTIONS: dict[int, Px4Mode] = {
    0: Px4Mode.POSCTL,
    1: Px4Mode.ALTCTL,
    2: Px4Mode.STABILIZED,
    3: Px4Mode.AUTO_RTL,
    4: Px4Mode.AUTO_LAND,
    5: Px4Mode.AUTO_LOITER,
}

#: Thrust below this share of MPC_THR_HOVER counts as low for the land detector (PX4: landed on the ground
#: at OFFBOARD thrust 0.05, not landed at 0.2, hover 0.5; LNDMC_LOW_T_THR 0.3).
LOW_THRUST_SHARE = 0.3
#: Land's last metre at MPC_LAND_CRWL (PX4 with a distance sensor, as SIH has: 0.7 m/s, then ~0.3 m/s) [m, m/s].
LAND_CRAWL_HEIGHT_M = 1.0
LAND_CRAWL_SPEED_M_S = 0.3
#: The descent of an offboard-loss fallback to a stick mode without RC (PX4 SITL: 0.60-0.65 m/s) [m/s].
FAILSAFE_DESCENT_M_S = 0.6


@dataclass(frozen=True)
class VehicleView:
    """What the autopilot's estimator knows of its vehicle: plane kinematics and support contact."""

    kin: PlaneKinematics
    on_support: bool


@dataclass
class _Failsafe:
    mode: Px4Mode
    cause: str


class Autopilot:
    """One vehicle's autopilot. Times are emulator seconds; positions in the paper's plane [m].

    ``params`` its parameters; ``plant_params`` the masses its position controller uses for the hover share
    (PX4 learns the hover thrust; the emulator is given it); ``max_thrust_n`` both vehicles' thrust limits
    [N]; ``home_*`` where it booted (its support). ``events`` collects (severity, text) for STATUSTEXT and
    ``changed`` says a mode or arming change wants an immediate HEARTBEAT; the server drains both.
    """

    def __init__(self, index: int, params: Params, plant_params: PlantParams, max_thrust_n: tuple[float, float],
                 home_y_m: float, home_z_m: float, fidelity: FidelityConfig | None = None) -> None:  # fmt: skip
        self.index = index
        self.fidelity = fidelity if fidelity is not None else FidelityConfig()
        self.params = params
        self.plant_params = plant_params
        self.max_thrust_n = max_thrust_n
        self.home_y_m = home_y_m
        self.home_z_m = home_z_m
        self.armed = False
        self.user_mode = Px4Mode.AUTO_LOITER  # PX4 boots in Hold (UserModeIntention.hpp)
        self.events: list[tuple[int, str]] = []
        self.changed = False
        # Set by a command whose refusal text PX4 sends before its COMMAND_ACK (the server reads and clears it).
        self.text_before_ack = False
        # Set by a DO_SET_MODE that named a mode: PX4 then answers it with two COMMAND_ACKs.
        self.mode_request_taken = False
        self._after_disarm = Px4Mode.AUTO_LOITER
        self._failsafe: _Failsafe | None = None
        self._terminated = False
        self._armed_at = 0.0
        self._taken_off = False
        self._landed_since: float | None = None
        self.land_detector = LandDetector(self.fidelity.land_detector)
        self._now = 0.0  # the last update's time [s]
        self._setpoint: Setpoint | None = None
        self._setpoint_t = -math.inf
        self._hold_target: tuple[float, float] | None = None
        self._takeoff_target: tuple[float, float] | None = None
        self._takeoff_alt_m: float | None = None
        self._land_y: float | None = None
        self._rtl_landing = False
        self._nav_prev: Px4Mode | None = None
        self._apply_attitude = False
        self._gains_version = -1
        self._gains = PositionGains()
        self._auto = AutoSettings()
        self._limits = ActuatorLimits(f_max_n=self.max_thrust_n, tilt_max_rad=math.radians(45.0))
        self.setpoints_accepted = 0
        self._refresh_settings()

    # -- state reported on the wire --

    @property
    def nav_mode(self) -> Px4Mode:
        """The mode actually flown (the failsafe's while one is active), what HEARTBEAT reports."""
        if self._failsafe is not None:
            return self._failsafe.mode
        return self.user_mode

    @property
    def in_failsafe(self) -> bool:
        return self._failsafe is not None

    @property
    def setpoint(self) -> Setpoint | None:
        return self._setpoint

    @property
    def position_target(self) -> tuple[float, float] | None:
        """The (y, z) [m] the position controller is flying to now, if any (POSITION_TARGET_LOCAL_NED)."""
        if not self.armed:
            return None
        nav = self.nav_mode
        if nav is Px4Mode.OFFBOARD:
            sp = self._setpoint
            return (sp.y_m, sp.z_m) if isinstance(sp, PositionSetpoint) else None
        if nav is Px4Mode.AUTO_TAKEOFF:
            return self._takeoff_target
        return self._hold_target

    def heartbeat(self) -> tuple[int, int, int]:
        """(base_mode, custom_mode, system_status) for HEARTBEAT."""
        mode = self.nav_mode
        if self._terminated:
            status = SystemStatus.FLIGHT_TERMINATION
        elif not self.armed:
            # PX4 reports UNINIT while disarmed in a mode it could not arm in (measured: Offboard without a stream,
            # the stick modes, Mission, Land, Return), else STANDBY.
            status = SystemStatus.STANDBY if self.arming_check(self._now) == "" else SystemStatus.UNINIT
        elif self._failsafe is not None:
            status = SystemStatus.CRITICAL
        else:
            status = SystemStatus.ACTIVE
        # TERMINATION reports as MANUAL (px4_custom_mode.h get_px4_custom_mode).
        shown = Px4Mode.MANUAL if self._terminated else mode
        if shown is Px4Mode.OFFBOARD and self._setpoint is None:
            # PX4 takes OFFBOARD's control flags from the newest setpoint's kind; before any, none are set
            # (disarmed switch without a stream: base_mode 1, measured; docs/conformance.md).
            base = MODE_FLAG_CUSTOM_MODE_ENABLED | (MODE_FLAG_SAFETY_ARMED if self.armed else 0)
            return base, shown.custom_mode, int(status)
        return base_mode_for(shown, self.armed), shown.custom_mode, int(status)

    def is_landed(self, view: VehicleView) -> bool:
        """The land detector's verdict: on the support ("contact"), or PX4's (after its delay, at low thrust)."""
        return self.land_detector.is_landed(view.on_support)

    def landed_state(self, view: VehicleView) -> LandedState:
        if self.is_landed(view):
            return LandedState.ON_GROUND
        mode = self.nav_mode
        if self.armed and mode is Px4Mode.AUTO_TAKEOFF:
            return LandedState.TAKEOFF
        if self.armed and (mode is Px4Mode.AUTO_LAND or (mode is Px4Mode.AUTO_RTL and self._rtl_landing)):
            return LandedState.LANDING
        return LandedState.IN_AIR

    # -- checks --

    def offboard_signal_ok(self, now: float) -> bool:
        """Any valid setpoint younger than COM_OF_LOSS_T (offboardCheck.cpp)."""
        return self._setpoint is not None and now < self._setpoint_t + self.params["COM_OF_LOSS_T"]

    def can_run(self, mode: Px4Mode, now: float) -> tuple[bool, str]:
        """Whether ``mode`` can run now, and if not why (modeCheck.cpp texts)."""
        if mode in NEVER_RUNS:
            return False, "No valid mission available" if mode is Px4Mode.AUTO_MISSION else "Mode not supported"
        if mode in NEEDS_STICKS:
            return False, "No manual control input"
        if mode is Px4Mode.OFFBOARD and not self.offboard_signal_ok(now):
            return False, "No offboard signal"
        return True, ""

    def arming_check(self, now: float) -> str:
        """ "" if arming is allowed in the current mode, else the reason."""
        mode = self.user_mode
        if self._terminated:
            return "Flight termination active"
        if mode in PREVENTS_ARMING:
            return "Mode not suitable for arming"
        ok, why = self.can_run(mode, now)
        return "" if ok else why

    def prearm_ok(self, now: float) -> bool:
        """SYS_STATUS PREARM_CHECK health bit (MAVSDK's is_armable)."""
        return self.armed or self.arming_check(now) == ""

    # -- commands --

    def _event(self, severity: int, text: str) -> None:
        # PX4 sends its texts with a trailing tab (measured on PX4 SITL: "Armed by external command\t"); the
        # server splits a longer one into STATUSTEXT chunks as PX4 does.
        self.events.append((severity, text + "\t"))

    def command_arm_disarm(self, p1: float, p2: float, now: float, view: VehicleView) -> Result:
        """MAV_CMD_COMPONENT_ARM_DISARM (Commander.cpp): p1 1 arm / 0 disarm, p2 21196 forces."""
        if not (math.isfinite(p1) and round(p1) in (0, 1)):
            self._event(SEV_CRITICAL, f"Unsupported ARM_DISARM param: {p1:.3f}")
            return Result.UNSUPPORTED  # PX4 leaves cmd_result at UNSUPPORTED here
        forced = math.isfinite(p2) and round(p2) == FORCE_ARM_DISARM_MAGIC
        if round(p1) == 1:
            return self.arm(now, view)
        return self.disarm(now, view, forced=forced, reason="external command")

    def arm(self, now: float, view: VehicleView) -> Result:
        if self.armed:
            return Result.ACCEPTED  # TRANSITION_NOT_CHANGED
        why = self.arming_check(now)
        if why:
            # PX4 reports a mode that cannot run as a health failure (measured in Offboard without a stream:
            # the ACK, then this text in two chunks).
            ok, _ = self.can_run(self.user_mode, now)
            self._event(SEV_CRITICAL, "Arming denied: " + ("Resolve system health failures first" if not ok else why))
            return Result.TEMPORARILY_REJECTED
        self.armed = True
        self._armed_at = now
        self._taken_off = not view.on_support
        self.land_detector.airborne = not view.on_support
        self._landed_since = None
        self._takeoff_target = None
        self._hold_target = None
        if view.on_support:
            # PX4 sets home on arming (COM_HOME_EN): the place the vehicle takes off from.
            self.home_y_m, self.home_z_m = view.kin.y_m, view.kin.z_m
        if self.user_mode is Px4Mode.OFFBOARD:
            self._apply_attitude = True
        self.changed = True
        self._event(SEV_INFO, "Armed by external command")
        return Result.ACCEPTED

    def disarm(self, now: float, view: VehicleView, forced: bool, reason: str) -> Result:
        if not self.armed:
            return Result.ACCEPTED
        if not forced and not self.is_landed(view):
            self._event(SEV_CRITICAL, "Disarming denied: not landed")
            self.text_before_ack = True  # measured: the text, then COMMAND_ACK TEMPORARILY_REJECTED
            return Result.TEMPORARILY_REJECTED
        self.armed = False
        self._failsafe = None
        self._taken_off = False
        self._landed_since = None
        self.user_mode = self._after_disarm
        self.changed = True
        self._event(SEV_INFO, f"Disarmed by {reason}")
        return Result.ACCEPTED

    def set_mode(self, mode: Px4Mode | None, now: float) -> Result:
        """A user mode change (DO_SET_MODE, SET_MODE, takeoff, land): UserModeIntention::change."""
        if mode is None:
            return Result.ACCEPTED  # no mode named: PX4 changes nothing and answers ACCEPTED
        if self._terminated:
            self._event(SEV_CRITICAL, f"Switching to {PX4_MODE_NAMES.get(mode, mode.label)} is currently not available")
            return Result.TEMPORARILY_REJECTED
        self.mode_request_taken = True
        if self.armed:
            ok, _why = self.can_run(mode, now)
            if not ok:
                # PX4 ACKs the request ACCEPTED, then TEMPORARILY_REJECTED, and does not switch (measured:
                # docs/conformance.md; the server sends the first ACK); its text does not say why.
                name = PX4_MODE_NAMES.get(mode, mode.label)
                self._event(SEV_CRITICAL, f"Switching to {name} is currently not available")
                return Result.TEMPORARILY_REJECTED
        if mode is not self.user_mode or self._failsafe is not None:
            self.changed = True
        self.user_mode = mode
        self._failsafe = None  # a user mode change takes over from a failsafe (allowUserTakeover Always)
        if mode not in PREVENTS_ARMING:
            self._after_disarm = mode
        self._on_enter(mode)
        return Result.ACCEPTED

    def takeoff(self, alt_above_home_m: float | None, now: float) -> Result:
        """MAV_CMD_NAV_TAKEOFF: switch to AUTO.TAKEOFF (climb to MIS_TAKEOFF_ALT, or ``alt``, then Hold)."""
        res = self.set_mode(Px4Mode.AUTO_TAKEOFF, now)
        if res is Result.ACCEPTED:
            self._takeoff_alt_m = alt_above_home_m
            self._takeoff_target = None
            if self.armed and alt_above_home_m is None:  # measured: armed only, after the ACK
                self._event(SEV_INFO, f"Using default takeoff altitude: {self._auto.takeoff_alt_m:.1f} m")
        return res

    def land(self, now: float) -> Result:
        """MAV_CMD_NAV_LAND: switch to AUTO.LAND at the current position."""
        res = self.set_mode(Px4Mode.AUTO_LAND, now)
        if res is Result.ACCEPTED:
            self._event(SEV_INFO, "Landing at current position")
        return res

    def _on_enter(self, mode: Px4Mode) -> None:
        # Targets are taken at the next update, from the kinematics then.
        self._hold_target = None
        self._land_y = None
        self._rtl_landing = False
        if mode is Px4Mode.OFFBOARD:
            self._apply_attitude = True

    def accept_setpoint(self, sp: Setpoint, now: float) -> bool:
        """A validated setpoint: it refreshes the offboard signal. True if an attitude setpoint should reach
        the plant now (armed and flying OFFBOARD), as PX4 publishes setpoints only in OFFBOARD."""
        self._setpoint = sp
        self._setpoint_t = now
        self.setpoints_accepted += 1
        return isinstance(sp, AttitudeSetpoint) and self.armed and self.nav_mode is Px4Mode.OFFBOARD

    def force_disarm(self, reason: str) -> None:
        """Disarm whatever the state (kill from a failsafe)."""
        if self.armed:
            self.armed = False
            self._failsafe = None
            self._taken_off = False
            self.user_mode = self._after_disarm
            self.changed = True
            self._event(SEV_CRITICAL, f"Disarmed by {reason}")

    # -- the periodic update --

    def _refresh_settings(self) -> None:
        p = self.params
        if p.version == self._gains_version:
            return
        self._gains_version = p.version
        self._gains = replace(PositionGains(), pos_p_xy=max(p["MPC_XY_P"], 1e-3), pos_p_z=max(p["MPC_Z_P"], 1e-3),
                              vel_p_xy=p["MPC_XY_VEL_P_ACC"], vel_p_z=p["MPC_Z_VEL_P_ACC"])  # fmt: skip
        self._auto = replace(AutoSettings(), takeoff_alt_m=max(p["MIS_TAKEOFF_ALT"], 0.05),
                             takeoff_speed_m_s=p["MPC_TKO_SPEED"], land_speed_m_s=p["MPC_LAND_SPEED"])  # fmt: skip
        self._limits = ActuatorLimits(f_max_n=self.max_thrust_n, tilt_max_rad=math.radians(p["MPC_TILTMAX_AIR"]))
        crawl = min(LAND_CRAWL_SPEED_M_S, self._auto.land_speed_m_s)
        self._auto_crawl = replace(self._auto, land_speed_m_s=crawl)
        self._auto_descend = replace(self._auto, land_speed_m_s=FAILSAFE_DESCENT_M_S)

    def update(self, now: float, view: VehicleView) -> PlaneCommand | AttitudeCommand | None:
        """Advance the state machine to ``now`` and say what the plant should fly (None: keep the current
        command, i.e. the latest offboard attitude setpoint)."""
        self._refresh_settings()
        self._now = now
        self._watch_offboard(now)
        self._detect_landing(now, view)
        self._watch_landing(now, view)
        nav = self.nav_mode
        if nav is not self._nav_prev:
            self._nav_prev = nav
            self._hold_target = None
            self._land_y = None
            if nav is Px4Mode.OFFBOARD:
                self._apply_attitude = True
        if not self.armed:
            return PlaneCommand(*idle_command())
        return self._fly(nav, view)

    def _watch_offboard(self, now: float) -> None:
        if not self.armed or self.user_mode is not Px4Mode.OFFBOARD:
            return
        lost = not self.offboard_signal_ok(now)
        if lost and self._failsafe is None:
            act = int(self.params["COM_OBL_RC_ACT"])
            if act == 7:
                self._event(SEV_CRITICAL, "Failsafe: no offboard signal, disarming")
                self.force_disarm("failsafe")
                return
            if act == 6:
                self._event(SEV_CRITICAL, "Failsafe: no offboard signal, terminating")
                self._terminated = True
                self.force_disarm("failsafe")
                return
            mode = OBL_ACTIONS.get(act, Px4Mode.POSCTL)
            self._failsafe = _Failsafe(mode, "offboard signal lost")
            self.changed = True
            self._event(SEV_CRITICAL, "Failsafe activated")  # PX4's words (measured), whatever the action
        elif not lost and self._failsafe is not None:
            # Mode fallback clears when its condition clears (failsafe.cpp checkModeFallback).
            self._failsafe = None
            self.changed = True
            self._apply_attitude = True
            self._event(SEV_INFO, "Failsafe cleared: offboard signal regained")

    def _thrust_low(self) -> bool:
        """What PX4's land detector calls low thrust: anything but an OFFBOARD attitude setpoint at or above
        LOW_THRUST_SHARE of the hover thrust (the autopilot's own modes idle on the support)."""
        sp = self._setpoint
        if not (self.armed and self.nav_mode is Px4Mode.OFFBOARD and isinstance(sp, AttitudeSetpoint)):
            return True
        return sp.thrust < LOW_THRUST_SHARE * self.params["MPC_THR_HOVER"]

    def _detect_landing(self, now: float, view: VehicleView) -> None:
        """The land detector (``land_detector``): "Takeoff detected" once it no longer calls the vehicle landed,
        "Landing detected" when it does again."""
        said = self.land_detector.update(now, on_support=view.on_support, armed=self.armed,
                                         thrust_low=not self.armed or self._thrust_low(),
                                         in_land=self.nav_mode is Px4Mode.AUTO_LAND)  # fmt: skip
        if said == "takeoff":
            self._taken_off = True  # PX4 then auto-disarms COM_DISARM_LAND after landing, also on the ground
            self._event(SEV_INFO, "Takeoff detected")
        elif said == "landing":
            self._event(SEV_INFO, "Landing detected")

    def _watch_landing(self, now: float, view: VehicleView) -> None:
        if not self.armed:
            return
        if not view.on_support:
            self._taken_off = True
        if not self.is_landed(view):
            self._landed_since = None
            return
        if self._landed_since is None:
            self._landed_since = now
        if self._taken_off:
            limit = self.params["COM_DISARM_LAND"]
            if limit > 0 and now - self._landed_since >= limit:
                self.disarm(now, view, forced=False, reason="landing")
        else:
            limit = self.params["COM_DISARM_PRFLT"]
            if limit > 0 and now - self._armed_at >= limit:
                self.disarm(now, view, forced=False, reason="auto preflight disarming")

    def _fly(self, nav: Px4Mode, view: VehicleView) -> PlaneCommand | AttitudeCommand | None:
        kin = view.kin
        i, pp, g, lim, auto = self.index, self.plant_params, self._gains, self._limits, self._auto
        if nav is Px4Mode.OFFBOARD:
            sp = self._setpoint
            if isinstance(sp, AttitudeSetpoint):
                if self._apply_attitude:
                    self._apply_attitude = False
                    return AttitudeCommand(sp.q, sp.thrust)
                return None
            if isinstance(sp, PositionSetpoint):
                return PlaneCommand(*hold_command(i, kin, (sp.y_m, sp.z_m), pp, g, lim))
            if isinstance(sp, VelocitySetpoint):
                return PlaneCommand(*velocity_command(i, kin, (sp.y_dot_m_s, sp.z_dot_m_s), pp, g, lim))
            return PlaneCommand(*idle_command())
        if nav is Px4Mode.AUTO_TAKEOFF:
            if self._takeoff_target is None:
                alt = self._takeoff_alt_m if self._takeoff_alt_m is not None else auto.takeoff_alt_m
                if kin.z_m >= self.home_z_m + alt - auto.takeoff_tol_m and not view.on_support:
                    self._event(SEV_INFO, "Already higher than takeoff altitude")
                    self._switch_auto(Px4Mode.AUTO_LOITER)
                    return self._fly(Px4Mode.AUTO_LOITER, view)
                self._takeoff_target = (kin.y_m, self.home_z_m + alt)
            if not view.on_support and takeoff_done(kin, self._takeoff_target, auto):
                target = self._takeoff_target
                self._switch_auto(Px4Mode.AUTO_LOITER)
                self._hold_target = target
                return PlaneCommand(*hold_command(i, kin, target, pp, g, lim))
            return PlaneCommand(*takeoff_command(i, kin, self._takeoff_target, pp, g, lim, auto))
        if nav is Px4Mode.AUTO_LAND or (nav is Px4Mode.AUTO_RTL and self._rtl_landing):
            if view.on_support:
                return PlaneCommand(*idle_command())
            if self._land_y is None:
                self._land_y = kin.y_m
            if self.fidelity.land_crawl and kin.z_m - self.home_z_m < LAND_CRAWL_HEIGHT_M:
                auto = self._auto_crawl
            return PlaneCommand(*land_command(i, kin, self._land_y, pp, g, lim, auto))
        if self._failsafe is not None and nav in NEEDS_STICKS and self.fidelity.failsafe_descent:
            # PX4 without RC cannot fly the stick mode it falls back to: it reports that mode and descends.
            if view.on_support:
                return PlaneCommand(*idle_command())
            if self._land_y is None:
                self._land_y = kin.y_m
            return PlaneCommand(*land_command(i, kin, self._land_y, pp, g, lim, self._auto_descend))
        if nav is Px4Mode.AUTO_RTL:
            if view.on_support:
                return PlaneCommand(*idle_command())
            if self._hold_target is None:
                self._hold_target = (self.home_y_m, max(kin.z_m, self.home_z_m + auto.takeoff_alt_m))
            if abs(kin.y_m - self._hold_target[0]) < 0.3 and abs(kin.y_dot_m_s) < 0.3:
                self._rtl_landing = True
                self._land_y = self._hold_target[0]
            return PlaneCommand(*hold_command(i, kin, self._hold_target, pp, g, lim))
        # Hold, Position and the failsafe's Altitude/Stabilized stand-ins: hold where the mode began; on the
        # support, stay idle (PX4's loiter does not take off from the ground).
        if view.on_support:
            return PlaneCommand(*idle_command())
        if self._hold_target is None:
            self._hold_target = (kin.y_m, kin.z_m)
        return PlaneCommand(*hold_command(i, kin, self._hold_target, pp, g, lim))

    def _switch_auto(self, mode: Px4Mode) -> None:
        """A mode change made by the autopilot itself (takeoff done -> Hold)."""
        self.user_mode = mode
        self._after_disarm = mode
        self._nav_prev = mode
        self._hold_target = None
        self.changed = True
