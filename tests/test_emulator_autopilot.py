"""sim_plant.autopilot: the PX4-like state machine on its own (no sockets, no plant). Its input is data (the
vehicle's kinematics and support contact), so these tests feed it exactly the situations PX4's rules
distinguish and check the verdicts Commander.cpp, UserModeIntention.cpp and failsafe.cpp give."""

from __future__ import annotations

import math

import pytest
from emulator_fixtures import SCENARIO as SCENARIO_PATH

from mavlift.config import load_scenario
from mavlift.link.px4 import Px4Mode, Result
from sim_plant.autopilot import Autopilot, LandedState, SystemStatus, VehicleView
from sim_plant.flight_control import PlaneKinematics
from sim_plant.land_detector import LAND_DETECT_IN_LAND_S, LAND_DETECT_S
from sim_plant.params import Params, param_table
from sim_plant.setpoints import AttitudeSetpoint, PlaneCommand
from sim_plant.settings import FidelityConfig

SC = load_scenario(SCENARIO_PATH)
P = SC.params
F_MAX = 245.0  # N, a thrust limit well above the hover share (m1 + m3/2) g = 122.5 N
ON_SUPPORT = VehicleView(PlaneKinematics(0.0, 8.0, 0.0, 0.0), True)
IN_AIR = VehicleView(PlaneKinematics(0.0, 10.0, 0.0, 0.0), False)
SP = AttitudeSetpoint(q=(1.0, 0.0, 0.0, 0.0), thrust=0.5)


#: The fast switches of ``[fidelity]`` (contact land detector, no crawl, no failsafe descent); the checks of the
#: PX4-like defaults pass ``fidelity=FidelityConfig()``.
FAST = FidelityConfig(heartbeat_on_change=True, land_detector="contact", land_crawl=False, failsafe_descent=False,
                      ekf_z_offset_m=(0.0, 0.0))  # fmt: skip


def make(fidelity: FidelityConfig = FAST, **overrides: float) -> Autopilot:
    defs = param_table(0, P, 0.05, math.radians(45), 0.5, F_MAX, 500.0)
    return Autopilot(0, Params(defs, overrides), P, (F_MAX, F_MAX), home_y_m=0.0, home_z_m=8.0, fidelity=fidelity)


def texts(ap: Autopilot) -> str:
    out = " | ".join(t for _, t in ap.events)
    ap.events.clear()
    return out


def test_boots_disarmed_in_hold_standby() -> None:
    ap = make()
    assert ap.heartbeat() == (29, Px4Mode.AUTO_LOITER.custom_mode, SystemStatus.STANDBY)
    assert ap.landed_state(ON_SUPPORT) is LandedState.ON_GROUND
    assert ap.prearm_ok(0.0)


def test_disarmed_mode_changes_are_always_accepted_and_arming_then_checks_the_mode() -> None:
    ap = make()
    assert ap.set_mode(Px4Mode.OFFBOARD, 0.0) is Result.ACCEPTED  # "Always allow mode change while disarmed"
    assert not ap.prearm_ok(0.0)
    assert ap.command_arm_disarm(1.0, math.nan, 0.0, ON_SUPPORT) is Result.TEMPORARILY_REJECTED
    assert "Arming denied: Resolve system health failures first" in texts(ap)  # PX4's words (measured)
    ap.accept_setpoint(SP, 0.0)  # one setpoint younger than COM_OF_LOSS_T is enough (no minimum streaming)
    assert ap.command_arm_disarm(1.0, math.nan, 0.5, ON_SUPPORT) is Result.ACCEPTED
    assert ap.armed and ap.heartbeat()[0] == 145 and ap.changed


def test_forced_arm_over_mavlink_still_runs_the_checks() -> None:
    ap = make()
    ap.set_mode(Px4Mode.AUTO_LAND, 0.0)  # Land prevents arming
    assert ap.command_arm_disarm(1.0, 21196.0, 0.0, ON_SUPPORT) is Result.TEMPORARILY_REJECTED
    assert "Mode not suitable for arming" in texts(ap)
    for stick_mode in (Px4Mode.MANUAL, Px4Mode.STABILIZED, Px4Mode.ALTCTL, Px4Mode.ACRO):
        ap.set_mode(stick_mode, 0.0)
        assert ap.command_arm_disarm(1.0, 21196.0, 0.0, ON_SUPPORT) is Result.TEMPORARILY_REJECTED
    assert "Arming denied: Resolve system health failures first" in texts(ap)


