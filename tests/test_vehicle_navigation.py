"""Mission DO_CHANGE_SPEED, PX4's RTL cone, ESTIMATOR_STATUS and the ``--home-*`` options
of the virtual Pixhawk (pure navigator / telemetry units, one in-memory mission flight)."""

from __future__ import annotations

import argparse
import math

import pytest
from pymavlink.dialects.v20 import common as M

from autopilot.types import QUAT_IDENTITY, ZERO3, VehicleState
from sitl_plant.vehicle import modes as md
from sitl_plant.vehicle import runner
from sitl_plant.vehicle.modes import FlightMode
from sitl_plant.vehicle.position import (
    DO_CHANGE_SPEED,
    FRAME_GLOBAL_RELATIVE_ALT_INT,
    FRAME_MISSION,
    NAV_WAYPOINT,
    GeoOrigin,
    Navigator,
    NavItem,
)
from sitl_plant.vehicle.telemetry import DEFAULT_RATES_HZ
from tests.test_vehicle_helpers import HOME, Flight, Gcs, make_vehicle, rest_feed

ORIGIN = GeoOrigin(*HOME)
PARAMS = {"MPC_XY_VEL_MAX": 12.0, "MPC_Z_VEL_MAX_UP": 3.0, "MPC_Z_VEL_MAX_DN": 1.5,
          "NAV_ACC_RAD": 2.0, "RTL_RETURN_ALT": 30.0, "RTL_CONE_ANG": 45}  # fmt: skip
DLAT_PER_M = 1e7 / 111_195


def _state(pos=(0.0, 0.0, 0.0)) -> VehicleState:
    return VehicleState(0.0, pos, ZERO3, QUAT_IDENTITY, ZERO3, ZERO3)


def _speed(seq, speed, kind=1.0) -> NavItem:
    return NavItem(seq, FRAME_MISSION, DO_CHANGE_SPEED, kind, speed, -1.0)


def _wp(seq, north_m, alt=3.0) -> NavItem:
    lat = HOME[0] * 1e7 + north_m * DLAT_PER_M
    return NavItem(seq, FRAME_GLOBAL_RELATIVE_ALT_INT, NAV_WAYPOINT, 0.0, 0.5, 0.0, math.nan,
                   lat, HOME[1] * 1e7, alt)  # fmt: skip


def _mission_step(nav: Navigator, pos=(0.0, 0.0, 3.0)):
    return nav.update(0.0, _state(pos), (0.0, 0.0, 0.0), PARAMS, False, ORIGIN, ORIGIN)


def test_do_change_speed_limits_the_following_legs_and_minus_one_restores_the_default():
    nav = Navigator()
    nav.set_mission([_speed(0, 2.0), _wp(1, 50.0), _speed(2, -1.0), _wp(3, 100.0),
                     _speed(4, 30.0), _wp(5, 150.0)])  # fmt: skip
    nav.enter(FlightMode.AUTO_MISSION, _state(), (0.0, 0.0, 0.0), PARAMS)
    out = _mission_step(nav)
    assert out.reached == (0,) and out.current_seq == 1
    assert out.setpoint.vel_xy_max == pytest.approx(2.0)
    assert out.setpoint.vel_up_max == 3.0 and out.setpoint.vel_down_max == 1.5
    out = _mission_step(nav, (0.0, 50.0, 3.0))  # reach seq 1 -> seq 2 (speed -1) -> 3
    out = _mission_step(nav, (0.0, 50.0, 3.0))
    assert out.current_seq == 3 and 2 in out.reached
    assert out.setpoint.vel_xy_max == 12.0  # default again
    _mission_step(nav, (0.0, 100.0, 3.0))
    out = _mission_step(nav, (0.0, 100.0, 3.0))
    assert out.current_seq == 5
    assert out.setpoint.vel_xy_max == 12.0  # capped at MPC_XY_VEL_MAX, as PX4 does


