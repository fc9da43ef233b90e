"""Lockstep's pace between gates (``sim_plant.lockstep.Lockstep.free_run_speed``): ``free_speed`` while a
client's stream may be at stake, ``land_speed`` while every armed vehicle is landing."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import pytest

from mavlift.config import ConfigError
from mavlift.link.px4 import Px4Mode
from sim_plant.clock import ClockMode, ClockSettings
from sim_plant.config import emulator_config_from_dict
from sim_plant.lockstep import Lockstep


@dataclass
class _Vehicle:
    """What lockstep reads of an autopilot: armed, and the mode it flies."""

    armed: bool
    nav_mode: Px4Mode


LAND, HOLD, OFF = Px4Mode.AUTO_LAND, Px4Mode.AUTO_LOITER, Px4Mode.OFFBOARD


def _pace(*vehicles: _Vehicle) -> float:
    clock = ClockSettings(mode=ClockMode.LOCKSTEP, free_speed=3.0, land_speed=11.0)
    return Lockstep(clock, list(vehicles), Counter(), lambda: 0.0).free_run_speed()


@pytest.mark.parametrize(
    ("vehicles", "want"),
    [
        ((_Vehicle(True, LAND), _Vehicle(True, LAND)), 11.0),  # both landing: nothing streamed is at stake
        ((_Vehicle(True, LAND), _Vehicle(False, LAND)), 11.0),  # one down and disarmed, the other landing
        ((_Vehicle(False, HOLD), _Vehicle(False, HOLD)), 3.0),  # on the ground: the stream before OFFBOARD
        ((_Vehicle(True, HOLD), _Vehicle(True, HOLD)), 3.0),  # armed, waiting for the switch to OFFBOARD
        ((_Vehicle(True, LAND), _Vehicle(True, HOLD)), 3.0),  # one still in Hold: its client may act
        ((_Vehicle(True, LAND), _Vehicle(True, OFF)), 3.0),  # released from its gate, flying OFFBOARD
    ],
)  # fmt: skip
def test_land_speed_only_while_every_armed_vehicle_lands(vehicles: tuple[_Vehicle, ...], want: float) -> None:
    assert _pace(*vehicles) == want


def test_land_speed_is_read_from_the_clock_table_and_checked() -> None:
    cfg = emulator_config_from_dict({"clock": {"land_speed": 16.0}}, "e.toml")
    assert cfg.clock.land_speed == 16.0 and cfg.clock.free_speed == 4.0
    assert ClockSettings.from_args(None, True, cfg.clock).land_speed == 16.0
    with pytest.raises(ConfigError, match=r"e.toml: clock.land_speed: must be a positive number"):
        emulator_config_from_dict({"clock": {"land_speed": 0.0}}, "e.toml")
