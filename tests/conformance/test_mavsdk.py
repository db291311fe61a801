"""MAVSDK (the C++ core, 4.x asyncio API) as an independent client of both vehicles:
health (armable, global/home position ok), parameters, take-off, position-NED offboard,
land. Timing on the vehicle clock through a pymavlink observer."""

from __future__ import annotations

import asyncio
import math

import pytest

mavsdk = pytest.importorskip("mavsdk.asyncio")

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.offboard import OffboardAsync, PositionNedYaw  # noqa: E402
from mavsdk.asyncio.plugins.param import ParamAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402

pytestmark = [pytest.mark.conformance, pytest.mark.timeout(300)]


async def _until(pred, obs, sim_s: float, wall_cap_s: float = 90.0) -> bool:
    """Await ``pred()`` (async) until true or ``sim_s`` of vehicle time passed."""
    t_end = obs.now_ms + sim_s * 1000.0
    loop = asyncio.get_running_loop()
    end = loop.time() + wall_cap_s
    while obs.now_ms < t_end and loop.time() < end:
        if await pred():
            return True
        await asyncio.sleep(0.05)
    return await pred()


def test_mavsdk_health_params_takeoff_offboard_position_land(vehicle, off):
    """``off`` (pymavlink) is the vehicle-clock observer and settles the vehicle after."""

    async def flow() -> None:
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(cfg) as m:
            await m.add_any_connection(vehicle.offboard.mavsdk_url)
            s = await m.first_autopilot(timeout_s=20.0)
            tel, act, ob, par = TelemetryAsync(s), ActionAsync(s), OffboardAsync(s), ParamAsync(s)

            async def healthy() -> bool:
                h = await tel.health()
                return h.is_armable and h.is_global_position_ok and h.is_home_position_ok

            assert await _until(healthy, off, 30.0), await tel.health()
            assert await par.get_param_float("MIS_TAKEOFF_ALT") == pytest.approx(2.5)
            assert await act.get_takeoff_altitude() == pytest.approx(2.5)
            await act.arm()
            await act.takeoff()

            async def up() -> bool:
                return (await tel.position()).relative_altitude_m > 1.5

            assert await _until(up, off, 25.0), "take-off"
            p = await tel.position_velocity_ned()
            target = PositionNedYaw(p.position.north_m + 3.0, p.position.east_m, -4.0, 0.0)
            await ob.set_position_ned(target)
            await ob.start()

            async def there() -> bool:
                q = (await tel.position_velocity_ned()).position
                return math.hypot(q.north_m - target.north_m, q.down_m + 4.0) < 0.5

            assert await _until(there, off, 20.0), "offboard position NED"
            await ob.stop()
            await act.land()

            async def disarmed() -> bool:
                return not await tel.armed()

            assert await _until(disarmed, off, 40.0), "land + auto-disarm"

    asyncio.run(asyncio.wait_for(flow(), 240.0))
