"""The official MAVSDK-Python examples (mavlink/MAVSDK-Python, ``examples/``), flow by flow,
against both vehicles: takeoff_and_land, offboard_attitude, offboard_position_ned,
offboard_velocity_body, offboard_velocity_ned, mission, mission_raw + mission_import (a QGC
plan), geofence, telemetry, all_params / upload_params and manual_control.

Each test makes the example's sequence of MAVSDK calls (MAVSDK 4.x native binding, asyncio
API) with the example's setpoints and mission shape, written here in our own words. Where the
example only sleeps, the test waits on the vehicle clock for the state the phase should reach
(or a shortened phase). Every call must succeed (MAVSDK raises otherwise) and the flow must end
in the example's end state. The pymavlink client ``off`` is the vehicle-clock observer; its
teardown leaves the vehicle landed and disarmed for the next test.
"""

from __future__ import annotations

import asyncio
import json
import math
from collections.abc import AsyncIterator, Awaitable, Callable
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as M

mavsdk = pytest.importorskip("mavsdk.asyncio")

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.geofence import (  # noqa: E402
    Circle,
    FenceType,
    GeofenceAsync,
    GeofenceData,
    GeofenceError,
    GeofenceResult,
    Point,
    Polygon,
)
from mavsdk.asyncio.plugins.manual_control import ManualControlAsync  # noqa: E402
from mavsdk.asyncio.plugins.mission import MissionAsync, MissionItem, MissionPlan  # noqa: E402
from mavsdk.asyncio.plugins.mission_raw import MissionItem as RawItem  # noqa: E402
from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync  # noqa: E402
from mavsdk.asyncio.plugins.offboard import (  # noqa: E402
    Attitude,
    OffboardAsync,
    PositionNedYaw,
    VelocityBodyYawspeed,
    VelocityNedYaw,
)
from mavsdk.asyncio.plugins.param import ParamAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import FixType, FlightMode, TelemetryAsync  # noqa: E402

from tests.conformance.client import Client  # noqa: E402

pytestmark = [pytest.mark.conformance, pytest.mark.timeout(300)]

PLANS = Path(__file__).resolve().parents[1] / "data" / "plans"
EARTH_R = 6378137.0
#: COM_OF_LOSS_T [s of wall time] during these flows (PX4 SITL's default: 0.5 s)
PATIENT_OF_LOSS_WALL_S = 2.5


@pytest.fixture(autouse=True)
def patient_offboard_loss(vehicle, off):
    """MAVSDK paces its offboard stream by the wall clock (20 Hz from its own thread); on
    CI's loaded 2 cores it paused longer than PX4 SITL's 0.5 s of wall time and PX4 (and
    the virtual Pixhawk) rightly went to the offboard-loss failsafe in the middle of a
    velocity example. These flows are about the examples, not the failsafe (that is
    test_offboard.py's): COM_OF_LOSS_T is set to 2.5 s of wall time on both backends for
    each flow and restored afterwards."""
    real32 = M.MAV_PARAM_TYPE_REAL32
    old = off.param("COM_OF_LOSS_T")
    assert old is not None, f"{vehicle.name}: COM_OF_LOSS_T unreadable"
    patient = PATIENT_OF_LOSS_WALL_S * vehicle.speed
    pv = off.set_param("COM_OF_LOSS_T", patient, real32)
    assert pv is not None and abs(pv.param_value - patient) < 1e-4, pv
    yield
    off.set_param("COM_OF_LOSS_T", old.param_value, real32)


