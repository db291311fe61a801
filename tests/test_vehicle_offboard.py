"""Pure tests of SET_ATTITUDE_TARGET parsing (PX4 semantics) and the stream monitor."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.frames import q_flu_enu_to_frd_ned, quat_from_euler_zyx
from sitl_plant.vehicle.offboard import (
    IGNORE_ATTITUDE,
    IGNORE_PITCH_RATE,
    IGNORE_ROLL_RATE,
    IGNORE_THRUST,
    IGNORE_YAW_RATE,
    OffboardMonitor,
    parse_set_attitude_target,
)

LEVEL = (1.0, 0.0, 0.0, 0.0)


def parse(mask=0x07, q=LEVEL, rates=(0.0, 0.0, 0.0), thrust=0.5, prev=0.0, generic=False):
    return parse_set_attitude_target(1.0, 100, mask, q, rates, thrust, prev, generic)


def test_attitude_setpoint_converts_frd_ned_to_thesis_frames():
    # 10 deg roll, 5 deg pitch, 30 deg heading in the thesis frames -> MAVLink q -> back
    q_enu = quat_from_euler_zyx(0.17, 0.09, 0.52)
    q_ned = q_flu_enu_to_frd_ned(q_enu)
    sp, why = parse(q=q_ned, thrust=0.6)
    assert why == "ok"
    assert sp.target.thrust_norm == pytest.approx(0.6)
    got = sp.target.q_flu_to_enu
    dot = abs(sum(a * b for a, b in zip(got, q_enu, strict=True)))
    assert dot == pytest.approx(1.0, abs=1e-9)
    assert sp.time_boot_ms == 100


def test_level_ned_identity_is_level_with_heading_north():
    sp, _ = parse()
    # NED yaw 0 = north = thesis psi +90 deg; level
    w, x, y, z = sp.target.q_flu_to_enu
    assert abs(x) < 1e-12 and abs(y) < 1e-12
    assert math.degrees(2 * math.atan2(z, w)) == pytest.approx(90.0)


def test_yaw_rate_feed_forward_only_when_not_ignored():
    sp, _ = parse(mask=IGNORE_ROLL_RATE | IGNORE_PITCH_RATE, rates=(0, 0, 0.5))
    assert sp.target.rate_flu_rad_s == (0.0, 0.0, -0.5)  # FRD z down -> FLU z up
    sp, _ = parse(mask=0x07, rates=(0, 0, 0.5))
    assert sp.target.rate_flu_rad_s == (0.0, -0.0, -0.0)


def test_body_rate_setpoint():
    sp, why = parse(mask=IGNORE_ATTITUDE, rates=(0.1, 0.2, 0.3), thrust=0.4)
    assert why == "ok"
    assert sp.target.q_flu_to_enu is None
    assert sp.target.rate_flu_rad_s == (0.1, -0.2, -0.3)
    sp, _ = parse(mask=IGNORE_ATTITUDE | IGNORE_YAW_RATE, rates=(0.1, 0.2, 0.3))
    assert sp.target.rate_flu_rad_s == (0.1, -0.2, -0.0)


@pytest.mark.parametrize(
    "mask",
    [
        IGNORE_ATTITUDE | 0x07,  # thrust only
        IGNORE_ATTITUDE | IGNORE_ROLL_RATE,  # partial rates
        IGNORE_ATTITUDE | IGNORE_PITCH_RATE,
        0xFF,
    ],
)
def test_thrust_only_or_partial_rates_are_not_keepalive(mask):
    sp, why = parse(mask=mask)
    assert sp is None and why == "not_keepalive"


def test_ignored_thrust_and_generic_sender_keep_previous_thrust():
    sp, _ = parse(mask=0x07 | IGNORE_THRUST, thrust=0.9, prev=0.3)
    assert sp.target.thrust_norm == 0.3
    sp, _ = parse(thrust=0.9, prev=0.2, generic=True)
    assert sp.target.thrust_norm == 0.2
    # a NaN thrust is irrelevant when ignored
    sp, why = parse(mask=0x07 | IGNORE_THRUST, thrust=math.nan, prev=0.3)
    assert why == "ok"


@pytest.mark.parametrize(
    ("kw", "reason"),
    [
        ({"thrust": math.nan}, "nonfinite"),
        ({"thrust": math.inf}, "nonfinite"),
        ({"thrust": 1.01}, "thrust_range"),
        ({"thrust": -0.01}, "thrust_range"),
        ({"q": (math.nan, 0, 0, 0)}, "nonfinite"),
        ({"q": (1.0, 0.1, 0.0, 0.0)}, "bad_quaternion"),
        ({"q": (0.0, 0.0, 0.0, 0.0)}, "bad_quaternion"),
        ({"mask": IGNORE_ATTITUDE, "rates": (math.inf, 0.0, 0.0)}, "nonfinite"),
        ({"mask": IGNORE_ATTITUDE, "rates": (0.0, 0.0, math.nan)}, "nonfinite"),
        ({"mask": IGNORE_ROLL_RATE | IGNORE_PITCH_RATE, "rates": (0, 0, math.nan)}, "nonfinite"),
    ],
)
def test_bad_setpoints_rejected_with_reason(kw, reason):
    sp, why = parse(**kw)
    assert sp is None
    assert why == reason


@settings(max_examples=300, deadline=None)
@given(
    mask=st.integers(0, 255),
    q=st.tuples(*[st.floats(allow_nan=True, allow_infinity=True, width=32)] * 4),
    rates=st.tuples(*[st.floats(allow_nan=True, allow_infinity=True, width=32)] * 3),
    thrust=st.floats(allow_nan=True, allow_infinity=True, width=32),
)
def test_any_input_gives_a_finite_bounded_setpoint_or_none(mask, q, rates, thrust):
    sp, why = parse_set_attitude_target(0.0, 0, mask, q, rates, thrust, 0.0)
    if sp is None:
        assert why != "ok"
        return
    t = sp.target
    assert 0.0 <= t.thrust_norm <= 1.0
    assert all(math.isfinite(v) for v in t.rate_flu_rad_s)
    if t.q_flu_to_enu is not None:
        assert sum(v * v for v in t.q_flu_to_enu) == pytest.approx(1.0, abs=1e-9)


def test_monitor_fresh_and_stream_ok():
    m = OffboardMonitor()
    assert not m.fresh(0.0, 1.0) and not m.stream_ok(0.0, 1.0)
    sp, _ = parse_set_attitude_target(1.0, 0, 7, LEVEL, (0, 0, 0), 0.5, 0.0)
    m.accept(sp)
    assert m.fresh(1.5, 1.0)
    assert not m.stream_ok(1.5, 1.0)  # one setpoint is not a stream
    sp2, _ = parse_set_attitude_target(1.4, 0, 7, LEVEL, (0, 0, 0), 0.5, 0.0)
    m.accept(sp2)
    assert m.stream_ok(1.5, 1.0)
    assert m.fresh(2.4, 1.0) and not m.fresh(2.41, 1.0)
    assert not m.stream_ok(2.5, 1.0)
    # slower than 2 Hz is not a stream
    sp3, _ = parse_set_attitude_target(2.0, 0, 7, LEVEL, (0, 0, 0), 0.5, 0.0)
    m.accept(sp3)
    assert not m.stream_ok(2.0, 1.0)
    assert m.thrust_norm == 0.5
