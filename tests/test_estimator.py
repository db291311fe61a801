"""Tests of the virtual Pixhawk's honest estimator (sitl_plant/vehicle/estimator.py).

The truth is generated here, independently of the estimator: a smooth, differentially
flat quadcopter trajectory (position, yaw) gives the attitude that makes the specific
force lie along body -z, the body rates follow from consecutive attitudes. The sensor
readings come from the plant's own sensor models (sitl_plant.sensors, seeded), so the
estimator is tested against the noise it meets in the virtual vehicle.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from autopilot.frames import (
    euler_zyx_from_quat,
    frd_to_flu,
    ned_to_enu,
    q_frd_ned_to_flu_enu,
    quat_from_euler_zyx,
    quat_mul,
    quat_rotate_inverse,
    rotation_to_quat,
)
from autopilot.types import GpsSample, SensorSample
from autopilot.yamlio import ConfigError, load_dataclass
from sitl_plant.sensors import (
    PROFILES,
    NoiseChannel,
    SensorConfig,
    SensorSuite,
    Truth,
)
from sitl_plant.vehicle.estimator import Estimator, EstimatorConfig, EstimatorOutput

RATE_HZ = 250.0
DT = 1.0 / RATE_HZ
G = 9.81
GPS_DELAY_S = 0.2

# The acceptance flight's noise: the plant's "default" profile (accel 0.05 m/s^2, gyro
# 0.01 rad/s, mag 0.005 G, baro 0.1 m, white), plus a gyro turn-on bias, and GPS as noisy
# as the issue says real receivers are (0.35 m horizontal, 0.5 m vertical, 0.1 m/s).
FLIGHT_PROFILE = dataclasses.replace(
    PROFILES["default"],
    name="flight",
    gyro=NoiseChannel(sigma=0.01, turn_on_sigma=0.005),
    gps_h=NoiseChannel(sigma=0.35),
    gps_v=NoiseChannel(sigma=0.5),
    gps_vel=NoiseChannel(sigma=0.1),
)


# --------------------------------------------------------------------------- truth
@dataclass(frozen=True)
class Trajectory:
    """Truth on the IMU grid, MAVLink frames; arrays of shape (N, 3) / (N, 4)."""

    t: np.ndarray
    pos_ned: np.ndarray
    vel_ned: np.ndarray
    q_frd_ned: np.ndarray
    rate_frd: np.ndarray
    f_frd: np.ndarray  # specific force

    def truth(self, k: int) -> Truth:
        """Sample k as the sensor models' Truth (thesis frames, via autopilot.frames)."""
        return Truth(
            t_s=float(self.t[k]),
            pos_enu_m=ned_to_enu(tuple(self.pos_ned[k])),
            vel_enu_m_s=ned_to_enu(tuple(self.vel_ned[k])),
            q_flu_to_enu=q_frd_ned_to_flu_enu(tuple(self.q_frd_ned[k])),
            rate_flu_rad_s=frd_to_flu(tuple(self.rate_frd[k])),
            specific_force_flu_m_s2=frd_to_flu(tuple(self.f_frd[k])),
        )


def _smoothstep(u: np.ndarray) -> np.ndarray:
    u = np.clip(u, 0.0, 1.0)
    return u**3 * (10.0 - 15.0 * u + 6.0 * u * u)


