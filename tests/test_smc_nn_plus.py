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


# ----------------------------------------------------------------------------- closed loop
@pytest.fixture(scope="module")
def runs():
    """Every run the pins need, once (about 12 s in all)."""
    from autopilot.config import load_quad_config
    from sitl_plant.scenario import load_scenario
    from sitl_plant.simulate import simulate

    cfg = load_quad_config()
    out = {}
    for sc in ("step", "step-mass120", "step-wind", "step-gust", "track"):
        out[("smc-nn-plus", sc)] = simulate(load_scenario(sc), cfg, "smc-nn-plus")
    for name in ("smc-nn", "se3", "smc", "pid"):
        out[(name, "step-gust")] = simulate(load_scenario("step-gust"), cfg, name)
    for sc in ("step", "step-mass120", "step-wind"):
        out[("smc-nn", sc)] = simulate(load_scenario(sc), cfg, "smc-nn")
    return out


#: (scenario, axis) -> upper bound on the reach time [s]: the issue's goal (1.7 / 2.7 s),
#: tightened to the tuned figure + about 0.1 s.
REACH_MAX = {
    ("step", "x"): 1.67, ("step", "y"): 1.68, ("step", "z"): 2.15,
    ("step-mass120", "x"): 1.6, ("step-mass120", "y"): 1.6, ("step-mass120", "z"): 2.05,
    ("step-wind", "x"): 1.65, ("step-wind", "y"): 1.68, ("step-wind", "z"): 2.15,
}  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["step", "step-mass120", "step-wind"])
def test_plus_meets_the_goals(runs, scenario):
    res = runs[("smc-nn-plus", scenario)]
    assert res.status == "ok"
    for axis in "xyz":
        m = res.metrics.axes[axis]
        assert m.reach_s is not None and m.reach_s <= REACH_MAX[(scenario, axis)]
        assert m.overshoot_pct <= 1.0  # goal: <= 1 %
        assert m.sse_m <= 0.005  # goal: <= 0.005 m


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["step", "step-wind"])
def test_plus_chatters_no_more_than_thesis_smc_nn(runs, scenario):
    plus = runs[("smc-nn-plus", scenario)].metrics.chattering
    thesis = runs[("smc-nn", scenario)].metrics.chattering
    for k in ("U2", "U3", "U4"):
        assert plus[k] <= thesis[k]


#: (scenario) -> tuned chattering U2 / U3 / U4 [N m/s] of smc-nn-plus (docs/beyond-thesis.md)
#: + 10 %: a regression fails. On step-mass120 (U2, U3, U4) and step-gust (U3) it is above
#: the thesis SMC-NN's (documented, not met): these bands keep it from growing further.
CHATTER_MAX = {
    "step": (0.0473, 0.0449, 0.0091),
    "step-mass120": (0.0422, 0.0389, 0.0095),
    "step-wind": (0.0482, 0.0485, 0.0090),
    "step-gust": (0.0475, 0.248, 0.0092),
}


@pytest.mark.slow
@pytest.mark.parametrize("scenario", sorted(CHATTER_MAX))
def test_plus_chattering_stays_within_its_band(runs, scenario):
    ch = runs[("smc-nn-plus", scenario)].metrics.chattering
    for k, hi in zip(("U2", "U3", "U4"), CHATTER_MAX[scenario], strict=True):
        assert ch[k] <= hi, k


@pytest.mark.slow
def test_plus_has_the_best_gust_recovery(runs):
    from sitl_plant.sweep import gust_recovery

    rec = {}
    for (name, sc), res in runs.items():
        if sc != "step-gust":
            continue
        log = res.log
        start = 10.0  # config/scenarios/step-gust.yaml: gust at t = 10 s for 1 s
        rec[name] = gust_recovery(log.t_s, log.pos_enu_m, log.ref_pos_enu_m, start)
    plus = rec.pop("smc-nn-plus")
    assert plus.peak_m < 0.085  # tuned: 0.078 m
    assert plus.recover_s is not None and plus.recover_s < 1.5  # tuned: 1.40 s
    for name, other in rec.items():
        assert plus.peak_m < other.peak_m, name
        assert plus.iae_m_s < other.iae_m_s, name
        # back in the +-0.02 m band sooner than every other controller (se3: 2.02 s)
        assert other.recover_s is None or plus.recover_s < other.recover_s, name


#: RMS tracking error [m] per axis of smc-nn-plus on ``track`` (trajectory command 2), the
#: tuned figure + 10 % (docs/beyond-thesis.md: 0.0597 / 0.2880 / 0.0124 m).
TRACK_RMS_MAX = {"x": 0.066, "y": 0.317, "z": 0.0137}


@pytest.mark.slow
def test_plus_tracks_the_zigzag_path_without_diverging(runs, quad_config):
    # the path's corners are velocity jumps: the plus diverged here (t = 7.27 s) when its
    # reference plans ignored the acceleration limit after a velocity jump
    from autopilot.metrics import tilt_deg

    res = runs[("smc-nn-plus", "track")]
    assert res.status == "ok", res.message
    gains = gains_from_extra(quad_config, "smc_nn_plus", SmcNnPlusGains)
    # the cone: the true tilt (not only |phi|, |theta|) stays within tilt_max (36.3 deg)
    assert tilt_deg(res.log.euler_rad).max() <= gains.tilt_max_deg
    for axis, hi in TRACK_RMS_MAX.items():
        assert res.metrics.axes[axis].rms_m <= hi, axis
    assert res.metrics.axes["x"].sse_m <= 0.005  # back on the final point of the path
