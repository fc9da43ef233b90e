"""What the emulator does with each message it receives: one handler per message type, by capability
(``commands``, ``setpoints``, ``parameters``, ``mission``, ``services``).

A handler is ``(server, vehicle index, link, message, raw payload) -> None``. The server calls it inside a
guard (``Server.dispatch``): a handler that raises loses its message, which is counted and logged, and the
emulator goes on. A message type missing here is counted as ignored.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from sim_plant.handlers import commands, mission, parameters, services, setpoints

if TYPE_CHECKING:
    from sim_plant.links import Link
    from sim_plant.server import Server

Handler = Callable[["Server", int, "Link", Any, bytes], None]

HANDLERS: dict[str, Handler] = {
    "COMMAND_LONG": commands.on_command_long,
    "COMMAND_INT": commands.on_command_int,
    "SET_MODE": commands.on_set_mode,
    "SET_ATTITUDE_TARGET": setpoints.on_setpoint,
    "SET_POSITION_TARGET_LOCAL_NED": setpoints.on_setpoint,
    "PARAM_REQUEST_LIST": parameters.on_param_request_list,
    "PARAM_REQUEST_READ": parameters.on_param_request_read,
    "PARAM_SET": parameters.on_param_set,
    "MISSION_REQUEST_LIST": mission.on_mission_request_list,
    "MISSION_COUNT": mission.on_mission_count,
    "MISSION_CLEAR_ALL": mission.on_mission_clear_all,
    "MISSION_REQUEST_INT": mission.on_mission_request,
    "MISSION_REQUEST": mission.on_mission_request,
    "TIMESYNC": services.on_timesync,
    "PING": services.on_ping,
    "SETUP_SIGNING": services.on_setup_signing,
    "HEARTBEAT": services.on_heartbeat,
}

__all__ = ["HANDLERS", "Handler"]
