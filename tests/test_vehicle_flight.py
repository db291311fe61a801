"""Closed loop in process: engineer D's HIL plant (real physics and sensors, lockstep)
linked to the virtual Pixhawk by the encoded HIL bytes; a pymavlink client in memory.

Covers OFFBOARD climb, the offboard-loss failsafe timing in sim time, the thrust
mapping (hover at MPC_THR_HOVER), the AUTO modes (takeoff, loiter, land with
auto-disarm, RTL), a mission with MISSION_CURRENT / MISSION_ITEM_REACHED, the thesis
SMC attitude loop and the honest estimator.
"""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as M

from autopilot.frames import q_flu_enu_to_frd_ned, quat_from_euler_zyx
from sitl_plant.vehicle import modes as md
from tests.test_vehicle_helpers import Flight, Gcs, make_vehicle, streamer

pytestmark = pytest.mark.slow

ARM = M.MAV_CMD_COMPONENT_ARM_DISARM
SET_MODE = M.MAV_CMD_DO_SET_MODE


def _boot(sensors="ideal", **kw):
    vp = make_vehicle(**kw)
    f = Flight(vp, sensors=sensors)
    gcs = Gcs(vp)
    assert f.run_until(lambda f: vp.position_valid and vp.home_enu is not None, 15.0)
    return vp, f, gcs


def _offboard_takeoff(vp, f, gcs, thrust):
    schedule = {"u": thrust}
    f.hooks.append(streamer(gcs, lambda t: schedule["u"]))
    f.run_until(None, 0.5)
    assert gcs.command(SET_MODE, 1, 6, 0).result == md.ACCEPTED
    assert gcs.command(ARM, 1).result == md.ACCEPTED
    return schedule


def test_offboard_climb_failsafe_within_loss_timeout_then_land_and_disarm():
    vp, f, gcs = _boot(ground_truth=True)
    hover = vp.params["MPC_THR_HOVER"]
    sched = _offboard_takeoff(vp, f, gcs, hover + 0.08)
    z0 = f.truth.pos_enu_m[2]
    f.run_until(None, 2.0)
    assert f.truth.pos_enu_m[2] - z0 > 1.0  # climbs
    assert vp.commander.mode.custom_mode == 393216
    # stop streaming
    sched["u"] = None
    t_last = vp.offboard.last.t_s
    gcs.poll()
    assert f.run_until(lambda f: vp.commander.failsafe, 3.0)
    t_fs = f.t
    loss_t = vp.params["COM_OF_LOSS_T"]
    assert loss_t < t_fs - t_last <= loss_t + 0.2
    f.run_until(None, 1.1)
    msgs = gcs.poll()
    hb = [m for m in msgs if m.get_type() == "HEARTBEAT"][-1]
    assert (hb.custom_mode, hb.base_mode, hb.system_status) == (196608, 209, 5)
    assert "Failsafe activated" in [m.text for m in msgs if m.get_type() == "STATUSTEXT"]
    # POSCTL holds: the climb stops
    f.run_until(None, 4.0)
    assert abs(f.truth.vel_enu_m_s[2]) < 0.3
    # land: touches down and disarms by itself
    assert gcs.command(M.MAV_CMD_NAV_LAND).result == md.ACCEPTED
    assert f.run_until(lambda f: not vp.commander.armed, 40.0)
    assert f.truth.pos_enu_m[2] < 0.05
    texts = [m.text for m in gcs.poll() if m.get_type() == "STATUSTEXT"]
    assert "Disarmed by landing" in texts


def test_thrust_equal_to_mpc_thr_hover_hovers_level():
    vp, f, gcs = _boot(ground_truth=True)
    hover = vp.params["MPC_THR_HOVER"]
    sched = _offboard_takeoff(vp, f, gcs, hover + 0.08)
    f.run_until(None, 1.5)  # climb clear of the ground
    sched["u"] = hover
    f.run_until(None, 0.5)  # rotor lag settles
    v0, t0 = f.truth.vel_enu_m_s[2], f.t
    f.run_until(None, 5.0)
    mean_acc = (f.truth.vel_enu_m_s[2] - v0) / (f.t - t0)
    assert abs(mean_acc) < 0.05
    assert f.truth.pos_enu_m[2] > 0.5


