"""Backends: what a mission flies on, behind one interface (``base.Backend``: configure, start, check_alive, stop,
artefacts) and one watchdog (``base.watchdog``).

``base``: the interface, ``VehiclesBackend`` (vehicles already running: ``--url``, real hardware).
``emulator``: the bundled emulator (``mavlift.backends.emulator_process``), the paper's plant or the 3-D plant.
``px4_run``: PX4 SITL with SIH (``--px4-sitl``); ``px4_plant``: PX4 SITL on the 3-D plant.
``px4_sitl``: the PX4 launcher (instances, ports, logs); ``px4_cli``: ``mavlift px4 start/stop``; ``px4_ulog``.
``process``: processes in sessions of their own, stopped as whole groups (the one stopper).
"""
