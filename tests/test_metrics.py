"""Metrics on synthetic signals with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.metrics import axis_metrics, chattering_index, flight_metrics, reach_time


def test_reach_time_of_exponential_is_analytic():
    # e(t) = exp(-t/tau) after an onset at t = 1 s: last entry into 0.02 at tau ln(50)
    t = np.arange(0.0, 20.0, 0.001)
    tau = 2.0
    err = np.where(t < 1.0, 0.0, np.exp(-(t - 1.0) / tau))
    assert reach_time(t, err, 1.0, 0.02) == pytest.approx(tau * math.log(50.0), abs=2e-3)


def test_reach_time_none_and_zero():
    t = np.linspace(0.0, 5.0, 501)
    assert reach_time(t, np.full_like(t, 0.1), 0.0, 0.02) is None  # never held
    assert reach_time(t, np.full_like(t, 0.01), 0.0, 0.02) == 0.0  # held from the onset
    err = np.zeros_like(t)
    err[-1] = 0.5  # leaves the band at the very end
    assert reach_time(t, err, 0.0, 0.02) is None


def test_reach_time_is_last_entry_not_first():
    t = np.linspace(0.0, 10.0, 1001)
    err = np.where(t < 2.0, 1.0, 0.0) + np.where((t > 5.0) & (t < 6.0), 0.05, 0.0)
    assert reach_time(t, err, 0.0, 0.02) == pytest.approx(6.0, abs=0.011)


def test_overshoot_sse_rms():
    t = np.linspace(0.0, 10.0, 10001)
    ref = np.where(t >= 1.0, 3.0, 2.0)  # step +1 from a hold at 2
    pos = np.where(t < 1.0, 2.0, 3.0 + 0.1 * np.exp(-((t - 3.0) ** 2)))  # 10 % bump past 3
    pos = np.where(t < 2.0, np.minimum(pos, 2.0 + (t - 1.0)), pos)
    m = axis_metrics(t, pos, ref, 1.0, 2.0)
    assert m.overshoot_pct == pytest.approx(10.0, rel=1e-3)
    tail = t >= 9.0
    assert m.sse_m == pytest.approx(np.mean(np.abs(ref - pos)[tail]))
    after = t >= 1.0
    assert m.rms_m == pytest.approx(np.sqrt(np.mean((ref - pos)[after] ** 2)))


def test_overshoot_for_negative_step_and_no_step():
    t = np.linspace(0.0, 5.0, 501)
    ref = np.full_like(t, -1.0)
    pos = np.where(t < 1.0, 0.0, -1.05)
    assert axis_metrics(t, pos, ref, 0.0, 0.0).overshoot_pct == pytest.approx(5.0)
    assert axis_metrics(t, pos, np.zeros_like(t), 0.0, 0.0).overshoot_pct is None


def test_chattering_is_total_variation_per_second():
    t = np.arange(0.0, 10.0, 0.0001)
    u = 0.3 * np.sin(2 * np.pi * 2.0 * t)  # TV per second of A sin(2 pi f t) = 4 A f
    assert chattering_index(t, u, 0.0) == pytest.approx(4 * 0.3 * 2.0, rel=1e-3)


def test_flight_metrics_tilt_is_max_abs_roll_pitch():
    t = np.linspace(0.0, 2.0, 201)
    z = np.zeros((201, 3))
    euler = np.zeros((201, 3))
    euler[50, 0] = math.radians(-7.0)
    euler[60, 1] = math.radians(5.0)
    euler[70, 2] = math.radians(80.0)  # yaw does not count
    fm = flight_metrics(t, z, z, euler, z, 0.5, (0.0, 0.0, 0.0))
    assert fm.max_tilt_deg == pytest.approx(7.0)
    assert set(fm.axes) == {"x", "y", "z"} and set(fm.chattering) == {"U2", "U3", "U4"}


def test_reach_time_is_a_clean_number_of_samples():
    # 1 ms samples: the reach is a whole number of milliseconds (for the table and JSON),
    # not the rounding noise of a difference of two sample times
    t = np.arange(6000) * 0.001
    err = np.where(t < 4.486, 0.5, 0.0)
    r = reach_time(t, err, 1.0, 0.02)
    assert r == 3.486 and repr(r) == "3.486"
