"""Thrust normalisation: newtons <-> PX4 normalised thrust via hover throttle + motor model."""

from __future__ import annotations

import math

import pytest
from conftest import CONFIG
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.config import load_quad_config
from autopilot.thrust import make_thrust_map

QUAD = load_quad_config(CONFIG / "quad_thesis.yaml")
AF = QUAD.airframe


def test_model_hover_maps_weight_to_the_models_hover_throttle():
    tm = make_thrust_map(AF)
    # hover: Omega_h = sqrt(m g / (4 C_T)) ~ 4108 rpm; u = (Omega_h - omega_b) / (100 C_R)
    omega_h = math.sqrt(AF.mass_kg * AF.gravity_m_s2 / (4 * AF.c_t_n_per_rpm2))
    assert omega_h == pytest.approx(4108.0, abs=2.0)
    u_h = (omega_h - 976.2) / (100 * 80.584)
    assert tm.hover_thrust_norm == pytest.approx(u_h, rel=1e-12)
    assert tm.thrust_norm(AF.weight_n) == pytest.approx(u_h, rel=1e-9)
    assert tm.c_t_eff_n_per_rpm2 == pytest.approx(AF.c_t_n_per_rpm2, rel=1e-9)
    assert tm.source == "model"
    # full throttle = 4 C_T Omega_max^2 (Table 4.1 + Quad-Sim: ~48.5 N)
    assert tm.max_thrust_n == pytest.approx(AF.max_thrust_n, rel=1e-9)
    assert tm.min_thrust_n == pytest.approx(4 * AF.c_t_n_per_rpm2 * 976.2**2, rel=1e-9)


@pytest.mark.parametrize("u_h", [0.207, 0.3, 0.5, 0.7])
def test_calibration_puts_weight_exactly_on_the_hover_throttle(u_h):
    tm = make_thrust_map(AF, u_h, "MPC_THR_HOVER")
    assert tm.thrust_norm(AF.weight_n) == pytest.approx(u_h, rel=1e-9)
    assert tm.thrust_n(u_h) == pytest.approx(AF.weight_n, rel=1e-9)
    assert tm.source == "MPC_THR_HOVER"
    # the shape stays the motor model's: thrust ratio between two throttles is model-given
    r = tm.thrust_n(0.9) / tm.thrust_n(0.1)
    om = lambda u: 100 * 80.584 * u + 976.2  # noqa: E731
    assert r == pytest.approx((om(0.9) / om(0.1)) ** 2, rel=1e-9)


@settings(max_examples=300, deadline=None)
@given(u_h=st.floats(0.1, 0.9), frac=st.floats(0.0, 1.0))
def test_roundtrip_and_monotone(u_h, frac):
    tm = make_thrust_map(AF, u_h)
    t = tm.min_thrust_n + frac * (tm.max_thrust_n - tm.min_thrust_n)
    u = tm.thrust_norm(t)
    assert 0.0 <= u <= 1.0
    assert tm.thrust_n(u) == pytest.approx(t, rel=1e-9, abs=1e-9)
    assert tm.thrust_norm(t + 0.1) >= u


def test_out_of_range_and_non_finite_inputs_are_safe():
    tm = make_thrust_map(AF)
    assert tm.thrust_norm(1e6) == 1.0
    assert tm.thrust_norm(-5.0) == 0.0
    assert tm.thrust_norm(0.1) == 0.0  # below armed idle thrust
    assert tm.thrust_norm(math.nan) == 0.0
    assert tm.thrust_norm(math.inf) == 0.0
    assert tm.thrust_n(math.nan) == tm.min_thrust_n
    for bad in (0.0, 1.0, math.nan, -0.2, 0.99):
        with pytest.raises(ValueError):
            make_thrust_map(AF, bad)


# ------------------------------------------------------------ the daemon's in-flight map
def test_adaptive_map_is_pxs_linear_curve_through_the_hover_thrust():
    from autopilot.thrust import make_adaptive_thrust_map

    tm = make_adaptive_thrust_map(AF, 0.5, "MPC_THR_HOVER")
    w = AF.weight_n
    # PX4's convention: normalised thrust proportional to thrust, weight at the hover thrust
    assert tm.thrust_norm(w) == pytest.approx(0.5, rel=1e-12)
    assert tm.thrust_norm(1.2 * w) == pytest.approx(0.6, rel=1e-12)
    assert tm.thrust_n(0.25) == pytest.approx(0.5 * w, rel=1e-12)
    assert tm.max_thrust_n == pytest.approx(2.0 * w, rel=1e-12)
    assert tm.thrust_norm(5.0 * w) == 1.0 and tm.thrust_norm(math.nan) == 0.0
    assert tm.source == "MPC_THR_HOVER"


def test_adaptive_map_learns_a_30_percent_wrong_hover_thrust_in_a_few_seconds():
    from autopilot.thrust import make_adaptive_thrust_map

    # GIVEN MPC_THR_HOVER 0.5 on a vehicle that hovers at 0.65
    tm = make_adaptive_thrust_map(AF, 0.5, "MPC_THR_HOVER")
    true_hover = 0.65
    v, t, dt = 0.0, 0.0, 0.01
    # WHEN it flies 4 s on a thrust that a crude altitude hold produces
    while t < 4.0:
        u = tm.thrust_norm(AF.weight_n * (1.0 - 0.5 * v))
        tm.observe(t, v, 1.0, u, True)
        v += 9.81 * (u / true_hover - 1.0) * dt
        t += dt
    # THEN the map's hover thrust is the truth, and the weight maps onto it
    assert tm.hover_thrust_norm == pytest.approx(true_hover, rel=0.01)
    assert tm.thrust_norm(AF.weight_n) == pytest.approx(true_hover, rel=0.01)
    assert tm.source == "MPC_THR_HOVER+estimate"


def test_adaptive_map_does_not_learn_on_the_ground():
    from autopilot.thrust import make_adaptive_thrust_map

    tm = make_adaptive_thrust_map(AF, 0.5)
    for k in range(300):
        tm.observe(k * 0.01, 0.0, 1.0, 0.2, False)
    assert tm.hover_thrust_norm == 0.5 and tm.source == "config"
