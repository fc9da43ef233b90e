"""PX4's external-simulator interface for the 3-D plant (``python -m sim_plant.px4_sim``, docs/plant3d.md).

PX4's ``simulator_mavlink`` (PX4-Autopilot ``src/modules/simulation/simulator_mavlink``) connects as a TCP client
to 127.0.0.1:4560+i; the simulator sends HIL_SENSOR (its ``time_usec`` *is* PX4's clock in lockstep), HIL_GPS and
optionally HIL_STATE_QUATERNION, and receives HIL_ACTUATOR_CONTROLS. ``sensors`` turns the plant's truth into those
messages' fields, ``server`` runs the lockstep loop.
"""
