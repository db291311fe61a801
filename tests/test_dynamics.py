"""Plant physics: invariants, hand-computed responses, RK4 order, ground, kernels.

Every test runs on each available kernel ("python", and "numba" when installed).
"""

from __future__ import annotations

import dataclasses
import math
import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.config import Airframe, load_quad_config
from autopilot.control.allocation import Allocator
from autopilot.frames import quat_to_rotation
from autopilot.types import RotorCommand, TorqueCommand
from sitl_plant import dynamics as d
from tests.conftest import CONFIG

KERNELS = d.available_kernels()


@pytest.fixture(scope="module")
def airframe() -> Airframe:
    return load_quad_config(CONFIG / "quad_thesis.yaml").airframe


@pytest.fixture(params=KERNELS)
def kernel(request) -> str:
    return request.param


def _params(airframe: Airframe, kernel: str, **kw) -> d.PlantParams:
    p = d.PlantParams(airframe, kernel=kernel, **kw)
    assert p.kernel_in_use == kernel
    return p


def _run(p, s, cmd, seconds, dt=0.001, dist=d.NO_DISTURBANCE):
    if not isinstance(cmd, RotorCommand):
        cmd = RotorCommand(tuple(cmd))
    for _ in range(round(seconds / dt)):
        s = d.step(p, s, cmd, dt, dist)
    return s


def _hover(p, z=5.0):
    return d.initial_state((0.0, 0.0, z), hover=True, params=p)


# --------------------------------------------------------------------------- hover, fall
def test_hover_holds_position_for_10_s(airframe, kernel):
    # GIVEN an airborne vehicle at the hover rotor speed
    p = _params(airframe, kernel)
    s = _hover(p)
    w = p.hover_omega_rpm
    # THEN the rotor speeds carry exactly the weight (eq. 2.20)
    assert 4 * airframe.c_t_n_per_rpm2 * w * w == pytest.approx(airframe.weight_n, rel=1e-12)
    # WHEN it flies 10 s with the hover command
    s = _run(p, s, (w, w, w, w), 10.0)
    # THEN it holds within 1 mm and stays level
    assert s.t_s == pytest.approx(10.0)
    assert max(abs(a - b) for a, b in zip(s.pos_enu_m, (0.0, 0.0, 5.0), strict=True)) < 1e-3
    assert max(map(abs, s.rate_flu_rad_s)) < 1e-9
    assert not s.on_ground


def test_minimum_speed_falls_at_expected_rate(airframe, kernel):
    # GIVEN an airborne vehicle at rest with all rotors at omega_b
    p = _params(airframe, kernel)
    wb = airframe.motor.omega_b_rpm
    s = dataclasses.replace(_hover(p, 50.0), omega_rpm=(wb, wb, wb, wb))
    # WHEN 1 s passes at omega_b
    s = _run(p, s, (wb, wb, wb, wb), 1.0)
    # THEN v_z = -(g - 4 C_T omega_b^2 / m) * 1 s, z = 50 - a/2
    a = airframe.gravity_m_s2 - 4 * airframe.c_t_n_per_rpm2 * wb**2 / airframe.mass_kg
    assert a > 8.0  # idle thrust is small: it really falls
    assert s.vel_enu_m_s[2] == pytest.approx(-a, rel=1e-9)
    assert s.pos_enu_m[2] == pytest.approx(50.0 - 0.5 * a, rel=1e-9)
    assert s.acc_enu_m_s2[2] == pytest.approx(-a, rel=1e-9)
    assert abs(s.vel_enu_m_s[0]) < 1e-12 and abs(s.vel_enu_m_s[1]) < 1e-12


def test_rotor_lag_is_first_order(airframe, kernel):
    # GIVEN rotors at 0 rpm, far from the ground plane (none)
    p = _params(airframe, kernel, ground_enabled=False)
    s = d.initial_state((0.0, 0.0, 0.0), params=p)
    c = 5000.0
    tm = airframe.motor.time_constant_s
    # WHEN commanded to 5000 rpm for one time constant
    s = _run(p, s, (c, c, c, c), 0.076)
    # THEN Omega = c (1 - e^-1)
    for o in s.omega_rpm:
        assert o == pytest.approx(c * (1.0 - math.exp(-0.076 / tm)), rel=1e-9)
    # AND a time-constant override is honoured
    p2 = _params(airframe, kernel, ground_enabled=False, motor_time_constant_s=0.02)
    s2 = _run(p2, d.initial_state(params=p2), (c, c, c, c), 0.02)
    assert s2.omega_rpm[0] == pytest.approx(c * (1.0 - math.exp(-1.0)), rel=1e-9)


