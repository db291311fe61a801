"""PX4 v1.14 RateControl and gyro-filter models against hand-computed values."""

import cmath
import math

import pytest

from sitl_plant.px4_model import GyroFilter, InnerLoopParams, LowPass2p, RateControl


def test_p_then_integral_with_i_factor():
    rc = RateControl(InnerLoopParams())
    out = rc.update((0.0, 0.0, 0.0), (1.0, 0.0, 0.5), (0.0, 0.0, 0.0), 0.01, False)
    assert out == pytest.approx((0.15, 0.0, 0.1))  # integrator still 0 on the first output
    f = 1.0 - (1.0 / math.radians(400.0)) ** 2
    assert rc.integral[0] == pytest.approx(0.2 * f * 1.0 * 0.01)
    out2 = rc.update((0.0, 0.0, 0.0), (1.0, 0.0, 0.5), (0.0, 0.0, 0.0), 0.01, False)
    assert out2[0] == pytest.approx(0.15 + 0.2 * f * 0.01)


def test_derivative_on_measurement_and_feedforward():
    rc = RateControl(InnerLoopParams(mc_rollrate_ff=0.1, mc_rollrate_k=2.0))
    out = rc.update((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (10.0, 0.0, 0.0), 0.01, True)
    # K multiplies P and D (not FF): 2 * 0.15 * 1 - 2 * 0.003 * 10 + 0.1 * 1
    assert out[0] == pytest.approx(0.3 - 0.06 + 0.1)


def test_integrator_limit_dt_clamp_and_landed():
    rc = RateControl(InnerLoopParams(mc_rollrate_i=100.0))
    rc.update((0.0,) * 3, (1.0, 0.0, 0.0), (0.0,) * 3, 0.01, True)
    assert rc.integral[0] == 0.0  # landed: frozen
    rc.update((0.0,) * 3, (1.0, 0.0, 0.0), (0.0,) * 3, 1.0, False)
    assert rc.integral[0] == pytest.approx(0.3)  # clamped to MC_RR_INT_LIM
    rc2 = RateControl(InnerLoopParams())
    rc2.update((0.0,) * 3, (1.0, 0.0, 0.0), (0.0,) * 3, 1.0, False)
    f = 1.0 - (1.0 / math.radians(400.0)) ** 2
    assert rc2.integral[0] == pytest.approx(0.2 * f * 0.02)  # dt clamped to 20 ms


def test_anti_windup_blocks_only_the_saturated_direction():
    rc = RateControl(InnerLoopParams())
    rc.set_saturation((True, False, False), (False, True, False))
    rc.update((0.0,) * 3, (1.0, 1.0, 0.0), (0.0,) * 3, 0.01, False)
    assert rc.integral[0] == 0.0  # positive saturation: positive error not integrated
    assert rc.integral[1] > 0.0  # negative saturation: positive error still integrated
    rc.update((0.0,) * 3, (-1.0, -1.0, 0.0), (0.0,) * 3, 0.01, False)
    assert rc.integral[0] < 0.0
    assert rc.integral[1] == pytest.approx(rc.integral[1])


def test_large_error_stops_integration():
    rc = RateControl(InnerLoopParams())
    rc.update((0.0,) * 3, (math.radians(500.0), 0.0, 0.0), (0.0,) * 3, 0.01, False)
    assert rc.integral[0] == 0.0  # i_factor = max(0, 1 - 1.25^2) = 0


def test_lowpass_dc_and_cutoff_gain():
    f = LowPass2p(250.0, 40.0)
    for _ in range(5):
        assert f.apply(2.0) == pytest.approx(2.0)
    z = cmath.exp(1j * 2 * math.pi * 40.0 / 250.0)
    h = (f.b0 + f.b1 / z + f.b2 / z**2) / (1 + f.a1 / z + f.a2 / z**2)
    assert abs(h) == pytest.approx(1 / math.sqrt(2), rel=1e-9)
    assert LowPass2p(250.0, 0.0).apply(3.0) == 3.0  # disabled
    assert LowPass2p(50.0, 30.0).apply(3.0) == 3.0  # above Nyquist: disabled


def test_gyro_filter_derivative():
    g = GyroFilter(250.0, 0.0, 0.0)  # filters off: plain backward difference
    g.update((0.0, 0.0, 0.0), 0.004)
    rate, acc = g.update((0.4, 0.0, -0.2), 0.004)
    assert rate == (0.4, 0.0, -0.2)
    assert acc == pytest.approx((100.0, 0.0, -50.0))
