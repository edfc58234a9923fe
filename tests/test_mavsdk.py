"""An independent MAVLink client — MAVSDK's native binding — flies the fake vehicle like an ArduCopter."""

import asyncio
import math

import pytest

mavsdk = pytest.importorskip("mavsdk.asyncio")

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.offboard import OffboardAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402
from mavsdk.plugins.offboard.offboard import VelocityNedYaw  # noqa: E402
from mavsdk.plugins.telemetry.telemetry import FlightMode  # noqa: E402

from daa_service.clock import Clock  # noqa: E402
from daa_service.sim import scenario as sc  # noqa: E402
from daa_service.sim.fake_vehicle import FakeVehicle  # noqa: E402


async def _valid_position(tel, timeout_s=10.0):
    async def poll():
        while True:
            p = await tel.position()
            if not math.isnan(p.latitude_deg):
                return p
            await asyncio.sleep(0.1)
    return await asyncio.wait_for(poll(), timeout_s)


async def test_mavsdk_sees_position_and_mode_and_moves_the_vehicle_offboard():
    scen = sc.Scenario(vehicle=sc.VehicleSpec(start_mode="LOITER", start_alt_rel_m=30.0))
    vehicle = FakeVehicle(scen, "tcpin:127.0.0.1:0", Clock())
    task = asyncio.create_task(vehicle.run())
    await vehicle.endpoint.ready.wait()
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    try:
        async with Mavsdk(config) as m:
            await m.add_any_connection(f"tcpout://127.0.0.1:{vehicle.endpoint.bound_port}")
            system = await m.first_autopilot(timeout_s=10.0)
            assert system is not None
            tel, off = TelemetryAsync(system), OffboardAsync(system)
            pos = await _valid_position(tel)
            assert pos.latitude_deg == pytest.approx(51.5, abs=1e-5)
            assert pos.relative_altitude_m == pytest.approx(30.0, abs=0.5)
            assert await tel.flight_mode() == FlightMode.HOLD  # MAVSDK's name for ArduCopter LOITER
            await off.set_velocity_ned(VelocityNedYaw(4.0, 0.0, 0.0, 0.0))
            await off.start()  # MAVSDK maps offboard to GUIDED on ArduCopter
            assert vehicle.mode == "GUIDED"
            for _ in range(40):  # 4 s of 10 Hz setpoints
                await off.set_velocity_ned(VelocityNedYaw(4.0, 0.0, 0.0, 0.0))
                await asyncio.sleep(0.1)
            assert await tel.flight_mode() == FlightMode.OFFBOARD  # GUIDED, as MAVSDK sees it
            assert vehicle.loop.state.vel[0] == pytest.approx(4.0, abs=0.3)
            moved = await _valid_position(tel)
            north_m = (moved.latitude_deg - pos.latitude_deg) * 111_250
            assert 8.0 < north_m < 16.0  # ~3.6 s at up to 4 m/s after the recorded ramp-up
            await off.stop()
    finally:
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
