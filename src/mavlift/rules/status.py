"""What a mission is doing (``Phase``) and why it ended (``MissionStatus``, a ``Verdict`` with its reason).

Kept apart from the runner so the safety supervisor, the flight log and offline judgement can name phases
and outcomes without importing anything that talks to the network.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from mavlift.errors import MavliftError


class Phase(enum.StrEnum):
    """The runner's phase; the value is what control.csv's ``phase`` column and the status line show."""

    CONNECT = "connect"
    PREFLIGHT = "preflight"
    DRY_RUN = "dry-run"
    TAKEOVER = "takeover"  # --resume: both to Hold before the stream starts
    STREAM = "stream"  # setpoints streaming, not yet in OFFBOARD
    TENSION = "tension"  # tension-up: both climb slowly until the cables carry the payload, then lift it off
    FLY = "fly"  # both armed in OFFBOARD, the law flying them
    SET_DOWN = "set-down"  # the payload lowered to the ground, the cables slack, the vehicles moved apart
    LAND = "land"  # leaving OFFBOARD for AUTO.LAND, down to touchdown and disarm
    HOLD = "hold"  # leaving OFFBOARD for Hold (mission.on_failsafe = "hold")
    DISARM = "disarm"  # nothing took off: disarm on the ground
    KILL = "kill"  # forced disarm after a second interrupt

    @property
    def supervised(self) -> bool:
        """Whether the safety supervisor judges this phase (the stream and OFFBOARD: setpoints fly them)."""
        return self in (Phase.STREAM, Phase.TENSION, Phase.FLY, Phase.SET_DOWN)

    @property
    def in_offboard(self) -> bool:
        """The phases flown in OFFBOARD by the bridge's setpoints: a vehicle leaving OFFBOARD is a fault."""
        return self in (Phase.TENSION, Phase.FLY, Phase.SET_DOWN)

    @property
    def law_flies(self) -> bool:
        """Whether the law's setpoints are what is sent (the tension-up and the set-down send their own)."""
        return self in (Phase.STREAM, Phase.FLY)


class MissionStatus(enum.Enum):
    """Why a flown mission ended."""

    COMPLETE = "complete"
    TIMEOUT = "timeout"
    LINK_LOST = "link lost"
    SWING_LOST = "swing sensor lost"
    SWING_LIMIT = "swing limit"
    GEOFENCE = "geofence"
    SATURATED = "thrust or tilt saturated"
    LAW_FAILED = "the law failed"
    LOAD_NOT_FOUND = "tension-up never saw the payload's weight"
    PAYLOAD_LOW = "payload sinking toward the ground in flight"
    SET_DOWN_FAILED = "set-down never saw the cables slack"
    OFFBOARD_REJECTED = "offboard rejected"
    OFFBOARD_LOST = "a vehicle left offboard"
    ARM_REJECTED = "arm rejected"
    PREFLIGHT_FAILED = "preflight failed"
    CONNECT_FAILED = "connect failed"
    USER_ABORT = "user abort"
    KILLED = "killed"
    DRY_RUN = "dry run"

    @property
    def exit_code(self) -> int:
        """0 success, 2 bad input (nothing was armed), 1 failed safely."""
        if self in (MissionStatus.COMPLETE, MissionStatus.DRY_RUN):
            return 0
        if self in (MissionStatus.CONNECT_FAILED, MissionStatus.PREFLIGHT_FAILED):
            return 2
        return 1


@dataclass(frozen=True)
class Verdict:
    """A reason to end the flight: the status it ends with and one line saying what was seen."""

    status: MissionStatus
    reason: str

    def error(self) -> MissionAbortError:
        return MissionAbortError(self.status, self.reason)


class MissionAbortError(MavliftError, RuntimeError):
    """A procedure of the mission cannot go on; ``Mission.run`` applies the abort policy for ``status``."""

    def __init__(self, status: MissionStatus, reason: str) -> None:
        super().__init__(f"{status.name}: {reason}")
        self.status = status
        self.reason = reason
