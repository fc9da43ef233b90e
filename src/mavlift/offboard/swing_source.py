"""The swing observer in the loop (docs/observer.md, issue 19): ``mission.swing = "observer"`` flies the law on its
estimate, and ``"required"`` (the DEBUG_FLOAT_ARRAY "SWING" sensor) falls back to it when the sensor goes silent or
stale.

``ObserverFeed`` takes each vehicle's newest HIGHRES_IMU, ATTITUDE_QUATERNION and LOCAL_POSITION_NED from its
telemetry cache and the thrust the bridge last sent, and runs ``estimation.SwingObserver`` once per new IMU sample
of vehicle 1 (the rate the bridge requests, ``OBSERVER_RATE_HZ``). While both vehicles report themselves on the
ground it measures the disagreement of their position estimates against the start's layout
(``SwingObserver.reference_on_ground``).

What the law gets: the estimate while it is valid; the payload plumb at rest (0, 0, 0) while the observer says a
cable is slack or the payload is not carried (as the tension-gated sensor reports, docs/plant3d.md) or while it
has not been confident for less than ``LOST_AFTER_S``; nothing (the mission's SWING_LOST) once it has not been
confident for longer.
"""

from __future__ import annotations

import math
from dataclasses import replace

from mavlift.estimation import ObserverParams, SwingEstimate, SwingObserver, VehicleSample
from mavlift.estimation.observer import load_kernels
from mavlift.frames import PlaneMapping
from mavlift.offboard.telemetry import LANDED_ON_GROUND
from mavlift.offboard.vehicle import Vehicle
from mavlift.sim.scenario import Scenario

#: HIGHRES_IMU and ATTITUDE_QUATERNION as the bridge requests them for the observer [Hz] (PX4's onboard-link
#: default for HIGHRES_IMU is 50 Hz; each update costs ~2 ms of Python).
OBSERVER_RATE_HZ = 50.0
#: Vehicle seconds the observer may be unsure in flight (not converged, loop-closure residual) before the swing
#: counts as lost [s].
LOST_AFTER_S = 5.0

_PLUMB = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


#: The reason while the autopilot, not the bridge, sets the thrust.
THRUST_UNKNOWN = "thrust unknown (the autopilot flies)"


def _expected_invalid(reason: str) -> bool:
    """Reasons that are a state of the load or of the flight, not doubt: a slack cable, a payload not (yet)
    carried, the autopilot flying."""
    return "slack" in reason or "not carried" in reason or reason == THRUST_UNKNOWN


class ObserverFeed:
    """One observer for one mission, fed from the vehicles' telemetry caches."""

    def __init__(self, scenario: Scenario) -> None:
        self.params = ObserverParams.from_plant(scenario.params)
        # load (or compile) the observer's kernels now (before the vehicles connect), not at its first update in
        # flight
        load_kernels(self.params)
        q = scenario.start.q
        self.rel_start_m = (float(q[2] - q[0]), float(q[3] - q[1]))  # h2 - h1 on the ground at the start
        self.observer: SwingObserver | None = None
        self._maps: tuple[PlaneMapping, PlaneMapping] | None = None
        self._last_imu_t: float | None = None
        self._unsure_since: float | None = None
        self.last: SwingEstimate | None = None
        self.updates = 0
        self.valid_updates = 0
        self.peak_theta_rad = [0.0, 0.0, 0.0]  # the largest |th_i| of a valid estimate
        self._first_ask_s: float | None = None  # when the loop first asked (the inputs take a moment to come)

    def update(self, vehicles: list[Vehicle], maps: tuple[PlaneMapping, PlaneMapping],
               thrust_sent_n: tuple[float, float], thrust_known: bool = True) -> SwingEstimate | None:  # fmt: skip
        """Run the observer on a new IMU sample of vehicle 1 (and the newest of everything else); the newest
        estimate (None before the first). ``thrust_known``: the vehicles fly the thrust the bridge sent (OFFBOARD,
        the flight); otherwise (on the ground before it, the autopilot landing them after it) the pulls cannot
        be told from the rotors, and only the ground reference runs."""
        c = [v.cache for v in vehicles]
        if any(x.imu is None or x.attitude_q is None or x.local_position is None for x in c):
            return self.last
        imu = c[0].imu
        assert imu is not None and imu.vehicle_s is not None
        t = vehicles[0].to_bridge_time(imu.vehicle_s)
        if self._last_imu_t is not None and t <= self._last_imu_t:
            return self.last
        self._last_imu_t = t
        if self.observer is None or maps != self._maps:
            # the maps change once, when the origins are resolved from home, before the flight
            self.observer = SwingObserver(self.params, maps)
            self._maps = maps
        samples = []
        for x, f in zip(c, thrust_sent_n, strict=True):
            lp = x.local_position.value.ned  # type: ignore[union-attr]
            q = x.attitude_q.value  # type: ignore[union-attr]
            samples.append(VehicleSample((float(q[0]), float(q[1]), float(q[2]), float(q[3])),
                                         x.imu.value, lp[:3], lp[3:], float(f), x.baro_alt_m))  # type: ignore[union-attr]  # fmt: skip
        if all(x.landed_state is not None and x.landed_state.value == LANDED_ON_GROUND for x in c):
            self.observer.reference_on_ground(samples[0], samples[1], self.rel_start_m)
        if not thrust_known:
            if self.last is not None:
                self.last = replace(self.last, time_s=t, valid=False, reason=THRUST_UNKNOWN)
            return self.last
        est = self.observer.update(t, samples[0], samples[1])
        self.updates += 1
        if est.valid:
            self.valid_updates += 1
            self.peak_theta_rad = [max(p, abs(th)) for p, th in zip(self.peak_theta_rad, est.theta_rad, strict=True)]
        if est.valid or _expected_invalid(est.reason):
            self._unsure_since = None
        elif self._unsure_since is None:
            self._unsure_since = t
        self.last = est
        return est

    def lost(self, now_s: float, stale_s: float) -> str | None:
        """Why the swing counts as lost now (bridge-clock vehicle time), or None: no estimate ``LOST_AFTER_S``
        after the loop first asked, vehicle 1's IMU older than ``stale_s`` (the mission's telemetry rule), or
        unsure for longer than ``LOST_AFTER_S``."""
        if self._first_ask_s is None:
            self._first_ask_s = now_s
        if self.last is None:
            if now_s - self._first_ask_s <= LOST_AFTER_S:
                return None
            return "no observer estimate (HIGHRES_IMU, ATTITUDE_QUATERNION and LOCAL_POSITION_NED from both)"
        if self._last_imu_t is not None and now_s - self._last_imu_t > stale_s:
            return f"observer inputs {now_s - self._last_imu_t:.1f} s old"
        if self._unsure_since is not None and now_s - self._unsure_since > LOST_AFTER_S:
            return f"observer unsure for {now_s - self._unsure_since:.1f} s ({self.last.reason})"
        return None

    def summary(self) -> dict[str, object]:
        """For summary.json: updates, how many were valid, the peak |th| of the valid ones [deg], the last reason."""
        return {
            "updates": self.updates,
            "valid_updates": self.valid_updates,
            "peak_theta_deg": [math.degrees(v) for v in self.peak_theta_rad],
            "last_reason": None if self.last is None else self.last.reason,
        }

    def swing(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """(theta [rad], theta_dot [rad/s]) for the law: the estimate when valid, else the payload plumb."""
        e = self.last
        if e is None or not e.valid or not all(map(math.isfinite, e.theta_rad + e.theta_dot_rad_s)):
            return _PLUMB
        return e.theta_rad, e.theta_dot_rad_s