def test_thrust_above_and_below_hover_accelerate_the_right_way():
    # GIVEN the same flight at hover +- 0.03 THEN the mean vertical acceleration has the sign
    accs = []
    for du in (+0.03, -0.03):
        vp, f, gcs = _boot(ground_truth=True)
        hover = vp.params["MPC_THR_HOVER"]
        sched = _offboard_takeoff(vp, f, gcs, hover + 0.1)
        f.run_until(None, 1.5)
        sched["u"] = hover + du
        f.run_until(None, 0.3)
        v0, t0 = f.truth.vel_enu_m_s[2], f.t
        f.run_until(None, 1.0)
        accs.append((f.truth.vel_enu_m_s[2] - v0) / (f.t - t0))
    assert accs[0] > 0.3 and accs[1] < -0.3


def test_auto_takeoff_loiter_rtl_land_disarm():
    vp, f, gcs = _boot(ground_truth=True)
    gcs.send(gcs.mav.param_set_encode(1, 1, b"MIS_TAKEOFF_ALT", 3.0, 9))
    gcs.send(gcs.mav.param_set_encode(1, 1, b"RTL_RETURN_ALT", 4.0, 9))
    assert gcs.command(ARM, 1).result == md.ACCEPTED
    assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan,
                       math.nan).result == md.ACCEPTED  # fmt: skip
    assert f.run_until(lambda f: vp.commander.mode is md.FlightMode.AUTO_LOITER, 15.0)
    f.run_until(None, 3.0)
    # as PX4: take-off is done within NAV_MC_ALT_RAD (0.8 m) below the target, then
    # AUTO.LOITER holds where it is (PX4 v1.14.3 SIH: 1.85 m for MIS_TAKEOFF_ALT 2.5)
    assert 3.0 - 0.9 <= f.truth.pos_enu_m[2] <= 3.0
    landed = [m for m in gcs.poll() if m.get_type() == "EXTENDED_SYS_STATE"][-1]
    assert landed.landed_state == M.MAV_LANDED_STATE_IN_AIR
    # drift ~5 m away in OFFBOARD (tilted setpoints), then RTL: climb to 4 m, return, land
    hover = vp.params["MPC_THR_HOVER"]
    q_tilt = q_flu_enu_to_frd_ned(quat_from_euler_zyx(0.0, math.radians(8.0), 0.0))
    tilt = {"on": True}

    def tilted(f):
        if tilt["on"] and round(f.t * 250) % 5 == 0:
            gcs.setpoint(hover / math.cos(math.radians(8.0)), q=q_tilt)

    f.hooks.append(tilted)
    f.run_until(None, 0.3)
    assert gcs.command(SET_MODE, 1, 6, 0).result == md.ACCEPTED
    assert f.run_until(lambda f: math.hypot(*f.truth.pos_enu_m[:2]) > 5.0, 10.0)
    assert gcs.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH).result == md.ACCEPTED
    tilt["on"] = False
    assert f.run_until(lambda f: f.truth.pos_enu_m[2] > 3.7, 10.0)
    assert f.run_until(lambda f: not vp.commander.armed, 40.0)
    assert f.truth.pos_enu_m[2] < 0.05
    assert math.hypot(*f.truth.pos_enu_m[:2]) < 0.5


