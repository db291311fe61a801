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


# ------------------------------------------------------------- product-loop step figures
def _step_log():
    """Hand-made log: hold at (0, 0, 2) with a 0.03 m square wave on x, step at t = 10 s to
    (1, 1, 5); x rises to 1.15 at t = 12 s, falls to 1.05 at 12.5 s and stays there."""
    t = np.round(np.arange(0, 2001) * 0.01, 9)  # 0 .. 20 s
    p = np.zeros((t.size, 3))
    p[:, 2] = 2.0
    hold = t < 10.0
    p[hold, 0] = np.where(np.floor(t[hold] * 2) % 2 == 0, 0.03, -0.03)
    after = ~hold
    ta = t[after] - 10.0
    p[after, 0] = np.interp(ta, [0.0, 2.0, 2.5], [0.0, 1.15, 1.05])
    p[after, 1] = np.interp(ta, [0.0, 1.0], [0.0, 1.0])
    p[after, 2] = np.interp(ta, [0.0, 3.0], [2.0, 5.0])
    e = np.zeros((t.size, 3))
    e[:, 0] = np.radians(np.where(t < 11.0, 3.0, 0.0))
    e[:, 1] = np.radians(np.where((t > 10.0) & (t < 10.5), 4.0, 0.0))
    return t, p, e


def test_step_hold_metrics_by_hand():
    from autopilot.metrics import step_hold_metrics

    t, p, e = _step_log()
    m = step_hold_metrics(t, p, 10.0, (0.0, 0.0, 2.0), (1.0, 1.0, 5.0), euler_rad=e)
    x, y, z = (m["axes"][k] for k in "xyz")
    # overshoot: the largest excursion past the target along the step, in % of the step
    assert x.overshoot_pct == pytest.approx(15.0, rel=1e-9)  # 1.15 on a 1 m step
    assert y.overshoot_pct == 0.0 and z.overshoot_pct == 0.0
    # settle: last entry into |target - pos| <= 0.10 m: x on its way down through 1.10 at
    # 2.25 s (1.15 - 0.2 m/s x 0.25 s; the sample there or the next); y reaches 0.9 at
    # 0.9 s; z (1 m/s from 2 to 5 m) reaches 4.9 at 2.9 s
    assert x.settle_s == pytest.approx(2.255, abs=0.006)
    assert y.settle_s == pytest.approx(0.9, abs=1e-9)
    assert z.settle_s == pytest.approx(2.9, abs=0.011)
    # hold: the 8 s before the step, a +-0.03 m square wave: RMS 0.03
    assert x.hold_rms_m == pytest.approx(0.03, rel=1e-9)
    assert y.hold_rms_m == 0.0 and z.hold_rms_m == 0.0
    assert x.sse_m == pytest.approx(0.05, abs=1e-9)  # the last second at 1.05
    # tilt: acos(cos phi cos theta), max over [onset - 8 s, end]: 3 deg and 4 deg at once
    want = math.degrees(math.acos(math.cos(math.radians(3.0)) * math.cos(math.radians(4.0))))
    assert m["max_tilt_deg"] == pytest.approx(want, rel=1e-9)


def test_step_hold_metrics_window_and_errors():
    from autopilot.metrics import step_hold_metrics

    t, p, _ = _step_log()
    # ending the window at 12.1 s: x (1.13) is outside the band at its end -> None
    m = step_hold_metrics(t, p, 10.0, (0.0, 0.0, 2.0), (1.0, 1.0, 5.0), t_end_s=12.1)
    assert m["axes"]["x"].settle_s is None and m["max_tilt_deg"] is None
    with pytest.raises(ValueError, match="nothing between the onset"):
        step_hold_metrics(t, p, 30.0, (0.0, 0.0, 2.0), (1.0, 1.0, 5.0))
    with pytest.raises(ValueError, match=r"expected t \(N,\)"):
        step_hold_metrics(t, p[:, :2], 10.0, (0.0, 0.0, 2.0), (1.0, 1.0, 5.0))
    # no sample in the hold window: hold RMS is None, the rest is computed
    late = t >= 9.995
    m = step_hold_metrics(t[late], p[late], 10.0, (0.0, 0.0, 2.0), (1.0, 1.0, 5.0))
    assert m["axes"]["y"].hold_rms_m is None
    assert m["axes"]["y"].as_dict()["settle_s"] == pytest.approx(0.9, abs=1e-9)