# --------------------------------------------------------------------------- rotor signs
def _nudge(p, idx: tuple[int, ...], frac=0.02):
    w = p.hover_omega_rpm
    cmd = [w, w, w, w]
    for i in idx:
        cmd[i] = w * (1.0 + frac)
    s = dataclasses.replace(_hover(p), omega_rpm=tuple(cmd))
    return _run(p, s, cmd, 0.5)


def test_rotor_2_faster_rolls_positive_and_moves_minus_y(airframe, kernel):
    s = _nudge(_params(airframe, kernel), (1,))
    phi, theta, _ = d.to_vehicle_state(s).euler_rad
    # (its yaw torque couples a little pitch into the Euler angles: physical)
    assert phi > 0.05 and abs(theta) < 1e-2 * phi
    assert s.rate_flu_rad_s[0] > 0.0
    assert s.pos_enu_m[1] < -1e-3 and abs(s.pos_enu_m[0]) < 1e-2 * abs(s.pos_enu_m[1])


def test_rotor_3_faster_pitches_positive_and_moves_plus_x(airframe, kernel):
    s = _nudge(_params(airframe, kernel), (2,))
    phi, theta, _ = d.to_vehicle_state(s).euler_rad
    assert theta > 0.05 and abs(phi) < 1e-2 * theta
    assert s.pos_enu_m[0] > 1e-3 and abs(s.pos_enu_m[1]) < 1e-2 * s.pos_enu_m[0]


def test_rotors_1_and_3_faster_yaw_negative(airframe, kernel):
    s = _nudge(_params(airframe, kernel), (0, 2))
    assert s.rate_flu_rad_s[2] < -1e-3
    assert max(abs(s.rate_flu_rad_s[0]), abs(s.rate_flu_rad_s[1])) < 1e-9
    assert s.pos_enu_m[2] > 5.0  # more thrust: climbs


def test_rotors_2_and_4_faster_yaw_positive(airframe, kernel):
    s = _nudge(_params(airframe, kernel), (1, 3))
    assert s.rate_flu_rad_s[2] > 1e-3


def test_initial_angular_acceleration_matches_allocator_torques(airframe, kernel):
    # The plant's eq. 2.21-2.23 and the mixer's eq. 2.24 must agree (both geometries).
    for geometry in ("plus", "x"):
        af = dataclasses.replace(airframe, geometry=geometry)
        p = _params(af, kernel, ground_enabled=False)
        om = (4000.0, 4300.0, 3900.0, 4500.0)
        s = dataclasses.replace(_hover(p), omega_rpm=om)
        dt = 1e-5
        s1 = d.step(p, s, RotorCommand(om), dt)
        _, tau = Allocator(af).forward(om)
        inertia = af.inertia_kg_m2
        for i in range(3):
            assert s1.rate_flu_rad_s[i] / dt == pytest.approx(tau[i] / inertia[i], rel=1e-4)


def test_x_geometry_front_left_rotor_rolls_right_side_down_and_pitches_nose_up(airframe, kernel):
    # rotor 2 of the quad-X is front-left: more thrust there -> roll +, pitch - (nose up)
    af = dataclasses.replace(airframe, geometry="x")
    s = _nudge(_params(af, kernel), (1,))
    phi, theta, _ = d.to_vehicle_state(s).euler_rad
    assert phi > 0.02 and theta < -0.02
    # symmetric arms at 45 deg: equal magnitudes, up to the yaw / gyroscopic coupling
    assert phi == pytest.approx(-theta, rel=3e-2)


