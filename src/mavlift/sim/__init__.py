"""Offline simulation of the closed loop: scenarios, the compiled integrator, results and metrics."""

from mavlift.sim.disturbance import Disturbance
from mavlift.sim.result import CSV_COLUMNS, ExitStatus, Result
from mavlift.sim.scenario import GainSet, Scenario
from mavlift.sim.simulate import simulate, simulate_batch

__all__ = [
    "CSV_COLUMNS",
    "Disturbance",
    "ExitStatus",
    "GainSet",
    "Result",
    "Scenario",
    "simulate",
    "simulate_batch",
]
