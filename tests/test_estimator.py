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

# noise of the acceptance flight: the default profile, but GPS as noisy as the issue says
FLIGHT_PROFILE = dataclasses.replace(
    PROFILES["default"],
    name="flight",
    accel=NoiseChannel(sigma=0.05, turn_on_sigma=0.05),
    gyro=NoiseChannel(sigma=0.01, turn_on_sigma=0.003),
    gps_h=NoiseChannel(sigma=0.4),
    gps_v=NoiseChannel(sigma=0.6),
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
    dq = np.array([quat_mul((a[0], -a[1], -a[2], -a[3]), tuple(b)) for a, b in zip(q_prev, q)])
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


def spin(duration_s: float, rate_frd: tuple[float, float, float], q0=(1.0, 0, 0, 0)) -> Trajectory:
    """At rest in position, rotating at constant body rates (exact quaternion steps)."""
    n = int(round(duration_s * RATE_HZ))
    t = (np.arange(n) + 1) * DT
    w = np.asarray(rate_frd, dtype=float)
    wn = float(np.linalg.norm(w))
    half = 0.5 * wn * DT
    step = (math.cos(half), *(w / wn * math.sin(half)))
    qs = np.empty((n, 4))
    q = tuple(float(v) for v in q0)
    for k in range(n):
        q = quat_mul(q, step)
        qs[k] = q
    f_ned = (0.0, 0.0, -G)
    f = np.array([quat_rotate_inverse(tuple(qk), f_ned) for qk in qs])
    z = np.zeros((n, 3))
    return Trajectory(t, z, z, qs, np.tile(w, (n, 1)), f)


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