def flat_trajectory(pos_ned: np.ndarray, yaw: np.ndarray, t: np.ndarray) -> Trajectory:
    """Attitude, rates and specific force of a quadrotor flying ``pos_ned(t)``, ``yaw(t)``."""
    vel = np.gradient(pos_ned, t, axis=0, edge_order=2)
    acc = np.gradient(vel, t, axis=0, edge_order=2)
    f_ned = acc - np.array([0.0, 0.0, G])  # specific force = a - g
    b3 = -f_ned / np.linalg.norm(f_ned, axis=1, keepdims=True)  # body z (down) axis
    c = np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], axis=1)
    b2 = np.cross(b3, c)
    b2 /= np.linalg.norm(b2, axis=1, keepdims=True)
    b1 = np.cross(b2, b3)
    rot = np.stack([b1, b2, b3], axis=2)  # columns: body axes in NED
    q = np.array([rotation_to_quat(tuple(map(tuple, r))) for r in rot])
    # body rate over (t[k-1], t[k]]: q[k] = q[k-1] * exp(omega dt / 2)
    q_prev = np.vstack([q[:1], q[:-1]])
    dq = np.array(
        [quat_mul((a[0], -a[1], -a[2], -a[3]), tuple(b)) for a, b in zip(q_prev, q, strict=True)]
    )
    dq *= np.sign(dq[:, :1] + 1e-300)
    vn = np.linalg.norm(dq[:, 1:], axis=1)
    ang = 2.0 * np.arctan2(vn, dq[:, 0])
    dts = np.diff(t, prepend=t[0] - (t[1] - t[0]))
    scale = np.where(vn > 1e-12, ang / np.maximum(vn, 1e-300), 2.0) / dts
    rate = dq[:, 1:] * scale[:, None]
    rate[0] = rate[1]
    f_frd = np.einsum("nji,nj->ni", rot, f_ned)  # R^T f
    return Trajectory(t, pos_ned, vel, q, rate, f_frd)


def flight(duration_s: float, hover_s: float = 3.0, scale: float = 1.0) -> Trajectory:
    """On the ground at home for hover_s, then climb to 5 m and fly Lissajous figures."""
    n = int(round(duration_s * RATE_HZ))
    t = (np.arange(n) + 1) * DT
    env = _smoothstep((t - hover_s) / 5.0)
    tt = t - hover_s
    pn = scale * 4.0 * np.sin(0.5 * tt) * env
    pe = scale * 3.0 * np.sin(0.7 * tt + 0.3) * env - scale * 3.0 * math.sin(0.3) * env
    pd = -5.0 * env - 1.0 * np.sin(0.4 * tt) * env
    yaw = 0.5 + 0.8 * np.sin(0.15 * tt) * env
    return flat_trajectory(np.stack([pn, pe, pd], axis=1), yaw, t)


def spin(
    duration_s: float, rate_frd: tuple[float, float, float], rest_s: float = 3.0
) -> Trajectory:
    """At rest, level, for rest_s; then rotating at constant body rates, in place."""
    n = int(round(duration_s * RATE_HZ))
    t = (np.arange(n) + 1) * DT
    w = np.asarray(rate_frd, dtype=float)
    wn = float(np.linalg.norm(w))
    half = 0.5 * wn * DT
    step = (math.cos(half), *(w / wn * math.sin(half)))
    rates = np.where((t > rest_s)[:, None], w, 0.0)
    qs = np.empty((n, 4))
    q = (1.0, 0.0, 0.0, 0.0)
    for k in range(n):
        if t[k] > rest_s:
            q = quat_mul(q, step)  # exact for a constant rate
        qs[k] = q
    f = np.array([quat_rotate_inverse(tuple(qk), (0.0, 0.0, -G)) for qk in qs])
    z = np.zeros((n, 3))
    return Trajectory(t, z, z, qs, rates, f)


# --------------------------------------------------------------------------- running
@dataclass
class Run:
    traj: Trajectory
    outs: list[EstimatorOutput]
    est: Estimator

    def pos_err(self) -> np.ndarray:
        p = np.array([o.pos_ned_m for o in self.outs])
        return np.linalg.norm(p - self.traj.pos_ned, axis=1)

    def vel_err(self) -> np.ndarray:
        v = np.array([o.vel_ned_m_s for o in self.outs])
        return np.linalg.norm(v - self.traj.vel_ned, axis=1)

    def att_err_deg(self) -> np.ndarray:
        q = np.array([o.q_frd_to_ned for o in self.outs])
        dot = np.abs(np.sum(q * self.traj.q_frd_ned, axis=1))
        return np.degrees(2.0 * np.arccos(np.clip(dot, -1.0, 1.0)))

    def after(self, t0: float) -> np.ndarray:
        return self.traj.t >= t0


