"""SE(3) geometric baseline (Lee et al. 2010): unit checks and one closed loop."""

from __future__ import annotations

import dataclasses
import math

import pytest

from autopilot.control.se3 import (
    Se3Attitude,
    Se3Gains,
    Se3Position,
    attitude_error,
    build_se3,
    desired_rotation,
    gains_from_extra,
)
from autopilot.frames import euler_zyx_to_rotation, quat_from_euler_zyx
from autopilot.types import AttitudeCommand, Reference, VehicleState


def _state(pos=(0.0, 0.0, 2.0), vel=(0.0, 0.0, 0.0), euler=(0.0, 0.0, 0.0), rate=(0.0, 0.0, 0.0)):
    return VehicleState(0.0, pos, vel, quat_from_euler_zyx(*euler), rate, euler)


def test_zero_error_gives_hover_thrust_and_zero_torque(quad_config):
    # GIVEN the vehicle level and at rest exactly on the reference
    ctrl = build_se3(quad_config)
    st = _state()
    out = ctrl.update(0.0, st, Reference(0.0, (0.0, 0.0, 2.0)))
    # THEN thrust = m g and every torque is zero
    af = quad_config.airframe
    assert out.torque.valid
    assert out.torque.thrust_n == pytest.approx(af.mass_kg * af.gravity_m_s2, rel=1e-12)
    assert out.torque.torque_flu_n_m == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    assert out.attitude.euler_rad == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)


@pytest.mark.parametrize("phi", [0.1, -0.3, 0.7])
def test_attitude_error_hand_checked_roll(phi):
    # R = Rx(phi), R_d = I: R_d^T R - R^T R_d = Rx(phi) - Rx(-phi), whose (2,1) entry is
    # 2 sin(phi), so e_R = 1/2 vee(.) = (sin phi, 0, 0).
    r = euler_zyx_to_rotation(phi, 0.0, 0.0)
    eye = euler_zyx_to_rotation(0.0, 0.0, 0.0)
    assert attitude_error(eye, r) == pytest.approx((math.sin(phi), 0.0, 0.0), abs=1e-12)
    # and antisymmetric in its arguments
    assert attitude_error(r, eye) == pytest.approx((-math.sin(phi), 0.0, 0.0), abs=1e-12)


def test_attitude_error_hand_checked_yaw_and_zero():
    psi = 0.4
    r = euler_zyx_to_rotation(0.0, 0.0, psi)
    eye = euler_zyx_to_rotation(0.0, 0.0, 0.0)
    assert attitude_error(eye, r) == pytest.approx((0.0, 0.0, math.sin(psi)), abs=1e-12)
    rr = euler_zyx_to_rotation(0.2, -0.3, 1.1)
    assert attitude_error(rr, rr) == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)


def test_desired_rotation_columns():
    # vertical force with heading psi: b3 = e3, b1 = (cos psi, sin psi, 0)
    psi = 0.7
    b1, b2, b3 = desired_rotation((0.0, 0.0, 10.0), psi)
    assert b3 == pytest.approx((0.0, 0.0, 1.0))
    assert b1 == pytest.approx((math.cos(psi), math.sin(psi), 0.0))
    assert b2 == pytest.approx((-math.sin(psi), math.cos(psi), 0.0))
    assert desired_rotation((0.0, 0.0, 0.0), 0.0) is None


def test_position_error_tilts_towards_the_target(quad_config):
    # target east (+x) of the vehicle: positive pitch (moves +x, eq. 2.31), no roll
    pos = Se3Position(quad_config, Se3Gains())
    cmd = pos.update(0.0, _state(), Reference(0.0, (1.0, 0.0, 2.0)))
    assert cmd.euler_rad[1] > 0.05
    assert cmd.euler_rad[0] == pytest.approx(0.0, abs=1e-12)
    # target north (+y): positive y needs negative roll
    cmd = pos.update(0.0, _state(), Reference(0.0, (0.0, 1.0, 2.0)))
    assert cmd.euler_rad[0] < -0.05


