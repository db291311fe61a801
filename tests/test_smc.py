"""Thesis SMC: eq. 3.3-3.19 against hand-computed cases (pure unit tests)."""

from __future__ import annotations

import math

import pytest

from autopilot.control.smc import (
    MIN_VERTICAL_ACC_FRAC_G,
    SmcAttitudeController,
    SmcPositionController,
    build_smc,
    thrust_and_tilt,
)
from autopilot.control.smc_nn import build_smc_nn
from autopilot.frames import quat_from_euler_zyx
from autopilot.types import AttitudeCommand, Reference, VehicleState

TILT = math.radians(12.0)


def hover_state(pos=(0.0, 0.0, 2.0), euler=(0.0, 0.0, 0.0), vel=(0.0, 0.0, 0.0), rates=None):
    return VehicleState(0.0, pos, vel, quat_from_euler_zyx(*euler), rates or (0.0, 0.0, 0.0), euler)


@pytest.mark.parametrize("build", [build_smc, build_smc_nn])
def test_zero_error_gives_weight_and_no_torque(quad_config, build):
    # GIVEN the vehicle level, at rest, exactly on the reference
    ctrl = build(quad_config)
    state = hover_state()
    ref = Reference(0.0, (0.0, 0.0, 2.0))
    # WHEN the cascade runs a few steps
    for k in range(5):
        out = ctrl.update(k * 0.001, state, ref)
    # THEN U1 = m g and U2 = U3 = U4 = 0
    af = quad_config.airframe
    assert out.torque.thrust_n == pytest.approx(af.mass_kg * af.gravity_m_s2, rel=1e-12)
    assert out.torque.torque_flu_n_m == pytest.approx((0.0, 0.0, 0.0), abs=1e-15)
    assert out.attitude.euler_rad == pytest.approx((0.0, 0.0, 0.0), abs=1e-15)


def test_eq_3_16_least_squares_thrust_hand_case():
    # O = (1, 2, 0.19), g = 9.81 -> O_z + g = 10 (gravity added ONCE, errata)
    u1, *_ = thrust_and_tilt(2.0, 9.81, 1.0, 2.0, 0.19, 0.0, 1.0, 0.0, 100.0)
    assert u1 == pytest.approx(2.0 * math.sqrt(1.0 + 4.0 + 100.0), rel=1e-12)


def test_gravity_enters_once():
    u1, phi, theta, *_ = thrust_and_tilt(1.5, 9.81, 0.0, 0.0, 0.0, 0.3, TILT, 0.0, 100.0)
    assert u1 == pytest.approx(1.5 * 9.81, rel=1e-12)
    assert (phi, theta) == (0.0, 0.0)


@pytest.mark.parametrize(
    ("o_x", "o_y", "psi", "phi_exp", "theta_exp"),
    [
        # psi = 0: x demand -> pitch theta = atan(O_x / (O_z + g)), no roll
        (1.0, 0.0, 0.0, 0.0, math.atan(1.0 / 10.0)),
        # psi = 0: +y demand -> negative roll phi = atan(-O_y / sqrt(O_x^2 + (O_z+g)^2))
        (0.0, 1.0, 0.0, math.atan(-1.0 / 10.0), 0.0),
        # psi = 90 deg: +x (east) demand is produced by positive roll
        (1.0, 0.0, math.pi / 2, math.atan(1.0 / 10.0), 0.0),
        # psi = 0, both: phi uses sqrt(a^2 + (O_z + g)^2) in its denominator
        (1.0, 1.0, 0.0, math.atan(-1.0 / math.sqrt(1.0 + 100.0)), math.atan(0.1)),
    ],
)
def test_eq_3_19_hand_cases(o_x, o_y, psi, phi_exp, theta_exp):
    _, phi, theta, phi_raw, theta_raw = thrust_and_tilt(
        1.0, 9.81, o_x, o_y, 0.19, psi, TILT, 0.0, 100.0
    )
    assert phi == pytest.approx(phi_exp, abs=1e-12)
    assert theta == pytest.approx(theta_exp, abs=1e-12)
    assert (phi_raw, theta_raw) == (phi, theta)  # inside the tilt limit


def test_eq_3_19_tilt_limited_to_12_deg():
    _, phi, theta, phi_raw, theta_raw = thrust_and_tilt(
        1.0, 9.81, 8.0, -8.0, 0.0, 0.0, TILT, 0.0, 100.0
    )
    assert theta == pytest.approx(TILT) and theta_raw > TILT
    assert phi == pytest.approx(TILT) and phi_raw > TILT


def test_thrust_limits_and_free_fall_demand():
    g = 9.81
    # demand for falling faster than free fall: clipped to the minimum vertical acceleration
    u1, phi, theta, *_ = thrust_and_tilt(1.0, g, 0.0, 0.0, -3.0 * g, 0.0, TILT, 0.0, 100.0)
    assert u1 == pytest.approx(MIN_VERTICAL_ACC_FRAC_G * g)
    assert math.isfinite(phi) and math.isfinite(theta)
    u1, *_ = thrust_and_tilt(1.0, g, 0.0, 0.0, 100.0, 0.0, TILT, 0.0, 30.0)
    assert u1 == 30.0


def test_position_law_hand_case(quad_config):
    # GIVEN a 1 m x error at rest: s_x = alpha_x * 1 (eq. 3.3), O_x = beta_x tanh(s_x) (eq. 3.13)
    pos = SmcPositionController(quad_config)
    gx = quad_config.smc.x
    att = pos.update(0.0, hover_state(), Reference(0.0, (1.0, 0.0, 2.0)))
    o_x = gx.beta * math.tanh(gx.alpha * 1.0)
    g = quad_config.airframe.gravity_m_s2
    m = quad_config.airframe.mass_kg
    assert pos.internals()["s_x"] == pytest.approx(gx.alpha)
    assert pos.internals()["theta_d_raw"] == pytest.approx(math.atan(o_x / g))
    assert att.thrust_n == pytest.approx(m * math.sqrt(o_x**2 + g**2))
    # +x error -> positive pitch reference (positive pitch moves the vehicle to +x)
    assert att.euler_rad[1] > 0.0


