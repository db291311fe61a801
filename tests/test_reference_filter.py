"""Attitude-reference derivatives: thesis filtered derivative vs 2nd-order reference filter."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.config import AttitudeReferenceConfig
from autopilot.control.reference_filter import (
    AttitudeReference,
    FilteredDerivative,
    SecondOrderReference,
)


def run_second_order(w, u_of_t, dt, t_end):
    f = SecondOrderReference(w)
    f.update(0.0, 0.0)
    out = []
    for k in range(1, round(t_end / dt) + 1):
        out.append((k * dt, *f.update(u_of_t(k * dt), dt)))
    return np.array(out)


def test_second_order_step_is_smooth_and_bounded():
    w = 12.0
    r = run_second_order(w, lambda t: 0.2, 0.001, 2.0)
    x, v = r[:, 1], r[:, 2]
    assert np.all(x <= 0.2 + 1e-12) and np.all(x >= 0.0)  # never leaves the input range
    assert x[-1] == pytest.approx(0.2, abs=1e-6)
    # critically damped step response x = u (1 - (1 + w t) exp(-w t))
    t = r[:, 0]
    assert x == pytest.approx(0.2 * (1 - (1 + w * t) * np.exp(-w * t)), abs=1e-12)
    assert np.max(np.abs(v)) == pytest.approx(0.2 * w / math.e, rel=1e-3)  # peak rate u w / e


def test_second_order_outputs_are_consistent_derivatives():
    dt = 0.001
    r = run_second_order(8.0, lambda t: math.sin(2.0 * t), dt, 3.0)
    x, v, a = r[:, 1], r[:, 2], r[:, 3]
    assert np.gradient(x, dt)[5:-5] == pytest.approx(v[5:-5], abs=1e-4)
    # a is the end-of-interval acceleration; with a held (ZOH) input it jumps by w^2 du at
    # each sample, so the mean over the interval differs by at most that much
    jump = 8.0**2 * 2.0 * dt
    assert np.diff(v) / dt == pytest.approx(a[1:], abs=1.1 * jump)


def test_second_order_discretisation_is_exact_for_any_dt():
    fine = run_second_order(12.0, lambda t: 0.1, 0.001, 1.0)
    coarse = run_second_order(12.0, lambda t: 0.1, 0.05, 1.0)
    assert coarse[-1, 1:] == pytest.approx(fine[-1, 1:], rel=1e-9, abs=1e-12)


def test_filtered_derivative_of_ramp_and_step():
    d = FilteredDerivative(100.0)
    d.update(0.0, 0.0)
    dt = 0.001
    for k in range(1, 1000):
        y = d.update(0.5 * k * dt, dt)
    assert y == pytest.approx(0.5, rel=1e-9)  # exact slope of a ramp in steady state
    d.reset()
    d.update(0.0, 0.0)
    spike = d.update(0.2, dt)  # a step of 0.2 rad
    assert spike == pytest.approx(0.2 * (1 - math.exp(-0.1)) / dt)  # ~ N x step: the kick


def test_attitude_reference_methods():
    filt = AttitudeReference(AttitudeReferenceConfig(method="filtered"))
    smooth = AttitudeReference(AttitudeReferenceConfig(method="second_order"))
    filt.update(0.0, 0.0, 0.0)
    smooth.update(0.0, 0.0, 0.0)
    f = filt.update(0.001, 0.1, -0.1)
    s = smooth.update(0.001, 0.1, -0.1)
    assert f[:2] == (0.1, -0.1)  # the thesis passes the angles through unfiltered
    # a 0.1 rad jump: the rate spikes to ~N x 0.1 at once, the acceleration to ~N^2 x 0.1
    assert f[2] == pytest.approx(0.1 * (1.0 - math.exp(-0.1)) / 0.001)
    assert abs(f[4]) > 500.0
    assert abs(s[0]) < 1e-3 and abs(s[2]) < 0.2  # the reference filter starts smoothly
    filt.reset()
    assert filt.update(5.0, 0.3, 0.3)[2] == 0.0  # first sample after reset initialises


def test_same_time_twice_holds_outputs():
    ar = AttitudeReference(AttitudeReferenceConfig())
    ar.update(0.0, 0.0, 0.0)
    a = ar.update(0.01, 0.1, 0.0)
    assert ar.update(0.01, 0.1, 0.0) == a