def test_tilt_limit_and_thrust_limit(quad_config):
    gains = Se3Gains(tilt_max_deg=10.0)
    pos = Se3Position(quad_config, gains)
    cmd = pos.update(0.0, _state(), Reference(0.0, (50.0, -50.0, 80.0)))
    assert abs(cmd.euler_rad[0]) <= math.radians(10.0) + 1e-12
    assert abs(cmd.euler_rad[1]) <= math.radians(10.0) + 1e-12
    assert cmd.thrust_n <= quad_config.airframe.max_thrust_n + 1e-9


def test_attitude_torque_signs_and_gyroscopic_term(quad_config):
    att = Se3Attitude(quad_config, Se3Gains())
    # rolled right of a level command: negative roll torque
    tq = att.update(0.0, _state(euler=(0.2, 0.0, 0.0)), AttitudeCommand(10.0, (0.0, 0.0, 0.0)))
    assert tq.torque_flu_n_m[0] < 0.0
    assert tq.thrust_n == 10.0
    # on the reference but spinning: the torque contains W x J W (Lee eq. 13)
    w = (1.0, 2.0, 0.0)
    tq = att.update(0.0, _state(rate=w), AttitudeCommand(10.0, (0.0, 0.0, 0.0)))
    j = quad_config.airframe.inertia_kg_m2
    kw = Se3Gains().kw_rp
    gyro_z = w[0] * j[1] * w[1] - w[1] * j[0] * w[0]  # (W x J W)_z
    assert tq.torque_flu_n_m[0] == pytest.approx(-j[0] * kw * w[0], rel=1e-9)
    assert tq.torque_flu_n_m[2] == pytest.approx(gyro_z, abs=1e-12)


def test_non_finite_input_is_invalid(quad_config):
    ctrl = build_se3(quad_config)
    out = ctrl.update(0.0, _state(pos=(math.nan, 0.0, 2.0)), Reference(0.0, (0.0, 0.0, 2.0)))
    assert not out.attitude.valid
    assert not out.torque.valid


def test_gains_validation_names_the_key(quad_config):
    bad = dataclasses.replace(quad_config, extra_gains={"se3": {"kp_xyz": 1.0}})
    with pytest.raises(ValueError, match=r"extra_gains\.se3\.kp_xyz"):
        build_se3(bad)
    bad = dataclasses.replace(quad_config, extra_gains={"se3": {"kp_xy": -1.0}})
    with pytest.raises(ValueError, match=r"extra_gains\.se3\.kp_xy: must be > 0"):
        build_se3(bad)
    bad = dataclasses.replace(quad_config, extra_gains={"se3": {"kd_z": math.inf}})
    with pytest.raises(ValueError, match=r"extra_gains\.se3\.kd_z: must be finite"):
        build_se3(bad)
    ok = gains_from_extra(quad_config, "se3", Se3Gains)
    assert ok.kp_xy == quad_config.extra_gains["se3"]["kp_xy"]


@pytest.mark.slow
def test_se3_step_closed_loop(quad_config):
    # the product-loop baseline (PX4 owns the attitude; --loop px4, ideal sensors): the
    # bands are the measured figures (8.04 / 7.99 / 6.63 s within 0.02 m, 5.1 / 5.0 / 1.9 %
    # overshoot on the raw step) plus a margin; the integral removes the +20 % mass error
    from sitl_plant.scenario import load_scenario
    from sitl_plant.simulate import simulate

    res = simulate(load_scenario("step"), quad_config, "se3", loop="px4")
    assert res.status == "ok"
    ax = res.metrics.axes
    assert ax["x"].reach_s <= 8.8 and ax["y"].reach_s <= 8.8 and ax["z"].reach_s <= 7.4
    assert ax["x"].overshoot_pct < 6.1 and ax["y"].overshoot_pct < 6.1
    assert ax["z"].overshoot_pct < 2.7
    for a in "xyz":
        assert ax[a].sse_m < 0.005
    heavy = simulate(load_scenario("step-mass120"), quad_config, "se3", loop="px4")
    assert heavy.metrics.axes["z"].sse_m < 0.005  # Lee's law alone: 0.30 m low
    # the tilt budget: never beyond the link's clamp (12 deg per angle)
    assert abs(res.log.att_ref_rad[:, :2]).max() < math.radians(12.0)


