"""A flown mission's configuration: the vehicles' links and frames (``VehicleLink``) with the scenario and the
mission's settings (``MissionConfig``; the settings themselves, pure values, are ``rules.settings.MissionSettings``).

A scenario TOML carries them in ``[[vehicle]]`` and ``[mission]`` tables (``mavlift.config.load_mission``); the
command line can override the URLs.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from mavlift.control.laws import Law, law_min_rate_hz
from mavlift.errors import FieldError
from mavlift.frames import PlaneMapping, ThrustMap
from mavlift.link.urls import Endpoint, parse_url
from mavlift.rules.settings import MissionSettings
from mavlift.sim.scenario import Scenario


@dataclass(frozen=True)
class VehicleLink:
    """One vehicle: where it is, who it is, where its local NED origin sits in the paper's plane, its thrust.

    ``max_thrust_n`` maps normalised thrust to newtons (thrust_n = thrust * max_thrust_n, PX4's linear
    thrust model with THR_MDL_FAC = 0); alternatively ``hover_thrust_norm`` gives the normalised thrust that
    holds the vehicle with its half of the payload, and the maximum follows from the scenario's masses.
    ``signing_key_file``: MAVLink 2 signing with the key in that file (docs/signing.md); the key itself is
    kept out of ``repr`` and out of every log and summary.
    """

    url: Endpoint
    sysid: int
    mapping: PlaneMapping
    thrust_map: ThrustMap
    origin_from_home: bool = False  # place this vehicle's origin from its GPS_GLOBAL_ORIGIN vs vehicle 1's
    signing_key_file: str | None = None
    signing_key: bytes | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if not 1 <= self.sysid <= 255:
            raise FieldError("vehicle", "sysid", f"must be 1..255, got {self.sysid}")


@dataclass(frozen=True)
class MissionConfig:
    scenario: Scenario
    vehicles: tuple[VehicleLink, VehicleLink]
    mission: MissionSettings

    def rate_warnings(self, law: Law | None = None) -> list[str]:
        """A loop with less than a 2x margin over the law's stability limit (its ``min_loop_rate_hz``) works, but
        poorly. ``law``: the mission's law, built (default: built here from the scenario)."""
        m = self.mission
        law = self.scenario.law(m.law) if law is None else law
        need = law_min_rate_hz(law, self.scenario.controller_params)
        if need is not None and m.rate_hz < 2 * need:
            return [f"mission.rate_hz: {m.rate_hz:g} Hz is less than twice the {need:.0f} Hz this law needs at least"]
        return []


def default_url(index: int) -> Endpoint:
    """PX4 SITL's API ports: instance i sends to 14540 + i (px4-facts §3.2)."""
    return parse_url(f"udpin://0.0.0.0:{14540 + index}")
