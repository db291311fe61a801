"""NN alpha adaptation, eq. 3.20-3.25: activations, both update rules, bounds, dt form."""

from __future__ import annotations

import dataclasses
import math

import pytest

from autopilot.config import NnConfig
from autopilot.control.nn import (
    AlphaAdaptation,
    activation,
    activation_derivative,
    alpha_rate,
    printed_derivative,
)
from autopilot.control.smc_nn import SmcNnPositionController
from autopilot.frames import quat_from_euler_zyx
from autopilot.types import Reference, VehicleState


@pytest.mark.parametrize("a", [0.5, 1.0, 2.0])
@pytest.mark.parametrize("h", [-3.0, -0.4, 0.0, 0.7, 2.5])
def test_sigmoid_eq_3_22_is_a_scaled_tanh(h, a):
    assert activation(h, "sigmoid", a) == pytest.approx(a * math.tanh(a * h / 2.0), abs=1e-12)
    assert activation(h, "tanh", a) == pytest.approx(math.tanh(a * h), abs=1e-15)


@pytest.mark.parametrize("kind", ["tanh", "sigmoid"])
@pytest.mark.parametrize("h", [-2.0, -0.3, 0.0, 0.5, 1.7])
def test_derivatives_match_finite_differences(kind, h):
    a, eps = 1.3, 1e-6
    num = (activation(h + eps, kind, a) - activation(h - eps, kind, a)) / (2 * eps)
    assert activation_derivative(h, kind, a) == pytest.approx(num, rel=1e-7, abs=1e-9)


def test_printed_derivative_is_eq_3_25_literally():
    assert printed_derivative(0.5, "tanh", 2.0) == pytest.approx(2.0 - 2.0 * math.tanh(0.5))


def test_sigmoid_does_not_overflow():
    assert activation(-1e6, "sigmoid", 1.0) == -1.0
    assert activation(1e6, "sigmoid", 1.0) == pytest.approx(1.0)


@pytest.mark.parametrize("kind", ["tanh", "sigmoid"])
@pytest.mark.parametrize("e", [-1.0, -0.1, 0.2, 3.0])
def test_direction_of_both_update_rules(kind, e):
    # documented direction: corrected gradient raises alpha while |e| > 0; printed lowers it
    h = 0.2 * e
    assert alpha_rate(e, h, 1.0, kind, 1.0, "corrected") > 0.0
    assert alpha_rate(e, h, 1.0, kind, 1.0, "printed") < 0.0
    assert alpha_rate(0.0, 0.3, 1.0, kind, 1.0, "corrected") == 0.0


def test_alpha_is_bounded():
    cfg = NnConfig(
        gamma=(100.0, 100.0, 100.0), alpha_min=(0.1, 0.1, 0.5), alpha_max=(2.0, 2.0, 4.0)
    )
    ad = AlphaAdaptation(cfg)
    alpha = [0.2, 0.2, 1.0]
    for _ in range(1000):
        ad.step(alpha, (1.0, 1.0, 1.0), (0.0, 0.0, 0.0), 0.01)
    assert alpha == [2.0, 2.0, 4.0]
    ad_down = AlphaAdaptation(dataclasses.replace(cfg, update="printed"))
    for _ in range(1000):
        ad_down.step(alpha, (1.0, 1.0, 1.0), (0.0, 0.0, 0.0), 0.01)
    assert alpha == [0.1, 0.1, 0.5]


def test_zero_gamma_axis_is_fixed():
    ad = AlphaAdaptation(NnConfig(gamma=(1.0, 0.0, 1.0)))
    alpha = [0.2, 0.22, 1.3]
    ad.step(alpha, (1.0, 1.0, 1.0), (0.1, 0.1, 0.1), 0.1)
    assert alpha[1] == 0.22 and alpha[0] > 0.2 and alpha[2] > 1.3


def test_per_second_form_is_rate_independent():
    # the same constant (e, H) for 1 s at 1 kHz and at 50 Hz adds the same alpha
    ad = AlphaAdaptation(NnConfig(gamma=(0.5, 0.5, 0.5)))
    fast, slow = [0.2, 0.2, 1.0], [0.2, 0.2, 1.0]
    for _ in range(1000):
        ad.step(fast, (0.5, -0.5, 0.2), (0.1, -0.1, 0.3), 0.001)
    for _ in range(50):
        ad.step(slow, (0.5, -0.5, 0.2), (0.1, -0.1, 0.3), 0.02)
    assert fast == pytest.approx(slow, rel=1e-12)
    expected = 0.2 + 0.5 * 0.25 * (1.0 - math.tanh(0.1) ** 2)
    assert fast[0] == pytest.approx(expected, rel=1e-12)


def test_bad_config_is_refused():
    with pytest.raises(ValueError):
        AlphaAdaptation(NnConfig(gamma=(-1.0, 0.0, 0.0)))
    with pytest.raises(ValueError):
        AlphaAdaptation(
            NnConfig(gamma=(1.0, 1.0, 1.0), alpha_min=(2.0, 0.1, 0.1), alpha_max=(1.0, 1.0, 1.0))
        )


@pytest.mark.parametrize(("rule", "sign"), [("corrected", 1.0), ("printed", -1.0)])
def test_controller_moves_alpha_in_documented_direction(quad_config, rule, sign):
    cfg = dataclasses.replace(quad_config, nn=dataclasses.replace(quad_config.nn, update=rule))
    pos = SmcNnPositionController(cfg)
    st = VehicleState(
        0.0,
        (0.0, 0.0, 2.0),
        (0.0, 0.0, 0.0),
        quat_from_euler_zyx(0, 0, 0),
        (0.0, 0.0, 0.0),
        (0.0, 0.0, 0.0),
    )
    ref = Reference(0.0, (1.0, -1.0, 2.0))
    for k in range(100):
        pos.update(k * 0.001, st, ref)
    a0 = quad_config.smc
    assert sign * (pos.alpha[0] - a0.x.alpha) > 0.0
    assert sign * (pos.alpha[1] - a0.y.alpha) > 0.0
    assert pos.alpha[2] == a0.z.alpha  # no z error: no change
    assert pos.internals()["alpha_x"] == pytest.approx(pos.alpha[0], rel=1e-2)
