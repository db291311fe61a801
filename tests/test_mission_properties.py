"""Property tests over generated valid missions: reference, items round trip, server upload."""

from __future__ import annotations

import math

import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as m

from autopilot.mission import MissionReference, load_mission_text
from autopilot.mission.mavlink_items import (
    items_equivalent,
    items_to_mission,
    mission_to_items,
    mission_to_yaml,
)
from autopilot.mission.schema import Step
from sitl_plant.vehicle.mission_server import MissionServer

HOME = {"lat_deg": 47.397742, "lon_deg": 8.545594, "alt_m": 488.0}

coord = st.floats(-40.0, 40.0, allow_nan=False).map(lambda v: round(v, 3))
alt = st.floats(0.5, 15.0).map(lambda v: round(v, 3))
speed = st.floats(0.1, 5.0).map(lambda v: round(v, 3))
yaw = st.floats(-360.0, 360.0).map(lambda v: round(v, 2))
hold = st.floats(0.0, 5.0).map(lambda v: round(v, 2))


def _pos(frame):
    if frame == "local_ned":
        return st.tuples(coord, coord, alt.map(lambda a: -a)).map(list)
    return st.tuples(coord, coord, alt).map(list)


def _opt(d, key, strat):
    return st.one_of(st.just(d), strat.map(lambda v: {**d, key: v}))


def _item(frame):
    p = _pos(frame)
    goto = p.map(lambda q: {"position": q}).flatmap(lambda d: _opt(d, "speed_m_s", speed))
    goto = goto.flatmap(lambda d: _opt(d, "yaw_deg", yaw)).flatmap(
        lambda d: _opt(d, "hold_s", hold)
    )
    step = p.map(lambda q: {"to": q}).flatmap(lambda d: _opt(d, "hold_s", hold))
    step = step.flatmap(lambda d: _opt(d, "yaw_deg", yaw))
    path = st.lists(p, min_size=1, max_size=5).map(lambda pts: {"points": pts})
    path = path.flatmap(lambda d: _opt(d, "speed_m_s", speed))
    return st.one_of(
        goto.map(lambda d: {"goto": d}),
        step.map(lambda d: {"step": d}),
        path.map(lambda d: {"path": d}),
        hold.map(lambda h: {"hover": {"duration_s": h}}),
    )


@st.composite
def missions(draw):
    frame = draw(st.sampled_from(["local_enu", "local_ned"]))
    items = [{"takeoff": {"altitude_m": draw(alt), "yaw_deg": draw(yaw)}}]
    items += draw(st.lists(_item(frame), min_size=0, max_size=6))
    items.append(draw(st.sampled_from(["land", "rtl"])))
    doc = {
        "version": 1,
        "name": "generated",
        "frame": frame,
        "home": HOME,
        "defaults": {"cruise_speed_m_s": draw(speed), "yaw_deg": draw(yaw)},
        "items": items,
    }
    return yaml.safe_dump(doc, sort_keys=False)


SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@SETTINGS
@given(missions(), st.lists(st.floats(0.0, 1.0), min_size=5, max_size=20))
def test_reference_is_finite_speed_limited_and_continuous(text, fractions):
    mission = load_mission_text(text, "gen.yaml")
    ref = MissionReference(mission)
    assert math.isfinite(ref.duration_s) and ref.duration_s >= 0.0
    step_times = [s.t0_s for s in ref.segments if s.t0_s == s.t1_s and isinstance(
        mission.items[s.item_index], Step)]  # fmt: skip
    vmax = mission.defaults.max_speed_m_s
    for f in fractions:
        t = f * (ref.duration_s + 2.0) - 1.0
        r = ref.sample(t)
        vals = (*r.pos_enu_m, *r.vel_enu_m_s, *r.acc_enu_m_s2, r.yaw_rad, r.yaw_rate_rad_s)
        assert all(math.isfinite(v) for v in vals)
        assert math.hypot(*r.vel_enu_m_s) <= vmax * (1 + 1e-9)
        assert r.pos_enu_m[2] >= -1e-9
        # position continuity: no jump over 2 ms except at a step (exact jump)
        if not any(abs(t - ts) < 2e-3 for ts in step_times):
            a, b = ref.sample(t - 1e-3), ref.sample(t + 1e-3)
            d = math.dist(a.pos_enu_m, b.pos_enu_m)
            assert d <= 2e-3 * vmax * (1 + 1e-6) + 1e-12, (t, d)


@SETTINGS
@given(missions())
def test_items_round_trip_every_frame_and_server_upload(text):
    mission = load_mission_text(text, "gen.yaml")
    items = mission_to_items(mission)
    assert [i.seq for i in items] == list(range(len(items)))
    assert sum(i.current for i in items) == 1
    for frame in ("global", "local_enu", "local_ned"):
        back = items_to_mission(items, mission.home, frame=frame)
        again = load_mission_text(mission_to_yaml(back), "again.yaml")
        assert items_equivalent(items, mission_to_items(again, home=mission.home)) == []
    s = MissionServer()
    out = s.handle(m.MAVLink_mission_count_message(1, 1, len(items), 0), 0.0, (255, 190))
    for it in items:
        assert out[0].get_type() == "MISSION_REQUEST_INT" and out[0].seq == it.seq
        out = s.handle(
            m.MAVLink_mission_item_int_message(
                1, 1, it.seq, it.frame, it.command, it.current, it.autocontinue, it.param1,
                it.param2, it.param3, it.param4, it.x, it.y, it.z, it.mission_type,
            ),
            0.01,
            (255, 190),
        )  # fmt: skip
    assert out[0].get_type() == "MISSION_ACK" and out[0].type == m.MAV_MISSION_ACCEPTED
    assert s.items == items
