"""The ``mavlift`` command: ``app`` builds the parser (every subcommand is registered in ``app.build_parser``) and
runs the offline commands (simulate, montecarlo, plot, configs); ``fly`` has the ones that fly (mission run, the
one-shot vehicle commands). ``python -m mavlift`` and the console script call ``main``."""

from mavlift.cli.app import build_parser, main

__all__ = ["build_parser", "main"]