@pytest.mark.parametrize(
    ("kind", "key", "default"), [(0.0, "vel_xy_max", 12.0), (2.0, "vel_up_max", 3.0),
                                 (3.0, "vel_down_max", 1.5)],
)  # fmt: skip
def test_do_change_speed_types(kind, key, default):
    nav = Navigator()
    nav.set_mission([_speed(0, 0.8, kind), _wp(1, 50.0)])
    nav.enter(FlightMode.AUTO_MISSION, _state(), (0.0, 0.0, 0.0), PARAMS)
    sp = _mission_step(nav).setpoint
    assert getattr(sp, key) == pytest.approx(0.8)
    others = {"vel_xy_max", "vel_up_max", "vel_down_max"} - {key}
    assert all(getattr(sp, k) == PARAMS_DEFAULT[k] for k in others)
    nav.set_mission([_wp(0, 50.0)])  # a new mission starts at the default speeds
    nav.enter(FlightMode.AUTO_MISSION, _state(), (0.0, 0.0, 0.0), PARAMS)
    assert getattr(_mission_step(nav).setpoint, key) == default


PARAMS_DEFAULT = {"vel_xy_max": 12.0, "vel_up_max": 3.0, "vel_down_max": 1.5}


@pytest.mark.parametrize(
    ("dist_m", "z_m", "cone", "expect"),
    [
        (5.0, 1.0, 45, 5.0),  # inside the cone: climb only to dist / tan(45 deg)
        (5.0, 1.0, 0, 30.0),  # no cone: RTL_RETURN_ALT
        (50.0, 1.0, 45, 30.0),  # far: capped at RTL_RETURN_ALT
        (5.0, 8.0, 45, 8.0),  # above the cone: never descends
        (1.0, 1.0, 45, 1.0),  # within NAV_ACC_RAD: no climb
    ],
)
def test_rtl_return_altitude_follows_px4_cone(dist_m, z_m, cone, expect):
    nav = Navigator()
    st = _state((dist_m, 0.0, z_m))
    nav.enter(FlightMode.AUTO_RTL, st, (0.0, 0.0, 0.0), PARAMS)
    out = nav.update(0.0, st, (0.0, 0.0, 0.0), {**PARAMS, "RTL_CONE_ANG": cone}, False)
    assert out.setpoint.pos_enu_m[2] == pytest.approx(expect, abs=1e-9)


def test_estimator_status_at_1hz_with_px4_flags_and_accuracy():
    assert DEFAULT_RATES_HZ[M.MAVLINK_MSG_ID_ESTIMATOR_STATUS] == 1.0
    vp = make_vehicle()  # honest estimator, fed a vehicle at rest
    gcs = Gcs(vp)
    rest_feed(vp, 4000, 50)
    first = [m for m in gcs.poll() if m.get_type() == "ESTIMATOR_STATUS"]
    assert len(first) == 1 and first[0].flags & M.ESTIMATOR_POS_HORIZ_ABS == 0
    rest_feed(vp, 4000 + 50 * 4000, 3000)  # 12 s of sim time
    st = [m for m in gcs.poll() if m.get_type() == "ESTIMATOR_STATUS"]
    assert len(st) == 12
    assert vp.position_valid and st[-1].flags == 831  # as PX4 v1.14.3 in the reference log
    assert 0.0 < st[-1].pos_horiz_accuracy < 2.0 and 0.0 < st[-1].pos_vert_accuracy < 5.0
    assert st[-1].time_usec == pytest.approx(4000 + 3049 * 4000, abs=1e6)


def _args(argv):
    p = argparse.ArgumentParser()
    runner.add_arguments(p)
    return p.parse_args(argv)


def test_home_options_set_the_local_origin_and_bad_values_are_refused():
    vp = runner.build_vehicle(_args(["--home-lat", "10.5", "--home-lon", "-20.25",
                                     "--home-alt", "100", "--no-gcs"]))  # fmt: skip
    assert (vp.origin.lat_deg, vp.origin.lon_deg, vp.origin.alt_m) == (10.5, -20.25, 100.0)
    assert vp.estimator._cfg.home_lat_deg == 10.5  # noqa: SLF001 - the estimator's origin
    assert runner.build_vehicle(_args([])).cfg.home == runner.DEFAULT_HOME
    with pytest.raises(ValueError, match="--home-lat"):
        runner.build_vehicle(_args(["--home-lat", "nan"]))
    assert runner.run_vehicle(_args(["--home-lon", "200"]), None) == 2  # before binding


