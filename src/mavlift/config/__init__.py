"""Config files: ``load`` reads scenarios and missions (TOML) into their typed values, with one-line errors;
``files`` is the one TOML reader every file goes through (mavlift's and the emulator's: typed field errors,
did-you-mean); ``shipped`` finds, lists and copies the shipped configs (``mavlift configs``)."""

from mavlift.config.files import ConfigError
from mavlift.config.load import load_mission, load_scenario, scenario_from_dict

__all__ = ["ConfigError", "load_mission", "load_scenario", "scenario_from_dict"]
