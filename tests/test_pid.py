"""Cascaded PID baseline: zero error, signs, conditional integration, anti-wind-up."""

from __future__ import annotations

import math

import pytest

from autopilot.control.pid import PidAttitudeController, PidPositionController, build_pid
from autopilot.frames import quat_from_euler_zyx
from autopilot.types import AttitudeCommand, Reference, VehicleState


def state(pos=(0.0, 0.0, 2.0), vel=(0.0, 0.0, 0.0), euler=(0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0)):
    return VehicleState(0.0, pos, vel, quat_from_euler_zyx(*euler), rates, euler)


def test_zero_error_gives_weight_and_no_torque(quad_config):
    ctrl = build_pid(quad_config)
    for k in range(10):
        out = ctrl.update(k * 0.001, state(), Reference(0.0, (0.0, 0.0, 2.0)))
    assert out.torque.thrust_n == pytest.approx(quad_config.airframe.weight_n, rel=1e-12)
    assert out.torque.torque_flu_n_m == (0.0, 0.0, 0.0)


def test_position_law_and_signs(quad_config):
    pos = PidPositionController(quad_config)
    att = pos.update(0.0, state(), Reference(0.0, (0.5, -0.5, 2.0)))
    kp = quad_config.pid.pos_kp
    g = quad_config.airframe.gravity_m_s2
    assert att.euler_rad[1] == pytest.approx(math.atan(kp[0] * 0.5 / g))  # +x -> +pitch
    assert att.euler_rad[0] > 0.0  # -y -> +roll
    assert att.euler_rate_rad_s == (0.0, 0.0, 0.0)  # no feed-forward


def test_integrates_only_when_quasi_steady(quad_config):
    pos = PidPositionController(quad_config)
    ref = Reference(0.0, (0.3, 0.0, 2.0))
    for k in range(101):  # 1 s at rest with a 0.3 m error
        pos.update(k * 0.01, state(), ref)
    assert pos.integral[0] == pytest.approx(0.3, rel=1e-9)
    moving = state(vel=(1.0, 0.0, 0.0))
    before = pos.integral[0]
    for k in range(101, 200):
        pos.update(k * 0.01, moving, ref)
    assert pos.integral[0] == before  # gate: |e'| too large -> frozen


def test_integrator_clamp_and_tilt_freeze(quad_config):
    pos = PidPositionController(quad_config)
    far = Reference(0.0, (50.0, 0.0, 2.0))  # saturates the tilt limit
    for k in range(500):
        att = pos.update(k * 0.01, state(), far)
    assert att.euler_rad[1] == pytest.approx(math.radians(12.0))
    assert pos.integral[0] == pytest.approx(0.0, abs=1e-9)  # frozen while saturated
    up = Reference(0.0, (0.0, 0.0, 2.5))
    for k in range(5000):
        pos.update(k * 0.01, state(), up)
    assert pos.integral[2] == pytest.approx(quad_config.pid.pos_i_limit[2])


def test_attitude_pid(quad_config):
    att = PidAttitudeController(quad_config)
    out = att.update(0.0, state(rates=(0.2, 0.0, 0.0)), AttitudeCommand(9.0, (0.1, 0.0, 0.0)))
    p = quad_config.pid
    ix = quad_config.airframe.inertia_kg_m2[0]
    assert out.torque_flu_n_m[0] == pytest.approx(ix * (p.att_kp[0] * 0.1 - p.att_kd[0] * 0.2))
    assert out.thrust_n == 9.0


def test_non_finite_refused(quad_config):
    out = build_pid(quad_config).update(0.0, state(vel=(math.inf, 0, 0)), Reference(0.0, (0, 0, 2)))
    assert not out.torque.valid


def test_recovers_after_a_non_finite_sample(quad_config):
    ctrl = build_pid(quad_config)
    ref = Reference(0.0, (0.0, 0.0, 2.5))
    for k in range(50):
        ctrl.update(k * 0.01, state(), ref)
    bad = ctrl.update(0.5, state(pos=(0.0, math.nan, 2.0)), ref)
    assert not bad.attitude.valid and not bad.torque.valid
    assert all(math.isfinite(i) for i in ctrl.position.integral)
    good = ctrl.update(0.51, state(), ref)
    assert good.torque.valid and math.isfinite(good.torque.thrust_n)
    nan_att = ctrl.attitude.update(0.52, state(), AttitudeCommand(math.nan, (0.0, 0.0, 0.0)))
    assert not nan_att.valid and nan_att.thrust_n == 0.0
