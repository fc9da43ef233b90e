"""One vehicle as the bridge sees it: its link, its telemetry cache, and what it can be sent.

Every send carries the vehicle's explicit target system and the autopilot component; every message taken in
is filtered by source system first (a shared link must never mix two vehicles' state).
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from mavlift.link import px4, wire
from mavlift.link.transport import MavlinkLink
from mavlift.model.params import FloatArray
from mavlift.offboard.telemetry import TelemetryCache

#: Packed straight from pymavlink's struct (``wire``): the setpoint goes out at every control step.
_SET_ATTITUDE_TARGET = wire.spec("SET_ATTITUDE_TARGET")


@dataclass(frozen=True)
class Ack:
    command: int
    result: int
    rx_s: float


class Vehicle:
    """Vehicle ``index`` (0 or 1 = the paper's UAV 1 or 2), MAVLink system ``sysid``, on ``link``."""

    def __init__(self, index: int, sysid: int, link: MavlinkLink, *, compid: int = px4.AUTOPILOT_COMPONENT_ID,
                 swing_compid: int = px4.SWING_COMPONENT_ID) -> None:  # fmt: skip
        if not 1 <= sysid <= 255:
            raise ValueError(f"vehicle {index + 1}: sysid must be 1..255, got {sysid}")
        self.index = index
        self.sysid = sysid
        self.compid = compid
        self.swing_compid = swing_compid
        self.link = link
        self.cache = TelemetryCache()
        self.acks: dict[int, Ack] = {}  # the newest ACK per command
        self.ack_log: collections.deque[Ack] = collections.deque(maxlen=32)  # every ACK, oldest first (reports)
        self.foreign = 0  # messages on this link from other systems (ignored)
        self.time_base_s: float | None = None  # vehicle time minus bridge time at first contact

    @property
    def name(self) -> str:
        return f"vehicle {self.index + 1} (sysid {self.sysid}, {self.link.url})"

    def handle(self, msg: Any, now_s: float) -> None:
        if msg.get_srcSystem() != self.sysid:
            self.foreign += 1
            return
        comp = msg.get_srcComponent()
        t = msg.get_type()
        if t == "COMMAND_ACK":
            # An ACK for someone else on the same link (another GCS) is not ours to take.
            tgt = getattr(msg, "target_system", 0)
            if comp == self.compid and tgt in (0, self.link.mav.srcSystem):
                ack = Ack(int(msg.command), int(msg.result), now_s)
                self.acks[ack.command] = ack
                self.ack_log.append(ack)
            return
        if t == px4.SWING_MESSAGE and comp != self.swing_compid:
            return
        if t != px4.SWING_MESSAGE and t != "STATUSTEXT" and comp != self.compid:
            return  # another component of the vehicle (camera, gimbal): not the autopilot's telemetry
        self.cache.update(msg, now_s)
        if self.time_base_s is None and self.cache.vehicle_time_s is not None:
            self.time_base_s = self.cache.vehicle_time_s - now_s

    def sync_time_base(self) -> None:
        """Re-derive the vehicle-to-bridge clock offset from the newest timestamp and when it arrived.

        Call it for all vehicles at one moment once each has sent timestamps. Offsets taken at each
        vehicle's first contact disagree when the vehicles' clock runs at another rate than the bridge's
        (a sped-up emulator: a vehicle first heard 0.2 s later would look 0.6 s stale at 4x).
        """
        c = self.cache
        if c.vehicle_time_s is not None and c.vehicle_time_rx_s is not None:
            self.time_base_s = c.vehicle_time_s - c.vehicle_time_rx_s

    def to_bridge_time(self, vehicle_s: float) -> float:
        """A vehicle timestamp mapped onto the bridge clock through the offset seen at first contact."""
        return vehicle_s - (self.time_base_s or 0.0)

    # --- sending -----------------------------------------------------------------------------------------

    def send_command(self, cmd: int, params: tuple[float, ...], confirmation: int = 0) -> bool:
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        msg = self.link.mav.command_long_encode(self.sysid, self.compid, int(cmd), confirmation, *p[:7])
        return self.link.send(msg)

    def send_attitude_target(self, q: FloatArray | list[float], thrust_norm: float, time_boot_ms: int = 0) -> bool:
        """SET_ATTITUDE_TARGET with attitude and thrust (type_mask 7: body rates ignored, as MAVSDK sends).

        Thrust is always set: an attitude-only message keeps no PX4 in the air (px4-facts §8.3).
        """
        if type(q) is list:  # the loop's own floats (the step's output vector)
            qf: list[float] = q
        else:
            qa = np.asarray(q, dtype=np.float64)
            qf = qa.tolist() if qa.shape == (4,) else []
        if len(qf) != 4 or not all(map(math.isfinite, qf)) or not math.isfinite(thrust_norm):
            raise ValueError(f"{self.name}: refusing a non-finite setpoint q={q} thrust={thrust_norm}")
        s = _SET_ATTITUDE_TARGET
        payload = s.pack(
            int(time_boot_ms) & 0xFFFFFFFF, self.sysid, self.compid, px4.ATT_MASK_ATTITUDE_THRUST,
            qf, 0.0, 0.0, 0.0, float(min(max(thrust_norm, 0.0), 1.0)),
        )  # fmt: skip
        return self.link.send_payload(s, payload)

    def send_heartbeat(self) -> bool:
        """The companion's own heartbeat (MAV_TYPE_ONBOARD_CONTROLLER), so the vehicle sees a live peer."""
        mav = self.link.mav
        from pymavlink.dialects.v20 import common as m

        msg = mav.heartbeat_encode(m.MAV_TYPE_ONBOARD_CONTROLLER, m.MAV_AUTOPILOT_INVALID, 0, 0, m.MAV_STATE_ACTIVE)
        return self.link.send(msg)
