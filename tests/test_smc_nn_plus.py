"""smc-nn-plus: unit checks of each addition, and pinned closed-loop figures (with bands).

The closed-loop bands are the issue's goals tightened around what the variant measured
when it was tuned (docs/beyond-thesis.md): a change that makes it slower, overshoot or
chatter more fails here.
"""

from __future__ import annotations

import dataclasses
import math

import pytest

from autopilot.control.se3 import gains_from_extra
from autopilot.control.smc_nn_plus import (
    FLAGS,
    PositionReferenceModel,
    SmcNnPlusAttitude,
    SmcNnPlusGains,
    SmcNnPlusPosition,
    build_smc_nn_plus,
)
from autopilot.frames import quat_from_euler_zyx
from autopilot.types import AttitudeCommand, Reference, VehicleState


def _state(pos=(0.0, 0.0, 2.0), vel=(0.0, 0.0, 0.0), euler=(0.0, 0.0, 0.0), rate=(0.0, 0.0, 0.0)):
    return VehicleState(0.0, pos, vel, quat_from_euler_zyx(*euler), rate, euler)


# ----------------------------------------------------------------------------- units
def test_reference_model_step_is_smooth_exact_and_feasible():
    acc = 3.0
    m = PositionReferenceModel(acc)
    dt = 0.001
    m.update(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # starts at the vehicle, at rest
    xs, vs, accs = [], [], []
    for _ in range(2500):
        x, v, a = m.update(1.0, 0.0, 0.0, dt, 0.0, 0.0)
        xs.append(x)
        vs.append(v)
        accs.append(a)
    t_plan = math.sqrt(7.5132 / acc)  # 1.58 s
    k_end = int(t_plan / dt) + 2
    assert max(xs) <= 1.0 + 1e-9  # no overshoot
    assert xs[k_end] == pytest.approx(1.0, abs=1e-9) and vs[k_end] == 0.0
    assert xs[int(0.9 * t_plan / dt)] < 0.999  # does not arrive early
    assert max(abs(a) for a in accs) == pytest.approx(acc, rel=0.01)
    # continuous acceleration: no jump between samples
    assert max(abs(b - a) for a, b in zip(accs, accs[1:], strict=False)) < 0.05
    assert abs(accs[0]) < 1e-3


def test_reference_model_passes_a_consistent_ramp_without_lag():
    m = PositionReferenceModel(2.0)
    dt = 0.001
    for k in range(3000):
        t = k * dt
        x, v, a = m.update(0.5 * t, 0.5, 0.0, dt if k else 0.0, 0.0, 0.5)
    assert x == pytest.approx(0.5 * t, abs=1e-9)
    assert v == pytest.approx(0.5, abs=1e-9)
    assert a == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("v_jump", [0.6, -1.1, 1.4])
def test_reference_model_velocity_jump_stays_within_acc_max(v_jump):
    # a path corner: the raw velocity jumps from 0 to v_jump (position continuous); the
    # plan must respect acc_max too (it reached 2.5 x acc_max before: track diverged)
    acc = 2.2
    m = PositionReferenceModel(acc)
    dt = 0.001
    m.update(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    accs, xs, vs = [], [], []
    for k in range(1, 6000):
        x, v, a = m.update(v_jump * k * dt, v_jump, 0.0, dt, 0.0, 0.0)
        accs.append(a)
        xs.append(x - v_jump * k * dt)
        vs.append(v)
    assert max(abs(a) for a in accs) <= acc * 1.005
    assert max(abs(b - a) for a, b in zip(accs, accs[1:], strict=False)) < 0.05  # smooth
    assert abs(vs[0]) < abs(v_jump) * 0.01  # the shaped velocity starts continuous
    assert xs[-1] == 0.0 and vs[-1] == v_jump  # back on the raw path, exactly


def test_reference_model_jump_during_a_plan_stays_within_acc_max():
    # a velocity jump while a step plan is still running (deviation and its first three
    # derivatives all nonzero)
    acc = 2.2
    m = PositionReferenceModel(acc)
    dt = 0.001
    m.update(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    accs = []
    for k in range(1, 8000):
        t = k * dt
        p, v = (1.0, 0.0) if t < 0.6 else (1.0 - 0.9 * (t - 0.6), -0.9)
        accs.append(m.update(p, v, 0.0, dt, 0.0, 0.0)[2])
    assert max(abs(a) for a in accs) <= acc * 1.005
    assert m.tau >= m.T  # the plan has ended: the raw reference again


def test_tilt_limit_is_a_cone_on_the_true_tilt(quad_config):
    # GIVEN a demand far away on x and y at once: both angles would clip at 40 deg (a true
    # tilt of 54 deg); the cone keeps the true tilt at 40 deg and the vertical demand
    quad_config = _loose(quad_config)
    g = SmcNnPlusGains(use_smooth_ref=0.0)
    pos = SmcNnPlusPosition(quad_config, g)
    ref = Reference(0.0, (5.0, -5.0, 2.0))
    out = pos.update(0.0, _state(), ref)
    phi, theta, _ = out.euler_rad
    tilt = math.degrees(math.acos(math.cos(phi) * math.cos(theta)))
    assert tilt == pytest.approx(g.tilt_max_deg, abs=1e-6)
    assert phi > 0.0 and theta > 0.0  # towards +x (pitch) and -y (roll), direction kept
    af = quad_config.airframe
    vertical = out.thrust_n * math.cos(phi) * math.cos(theta)
    assert vertical == pytest.approx(af.mass_kg * af.gravity_m_s2, rel=1e-6)
    # without the anti-windup: the thesis's per-angle clip (eq. 3.19)
    raw = SmcNnPlusPosition(quad_config, dataclasses.replace(g, use_antiwindup=0.0))
    phi, theta, _ = raw.update(0.0, _state(), ref).euler_rad
    assert math.degrees(phi) == pytest.approx(40.0) and math.degrees(theta) == pytest.approx(40.0)


def test_vertical_demand_floor_bounds_the_tilt_near_free_fall(quad_config):
    # GIVEN the reference 3 m below (the law asks for about free fall) and 5 cm aside
    quad_config = _loose(quad_config)
    g = SmcNnPlusGains(use_smooth_ref=0.0)
    pos = SmcNnPlusPosition(quad_config, g)
    ref = Reference(0.0, (0.05, 0.0, -1.0))
    out = pos.update(0.0, _state(), ref)
    phi, theta, _ = out.euler_rad
    af = quad_config.airframe
    vertical = out.thrust_n * math.cos(phi) * math.cos(theta) / af.mass_kg
    # THEN the vertical specific force is held at the floor and the tilt stays moderate
    assert vertical == pytest.approx(g.vert_acc_min_g * af.gravity_m_s2, rel=1e-6)
    assert 0.0 < math.degrees(theta) < 25.0
    # with the thesis's 0.1 g floor the same small demand tilts far more
    raw = SmcNnPlusPosition(quad_config, dataclasses.replace(g, use_antiwindup=0.0))
    _, theta_raw, _ = raw.update(0.0, _state(), ref).euler_rad
    assert theta_raw > 1.5 * theta


def test_zero_error_gives_hover_thrust_and_zero_torque(quad_config):
    ctrl = build_smc_nn_plus(quad_config)
    out = ctrl.update(0.0, _state(), Reference(0.0, (0.0, 0.0, 2.0)))
    out = ctrl.update(0.001, _state(), Reference(0.001, (0.0, 0.0, 2.0)))
    af = quad_config.airframe
    assert out.torque.valid
    assert out.torque.thrust_n == pytest.approx(af.mass_kg * af.gravity_m_s2, rel=1e-9)
    assert out.torque.torque_flu_n_m == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)


def test_integral_removes_a_constant_offset(quad_config):
    # GIVEN the vehicle held 5 cm below the reference, at rest
    g = SmcNnPlusGains(use_smooth_ref=0.0, int_band_m=0.0)  # integrate at any error
    on = SmcNnPlusPosition(quad_config, g)
    off = SmcNnPlusPosition(quad_config, dataclasses.replace(g, use_integral=0.0))
    st = _state(pos=(0.0, 0.0, 1.95))
    ref = Reference(0.0, (0.0, 0.0, 2.0))
    for k in range(2000):
        a = on.update(k * 0.001, st, ref)
        b = off.update(k * 0.001, st, ref)
    # THEN the integral keeps pushing harder, the plain law does not
    assert on.sigma[2] == pytest.approx(0.05 * 1.999, rel=1e-3)
    assert a.thrust_n > b.thrust_n + 0.5
    assert off.sigma == [0.0, 0.0, 0.0]


def test_integral_band_pauses_sigma_beyond_it_for_the_hold_time(quad_config):
    # GIVEN the 5 cm band and a 1.5 s hold: 3 cm off integrates, 8 cm off (a gust) pauses
    g = SmcNnPlusGains(use_smooth_ref=0.0, int_band_m=0.05, int_hold_s=1.5)
    near, far = SmcNnPlusPosition(quad_config, g), SmcNnPlusPosition(quad_config, g)
    free = SmcNnPlusPosition(quad_config, dataclasses.replace(g, use_antiwindup=0.0))
    ref = Reference(0.0, (0.0, 0.0, 2.0))
    for k in range(1000):
        near.update(k * 0.001, _state(pos=(0.0, 0.0, 1.97)), ref)
        far.update(k * 0.001, _state(pos=(0.0, 0.0, 1.92)), ref)
        free.update(k * 0.001, _state(pos=(0.0, 0.0, 1.92)), ref)
    assert near.sigma[2] == pytest.approx(0.03 * 0.999, rel=1e-3)
    assert far.sigma == [0.0, 0.0, 0.0]
    # the band is part of the anti-windup: without it sigma integrates at any error
    assert free.sigma[2] == pytest.approx(0.08 * 0.999, rel=1e-3)
    # an offset that persists past the hold (a constant wind) is integrated: no lock-out
    for k in range(1000, 2500):
        far.update(k * 0.001, _state(pos=(0.0, 0.0, 1.92)), ref)
    assert far.sigma[2] == pytest.approx(0.08 * 1.0, rel=1e-2)  # from t = 1.5 s to 2.5 s


def test_lead_lag_filter_bounds_the_lead_gain(quad_config):
    # a jump of the demand is led by T_m / dt without the filter, (T_m - T_f) / (T_f + dt)
    # with it: the high-frequency gain of the lag compensation is bounded
    t_m = quad_config.airframe.motor.time_constant_s
    ixx = quad_config.airframe.inertia_kg_m2[0]
    out = {}
    for t_f in (0.0, 0.01):
        g = SmcNnPlusGains(lag_filter_s=t_f)
        att = SmcNnPlusAttitude(quad_config, g)
        att.update(0.0, _state(), AttitudeCommand(10.0, (0.0, 0.0, 0.0)))
        tq = att.update(0.001, _state(), AttitudeCommand(10.0, (0.001, 0.0, 0.0)))
        u = g.att_beta_rp * g.att_alpha_rp * 0.001 / g.att_phi_rp  # inside the layer
        out[t_f] = (tq.torque_flu_n_m[0], u)
    tq0, u = out[0.0]
    assert tq0 == pytest.approx(ixx * (u + t_m / 0.001 * u), rel=1e-9)
    tq1, u = out[0.01]
    assert tq1 == pytest.approx(ixx * (u + (t_m - 0.01) * (0.001 / 0.011) * u / 0.001), rel=1e-9)
    assert tq1 < tq0 / 8


def test_antiwindup_freezes_the_integral_while_tilt_saturates(quad_config):
    g = SmcNnPlusGains(use_smooth_ref=0.0, tilt_max_deg=5.0, int_band_m=0.0)  # no band
    aw = SmcNnPlusPosition(quad_config, g)
    wind = SmcNnPlusPosition(quad_config, dataclasses.replace(g, use_antiwindup=0.0))
    st = _state()
    ref = Reference(0.0, (5.0, 0.0, 2.0))  # far: the 5 deg tilt limit is hit
    for k in range(1000):
        aw.update(k * 0.001, st, ref)
        wind.update(k * 0.001, st, ref)
    assert abs(aw.sigma[0]) < 0.01  # only the very first sample integrated
    assert wind.sigma[0] == pytest.approx(5.0 * 0.999, rel=1e-3)


def test_beta_adapts_and_leaks_back(quad_config):
    pos = SmcNnPlusPosition(quad_config, SmcNnPlusGains(use_smooth_ref=0.0))
    st = _state(pos=(-0.3, 0.0, 2.0))
    ref = Reference(0.0, (0.0, 0.0, 2.0))
    for k in range(300):
        pos.update(k * 0.001, st, ref)
    assert pos.beta[0] > pos.beta0[0]  # pushed away: beta grows
    st = _state(pos=(0.0, 0.0, 2.0))
    pos.sigma = [0.0, 0.0, 0.0]
    for k in range(300, 8000):
        pos.update(k * 0.001, st, ref)
    assert pos.beta[0] == pytest.approx(pos.beta0[0], rel=0.02)  # leak back
    assert pos.gains.adapt_min * pos.beta0[0] <= pos.beta[0] <= pos.gains.adapt_max * pos.beta0[0]


def test_boundary_layer_and_lag_lead(quad_config):
    g = SmcNnPlusGains()
    att = SmcNnPlusAttitude(quad_config, g)
    ixx = quad_config.airframe.inertia_kg_m2[0]
    # a large error saturates the layer: u = beta (no feed-forward, no rate)
    cmd = AttitudeCommand(10.0, (0.5, 0.0, 0.0))
    tq1 = att.update(0.0, _state(), cmd)
    assert tq1.torque_flu_n_m[0] == pytest.approx(ixx * g.att_beta_rp, rel=1e-9)
    # a changed demand one step later is led by T_m / dt times its change
    cmd2 = AttitudeCommand(10.0, (0.01, 0.0, 0.0))
    tq2 = att.update(0.001, _state(), cmd2)
    u2 = g.att_beta_rp * (g.att_alpha_rp * 0.01) / g.att_phi_rp
    t_m = quad_config.airframe.motor.time_constant_s
    expected = ixx * (u2 + t_m / 0.001 * (u2 - g.att_beta_rp))
    assert tq2.torque_flu_n_m[0] == pytest.approx(expected, rel=1e-9)


def test_gains_validation_names_the_key(quad_config):
    bad = dataclasses.replace(quad_config, extra_gains={"smc_nn_plus": {"alpha_q": 1.0}})
    with pytest.raises(ValueError, match=r"extra_gains\.smc_nn_plus\.alpha_q: unknown key"):
        build_smc_nn_plus(bad)
    bad = dataclasses.replace(quad_config, extra_gains={"smc_nn_plus": {"use_integral": 0.5}})
    with pytest.raises(ValueError, match=r"extra_gains\.smc_nn_plus\.use_integral"):
        build_smc_nn_plus(bad)
    bad = dataclasses.replace(quad_config, extra_gains={"smc_nn_plus": {"beta_xy": 0.0}})
    with pytest.raises(ValueError, match=r"extra_gains\.smc_nn_plus\.beta_xy: must be > 0"):
        build_smc_nn_plus(bad)
    g = gains_from_extra(quad_config, "smc_nn_plus", SmcNnPlusGains)
    assert all(getattr(g, f) == 1.0 for f in FLAGS)


def test_non_finite_state_is_invalid_and_does_not_poison_the_state(quad_config):
    ctrl = build_smc_nn_plus(quad_config)
    ref = Reference(0.0, (0.0, 0.0, 2.0))
    ctrl.update(0.0, _state(pos=(0.0, 0.0, 1.9)), ref)
    out = ctrl.update(0.001, _state(vel=(math.inf, 0.0, 0.0)), ref)
    assert not out.attitude.valid and not out.torque.valid
    assert all(math.isfinite(v) for v in ctrl.position.sigma + ctrl.position.beta)
    out = ctrl.update(0.002, _state(pos=(0.0, 0.0, 1.9)), ref)
    assert out.attitude.valid and math.isfinite(out.attitude.thrust_n)


# ----------------------------------------------------------------------------- product loop
def test_yaw_setpoint_stays_within_its_limit_of_the_heading():
    from autopilot.control.se3 import limit_yaw

    lim = math.radians(20.0)
    # 90 deg to go: the setpoint is 20 deg ahead of the heading, on the short side
    assert limit_yaw(0.0, math.pi / 2, lim) == pytest.approx(math.pi / 2 - lim)
    assert limit_yaw(math.pi / 2, 0.0, lim) == pytest.approx(lim)
    # across +-pi: 170 deg -> -170 deg is a 20 deg turn, passed as it is
    assert limit_yaw(math.radians(-170.0), math.radians(170.0), lim) == pytest.approx(
        math.radians(-170.0)
    )
    assert limit_yaw(1.0, 0.0, 0.0) == 1.0  # 0 = no limit


def test_tilt_budget_is_the_link_limit_less_the_margin(quad_config):
    # GIVEN the configured limits.tilt_max_deg (12 deg, which the daemon clamps each angle
    # to) and a far demand on x and y: the cone is 11.5 deg, so the clamp never acts
    g = gains_from_extra(quad_config, "smc_nn_plus", SmcNnPlusGains)
    pos = SmcNnPlusPosition(quad_config, dataclasses.replace(g, use_smooth_ref=0.0))
    out = pos.update(0.0, _state(), Reference(0.0, (5.0, -5.0, 2.0)))
    phi, theta, _ = out.euler_rad
    tilt = math.degrees(math.acos(math.cos(phi) * math.cos(theta)))
    budget = quad_config.limits.tilt_max_deg - g.tilt_margin_deg
    assert tilt == pytest.approx(budget, abs=1e-6)
    assert max(abs(phi), abs(theta)) < math.radians(quad_config.limits.tilt_max_deg)


def _loose(quad_config):
    """The config with a 40.5 deg link limit: the 40 deg cone of the own-loop tests."""
    return dataclasses.replace(
        quad_config, limits=dataclasses.replace(quad_config.limits, tilt_max_deg=40.5)
    )


def test_prediction_is_the_state_ahead_with_the_current_acceleration(quad_config):
    # GIVEN only the prediction on (no plan, no observer): hovering (thrust = g), moving
    # at 1 m/s along x, the law sees x + v tau with tau = predict_s, hand-computed
    g = SmcNnPlusGains(
        use_smooth_ref=0.0, use_alpha_nn=0.0, use_beta_nn=0.0, use_integral=0.0, predict_s=0.2
    )
    with_p = SmcNnPlusPosition(quad_config, g)
    no_p = SmcNnPlusPosition(quad_config, dataclasses.replace(g, predict_s=0.0))
    st = _state(pos=(0.0, 0.0, 2.0), vel=(1.0, 0.0, 0.0))
    ref = Reference(0.0, (0.0, 0.0, 2.0))
    a = with_p.update(0.0, st, ref)
    b = no_p.update(0.0, _state(pos=(0.2, 0.0, 2.0), vel=(1.0, 0.0, 0.0)), ref)
    # the state 0.2 s ahead is (0.2, 0, 2) at 1 m/s: the same command as for that state
    assert a.euler_rad == pytest.approx(b.euler_rad, abs=1e-12)
    assert a.thrust_n == pytest.approx(b.thrust_n, rel=1e-12)


def test_velocity_observer_ignores_a_biased_reported_velocity(quad_config):
    # GIVEN a vehicle at rest whose reported velocity is biased by 0.3 m/s (PX4 SIH)
    g = SmcNnPlusGains(use_smooth_ref=0.0, vel_obs_omega=3.0, predict_s=0.0)
    pos = SmcNnPlusPosition(quad_config, g)
    ref = Reference(0.0, (0.0, 0.0, 2.0))
    st = _state(pos=(0.0, 0.0, 2.0), vel=(0.3, 0.0, 0.0))
    for k in range(3000):
        out = pos.update(k * 0.01, st, ref)
    # THEN the observer's velocity is the position's (0): no pitch against a ghost motion
    assert pos._obs[3] == pytest.approx(0.0, abs=1e-3)
    assert abs(out.euler_rad[1]) < math.radians(0.1)
    plain = SmcNnPlusPosition(quad_config, dataclasses.replace(g, vel_obs_omega=0.0))
    assert abs(plain.update(0.0, st, ref).euler_rad[1]) > math.radians(1.0)


def test_disturbance_observer_finds_a_constant_force_and_cancels_it(quad_config):
    # GIVEN a 0.5 m/s^2 push along +x that the model does not know, felt by a point mass
    # that obeys the command (a = commanded acceleration + push)
    g = SmcNnPlusGains(
        use_smooth_ref=0.0, dob_omega=3.0, predict_s=0.0, use_integral=0.0,
        use_alpha_nn=0.0, use_beta_nn=0.0,
    )  # fmt: skip
    pos = SmcNnPlusPosition(quad_config, g)
    ref = Reference(0.0, (0.0, 0.0, 2.0))
    p, v, dt = [0.0, 0.0, 2.0], [0.0, 0.0, 0.0], 0.01
    q = quat_from_euler_zyx(0.0, 0.0, 0.0)
    for k in range(1500):
        st = VehicleState(k * dt, tuple(p), tuple(v), q, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        out = pos.update(k * dt, st, ref)
        phi, theta, _ = out.euler_rad
        q = quat_from_euler_zyx(phi, theta, 0.0)  # a perfect inner loop
        f = out.thrust_n / quad_config.airframe.mass_kg
        acc = (f * math.sin(theta) * math.cos(phi) + 0.5, -f * math.sin(phi), 0.0)
        for i in range(2):
            v[i] += acc[i] * dt
            p[i] += v[i] * dt
    # THEN the estimate is the push, and the vehicle holds its position against it
    assert pos._obs[6] == pytest.approx(0.5, abs=0.01)
    assert abs(p[0]) < 0.005
    assert math.sin(out.euler_rad[1]) * out.thrust_n / quad_config.airframe.mass_kg == (
        pytest.approx(-0.5, abs=0.02)
    )


def test_thrust_effectiveness_takes_over_the_vertical_disturbance(quad_config):
    # GIVEN a vehicle 20 % heavier than the nominal (specific thrust = U1 / (1.2 m))
    g = gains_from_extra(quad_config, "smc_nn_plus", SmcNnPlusGains)
    g = dataclasses.replace(g, use_smooth_ref=0.0, predict_s=0.0)
    pos = SmcNnPlusPosition(quad_config, g)
    m, gm = quad_config.airframe.mass_kg, quad_config.airframe.gravity_m_s2
    ref = Reference(0.0, (0.0, 0.0, 2.0))
    z, vz, dt = 2.0, 0.0, 0.01
    for k in range(2000):
        st = _state(pos=(0.0, 0.0, z), vel=(0.0, 0.0, vz))
        out = pos.update(k * dt, st, ref)
        vz += (out.thrust_n / (1.2 * m) - gm) * dt
        z += vz * dt
    # THEN rho -> 1 / 1.2, the disturbance estimate returns to ~0, the height is held
    assert pos.thrust_gain == pytest.approx(1.0 / 1.2, rel=0.02)
    assert abs(pos._obs[8]) < 0.05
    assert z == pytest.approx(2.0, abs=0.01)
    assert out.thrust_n == pytest.approx(1.2 * m * gm, rel=0.01)


def test_plan_acceleration_shrinks_with_the_disturbance_it_must_carry(quad_config):
    # the tilt budget: a lasting push of 1 m/s^2 leaves less for a new plan
    g = gains_from_extra(quad_config, "smc_nn_plus", SmcNnPlusGains)
    pos = SmcNnPlusPosition(quad_config, g)
    ref = Reference(0.0, (0.0, 0.0, 2.0))
    pos.update(0.0, _state(), ref)
    assert pos._axes[0].ref.acc_max == pytest.approx(g.ref_acc_xy)  # budget 1.7 m/s^2 > 1
    pos._obs[6] = 1.0
    pos.update(0.01, _state(), ref)
    gm = quad_config.airframe.gravity_m_s2
    budget = 0.85 * gm * pos.tan_tilt - 1.0
    assert pos._axes[0].ref.acc_max == pytest.approx(budget * 0.7071, rel=1e-6)
    assert pos._axes[1].ref.acc_max == pos._axes[0].ref.acc_max


# ----------------------------------------------------------------------------- closed loop
@pytest.fixture(scope="module")
def runs():
    """Every run the pins need, once: the product loop (--loop px4) and ``track``."""
    from autopilot.config import load_quad_config
    from sitl_plant.scenario import load_scenario
    from sitl_plant.simulate import simulate

    cfg = load_quad_config()
    out = {}
    for sc in ("step", "step-mass120", "step-wind"):
        out[("px4", sc)] = simulate(load_scenario(sc), cfg, "smc-nn-plus", loop="px4")
    out[("own", "track")] = simulate(load_scenario("track"), cfg, "smc-nn-plus")
    return out


#: (scenario) -> (reach x, y, z [s] within +-0.02 m, overshoot x, y, z [%]) upper bounds:
#: the figures measured in process with --loop px4 and ideal sensors (18:05 UTC: step
#: 5.42 / 5.42 / 7.87 s, 3.1 / 3.1 / 2.0 %; mass120 5.42 / 5.41 / 8.44 s, 3.2 / 3.2 / 2.5 %;
#: wind 6.29 / 3.53 / 7.95 s, 9.6 / 2.8 / 1.9 %) plus a margin for the PX4 inner-loop model,
#: which is still being validated against PX4: a regression (the old design: 137 %) fails.
#: The issue's in-process goals (1.7 / 1.7 / 2.7 s, 1 %) are NOT met (the 11.5 deg tilt
#: budget and the plan it allows; see docs/controllers.md).
PRODUCT_MAX = {
    "step": ((6.0, 6.0, 9.0), (4.0, 4.0, 3.0)),
    "step-mass120": ((6.0, 6.0, 9.5), (4.0, 4.0, 3.5)),
    "step-wind": ((7.0, 4.2, 9.0), (11.0, 3.6, 3.0)),
}


@pytest.mark.slow
@pytest.mark.parametrize("scenario", sorted(PRODUCT_MAX))
def test_plus_in_the_product_loop_stays_within_its_bands(runs, scenario):
    res = runs[("px4", scenario)]
    assert res.status == "ok"
    reach, over = PRODUCT_MAX[scenario]
    for i, axis in enumerate("xyz"):
        m = res.metrics.axes[axis]
        assert m.reach_s is not None and m.reach_s <= reach[i], axis
        assert m.overshoot_pct <= over[i], axis
        assert m.sse_m <= 0.005, axis  # goal: <= 5 mm
    # the tilt budget: the link's clamp (limits.tilt_max_deg per angle) never acts
    assert abs(res.log.att_ref_rad[:, :2]).max() < math.radians(12.0)


#: RMS tracking error [m] per axis of smc-nn-plus on ``track`` (own loop), measured + 10 %.
TRACK_RMS_MAX = {"x": 0.21, "y": 1.16, "z": 0.031}


@pytest.mark.slow
def test_plus_tracks_the_zigzag_path_without_diverging(runs, quad_config):
    from autopilot.metrics import tilt_deg

    res = runs[("own", "track")]
    assert res.status == "ok", res.message
    # commanded within the 11.5 deg budget; flown within 12.5 deg (own attitude loop)
    assert tilt_deg(res.log.euler_rad).max() <= 12.5
    for axis, hi in TRACK_RMS_MAX.items():
        assert res.metrics.axes[axis].rms_m <= hi, axis
    assert res.metrics.axes["x"].sse_m <= 0.01


def test_observer_survives_late_telemetry(quad_config):
    # GIVEN the observer settled at rest, then samples arriving 0.3 s apart (a loaded
    # machine) with the position 1 cm away: sub-steps keep the observer on the measurement
    g = gains_from_extra(quad_config, "smc_nn_plus", SmcNnPlusGains)
    pos = SmcNnPlusPosition(quad_config, dataclasses.replace(g, use_smooth_ref=0.0))
    ref = Reference(0.0, (0.0, 0.0, 2.0))
    for k in range(200):
        pos.update(0.01 * k, _state(), ref)
    t = 2.0
    for _ in range(20):
        t += 0.3
        out = pos.update(t, _state(pos=(0.01, 0.0, 2.0)), ref)
    assert out.valid
    assert pos._obs[0] == pytest.approx(0.01, abs=1e-3)
    assert abs(pos._obs[3]) < 0.01 and abs(pos._obs[6]) < 0.05
    # WHEN telemetry stops for 0.8 s and comes back 15 cm away (the vehicle drifted)
    b = list(pos._obs[6:9])
    pos.update(t + 0.8, _state(pos=(0.16, 0.0, 2.0)), ref)
    # THEN the observer restarts at the measurement and the disturbance estimate is kept,
    # not loaded with 0.8 s x L3 x 0.15 m = 3.2 m/s^2 of innovation
    assert pos._obs[0] == 0.16
    assert pos._obs[6:9] == b
