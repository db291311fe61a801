"""``autopilot mission`` against the whole virtual Pixhawk (``run_vehicle`` + HIL plant, loopback
UDP; home at its default, 47.397742, 8.545594): step.yaml rewritten with PX4 SIH's home
(45.467, -73.758, 6,000 km away) is still placed at the vehicle's home and flown there in
AUTO.MISSION; a QGC plan (the corpus survey, moved next to the vehicle) goes up with its fence
and rally points (MISSION + FENCE + RALLY), comes back, and is cleared per type."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as M

from autopilot import frames
from autopilot.cli import main as cli_main
from autopilot.mission import load_mission
from autopilot.mission.qgc import plan_file_to_yaml

pytestmark = [pytest.mark.e2e, pytest.mark.slow, pytest.mark.timeout(240)]

REPO = Path(__file__).resolve().parent.parent
STEP = REPO / "config" / "missions" / "step.yaml"
PLANS = REPO / "tests" / "data" / "plans"
HOME = (47.397742, 8.545594)  # the virtual vehicle's default home (plant and runner)
PLAN_HOME = (45.4671, -73.7578)  # where the corpus plans are


@pytest.fixture(scope="module")
def stack():
    from tests.test_mission_fly import _stack

    s = _stack(speed=4.0)
    try:
        yield s
    finally:
        s.close()


def _cli(stack, *args: str) -> int:
    return cli_main(["mission", *args, "--connect", f"udpin://127.0.0.1:{stack.gcs_remote}",
                     "--timeout", "20"])  # fmt: skip


def _moved_plan(name: str, dst: Path) -> Path:
    """A corpus plan with every latitude / longitude moved from PLAN_HOME to HOME."""
    plan = json.loads((PLANS / name).read_text())
    dlat, dlon = HOME[0] - PLAN_HOME[0], HOME[1] - PLAN_HOME[1]

    def mv(p):
        return [p[0] + dlat, p[1] + dlon, *p[2:]]

    mission = plan["mission"]
    mission["plannedHomePosition"] = mv(mission["plannedHomePosition"])
    for it in mission["items"]:
        if it["frame"] != 2:
            it["params"][4:6] = mv(it["params"][4:6])
    for pg in plan["geoFence"]["polygons"]:
        pg["polygon"] = [mv(v) for v in pg["polygon"]]
    for c in plan["geoFence"]["circles"]:
        c["circle"]["center"] = mv(c["circle"]["center"])
    plan["rallyPoints"]["points"] = [mv(p) for p in plan["rallyPoints"]["points"]]
    dst.write_text(json.dumps(plan, indent=2))
    return dst


def test_plan_with_fence_and_rally_on_virtual_pixhawk(stack, tmp_path):
    src = tmp_path / "survey.yaml"
    src.write_text(plan_file_to_yaml(_moved_plan("survey_fence_rally.plan", tmp_path / "s.plan")))
    assert _cli(stack, "upload", str(src)) == 0
    out = tmp_path / "back.yaml"
    assert _cli(stack, "download", "--out", str(out)) == 0
    back = load_mission(out)
    assert len(back.geofence.polygons) == 2 and len(back.geofence.circles) == 2
    assert len(back.rally) == 2 and len(back.items) == 16
    assert _cli(stack, "clear", "--type", "fence") == 0
    assert _cli(stack, "download", "--out", str(out)) == 0
    again = load_mission(out)
    assert again.geofence is None and len(again.rally) == 2
    assert _cli(stack, "clear", "--type", "all") == 0
    assert _cli(stack, "download", "--out", str(out)) == 1  # "the vehicle has no mission"


def test_step_placed_and_flown_at_vehicle_home(stack, tmp_path):
    from tests.test_mission_fly import Gcs

    far = tmp_path / "step_far_home.yaml"
    far.write_text(STEP.read_text().replace(
        "home: {lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 488.0}",
        "home: {lat_deg: 45.4671164, lon_deg: -73.7578377, alt_m: 32.6}"))  # fmt: skip
    assert load_mission(far).home.lat_deg == 45.4671164
    assert _cli(stack, "upload", str(far)) == 0
    out = tmp_path / "back.yaml"
    assert _cli(stack, "download", "--out", str(out), "--type", "mission") == 0
    target = [it for it in load_mission(out).items if type(it).__name__ == "Goto"][-1]
    vhome = load_mission(out).home  # the vehicle's HOME_POSITION
    assert abs(vhome.lat_deg - HOME[0]) < 1e-4 and abs(vhome.lon_deg - HOME[1]) < 1e-4
    n, e, _ = frames.geodetic_to_ned(target.position[0], target.position[1], 0.0,
                                     vhome.lat_deg, vhome.lon_deg, 0.0)  # fmt: skip
    assert (e, n, target.position[2]) == pytest.approx((1.0, 1.0, 5.0), abs=0.05)
    gcs = Gcs(stack.gcs_remote)
    try:
        result = None
        end = time.monotonic() + 60.0  # wall-clock cap: until the pre-arm checks pass
        while time.monotonic() < end:
            gcs.pump(0.1)
            if gcs.vehicle is None:
                continue
            result = gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
            if result == M.MAV_RESULT_ACCEPTED:
                break
            time.sleep(0.5)
        assert result == M.MAV_RESULT_ACCEPTED
        assert gcs.command(M.MAV_CMD_MISSION_START, 0.0, 0.0) == M.MAV_RESULT_ACCEPTED
        end = time.monotonic() + 150.0
        while time.monotonic() < end and not (gcs.ever_armed and not gcs.armed):
            gcs.pump(0.05)
        assert gcs.ever_armed and not gcs.armed, "the mission did not end with a disarm"
        track = gcs.track  # (time_boot_s, east, north, up) of the vehicle's LOCAL_POSITION_NED
    finally:
        gcs.close()
    # the local origin is the vehicle's home: the step target (1, 1, 5) was flown and held
    near = [p for p in track if abs(p[1] - 1) < 0.3 and abs(p[2] - 1) < 0.3 and abs(p[3] - 5) < 0.3]
    assert near, f"never near (1, 1, 5): last {track[-1] if track else None}"
    assert near[-1][0] - near[0][0] > 15.0  # held on the vehicle's clock
    assert abs(track[-1][3]) < 0.3  # landed