def run(
    traj: Trajectory,
    seed: int = 1,
    profile=FLIGHT_PROFILE,
    est_cfg: EstimatorConfig | None = None,
    gps_delay_s: float = GPS_DELAY_S,
    gps_t_is_arrival: bool = True,
    gps_outage: tuple[float, float] | None = None,
) -> Run:
    """Fly the estimator through the sensor models along ``traj``."""
    scfg = SensorConfig(gps_delay_s=gps_delay_s)
    suite = SensorSuite(profile, scfg, np.random.default_rng(seed), imu_period_s=DT)
    if est_cfg is None:
        est_cfg = EstimatorConfig(
            home_lat_deg=scfg.home_lat_deg,
            home_lon_deg=scfg.home_lon_deg,
            home_alt_m=scfg.home_alt_m,
            mag_declination_deg=scfg.mag_declination_deg,
            mag_inclination_deg=scfg.mag_inclination_deg,
            gps_delay_s=gps_delay_s,
        )
    est = Estimator(est_cfg)
    outs = []
    for k in range(len(traj.t)):
        truth = traj.truth(k)
        est.update_sensors(suite.sample(truth))
        fix = suite.gps(truth)
        if fix is not None:
            if gps_t_is_arrival:  # as over HIL_GPS: time_usec is the send time
                fix = dataclasses.replace(fix, t_s=truth.t_s)
            if gps_outage is None or not gps_outage[0] <= truth.t_s < gps_outage[1]:
                est.update_gps(fix)
        outs.append(est.output())
    return Run(traj, outs, est)


def level_sample(t: float, **kw) -> SensorSample:
    """An ideal sample at rest, level, heading north, at home (default sensor config)."""
    scfg = SensorConfig()
    mag = scfg.mag_field_ned_gauss
    base = dict(
        t_s=t,
        accel_frd_m_s2=(0.0, 0.0, -G),
        gyro_frd_rad_s=(0.0, 0.0, 0.0),
        mag_frd_gauss=mag,
        abs_pressure_hpa=1013.25 * (1.0 - 0.0065 * scfg.home_alt_m / 288.15) ** 5.255877,
        pressure_alt_m=scfg.home_alt_m,
        temperature_c=15.0,
    )
    base.update(kw)
    return SensorSample(**base)


def home_fix(t: float, **kw) -> GpsSample:
    scfg = SensorConfig()
    base = dict(
        t_s=t, lat_deg=scfg.home_lat_deg, lon_deg=scfg.home_lon_deg,
        alt_msl_m=scfg.home_alt_m, vel_ned_m_s=(0.0, 0.0, 0.0),
    )  # fmt: skip
    base.update(kw)
    return GpsSample(**base)


def default_cfg(**kw) -> EstimatorConfig:
    scfg = SensorConfig()
    base = dict(
        mag_declination_deg=scfg.mag_declination_deg,
        mag_inclination_deg=scfg.mag_inclination_deg,
    )
    base.update(kw)
    return EstimatorConfig(**base)


def finite(out: EstimatorOutput) -> bool:
    vals = (*out.pos_ned_m, *out.vel_ned_m_s, *out.q_frd_to_ned, *out.rate_frd_rad_s)
    return all(math.isfinite(v) for v in (*vals, *out.acc_ned_m_s2, out.t_s))


def converged_at_rest(seconds: float = 4.0, cfg: EstimatorConfig | None = None) -> Estimator:
    """An estimator fed ideal at-rest samples and home fixes until aligned and aided."""
    est = Estimator(cfg or default_cfg())
    n = int(seconds * RATE_HZ)
    for k in range(1, n + 1):
        t = k * DT
        est.update_sensors(level_sample(t))
        if k % 25 == 0:
            est.update_gps(home_fix(t))
    return est