class Drone:
    """A MAVSDK system on one backend, its plugins and a vehicle-clock observer."""

    def __init__(self, system: Any, obs: Client, name: str):
        self.name = name
        self.obs = obs
        self.tel = TelemetryAsync(system)
        self.act = ActionAsync(system)
        self.ob = OffboardAsync(system)
        self.mis = MissionAsync(system)
        self.raw = MissionRawAsync(system)
        self.fence = GeofenceAsync(system)
        self.par = ParamAsync(system)
        self.man = ManualControlAsync(system)
        #: name -> [(vehicle ms, value)] of the recorded subscriptions
        self.log: dict[str, list[tuple[int, Any]]] = {}
        self._tasks: list[asyncio.Task] = []

    # ---------------------------------------------------------------- vehicle clock
    async def until(
        self, pred: Callable[[], Awaitable[bool]], sim_s: float, wall_cap_s: float = 120.0
    ) -> bool:
        """Await ``pred()`` until true or ``sim_s`` of vehicle time passed."""
        t_end = self.obs.now_ms + sim_s * 1000.0
        end = asyncio.get_running_loop().time() + wall_cap_s
        while self.obs.now_ms < t_end and asyncio.get_running_loop().time() < end:
            if await pred():
                return True
            await asyncio.sleep(0.05)
        return await pred()

    async def sleep(self, sim_s: float, wall_cap_s: float = 60.0) -> None:
        """Sleep ``sim_s`` of vehicle time."""
        t_end = self.obs.now_ms + sim_s * 1000.0
        end = asyncio.get_running_loop().time() + wall_cap_s
        while self.obs.now_ms < t_end:
            assert asyncio.get_running_loop().time() < end, "vehicle clock stalled"
            await asyncio.sleep(0.01)

    # ---------------------------------------------------------------- recording
    def record(self, name: str, gen: AsyncIterator[Any]) -> None:
        """Log every value of the subscription ``gen`` under ``name`` (vehicle ms)."""
        out = self.log.setdefault(name, [])

        async def run() -> None:
            async for v in gen:
                out.append((self.obs.now_ms, v))

        self._tasks.append(asyncio.ensure_future(run()))

    def since(self, name: str, t0_ms: float, t1_ms: float = math.inf) -> list[Any]:
        return [v for t, v in self.log.get(name, []) if t0_ms <= t <= t1_ms]

    async def stop_recording(self) -> None:
        for t in self._tasks:
            t.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)

    # ---------------------------------------------------------------- common steps
    async def wait_global_position(self, armable: bool = True) -> None:
        """The examples' "wait for a global position estimate" (plus armable to fly)."""

        async def ok() -> bool:
            h = await self.tel.health()
            return (
                h.is_global_position_ok and h.is_home_position_ok and (h.is_armable or not armable)
            )

        assert await self.until(ok, 30.0), f"{self.name}: health {await self.tel.health()}"

    async def home(self) -> Any:
        """The home position, once MAVSDK has one (before, ``telemetry.home()`` is NaN)."""

        async def known() -> bool:
            return math.isfinite((await self.tel.home()).latitude_deg)

        assert await self.until(known, 10.0), f"{self.name}: no home"
        return await self.tel.home()

    async def ned(self) -> Any:
        return (await self.tel.position_velocity_ned()).position

    async def rel_alt(self) -> float:
        return (await self.tel.position()).relative_altitude_m

    async def mode(self) -> FlightMode:
        return await self.tel.flight_mode()

    async def wait_mode(self, mode: FlightMode, sim_s: float) -> None:
        """MAVSDK reports ``mode`` within ``sim_s`` + 10 s of vehicle time. (MAVSDK learns the
        mode from the 1 Hz heartbeat when its own thread gets to it: on a loaded machine
        that lags in wall time, and at 4x a second of wall time is 4 s of vehicle time.)"""

        async def is_mode() -> bool:
            return await self.mode() == mode

        ok = await self.until(is_mode, sim_s + 10.0)
        assert ok, f"{self.name}: {await self.mode()!r} != {mode!r}"

    async def land_and_disarm(self, sim_s: float = 90.0) -> None:
        """``action.land()``; landed and auto-disarmed within ``sim_s``."""
        await self.act.land()
        await self.wait_disarmed(sim_s)

    async def wait_disarmed(self, sim_s: float = 90.0) -> None:
        async def disarmed() -> bool:
            return not await self.tel.armed()

        assert await self.until(disarmed, sim_s), (
            f"{self.name}: still armed, {await self.mode()!r} at {await self.rel_alt():.1f} m"
        )
        assert not await self.tel.in_air()


