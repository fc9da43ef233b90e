"""Vehicle actions with typed results (MAVSDK's Action plugin as the model): arm, disarm, kill, takeoff, land,
hold and set mode, each one COMMAND_LONG (``Action``), performed on one or more vehicles at once and answered with
an ``ActionResult`` and the ACKs seen (``ActionOutcome``).

``Fleet.act`` performs an action and raises ``CommandError`` (its ``result`` an ``ActionResult``) for a vehicle that
refused or never answered: the mission's procedures, whose every refusal is a verdict. ``perform`` returns the
outcomes instead: the CLI's one-shot commands, which report each vehicle.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass
from enum import Enum
from typing import TYPE_CHECKING

from mavlift.errors import MavliftError
from mavlift.link import px4

if TYPE_CHECKING:
    from mavlift.offboard.fleet import Fleet
    from mavlift.offboard.vehicle import Vehicle

_NAN = math.nan


class ActionResult(Enum):
    """How a vehicle answered an action (MAV_RESULT, plus silence)."""

    SUCCESS = "success"  # ACCEPTED, or the vehicle's own state showed it took effect
    TEMPORARILY_REJECTED = "temporarily rejected"  # e.g. PX4's "Switching to Offboard is currently not available"
    DENIED = "denied"  # e.g. "Arming denied: ..."
    UNSUPPORTED = "unsupported"
    FAILED = "failed"
    NO_ANSWER = "no answer"  # no COMMAND_ACK after every try
    UNKNOWN = "unknown"  # a MAV_RESULT this project does not know

    @classmethod
    def of(cls, mav_result: int) -> ActionResult:
        """The result of a final COMMAND_ACK's ``result`` (IN_PROGRESS is not final: waited through)."""
        names = {px4.Result.ACCEPTED: cls.SUCCESS, px4.Result.TEMPORARILY_REJECTED: cls.TEMPORARILY_REJECTED,
                 px4.Result.DENIED: cls.DENIED, px4.Result.UNSUPPORTED: cls.UNSUPPORTED,
                 px4.Result.FAILED: cls.FAILED}  # fmt: skip
        try:
            return names.get(px4.Result(mav_result), cls.UNKNOWN)
        except ValueError:
            return cls.UNKNOWN


@dataclass(frozen=True)
class Action:
    """One vehicle action: its name in messages and the COMMAND_LONG it sends (``cmd``, up to 7 ``params``)."""

    label: str
    cmd: int
    params: tuple[float, ...] = ()


def set_mode(mode: px4.Px4Mode, label: str | None = None) -> Action:
    """DO_SET_MODE to a PX4 mode (custom main and sub mode)."""
    return Action(label or f"set mode {mode.label}", px4.Cmd.DO_SET_MODE,
                  (float(px4.MODE_FLAG_CUSTOM_MODE_ENABLED), float(mode.main), float(mode.sub)))  # fmt: skip


ARM = Action("arm", px4.Cmd.COMPONENT_ARM_DISARM, (1.0,))
DISARM = Action("disarm", px4.Cmd.COMPONENT_ARM_DISARM, (0.0,))
#: A forced disarm: the motors stop at once, in the air too (PX4 skips its landed check).
KILL = Action("kill", px4.Cmd.COMPONENT_ARM_DISARM, (0.0, float(px4.FORCE_ARM_DISARM_MAGIC)))
#: NAV_TAKEOFF to PX4's MIS_TAKEOFF_ALT (NaN: its defaults for yaw and position).
TAKEOFF = Action("takeoff", px4.Cmd.NAV_TAKEOFF, (-1.0, 0.0, 0.0, _NAN, _NAN, _NAN, _NAN))
#: NAV_LAND where the vehicle is.
LAND = Action("land", px4.Cmd.NAV_LAND, (0.0, 0.0, 0.0, _NAN, _NAN, _NAN, _NAN))
HOLD = set_mode(px4.Px4Mode.AUTO_LOITER, "hold")
OFFBOARD = set_mode(px4.Px4Mode.OFFBOARD)


class CommandError(MavliftError, RuntimeError):
    """A command a vehicle refused or never answered; says which vehicle, which command, what came back.

    ``result``: the typed answer (``actions.ActionResult``: DENIED, TEMPORARILY_REJECTED, ..., NO_ANSWER);
    ``detail``: what the message says for it (the MAV_RESULT's name, or how long it waited); ``texts``: the
    vehicle's last STATUSTEXTs (its reason)."""

    def __init__(self, vehicle: Vehicle, command: str, result: ActionResult, detail: str = "") -> None:
        texts = tuple(t for _, _, t in list(vehicle.cache.statustext)[-2:])
        detail = detail or result.name
        why = f" ({'; '.join(texts)})" if texts else ""
        super().__init__(f"{vehicle.name}: {command}: {detail}{why}")
        self.vehicle = vehicle
        self.command = command
        self.result = result
        self.detail = detail
        self.texts = texts


@dataclass(frozen=True)
class ActionOutcome:
    """What one vehicle answered: the result, the final ACKs seen ([MAV_RESULT names], oldest first, of every
    try) and the texts the vehicle sent meanwhile (its reason, e.g. "Arming denied: ...")."""

    vehicle: str
    action: str
    result: ActionResult
    acks: tuple[str, ...] = ()
    texts: tuple[str, ...] = ()
    detail: str = ""

    @property
    def ok(self) -> bool:
        return self.result is ActionResult.SUCCESS

    def describe(self) -> str:
        why = f" ({'; '.join(self.texts)})" if self.texts and not self.ok else ""
        return f"{self.vehicle}: {self.action}: {self.detail or self.result.value}{why}"


def perform(fleet: Fleet, vehicles: list[Vehicle], action: Action, *, timeout_s: float = 0.5,
            retries: int = 5) -> list[ActionOutcome]:  # fmt: skip
    """``action`` on every vehicle at once (``Fleet.act``), and each vehicle's outcome; nothing raised for a
    refusal or silence (the outcome says so)."""
    failed: dict[int, CommandError] = {}
    t0 = fleet.clock.now()  # the ACKs of this action: received from now on (bridge clock)
    with contextlib.suppress(CommandError):  # every vehicle's error is in ``failed``
        fleet.act(vehicles, action, timeout_s=timeout_s, retries=retries, collect=failed)
    out = []
    for v in vehicles:
        acks = tuple(result_name(a.result) for a in v.ack_log if a.command == int(action.cmd) and a.rx_s >= t0)
        exc = failed.get(v.index)
        if exc is None:
            out.append(ActionOutcome(v.name, action.label, ActionResult.SUCCESS, acks))
        else:
            out.append(ActionOutcome(v.name, action.label, exc.result, acks, exc.texts, exc.detail))
    return out


def result_name(result: int) -> str:
    """A MAV_RESULT's name (``result N`` for one this project does not know)."""
    try:
        return px4.Result(result).name
    except ValueError:
        return f"result {result}"
