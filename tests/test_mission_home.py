"""Missions placed where the vehicle is, and fences / rally points uploaded with their own
mission types, against the test vehicle of test_mission_transfer (our MissionServer behind
MAVSDK, loopback UDP): local missions at the vehicle's HOME_POSITION, a clear refusal without
one, PX4's MIS_DIST_1WP rule, FENCE / RALLY upload, download and clear per type."""

from __future__ import annotations

import asyncio
import math
from pathlib import Path

import pytest

from autopilot import frames
from autopilot.cli import main as cli_main
from autopilot.mission import load_mission, load_mission_text
from autopilot.mission import transfer as T
from autopilot.mission.qgc import plan_file_to_yaml
from autopilot.mission.schema import Home
from tests.conftest import free_udp_port
from tests.test_mission_transfer import MissionTestVehicle

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(180)]

REPO = Path(__file__).resolve().parent.parent
MISSIONS = REPO / "config" / "missions"
PLANS = REPO / "tests" / "data" / "plans"
MONTREAL = Home(45.4671164, -73.7578377, 32.6)  # PX4 SIH's home, not step.yaml's (Zurich)


def _enu_of(x: int, y: int, home: Home) -> tuple[float, float]:
    n, e, _ = frames.geodetic_to_ned(x / 1e7, y / 1e7, 0.0, home.lat_deg, home.lon_deg, 0.0)
    return e, n


def test_local_mission_placed_at_vehicle_home():
    port = free_udp_port()
    with MissionTestVehicle(port, home=MONTREAL) as vehicle:
        rc = cli_main(["mission", "upload", str(MISSIONS / "step.yaml"), "--connect",
                       f"udpin://127.0.0.1:{port}", "--timeout", "20"])  # fmt: skip
        assert rc == 0
        items = vehicle.server.items
    pos = [it for it in items if it.frame == 6]
    assert len(pos) == 4  # takeoff, hover, step, land
    e, n = _enu_of(pos[0].x, pos[0].y, MONTREAL)
    assert math.hypot(e, n) < 0.05  # takeoff at the vehicle's home
    e, n = _enu_of(pos[2].x, pos[2].y, MONTREAL)
    assert e == pytest.approx(1.0, abs=0.02) and n == pytest.approx(1.0, abs=0.02)
    assert pos[2].z == pytest.approx(5.0)


def test_no_home_position_is_a_clear_refusal(monkeypatch):
    monkeypatch.setattr(T, "HOME_WAIT_S", 2.0)
    port = free_udp_port()
    mission = load_mission(MISSIONS / "step.yaml")

    async def run():
        async with T.Link(f"udpin://127.0.0.1:{port}", timeout_s=15.0) as link:
            with pytest.raises(T.TransferError) as info:
                await T.upload_and_verify(link, mission)
            return info.value

    with MissionTestVehicle(port, home=None) as vehicle:
        err = asyncio.run(run())
        assert vehicle.server.items == ()  # nothing sent
    assert err.kind == "no_home"
    assert str(err) == (
        "the vehicle reported no home position (HOME_POSITION) within 2 s; a 'local_enu' "
        "mission is placed around the vehicle's own home: refusing to upload (wait until the "
        "vehicle has a position fix and a home, then retry)"
    )


def test_first_waypoint_beyond_mis_dist_1wp_refused(capsys):
    port = free_udp_port()
    with MissionTestVehicle(port, home=MONTREAL, mis_dist_1wp=900.0) as vehicle:
        rc = cli_main(["mission", "upload", str(MISSIONS / "global_square.yaml"), "--connect",
                       f"udpin://127.0.0.1:{port}", "--timeout", "20"])  # fmt: skip
        assert rc == 1 and vehicle.server.items == ()
    err = capsys.readouterr().err
    assert "error (refused): the first waypoint (item 2, at 47.3980000" in err
    assert "the vehicle's MIS_DIST_1WP is 900 m, so PX4 would refuse to fly it" in err
    # 0 disables the check (PX4's rule): global_square then uploads (home from the vehicle)
    with MissionTestVehicle(port, home=MONTREAL, mis_dist_1wp=0.0) as vehicle:
        rc = cli_main(["mission", "upload", str(MISSIONS / "global_square.yaml"), "--connect",
                       f"udpin://127.0.0.1:{port}", "--timeout", "20"])  # fmt: skip
        assert rc == 0 and len(vehicle.server.items) == 9


