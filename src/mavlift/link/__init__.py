"""MAVLink transport for the offboard bridge: URLs, the link class with an injected clock, commands."""