@pytest.mark.slow
def test_mission_do_change_speed_is_flown():
    """A 1 m/s DO_CHANGE_SPEED ahead of a 12 m leg: the vehicle cruises at ~1 m/s."""
    vp = make_vehicle(ground_truth=True)
    f = Flight(vp)
    gcs = Gcs(vp)
    assert f.run_until(lambda f: vp.position_valid and vp.home_enu is not None, 5.0)
    lat0, lon0 = round(HOME[0] * 1e7), round(HOME[1] * 1e7)

    def item(seq, cmd, frame, p1=0.0, p2=0.0, lat=0, lon=0, alt=0.0):
        return gcs.mav.mission_item_int_encode(
            1, 1, seq, frame, cmd, int(seq == 0), 1, p1, p2, -1.0, math.nan, lat, lon, alt, 0
        )

    rel = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    items = [
        item(0, M.MAV_CMD_NAV_TAKEOFF, rel, lat=lat0, lon=lon0, alt=2.0),
        item(1, M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_FRAME_MISSION, 1.0, 1.0),
        item(2, M.MAV_CMD_NAV_WAYPOINT, rel, 0.0, 0.5, lat0 + round(12 * DLAT_PER_M), lon0, 2.0),
    ]
    gcs.send(gcs.mav.mission_count_encode(1, 1, len(items), 0))
    out = []
    for it in items:
        out = gcs.send(it)
    assert [m for m in out if m.get_type() == "MISSION_ACK"][-1].type == 0
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == md.ACCEPTED
    assert gcs.command(M.MAV_CMD_MISSION_START, 0, 0).result == md.ACCEPTED
    assert f.run_until(lambda f: vp.mission.current_seq == 2, 15.0)
    speeds = []
    f.hooks.append(lambda f: speeds.append(math.hypot(*f.truth.vel_enu_m_s[:2])))
    f.run_until(lambda f: f.truth.pos_enu_m[1] > 6.0, 20.0)
    assert f.truth.pos_enu_m[1] > 6.0
    cruise = speeds[len(speeds) // 2 :]
    assert 0.8 < sum(cruise) / len(cruise) < 1.15 and max(speeds) < 1.3
    gcs.poll()
    assert 1 in [m.seq for m in gcs.received if m.get_type() == "MISSION_ITEM_REACHED"]


def test_plant_config_overrides_reach_the_vehicle():
    """``sitl-plant run --set`` hands its overrides over as ``args.set``: a heavier airframe
    gives a higher MPC_THR_HOVER; a bad key is refused with its name (exit status 2)."""
    base = runner.build_vehicle(_args([])).params["MPC_THR_HOVER"]
    heavy = _args([])
    heavy.set = ["airframe.mass_kg=1.5"]
    assert runner.build_vehicle(heavy).params["MPC_THR_HOVER"] > base + 0.05
    assert runner.READS_CONFIG_OVERRIDES
    bad = _args([])
    bad.set = ["airframe.no_such_key=1"]
    with pytest.raises(ValueError, match="no_such_key"):
        runner.build_vehicle(bad)
    assert runner.run_vehicle(bad, None) == 2


def test_do_change_speed_command_sets_the_mission_speed_or_is_denied():
    vp = make_vehicle(ground_truth=True)
    gcs = Gcs(vp)
    rest_feed(vp, 4000, 10)
    cmd = M.MAV_CMD_DO_CHANGE_SPEED
    assert gcs.command(cmd, 1, 2.5, -1).result == md.ACCEPTED
    assert vp.navigator.speed_xy_m_s == 2.5
    assert gcs.command(cmd, 2, 1.0, -1).result == md.ACCEPTED
    assert vp.navigator.speed_up_m_s == 1.0
    assert gcs.command(cmd, 1, -1, -1).result == md.ACCEPTED  # back to the default
    assert vp.navigator.speed_xy_m_s is None
    assert gcs.command(cmd, 1, math.nan, -1).result == md.DENIED
    assert gcs.command(cmd, 7, 2.0, -1).result == md.DENIED
    assert vp.navigator.speed_xy_m_s is None and vp.navigator.speed_up_m_s == 1.0
