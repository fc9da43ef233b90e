"""What a flown mission may do: the loop's rate, the safety limits and the phases' settings (frozen, validated).

Defaults in one place, with units. A scenario TOML carries them in its ``[mission]`` table
(``mavlift.config.load_mission``). Pure values: the offline judgement (``rules.safety.judge_run``,
``sim.metrics``) reads them as the flown mission does, without importing the bridge.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from mavlift.errors import FieldError

#: The MissionSettings fields that must be positive numbers (validated here, read by mavlift.config).
POSITIVE_SETTINGS: tuple[str, ...] = (
    "rate_hz", "connect_timeout_s", "stream_before_offboard_s", "settle_band_m", "settle_hold_s", "timeout_s",
    "stale_s", "link_timeout_wall_s", "swing_limit_deg", "land_timeout_s", "lateral_kp_1_s2", "lateral_kd_1_s",
    "lateral_tilt_max_deg", "corridor_m", "saturation_window_s", "tension_climb_m_s", "tension_max_climb_m",
    "tension_timeout_s", "lift_off_m", "payload_low_m", "set_down_rate_m_s", "set_down_below_m", "set_down_apart_m",
    "set_down_timeout_s", "near_ground_m_s",
)  # fmt: skip


@dataclass(frozen=True)
class MissionSettings:
    """The loop and the safety net (times in seconds on the bridge clock unless said otherwise)."""

    law: str = "energy"
    rate_hz: float = 250.0
    allow_low_rate: bool = False
    connect_timeout_s: float = 10.0
    stream_before_offboard_s: float = 1.5  # PX4 wants a live stream before OFFBOARD; > 1 s as the brief says
    settle_band_m: float = 0.05
    settle_hold_s: float = 2.0
    timeout_s: float = 150.0  # flight phase, from the switch to OFFBOARD
    hold_s: float = 0.0  # vehicle time: fly (hold at the targets) at least this long after OFFBOARD before landing
    stale_s: float = 0.3  # vehicle time: telemetry older than this triggers the failsafe
    link_timeout_wall_s: float = 2.0  # real seconds with no message at all from a vehicle: link lost
    lateral_kp_1_s2: float = 1.0  # out-of-plane hold (control.lateral.LateralHold)
    lateral_kd_1_s: float = 1.8
    lateral_tilt_max_deg: float = 10.0
    quiet_streams: bool = True  # turn off API-link streams the bridge does not read (mission.UNUSED_STREAMS)
    swing: Literal["required", "disabled", "observer"] = "required"
    swing_limit_deg: float = 30.0
    on_failsafe: Literal["hold", "land"] = "hold"
    land_timeout_s: float = 90.0
    geofence_y_m: tuple[float, float] = (-50.0, 50.0)  # paper Y range the targets must lie in
    geofence_z_m: tuple[float, float] = (0.0, 60.0)  # paper Z range
    # m: in flight, each UAV must stay within this of the box spanned by where it was at the switch to
    # OFFBOARD and its target (a run-away, e.g. the law unstable on a slow link, is stopped early; GEOFENCE).
    corridor_m: float = 5.0
    # In flight, thrust or tilt clipped (Remark 1's limits) in more than ``saturation_share`` of the steps of
    # the last ``saturation_window_s`` [s, vehicle time]: the law is not in control (SATURATED).
    saturation_window_s: float = 0.5
    saturation_share: float = 0.5
    # us: after a pass, look for the next datagram without sleeping for this long before blocking in select
    # (0: always block). A sleeping process is woken 30-60 us after its datagram arrives, on each side of
    # every lockstep round trip; docs/offboard.md. Not used on a single CPU, where it would only delay the peer.
    busy_poll_us: float = 300.0
    # 1-99: the control loop's thread runs as SCHED_FIFO at this priority for the mission (0: the normal policy).
    # PX4 SITL's own threads are real-time; a normal-policy bridge is preempted by each of them
    # (mavlift.offboard.realtime, docs/offboard.md). Needs CAP_SYS_NICE or `ulimit -r`; refused: flies normally.
    rt_priority: int = 0
    # Phases for a payload that starts on the ground (offboard.phases, docs/offboard.md "Tension-up and set-down").
    # Tension-up, between OFFBOARD and the law: climb at tension_climb_m_s [m/s] until each vehicle's thrust
    # needed to hold the climb has risen by tension_load_share of m3 g / 2 (and the swing sensor reports both
    # cables taut, where it reports that), then lift the payload to lift_off_m [m] above the ground and hand over.
    # Not seen within tension_max_climb_m [m] of climb or tension_timeout_s [s]: LOAD_NOT_FOUND.
    tension_up: bool = False
    tension_climb_m_s: float = 0.15
    tension_load_share: float = 0.9
    tension_max_climb_m: float = 2.5
    tension_timeout_s: float = 60.0
    lift_off_m: float = 0.5
    # m: paper Z of the ground the payload lies on; in flight (with tension_up) the payload's centre below
    # payload_low_m above it is PAYLOAD_LOW.
    ground_z_m: float = 0.0
    payload_low_m: float = 0.25
    # Set-down, before the landing: descend at set_down_rate_m_s [m/s] until each vehicle's load has dropped by
    # (1 - set_down_slack_share) of m3 g / 2 from what it carried (and the sensor reports a slack cable, where it
    # can), then set_down_below_m [m] lower, then each vehicle set_down_apart_m [m] outward; then both land. Not slack
    # within set_down_timeout_s [s]: SET_DOWN_FAILED (they land where they are).
    set_down: bool = False
    set_down_rate_m_s: float = 0.2
    set_down_slack_share: float = 0.3
    set_down_below_m: float = 0.3
    set_down_apart_m: float = 0.4
    set_down_timeout_s: float = 40.0
    # m/s: both phases climb or descend this slowly while the payload is near the ground (phases.NEAR_GROUND_M):
    # where the cables go taut, the payload leaves the ground or lands.
    near_ground_m_s: float = 0.05

    def __post_init__(self) -> None:
        for name in POSITIVE_SETTINGS:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v <= 0:
                raise FieldError("mission", name, f"must be a positive number, got {v!r}")
        if isinstance(self.hold_s, bool) or not isinstance(self.hold_s, int | float) or not 0 <= self.hold_s < math.inf:
            raise FieldError("mission", "hold_s", f"must be a non-negative number, got {self.hold_s!r}")
        if self.hold_s >= self.timeout_s:
            raise FieldError(
                "mission", "hold_s", f"{self.hold_s:g} s must be less than timeout_s ({self.timeout_s:g} s)"
            )
        if self.stream_before_offboard_s <= 1.0:
            raise FieldError("mission", "stream_before_offboard_s", "must be more than 1 s (PX4 needs a live stream)")
        bp = self.busy_poll_us
        if isinstance(bp, bool) or not isinstance(bp, int | float) or not 0.0 <= bp <= 10000.0:
            raise FieldError("mission", "busy_poll_us", f"must be in [0, 10000] us, got {bp!r}")
        rp = self.rt_priority
        if isinstance(rp, bool) or not isinstance(rp, int) or not 0 <= rp <= 99:
            raise FieldError("mission", "rt_priority", f"must be an integer in 0..99 (0: off), got {rp!r}")
        sh = self.saturation_share
        if isinstance(sh, bool) or not isinstance(sh, int | float) or not 0.0 < sh <= 1.0:
            raise FieldError("mission", "saturation_share", f"must be in (0, 1], got {sh!r}")
        for name in ("tension_load_share", "set_down_slack_share"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not 0.0 < v < 1.0:
                raise FieldError("mission", name, f"must be in (0, 1), got {v!r}")
        if not 0.0 < self.set_down_slack_share < self.tension_load_share:
            raise FieldError("mission", "set_down_slack_share",
                             f"{self.set_down_slack_share:g} must be less than tension_load_share "
                             f"({self.tension_load_share:g})")  # fmt: skip
        gz = self.ground_z_m
        if isinstance(gz, bool) or not isinstance(gz, int | float) or not math.isfinite(gz):
            raise FieldError("mission", "ground_z_m", f"must be a finite number, got {gz!r}")
        if self.payload_low_m >= self.lift_off_m:
            why = f"{self.payload_low_m:g} m must be less than lift_off_m ({self.lift_off_m:g} m)"
            raise FieldError("mission", "payload_low_m", why)
        if self.tension_climb_m_s > 1.0 or self.set_down_rate_m_s > 1.0:
            name = "tension_climb_m_s" if self.tension_climb_m_s > 1.0 else "set_down_rate_m_s"
            raise FieldError("mission", name, f"must be at most 1 m/s (a slow climb), got {getattr(self, name)!r}")
        if self.swing not in ("required", "disabled", "observer"):
            raise FieldError("mission", "swing", f"must be 'required', 'disabled' or 'observer', got {self.swing!r}")
        if self.on_failsafe not in ("hold", "land"):
            raise FieldError("mission", "on_failsafe", f"must be 'hold' or 'land', got {self.on_failsafe!r}")
        for name in ("geofence_y_m", "geofence_z_m"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise FieldError("mission", name, f"must be [low, high] with low < high, got {[lo, hi]}")
