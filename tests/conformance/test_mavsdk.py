"""Conformance with MAVSDK 4.x (the ``mavsdk`` wheel's native binding) as the client: one MAVSDK instance per
vehicle on ``udpout://`` to its API port, as MAVSDK flies PX4 SITL: discovery, PX4 multicopter, health,
arm, attitude offboard, climb, ``stop()`` (MAVSDK switches to Hold), land, auto-disarm; both vehicles."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest

from conformance.conftest import Target

mavsdk = pytest.importorskip("mavsdk")
from mavsdk import Autopilot, ComponentType, Configuration, Mavsdk, Vehicle  # noqa: E402
from mavsdk.plugins.action import Action  # noqa: E402
from mavsdk.plugins.offboard import Attitude, Offboard  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode, LandedState, Telemetry  # noqa: E402

pytestmark = [pytest.mark.mavsdk, pytest.mark.slow]

Record = Callable[..., None]
CLIMB_THRUST = 0.6  # above both hovers (PX4 SIH about 0.49, the emulator 0.5): both climb


def _until(pred: Callable[[], bool], timeout: float, what: str) -> float:
    t0 = time.monotonic()
    while not pred():
        assert time.monotonic() - t0 < timeout, f"timed out waiting for {what}"
        time.sleep(0.02)
    return time.monotonic() - t0


@pytest.fixture(scope="module")
def sdks(target: Target) -> Iterator[list[tuple[Any, Any]]]:
    out: list[tuple[Any, Any]] = []
    try:
        for host, port in target.api_addrs:
            sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
            out.append((sdk, None))
            assert sdk.add_any_connection(f"udpout://{host}:{port}") == 0
            system = sdk.first_autopilot(15.0)
            assert system is not None, f"MAVSDK found no autopilot at {host}:{port}"
            out[-1] = (sdk, system)
        yield out
    finally:
        for sdk, system in out:
            if system is not None:
                with contextlib.suppress(Exception):  # it may be disarmed already (then the kill is DENIED)
                    Action(system).kill()  # never leave a vehicle armed
            sdk.destroy()


def test_mavsdk_flies_both_vehicles(target: Target, sdks: list[tuple[Any, Any]], record: Record) -> None:
    vehicles = []
    for (_, system), sysid in zip(sdks, target.sysids, strict=True):
        assert system.get_system_id() == sysid
        assert system.autopilot_type() == Autopilot.PX4 and system.vehicle_type() == Vehicle.MULTICOPTER
        vehicles.append((Telemetry(system), Action(system), Offboard(system)))

    def healthy(tel: Any) -> bool:
        h = tel.health()
        return bool(h.is_armable and h.is_global_position_ok and h.is_home_position_ok and h.is_local_position_ok)

    # Both at once: a PX4 just booted may drop a health bit for a moment (EKF2 resetting on a loaded machine),
    # so "vehicle 0 was healthy, then vehicle 1 became so" is not "both are healthy".
    t_health = _until(lambda: all(tel.health_all_ok() and healthy(tel) for tel, _, _ in vehicles), 30.0,
                      "health_all_ok and armable with positions on both")  # fmt: skip
    for tel, _, _ in vehicles:
        # MAVSDK's telemetry fills in as the streams arrive (UNKNOWN before the first EXTENDED_SYS_STATE).
        _until(lambda t=tel: t.landed_state() == LandedState.ON_GROUND, 5.0, "ON_GROUND")
        _until(lambda t=tel: t.flight_mode() == FlightMode.HOLD, 5.0, "HOLD")
        assert not tel.armed()

    start_down = []
    t_offboard = []
    for tel, action, off in vehicles:
        start_down.append(tel.position_velocity_ned().position.down_m)
        action.arm()
        _until(tel.armed, 3.0, "armed")
        off.set_attitude(Attitude(0.0, 0.0, 0.0, CLIMB_THRUST))
        off.start()
        assert off.is_active()
    for tel, _, _ in vehicles:
        t_offboard.append(_until(lambda t=tel: t.flight_mode() == FlightMode.OFFBOARD, 3.0, "OFFBOARD"))
    t_climb = _until(lambda: all(t.position_velocity_ned().position.down_m < d - 1.0 for (t, _, _), d in
                                 zip(vehicles, start_down, strict=True)), 15.0, "both vehicles 1 m up")  # fmt: skip
    for tel, _, off in vehicles:
        off.set_attitude(Attitude(0.0, 0.0, 0.0, 0.5))
        assert tel.in_air()
    for tel, action, off in vehicles:
        off.stop()  # MAVSDK switches to Hold
        _until(lambda t=tel: t.flight_mode() == FlightMode.HOLD, 3.0, "HOLD")
        action.land()
    for tel, _, _ in vehicles:
        _until(lambda t=tel: t.flight_mode() == FlightMode.LAND, 3.0, "LAND")
    t_down = max(_until(lambda t=tel: not t.armed(), 60.0, "landed and auto-disarmed") for tel, _, _ in vehicles)
    for tel, _, _ in vehicles:
        assert tel.landed_state() == LandedState.ON_GROUND
    record(health_s=t_health, offboard_s=t_offboard, climb_1m_s=t_climb, land_to_disarm_s=t_down)
