"""The in-flight hover-thrust estimator: a scalar Kalman filter on vertical acc vs thrust."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.control.hover_thrust import HoverThrustConfig, HoverThrustEstimator

G = 9.81


def linear(u: float) -> float:
    return u


def fly(est, true_hover, thrust, t0, t1, dt=0.01, v0=0.0, cos_tilt=1.0, noise=0.0, rng=None,
        airborne=True):  # fmt: skip
    """Open-loop vertical flight: a = g (shape(u) c / shape(u_h*) - 1) (shape linear)."""
    v = v0
    t = t0
    while t < t1 - 1e-12:
        u = thrust(t) if callable(thrust) else thrust
        meas = v + (rng.normal(0.0, noise) if noise else 0.0)
        est.update(t, meas, cos_tilt, u, airborne)
        a = G * (u * cos_tilt / true_hover - 1.0)
        v += a * dt
        t = round(t + dt, 9)
    return v, t


def test_one_window_is_the_kalman_update_by_hand():
    # GIVEN prior 0.5 (r = 1, var = 0.3^2), no delay, window 0.1 s, R = 1 (m/s^2)^2
    cfg = HoverThrustConfig(delay_s=0.0, process_noise_per_s=0.0)
    est = HoverThrustEstimator(0.5, linear, cfg)
    # WHEN thrust 0.5 is held for 0.1 s while the vehicle sinks at -1 m/s^2
    for k in range(11):
        t = k * 0.01
        est.update(t, -1.0 * t, 1.0, 0.5, True)
    # THEN z = dv/dt + g = 8.81, H = g * 0.5/0.5 = g, K = var H / (H^2 var + R)
    z, h, var = G - 1.0, G, 0.09
    k_gain = var * h / (h * h * var + 1.0)
    r = 1.0 + k_gain * (z - h)
    assert est.updates == 1
    assert est.r == pytest.approx(r, rel=1e-9)
    assert est.var == pytest.approx(var * (1.0 - k_gain * h), rel=1e-9)
    # r = shape(u_h0) / shape(u_h): u_h = 0.5 / r
    assert est.hover_thrust == pytest.approx(0.5 / r, rel=1e-6)


def test_a_30_percent_wrong_hover_throttle_is_learned_in_a_few_seconds():
    # GIVEN MPC_THR_HOVER 0.5 but the vehicle hovers at 0.65 (+30 %), noisy velocity
    rng = np.random.default_rng(1)
    est = HoverThrustEstimator(0.5, linear, HoverThrustConfig(max_climb_m_s=0.0))  # open loop
    # WHEN a controller's thrust wanders around the truth for 3 s
    fly(est, 0.65, lambda t: 0.65 + 0.05 * math.sin(2.0 * t), 0.0, 3.0, noise=0.02, rng=rng)
    # THEN the estimate is within 1 % of the truth
    assert est.hover_thrust == pytest.approx(0.65, rel=0.01)
    assert est.updates >= 25


def test_no_update_on_the_ground_tilted_or_saturated():
    est = HoverThrustEstimator(0.5, linear)
    fly(est, 0.65, 0.5, 0.0, 1.0, airborne=False)
    assert est.updates == 0 and est.hover_thrust == pytest.approx(0.5, abs=1e-9)
    fly(est, 0.65, 0.5, 1.0, 2.0, cos_tilt=math.cos(math.radians(40.0)))
    assert est.updates == 0
    fly(est, 0.65, 0.995, 2.0, 3.0)
    assert est.updates == 0


def test_the_gate_rejects_an_impact():
    est = HoverThrustEstimator(0.5, linear, HoverThrustConfig(delay_s=0.0, max_climb_m_s=0.0))
    fly(est, 0.5, 0.5, 0.0, 2.0)
    u_before = est.hover_thrust
    # a 60 m/s^2 jolt (landing impact, a gust on the estimate) within one window
    est.update(2.0, 0.0, 1.0, 0.5, True)
    est.update(2.1, 6.0, 1.0, 0.5, True)
    assert est.rejected >= 1
    assert est.hover_thrust == pytest.approx(u_before, abs=1e-9)


def test_the_delay_pairs_the_acceleration_with_the_earlier_thrust():
    # GIVEN a thrust step at t = 1 s that reaches the vehicle 0.1 s later
    cfg = HoverThrustConfig(delay_s=0.1, process_noise_per_s=0.0)
    est = HoverThrustEstimator(0.5, linear, cfg)
    v = 0.0
    for k in range(300):
        t = k * 0.01
        u = 0.5 if t < 1.0 else 0.6
        est.update(t, v, 1.0, u, True)
        u_seen = 0.5 if t < 1.1 else 0.6  # the vehicle acts on the delayed command
        v += G * (u_seen / 0.5 - 1.0) * 0.01
    # THEN the estimate stays at the truth (0.5): the windows paired the right thrust
    assert est.hover_thrust == pytest.approx(0.5, abs=0.005)


def test_bounds_and_bad_input():
    est = HoverThrustEstimator(0.5, linear, HoverThrustConfig(hover_max=0.7, gate_sigma=1e6))
    fly(est, 0.95, 0.9, 0.0, 5.0)  # pretends to need 0.95
    assert est.hover_thrust == pytest.approx(0.7, abs=1e-6)
    n = est.updates
    assert est.update(math.nan, 0.0, 1.0, 0.5, True) is False
    assert est.update(6.0, math.inf, 1.0, 0.5, True) is False
    assert est.updates == n
    with pytest.raises(ValueError):
        HoverThrustEstimator(0.95, linear)
    with pytest.raises(ValueError):
        HoverThrustConfig(window_s=0.0)


def test_time_going_back_starts_a_new_window_and_keeps_the_estimate():
    est = HoverThrustEstimator(0.5, linear)
    fly(est, 0.6, 0.6, 0.0, 3.0)
    u = est.hover_thrust
    assert u == pytest.approx(0.6, rel=0.01)
    assert est.update(1.0, 0.0, 1.0, 0.6, True) is False
    assert est.hover_thrust == u
    fly(est, 0.6, 0.6, 1.0, 2.0)
    assert est.hover_thrust == pytest.approx(0.6, rel=0.01)


def test_no_update_while_climbing_or_sinking():
    # GIVEN a vehicle climbing at 1 m/s (drag and inflow change its thrust)
    est = HoverThrustEstimator(0.5, linear, HoverThrustConfig(max_climb_m_s=0.4))
    fly(est, 0.6, 0.6, 0.0, 2.0, v0=1.0)  # thrust = its hover: constant 1 m/s climb
    assert est.updates == 0 and est.hover_thrust == pytest.approx(0.5, abs=1e-9)
    # THEN at rest it learns
    fly(est, 0.6, 0.6, 2.0, 5.0, v0=0.0)
    assert est.hover_thrust == pytest.approx(0.6, rel=0.01)