def run_example(vehicle, off: Client, flow: Callable[[Drone], Awaitable[None]]) -> None:
    """Connect MAVSDK to ``vehicle``'s offboard link (as the examples do) and run ``flow``."""

    async def main() -> None:
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(cfg) as m:
            await m.add_any_connection(vehicle.offboard.mavsdk_url)
            d = Drone(await m.first_autopilot(timeout_s=20.0), off, vehicle.name)
            try:
                await flow(d)
            finally:
                await d.stop_recording()

    asyncio.run(asyncio.wait_for(main(), 280.0))


def wrap180(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


def offset(lat: float, lon: float, north_m: float, east_m: float) -> tuple[float, float]:
    """``lat, lon`` moved by ``north_m``, ``east_m`` (flat earth, fine for < 1 km)."""
    dlat = math.degrees(north_m / EARTH_R)
    dlon = math.degrees(east_m / (EARTH_R * math.cos(math.radians(lat))))
    return lat + dlat, lon + dlon


# ==================================================================== flows
def test_takeoff_and_land(vehicle, off):
    """takeoff_and_land.py: wait for position, arm, take off, (hover), land."""

    async def flow(d: Drone) -> None:
        d.record("text", d.tel.subscribe_status_text())
        await d.wait_global_position()
        await d.act.arm()
        await d.act.takeoff()
        takeoff_alt = await d.act.get_takeoff_altitude()

        async def hovering() -> bool:
            return await d.mode() == FlightMode.HOLD and await d.rel_alt() > takeoff_alt - 1.0

        assert await d.until(hovering, 30.0), f"take-off: {await d.mode()!r}"
        await d.sleep(2.0)  # the example hovers 10 s
        assert await d.rel_alt() > takeoff_alt - 1.0
        await d.land_and_disarm()

    run_example(vehicle, off, flow)


def test_offboard_attitude(vehicle, off):
    """offboard_attitude.py: arm, zero attitude setpoint, start offboard, 70 % thrust,
    roll +30 / -30 deg at 60 %, level at 60 %, stop offboard, land.

    The example's thrusts suit PX4 SIH's quad, whose attitude-offboard hover is near the
    example's "hover at 60 %" (measured: 15 m up when offboard stops). The virtual Pixhawk
    flies the thesis airframe, which hovers at 0.389 (its MPC_THR_HOVER): there the thrusts
    are scaled by MPC_THR_HOVER / 0.6, else the same setpoints climb to ~550 m."""

    async def flow(d: Drone) -> None:
        d.record("att", d.tel.subscribe_attitude_euler())
        k = 1.0 if d.name == "px4" else await d.par.get_param_float("MPC_THR_HOVER") / 0.6
        await d.wait_global_position()
        await d.act.arm()
        await d.ob.set_attitude(Attitude(0.0, 0.0, 0.0, 0.0))
        await d.ob.start()
        await d.wait_mode(FlightMode.OFFBOARD, 3.0)
        alt0 = await d.rel_alt()
        await d.ob.set_attitude(Attitude(0.0, 0.0, 0.0, 0.7 * k))
        await d.sleep(2.0)
        assert await d.rel_alt() > alt0 + 1.0, "70 % thrust must climb"
        for roll in (30.0, -30.0):
            await d.ob.set_attitude(Attitude(roll, 0.0, 0.0, 0.6 * k))
            t0 = d.obs.now_ms
            await d.sleep(2.0)
            rolls = [a.roll_deg for a in d.since("att", t0 + 1000.0)]
            assert rolls and all(abs(r - roll) < 5.0 for r in rolls), (roll, rolls[-5:])
        await d.ob.set_attitude(Attitude(0.0, 0.0, 0.0, 0.6 * k))
        t0 = d.obs.now_ms
        await d.sleep(2.0)
        rolls = [a.roll_deg for a in d.since("att", t0 + 1000.0)]
        assert rolls and all(abs(r) < 5.0 for r in rolls), rolls[-5:]
        await d.ob.stop()
        await d.wait_mode(FlightMode.HOLD, 3.0)
        assert 3.0 < await d.rel_alt() < 40.0, await d.rel_alt()
        await d.land_and_disarm(120.0)

    run_example(vehicle, off, flow)


def test_offboard_position_ned(vehicle, off):
    """offboard_position_ned.py: start offboard at (0, 0, 0); 5 m up; 5 m north facing east;
    10 m east; down to 0 facing south; stop offboard (then land)."""

    async def flow(d: Drone) -> None:
        d.record("att", d.tel.subscribe_attitude_euler())
        await d.wait_global_position()
        await d.act.arm()
        await d.ob.set_position_ned(PositionNedYaw(0.0, 0.0, 0.0, 0.0))
        await d.ob.start()
        await d.wait_mode(FlightMode.OFFBOARD, 3.0)
        for n, e, dn, yaw, tol in (
            (0.0, 0.0, -5.0, 0.0, 0.5),
            (5.0, 0.0, -5.0, 90.0, 0.5),
            (5.0, 10.0, -5.0, 90.0, 0.5),
            (0.0, 10.0, 0.0, 180.0, 0.7),
        ):
            await d.ob.set_position_ned(PositionNedYaw(n, e, dn, yaw))

            async def there(n=n, e=e, dn=dn, yaw=yaw, tol=tol) -> bool:
                p = await d.ned()
                y = (await d.tel.attitude_euler()).yaw_deg
                err = math.dist((p.north_m, p.east_m, p.down_m), (n, e, dn))
                return err < tol and abs(wrap180(y - yaw)) < 5.0

            assert await d.until(there, 20.0), (n, e, dn, yaw, await d.ned())
        await d.ob.stop()
        await d.wait_mode(FlightMode.HOLD, 3.0)
        await d.land_and_disarm()

    run_example(vehicle, off, flow)


def test_offboard_velocity_body(vehicle, off):
    """offboard_velocity_body.py: climb at 1 m/s turning 60 deg/s, turn back, pause, a
    forward circle (5 m/s, 30 deg/s), pause, a sideways circle (5 m/s to the left), pause,
    stop offboard (then land). Circles shortened from 15 s to 6 s, the pauses to 3 s."""

    async def flow(d: Drone) -> None:
        d.record("vel", d.tel.subscribe_velocity_ned())
        d.record("rate", d.tel.subscribe_attitude_angular_velocity_body())
        await d.wait_global_position()
        await d.act.arm()
        await d.ob.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0))
        await d.ob.start()
        await d.wait_mode(FlightMode.OFFBOARD, 3.0)

        async def phase(sp: VelocityBodyYawspeed, sim_s: float) -> tuple[list, list]:
            """Fly ``sp`` for ``sim_s``; the velocities and rates of its last 40 %."""
            await d.ob.set_velocity_body(sp)
            t0 = d.obs.now_ms
            await d.sleep(sim_s)
            late = t0 + 0.6 * sim_s * 1000.0
            return d.since("vel", late), d.since("rate", late)

        alt0 = await d.rel_alt()
        vel, rate = await phase(VelocityBodyYawspeed(0.0, 0.0, -1.0, 60.0), 5.0)
        assert await d.rel_alt() > alt0 + 1.0, "climb at 1 m/s"
        assert vel[-1].down_m_s < -0.3, [round(v.down_m_s, 2) for v in vel]
        yaw_rates = [r.yaw_rad_s for r in rate]
        assert yaw_rates and min(yaw_rates) > 0.5, yaw_rates  # 60 deg/s = 1.05 rad/s
        _, rate = await phase(VelocityBodyYawspeed(0.0, 0.0, 0.0, -60.0), 5.0)
        yaw_rates = [r.yaw_rad_s for r in rate]
        assert yaw_rates and max(yaw_rates) < -0.5, yaw_rates
        await phase(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0), 2.0)
        for sp in (
            VelocityBodyYawspeed(5.0, 0.0, 0.0, 30.0),
            VelocityBodyYawspeed(0.0, -5.0, 0.0, 30.0),
        ):
            vel, rate = await phase(sp, 6.0)
            speeds = [math.hypot(v.north_m_s, v.east_m_s) for v in vel]
            assert speeds and all(3.0 < s < 5.5 for s in speeds), [
                round(s, 2) for s in speeds
            ]  # PX4: 3.7
            yaw_rates = [r.yaw_rad_s for r in rate]
            assert yaw_rates and all(0.3 < r < 0.75 for r in yaw_rates), yaw_rates  # 0.52
            vel, _ = await phase(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0), 3.0)
            assert all(math.hypot(v.north_m_s, v.east_m_s) < 1.0 for v in vel[-3:]), vel[-3:]
        await d.ob.stop()
        await d.wait_mode(FlightMode.HOLD, 3.0)
        await d.land_and_disarm()

    run_example(vehicle, off, flow)


