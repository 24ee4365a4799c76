"""MAVSDK-Python (the native 4.x `mavsdk` package) flies the real `sitl` binary exactly as it
flies PX4 SITL: discovery on the API link, health, takeoff altitude parameter, arm, takeoff,
offboard velocity, land, disarm."""

import asyncio

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityNedYaw
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

from sitl_harness import running_sitl


async def until(predicate, timeout, period=0.1):
    deadline = asyncio.get_running_loop().time() + timeout
    while asyncio.get_running_loop().time() < deadline:
        value = await predicate()
        if value:
            return value
        await asyncio.sleep(period)
    raise AssertionError(f"condition not met within {timeout} s")


async def fly(api_remote_port):
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    await sdk.add_any_connection(f"udpin://0.0.0.0:{api_remote_port}")
    system = await sdk.first_autopilot(timeout_s=15)
    assert system is not None, "MAVSDK discovered the vehicle"
    action, telemetry, offboard = ActionAsync(system), TelemetryAsync(system), OffboardAsync(system)

    async def healthy():
        h = await telemetry.health()
        return h.is_global_position_ok and h.is_home_position_ok and h.is_armable

    await until(healthy, 20)
    await action.set_takeoff_altitude(4.0)
    assert abs(await action.get_takeoff_altitude() - 4.0) < 1e-3
    await action.arm()
    await until(telemetry.armed, 5)
    await action.takeoff()

    async def hovering():
        pv = await telemetry.position_velocity_ned()
        return await telemetry.in_air() and abs(-pv.position.down_m - 4.0) < 0.3

    await until(hovering, 30)
    await offboard.set_velocity_ned(VelocityNedYaw(1.5, 0.0, 0.0, 0.0))
    await offboard.start()
    assert await offboard.is_active()

    async def moving():
        pv = await telemetry.position_velocity_ned()
        return abs(pv.velocity.north_m_s - 1.5) < 0.15

    await until(moving, 20)
    assert await telemetry.flight_mode() == FlightMode.OFFBOARD
    assert await telemetry.in_air()
    await offboard.stop()
    await action.land()

    async def disarmed():
        return not await telemetry.armed()

    await until(disarmed, 40)
    sdk.destroy()


def test_mavsdk_flies_sitl():
    with running_sitl(speed=2.0) as sitl:
        asyncio.run(asyncio.wait_for(fly(sitl.api_remote(0)), timeout=120))