def test_armed_switch_to_offboard_needs_a_live_setpoint_stream() -> None:
    ap = make()
    assert ap.arm(0.0, ON_SUPPORT) is Result.ACCEPTED
    # PX4 SITL (measured, docs/conformance.md): ACCEPTED, then TEMPORARILY_REJECTED (the result here: the server
    # sends the first), no switch, "... is currently not available".
    assert ap.set_mode(Px4Mode.OFFBOARD, 0.1) is Result.TEMPORARILY_REJECTED
    assert "Switching to Offboard is currently not available" in texts(ap) and ap.user_mode is Px4Mode.AUTO_LOITER
    ap.accept_setpoint(SP, 0.2)
    assert ap.set_mode(Px4Mode.OFFBOARD, 1.19) is Result.ACCEPTED  # 0.99 s old: still live
    assert ap.user_mode is Px4Mode.OFFBOARD
    ap.set_mode(Px4Mode.AUTO_LOITER, 1.19)
    ap.set_mode(Px4Mode.OFFBOARD, 1.21)  # 1.01 s old: lost
    assert ap.user_mode is Px4Mode.AUTO_LOITER and "Offboard is currently not available" in texts(ap)
    assert ap.set_mode(Px4Mode.AUTO_MISSION, 1.3) is Result.TEMPORARILY_REJECTED  # no mission here: not entered
    assert ap.user_mode is Px4Mode.AUTO_LOITER and "Mission is currently not available" in texts(ap)
    for stick_mode in (Px4Mode.MANUAL, Px4Mode.STABILIZED, Px4Mode.ALTCTL, Px4Mode.POSCTL, Px4Mode.ACRO):
        ap.set_mode(stick_mode, 1.3)  # no RC in SITL: PX4 refuses every stick mode, Position too
        assert ap.user_mode is Px4Mode.AUTO_LOITER


def test_disarm_needs_landed_unless_forced() -> None:
    ap = make()
    ap.arm(0.0, ON_SUPPORT)
    assert ap.command_arm_disarm(0.0, math.nan, 1.0, IN_AIR) is Result.TEMPORARILY_REJECTED
    assert "Disarming denied: not landed" in texts(ap) and ap.armed
    assert ap.command_arm_disarm(0.0, 21196.0, 1.0, IN_AIR) is Result.ACCEPTED  # kill
    assert not ap.armed


@pytest.mark.parametrize("bad", [math.nan, math.inf, 2.0, -1.0])  # (0.4 rounds to 0: a disarm, as lroundf)
def test_arm_disarm_with_an_unsupported_param_is_unsupported(bad: float) -> None:
    ap = make()
    assert ap.command_arm_disarm(bad, 0.0, 0.0, ON_SUPPORT) is Result.UNSUPPORTED
    assert not ap.armed and "Unsupported ARM_DISARM param" in texts(ap)


def _offboard_flying(ap: Autopilot) -> None:
    ap.accept_setpoint(SP, 0.0)
    ap.arm(0.0, ON_SUPPORT)
    assert ap.set_mode(Px4Mode.OFFBOARD, 0.0) is Result.ACCEPTED
    ap.update(0.01, IN_AIR)


@pytest.mark.parametrize(("action", "mode"), [(0, Px4Mode.POSCTL), (4, Px4Mode.AUTO_LAND), (5, Px4Mode.AUTO_LOITER)])
def test_offboard_loss_failsafe_after_com_of_loss_t(action: int, mode: Px4Mode) -> None:
    ap = make(COM_OBL_RC_ACT=action)
    _offboard_flying(ap)
    ap.update(0.99, IN_AIR)
    assert ap.nav_mode is Px4Mode.OFFBOARD and not ap.in_failsafe
    texts(ap)
    ap.update(1.01, IN_AIR)
    assert ap.nav_mode is mode and ap.in_failsafe
    base, custom, status = ap.heartbeat()
    assert custom == mode.custom_mode and status == SystemStatus.CRITICAL and base & 128
    assert ap.user_mode is Px4Mode.OFFBOARD and "Failsafe activated" in texts(ap)
    # The mode fallback clears when the signal returns (the user still wants OFFBOARD) ...
    ap.accept_setpoint(SP, 1.5)
    ap.update(1.51, IN_AIR)
    assert ap.nav_mode is Px4Mode.OFFBOARD and ap.heartbeat()[2] == SystemStatus.ACTIVE
    # ... or on a user mode change.
    ap.update(2.6, IN_AIR)
    assert ap.in_failsafe
    assert ap.set_mode(Px4Mode.AUTO_LOITER, 2.7) is Result.ACCEPTED and not ap.in_failsafe