# --------------------------------------------------------------------------- invariants
def test_torque_free_spin_conserves_angular_momentum_and_energy(kernel):
    # GIVEN a clearly asymmetric body, rotors stopped, no ground, an off-axis spin
    af = Airframe(
        mass_kg=1.0,
        inertia_kg_m2=(0.01, 0.015, 0.025),
        rotor_inertia_kg_m2=3.8e-6,
        c_t_n_per_rpm2=1.4865e-7,
        c_h_nm_per_rpm2=2.925e-9,
        arm_length_m=0.22,
    )
    p = _params(af, kernel, ground_enabled=False)
    s = dataclasses.replace(
        d.initial_state((0.0, 0.0, 0.0), params=p), rate_flu_rad_s=(2.0, -1.0, 3.0)
    )
    inertia = np.array(af.inertia_kg_m2)

    def momentum(st):
        r = np.array(quat_to_rotation(st.q_flu_to_enu))
        return r @ (inertia * np.array(st.rate_flu_rad_s))

    def energy(st):
        w = np.array(st.rate_flu_rad_s)
        return 0.5 * float(w @ (inertia * w))

    l0, e0 = momentum(s), energy(s)
    # WHEN it tumbles freely for 3 s (it also falls: gravity does not torque it)
    s = _run(p, s, (0.0, 0.0, 0.0, 0.0), 3.0)
    # THEN the inertial angular momentum vector and the energy are unchanged
    assert np.linalg.norm(momentum(s) - l0) < 1e-8 * np.linalg.norm(l0)
    assert energy(s) == pytest.approx(e0, rel=1e-8)
    # AND the body rates really changed (the test would catch a frozen rotation)
    assert abs(s.rate_flu_rad_s[0] - 2.0) > 0.1
    assert math.sqrt(sum(c * c for c in s.q_flu_to_enu)) == pytest.approx(1.0, abs=1e-12)
    assert s.vel_enu_m_s[2] == pytest.approx(-af.gravity_m_s2 * 3.0, rel=1e-9)


def test_rk4_is_fourth_order(airframe, kernel):
    # GIVEN a rich manoeuvre: drag, rotor lag, gyroscopic coupling, disturbances
    af = dataclasses.replace(
        airframe, drag_force_n_s_m=(0.3, 0.2, 0.4), drag_torque_n_m_s=(0.01, 0.02, 0.015)
    )
    p = _params(af, kernel, ground_enabled=False)
    w = p.hover_omega_rpm
    s0 = dataclasses.replace(
        _hover(p, 10.0), vel_enu_m_s=(1.0, -0.5, 0.3), rate_flu_rad_s=(1.5, -1.0, 0.8)
    )
    cmd = RotorCommand((w * 1.3, w * 0.8, w * 1.1, w * 0.9))
    dist = d.Disturbance((0.5, -0.3, 0.2), (0.01, -0.02, 0.005))

    def final(dt):
        s = _run(p, s0, cmd, 1.0, dt, dist)
        return np.array(s.pos_enu_m + s.vel_enu_m_s + s.q_flu_to_enu + s.rate_flu_rad_s)

    ref = final(1.0 / 16000)
    errs = [np.linalg.norm(final(dt) - ref) for dt in (0.02, 0.01, 0.005)]
    # THEN halving dt divides the error by ~2^4
    for coarse, fine in zip(errs[:-1], errs[1:], strict=True):
        assert 14.0 < coarse / fine < 18.0


# --------------------------------------------------------------------------- ground
def test_starts_landed_and_rests_below_hover_thrust(airframe, kernel):
    p = _params(airframe, kernel)
    s = d.initial_state(params=p)
    assert s.on_ground and s.omega_rpm == (0.0, 0.0, 0.0, 0.0)
    w = 0.95 * p.hover_omega_rpm
    for _ in range(2000):
        s = d.step(p, s, RotorCommand((w, w, w, w)))
        assert s.pos_enu_m[2] == 0.0 and s.on_ground
    assert s.vel_enu_m_s == (0.0, 0.0, 0.0)
    assert s.omega_rpm[0] == pytest.approx(w, rel=1e-6)  # the rotors did spin up
    # an ideal accelerometer on the ground reads +g up (FLU)
    assert d.specific_force_flu(p, s) == pytest.approx((0.0, 0.0, airframe.gravity_m_s2))


def test_lifts_off_above_hover_thrust(airframe, kernel):
    p = _params(airframe, kernel)
    s = d.initial_state(params=p)
    w = 1.1 * p.hover_omega_rpm
    s = _run(p, s, (w, w, w, w), 2.0)
    assert not s.on_ground
    assert s.pos_enu_m[2] > 0.5 and s.vel_enu_m_s[2] > 0.0