def test_offboard_velocity_ned(vehicle, off):
    """offboard_velocity_ned.py: up 2 m/s; north, south, west, east at 2 m/s facing
    90 / 270 / 90 / 90 deg; turn to 180 deg; down 1 m/s facing north; stop offboard (then
    land). The example's phase lengths (4 s, the turn 2 s)."""

    async def flow(d: Drone) -> None:
        d.record("vel", d.tel.subscribe_velocity_ned())
        await d.wait_global_position()
        await d.act.arm()
        await d.ob.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        await d.ob.start()
        await d.wait_mode(FlightMode.OFFBOARD, 3.0)
        alt0 = await d.rel_alt()
        await d.ob.set_velocity_ned(VelocityNedYaw(0.0, 0.0, -2.0, 0.0))
        await d.sleep(4.0)
        print(f"{d.name}: {await d.rel_alt() - alt0:.2f} m up after 4 s at 2 m/s")
        assert await d.rel_alt() > alt0 + 2.0, "up at 2 m/s"
        assert d.log["vel"][-1][1].down_m_s < -1.0, d.log["vel"][-1][1]
        for vn, ve, vd, yaw, sim_s in (
            (2.0, 0.0, 0.0, 90.0, 4.0),
            (-2.0, 0.0, 0.0, 270.0, 4.0),
            (0.0, -2.0, 0.0, 90.0, 4.0),
            (0.0, 2.0, 0.0, 90.0, 4.0),
            (0.0, 0.0, 0.0, 180.0, 2.0),
        ):
            await d.ob.set_velocity_ned(VelocityNedYaw(vn, ve, vd, yaw))
            t0 = d.obs.now_ms
            await d.sleep(sim_s)
            vel = d.since("vel", t0 + (sim_s - 1.0) * 1000.0)
            err = [math.dist((v.north_m_s, v.east_m_s, v.down_m_s), (vn, ve, vd)) for v in vel]
            assert err and max(err) < 0.8, (vn, ve, vd, err)  # PX4: up to 0.57
            y = (await d.tel.attitude_euler()).yaw_deg
            assert abs(wrap180(y - yaw)) < 10.0, (yaw, y)
        # down at 1 m/s facing north: 2 m lower, or on the ground (PX4 reaches it: its
        # take-off ramp left it ~3 m up after the climb)
        alt = await d.rel_alt()
        await d.ob.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 1.0, 0.0))
        await d.sleep(4.0)
        assert await d.rel_alt() < max(alt - 2.0, 0.3), (alt, await d.rel_alt())
        assert abs(wrap180((await d.tel.attitude_euler()).yaw_deg)) < 10.0
        await d.ob.stop()
        await d.wait_mode(FlightMode.HOLD, 3.0)
        await d.land_and_disarm()

    run_example(vehicle, off, flow)