# --------------------------------------------------------------------------- at rest
def test_at_rest_converges_to_level_attitude_and_home():
    # GIVEN a vehicle at rest on the ground at home, default sensor noise, GPS delayed 0.2 s
    r = run(spin(12.0, (0.0, 0.0, 1.0), rest_s=1e9), seed=3)
    att, pos, vel = r.att_err_deg(), r.pos_err(), r.vel_err()
    valid_att = np.array([o.attitude_valid for o in r.outs])
    valid_pos = np.array([o.position_valid for o in r.outs])
    # THEN it is not valid before the alignment phase ends ...
    cfg = r.est._cfg
    assert not valid_att[r.traj.t < cfg.att_init_time_s - 0.01].any()
    assert not valid_pos[r.traj.t < cfg.att_init_time_s - 0.01].any()
    # ... valid soon after, and stays level at home
    late = r.after(4.0)
    assert valid_att[late].all() and valid_pos[late].all()
    assert att[late].max() < 0.5
    assert pos[late].max() < 0.3
    assert vel[late].max() < 0.2  # GPS velocity noise is 0.1 m/s per axis
    assert np.sqrt(np.mean(vel[late] ** 2)) < 0.1
    last = r.outs[-1]
    assert finite(last)
    assert abs(last.rate_frd_rad_s[2]) < 0.01


def test_first_sample_aligns_a_tilted_vehicle_and_heading():
    # GIVEN a vehicle at rest rolled 20 deg, pitched -10 deg, heading 130 deg (NED)
    q_ned = quat_from_euler_zyx(math.radians(20.0), math.radians(-10.0), math.radians(130.0))
    traj = spin(6.0, (0.0, 0.0, 1.0), rest_s=1e9)
    traj = dataclasses.replace(
        traj,
        q_frd_ned=np.tile(q_ned, (len(traj.t), 1)),
        f_frd=np.tile(quat_rotate_inverse(q_ned, (0.0, 0.0, -G)), (len(traj.t), 1)),
    )
    r = run(traj, seed=4)
    # THEN the attitude is right within a few degrees from the first sample on (one noisy
    # mag sample sets the heading), and within a degree after one second
    assert r.att_err_deg().max() < 3.0
    assert r.att_err_deg()[r.after(1.0)].max() < 1.0
    roll, pitch, yaw = euler_zyx_from_quat(r.outs[-1].q_frd_to_ned)
    assert math.degrees(roll) == pytest.approx(20.0, abs=0.7)
    assert math.degrees(pitch) == pytest.approx(-10.0, abs=0.7)
    assert math.degrees(yaw) == pytest.approx(130.0, abs=1.0)


@pytest.mark.parametrize(
    "rates", [(0.5, 0.0, 0.0), (0.0, -0.4, 0.0), (0.0, 0.0, 0.8), (0.3, -0.25, 0.6)]
)
def test_attitude_tracks_constant_rates_within_one_degree(rates):
    # GIVEN a vehicle that rests 3 s, then turns at constant body rates for 15 s
    r = run(spin(18.0, rates, rest_s=3.0), seed=5)
    att = r.att_err_deg()
    # THEN the attitude error stays below 1 deg once aligned (tumbling through any tilt)
    assert att[r.after(2.5)].max() < 1.0
    # and the reported body rate is the true one (gyro bias removed)
    rate = np.array([o.rate_frd_rad_s for o in r.outs])
    late = r.after(6.0)
    assert np.abs(rate[late] - r.traj.rate_frd[late]).mean(axis=0).max() < 0.01


def test_constant_rotation_is_not_mistaken_for_gyro_bias():
    # GIVEN a vehicle that turns slowly (0.05 rad/s, within the bias clamp) from boot,
    # with gyros that have no bias (so that any bias estimate is an error)
    r = run(spin(15.0, (0.0, 0.0, 0.05), rest_s=0.0), seed=6, profile=PROFILES["default"])
    rate = np.array([o.rate_frd_rad_s for o in r.outs])
    # THEN the yaw rate is reported, not calibrated away, and the attitude tracks
    assert abs(np.mean(rate[r.after(5.0), 2] - 0.05)) < 0.003  # gyro noise averages out
    assert r.att_err_deg()[r.after(5.0)].max() < 1.0


