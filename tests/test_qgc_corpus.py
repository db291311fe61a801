"""The QGroundControl plan corpus (tests/data/plans): each file's import result is exactly the
one recorded in expected.yaml, and every plan that imports survives export -> import."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from autopilot.cli import main as cli_main
from autopilot.mission.mavlink_items import (
    fence_to_items,
    items_equivalent,
    items_to_fence,
    items_to_rally,
    mission_to_items,
    rally_to_items,
)
from autopilot.mission.qgc import mission_to_plan_json, plan_file_to_yaml, plan_text_to_yaml
from autopilot.mission.reference import MissionReference
from autopilot.mission.schema import Command, load_mission_text
from autopilot.yamlio import ConfigError

DIR = Path(__file__).parent / "data" / "plans"
EXPECTED = yaml.safe_load((DIR / "expected.yaml").read_text())
PLANS = sorted(p.name for p in DIR.glob("*.plan"))
OK = [n for n in PLANS if EXPECTED.get(n, {}).get("ok")]


def test_corpus_complete():
    assert PLANS and sorted(EXPECTED) == PLANS
    assert len(OK) >= 3 and len(PLANS) - len(OK) >= 10


def _import(name: str):
    text = plan_file_to_yaml(DIR / name)
    return text, load_mission_text(text, name)


@pytest.mark.parametrize("name", PLANS)
def test_corpus_file(name):
    exp = EXPECTED[name]
    if not exp["ok"]:
        with pytest.raises(ConfigError) as info:
            _import(name)
        got = [str(i).replace(str(DIR) + "/", "") for i in info.value.issues]
        assert got == exp["errors"]
        for issue in info.value.issues:  # located: never the 1:1 of the old importer
            assert (issue.line, issue.column) != (1, 1)
        return
    _, m = _import(name)
    g = m.geofence
    got = {
        "ok": True,
        "items": len(m.items),
        "commands": sum(isinstance(i, Command) for i in m.items),
        "polygons": len(g.polygons) if g else 0,
        "circles": len(g.circles) if g else 0,
        "rally": len(m.rally),
        "start": m.start,
        "home_alt_m": m.home.alt_m if m.home else None,
    }
    assert got == exp
    # the reference generator accepts everything that imports
    MissionReference(m, start_pos_enu_m=(0.0, 0.0, 5.0) if m.start == "airborne" else None)


@pytest.mark.parametrize("name", OK)
def test_corpus_round_trip(name):
    text, m1 = _import(name)
    plan2 = mission_to_plan_json(m1)
    text2 = plan_text_to_yaml(plan2, f"{name} (exported)", m1.name)
    m2 = load_mission_text(text2, name)
    # the same vehicle mission: items (the export writes the effective yaw of items that had
    # none, "keep heading"), fences, rally points and home
    start = (0.0, 0.0, 5.0) if m1.start == "airborne" else None
    assert items_equivalent(mission_to_items(m1, start_pos_enu_m=start),
                            mission_to_items(m2, start_pos_enu_m=start)) == []  # fmt: skip
    keep = ("geofence", "rally", "home", "start", "frame", "defaults")
    assert {k: getattr(m2, k) for k in keep} == {k: getattr(m1, k) for k in keep}
    assert [type(i) for i in m2.items] == [type(i) for i in m1.items]
    # and from then on a fixed point: export -> import gives the same YAML text
    text3 = plan_text_to_yaml(mission_to_plan_json(m2), f"{name} (again)", m1.name)
    assert text3 == text2


def test_survey_pass_through_and_fences():
    _, m = _import("survey_fence_rally.plan")
    cmds = [(c.id, c.params) for c in m.items if isinstance(c, Command)]
    assert [c for c, _ in cmds] == [206, 206, 201, 2000, 2001, 195, 203, 197, 211, 93, 214]
    # params 5/6 travel as MISSION_ITEM_INT x/y (int32): a null becomes 0; a null param7 stays
    assert cmds[3][1] == (0.0, 2.0, 0.0, 0.0, 0.0, 0.0, None)
    items = mission_to_items(m)
    by_cmd = {it.command: it for it in items}
    assert by_cmd[211].frame == 2 and by_cmd[211].param1 == 1.0
    assert by_cmd[203].frame == 2 and by_cmd[203].x == 1  # param5 "shoot" as x
    assert by_cmd[195].frame == 6 and by_cmd[195].x == round((45.4671 - 0.0003) * 1e7)
    assert by_cmd[201].frame == 6 and by_cmd[201].param1 == 3.0
    # DO_CHANGE_SPEED is our speed: the plan's 4 m/s is the cruise speed, re-emitted
    assert m.defaults.cruise_speed_m_s == 4.0 and items[0].command == 178
    assert items[0].param2 == 4.0
    # NAV_DELAY holds the reference 4 s, the other commands take no time
    ref = MissionReference(m)
    delay = [s for s in ref.segments if s.item_index == 13]
    assert len(delay) == 1 and delay[0].t1_s - delay[0].t0_s == pytest.approx(4.0)
    fence = fence_to_items(m)
    assert [it.command for it in fence] == [5001] * 4 + [5002] * 3 + [5003, 5004]
    assert [it.param1 for it in fence] == [4.0] * 4 + [3.0] * 3 + [400.0, 25.0]
    assert all(it.mission_type == 1 for it in fence)
    polys, circles = items_to_fence(fence)

    def r7(v):  # MAVLink carries 1e-7 deg
        return [round(x, 7) for x in v]

    assert [(p.inclusion, [r7(v) for v in p.points]) for p in polys] == [
        (p.inclusion, [r7(v) for v in p.points]) for p in m.geofence.polygons
    ]
    assert [(c.inclusion, r7(c.center), c.radius_m) for c in circles] == [
        (c.inclusion, r7(c.center), c.radius_m) for c in m.geofence.circles
    ]
    rally = rally_to_items(m)
    assert [it.command for it in rally] == [5100, 5100] and rally[0].z == 15.0
    assert [r7(p) for p in items_to_rally(rally)] == [r7(p) for p in m.rally]
    assert items_equivalent(items, mission_to_items(m)) == []


def test_null_home_altitude_export_keeps_null(tmp_path):
    text, m = _import("null_home_altitude.plan")
    assert m.home.alt_m is None and "alt_m: null" in text
    plan = json.loads(mission_to_plan_json(m))
    assert plan["mission"]["plannedHomePosition"] == [45.4671, -73.7578, None]


def test_cli_import_prints_located_error(capsys):
    assert cli_main(["mission", "import", str(DIR / "terrain_frame.plan")]) == 1
    err = capsys.readouterr().err
    assert "terrain_frame.plan:62:26: mission.items[2].frame: item 2 (NAV_WAYPOINT 16)" in err


LOCAL_FENCED = """
version: 1
name: local_fenced
frame: local_enu
home: {lat_deg: 45.4671, lon_deg: -73.7578, alt_m: 32.6}
geofence:
  max_altitude_m: 10
  polygons:
    - {inclusion: true, points: [[-20, -20], [20, -20], [20, 20], [-20, 20]]}
  circles:
    - {inclusion: false, center: [10, 0], radius_m: 3}