def test_mission(vehicle, off):
    """mission.py: three fly-through waypoints (the example's shape around home: 33 m N,
    then 44 m W, then 24 m S) at 10 m/s with RTL after the mission; upload, arm, start,
    until landed. Altitude 10 m instead of 25 m."""

    async def flow(d: Drone) -> None:
        d.record("progress", d.mis.subscribe_mission_progress())
        d.record("in_air", d.tel.subscribe_in_air())
        home = await d.home()
        items = []
        for n, e in ((33.0, 0.0), (33.0, -44.0), (9.0, -44.0)):
            lat, lon = offset(home.latitude_deg, home.longitude_deg, n, e)
            items.append(MissionItem(lat, lon, 10.0, 10.0, True))
        await d.mis.set_return_to_launch_after_mission(True)
        await d.mis.upload_mission(MissionPlan(items))
        await d.wait_global_position()
        await d.act.arm()
        await d.mis.start_mission()
        await d.wait_mode(FlightMode.MISSION, 3.0)

        async def landed_after_flight() -> bool:
            flags = [v for _, v in d.log["in_air"]]
            return True in flags and flags[-1] is False

        assert await d.until(landed_after_flight, 150.0), d.log["progress"][-3:]
        done = [(p.current, p.total) for _, p in d.log["progress"]]
        assert done and done[-1][0] == done[-1][1] > 0, done
        assert await d.mis.is_mission_finished()
        p = await d.tel.position()
        north = math.radians(p.latitude_deg - home.latitude_deg) * EARTH_R
        assert abs(north) < 3.0 and abs(p.relative_altitude_m) < 1.0, p  # RTL: back home
        await d.wait_disarmed(10.0)

    run_example(vehicle, off, flow)


