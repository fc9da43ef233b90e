"""Before anything is armed: connect, the preflight checks and stream requests, the vehicles' origins (from their
homes, their start heights), and the dry run. Each raises ``MissionAbortError`` (CONNECT_FAILED,
PREFLIGHT_FAILED) when it cannot go on: nothing has been armed or sent a setpoint then.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from mavlift.link import px4
from mavlift.offboard.fleet import CommandError, WaitTimeoutError, wait_for_heartbeats
from mavlift.offboard.steps import Steps
from mavlift.offboard.swing_source import OBSERVER_RATE_HZ
from mavlift.rules.status import MissionAbortError, MissionStatus, Phase

#: Streams of PX4's onboard (API) link the bridge never reads; ``mission.quiet_streams`` turns them off on
#: that link (SET_MESSAGE_INTERVAL -1), which spares the link and both ends' CPU. The GCS link keeps them.
#: (HIGHRES_IMU is not among them: the swing observer reads it, docs/observer.md.)
UNUSED_STREAMS: tuple[int, ...] = tuple(
    getattr(mavlink2, f"MAVLINK_MSG_ID_{n}")
    for n in ("ATTITUDE", "GLOBAL_POSITION_INT", "ODOMETRY", "ATTITUDE_TARGET",
              "POSITION_TARGET_LOCAL_NED", "VFR_HUD", "ALTITUDE", "GPS_RAW_INT", "TIMESYNC")
)  # fmt: skip


class Preflight(Steps):
    """The steps before the arming (``Mission.run``: ``connect``, ``check``, then ``print_dry_run`` or the flight)."""

    def connect(self) -> None:
        """A HEARTBEAT from every vehicle within ``connect_timeout_s``, saying what it waits for meanwhile."""
        self.loop.phase = Phase.CONNECT
        silent = wait_for_heartbeats(self.fleet, self.m.connect_timeout_s, self.out,
                                     stop_if=lambda: self.loop.verdict is not None)  # fmt: skip
        self.raise_verdict()
        if silent:
            names = ", ".join(v.name for v in silent)
            raise MissionAbortError(MissionStatus.CONNECT_FAILED,
                                    f"{names}: no HEARTBEAT within {self.m.connect_timeout_s:g} s")  # fmt: skip
        self.check_armed_state()

    def check_armed_state(self) -> None:
        """Armed vehicles only with ``resume``, and then both. Checked before the bridge sends a vehicle anything
        (no stream-rate request either), so a refused run has changed nothing."""
        armed = [v.cache.heartbeat is not None and v.cache.heartbeat.value.armed for v in self.vehicles]
        if not self.resume and any(armed):
            names = ", ".join(v.name for v, a in zip(self.vehicles, armed, strict=True) if a)
            why = f"{names}: already armed (land it first: mavlift land; or take it over in the air: --resume)"
            raise MissionAbortError(MissionStatus.PREFLIGHT_FAILED, why)
        if self.resume and not all(armed):
            names = ", ".join(v.name for v, a in zip(self.vehicles, armed, strict=True) if not a)
            why = f"--resume: {names}: not armed, nothing to resume (run without --resume)"
            raise MissionAbortError(MissionStatus.PREFLIGHT_FAILED, why)

    def check(self) -> None:
        """Every vehicle a PX4, its streams asked for at their rates, its position, origin and swing there."""
        self.loop.phase = Phase.PREFLIGHT
        m = self.m
        problems = []
        for v in self.vehicles:
            hb = v.cache.heartbeat
            assert hb is not None
            if hb.value.autopilot != mavlink2.MAV_AUTOPILOT_PX4:
                problems.append(f"{v.name}: autopilot {hb.value.autopilot} is not PX4")
        if problems:
            raise MissionAbortError(MissionStatus.PREFLIGHT_FAILED, "; ".join(problems))
        # Position at the loop rate: the loop steps on every new pair of positions. Confirmed, with retries:
        # a request lost on a lossy link left that vehicle at PX4's default rate (30 Hz), below what the law
        # needs, and the loop stepping on the other's positions alone.
        try:
            self.command_all(self.vehicles, px4.Cmd.SET_MESSAGE_INTERVAL,
                             (mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 1e6 / m.rate_hz),
                             label=f"LOCAL_POSITION_NED at {m.rate_hz:g} Hz")  # fmt: skip
        except CommandError as exc:
            raise MissionAbortError(MissionStatus.PREFLIGHT_FAILED, str(exc)) from None
        if m.quiet_streams:  # best effort: a stream left on costs CPU, not control
            for v in self.vehicles:
                for msg_id in UNUSED_STREAMS:
                    v.send_command(px4.Cmd.SET_MESSAGE_INTERVAL, (msg_id, -1.0))
        # The swing observer's inputs (docs/observer.md: a swing source, the sensor's fallback, what a blind run
        # reports), best effort: without them it says it cannot know.
        for v in self.vehicles:
            for msg_id in (mavlink2.MAVLINK_MSG_ID_HIGHRES_IMU, mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION):
                v.send_command(px4.Cmd.SET_MESSAGE_INTERVAL, (msg_id, 1e6 / OBSERVER_RATE_HZ))
        try:
            self.wait(lambda: all(v.cache.local_position is not None for v in self.vehicles), 3.0, "local position")
        except WaitTimeoutError:
            missing = [v.name for v in self.vehicles if v.cache.local_position is None]
            raise MissionAbortError(MissionStatus.PREFLIGHT_FAILED, f"no LOCAL_POSITION_NED from {missing}") from None
        for v in self.vehicles:  # one moment for both: see Vehicle.sync_time_base
            v.sync_time_base()
        if any(v.origin_from_home for v in self.cfg.vehicles):
            self.resolve_origins()
        self.correct_start_heights()
        if m.swing == "required":
            try:
                self.wait(lambda: self.loop.swing_entry() is not None, 3.0, "swing estimate")
            except WaitTimeoutError:
                raise MissionAbortError(MissionStatus.PREFLIGHT_FAILED,
                                        "no swing estimate (DEBUG_FLOAT_ARRAY 'SWING'); "
                                        "set mission.swing = 'disabled' to fly without one") from None  # fmt: skip
        self.loop.stepping = True

    def resolve_origins(self) -> None:
        """Place each ``origin = "home"`` vehicle's local NED origin in the paper's plane from the vehicles'
        GPS_GLOBAL_ORIGIN: its offset from vehicle 1's origin (PX4's map projection, ``px4.global_to_ned``),
        taken along the plane's axes, added to vehicle 1's configured origin."""
        try:
            self.wait(lambda: all(v.cache.global_origin is not None for v in self.vehicles), 3.0, "GPS_GLOBAL_ORIGIN")
        except WaitTimeoutError:
            missing = [v.name for v in self.vehicles if v.cache.global_origin is None]
            why = f"origin = 'home' needs GPS_GLOBAL_ORIGIN; none from {missing}"
            raise MissionAbortError(MissionStatus.PREFLIGHT_FAILED, why) from None
        ref = self.vehicles[0].cache.global_origin
        assert ref is not None
        lat0, lon0, alt0 = ref.value
        anchor = self.loop.mappings[0]
        out = list(self.loop.mappings)
        for i, (v, link) in enumerate(zip(self.vehicles, self.cfg.vehicles, strict=True)):
            if not link.origin_from_home:
                continue
            go = v.cache.global_origin
            assert go is not None
            n, e = px4.global_to_ned(go.value[0], go.value[1], lat0, lon0)
            d_ned = np.array([n, e, -(go.value[2] - alt0)])
            dy = float(d_ned @ anchor.y_unit_ned)
            out[i] = dataclasses.replace(link.mapping, origin_y_m=anchor.origin_y_m + dy,
                                         origin_z_m=anchor.origin_z_m - float(d_ned[2]))  # fmt: skip
            self.out.write(f"mavlift: {v.name}: origin from its home: paper ({out[i].origin_y_m:.3f}, "
                           f"{out[i].origin_z_m:.3f}) m\n")  # fmt: skip
        self.loop.mappings = (out[0], out[1])

    def correct_start_heights(self) -> None:
        """Take each vehicle's height estimate error at its start off its origin: PX4 sets home where the vehicle
        stands when it boots and again when it arms (its start point, on the ground), from its estimate, and
        EKF2 starts 0.4-0.6 m off the truth there (-0.41 / -0.63 m on two SIH instances: docs/conformance.md).
        Two vehicles on one payload that trusted those heights flew 0.2 m apart from the targets' geometry and
        never settled. HOME_POSITION's local z is that error; it is also there for ``--resume`` (set at the
        arming before). Without a HOME_POSITION within 3 s the heights stay as estimated (one warning line)."""
        for v in self.vehicles:
            v.send_command(px4.Cmd.REQUEST_MESSAGE, (float(mavlink2.MAVLINK_MSG_ID_HOME_POSITION),))
        try:
            self.wait(lambda: all(v.cache.home_ned_m is not None for v in self.vehicles), 3.0, "HOME_POSITION")
        except WaitTimeoutError:
            missing = [v.name for v in self.vehicles if v.cache.home_ned_m is None]
            self.out.write(f"mavlift: warning: no HOME_POSITION from {missing}: start heights not corrected\n")
            return
        out = list(self.loop.mappings)
        for i, v in enumerate(self.vehicles):
            home = v.cache.home_ned_m
            assert home is not None
            dz = float(home.value[2])  # local z of home, NED (down): the estimate's error where it stood
            if abs(dz) >= 0.005:
                out[i] = dataclasses.replace(out[i], origin_z_m=out[i].origin_z_m + dz)
                self.out.write(f"mavlift: {v.name}: home at local z {dz:+.3f} m: heights corrected by it\n")
        self.loop.mappings = (out[0], out[1])

    def print_dry_run(self, n: int = 5) -> None:
        """Compute setpoints from live telemetry and print them; nothing is armed and nothing is sent."""
        printed = 0
        loop = self.loop
        loop.phase = Phase.DRY_RUN

        def collect() -> bool:
            nonlocal printed
            if loop.last_step is not None and loop.steps > printed:
                sp1, sp2 = loop.last_step.setpoints
                self.out.write(
                    f"setpoint {printed + 1}: UAV1 q={np.round(sp1.q, 4).tolist()} thrust={sp1.thrust_norm:.3f} | "
                    f"UAV2 q={np.round(sp2.q, 4).tolist()} thrust={sp2.thrust_norm:.3f}\n"
                )
                printed = loop.steps
            return printed >= n

        self.wait(collect, 5.0, "telemetry for the dry run")
