"""The real MAVSDK 4.x library (native ``mavsdk`` package) as an independent client.

MAVSDK keeps wall-clock timeouts (3 s heartbeat, 0.5 s command), so these runs use real time
or a small speed factor.
"""

from __future__ import annotations

import asyncio
import math

import pytest
from mavsdk.asyncio import Autopilot, ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.offboard import Attitude
from mavsdk.plugins.telemetry import FlightMode

from sim_bridge.bridge import SimBridge
from sim_bridge.config import BridgeConfig

from _sb_client import free_port_block

pytestmark = pytest.mark.timeout(45)


def _bridge(n: int, speed: float) -> SimBridge:
    local, remote = free_port_block(n), free_port_block(n)
    cfg = BridgeConfig(n_vehicles=n, speed=speed, local_base_port=local, remote_base_port=remote,
                       gcs_remote_port=None, boot_ready_s=1.0)
    return SimBridge(cfg)


async def _until(gen_factory, cond, timeout_s: float):
    """First item of a fresh ``subscribe_*`` stream satisfying ``cond`` (TimeoutError if none)."""
    async def first():
        async for item in gen_factory():
            if cond(item):
                return item
    return await asyncio.wait_for(first(), timeout_s)


class Vehicle:
    def __init__(self, system) -> None:
        self.system = system
        self.telemetry = TelemetryAsync(system)
        self.action = ActionAsync(system)
        self.offboard = OffboardAsync(system)

    async def arm_when_ready(self, timeout_s: float = 10.0) -> None:
        await _until(self.telemetry.subscribe_health, lambda h: h.is_armable, timeout_s)
        await self.action.arm()
        await _until(self.telemetry.subscribe_armed, bool, 5.0)

    async def rel_alt_m(self) -> float:
        pos = await _until(self.telemetry.subscribe_position, lambda p: True, 3.0)
        return pos.relative_altitude_m


async def _connect(port: int, timeout_s: float = 8.0):
    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    await mavsdk.__aenter__()
    await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
    system = await mavsdk.first_autopilot(timeout_s=timeout_s)
    assert system is not None, f"no autopilot on port {port}"
    return mavsdk, Vehicle(system)


def test_that_mavsdk_sees_a_px4_autopilot_with_state_position_and_attitude():
    async def run(bridge):
        mavsdk, v = await _connect(bridge.config.offboard_port(0))
        try:
            assert await v.system.autopilot_type() == Autopilot.PX4
            assert await _until(v.telemetry.subscribe_armed, lambda a: True, 3) is False
            mode = await _until(v.telemetry.subscribe_flight_mode, lambda m: True, 3)
            assert mode == FlightMode.HOLD
            pos = await _until(v.telemetry.subscribe_position,
                               lambda p: not math.isnan(p.latitude_deg), 5)
            assert pos.latitude_deg == pytest.approx(bridge.config.home_lat_deg, abs=1e-6)
            assert pos.longitude_deg == pytest.approx(bridge.config.home_lon_deg, abs=1e-6)
            assert pos.absolute_altitude_m == pytest.approx(bridge.config.home_alt_amsl_m, abs=0.01)
            att = await _until(v.telemetry.subscribe_attitude_euler, lambda a: True, 3)
            assert abs(att.roll_deg) < 0.5 and abs(att.pitch_deg) < 0.5 and abs(att.yaw_deg) < 0.5
            health = await _until(v.telemetry.subscribe_health, lambda h: h.is_armable, 5)
            assert health.is_global_position_ok and health.is_local_position_ok
            assert await v.action.get_takeoff_altitude() == pytest.approx(2.5)
        finally:
            await mavsdk.__aexit__(None, None, None)

    with _bridge(1, 1.0) as bridge:
        asyncio.run(run(bridge))


def test_that_mavsdk_arms_takes_off_flies_offboard_attitude_and_lands_with_auto_disarm():
    async def run(bridge):
        mavsdk, v = await _connect(bridge.config.offboard_port(0))
        try:
            await v.arm_when_ready()
            await v.action.takeoff()
            await _until(v.telemetry.subscribe_flight_mode, lambda m: m == FlightMode.TAKEOFF, 5)
            await _until(v.telemetry.subscribe_flight_mode, lambda m: m == FlightMode.HOLD, 15)
            await _until(v.telemetry.subscribe_position,
                         lambda p: abs(p.relative_altitude_m - 2.5) < 0.15, 10)
            assert await _until(v.telemetry.subscribe_in_air, lambda a: True, 3) is True
            # Offboard attitude: thrust above MPC_THR_HOVER climbs.
            await v.offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.6))
            await v.offboard.start()
            await _until(v.telemetry.subscribe_flight_mode, lambda m: m == FlightMode.OFFBOARD, 5)
            z0 = await v.rel_alt_m()
            await _until(v.telemetry.subscribe_position,
                         lambda p, z0=z0: p.relative_altitude_m > z0 + 2.0, 10)
            await v.offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.5))
            await v.action.land()
            await _until(v.telemetry.subscribe_flight_mode, lambda m: m == FlightMode.LAND, 5)
            await _until(v.telemetry.subscribe_armed, lambda a: not a, 25)
            assert await _until(v.telemetry.subscribe_in_air, lambda a: True, 3) is False
        finally:
            await mavsdk.__aexit__(None, None, None)

    with _bridge(1, 2.0) as bridge:
        asyncio.run(run(bridge))


def test_that_three_mavsdk_clients_fly_three_vehicles_on_their_own_ports():
    async def fly(bridge, i):
        mavsdk, v = await _connect(bridge.config.offboard_port(i))
        try:
            assert await v.system.get_system_id() == i + 1
            if i == 2:
                await v.action.set_takeoff_altitude(4.0)           # PARAM_SET MIS_TAKEOFF_ALT
            await v.arm_when_ready()
            await v.action.takeoff()
            target = 4.0 if i == 2 else 2.5
            await _until(v.telemetry.subscribe_position,
                         lambda p: abs(p.relative_altitude_m - target) < 0.2, 20)
            return (await _until(v.telemetry.subscribe_position, lambda p: True, 3))
        finally:
            await mavsdk.__aexit__(None, None, None)

    async def run(bridge):
        return await asyncio.gather(*(fly(bridge, i) for i in range(3)))

    with _bridge(3, 2.0) as bridge:
        positions = asyncio.run(run(bridge))       # bounded by the test's timeout
    # Start points 3 m apart along North: consistent global frame.
    north_m = [(p.latitude_deg - positions[0].latitude_deg) * 111_195 for p in positions]
    assert north_m == pytest.approx([0.0, 3.0, 6.0], abs=0.3)