def shifted_plan(src: Path, home: Any, dst: Path) -> Path:
    """``src`` (a QGC plan) moved so that its planned home is the vehicle's ``home``."""
    plan = json.loads(src.read_text())
    h = plan["mission"]["plannedHomePosition"]
    dlat, dlon = home.latitude_deg - h[0], home.longitude_deg - h[1]
    plan["mission"]["plannedHomePosition"] = [
        home.latitude_deg,
        home.longitude_deg,
        home.absolute_altitude_m,
    ]
    for it in plan["mission"]["items"]:
        p = it.get("params")
        if p and p[4] is not None and p[5] is not None and (p[4], p[5]) != (0, 0):
            p[4], p[5] = p[4] + dlat, p[5] + dlon
    fence = plan["geoFence"]
    for poly in fence["polygons"]:
        poly["polygon"] = [[a + dlat, b + dlon] for a, b in poly["polygon"]]
    for c in fence["circles"]:
        a, b = c["circle"]["center"]
        c["circle"]["center"] = [a + dlat, b + dlon]
    plan["rallyPoints"]["points"] = [
        [a + dlat, b + dlon, z] for a, b, z in plan["rallyPoints"]["points"]
    ]
    dst.write_text(json.dumps(plan, indent=1))
    return dst


def test_mission_raw_qgc_plan_import(vehicle, off, tmp_path):
    """mission_import.py + mission_raw.py: import a QGC plan (the corpus' survey_fence_rally,
    moved to the vehicle's home), upload its mission, fence and rally points; upload the raw
    two-waypoint mission of mission_raw.py (its shape: ~590 m from home, 30 m, acceptance
    10 m). Each download must give back what was uploaded (rally points in PX4's frame);
    cleared afterwards."""

    same = {5: 0, 6: 3}  # the _INT frames mean the same as their float twins

    def key(items: list) -> list[tuple]:
        return [
            (
                i.seq,
                same.get(i.frame, i.frame),
                i.command,
                i.x,
                i.y,
                round(i.z, 2) if math.isfinite(i.z) else None,
            )
            for i in items
        ]

    async def flow(d: Drone) -> None:
        await d.wait_global_position(armable=False)
        home = await d.home()
        plan = shifted_plan(PLANS / "survey_fence_rally.plan", home, tmp_path / "example.plan")
        data = await d.raw.import_qgroundcontrol_mission(str(plan))
        assert len(data.mission_items) == 17 and len(data.rally_items) == 2, (
            len(data.mission_items),
            len(data.rally_items),
        )
        assert len(data.geofence_items) == 4 + 3 + 2, len(data.geofence_items)
        try:
            await d.raw.upload_mission(data.mission_items)
            await d.raw.upload_geofence(data.geofence_items)
            await d.raw.upload_rally_points(data.rally_items)
            assert key(await d.raw.download_mission()) == key(data.mission_items)
            assert key(await d.raw.download_geofence()) == key(data.geofence_items)
            rally = await d.raw.download_rallypoints()  # PX4 sends them back in frame GLOBAL_INT
            assert [i.frame for i in rally] == [M.MAV_FRAME_GLOBAL_INT] * 2, rally
            assert [k[2:] for k in key(rally)] == [k[2:] for k in key(data.rally_items)]
            items = []
            for seq, e in enumerate((-206.0, -148.0)):
                lat, lon = offset(home.latitude_deg, home.longitude_deg, 552.0, e)
                items.append(
                    RawItem(seq, 3, 16, int(seq == 0), 1, 0.0, 10.0, 0.0, math.nan,
                            int(lat * 1e7), int(lon * 1e7), 30.0, 0)
                )  # fmt: skip
            await d.raw.upload_mission(items)
            assert key(await d.raw.download_mission()) == key(items)
        finally:
            await d.raw.clear_mission()
            await d.fence.clear_geofence()
            off.send("mission_clear_all_send", vehicle.sysid, 1, M.MAV_MISSION_TYPE_RALLY)

    run_example(vehicle, off, flow)


