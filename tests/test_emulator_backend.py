"""The seam between plant and PX4 imitation (sim_plant.backend): the planar plant offers every member of
``PlantBackend``, and the server drives the plant it is given, not one of its own."""

from __future__ import annotations

from dataclasses import replace

from emulator_fixtures import SCENARIO

from mavlift.config import load_scenario
from sim_plant.backend import PlantBackend
from sim_plant.clock import ClockSettings
from sim_plant.config import load_emulator_config
from sim_plant.plant import Plant
from sim_plant.server import Server, planar_plant


def test_the_planar_plant_is_a_plant_backend() -> None:
    plant = Plant(load_scenario(SCENARIO))
    assert isinstance(plant, PlantBackend)


def test_the_server_drives_the_plant_it_is_given() -> None:
    scenario = load_scenario(SCENARIO)
    cfg = load_emulator_config(None)
    given = planar_plant(scenario, cfg)
    given.step(7)
    srv = Server(scenario, cfg, ClockSettings.from_args(None, True, cfg.clock), plant=given)
    assert srv.plant is given and srv.t == given.t_s == 7 * given.dt_s
    srv.tick()  # telemetry samples the given plant
    assert srv.sample(0).t == given.t_s
    other = Server(scenario, replace(cfg), ClockSettings.from_args(None, True, cfg.clock))
    assert other.plant is not given and other.t == 0.0
