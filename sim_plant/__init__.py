"""sim_plant: a MAVLink plant emulator that runs mavlift's 7-DOF model and answers like two PX4 autopilots."""
