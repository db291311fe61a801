"""Real PX4 flies our plant (``px4-sitl external``), over TCP and over UDP.

Per transport, one PX4 instance N >= 1 (system id N + 1: the plant learns it) and one
plant for the module: preflight checks pass, local position is valid within 30 s of
PX4's clock, MAVSDK takes off, hovers 10 s and lands, then the daemon flies the step
mission through PX4 and our plant. The plant runs at EXTERNAL_SPEED x real time in
lockstep (PX4 gets the same --speed, so its timeouts scale as in SIH)."""

from __future__ import annotations

import asyncio
import json
import math

import pytest
from px4_flight import STEP_MISSION, fly_command, run_daemon
from px4_harness import Px4Monitor, mode_name, start_external

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(400)]

mavsdk = pytest.importorskip("mavsdk.asyncio")

TAKEOFF_M = 2.5
HOVER_S = 10.0


@pytest.fixture(scope="module", params=["tcp", "udp"], name="px4_external")
def fixture_px4_external(request):
    both = start_external(udp=request.param == "udp")
    try:
        yield both
    finally:
        both.stop()


def test_px4_external_preflight_and_local_position(px4_external, capsys):
    px4, plant = px4_external.px4, px4_external.plant
    # GIVEN PX4 instance N >= 1 (system id N + 1) flying our plant
    assert px4.instance >= 1 and px4.sysid == px4.instance + 1
    # THEN the plant learned PX4's system id and runs in lockstep with it
    assert plant.autopilot_sysid == px4.sysid
    assert plant.phase == "lockstep" and plant.stats.lockstep_answers > 1000
    with Px4Monitor(px4) as mon:
        # local position valid (PX4 sends LOCAL_POSITION_NED only then) within 30 s of
        # PX4's clock since its boot: the first one we get (we connect right after "Ready
        # for takeoff!") bounds the moment it became valid from above
        mon.wait(lambda m: m.lpos is not None, 30.0, what="local position valid")
        t_lpos = mon.lpos.time_boot_ms * 1e-3
        with capsys.disabled():
            print(f"\n[PX4 external over {type(px4_external.transport).__name__}, system id "
                  f"{px4.sysid}] local position valid by PX4 t={t_lpos:.2f} s")  # fmt: skip
        assert t_lpos <= 30.0, mon.lpos
        # preflight checks pass (PX4's own console command)
        out = px4.command("commander", "check")
        text = out.stdout + out.stderr
        assert out.returncode == 0, text
        assert "Preflight check: OK" in text and "fail" not in text.lower(), text


async def _until(fn, pred, mon: Px4Monitor, px4_s: float, what: str):
    """Poll a MAVSDK telemetry getter until ``pred``; ``px4_s`` on PX4's clock."""
    t0 = mon.t
    last = None
    for _ in range(100_000):
        last = await asyncio.wait_for(fn(), 10.0)
        if pred(last):
            return last
        if mon.t - t0 > px4_s:
            break
        await asyncio.sleep(0.05)
    raise AssertionError(f"{what}: not within {px4_s} s of PX4 time (last {last})")