# --------------------------------------------------------------------------- flight
@pytest.mark.parametrize("profile", [PROFILES["default"], FLIGHT_PROFILE], ids=lambda p: p.name)
def test_60s_flight_position_within_0p3m_attitude_within_1deg(profile):
    # GIVEN a 60 s flight (take-off, Lissajous figures up to 2.7 m/s^2 and 15 deg tilt,
    # yaw changes), GPS at 10 Hz delayed 0.2 s, no access to the truth
    r = run(flight(60.0), seed=7, profile=profile)
    conv = r.after(5.0)
    pos, att = r.pos_err(), r.att_err_deg()
    # THEN after convergence the position stays within 0.3 m and the attitude within 1 deg
    assert pos[conv].max() < 0.3, f"max position error {pos[conv].max():.3f} m"
    assert att[conv].max() < 1.0, f"max attitude error {att[conv].max():.3f} deg"
    assert r.vel_err()[conv].max() < 0.5
    assert all(o.attitude_valid and o.position_valid and o.velocity_valid for o in r.outs[1250:])
    c = r.est.counters()
    assert c.gps_innov_rejected == 0 and c.numeric_resets == 0 and c.gps_resets == 1


def test_gps_delay_compensation_matters():
    # GIVEN the same flight with GPS delayed 0.2 s
    traj = flight(30.0)
    good = run(traj, seed=8)
    # WHEN the estimator is told there is no delay (and the fix carries its send time)
    blind_cfg = dataclasses.replace(good.est._cfg, gps_delay_s=0.0)
    blind = run(traj, seed=8, est_cfg=blind_cfg)
    # WHEN the fix carries its time of validity (in-process use), no configured delay
    stamped = run(traj, seed=8, est_cfg=blind_cfg, gps_t_is_arrival=False)
    conv = good.after(5.0)
    rms = [np.sqrt(np.mean(x.pos_err()[conv] ** 2)) for x in (good, blind, stamped)]
    # THEN compensating the delay is much better than ignoring it, either way it is known
    assert rms[1] > 2.0 * rms[0]
    assert rms[2] == pytest.approx(rms[0], rel=0.05)


def test_vertical_accelerometer_bias_is_estimated():
    # GIVEN a flight whose accelerometer reads 0.3 m/s^2 too much along body z
    traj = flight(40.0)
    shifted = dataclasses.replace(traj, f_frd=traj.f_frd + np.array([0.0, 0.0, 0.3]))
    r = run(shifted, seed=9)
    # THEN the height is still right (the bias state takes it) after a few seconds
    pos = np.array([o.pos_ned_m for o in r.outs])
    err_d = np.abs(pos[:, 2] - traj.pos_ned[:, 2])
    assert err_d[r.after(10.0)].max() < 0.3
    assert np.abs(np.array([o.acc_ned_m_s2 for o in r.outs])[r.after(10.0)] - np.gradient(
        traj.vel_ned, traj.t, axis=0)[r.after(10.0)]).mean() < 0.2  # fmt: skip


# --------------------------------------------------------------------------- GPS loss, gates
def test_gps_outage_keeps_output_finite_then_marks_position_invalid_and_recovers():
    # GIVEN a hovering flight whose GPS is lost from t = 20 s to t = 32 s
    traj = flight(45.0, scale=0.0)
    r = run(traj, seed=10, gps_outage=(20.0, 32.0))
    cfg = r.est._cfg
    valid = np.array([o.position_valid for o in r.outs])
    t = traj.t
    # THEN every output is finite
    assert all(finite(o) for o in r.outs)
    # position stays valid a while (dead reckoning), then becomes invalid ...
    assert valid[(t > 15.0) & (t < 20.0 + cfg.gps_timeout_s - 0.5)].all()
    assert not valid[(t > 20.0 + cfg.gps_timeout_s + 0.2) & (t < 32.0)].any()
    # ... the attitude stays valid and right without GPS
    assert all(o.attitude_valid for o in r.outs[1000:])
    assert r.att_err_deg()[(t > 20.0) & (t < 32.0)].max() < 1.5
    # ... the dead-reckoned position stays near the truth (bounded drift)
    assert r.pos_err()[(t > 20.0) & (t < 32.0)].max() < 3.0
    # and after GPS returns it is valid and accurate again
    back = t > 32.0 + cfg.gps_check_time_s + 1.0
    assert valid[back].all()
    assert r.pos_err()[back].max() < 0.3
    assert r.est.counters().gps_resets == 2


