"""Sensor models: at rest, under rotation and climb, noise statistics, rates (pure)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.frames import EARTH_RADIUS_M, euler_zyx_to_rotation, quat_from_euler_zyx
from autopilot.types import RotorCommand
from sitl_plant.dynamics import PlantParams, initial_state, specific_force_flu, step
from sitl_plant.sensors import (
    FIELDS_ACCEL,
    FIELDS_ALL_BUT_DIFF,
    FIELDS_BARO,
    FIELDS_GYRO,
    FIELDS_MAG,
    PROFILES,
    NoiseChannel,
    SensorConfig,
    SensorSuite,
    Truth,
    isa_altitude_m,
    isa_pressure_hpa,
    isa_temperature_c,
    profile_by_name,
)

PERIOD = 0.004
CFG = SensorConfig()


def truth_of(params: PlantParams, s) -> Truth:
    return Truth(
        s.t_s, s.pos_enu_m, s.vel_enu_m_s, s.q_flu_to_enu, s.rate_flu_rad_s,
        specific_force_flu(params, s),
    )  # fmt: skip


def suite(profile: str = "ideal", seed: int = 0, **cfg) -> SensorSuite:
    return SensorSuite(PROFILES[profile], SensorConfig(**cfg), np.random.default_rng(seed), PERIOD)


def mag_ned() -> np.ndarray:
    # Hand-computed from the definition: H = F cos I, (H cos D, H sin D, F sin I).
    f, inc, dec = 0.484, math.radians(63.6), math.radians(3.2)
    return np.array(
        [f * math.cos(inc) * math.cos(dec), f * math.cos(inc) * math.sin(dec), f * math.sin(inc)]
    )


# ----------------------------------------------------------------------------- ISA
def test_isa_matches_the_standard_atmosphere_table():
    # ISO 2533 table values: 500 m -> 954.61 hPa, 1000 m -> 898.76 hPa, 15 / 8.5 degC.
    assert isa_pressure_hpa(0.0) == pytest.approx(1013.25, abs=1e-9)
    assert isa_pressure_hpa(500.0) == pytest.approx(954.61, abs=0.02)
    assert isa_pressure_hpa(1000.0) == pytest.approx(898.76, abs=0.02)
    assert isa_temperature_c(0.0) == pytest.approx(15.0)
    assert isa_temperature_c(1000.0) == pytest.approx(8.5)
    assert isa_altitude_m(isa_pressure_hpa(488.0)) == pytest.approx(488.0, abs=1e-6)


# ----------------------------------------------------------------------------- at rest
@pytest.fixture
def resting(quad_config):
    params = PlantParams(quad_config.airframe)
    # psi = pi/2 (ENU): body x points north, so FRD coincides with NED.
    s = initial_state((0.0, 0.0, 0.0), yaw_rad=math.pi / 2, params=params)
    assert s.on_ground
    return params, s


def test_at_rest_default_profile_statistics(resting):
    params, s = resting
    sens = suite("default", seed=3)
    n = 4000
    acc, gyr, mag, alt = [], [], [], []
    for k in range(n):
        s = step(params, s, RotorCommand((0.0, 0.0, 0.0, 0.0)), PERIOD)
        out = sens.sample(truth_of(params, s))
        acc.append(out.accel_frd_m_s2)
        gyr.append(out.gyro_frd_rad_s)
        mag.append(out.mag_frd_gauss)
        alt.append(out.pressure_alt_m)
        assert out.fields_updated == FIELDS_ALL_BUT_DIFF == 0x1BFF
        assert k == 0 or out.t_s > 0
    acc, gyr, mag, alt = map(np.asarray, (acc, gyr, mag, alt))
    g = params.airframe.gravity_m_s2
    se = 3.0 / math.sqrt(n)  # 3 sigma of the mean, in units of sigma
    np.testing.assert_allclose(acc.mean(0), [0.0, 0.0, -g], atol=0.05 * se)
    np.testing.assert_allclose(gyr.mean(0), 0.0, atol=0.01 * se)
    np.testing.assert_allclose(mag.mean(0), mag_ned(), atol=0.005 * se)
    assert alt.mean() == pytest.approx(488.0, abs=0.1 * se)
    # per-sample spread is the jMAVSim figure
    np.testing.assert_allclose(acc.std(0), 0.05, rtol=0.08)
    np.testing.assert_allclose(gyr.std(0), 0.01, rtol=0.08)
    np.testing.assert_allclose(mag.std(0), 0.005, rtol=0.08)
    assert alt.std() == pytest.approx(0.1, rel=0.08)
    # and +-3 sigma holds for (nearly) every sample
    assert np.mean(np.abs(acc[:, 2] + g) > 3 * 0.05) < 0.01


def test_at_rest_ideal_is_exact(resting):
    params, s = resting
    sens = suite("ideal")
    out = sens.sample(truth_of(params, s))
    g = params.airframe.gravity_m_s2
    assert out.accel_frd_m_s2 == pytest.approx((0.0, 0.0, -g), abs=1e-12)
    assert out.gyro_frd_rad_s == (0.0, 0.0, 0.0)
    np.testing.assert_allclose(out.mag_frd_gauss, mag_ned(), atol=1e-12)
    p_hand = 1013.25 * (1.0 - 0.0065 * 488.0 / 288.15) ** 5.255877
    assert out.abs_pressure_hpa == pytest.approx(p_hand, rel=1e-12)
    assert out.pressure_alt_m == pytest.approx(488.0, abs=1e-6)
    assert out.temperature_c == pytest.approx(15.0 - 0.0065 * 488.0)
    fix = sens.gps(truth_of(params, s))
    assert fix is not None
    assert (fix.lat_deg, fix.lon_deg, fix.alt_msl_m) == pytest.approx(
        (CFG.home_lat_deg, CFG.home_lon_deg, CFG.home_alt_m), abs=1e-12
    )
    assert fix.vel_ned_m_s == (0.0, 0.0, 0.0)
    assert fix.fix_type == 3 and fix.satellites >= 10
    assert (fix.eph_m, fix.epv_m) == (0.3, 0.4)


def test_configured_field_and_home_are_used():
    sens = suite("ideal", mag_inclination_deg=0.0, mag_declination_deg=90.0,
                 mag_intensity_gauss=0.5, home_alt_m=1000.0)  # fmt: skip
    q = quat_from_euler_zyx(0.0, 0.0, math.pi / 2)  # FRD == NED
    out = sens.sample(Truth(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), q, (0.0,) * 3, (0, 0, 9.81)))
    # horizontal field pointing east
    np.testing.assert_allclose(out.mag_frd_gauss, (0.0, 0.5, 0.0), atol=1e-12)
    assert out.abs_pressure_hpa == pytest.approx(898.76, abs=0.02)


# ----------------------------------------------------------------------------- motion
def test_rotated_and_moving_sensors_agree_with_truth_in_frd_ned():
    phi, theta, psi = math.radians(20.0), math.radians(-10.0), math.radians(30.0)
    q = quat_from_euler_zyx(phi, theta, psi)
    rate_flu = (0.3, -0.2, 0.5)
    f_flu = (0.4, -0.7, 11.0)
    pos_enu = (10.0, 20.0, 5.0)
    vel_enu = (1.0, 2.0, 3.0)
    sens = suite("ideal")
    tr = Truth(0.0, pos_enu, vel_enu, q, rate_flu, f_flu)
    out = sens.sample(tr)
    # FRD = (x, -y, -z) of FLU
    assert out.gyro_frd_rad_s == pytest.approx((0.3, 0.2, -0.5))
    assert out.accel_frd_m_s2 == pytest.approx((0.4, 0.7, -11.0))
    # mag: independent chain through NED Euler angles (roll, -pitch, pi/2 - yaw)
    r_ned = np.array(euler_zyx_to_rotation(phi, -theta, math.pi / 2 - psi))
    np.testing.assert_allclose(out.mag_frd_gauss, r_ned.T @ mag_ned(), atol=1e-12)
    assert out.pressure_alt_m == pytest.approx(493.0, abs=1e-6)
    fix = sens.gps(tr)
    lat0 = math.radians(CFG.home_lat_deg)
    assert fix.lat_deg == pytest.approx(
        CFG.home_lat_deg + math.degrees(20.0 / EARTH_RADIUS_M), abs=1e-9
    )
    assert fix.lon_deg == pytest.approx(
        CFG.home_lon_deg + math.degrees(10.0 / (EARTH_RADIUS_M * math.cos(lat0))), abs=1e-9
    )
    assert fix.alt_msl_m == pytest.approx(493.0)
    assert fix.vel_ned_m_s == pytest.approx((2.0, 1.0, -3.0))


def test_climb_baro_and_gps_follow_the_plant(quad_config):
    params = PlantParams(quad_config.airframe)
    s = initial_state((0.0, 0.0, 0.0), params=params)
    w = 1.2 * params.hover_omega_rpm
    sens = suite("ideal")
    prev_alt = None
    for _ in range(500):  # 2 s
        for _ in range(4):
            s = step(params, s, RotorCommand((w, w, w, w)), 0.001)
        out = sens.sample(truth_of(params, s))
        fix = sens.gps(truth_of(params, s))
        assert out.pressure_alt_m == pytest.approx(488.0 + s.pos_enu_m[2], abs=1e-6)
        if fix is not None:
            assert fix.alt_msl_m == pytest.approx(488.0 + s.pos_enu_m[2], abs=1e-9)
            assert fix.vel_ned_m_s[2] == pytest.approx(-s.vel_enu_m_s[2], abs=1e-12)
        if prev_alt is not None and not s.on_ground:
            assert out.pressure_alt_m > prev_alt
        prev_alt = out.pressure_alt_m
    assert s.pos_enu_m[2] > 1.0
    # climbing with constant thrust: the accelerometer reads thrust/m, body up
    f = sens.sample(truth_of(params, s)).accel_frd_m_s2
    thrust_acc = 4 * quad_config.airframe.c_t_n_per_rpm2 * w**2 / params.mass_kg
    assert f[2] == pytest.approx(-thrust_acc, rel=1e-3)


# ----------------------------------------------------------------------------- noise models
def test_gazebo_profile_densities_turn_on_bias_and_determinism():
    q = quat_from_euler_zyx(0.0, 0.0, math.pi / 2)
    tr = lambda t: Truth(t, (0.0,) * 3, (0.0,) * 3, q, (0.0,) * 3, (0.0, 0.0, 9.81))  # noqa: E731
    a = suite("gazebo", seed=11)
    b = suite("gazebo", seed=11)
    c = suite("gazebo", seed=12)
    ga = np.array([a.sample(tr(k * PERIOD)).gyro_frd_rad_s for k in range(3000)])
    gb = np.array([b.sample(tr(k * PERIOD)).gyro_frd_rad_s for k in range(3000)])
    gc = np.array([c.sample(tr(k * PERIOD)).gyro_frd_rad_s for k in range(3000)])
    np.testing.assert_array_equal(ga, gb)  # same seed, same stream
    assert not np.allclose(ga, gc)
    # white part: density / sqrt(dt); successive differences remove the slow bias
    sigma = 0.0003394 / math.sqrt(PERIOD)
    np.testing.assert_allclose(np.diff(ga, axis=0).std(0) / math.sqrt(2), sigma, rtol=0.08)
    # turn-on bias (sigma 0.0087 rad/s) dominates the mean and differs per seed
    assert np.max(np.abs(ga.mean(0) - gc.mean(0))) > 5 * sigma / math.sqrt(3000)


def test_bias_gauss_markov_discretisation():
    rw = NoiseChannel(bias_rw=0.1)
    assert rw.bias_step(0.25) == (1.0, pytest.approx(0.1 * 0.5))
    gm = NoiseChannel(bias_rw=0.1, bias_tau_s=10.0)
    phi, sb = gm.bias_step(0.01)
    assert phi == pytest.approx(math.exp(-0.001))
    # stationary variance sigma_b^2 / (1 - phi^2) = rw^2 tau / 2
    assert sb**2 / (1 - phi**2) == pytest.approx(0.1**2 * 10.0 / 2)
    with pytest.raises(ValueError, match="sigma"):
        NoiseChannel(sigma=float("nan"))


def test_random_walk_grows_like_sqrt_time():
    ch_profile = PROFILES["ideal"].__class__("rw", accel=NoiseChannel(bias_rw=0.02))
    finals = []
    for seed in range(200):
        s = SensorSuite(ch_profile, CFG, np.random.default_rng(seed), PERIOD)
        for k in range(251):  # 1 s
            out = s.sample(
                Truth(k * PERIOD, (0.0,) * 3, (0.0,) * 3, (1, 0, 0, 0), (0.0,) * 3, (0, 0, 0))
            )
        finals.append(out.accel_frd_m_s2[0])
    assert np.std(finals) == pytest.approx(0.02 * 1.0, rel=0.15)


def test_gazebo_rates_set_fields_updated_groups():
    sens = suite("gazebo")
    q = (1.0, 0.0, 0.0, 0.0)
    n_mag = n_baro = 0
    for k in range(250):  # 1 s at 250 Hz
        f = sens.sample(Truth(k * PERIOD, (0.0,) * 3, (0.0,) * 3, q, (0.0,) * 3, (0, 0, 9.81)))
        assert f.fields_updated & (FIELDS_ACCEL | FIELDS_GYRO) == FIELDS_ACCEL | FIELDS_GYRO
        n_mag += (f.fields_updated & FIELDS_MAG) == FIELDS_MAG
        n_baro += (f.fields_updated & FIELDS_BARO) == FIELDS_BARO
        assert f.fields_updated & FIELDS_MAG in (0, FIELDS_MAG)  # groups all-or-nothing
        assert f.fields_updated & FIELDS_BARO in (0, FIELDS_BARO)
    # 100 Hz is not a multiple of 4 ms: refreshes land on the next frame after due
    assert 80 <= n_mag <= 100
    assert n_baro == 50


def test_gps_rate_and_delay():
    sens = suite("ideal", gps_rate_hz=10.0, gps_delay_s=0.2)
    q = (1.0, 0.0, 0.0, 0.0)
    fixes = []
    for k in range(501):  # 2 s
        t = k * PERIOD
        fix = sens.gps(Truth(t, (0.0, 0.0, t), (0.0,) * 3, q, (0.0,) * 3, (0, 0, 9.81)))
        if fix is not None:
            fixes.append((t, fix))
    assert len(fixes) == 19  # 10 Hz over 2 s, the first 0.2 s held back by the delay
    for t, fix in fixes:
        assert t - fix.t_s == pytest.approx(0.2, abs=PERIOD)
        assert fix.alt_msl_m == pytest.approx(488.0 + fix.t_s)  # measured, not reported, time


def test_bad_configuration_is_rejected():
    with pytest.raises(ValueError, match="gps_satellites"):
        SensorConfig(gps_satellites=4)
    with pytest.raises(ValueError, match="home lat"):
        SensorConfig(home_lat_deg=91.0)
    with pytest.raises(ValueError, match="unknown sensor profile"):
        profile_by_name("noisy")
