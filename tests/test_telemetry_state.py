"""Telemetry gates (stale, non-finite, jumping) and the frame trigger."""

from __future__ import annotations

import math

import pytest

from autopilot.link.codec import AttitudeFrd, Odometry, PositionNed
from autopilot.link.telemetry import FrameTrigger, TelemetryGates, TelemetryState

Q0 = (1.0, 0.0, 0.0, 0.0)


def pos(t, x=0.0, vx=0.0):
    return PositionNed(t, (x, 0.0, -1.0), (vx, 0.0, 0.0))


def att(t, yaw=0.0):
    return AttitudeFrd(t, (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)), (0.0, 0.0, 0.0))


def test_not_ready_until_both_and_age_uses_arrival_times():
    tel = TelemetryState()
    assert tel.vehicle_state() is None and tel.age_s(0.0) == math.inf
    tel.on_position(pos(1.0), now_s=10.0)
    assert not tel.ready
    tel.on_attitude(att(1.0), now_s=10.2)
    assert tel.ready
    assert tel.age_s(10.5) == 0.5  # the older of the two arrivals counts
    s = tel.vehicle_state()
    assert s.t_s == 1.0 and s.pos_enu_m == (0.0, 0.0, 1.0)


def test_position_lagging_attitude_in_telemetry_time_is_stale():
    """Fresh arrivals but a position 0.6 s older (vehicle time) than the attitude: stale."""
    tel = TelemetryState()
    tel.on_position(pos(1.0), now_s=0.5)
    tel.on_attitude(att(1.6), now_s=0.5)
    assert tel.age_s(0.5) == pytest.approx(0.6)


def test_position_jump_rejected_and_never_reanchored_by_repetition():
    """Repeating an impossible jump does not make it acceptable (issue 11, failure 3);
    the allowance grows only with the vehicle time elapsed since the last accepted sample."""
    tel = TelemetryState(TelemetryGates(max_speed_m_s=10.0, jump_margin_m=0.5))
    assert tel.on_position(pos(0.0), 0.0)
    assert tel.on_position(pos(0.1, 0.9), 0.1)  # 9 m/s: fine
    # x = 5.0: 4.1 m from the last accepted sample; allowed 10 m/s * dt + 0.5 m
    assert not tel.on_position(pos(0.2, 5.0), 0.2)  # dt 0.1 s: 1.5 m allowed
    assert not tel.on_position(pos(0.3, 5.0), 0.3)  # 2.5 m
    assert not tel.on_position(pos(0.4, 5.0), 0.4)  # 3.5 m
    assert tel.pos.pos_ned_m[0] == 0.9 and tel.rejecting_since_s == 0.2
    assert tel.on_position(pos(0.5, 5.0), 0.5)  # 4.5 m allowed: physically possible now
    assert tel.rejected == 3 and tel.rejecting_since_s is None
    ev = tel.take_events()
    assert sum("rejected" in e for e in ev) == 3 and not any("re-anchored" in e for e in ev)


def test_1e30_positions_are_never_accepted():
    tel = TelemetryState()
    assert tel.on_position(pos(0.0), 0.0)
    for k in range(1, 200):
        assert not tel.on_position(pos(0.01 * k, 1e30), 0.01 * k)
    assert tel.pos.pos_ned_m[0] == 0.0
    assert tel.rejected == 199 and tel.rejecting_since_s == 0.01


def test_velocity_jump_rejected():
    tel = TelemetryState(TelemetryGates(max_acc_m_s2=40.0, vel_margin_m_s=1.0))
    tel.on_position(pos(0.0), 0.0)
    assert not tel.on_position(pos(0.01, 0.0, vx=8.0), 0.01)


def test_attitude_jump_and_time_reversal_rejected():
    tel = TelemetryState(TelemetryGates(max_rate_rad_s=10.0, att_margin_rad=0.2))
    assert tel.on_attitude(att(0.0), 0.0)
    assert not tel.on_attitude(att(0.01, yaw=2.0), 0.01)
    assert tel.on_attitude(att(0.02, yaw=0.1), 0.02)
    # repeated / reordered samples are dropped quietly
    assert not tel.on_attitude(att(0.02, yaw=0.1), 0.03)
    assert not tel.on_attitude(att(0.015), 0.03)
    assert tel.att.t_boot_s == 0.02