@pytest.mark.parametrize(
    "bad",
    [{"fix_type": 2}, {"satellites": 5}, {"eph_m": 3.5}, {"epv_m": 5.5}],
    ids=["fix2", "sats5", "eph3.5", "epv5.5"],
)
def test_poor_gps_never_gives_a_valid_position(bad):
    est = Estimator(default_cfg())
    for k in range(1, 1500):
        t = k * DT
        est.update_sensors(level_sample(t))
        if k % 25 == 0:
            est.update_gps(home_fix(t, **bad))
    out = est.output()
    assert out.attitude_valid and not out.position_valid and not out.velocity_valid
    assert est.counters().gps_unfit == 1499 // 25
    # the same fixes at the PX4 limits are accepted
    est = converged_at_rest()
    assert est.output().position_valid


def test_gps_needs_the_check_time_before_it_is_used():
    cfg = default_cfg(gps_check_time_s=1.0)
    est = Estimator(cfg)
    first_valid = None
    for k in range(1, 1500):
        t = k * DT
        est.update_sensors(level_sample(t))
        if k % 25 == 0 and t >= 3.0:  # GPS appears at t = 3 s
            est.update_gps(home_fix(t))
        if first_valid is None and est.output().position_valid:
            first_valid = t
    assert first_valid is not None and 4.0 - 1e-6 <= first_valid <= 4.0 + 0.11


def test_gps_jump_is_gated_and_counted():
    est = converged_at_rest()
    # a fix 50 m north of the truth
    t = est.output().t_s
    est.update_sensors(level_sample(t + DT))
    est.update_gps(home_fix(t + DT, lat_deg=SensorConfig().home_lat_deg + 50.0 / 111_195.0))
    out = est.output()
    assert est.counters().gps_innov_rejected >= 1
    assert math.hypot(out.pos_ned_m[0], out.pos_ned_m[1]) < 0.05


# --------------------------------------------------------------------------- bad input
BAD_VALUES = [math.nan, math.inf, -math.inf, 1e300]


@pytest.mark.parametrize("value", BAD_VALUES, ids=repr)
@pytest.mark.parametrize(
    ("field", "counter"),
    [
        ("accel", "imu_rejected"),
        ("gyro", "imu_rejected"),
        ("mag", "mag_rejected"),
        ("pressure", "baro_rejected"),
        ("t_s", "time_rejected"),
    ],
)
def test_non_finite_sensor_input_is_rejected_and_counted(field, counter, value):
    est = converged_at_rest()
    before = est.output()
    t = before.t_s + DT
    for axis in range(3 if field in ("accel", "gyro", "mag") else 1):
        if field == "t_s":
            s = level_sample(value)
        elif field == "pressure":
            s = level_sample(t, abs_pressure_hpa=value)
        else:
            key = {"accel": "accel_frd_m_s2", "gyro": "gyro_frd_rad_s", "mag": "mag_frd_gauss"}
            vec = list(getattr(level_sample(t), key[field]))
            vec[axis] = value
            s = level_sample(t, **{key[field]: tuple(vec)})
        est.update_sensors(s)
        t += DT
    n_bad = 3 if field in ("accel", "gyro", "mag") else 1
    assert getattr(est.counters(), counter) == n_bad
    out = est.output()
    assert finite(out)
    assert out.attitude_valid and out.position_valid
    # the filter keeps working on the next good samples
    for _ in range(50):
        est.update_sensors(level_sample(t))
        t += DT
    assert finite(est.output())
    assert abs(est.output().q_frd_to_ned[0]) > 0.9999


@pytest.mark.parametrize("value", BAD_VALUES, ids=repr)
@pytest.mark.parametrize("field", ["t_s", "lat_deg", "lon_deg", "alt_msl_m", "vel", "eph_m"])
def test_non_finite_gps_input_is_rejected_and_counted(field, value):
    est = converged_at_rest()
    t = est.output().t_s
    kw = {"vel_ned_m_s": (0.0, value, 0.0)} if field == "vel" else {field: value}
    est.update_gps(home_fix(t, **kw))
    assert est.counters().gps_rejected == 1
    out = est.output()
    assert finite(out) and out.position_valid


