"""MAVSDK (the unmodified `mavsdk` package, 4.x native binding) flies the plant.

GIVEN the plant in real time whose API link sends to a port MAVSDK listens on, WHEN MAVSDK
sets an attitude setpoint, arms and starts offboard with its own `offboard.start()`, THEN it
sees the vehicle armed and in OFFBOARD, and the vehicle climbs. This is what a PX4 SITL user
does first; it checks the identity, mode encoding, command acks and telemetry together.
"""

from __future__ import annotations

import asyncio

import pytest

mavsdk_asyncio = pytest.importorskip("mavsdk.asyncio")
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.offboard import Attitude, OffboardAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync  # noqa: E402

from plant.autopilot.server import PlantConfig, PlantServer  # noqa: E402
from plant.link import free_local_port

pytestmark = pytest.mark.timeout(60)


async def first(stream, predicate, timeout: float = 10.0):
    async with asyncio.timeout(timeout):
        async for value in stream:
            if predicate(value):
                return value
    raise AssertionError("stream ended")


@pytest.mark.realtime
async def test_mavsdk_arms_starts_offboard_and_climbs() -> None:
    port = free_local_port()
    config = PlantConfig(api=f"udpout:127.0.0.1:{port}?bind=127.0.0.1:0", gcs=None)  # real time
    async with PlantServer(config) as plant:
        async with Mavsdk(Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)) as sdk:
            await sdk.add_any_connection(f"udpin://0.0.0.0:{port}")
            system = await sdk.first_autopilot(timeout_s=10.0)
            assert system is not None
            telemetry = TelemetryAsync(system)
            action = ActionAsync(system)
            offboard = OffboardAsync(system)
            await offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.0))  # MAVSDK streams it at 20 Hz
            await action.arm()
            await first(telemetry.subscribe_armed(), lambda armed: armed)
            await offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.45))  # above hover (≈ 0.32)
            await offboard.start()
            await first(telemetry.subscribe_flight_mode(), lambda mode: mode == FlightMode.OFFBOARD)
            climbed = await first(telemetry.subscribe_position_velocity_ned(),
                                  lambda pv: pv.position.down_m < -1.0)
            assert climbed.velocity.down_m_s < 0.0
            assert plant.core.state.position[2] > 1.0  # the plant agrees: up is +z in NWU
            assert plant.stats.rejected_setpoints == 0
            await offboard.stop()
