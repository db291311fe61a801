"""PX4 v1.14 AttitudeControl model against hand-computed rates."""

import math

import pytest

from autopilot.frames import quat_mul as q_mul
from sitl_plant.px4_model import AttitudeControl, InnerLoopParams
from sitl_plant.px4_model.attitude_control import dcm_z, quat_between

I = (1.0, 0.0, 0.0, 0.0)


def q_axis(axis, angle):
    s = math.sin(angle / 2)
    return (math.cos(angle / 2), axis[0] * s, axis[1] * s, axis[2] * s)


def test_roll_error():
    rate = AttitudeControl(InnerLoopParams()).update(I, q_axis((1, 0, 0), 0.1))
    assert rate == pytest.approx((2 * math.sin(0.05) * 6.5, 0.0, 0.0), abs=1e-12)


def test_pitch_error_uses_pitch_gain():
    rate = AttitudeControl(InnerLoopParams(mc_pitch_p=4.0)).update(I, q_axis((0, 1, 0), -0.1))
    assert rate == pytest.approx((0.0, -2 * math.sin(0.05) * 4.0, 0.0), abs=1e-12)


def test_yaw_error_is_weighted_and_gain_compensated():
    # yaw 0.2 rad, weight 0.4: the error is scaled to 0.08 rad and the gain to 2.8 / 0.4
    rate = AttitudeControl(InnerLoopParams()).update(I, q_axis((0, 0, 1), 0.2))
    assert rate[2] == pytest.approx(2 * math.sin(0.04) * 2.8 / 0.4, rel=1e-12)
    assert rate[:2] == pytest.approx((0.0, 0.0), abs=1e-12)


def test_yaw_weight_one_gives_full_yaw():
    rate = AttitudeControl(InnerLoopParams(mc_yaw_weight=1.0)).update(I, q_axis((0, 0, 1), 0.2))
    assert rate[2] == pytest.approx(2 * math.sin(0.1) * 2.8)


def test_rate_limits():
    p = InnerLoopParams(mc_rollrate_max_deg=100.0)
    rate = AttitudeControl(p).update(I, q_axis((1, 0, 0), 1.5))
    assert rate[0] == pytest.approx(math.radians(100.0))


def test_yaw_rate_feedforward_through_world_z():
    # body rolled 90 deg: world z lies along body y, so a yaw-rate FF is a body y rate
    q = q_axis((1, 0, 0), math.pi / 2)
    rate = AttitudeControl(InnerLoopParams()).update(q, q, 1.0)
    assert rate == pytest.approx((0.0, 1.0, 0.0), abs=1e-12)
    # NaN: no feed-forward
    assert AttitudeControl(InnerLoopParams()).update(I, I, math.nan) == (0.0, 0.0, 0.0)


def test_tilt_first_then_yaw():
    # q_sp = Rx(0.1) Rz(0.4): its tilt is the pure 0.1 rad roll (the reduced attitude,
    # corrected in full); the 0.4 rad heading is weighted to 0.16 rad. So
    # q_e = Rx(0.1) Rz(0.16) = (c1 c2, s1 c2, -s1 s2, c1 s2), half angles 0.05 and 0.08.
    q_sp = q_mul(q_axis((1, 0, 0), 0.1), q_axis((0, 0, 1), 0.4))
    rate = AttitudeControl(InnerLoopParams()).update(I, q_sp)
    c1, s1, c2, s2 = math.cos(0.05), math.sin(0.05), math.cos(0.08), math.sin(0.08)
    want = (2 * s1 * c2 * 6.5, -2 * s1 * s2 * 6.5, 2 * c1 * s2 * 2.8 / 0.4)
    assert rate == pytest.approx(want, rel=1e-9)


def test_helpers():
    assert dcm_z(I) == (0.0, 0.0, 1.0)
    q = quat_between((0.0, 0.0, 1.0), (0.0, 0.0, -1.0))  # opposite: 180 deg
    assert q[0] == pytest.approx(0.0)
    assert math.isclose(sum(c * c for c in q), 1.0)