def test_all_nan_sample_from_boot_never_produces_non_finite_output():
    est = Estimator(default_cfg())
    nan3 = (math.nan,) * 3
    for k in range(1, 100):
        est.update_sensors(level_sample(k * DT, accel_frd_m_s2=nan3, gyro_frd_rad_s=nan3,
                                        mag_frd_gauss=nan3, abs_pressure_hpa=math.nan))  # fmt: skip
        est.update_gps(home_fix(k * DT, lat_deg=math.nan))
    out = est.output()
    assert finite(out) and not out.attitude_valid and not out.position_valid
    assert est.counters().imu_rejected == 99


def test_time_going_backwards_and_gaps():
    est = converged_at_rest()
    t = est.output().t_s
    est.update_sensors(level_sample(t))  # same time
    est.update_sensors(level_sample(t - 0.5))  # backwards
    assert est.counters().time_rejected == 2
    est.update_sensors(level_sample(t + 3.0))  # a 3 s gap is integrated as max_dt_s
    assert est.counters().dt_clamped == 1
    assert finite(est.output())


def test_disturbed_magnetometer_is_not_used():
    est = converged_at_rest()
    t = est.output().t_s
    yaw0 = euler_zyx_from_quat(est.output().q_frd_to_ned)[2]
    # a field rotated into the horizontal plane (inclination 0 instead of 63.6 deg)
    for _ in range(500):
        t += DT
        est.update_sensors(level_sample(t, mag_frd_gauss=(0.0, 0.4, 0.0)))
    assert est.counters().mag_disturbed == 500
    yaw1 = euler_zyx_from_quat(est.output().q_frd_to_ned)[2]
    assert abs(yaw1 - yaw0) < math.radians(0.2)


def test_stale_imu_fields_are_not_integrated():
    est = converged_at_rest()
    t = est.output().t_s
    q = est.output().q_frd_to_ned
    # a frame whose accel/gyro bits are clear carries no fresh IMU reading
    est.update_sensors(level_sample(t + DT, gyro_frd_rad_s=(5.0, 0.0, 0.0), fields_updated=0x1BC0))
    assert est.output().q_frd_to_ned == q


# --------------------------------------------------------------------------- API, frames, config
def test_output_to_vehicle_state_uses_thesis_frames():
    # heading east (NED yaw 90 deg), 10 deg right roll, 5 deg nose up
    q = quat_from_euler_zyx(math.radians(10.0), math.radians(5.0), math.radians(90.0))
    out = EstimatorOutput(
        t_s=1.5, pos_ned_m=(1.0, 2.0, -3.0), vel_ned_m_s=(0.1, 0.2, -0.3), q_frd_to_ned=q,
        rate_frd_rad_s=(0.01, 0.02, 0.03), acc_ned_m_s2=(0.0, 0.5, 1.0),
        attitude_valid=True, velocity_valid=True, position_valid=True,
    )  # fmt: skip
    vs = out.to_vehicle_state()
    assert vs.t_s == 1.5
    assert vs.pos_enu_m == (2.0, 1.0, 3.0)
    assert vs.vel_enu_m_s == (0.2, 0.1, 0.3)
    assert vs.acc_enu_m_s2 == (0.5, 0.0, -1.0)
    assert vs.rate_flu_rad_s == (0.01, -0.02, -0.03)
    phi, theta, psi = vs.euler_rad  # eq. 2.9: phi = roll, theta = -pitch, psi = 90 deg - yaw
    assert math.degrees(phi) == pytest.approx(10.0)
    assert math.degrees(theta) == pytest.approx(-5.0)
    assert math.degrees(psi) == pytest.approx(0.0, abs=1e-9)
    assert vs.q_flu_to_enu == q_frd_ned_to_flu_enu(q)
    with pytest.raises(dataclasses.FrozenInstanceError):
        out.t_s = 2.0  # type: ignore[misc]


def test_reset_and_determinism():
    traj = flight(8.0)
    a = run(traj, seed=11)
    b = run(traj, seed=11)
    assert [o for o in a.outs] == [o for o in b.outs]
    a.est.reset()
    out = a.est.output()
    assert not out.attitude_valid and not out.position_valid
    assert out.q_frd_to_ned == (1.0, 0.0, 0.0, 0.0) and out.pos_ned_m == (0.0, 0.0, 0.0)
    assert a.est.counters().gps_resets == 0


