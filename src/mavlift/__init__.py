"""mavlift: the energy-based cooperative transport law of the paper, flown on two MAVLink (PX4) vehicles."""

__version__ = "0.1.0"