def test_falls_to_the_ground_without_passing_through_or_bouncing(airframe, kernel):
    p = _params(airframe, kernel)
    s = d.initial_state((0.3, -0.2, 2.0), params=p)
    assert not s.on_ground
    landed_at = None
    for i in range(3000):
        s = d.step(p, s, RotorCommand((0.0, 0.0, 0.0, 0.0)))
        assert s.pos_enu_m[2] >= 0.0
        if s.on_ground and landed_at is None:
            landed_at = i
        if landed_at is not None:  # once down it stays down: no bounce
            assert s.on_ground and s.pos_enu_m[2] == 0.0 and s.vel_enu_m_s == (0.0, 0.0, 0.0)
    # free fall from 2 m takes sqrt(2 h / g)
    assert landed_at is not None
    assert landed_at * 1e-3 == pytest.approx(math.sqrt(2 * 2.0 / airframe.gravity_m_s2), abs=2e-3)
    assert s.pos_enu_m[:2] == pytest.approx((0.3, -0.2))


def test_touchdown_with_thrust_stops_vertical_motion(airframe, kernel):
    # descending at 1 m/s with more than hover thrust: touches down, no penetration
    p = _params(airframe, kernel)
    w = 1.05 * p.hover_omega_rpm
    s = dataclasses.replace(
        d.initial_state((0.0, 0.0, 0.0005), params=p), vel_enu_m_s=(0.0, 0.0, -1.0)
    )
    s = dataclasses.replace(s, omega_rpm=(w, w, w, w))
    s = d.step(p, s, RotorCommand((w, w, w, w)))
    assert s.pos_enu_m[2] == 0.0 and s.vel_enu_m_s[2] >= 0.0 and not s.on_ground
    s = _run(p, s, (w, w, w, w), 0.5)
    assert s.pos_enu_m[2] > 0.0


def test_without_ground_plane_it_falls_below_zero(airframe, kernel):
    p = _params(airframe, kernel, ground_enabled=False)
    s = _run(p, d.initial_state(params=p), (0.0, 0.0, 0.0, 0.0), 1.0)
    assert s.pos_enu_m[2] == pytest.approx(-0.5 * airframe.gravity_m_s2, rel=1e-9)


# --------------------------------------------------------------------------- true plant
def test_mass_scale_changes_the_response(airframe, kernel):
    p = _params(airframe, kernel, mass_scale=1.2)
    w = airframe.hover_omega_rpm  # the nominal hover speed no longer carries the weight
    s = dataclasses.replace(_hover(p, 20.0), omega_rpm=(w, w, w, w))
    s = _run(p, s, (w, w, w, w), 1.0)
    g = airframe.gravity_m_s2
    assert s.vel_enu_m_s[2] == pytest.approx(g / 1.2 - g, rel=1e-9)
    assert p.hover_omega_rpm == pytest.approx(w * math.sqrt(1.2))


def test_inertia_scale_changes_the_response(airframe, kernel):
    rates = []
    for scale in (1.0, 2.0):
        p = _params(airframe, kernel, inertia_scale=scale)
        rates.append(_nudge(p, (1,), frac=0.01).rate_flu_rad_s[0])
    assert rates[1] / rates[0] == pytest.approx(0.5, rel=2e-2)


def test_disturbance_force_and_torque_act_the_right_way(airframe, kernel):
    p = _params(airframe, kernel)
    w = p.hover_omega_rpm
    f = (0.5, -0.25, 0.0)
    s = _run(p, _hover(p), (w, w, w, w), 1.0, dist=d.Disturbance(force_enu_n=f))
    m = airframe.mass_kg
    assert s.pos_enu_m[0] == pytest.approx(0.5 * f[0] / m, rel=1e-9)
    assert s.pos_enu_m[1] == pytest.approx(0.5 * f[1] / m, rel=1e-9)
    assert s.pos_enu_m[2] == pytest.approx(5.0, abs=1e-9)
    assert d.specific_force_flu(p, s)[0] == pytest.approx(f[0] / m, rel=1e-9)
    s = _run(p, _hover(p), (w, w, w, w), 0.1, dist=d.Disturbance(torque_flu_n_m=(0.0, 0.0, 0.01)))
    assert s.rate_flu_rad_s[2] == pytest.approx(0.01 / airframe.inertia_kg_m2[2] * 0.1, rel=1e-9)


