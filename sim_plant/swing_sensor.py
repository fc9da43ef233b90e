"""The payload-sensor component: a second MAVLink component on one vehicle that samples the plant's true swing,
adds bias and noise, delays it, and publishes it as DEBUG_FLOAT_ARRAY (docs/interfaces.md) with its own
heartbeat, on the links its config names."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from mavlift.link.px4 import SwingEstimate, encode_swing, swing_flags
from sim_plant import wire
from sim_plant.faults import DelayLine

if TYPE_CHECKING:
    from sim_plant.server import Server
    from sim_plant.settings import SwingSensorConfig

mav = wire.DIALECT
_EPS_T = 1e-9


class SwingSensor:
    """The payload-sensor component: samples the plant's true swing, adds noise and bias, delays, publishes."""

    def __init__(self, cfg: SwingSensorConfig) -> None:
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

    def sample(self, theta: np.ndarray, theta_dot: np.ndarray, t: float, taut: bool | None = None) -> SwingEstimate:
        th = theta + self._bias
        thd = theta_dot.copy()
        if self._noise > 0:
            th = th + self._rng.normal(0.0, self._noise, 3)
        if self._noise_rate > 0:
            thd = thd + self._rng.normal(0.0, self._noise_rate, 3)
        est = SwingEstimate(time_usec=round(t * 1e6), theta=tuple(th.tolist()), theta_dot=tuple(thd.tolist()),
                            seq=self.seq, flags=swing_flags(taut))  # fmt: skip
        self.seq += 1
        return est

    def tick(self, srv: Server, t: float) -> None:
        """Everything due at emulator time ``t``: the heartbeat, a new sample, the delayed samples to publish."""
        cfg = self.cfg
        links = [lk for lk in srv.links[cfg.vehicle] if lk.kind in cfg.links]
        stopped = srv.faults.swing_stopped
        if t >= self.next_heartbeat - _EPS_T:
            self.next_heartbeat = max(self.next_heartbeat + 1.0, t + _EPS_T)
            if not stopped:
                hb = wire.spec("HEARTBEAT").pack(mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID, 0, 0,
                                                 mav.MAV_STATE_ACTIVE, 3)  # fmt: skip
                for lk in links:
                    srv.emit(lk, "HEARTBEAT", hb, compid=cfg.component_id)
        if t >= self.next_sample - _EPS_T:
            self.next_sample += self.period
            if self.next_sample <= t:
                self.next_sample = t + self.period
            if not stopped:
                th, thd = srv.plant.swing()
                # A plant whose cables can go slack (the 3-D plant) says whether both are taut; the rigid model's
                # cables always carry load, and its sensor leaves the flag unknown.
                taut = srv.plant.cables_taut() if hasattr(srv.plant, "cables_taut") else None
                self.pending.push(t + cfg.delay_s, self.sample(th, thd, t, taut))
        for est in self.pending.pop_due(t):
            if stopped:
                continue
            payload = wire.spec("DEBUG_FLOAT_ARRAY").pack(*encode_swing(est))
            for lk in links:
                srv.emit(lk, "DEBUG_FLOAT_ARRAY", payload, compid=cfg.component_id)
            self.sent += 1