def test_geofence(vehicle, off):
    """geofence.py: read home, upload an inclusion square of +-0.0001 deg around it together
    with the example's placeholder circle (centre 0, 0, radius 0). MAVSDK 4 refuses that
    circle (INVALID_ARGUMENT); the square alone uploads and downloads (then cleared)."""

    async def flow(d: Drone) -> None:
        home = await d.home()
        lat, lon = home.latitude_deg, home.longitude_deg
        await d.sleep(1.0)
        corners = [(-1, -1), (1, -1), (1, 1), (-1, 1)]
        square = Polygon(
            [Point(lat + a * 1e-4, lon + b * 1e-4) for a, b in corners], FenceType.INCLUSION
        )
        circle = Circle(Point(0.0, 0.0), 0.0, FenceType.INCLUSION)
        try:
            with pytest.raises(GeofenceError) as err:
                await d.fence.upload_geofence(GeofenceData([square], [circle]))
            assert err.value.result == GeofenceResult.INVALID_ARGUMENT, err.value
            await d.fence.upload_geofence(GeofenceData([square], []))
            back = await d.fence.download_geofence()
            assert len(back.polygons) == 1 and not back.circles, (back.polygons, back.circles)
            got = [(p.latitude_deg, p.longitude_deg) for p in back.polygons[0].points]
            want = [(p.latitude_deg, p.longitude_deg) for p in square.points]
            assert all(math.dist(g, w) < 1e-6 for g, w in zip(got, want, strict=True)), got
            assert back.polygons[0].fence_type == FenceType.INCLUSION
        finally:
            await d.fence.clear_geofence()

    run_example(vehicle, off, flow)


def test_telemetry(vehicle, off):
    """telemetry.py: subscribe to battery, GPS info, in-air and position; every stream
    delivers on the ground with sensible values."""

    async def flow(d: Drone) -> None:
        home = await d.home()
        d.record("battery", d.tel.subscribe_battery())
        d.record("gps", d.tel.subscribe_gps_info())
        d.record("in_air", d.tel.subscribe_in_air())
        d.record("position", d.tel.subscribe_position())

        async def all_streams() -> bool:
            return all(len(d.log[k]) >= 2 for k in ("battery", "gps", "in_air", "position"))

        assert await d.until(all_streams, 6.0), {k: len(v) for k, v in d.log.items()}
        for _, b in d.log["battery"]:
            assert 0.0 < b.remaining_percent <= 100.0 and b.voltage_v > 0.0, b
        for _, g in d.log["gps"]:
            assert g.fix_type >= FixType.FIX_3D and g.num_satellites >= 6, g
        assert all(v is False for _, v in d.log["in_air"])
        for _, p in d.log["position"]:
            north = math.radians(p.latitude_deg - home.latitude_deg) * EARTH_R
            east = (
                math.radians(p.longitude_deg - home.longitude_deg)
                * EARTH_R
                * math.cos(math.radians(p.latitude_deg))
            )
            assert math.hypot(north, east) < 50.0 and abs(p.relative_altitude_m) < 2.0, p

    run_example(vehicle, off, flow)


