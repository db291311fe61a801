"""Mission <-> MISSION_ITEM_INT records, YAML write-back, and QGroundControl .plan files."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from autopilot import frames
from autopilot.cli import main as cli_main
from autopilot.mission import load_mission, load_mission_text
from autopilot.mission.mavlink_items import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_RETURN_TO_LAUNCH,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MAV_FRAME_MISSION,
    ItemsError,
    MissionItemInt,
    f32,
    f32_shortest,
    items_equivalent,
    items_to_mission,
    mission_to_items,
    mission_to_yaml,
)
from autopilot.mission.qgc import mission_to_plan, mission_to_plan_json, plan_text_to_yaml
from autopilot.mission.schema import Goto, Home
from autopilot.yamlio import ConfigError

MISSIONS = Path(__file__).resolve().parent.parent / "config" / "missions"
HOME = Home(47.397742, 8.545594, 488.0)
EXAMPLES = ("step", "track", "survey", "global_square")


def _load(name):
    return load_mission(MISSIONS / f"{name}.yaml")


def _geo(pos_enu):
    lat, lon, _ = frames.ned_to_geodetic(frames.enu_to_ned(pos_enu), HOME.lat_deg, HOME.lon_deg, 0)
    return int(round(lat * 1e7)), int(round(lon * 1e7))


def test_step_items_exact():
    items = mission_to_items(_load("step"))
    assert [i.seq for i in items] == list(range(5))
    assert [i.current for i in items] == [1, 0, 0, 0, 0]
    cmds = [(i.command, i.frame) for i in items]
    assert cmds == [
        (MAV_CMD_DO_CHANGE_SPEED, MAV_FRAME_MISSION),
        (MAV_CMD_NAV_TAKEOFF, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT),
        (MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT),  # hover 10 s
        (MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT),  # step target, hold 25 s
        (MAV_CMD_NAV_LAND, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT),
    ]
    do, to, hover, step, land = items
    assert (do.param1, do.param2, do.param3) == (1.0, 1.0, -1.0)
    assert (to.x, to.y, to.z) == (*_geo((0, 0, 0)), 2.0)
    assert to.param4 == 90.0  # psi = 0 (east) is compass heading 90
    assert (hover.x, hover.y, hover.z, hover.param1) == (*_geo((0, 0, 2)), 2.0, 10.0)
    assert hover.param2 == f32(0.2)
    assert (step.x, step.y, step.z, step.param1) == (*_geo((1, 1, 5)), 5.0, 25.0)
    assert (land.x, land.y, land.z) == (*_geo((1, 1, 5)), 0.0)
    # 1 m east / north is ~ 132 / 90 units of 1e-7 deg at this latitude
    assert step.y - hover.y == pytest.approx(
        1 / (6371000 * math.cos(math.radians(47.4))) * 180 / math.pi * 1e7, abs=1
    )  # noqa: E501
    assert step.x - hover.x == pytest.approx(1 / 6371000 * 180 / math.pi * 1e7, abs=1)


def test_speed_changes_and_rtl():
    items = mission_to_items(_load("survey"))
    speeds = [(i.seq, i.param2) for i in items if i.command == MAV_CMD_DO_CHANGE_SPEED]
    # cruise 1.5 first, 2.0 before the fast goto, back to 1.5 for the rtl
    assert [s for _, s in speeds] == [1.5, 2.0, 1.5]
    assert items[-1].command == MAV_CMD_NAV_RETURN_TO_LAUNCH
    assert items[-1].frame == MAV_FRAME_MISSION
    wps = [i for i in items if i.command == MAV_CMD_NAV_WAYPOINT]
    assert len(wps) == 1 + 9 + 1  # goto + 9 path points + goto
    assert wps[-1].param4 == 90.0 and wps[-1].param1 == 3.0
    # local_ned (10, 0, -5) = 10 m north at 5 m
    assert (wps[1].x, wps[1].y, wps[1].z) == (*_geo((0, 10, 5)), 5.0)


def test_no_home_needs_vehicle_home():
    m = _load("global_square")
    with pytest.raises(ValueError, match="no home"):
        mission_to_items(m)
    items = mission_to_items(m, home=HOME)
    wp = items[2]
    assert (wp.x, wp.y) == (473980000, 85456000) and wp.z == 10.0


@pytest.mark.parametrize("name", EXAMPLES)
@pytest.mark.parametrize("frame", ["global", "local_enu", "local_ned"])
def test_items_yaml_items_round_trip(name, frame):
    m = _load(name)
    home = m.home or HOME
    items = mission_to_items(m, home=home)
    back = items_to_mission(items, home, frame=frame, name=name)
    again = load_mission_text(mission_to_yaml(back), f"{name}.yaml")
    assert again.frame == frame
    assert items_equivalent(items, mission_to_items(again, home=home)) == []


def test_items_equivalent_detects_differences():
    items = mission_to_items(_load("step"))
    assert items_equivalent(items, items) == []
    moved = list(items)
    moved[3] = replace(moved[3], x=moved[3].x + 2)
    assert items_equivalent(items, moved) == ["item 3: position (473977510, 85456073) != "
                                              "(473977512, 85456073)"]  # fmt: skip
    one_lsb = list(items)
    one_lsb[3] = replace(one_lsb[3], x=one_lsb[3].x + 1, z=one_lsb[3].z + 0.0009)
    assert items_equivalent(items, one_lsb) == []
    high = list(items)
    high[3] = replace(high[3], z=high[3].z + 0.002)
    assert len(items_equivalent(items, high)) == 1
    assert items_equivalent(items, items[:-1]) == ["5 items vs 4 items"]
    yaw = list(items)
    yaw[1] = replace(yaw[1], param4=450.0)  # 450 == 90 modulo 360
    assert items_equivalent(items, yaw) == []


def test_decode_errors():
    items = list(mission_to_items(_load("step")))
    with pytest.raises(ItemsError, match="not contiguous"):
        items_to_mission(items[1:], HOME)
    bad = items[:2] + [replace(items[2], command=82)] + items[3:]
    with pytest.raises(ItemsError, match="item 2: command 82 is not supported"):
        items_to_mission(bad, HOME)
    with pytest.raises(ItemsError, match="needs the vehicle's home"):
        items_to_mission(items, None, frame="local_enu")
    bad = items[:2] + [replace(items[2], frame=1)] + items[3:]
    with pytest.raises(ItemsError, match="unsupported frame 1"):
        items_to_mission(bad, HOME)


def test_decode_foreign_list_land_elsewhere_and_no_speed():
    # no DO_CHANGE_SPEED, a NaN yaw, a GLOBAL_INT (AMSL) waypoint and a land at another place
    lat, lon = 473977420, 85455940
    items = [
        MissionItemInt(0, 6, MAV_CMD_NAV_TAKEOFF, 1, 1, 0, 0, 0, math.nan, lat, lon, 5.0),
        MissionItemInt(
            1, 5, MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0.5, 0, math.nan, lat + 900, lon, 493.0
        ),
        MissionItemInt(2, 6, MAV_CMD_NAV_LAND, 0, 1, 0, 0, 0, math.nan, lat + 900, lon + 900, 0.0),
    ]
    m = items_to_mission(items, HOME, frame="local_enu", cruise_speed_m_s=2.0)
    assert m.defaults.cruise_speed_m_s == 2.0 and m.start == "ground"
    takeoff, wp, extra, land = m.items
    assert takeoff.yaw_deg is None and wp.yaw_deg is None
    assert wp.position[2] == pytest.approx(5.0)  # 493 AMSL - 488 home
    assert wp.position[1] == pytest.approx(10.0, abs=0.01)  # 900e-7 deg north ~ 10 m
    assert isinstance(extra, Goto) and extra.position[0] == pytest.approx(6.77, abs=0.01)
    load_mission_text(mission_to_yaml(m), "foreign.yaml")


def test_yaml_float_formatting_survives_reload():
    m = _load("step")
    m2 = replace(m, defaults=replace(m.defaults, acceptance_radius_m=1e-05, yaw_deg=1e16))
    again = load_mission_text(mission_to_yaml(m2), "f.yaml")
    assert again.defaults.acceptance_radius_m == 1e-05 and again.defaults.yaw_deg == 1e16


def test_decoded_float32_fields_read_as_written():
    # MAVLink carries params and z as float32: 0.2 arrives as 0.20000000298023224. The
    # decoder writes the shortest decimal with the same float32 back (a survey goto with a
    # 2 m/s speed and the step's 0.2 m acceptance radius and hold times).
    for name in ("step", "survey"):
        m = _load(name)
        items = mission_to_items(m)
        back = items_to_mission(items, HOME, m.frame, name=name)
        assert back.defaults.acceptance_radius_m == m.defaults.acceptance_radius_m
        assert back.defaults.cruise_speed_m_s == m.defaults.cruise_speed_m_s
        text = mission_to_yaml(back)
        assert "0000000" not in text and "9999999" not in text, text
        assert mission_to_items(back) == items  # bit for bit the same records again
    assert f32_shortest(float("nan")) != f32_shortest(float("nan"))
    assert f32_shortest(math.inf) == math.inf and f32_shortest(1e300) == 1e300


@given(st.floats(allow_nan=False, allow_infinity=False, width=32))
def test_f32_shortest_keeps_the_float32(v):
    def significant_digits(x: float) -> int:
        return next(d for d in range(1, 18) if float(f"{x:.{d}g}") == x)

    s = f32_shortest(v)
    assert f32(s) == f32(v)
    # never more significant digits than the float32 itself needs (1e12, not 999999995904)
    assert significant_digits(s) <= significant_digits(f32(v))


# --------------------------------------------------------------------------- QGC
@pytest.mark.parametrize("name", ["step", "track", "survey"])
def test_qgc_export_import_round_trip(name):
    m = _load(name)
    text = mission_to_plan_json(m)
    plan = json.loads(text)
    assert plan["fileType"] == "Plan" and plan["mission"]["plannedHomePosition"][0] == 47.397742
    assert all(it["type"] == "SimpleItem" and len(it["params"]) == 7
               for it in plan["mission"]["items"])  # fmt: skip
    back = load_mission_text(plan_text_to_yaml(text, f"{name}.plan", name), "imp.yaml")
    assert items_equivalent(mission_to_items(m), mission_to_items(back)) == []
    assert back.home == m.home


def test_qgc_fence_export():
    plan = mission_to_plan(_load("track"))  # box fence -> inclusion polygon
    poly = plan["geoFence"]["polygons"][0]["polygon"]
    assert len(poly) == 4
    ne = frames.geodetic_to_ned(poly[2][0], poly[2][1], 0.0, HOME.lat_deg, HOME.lon_deg, 0.0)
    assert ne[0] == pytest.approx(5.0, abs=1e-6) and ne[1] == pytest.approx(12.0, abs=1e-6)
    assert mission_to_plan(_load("step"))["geoFence"]["circles"][0]["circle"]["radius"] == 20.0
    with pytest.raises(ValueError, match="no home"):
        mission_to_plan(_load("global_square"))


QGC_PLAN = {
    "fileType": "Plan",
    "version": 1,
    "groundStation": "QGroundControl",
    "geoFence": {"circles": [], "polygons": [], "version": 2},
    "rallyPoints": {"points": [], "version": 2},
    "mission": {
        "version": 2,
        "firmwareType": 12,
        "vehicleType": 2,
        "cruiseSpeed": 15,
        "hoverSpeed": 3,
        "plannedHomePosition": [47.3977419, 8.5455938, 488.1],
        "items": [
            {"type": "SimpleItem", "autoContinue": True, "command": 22, "doJumpId": 1,
             "frame": 3, "params": [0, 0, 0, None, 47.3977419, 8.5455938, 15],
             "Altitude": 15, "AltitudeMode": 1, "AMSLAltAboveTerrain": None},
            {"type": "ComplexItem", "complexItemType": "survey", "version": 5,
             "TransectStyleComplexItem": {"Items": [
                 {"type": "SimpleItem", "autoContinue": True, "command": 16, "doJumpId": 2,
                  "frame": 3, "params": [0, 0, 0, None, 47.3979, 8.5457, 15]},
                 {"type": "SimpleItem", "autoContinue": True, "command": 16, "doJumpId": 3,
                  "frame": 3, "params": [0, 0, 0, None, 47.3979, 8.5460, 15]},
             ]}},
            {"type": "SimpleItem", "autoContinue": True, "command": 19, "doJumpId": 4,
             "frame": 3, "params": [5, 0, 0, None, 47.3978, 8.5460, 20]},
            {"type": "SimpleItem", "autoContinue": True, "command": 20, "doJumpId": 5,
             "frame": 2, "params": [0, 0, 0, 0, 0, 0, 0]},
        ],
    },
}  # fmt: skip


def test_qgc_import_handwritten_plan(tmp_path, capsys):
    p = tmp_path / "survey.plan"
    p.write_text(json.dumps(QGC_PLAN))
    out = tmp_path / "survey.yaml"
    assert cli_main(["mission", "import", str(p), "--out", str(out)]) == 0
    m = load_mission(out)
    assert m.frame == "global" and m.home == Home(47.3977419, 8.5455938, 488.1)
    assert m.defaults.cruise_speed_m_s == 3.0  # hoverSpeed, no DO_CHANGE_SPEED
    kinds = [type(i).__name__ for i in m.items]
    assert kinds == ["Takeoff", "Goto", "Goto", "Goto", "Rtl"]
    assert m.items[1].position == (47.3979, 8.5457, 15.0)
    assert m.items[3].hold_s == 5.0 and m.items[3].position[2] == 20.0  # NAV_LOITER_TIME
    assert cli_main(["mission", "validate", str(out)]) == 0
    # and back out again
    plan_out = tmp_path / "again.plan"
    assert cli_main(["mission", "export", str(out), "--format", "qgc", "--out", str(plan_out)]) == 0
    again = json.loads(plan_out.read_text())
    cmds = [i["command"] for i in again["mission"]["items"]]
    assert cmds == [178, 22, 16, 16, 16, 20]


@pytest.mark.parametrize(
    "mutate, key_path, message",
    [
        (lambda p: p.update(fileType="Other"), "fileType", "expected 'Plan', got 'Other'"),
        (lambda p: p["mission"].update(plannedHomePosition=[1, 2]),
         "mission.plannedHomePosition", "expected [lat_deg, lon_deg, alt_m] (alt_m may be null)"),
        (lambda p: p["mission"]["items"][0].update(frame=1), "mission.items[0].frame",
         "item 0 (NAV_TAKEOFF 22): unsupported frame 1; expected one of [0, 2, 3, 5, 6]"),
        (lambda p: p["mission"]["items"][0].update(params=[0, 0]), "mission.items[0].params",
         "item 0 (NAV_TAKEOFF 22): expected a list of 7 values (null for NaN)"),
        (lambda p: p["mission"]["items"][0]["params"].__setitem__(2, "x"),
         "mission.items[0].params[2]",
         "item 0 (NAV_TAKEOFF 22): expected a number or null, got 'x'"),
        (lambda p: p["mission"]["items"][1].pop("TransectStyleComplexItem"), "mission.items[1]",
         "complex item 'survey' has no TransectStyleComplexItem.Items to expand"),
        (lambda p: p["mission"]["items"][2].update(type="Other"), "mission.items[2].type",
         "expected 'SimpleItem' or 'ComplexItem', got 'Other'"),
        (lambda p: p["mission"].update(hoverSpeed=9), "mission.hoverSpeed",
         "hoverSpeed: speed 9 m/s is above the maximum; expected at most 5 m/s"),
    ],
)  # fmt: skip
def test_qgc_import_errors(mutate, key_path, message):
    """Each problem is located at the offending value (the corpus covers many more)."""
    plan = json.loads(json.dumps(QGC_PLAN))
    mutate(plan)
    text = json.dumps(plan, indent=2)
    with pytest.raises(ConfigError) as info:
        plan_text_to_yaml(text, "bad.plan")
    issues = info.value.issues
    got = [(i.file, i.key_path, i.message) for i in issues]
    assert got[:1] == [("bad.plan", key_path, message)]
    assert (issues[0].line, issues[0].column) != (1, 1)


def test_qgc_import_unreadable():
    with pytest.raises(ConfigError) as info:
        plan_text_to_yaml('{"fileType": "Plan",\n "mission": }', "x.plan")
    assert info.value.unreadable
    assert (info.value.issues[0].line, info.value.issues[0].column) == (2, 13)
    with pytest.raises(ConfigError, match="non-finite"):
        plan_text_to_yaml('{"a": NaN}', "x.plan")
    assert cli_main(["mission", "import", "/nonexistent.plan"]) == 2