def test_drag_decays_velocity_and_rates(airframe, kernel):
    af = dataclasses.replace(
        airframe, drag_force_n_s_m=(0.5, 0.5, 0.5), drag_torque_n_m_s=(0.01, 0.01, 0.01)
    )
    p = _params(af, kernel, ground_enabled=False)
    w = p.hover_omega_rpm
    s = dataclasses.replace(_hover(p), vel_enu_m_s=(2.0, 0.0, 0.0), rate_flu_rad_s=(0.0, 0.0, 1.0))
    s = _run(p, s, (w, w, w, w), 1.0)
    assert s.vel_enu_m_s[0] == pytest.approx(2.0 * math.exp(-0.5 / af.mass_kg), rel=1e-8)
    assert s.rate_flu_rad_s[2] == pytest.approx(math.exp(-0.01 / af.inertia_kg_m2[2]), rel=1e-8)


def test_gyroscopic_torque_follows_eq_2_25(airframe, kernel):
    # net CCW rotor spin (1 and 3 faster) with a roll rate p gives tau_theta = J_m p (pi/30) sum
    p = _params(airframe, kernel, ground_enabled=False)
    om = (6000.0, 2000.0, 6000.0, 2000.0)
    s = dataclasses.replace(_hover(p), omega_rpm=om, rate_flu_rad_s=(1.0, 0.0, 0.0))
    dt = 1e-6
    s1 = d.step(p, s, RotorCommand(om), dt)
    jm = airframe.rotor_inertia_kg_m2
    expected = jm * 1.0 * math.pi / 30.0 * (6000 + 6000 - 2000 - 2000) / airframe.inertia_kg_m2[1]
    assert s1.rate_flu_rad_s[1] / dt == pytest.approx(expected, rel=1e-4)
    # and a pitch rate q gives tau_phi = J_m q (pi/30) (-O1 - O3 + O2 + O4)
    s = dataclasses.replace(s, rate_flu_rad_s=(0.0, 1.0, 0.0))
    s1 = d.step(p, s, RotorCommand(om), dt)
    expected = jm * 1.0 * math.pi / 30.0 * (-6000 - 6000 + 2000 + 2000) / airframe.inertia_kg_m2[0]
    assert s1.rate_flu_rad_s[0] / dt == pytest.approx(expected, rel=1e-4)


# --------------------------------------------------------------------------- bad input
def test_non_finite_rotor_command_is_treated_as_zero(airframe, kernel):
    p = _params(airframe, kernel)
    w = p.hover_omega_rpm
    bad = (math.nan, math.inf, -math.inf, w)
    ref = (0.0, 0.0, 0.0, w)
    s_bad = s_ref = _hover(p)
    for _ in range(1000):
        s_bad = d.step(p, s_bad, RotorCommand(bad))
        s_ref = d.step(p, s_ref, RotorCommand(ref))
    assert s_bad == s_ref
    flat = s_bad.pos_enu_m + s_bad.vel_enu_m_s + s_bad.q_flu_to_enu + s_bad.rate_flu_rad_s
    assert all(math.isfinite(v) for v in flat + s_bad.omega_rpm + s_bad.acc_enu_m_s2)


def test_non_finite_disturbance_is_ignored(airframe, kernel):
    p = _params(airframe, kernel)
    w = p.hover_omega_rpm
    bad = d.Disturbance((math.nan, math.inf, 0.2), (-math.inf, 0.0, math.nan))
    good = d.Disturbance((0.0, 0.0, 0.2), (0.0, 0.0, 0.0))
    assert _run(p, _hover(p), (w,) * 4, 0.2, dist=bad) == _run(
        p, _hover(p), (w,) * 4, 0.2, dist=good
    )


def test_rotor_command_is_clamped_to_omega_max(airframe, kernel):
    p = _params(airframe, kernel, ground_enabled=False)
    s = _run(p, d.initial_state(params=p), (1e9, 1e9, 1e9, -5.0), 2.0)
    om_max = airframe.motor.omega_max_rpm
    assert max(s.omega_rpm[:3]) <= om_max and s.omega_rpm[0] == pytest.approx(om_max, rel=1e-9)
    assert s.omega_rpm[3] == 0.0