def test_se3_integral_and_tilt_cone(quad_config):
    g = gains_from_extra(quad_config, "se3", Se3Gains)
    pos = Se3Position(quad_config, g)
    st = VehicleState(0.0, (0.0, 0.0, 1.9), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0),
                      (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))  # fmt: skip
    ref = Reference(0.0, (0.0, 0.0, 2.0))
    for k in range(101):
        out = pos.update(k * 0.01, st, ref)
    # 10 cm low (inside the band) for 1 s: int e = -0.1 m s, F_z = m (kp 0.1 + ki 0.1 + g)
    m, gm = quad_config.airframe.mass_kg, quad_config.airframe.gravity_m_s2
    assert pos._int[2] == pytest.approx(-0.1, rel=1e-9)
    assert out.thrust_n == pytest.approx(m * (g.kp_z * 0.1 + g.ki_z * 0.1 + gm), rel=1e-9)
    # far away on x and y: the force is put into the cone, the integral holds
    far = Se3Position(quad_config, g)
    out = far.update(0.0, st, Reference(0.0, (5.0, 5.0, 1.9)))
    out = far.update(0.01, st, Reference(0.01, (5.0, 5.0, 1.9)))
    phi, theta, _ = out.euler_rad
    tilt = math.degrees(math.acos(math.cos(phi) * math.cos(theta)))
    assert tilt == pytest.approx(quad_config.limits.tilt_max_deg - g.tilt_margin_deg, abs=1e-6)
    assert far._int == [0.0, 0.0, 0.0]


def test_attitude_feed_forward_matches_lee_eq13_in_numpy(quad_config):
    # independent evaluation of Lee eq. 10 and 13 with numpy matrices
    import numpy as np

    from autopilot.frames import body_rates_from_euler_rates, quat_to_rotation

    g = Se3Gains()
    att = Se3Attitude(quad_config, g)
    euler = (0.1, -0.2, 0.5)
    euler_d = (0.05, 0.1, 0.3)
    rate_d, acc_d = (0.2, -0.1, 0.4), (1.0, 0.5, -0.3)
    w = np.array([0.3, -0.2, 0.1])
    st = _state(euler=euler, rate=tuple(w))
    tq = att.update(0.0, st, AttitudeCommand(9.0, euler_d, rate_d, acc_d))
    r = np.array(quat_to_rotation(st.q_flu_to_enu))
    rd = np.array(euler_zyx_to_rotation(*euler_d))
    j = np.diag(quad_config.airframe.inertia_kg_m2)
    kr = j @ np.diag([g.kr_rp, g.kr_rp, g.kr_yaw])
    kw = j @ np.diag([g.kw_rp, g.kw_rp, g.kw_yaw])
    wd = np.array(body_rates_from_euler_rates(euler_d, rate_d))
    wdd = np.array(body_rates_from_euler_rates(euler_d, acc_d))
    s = rd.T @ r - r.T @ rd
    e_r = 0.5 * np.array([s[2, 1], s[0, 2], s[1, 0]])
    e_w = w - r.T @ rd @ wd
    q = r.T @ rd
    m = -kr @ e_r - kw @ e_w + np.cross(w, j @ w) - j @ (np.cross(w, q @ wd) - q @ wdd)
    assert tq.torque_flu_n_m == pytest.approx(tuple(m), rel=1e-9, abs=1e-12)