async def _mavsdk_flight(url: str, mon: Px4Monitor) -> dict:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    out: dict = {}
    async with Mavsdk(cfg) as m:
        await asyncio.wait_for(m.add_any_connection(url), 10.0)
        system = await asyncio.wait_for(m.first_autopilot(timeout_s=30.0), 40.0)
        assert system is not None, "MAVSDK found no autopilot"
        tel, act = TelemetryAsync(system), ActionAsync(system)
        await _until(
            tel.health,
            lambda h: h.is_armable and h.is_local_position_ok and h.is_global_position_ok
            and h.is_home_position_ok,
            mon, 60.0, "MAVSDK health ok",
        )  # fmt: skip
        await asyncio.wait_for(act.set_takeoff_altitude(TAKEOFF_M), 10.0)
        await asyncio.wait_for(act.arm(), 20.0)
        await asyncio.wait_for(act.takeoff(), 20.0)
        # PX4's take-off ends within NAV_MC_ALT_RAD (0.8 m) below the take-off altitude and
        # then holds where it is (AUTO.LOITER), e.g. at ~1.8 m for 2.5 m (seen on SIH too)
        mon.wait(lambda m: m.mode == "AUTO.TAKEOFF", 10.0, what="AUTO.TAKEOFF")
        mon.wait(lambda m: m.mode == "AUTO.LOITER", 30.0, what="take-off complete")
        out["climbed_to"] = (await asyncio.wait_for(tel.position(), 10.0)).relative_altitude_m
        await asyncio.sleep(0)
        # hover 10 s of PX4's clock, sampling our own estimate of where PX4 holds it
        t0 = mon.t
        alts, xs, ys = [], [], []
        while mon.t - t0 < HOVER_S:
            pv = await asyncio.wait_for(tel.position_velocity_ned(), 10.0)
            alts.append(-pv.position.down_m)
            xs.append(pv.position.north_m)
            ys.append(pv.position.east_m)
            await asyncio.sleep(0.1)
        out["hover_px4_s"] = mon.t - t0
        out["alt"] = (min(alts), max(alts))
        out["drift"] = max(math.hypot(x - xs[0], y - ys[0]) for x, y in zip(xs, ys, strict=True))
        out["mode_in_hover"] = mon.mode
        await asyncio.wait_for(act.land(), 20.0)
        await _until(tel.armed, lambda a: not a, mon, 60.0, "landed and disarmed")
    return out


def test_px4_external_mavsdk_takeoff_hover_land(px4_external):
    px4, plant = px4_external.px4, px4_external.plant
    url = px4.offboard_url.replace("udpout:", "udpout://")
    with Px4Monitor(px4) as mon:
        mon.wait(lambda m: m.armed is False and m.landed(), 30.0, what="disarmed on ground")
        r = asyncio.run(_mavsdk_flight(url, mon))
        # PX4 held the take-off altitude over our plant during the hover (its estimate),
        # and the plant's truth agrees that the vehicle came back down
        assert r["mode_in_hover"] == "AUTO.LOITER", r
        assert TAKEOFF_M - 0.8 - 0.3 < r["climbed_to"] < TAKEOFF_M + 0.3, r
        assert TAKEOFF_M - 1.2 < r["alt"][0] and r["alt"][1] < TAKEOFF_M + 0.5, r
        assert r["alt"][1] - r["alt"][0] < 0.4, r  # held: no climb, no sink
        assert r["drift"] < 1.0, r
        assert r["hover_px4_s"] >= HOVER_S
        assert plant.state.on_ground and plant.state.pos_enu_m[2] < 0.1
        assert mon.armed is False


def test_px4_external_daemon_flies_the_step_mission(px4_external, tmp_path):
    px4, plant = px4_external.px4, px4_external.plant
    with Px4Monitor(px4) as mon:
        mon.wait(lambda m: m.armed is False and m.landed(), 60.0, what="disarmed on ground")
        argv = fly_command(STEP_MISSION, px4.offboard_url, px4.sysid, tmp_path / "log")
        r = run_daemon(argv, wall_cap_s=300.0)
        out = r.stdout + r.stderr
        assert r.returncode == 0, out[-4000:]
        assert "vehicle in AUTO.LAND" in out and "landed and disarmed" in out, out[-3000:]
        summary = json.loads((tmp_path / "log" / "summary.json").read_text())
        assert summary["exit_code"] == 0
        modes = {mode_name(h[1]) for h in mon.heartbeats}
        assert {"OFFBOARD", "AUTO.LAND"} <= modes, modes
        # the step was flown on our plant: PX4's estimate went up to ~5 m, and our plant
        # (ground truth) is back on the ground, rotors stopped
        assert 4.0 < mon.max_up_m < 7.0, mon.max_up_m
        assert plant.state.on_ground and plant.rotor_cmd.omega_rpm == (0.0, 0.0, 0.0, 0.0)
        assert plant.autopilot_sysid == px4.sysid and plant.stats.lockstep_timeouts == 0