def test_bad_dt_and_initial_states_are_refused(airframe, kernel):
    p = _params(airframe, kernel)
    s = _hover(p)
    for dt in (0.0, -1e-3, math.nan, math.inf):
        with pytest.raises(ValueError):
            d.step(p, s, RotorCommand(s.omega_rpm), dt)
    with pytest.raises(ValueError):
        d.initial_state((0.0, 0.0, -1.0), params=p)
    with pytest.raises(ValueError):
        d.initial_state((0.0, 0.0, 0.0), hover=True, params=p)
    with pytest.raises(ValueError):
        d.initial_state((0.0, 0.0, 5.0), hover=True)
    with pytest.raises(ValueError):
        d.PlantParams(airframe, mass_scale=0.0)
    with pytest.raises(ValueError):
        d.PlantParams(airframe, motor_time_constant_s=math.nan)


# --------------------------------------------------------------------------- views, records
def test_vehicle_state_view_and_specific_force(airframe, kernel):
    p = _params(airframe, kernel)
    s = d.initial_state((1.0, 2.0, 3.0), yaw_rad=0.7, hover=True, params=p)
    vs = d.to_vehicle_state(s)
    assert vs.pos_enu_m == (1.0, 2.0, 3.0) and vs.euler_rad == pytest.approx((0.0, 0.0, 0.7))
    s = d.step(p, s, RotorCommand(s.omega_rpm))
    assert d.specific_force_flu(p, s) == pytest.approx((0.0, 0.0, airframe.gravity_m_s2))
    # free fall with rotors stopped: the accelerometer reads zero
    s = d.step(p, d.initial_state((0.0, 0.0, 10.0), params=p), RotorCommand((0.0,) * 4))
    assert d.specific_force_flu(p, s) == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)


def test_params_pickle_and_replace(airframe):
    p = d.PlantParams(airframe, mass_scale=1.2, kernel="python")
    q = pickle.loads(pickle.dumps(p))
    assert q == p and q.kernel_in_use == "python" and q.mass_kg == pytest.approx(1.2 * 1.023)
    r = dataclasses.replace(p, inertia_scale=2.0)
    assert r.inertia_kg_m2[0] == pytest.approx(2 * airframe.inertia_kg_m2[0])


def test_env_var_forces_python_kernel(airframe, monkeypatch):
    monkeypatch.setenv(d.NO_NUMBA_ENV, "1")
    assert d.PlantParams(airframe).kernel_in_use == "python"


@pytest.mark.skipif("numba" not in KERNELS, reason="numba not installed")
def test_numba_and_python_kernels_agree(airframe):
    # GIVEN the same manoeuvre (random commands, disturbances, ground touch) on both kernels
    af = dataclasses.replace(airframe, drag_force_n_s_m=(0.1, 0.1, 0.2))
    pp = d.PlantParams(af, kernel="python")
    pn = d.PlantParams(af, kernel="numba")
    assert pn.kernel_in_use == "numba"
    rng = np.random.default_rng(7)
    sp = sn = d.initial_state(params=pp)
    w = pp.hover_omega_rpm
    for i in range(3000):
        cmd = RotorCommand(tuple(float(x) for x in w * (1.0 + 0.3 * rng.standard_normal(4))))
        dist = d.Disturbance(
            tuple(rng.standard_normal(3) * 0.2), tuple(rng.standard_normal(3) * 1e-3)
        )
        if i % 500 == 0:
            cmd = RotorCommand((math.nan, 1e9, -1.0, w))
        sp = d.step(pp, sp, cmd, 0.001, dist)
        sn = d.step(pn, sn, cmd, 0.001, dist)
        assert sp.on_ground == sn.on_ground
    a = np.array(sp.pos_enu_m + sp.vel_enu_m_s + sp.q_flu_to_enu + sp.rate_flu_rad_s + sp.omega_rpm)
    b = np.array(sn.pos_enu_m + sn.vel_enu_m_s + sn.q_flu_to_enu + sn.rate_flu_rad_s + sn.omega_rpm)
    assert np.allclose(a, b, rtol=1e-9, atol=1e-9)
    # AND the numba path accepts ints and falls back on containers it cannot convert
    s_int = d.step(pn, d.initial_state(params=pn), RotorCommand((0, 0, 0, 0)))  # type: ignore[arg-type]
    assert s_int.on_ground
    s_list = d.step(pn, sn, RotorCommand([w, w, w, w]))  # type: ignore[arg-type]
    assert s_list == d.step(pp, sn, RotorCommand((w, w, w, w)))


_CMD = st.floats(allow_nan=True, allow_infinity=True) | st.floats(-1e3, 1e4)