def test_first_waypoint_problem_is_px4_rule():
    home = MONTREAL
    near = T.MissionItemInt(1, 6, 22, x=int(home.lat_deg * 1e7) + 80_000, y=int(home.lon_deg * 1e7))
    assert T.first_waypoint_problem((near,), home, 900.0) is None  # ~890 m
    far = T.MissionItemInt(1, 6, 22, x=int(home.lat_deg * 1e7) + 82_000, y=int(home.lon_deg * 1e7))
    assert "912 m from the vehicle's home" in T.first_waypoint_problem((far,), home, 900.0)
    do = T.MissionItemInt(0, 2, 178, x=0, y=0)  # DO items have no position: skipped
    assert "912 m" in T.first_waypoint_problem((do, far), home, 900.0)
    # our takeoff sits at the vehicle's home: the check applies to the waypoint after it
    tko = T.MissionItemInt(0, 6, 22, x=int(home.lat_deg * 1e7), y=int(home.lon_deg * 1e7))
    assert "912 m" in T.first_waypoint_problem((tko, far), home, 900.0)
    assert T.first_waypoint_problem((tko, near, far), home, 900.0) is None
    assert T.first_waypoint_problem((far,), home, 0.0) is None
    assert T.first_waypoint_problem((far,), home, None) is None


def test_fence_and_rally_upload_download_clear(tmp_path, capsys):
    yaml_path = tmp_path / "survey.yaml"
    yaml_path.write_text(plan_file_to_yaml(PLANS / "survey_fence_rally.plan"))
    m = load_mission(yaml_path)
    port = free_udp_port()
    url = f"udpin://127.0.0.1:{port}"
    with MissionTestVehicle(port, home=MONTREAL) as vehicle:
        assert cli_main(["mission", "upload", str(yaml_path), "--connect", url]) == 0
        err = capsys.readouterr().err
        assert "uploaded and verified 17 items, 9 fence items, 2 rally items" in err
        assert [it.command for it in vehicle.server.fence_items] == [5001] * 4 + [5002] * 3 + [
            5003, 5004]  # fmt: skip
        assert [it.z for it in vehicle.server.rally_items] == [15.0, 20.0]
        out = tmp_path / "back.yaml"
        assert cli_main(["mission", "download", "--out", str(out), "--connect", url]) == 0
        back = load_mission_text(out.read_text(), "back.yaml")
        assert len(back.geofence.polygons) == 2 and len(back.geofence.circles) == 2
        assert [p.inclusion for p in back.geofence.polygons] == [True, False]
        assert back.geofence.circles[0].radius_m == 400.0
        assert [tuple(round(v, 7) for v in p) for p in back.rally] == [
            tuple(round(v, 7) for v in p) for p in m.rally]  # fmt: skip
        assert cli_main(["mission", "clear", "--type", "fence", "--connect", url]) == 0
        assert vehicle.server.fence_items == () and len(vehicle.server.rally_items) == 2
        assert len(vehicle.server.items) == 17
        assert cli_main(["mission", "clear", "--type", "all", "--connect", url]) == 0
        assert vehicle.server.items == vehicle.server.rally_items == ()


def test_null_home_altitude_takes_the_vehicle_home_altitude(tmp_path, capsys):
    yaml_path = tmp_path / "null_alt.yaml"
    yaml_path.write_text(plan_file_to_yaml(PLANS / "null_home_altitude.plan"))
    assert load_mission(yaml_path).home.alt_m is None
    port = free_udp_port()
    with MissionTestVehicle(port, home=MONTREAL) as vehicle:
        rc = cli_main(["mission", "upload", str(yaml_path), "--connect",
                       f"udpin://127.0.0.1:{port}", "--timeout", "20"])  # fmt: skip
        assert rc == 0 and len(vehicle.server.items) == 4
    err = capsys.readouterr().err
    assert "mission home altitude is null: using the vehicle's 32.60 m AMSL" in err