def test_offboard_loss_disarm_action_disarms() -> None:
    ap = make(COM_OBL_RC_ACT=7)
    _offboard_flying(ap)
    ap.update(1.2, IN_AIR)
    assert not ap.armed


def test_takeoff_climbs_then_holds_and_land_ends_disarmed() -> None:
    ap = make(MIS_TAKEOFF_ALT=2.0)
    ap.arm(0.0, ON_SUPPORT)
    assert ap.takeoff(None, 0.0) is Result.ACCEPTED
    cmd = ap.update(0.01, ON_SUPPORT)
    assert isinstance(cmd, PlaneCommand) and cmd.thrust_n > (P.m1 + P.m3 / 2) * P.g  # lifts off its support
    ap.update(0.5, VehicleView(PlaneKinematics(0.0, 9.0, 0.0, 1.0), False))
    assert ap.nav_mode is Px4Mode.AUTO_TAKEOFF
    assert ap.landed_state(VehicleView(PlaneKinematics(0.0, 9.0, 0.0, 1.0), False)) is LandedState.TAKEOFF
    ap.update(2.0, VehicleView(PlaneKinematics(0.0, 10.0, 0.0, 0.0), False))  # 2 m above the support
    assert ap.nav_mode is Px4Mode.AUTO_LOITER and ap.position_target == (0.0, 10.0)
    assert ap.land(3.0) is Result.ACCEPTED
    assert ap.landed_state(IN_AIR) is LandedState.LANDING
    ap.update(6.0, ON_SUPPORT)  # touchdown
    assert ap.armed
    ap.update(7.9, ON_SUPPORT)
    assert ap.armed  # COM_DISARM_LAND = 2 s not yet over
    ap.update(8.01, ON_SUPPORT)
    assert not ap.armed and "Disarmed by landing" in texts(ap)
    assert ap.user_mode is Px4Mode.AUTO_LOITER  # back to the last mode that allows arming


def test_preflight_auto_disarm_if_never_taken_off() -> None:
    ap = make(COM_DISARM_PRFLT=3.0)
    ap.arm(0.0, ON_SUPPORT)
    ap.update(2.9, ON_SUPPORT)
    assert ap.armed
    ap.update(3.01, ON_SUPPORT)
    assert not ap.armed and "auto preflight disarming" in texts(ap)


def test_params_validate_what_feeds_the_emulator() -> None:
    defs = param_table(1, P, 0.05, math.radians(45), 0.5, F_MAX, 500.0)
    p = Params(defs)
    assert p["MAV_SYS_ID"] == 2 and p["SIM_MASS"] == P.m2 and p["SIM_CABLE_LEN"] == P.l2
    assert p.names == sorted(p.names)  # listed in name order, as PX4 lists them
    assert p.set("COM_OF_LOSS_T", 2.5) == "" and p["COM_OF_LOSS_T"] == 2.5
    assert "read-only" in p.set("SIM_TAU", 0.1) and p["SIM_TAU"] == 0.05
    assert "finite" in p.set("COM_OF_LOSS_T", math.nan) and p["COM_OF_LOSS_T"] == 2.5
    assert "must be in" in p.set("COM_OF_LOSS_T", 100.0)
    assert "integer" in p.set("COM_OBL_RC_ACT", 1.5)
    assert "unknown" in p.set("NO_SUCH_PARAM", 1.0)
    with pytest.raises(ValueError, match="unknown parameter"):
        Params(defs, {"NOPE": 1.0})
    with pytest.raises(ValueError, match="COM_OBL_RC_ACT"):
        Params(defs, {"COM_OBL_RC_ACT": 9.0})


# --- the PX4-like defaults of [fidelity] (measured on PX4 SITL: docs/conformance.md) ----------------------------

PX4_LIKE = FidelityConfig()


def test_disarmed_in_a_mode_that_cannot_arm_reports_uninit() -> None:
    ap = make(PX4_LIKE)
    ap.update(0.0, ON_SUPPORT)
    assert ap.heartbeat()[2] == SystemStatus.STANDBY  # Hold: arming allowed
    ap.set_mode(Px4Mode.OFFBOARD, 0.0)  # no stream: PX4 could not arm here
    ap.update(0.01, ON_SUPPORT)
    assert ap.heartbeat()[2] == SystemStatus.UNINIT