def test_position_law_y_and_z_signs(quad_config):
    pos = SmcPositionController(quad_config)
    att = pos.update(0.0, hover_state(), Reference(0.0, (0.0, 1.0, 3.0)))
    assert pos.internals()["phi_d_raw"] < 0.0  # +y needs negative roll (thesis eq. 2.21 text)
    assert att.thrust_n > quad_config.airframe.weight_n  # climb demand


def test_attitude_law_hand_case(quad_config):
    # GIVEN a roll error of 0.1 rad at zero rates: U2 = I_x beta tanh(alpha e) (eq. 3.10)
    att = SmcAttitudeController(quad_config)
    cmd = AttitudeCommand(10.0, (0.1, -0.05, 0.2))
    out = att.update(0.0, hover_state(), cmd)
    ix, iy, iz = quad_config.airframe.inertia_kg_m2
    g = quad_config.smc
    u2 = ix * g.phi.beta * math.tanh(g.phi.alpha * 0.1)
    u3 = iy * g.theta.beta * math.tanh(g.theta.alpha * -0.05)
    u4 = iz * g.psi.beta * math.tanh(g.psi.alpha * 0.2)
    assert out.torque_flu_n_m == pytest.approx((u2, u3, u4), rel=1e-12)
    assert out.thrust_n == 10.0


def test_attitude_law_rate_terms(quad_config):
    # GIVEN on-reference angles but a body roll rate p: e' = -p, s = -p
    att = SmcAttitudeController(quad_config)
    p = 0.5
    out = att.update(0.0, hover_state(rates=(p, 0.0, 0.0)), AttitudeCommand(10.0, (0.0, 0.0, 0.0)))
    ix = quad_config.airframe.inertia_kg_m2[0]
    g = quad_config.smc.phi
    assert out.torque_flu_n_m[0] == pytest.approx(ix * (g.alpha * -p + g.beta * math.tanh(-p)))


def test_yaw_error_wraps(quad_config):
    att = SmcAttitudeController(quad_config)
    st = hover_state(euler=(0.0, 0.0, math.pi - 0.05))
    out = att.update(0.0, st, AttitudeCommand(10.0, (0.0, 0.0, -math.pi + 0.05)))
    assert out.torque_flu_n_m[2] > 0.0  # shortest turn is +0.1 rad, not -2 pi + 0.1


def test_non_finite_inputs_are_refused(quad_config):
    ctrl = build_smc(quad_config)
    st = hover_state(pos=(math.nan, 0.0, 2.0))
    out = ctrl.update(0.0, st, Reference(0.0, (0.0, 0.0, 2.0)))
    assert not out.attitude.valid and not out.torque.valid
    assert all(math.isfinite(v) for v in out.torque.torque_flu_n_m)


def test_reset_restores_alpha(quad_config):
    ctrl = build_smc_nn(quad_config)
    ref = Reference(0.0, (1.0, 1.0, 5.0))
    for k in range(200):
        ctrl.update(k * 0.01, hover_state(), ref)
    assert ctrl.position.alpha[0] != quad_config.smc.x.alpha
    ctrl.reset()
    assert ctrl.position.alpha == [
        quad_config.smc.x.alpha,
        quad_config.smc.y.alpha,
        quad_config.smc.z.alpha,
    ]


@pytest.mark.parametrize("build", [build_smc, build_smc_nn])
def test_recovers_after_a_non_finite_sample(quad_config, build):
    # GIVEN one NaN state in the middle of normal updates
    ctrl = build(quad_config)
    ref = Reference(0.0, (1.0, 1.0, 5.0))
    for k in range(50):
        ctrl.update(k * 0.001, hover_state(), ref)
    bad = ctrl.update(0.05, hover_state(vel=(math.nan, 0.0, 0.0)), ref)
    # THEN that sample is refused, alpha and the filters are untouched, and the next is valid
    assert not bad.attitude.valid and not bad.torque.valid
    assert all(math.isfinite(a) for a in ctrl.position.alpha)
    good = ctrl.update(0.051, hover_state(), ref)
    assert good.attitude.valid and good.torque.valid
    assert all(math.isfinite(v) for v in good.attitude.euler_rate_rad_s + good.attitude.euler_rad)


def test_non_finite_reference_yaw_rate_is_an_invalid_command_for_every_smc(quad_config):
    # GIVEN a reference whose yaw rate is NaN WHEN any SMC position loop runs
    # THEN it returns valid=False at hover thrust instead of passing the NaN on
    import math

    from autopilot.control.registry import make_controller
    from autopilot.frames import quat_from_euler_zyx
    from autopilot.types import Reference, VehicleState

    state = VehicleState(
        0.0, (0.0, 0.0, 2.0), (0.0, 0.0, 0.0), quat_from_euler_zyx(0, 0, 0),
        (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
    )  # fmt: skip
    ref = Reference(0.0, (0.0, 0.0, 2.0), yaw_rate_rad_s=math.nan)
    for name in ("smc", "smc-nn", "smc-nn-plus"):
        cmd = make_controller(name, quad_config).position.update(0.0, state, ref)
        assert not cmd.valid, name
        assert cmd.thrust_n == pytest.approx(quad_config.airframe.weight_n), name