def test_params(vehicle, off):
    """all_params.py (list every parameter) and upload_params.py (set by type while landed):
    every parameter is listed; a float and an int parameter are set, read back and restored."""

    async def flow(d: Drone) -> None:
        assert not await d.tel.in_air()
        everything = await d.par.get_all_params()
        names = {p.name for p in everything.int_params} | {p.name for p in everything.float_params}
        count = off.param("MIS_TAKEOFF_ALT").param_count
        assert len(names) >= count - 1, (len(names), count)  # _HASH_CHECK is not a parameter
        assert {"MIS_TAKEOFF_ALT", "RTL_RETURN_ALT"} <= {p.name for p in everything.float_params}
        assert "RTL_CONE_ANG" in {p.name for p in everything.int_params}
        for get, put, name, new in (
            (d.par.get_param_float, d.par.set_param_float, "RTL_RETURN_ALT", 35.0),
            (d.par.get_param_int, d.par.set_param_int, "RTL_CONE_ANG", 30),
        ):
            old = await get(name)
            await put(name, new)
            try:
                assert await get(name) == pytest.approx(new), name
            finally:
                await put(name, old)
            assert await get(name) == pytest.approx(old), name

    run_example(vehicle, off, flow)


def test_manual_control(vehicle, off):
    """manual_control.py: centred sticks, arm, take off, start position control, then the
    example's nine stick inputs (here in order, 1 s each instead of random at 10 Hz), then
    land. Sticks stream at 10 Hz throughout (the example sends one input before take-off)."""

    sticks = [0.0, 0.0, 0.5, 0.0]  # x (pitch), y (roll), z (throttle), r (yaw)

    async def flow(d: Drone) -> None:
        d.record("vel", d.tel.subscribe_velocity_ned())
        d.record("att", d.tel.subscribe_attitude_euler())
        d.record("mode", d.tel.subscribe_flight_mode())

        async def stream() -> None:
            while True:
                await d.man.set_manual_control_input(*sticks)
                await asyncio.sleep(0.1)

        d._tasks.append(asyncio.ensure_future(stream()))
        await d.wait_global_position()
        await d.act.arm()
        await d.act.takeoff()
        takeoff_alt = await d.act.get_takeoff_altitude()

        async def up() -> bool:
            return await d.rel_alt() > takeoff_alt - 1.0

        assert await d.until(up, 30.0), "take-off"
        await d.man.start_position_control()
        await d.wait_mode(FlightMode.POSCTL, 3.0)
        t_pos = d.obs.now_ms
        windows = []
        for inp in (
            (0, 0, 0.5, 0), (0, -1, 0.5, 0), (0, 1, 0.5, 0), (-1, 0, 0.5, 0), (1, 0, 0.5, 0),
            (0, 0, 0.5, -1), (0, 0, 0.5, 1), (0, 0, 1, 0), (0, 0, 0, 0),
        ):  # fmt: skip
            sticks[:] = [float(v) for v in inp]
            t0 = d.obs.now_ms
            await d.sleep(1.0)
            windows.append((inp, t0, d.obs.now_ms))
        sticks[:] = [0.0, 0.0, 0.5, 0.0]
        await d.sleep(1.0)  # centred before landing: PX4 takes a stick move in LAND as override
        modes = {m for _, m in d.log["mode"] if _ >= t_pos}
        assert modes == {FlightMode.POSCTL}, modes
        for (x, y, z, r), t0, t1 in windows:
            vel = d.since("vel", t0, t1)
            if x or y:  # a full stick moves the vehicle
                assert max(math.hypot(v.north_m_s, v.east_m_s) for v in vel) > 1.0, (x, y)
            if r:  # a full yaw stick turns it (second half: after reversing a turn)
                late = d.since("att", (t0 + t1) / 2.0, t1)
                turn = wrap180(late[-1].yaw_deg - late[0].yaw_deg)
                assert turn * r > 10.0, (r, turn)
            if z == 1:
                assert min(v.down_m_s for v in vel) < -1.0, "full throttle climbs"
            if z == 0:
                assert max(v.down_m_s for v in vel) > 0.1, "zero throttle descends"  # PX4: 0.23
        assert await d.tel.in_air()
        await d.land_and_disarm()

    run_example(vehicle, off, flow)