def test_px4_land_detector_refuses_a_disarm_at_offboard_thrust_on_the_ground() -> None:
    ap = make(PX4_LIKE)
    hover = ap.params["MPC_THR_HOVER"]
    ap.accept_setpoint(AttitudeSetpoint(q=(1.0, 0.0, 0.0, 0.0), thrust=0.4 * hover), 0.0)  # PX4: 0.2 of 0.5
    assert ap.arm(0.0, ON_SUPPORT) is Result.ACCEPTED
    ap.set_mode(Px4Mode.OFFBOARD, 0.0)
    for k in range(1, 200):  # 2 s on the support at that thrust
        ap.accept_setpoint(AttitudeSetpoint(q=(1.0, 0.0, 0.0, 0.0), thrust=0.4 * hover), k * 0.01)
        ap.update(k * 0.01, ON_SUPPORT)
    texts(ap)
    assert ap.landed_state(ON_SUPPORT) is not LandedState.ON_GROUND
    assert ap.disarm(2.0, ON_SUPPORT, forced=False, reason="external command") is Result.TEMPORARILY_REJECTED
    assert ap.text_before_ack and "Disarming denied: not landed" in texts(ap)  # PX4 sends the text first
    # At low thrust (PX4: 0.05) the detector says landed after its delay, and the disarm goes through.
    t = 2.0
    while t < 2.0 + LAND_DETECT_S + 0.05:
        t += 0.01
        ap.accept_setpoint(AttitudeSetpoint(q=(1.0, 0.0, 0.0, 0.0), thrust=0.1 * hover), t)
        ap.update(t, ON_SUPPORT)
    assert ap.landed_state(ON_SUPPORT) is LandedState.ON_GROUND
    assert ap.disarm(t, ON_SUPPORT, forced=False, reason="external command") is Result.ACCEPTED


def test_px4_land_detector_lands_late_after_a_flight_then_auto_disarms() -> None:
    ap = make(PX4_LIKE)
    assert ap.arm(0.0, ON_SUPPORT) is Result.ACCEPTED
    ap.update(0.01, IN_AIR)
    assert "Takeoff detected" in texts(ap)
    ap.land(0.02)
    ap.update(1.0, ON_SUPPORT)  # touchdown
    assert ap.armed and ap.landed_state(ON_SUPPORT) is not LandedState.ON_GROUND
    ap.update(1.0 + LAND_DETECT_IN_LAND_S - 0.05, ON_SUPPORT)
    assert ap.armed and ap.landed_state(ON_SUPPORT) is not LandedState.ON_GROUND
    ap.update(1.0 + LAND_DETECT_IN_LAND_S + 0.01, ON_SUPPORT)
    assert ap.landed_state(ON_SUPPORT) is LandedState.ON_GROUND and "Landing detected" in texts(ap)
    t_landed = 1.0 + LAND_DETECT_IN_LAND_S + 0.01
    ap.update(t_landed + ap.params["COM_DISARM_LAND"] - 0.05, ON_SUPPORT)
    assert ap.armed
    ap.update(t_landed + ap.params["COM_DISARM_LAND"] + 0.01, ON_SUPPORT)
    assert not ap.armed and "Disarmed by landing" in texts(ap)


def test_contact_land_detector_lands_at_touchdown() -> None:
    ap = make()
    ap.arm(0.0, ON_SUPPORT)
    ap.update(0.01, IN_AIR)
    ap.land(0.02)
    ap.update(1.0, ON_SUPPORT)
    assert ap.landed_state(ON_SUPPORT) is LandedState.ON_GROUND


def _vertical_thrust(cmd: object) -> float:
    assert isinstance(cmd, PlaneCommand)
    return cmd.thrust_n * math.cos(cmd.phi_rad)


@pytest.mark.parametrize("descent", [True, False])
def test_offboard_loss_to_position_descends_without_rc(descent: bool) -> None:
    fid = FidelityConfig(failsafe_descent=descent, ekf_z_offset_m=(0.0, 0.0))
    ap = make(fid)
    _offboard_flying(ap)
    ap.update(1.01, IN_AIR)
    assert ap.nav_mode is Px4Mode.POSCTL and ap.in_failsafe
    cmd = ap.update(1.02, IN_AIR)  # at rest in the air
    weight = (P.m1 + P.m3 / 2) * P.g  # the vehicle and its share of the payload
    if descent:
        assert _vertical_thrust(cmd) < 0.95 * weight  # it starts down (PX4: 0.6 m/s until it lands)
    else:
        assert abs(_vertical_thrust(cmd) - weight) < 0.05 * weight  # it holds