rally:
  - [0, 15, 5]
items:
  - takeoff: {altitude_m: 2.0}
  - goto: {position: [0, 10, 2]}
  - land
"""


def test_local_frame_fences_and_rally_placed_around_home():
    from autopilot import frames as F
    from autopilot.mission.schema import Home

    m = load_mission_text(LOCAL_FENCED, "local_fenced.yaml")
    elsewhere = Home(47.397742, 8.545594, 488.0)  # e.g. the vehicle's home at upload
    for home in (m.home, elsewhere):
        fence = fence_to_items(m, home=home)
        ne = [F.geodetic_to_ned(it.x / 1e7, it.y / 1e7, 0.0, home.lat_deg, home.lon_deg, 0.0)
              for it in fence]  # fmt: skip
        assert [(round(e, 1), round(n, 1)) for n, e, _ in ne] == [
            (-20, -20), (20, -20), (20, 20), (-20, 20), (10, 0)]  # fmt: skip
        (r,) = rally_to_items(m, home=home)
        n, e, _ = F.geodetic_to_ned(r.x / 1e7, r.y / 1e7, 0.0, home.lat_deg, home.lon_deg, 0.0)
        assert (round(e, 1), round(n, 1), r.z) == (0.0, 15.0, 5.0)
    # export -> import: the same areas, now in latitude / longitude
    back = load_mission_text(plan_text_to_yaml(mission_to_plan_json(m), "x.plan"), "x")
    assert [p.inclusion for p in back.geofence.polygons] == [True]
    assert back.geofence.circles[0].radius_m == 3.0 and not back.geofence.circles[0].inclusion
    assert len(back.rally) == 1 and back.rally[0][2] == 5.0
    with pytest.raises(ConfigError, match="waypoint inside exclusion fence"):
        load_mission_text(LOCAL_FENCED.replace("[0, 10, 2]", "[10, 1, 2]"), "bad.yaml")
