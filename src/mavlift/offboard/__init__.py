"""The offboard bridge: vehicles and their telemetry, the control loop, the mission runner, safety."""