@settings(max_examples=60, deadline=None)
@given(
    omega=st.tuples(*(st.floats(0.0, 9034.6) for _ in range(4))),
    cmd=st.tuples(_CMD, _CMD, _CMD, _CMD),
    rates=st.tuples(*(st.floats(-30.0, 30.0) for _ in range(3))),
    quat=st.tuples(*(st.floats(-1.0, 1.0) for _ in range(4))).filter(
        lambda q: sum(c * c for c in q) > 1e-3
    ),
    z=st.floats(0.0, 3.0),
    vz=st.floats(-10.0, 10.0),
    on_ground=st.booleans(),
    kern=st.sampled_from(KERNELS),
)
def test_any_step_keeps_the_state_physical(omega, cmd, rates, quat, z, vz, on_ground, kern):
    af = load_quad_config(CONFIG / "quad_thesis.yaml").airframe
    p = d.PlantParams(af, kernel=kern)
    n = math.sqrt(sum(c * c for c in quat))
    q = tuple(c / n for c in quat)
    s = d.PlantState(0.0, (0.0, 0.0, z), (0.0, 0.0, vz), q, rates, omega, on_ground=on_ground)
    for _ in range(20):
        s = d.step(p, s, RotorCommand(cmd))
        flat = s.pos_enu_m + s.vel_enu_m_s + s.q_flu_to_enu + s.rate_flu_rad_s + s.acc_enu_m_s2
        assert all(math.isfinite(v) for v in flat + s.omega_rpm)
        assert sum(c * c for c in s.q_flu_to_enu) == pytest.approx(1.0, abs=1e-12)
        assert s.pos_enu_m[2] >= 0.0
        assert all(0.0 <= o <= af.motor.omega_max_rpm for o in s.omega_rpm)
        if s.on_ground:
            assert s.pos_enu_m[2] == 0.0 and s.vel_enu_m_s == (0.0, 0.0, 0.0)


def test_on_ground_flag_above_the_plane_does_not_teleport(airframe, kernel):
    p = _params(airframe, kernel)
    s = d.PlantState(0.0, (0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0,) * 3,
                     (0.0,) * 4, on_ground=True)  # fmt: skip
    s = d.step(p, s, RotorCommand((0.0,) * 4))
    assert s.pos_enu_m[2] == pytest.approx(1.0 - 0.5 * airframe.gravity_m_s2 * 1e-6)
    assert not s.on_ground


def test_closed_loop_take_off_through_the_allocator(airframe, kernel):
    # GIVEN a landed vehicle, the real mixer and a plain PD altitude/attitude law
    p = _params(airframe, kernel)
    alloc = Allocator(airframe)
    s = d.initial_state(params=p)
    m, g = airframe.mass_kg, airframe.gravity_m_s2
    ix, iy, iz = airframe.inertia_kg_m2
    gust = d.Disturbance(force_enu_n=(0.3, 0.0, 0.0), torque_flu_n_m=(0.02, -0.01, 0.005))
    for k in range(6000):
        vs = d.to_vehicle_state(s)
        z, vz = vs.pos_enu_m[2], vs.vel_enu_m_s[2]
        (phi, theta, psi), (pr, qr, rr) = vs.euler_rad, vs.rate_flu_rad_s
        u1 = m * (g + 4.0 * (1.0 - z) - 3.0 * vz)
        tau = (
            -ix * (100 * phi + 20 * pr),
            -iy * (100 * theta + 20 * qr),
            -iz * (20 * psi + 9 * rr),
        )
        rc = alloc.allocate(TorqueCommand(u1, tau))
        s = d.step(p, s, rc, 0.001, gust if 2000 <= k < 2500 else d.NO_DISTURBANCE)
    # THEN it took off, rejected the gust and holds 1 m, level
    assert not s.on_ground
    assert s.pos_enu_m[2] == pytest.approx(1.0, abs=0.02)
    assert max(abs(a) for a in d.to_vehicle_state(s).euler_rad) < 0.01


def test_requesting_an_unavailable_or_unknown_kernel_fails_clearly(airframe):
    if "numba" not in KERNELS:
        with pytest.raises(ValueError, match="numba"):
            d.PlantParams(airframe, kernel="numba")
    with pytest.raises(ValueError, match="kernel"):
        d.PlantParams(airframe, kernel="fortran")  # type: ignore[arg-type]
