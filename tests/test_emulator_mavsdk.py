"""The emulator flown by the real MAVSDK library (the mavsdk 4.x native binding), both vehicles at once on
their own ports, as MAVSDK would fly two PX4 SITL instances: connect, a PX4 multicopter with every health
flag true, arm, attitude offboard, climb, stop offboard (Hold), land, disarmed."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from emulator_fixtures import Emulator, free_udp_port, start_emulator

mavsdk = pytest.importorskip("mavsdk")
from mavsdk import Autopilot, ComponentType, Configuration, Mavsdk, Vehicle  # noqa: E402
from mavsdk.plugins.action import Action  # noqa: E402
from mavsdk.plugins.offboard import Attitude, Offboard  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode, LandedState, Telemetry  # noqa: E402

pytestmark = [pytest.mark.integration, pytest.mark.mavsdk, pytest.mark.slow]

SPEED = 4.0  # MAVSDK's own timeouts and its 20 Hz setpoint stream are wall-clock: keep the speed-up modest


def _until(pred, timeout: float, what: str) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout
    while not pred():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.02)


@pytest.fixture
def two_vehicles(tmp_path: Path) -> Iterator[tuple[Emulator, list[tuple[Mavsdk, object]]]]:
    ports = (free_udp_port(), free_udp_port())
    emu = start_emulator(tmp_path, clock=SPEED, api_remote=ports)
    sdks = []
    try:
        for p in ports:
            sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
            assert sdk.add_any_connection(f"udpin://127.0.0.1:{p}") == 0
            system = sdk.first_autopilot(10.0)
            assert system is not None
            sdks.append((sdk, system))
        yield emu, sdks
    finally:
        for sdk, _ in sdks:
            sdk.destroy()
        code, _ = emu.stop()
        assert code == 0, emu.stderr()


def test_mavsdk_flies_both_vehicles_like_px4_sitl(two_vehicles: tuple[Emulator, list]) -> None:
    emu, sdks = two_vehicles
    vehicles = []
    for i, (_, system) in enumerate(sdks):
        assert system.get_system_id() == i + 1
        assert system.autopilot_type() == Autopilot.PX4 and system.vehicle_type() == Vehicle.MULTICOPTER
        vehicles.append((Telemetry(system), Action(system), Offboard(system)))

    for tel, _, _ in vehicles:
        _until(tel.health_all_ok, 10.0, "health_all_ok")
        h = tel.health()
        assert h.is_armable and h.is_global_position_ok and h.is_home_position_ok and h.is_local_position_ok
        assert tel.flight_mode() == FlightMode.HOLD and not tel.armed()
        assert tel.landed_state() == LandedState.ON_GROUND

    start_down = []
    for tel, action, off in vehicles:
        start_down.append(tel.position_velocity_ned().position.down_m)
        action.arm()
        _until(tel.armed, 2.0, "armed")
        # 0.6 > the 0.5 hover thrust: both vehicles climb (the payload hangs between them).
        off.set_attitude(Attitude(0.0, 0.0, 0.0, 0.6))
        off.start()
        assert off.is_active()
    for tel, _, _ in vehicles:
        _until(lambda t=tel: t.flight_mode() == FlightMode.OFFBOARD, 3.0, "OFFBOARD in the HEARTBEAT")

    _until(lambda: all(t.position_velocity_ned().position.down_m < d - 1.0 for (t, _, _), d in
                       zip(vehicles, start_down, strict=True)), 10.0, "both vehicles 1 m up")  # fmt: skip
    for tel, _, _ in vehicles:
        assert tel.landed_state() == LandedState.IN_AIR and tel.in_air()
        assert tel.position_velocity_ned().velocity.down_m_s < -0.5  # climbing

    for tel, action, off in vehicles:
        off.stop()  # MAVSDK switches to Hold
        _until(lambda t=tel: t.flight_mode() == FlightMode.HOLD, 3.0, "HOLD")
        action.land()
    for tel, _, _ in vehicles:
        _until(lambda t=tel: t.flight_mode() == FlightMode.LAND, 3.0, "LAND")
    for tel, _, _ in vehicles:
        _until(lambda t=tel: not t.armed(), 30.0, "landed and auto-disarmed")
        assert tel.landed_state() == LandedState.ON_GROUND
        assert tel.position_velocity_ned().position.down_m == pytest.approx(0.0, abs=0.05)  # back on its support
    stats = emu.stats()
    assert stats["counters"].get("ack_accepted", 0) >= 8
    assert all(not drops for drops in stats["setpoint_drops"])  # every MAVSDK setpoint was valid