def test_odometry_estimator_reset_allows_a_jump():
    tel = TelemetryState()
    o = lambda t, x, rc: Odometry(t, (x, 0.0, -1.0), (0.0, 0.0, 0.0), Q0, (0.0, 0.0, 0.0), rc)  # noqa: E731
    assert tel.on_odometry(o(0.0, 0.0, 1), 0.0)
    assert not tel.on_odometry(o(0.1, 30.0, 1), 0.1)  # jump without reset: rejected
    assert tel.on_odometry(o(0.2, 30.0, 2), 0.2)  # reset counter changed: accepted
    assert tel.pos.pos_ned_m[0] == 30.0


def test_trigger_synced_frames_act_once_per_frame():
    tel, trig = TelemetryState(), FrameTrigger(grace_s=0.004)
    tel.on_position(pos(0.01), 0.0)
    tel.on_attitude(att(0.01), 0.0)
    assert trig.should_act(tel, 0.0, True) and trig.synced
    assert not trig.should_act(tel, 0.0, False)  # same frame: once
    tel.on_attitude(att(0.02), 0.01)
    assert not trig.should_act(tel, 0.01, True)  # waiting for the position half
    tel.on_position(pos(0.02), 0.011)
    assert trig.should_act(tel, 0.011, False)


def test_trigger_synced_grace_expires_and_falls_back_to_attitude():
    tel, trig = TelemetryState(), FrameTrigger(grace_s=0.004)
    tel.on_position(pos(0.01), 0.0)
    tel.on_attitude(att(0.01), 0.0)
    trig.should_act(tel, 0.0, True)
    tel.on_attitude(att(0.02), 0.01)
    assert not trig.should_act(tel, 0.01, True)
    assert trig.pending_deadline() == 0.01 + 0.004
    assert trig.should_act(tel, 0.0145, False)  # grace over: act with what we have
    assert trig.synced  # one late half (a loaded machine) does not end the sync ...
    for k in (3, 4):  # ... three late frames in a row do
        tel.on_attitude(att(0.01 * k), 0.01 * k)
        assert not trig.should_act(tel, 0.01 * k, True)
        assert trig.should_act(tel, 0.01 * k + 0.0045, False)
    assert not trig.synced


def test_trigger_stays_synced_when_a_late_half_is_followed_by_whole_frames():
    tel, trig = TelemetryState(), FrameTrigger(grace_s=0.004)
    for k in range(1, 10):
        t = 0.01 * k
        if k in (3, 6):  # the position half comes late, once in a while
            tel.on_attitude(att(t), t)
            assert not trig.should_act(tel, t, True)
            assert trig.should_act(tel, t + 0.005, False)
            tel.on_position(pos(t), t + 0.006)
            continue
        tel.on_position(pos(t), t)
        tel.on_attitude(att(t), t)
        assert trig.should_act(tel, t, True)
    assert trig.synced


def test_trigger_unsynced_acts_on_attitude_only():
    tel, trig = TelemetryState(), FrameTrigger()
    tel.on_position(pos(0.007), 0.0)
    tel.on_attitude(att(0.01), 0.0)
    assert trig.should_act(tel, 0.0, True) and not trig.synced
    tel.on_position(pos(0.017), 0.0)
    assert not trig.should_act(tel, 0.0, False)
    tel.on_attitude(att(0.02), 0.0)
    assert trig.should_act(tel, 0.0, True)


def test_trigger_odometry_is_complete_but_not_evidence_of_lockstep():
    tel, trig = TelemetryState(), FrameTrigger()
    o = Odometry(0.01, (0.0, 0.0, -1.0), (0.0, 0.0, 0.0), Q0, (0.0, 0.0, 0.0), 0)
    tel.on_odometry(o, 0.0)
    assert trig.should_act(tel, 0.0, True) and not trig.synced
    tel.on_attitude(att(0.02), 0.0)
    assert trig.should_act(tel, 0.0, True)  # no waiting for a position half


def test_trigger_follows_a_clock_that_went_back_after_reanchoring():
    """Before a flight a clock fault re-anchors the gates (the supervisor says so)."""
    tel, trig = TelemetryState(), FrameTrigger()
    tel.on_position(pos(5.0), 0.0)
    tel.on_attitude(att(5.0), 0.0)
    assert trig.should_act(tel, 0.0, True)
    assert not tel.on_position(pos(1.0), 0.01)  # 4 s back: a clock fault, rejected
    assert "went back" in tel.clock_fault
    tel.reanchor()
    tel.on_position(pos(1.0), 0.01)
    tel.on_attitude(att(1.0), 0.01)
    assert tel.vehicle_state().t_s == 1.0 and not tel.clock_fault
    assert trig.should_act(tel, 0.01, True)