def test_config_loads_from_yaml_with_located_errors(tmp_path):
    good = tmp_path / "est.yaml"
    good.write_text("home_alt_m: 500.0\ngps_delay_s: 0.2\natt_kp_acc: 0.3\nacc_gate_m_s2: 2\n")
    cfg = load_dataclass(EstimatorConfig, good)
    assert cfg.home_alt_m == 500.0 and cfg.gps_delay_s == 0.2 and cfg.acc_gate_m_s2 == 2.0
    Estimator(cfg)
    bad = tmp_path / "bad.yaml"
    bad.write_text("home_alt_m: 500.0\ngps_dealy_s: 0.2\n")
    with pytest.raises(ConfigError, match=r"bad.yaml:2:1: gps_dealy_s: unknown key.*gps_delay_s"):
        load_dataclass(EstimatorConfig, bad)
    neg = tmp_path / "neg.yaml"
    neg.write_text("att_kp_acc: -1.0\n")
    with pytest.raises(ConfigError, match=r"neg.yaml:1:13: att_kp_acc"):
        load_dataclass(EstimatorConfig, neg)
    with pytest.raises(ValueError, match="finite"):
        EstimatorConfig(home_alt_m=math.nan)


# --------------------------------------------------------------------------- property: finite
_any_float = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-20.0, max_value=20.0),
    st.sampled_from([0.0, -G, 1e-300, 1e300, math.nan, math.inf]),
)
_vec = st.tuples(_any_float, _any_float, _any_float)


@st.composite
def _event(draw):
    if draw(st.booleans()):
        return (
            "sensor",
            dict(
                dt=draw(st.sampled_from([DT, 0.0, -DT, 0.2, 10.0, math.nan])),
                accel_frd_m_s2=draw(_vec),
                gyro_frd_rad_s=draw(_vec),
                mag_frd_gauss=draw(_vec),
                abs_pressure_hpa=draw(_any_float),
                fields_updated=draw(st.sampled_from([0x1BFF, 0x3F, 0x1C0, 0x1A00, 0])),
            ),
        )
    return (
        "gps",
        dict(
            lat_deg=draw(st.one_of(_any_float, st.just(SensorConfig().home_lat_deg))),
            lon_deg=draw(st.one_of(_any_float, st.just(SensorConfig().home_lon_deg))),
            alt_msl_m=draw(st.one_of(_any_float, st.just(SensorConfig().home_alt_m))),
            vel_ned_m_s=draw(_vec),
            eph_m=draw(_any_float),
            epv_m=draw(_any_float),
            fix_type=draw(st.integers(0, 6)),
            satellites=draw(st.integers(0, 30)),
        ),
    )


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(events=st.lists(_event(), min_size=1, max_size=25))
def test_no_input_sequence_makes_the_output_non_finite(events):
    est = converged_at_rest(2.5)
    t = est.output().t_s
    for kind, kw in events:
        if kind == "sensor":
            dt = kw.pop("dt")
            t = t + dt if math.isfinite(dt) else t
            est.update_sensors(level_sample(t if math.isfinite(dt) else dt, **kw))
        else:
            est.update_gps(home_fix(t, **kw))
        out = est.output()
        assert finite(out)
        assert math.isclose(sum(v * v for v in out.q_frd_to_ned), 1.0, rel_tol=1e-9)
    # and it still works on good data afterwards
    for _ in range(10):
        t += DT
        est.update_sensors(level_sample(t))
    assert finite(est.output())


def test_numerical_guard_restarts_instead_of_publishing_non_finite_state():
    # white-box: no input reaches this (inputs are bounded); force a broken internal state
    est = converged_at_rest()
    t = est.output().t_s
    est._vn = math.inf
    est.update_sensors(level_sample(t + DT))
    assert est.counters().numeric_resets == 1
    out = est.output()
    assert finite(out) and not out.attitude_valid and not out.position_valid
    # it re-aligns on the next samples
    for k in range(2, 800):
        est.update_sensors(level_sample(t + k * DT))
    assert est.output().attitude_valid