def test_mission_flight_reports_progress_and_lands():
    vp, f, gcs = _boot(ground_truth=True)
    lat0, lon0 = 473977420, 85455940
    dlat = round(4.0 / 111_195 * 1e7)  # 4 m north
    dlon = round(dlat / math.cos(math.radians(47.397742)))  # 4 m east

    def item(seq, cmd, lat=0, lon=0, alt=0.0, frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
        return gcs.mav.mission_item_int_encode(1, 1, seq, frame, cmd, int(seq == 0), 1,
                                               0, 0.5, 0, math.nan, lat, lon, alt, 0)  # fmt: skip

    items = [
        item(0, M.MAV_CMD_NAV_TAKEOFF, lat0, lon0, 2.5),
        item(1, M.MAV_CMD_NAV_WAYPOINT, lat0 + dlat, lon0, 2.5),
        item(2, M.MAV_CMD_NAV_WAYPOINT, lat0 + dlat, lon0 + dlon, 3.0),
        item(3, M.MAV_CMD_NAV_LAND, lat0 + dlat, lon0 + dlon, 0.0),
    ]
    out = gcs.send(gcs.mav.mission_count_encode(1, 1, len(items), 0))
    for it in items:
        out = gcs.send(it)
    assert [m for m in out if m.get_type() == "MISSION_ACK"][-1].type == 0
    gcs.send(gcs.mav.param_set_encode(1, 1, b"NAV_ACC_RAD", 0.5, 9))
    assert gcs.command(ARM, 1).result == md.ACCEPTED
    assert gcs.command(M.MAV_CMD_MISSION_START, 0, 0).result == md.ACCEPTED
    assert vp.commander.mode.custom_mode == 67371008
    gcs.poll()
    assert f.run_until(lambda f: not vp.commander.armed, 60.0)
    gcs.poll()
    msgs = gcs.received
    reached = [m.seq for m in msgs if m.get_type() == "MISSION_ITEM_REACHED"]
    assert reached == [0, 1, 2, 3]  # each once, in order
    current = [m.seq for m in msgs if m.get_type() == "MISSION_CURRENT"]
    assert set(current) >= {1, 2, 3}
    e, n, u = f.truth.pos_enu_m
    assert (e, n) == pytest.approx((4.0, 4.0), abs=0.6) and u < 0.05


def test_thesis_smc_attitude_loop_flies_offboard():
    vp, f, gcs = _boot(ground_truth=True, attitude_loop="smc")
    hover = vp.params["MPC_THR_HOVER"]
    _offboard_takeoff(vp, f, gcs, hover + 0.05)
    f.run_until(None, 3.0)
    assert f.truth.pos_enu_m[2] > 1.0
    w, x, y, z = f.truth.q_flu_to_enu
    tilt = math.degrees(2 * math.asin(min(1.0, math.hypot(x, y))))
    assert tilt < 3.0


def test_honest_estimator_flies_offboard_with_default_noise():
    vp, f, gcs = _boot(sensors="default")
    assert vp.estimator is not None
    hover = vp.params["MPC_THR_HOVER"]
    sched = _offboard_takeoff(vp, f, gcs, hover + 0.06)
    f.run_until(None, 2.0)
    sched["u"] = hover
    err = []

    def track(f):
        err.append(math.dist(vp.state.pos_enu_m, f.truth.pos_enu_m))

    f.hooks.append(track)
    f.run_until(None, 3.0)
    assert f.truth.pos_enu_m[2] > 1.0
    assert max(err) < 0.5


def test_honest_estimator_within_0p3_m_and_1_deg_over_a_60_s_flight():
    # GIVEN the default sensor noise and the honest estimator (no truth)
    vp, f, gcs = _boot(sensors="default")
    gcs.send(gcs.mav.param_set_encode(1, 1, b"MIS_TAKEOFF_ALT", 5.0, 9))
    pos_err, att_err = [], []

    def track(f):
        pos_err.append(math.dist(vp.state.pos_enu_m, f.truth.pos_enu_m))
        dot = abs(sum(a * b for a, b in zip(vp.state.q_flu_to_enu, f.truth.q_flu_to_enu,
                                            strict=True)))  # fmt: skip
        att_err.append(math.degrees(2.0 * math.acos(min(1.0, dot))))

    # WHEN it takes off, loiters, then flies 20 s of rolling/pitching OFFBOARD setpoints
    assert gcs.command(ARM, 1).result == md.ACCEPTED
    assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, *[math.nan] * 4).result == 0
    f.hooks.append(track)
    f.run_until(None, 38.0)
    hover = vp.params["MPC_THR_HOVER"]

    def wobble(f):
        if round(f.t * 250) % 5 == 0:
            phi = math.radians(6.0) * math.sin(1.3 * f.t)
            theta = math.radians(6.0) * math.cos(0.9 * f.t)
            q = q_flu_enu_to_frd_ned(quat_from_euler_zyx(phi, theta, 0.0))
            gcs.setpoint(hover / (math.cos(phi) * math.cos(theta)), q=q)

    f.hooks.append(wobble)
    f.run_until(None, 0.3)
    assert gcs.command(SET_MODE, 1, 6, 0).result == md.ACCEPTED
    f.run_until(None, 21.7)
    # THEN the estimate stays within 0.3 m and 1 deg of the truth for the whole 60 s
    assert len(pos_err) >= 14_900
    assert max(pos_err) < 0.3
    assert max(att_err) < 1.0
    assert f.truth.pos_enu_m[2] > 2.0  # still flying
