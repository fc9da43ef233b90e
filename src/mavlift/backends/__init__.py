"""Backends: the autopilots mavlift can start and fly, beside the bundled emulator (``mavlift.emulator_process``).

``px4_sitl``: PX4 SITL instances started from a PX4 build folder (``bin/px4``, ``etc/``).
"""
