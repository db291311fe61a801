"""The virtual Pixhawk's honest estimator: HIL_SENSOR + HIL_GPS -> attitude, velocity, position.

It sees only what a real flight controller sees (IMU, magnetometer, barometer, GPS) and
never the plant's truth. It is a pure module: time comes from the samples, there is no
clock, socket, logging or global state, and the same inputs give the same outputs.

Interface (used by the virtual Pixhawk runner)
----------------------------------------------
``EstimatorConfig``
    Frozen dataclass of noise assumptions, gains, home (lat, lon, alt) and the Earth
    magnetic field's declination/inclination; loadable with
    ``autopilot.yamlio.load_dataclass(EstimatorConfig, path)``.
``EstimatorOutput``
    Frozen: ``t_s``, ``pos_ned_m``, ``vel_ned_m_s``, ``q_frd_to_ned`` (w, x, y, z),
    ``rate_frd_rad_s``, ``acc_ned_m_s2``, ``attitude_valid``, ``velocity_valid``,
    ``position_valid``; ``to_vehicle_state()`` converts it to the thesis frames
    (:class:`autopilot.types.VehicleState`) through :mod:`autopilot.frames` only.
``Estimator(config)``
    ``update_sensors(SensorSample)`` (IMU + mag + baro, body FRD; ``t_s`` is the sample
    time), ``update_gps(GpsSample)``, ``output() -> EstimatorOutput``, ``reset()``, and
    ``counters() -> EstimatorCounters`` (rejected samples, for telemetry and tests).

Algorithm (see ``docs/estimator.md``)
-------------------------------------
* Attitude: explicit complementary filter on the quaternion (Mahony, Hamel & Pflimlin,
  IEEE TAC 2008), structured like PX4's ``attitude_estimator_q``. The first sample
  aligns the attitude from accel (tilt) and mag (heading); a high-gain phase of
  ``att_init_time_s`` follows, and if the vehicle stays still through it the mean gyro
  reading becomes the gyro bias. Afterwards the magnetometer corrects heading only
  (about the NED down axis, minus the declination) and an integral term tracks the
  gyro bias. Tilt is corrected against gravity by the accelerometer only while GPS
  does not aid the filter; with GPS it is *velocity aided*: the horizontal NED
  accelerometer bias that the velocity filter estimates is, to first order, the
  attitude error ``dtheta x f``, so it is moved into the attitude (and out of the bias,
  leaving the filter's prediction unchanged) at rate ``att_k_vel``. This is what an
  EKF's GPS-velocity update does to its tilt states; accelerations do not bias it.
* Translation: three decoupled linear Kalman filters in NED. North and east each carry
  (position, velocity, accelerometer bias); down also carries the barometer offset.
  The NED acceleration ``R(q) f + g - b`` drives the prediction at the IMU rate (plain
  floats); the covariance is propagated in closed form only at measurement events.
  Barometer samples are averaged and fused every ``baro_fuse_period_s``; the baro holds
  the height the vehicle booted at (home altitude), GPS height corrects it slowly.
* GPS delay: a fix is taken as valid at ``arrival - gps_delay_s`` (PX4
  ``EKF2_GPS_DELAY`` semantics: HIL_GPS ``time_usec`` is the send time), or at its
  ``t_s`` when that is older (an in-process sample that carries its time of validity);
  arrival is the newest sensor sample's time. The innovation is formed against
  the buffered estimate at that time (interpolated, plus the later corrections), and
  the correction is propagated to the present through the filter's transition matrix.
* Validity, as PX4: ``attitude_valid`` (latched) once the alignment phase has passed and
  the accelerometer agrees with the estimate (or GPS aids it); ``position_valid``/``velocity_valid``
  while GPS with fix >= 3, >= 6 satellites, eph <= 3 m and epv <= 5 m has been fused
  continuously for ``gps_check_time_s`` and the newest fusion is younger than
  ``gps_timeout_s`` (PX4 ``EKF2_NOAID_TOUT``). Without GPS the horizontal filter fuses a
  weak "hold last position" pseudo-measurement (as EKF2 does) so it stays bounded.
* Bad input: a sample group (IMU, mag, baro, GPS) with a non-finite or physically
  impossible value, or a time that does not increase, is ignored and counted; the
  output can never become non-finite.

Frames: MAVLink NED / FRD everywhere inside; quaternions (w, x, y, z) rotate FRD into NED.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from autopilot.frames import (
    euler_zyx_from_quat,
    frd_to_flu,
    geodetic_to_ned,
    ned_to_enu,
    q_frd_ned_to_flu_enu,
)
from autopilot.types import GpsSample, Quat, SensorSample, Vec3, VehicleState

_POS = {"gt": 0.0}
_NONNEG = {"ge": 0.0}

#: HIL_SENSOR ``fields_updated`` groups (a group counts only if all its bits are set).
IMU_FIELDS = 0x3F
MAG_FIELDS = 0x1C0
BARO_FIELDS = 0x1A00

# Physical plausibility limits; anything beyond is treated like a non-finite value.
_ACCEL_MAX_M_S2 = 2000.0
_GYRO_MAX_RAD_S = 100.0
_MAG_MAX_GAUSS = 100.0
_PRESSURE_RANGE_HPA = (1.0, 1200.0)
_POS_ABS_MAX_M = 1.0e7
# At-rest gyro calibration during the alignment: tolerated deviation of one sample from
# the first (about 8 sigma of the default sensors' noise).
_CAL_RATE_TOL_RAD_S = 0.08
_CAL_ACC_TOL_M_S2 = 0.5
# ... and of the mean over the second half of the window from that over the first half
# (a turn at 0.01 rad/s moves a 0.2 G horizontal field by 0.002 G in 1 s).
_CAL_ACC_MEAN_TOL_M_S2 = 0.05
_CAL_MAG_MEAN_TOL_GAUSS = 0.002
_VEL_ABS_MAX_M_S = 1.0e3

# ISA barometric formula (the one PX4's baro driver uses): h = T0/L * (1 - (p/p0)^(R L / g M)).
_ISA_P0_HPA = 1013.25
_ISA_H_SCALE_M = 288.15 / 0.0065
_ISA_EXP = 0.190263


@dataclass(frozen=True, slots=True)
class EstimatorConfig:
    """Noise assumptions, gains and reference values of :class:`Estimator`.

    Attributes
    ----------
    home_lat_deg, home_lon_deg : float
        Origin of the local NED frame [deg] (WGS-84).
    home_alt_m : float
        Altitude of the origin [m] above mean sea level.
    mag_declination_deg : float
        Earth-field declination [deg], east of true north positive.
    mag_inclination_deg : float
        Earth-field inclination [deg], down positive; used to reject disturbed mag samples.
        Home and field default to ``sitl_plant.sensors.SensorConfig``'s (PX4 SITL's Zurich).
    mag_inclination_gate_deg : float
        A mag sample whose inclination differs more than this [deg] is not used.
    gravity_m_s2 : float
        Gravity [m/s^2] in the prediction (a = R f + g).
    att_kp_acc, att_kp_mag : float
        Complementary-filter gains [rad/s per rad] of the accel (tilt) and mag (heading)
        corrections in normal operation.
    att_kp_init : float
        Gain [rad/s per rad] of both corrections during the alignment phase.
    att_init_time_s : float
        Length of the high-gain alignment phase [s]; attitude is valid after it. If the
        vehicle stays at rest through it, the mean gyro reading becomes the gyro bias.
    att_ki : float
        Gyro-bias integral gain [1/s per rad].
    gyro_bias_max_rad_s : float
        Clamp of each gyro-bias estimate [rad/s].
    att_valid_err_deg : float
        Attitude is declared valid only if accel and estimate agree within this [deg].
    acc_gate_m_s2 : float
        The accel tilt correction (used without GPS) is skipped while |specific force|
        differs from g by more than this [m/s^2] (manoeuvres, free fall, impacts).
    att_k_vel : float
        Rate [1/s] at which, while GPS aids the filter, the horizontal NED accelerometer
        bias estimated by the velocity filter is moved into the attitude as a tilt
        correction (velocity-aided tilt; replaces the accel-vs-gravity correction).
    accel_noise_m_s2_rthz : float
        Velocity random walk [m/s^2/sqrt(Hz)]: accelerometer noise plus the effect of
        attitude error and vibration on the NED acceleration.
    accel_bias_rw_m_s3_rthz : float
        Random walk [m/s^3/sqrt(Hz)] of the NED accelerometer-bias states.
    accel_bias_init_m_s2 : float
        Initial 1-sigma [m/s^2] of the accelerometer-bias states.
    accel_bias_max_m_s2 : float
        Clamp of each accelerometer-bias estimate [m/s^2].
    baro_noise_m : float
        1-sigma [m] of one barometer height sample.
    start_alt_sigma_m : float
        1-sigma [m] of the assumption that the vehicle boots at home altitude. The
        barometer holds that height; GPS height corrects it slowly (through the baro
        offset), or resets it when it disagrees by more than ``gps_gate_sigma``.
    baro_offset_rw_m_rthz : float
        Random walk [m/sqrt(Hz)] of the barometer offset against GPS altitude.
    baro_fuse_period_s : float
        Barometer samples are averaged and fused once per this period [s].
    baro_gate_sigma : float
        Innovation gate [sigma] of the barometer.
    gps_delay_s : float
        Age [s] of a GPS fix when it arrives (0 allowed; the default matches
        ``sitl_plant.sensors.SensorConfig``). Set it to the plant's GPS delay: HIL_GPS
        ``time_usec`` is the send time, so the delay cannot be read from the message.
    gps_pos_noise_m, gps_alt_noise_m, gps_vel_noise_m_s : float
        Lower bounds [m], [m], [m/s] of the GPS horizontal position, vertical position and
        velocity 1-sigma (the fix's eph/epv are used when larger, as EKF2 does).
    gps_gate_sigma : float
        Innovation gate [sigma] of GPS position and velocity.
    gps_pos_no_bias : bool
        GPS horizontal position does not update the accelerometer-bias (tilt) states
        (a Schmidt "consider" update): a GPS position drift that its velocity does not
        show then cannot tilt the attitude. The velocity still updates them.
    gps_min_fix, gps_min_sats : int
        Minimum fix type and satellite count for a fix to be used.
    gps_max_eph_m, gps_max_epv_m : float
        Maximum reported horizontal / vertical accuracy [m] for a fix to be used.
    gps_check_time_s : float
        GPS must pass the checks continuously this long [s] before it is used
        (PX4 uses 10 s; shorter here so that simulations start quickly).
    gps_timeout_s : float
        Position and velocity are invalid once no GPS was fused for this long [s].
    noaid_pos_noise_m : float
        1-sigma [m] of the "hold last position" pseudo-measurement used without GPS.
    max_dt_s : float
        Longest IMU interval [s] integrated in one step; longer gaps are clamped.
    """

    home_lat_deg: float = field(default=47.397742, metadata={"ge": -90.0, "le": 90.0})
    home_lon_deg: float = field(default=8.545594, metadata={"ge": -180.0, "le": 180.0})
    home_alt_m: float = field(default=488.0, metadata={"ge": -1000.0, "le": 20000.0})
    mag_declination_deg: float = field(default=3.2, metadata={"ge": -180.0, "le": 180.0})
    mag_inclination_deg: float = field(default=63.6, metadata={"ge": -90.0, "le": 90.0})
    mag_inclination_gate_deg: float = field(default=30.0, metadata={"gt": 0.0, "le": 180.0})
    gravity_m_s2: float = field(default=9.81, metadata=_POS)
    att_kp_acc: float = field(default=0.2, metadata=_NONNEG)
    att_kp_mag: float = field(default=0.2, metadata=_NONNEG)
    att_kp_init: float = field(default=2.0, metadata=_NONNEG)
    att_init_time_s: float = field(default=2.0, metadata=_NONNEG)
    att_ki: float = field(default=0.02, metadata=_NONNEG)
    gyro_bias_max_rad_s: float = field(default=0.1, metadata=_NONNEG)
    att_valid_err_deg: float = field(default=5.0, metadata=_POS)
    acc_gate_m_s2: float = field(default=3.0, metadata=_POS)
    att_k_vel: float = field(default=2.0, metadata=_NONNEG)
    accel_noise_m_s2_rthz: float = field(default=0.05, metadata=_POS)
    accel_bias_rw_m_s3_rthz: float = field(default=0.03, metadata=_NONNEG)
    accel_bias_init_m_s2: float = field(default=0.2, metadata=_POS)
    accel_bias_max_m_s2: float = field(default=1.0, metadata=_POS)
    baro_noise_m: float = field(default=0.1, metadata=_POS)
    start_alt_sigma_m: float = field(default=0.2, metadata=_POS)
    baro_offset_rw_m_rthz: float = field(default=0.01, metadata=_NONNEG)
    baro_fuse_period_s: float = field(default=0.04, metadata={"ge": 0.0, "le": 1.0})
    baro_gate_sigma: float = field(default=5.0, metadata=_POS)
    gps_delay_s: float = field(default=0.0, metadata={"ge": 0.0, "le": 1.0})
    gps_pos_noise_m: float = field(default=0.5, metadata=_POS)
    gps_alt_noise_m: float = field(default=0.8, metadata=_POS)
    gps_vel_noise_m_s: float = field(default=0.1, metadata=_POS)
    gps_gate_sigma: float = field(default=5.0, metadata=_POS)
    gps_pos_no_bias: bool = True
    gps_min_fix: int = field(default=3, metadata={"ge": 0, "le": 6})
    gps_min_sats: int = field(default=6, metadata=_NONNEG)
    gps_max_eph_m: float = field(default=3.0, metadata=_POS)
    gps_max_epv_m: float = field(default=5.0, metadata=_POS)
    gps_check_time_s: float = field(default=1.0, metadata=_NONNEG)
    gps_timeout_s: float = field(default=5.0, metadata=_POS)
    noaid_pos_noise_m: float = field(default=10.0, metadata=_POS)
    max_dt_s: float = field(default=0.05, metadata=_POS)

    def __post_init__(self) -> None:
        for f in self.__dataclass_fields__:
            v = getattr(self, f)
            if isinstance(v, float) and not math.isfinite(v):
                raise ValueError(f"{f} must be finite, got {v}")


@dataclass(frozen=True, slots=True)
class EstimatorOutput:
    """One state estimate, MAVLink frames.

    Attributes
    ----------
    t_s : float
        Time of validity [s] (the newest sensor sample's time).
    pos_ned_m : Vec3
        Position [m], local NED around the configured home.
    vel_ned_m_s : Vec3
        Velocity [m/s], NED.
    q_frd_to_ned : Quat
        Attitude (w, x, y, z), rotating body FRD vectors into NED; unit norm, w >= 0.
    rate_frd_rad_s : Vec3
        Bias-corrected body rates [rad/s], FRD.
    acc_ned_m_s2 : Vec3
        Bias-corrected linear acceleration [m/s^2], NED (zero at rest).
    attitude_valid, velocity_valid, position_valid : bool
        Validity as PX4 reports it (see the module docstring).
    """

    t_s: float
    pos_ned_m: Vec3
    vel_ned_m_s: Vec3
    q_frd_to_ned: Quat
    rate_frd_rad_s: Vec3
    acc_ned_m_s2: Vec3
    attitude_valid: bool
    velocity_valid: bool
    position_valid: bool

    def to_vehicle_state(self) -> VehicleState:
        """The same estimate in thesis frames (ENU / FLU, eq. 2.9), via autopilot.frames."""
        q_flu_to_enu = q_frd_ned_to_flu_enu(self.q_frd_to_ned)
        return VehicleState(
            t_s=self.t_s,
            pos_enu_m=ned_to_enu(self.pos_ned_m),
            vel_enu_m_s=ned_to_enu(self.vel_ned_m_s),
            q_flu_to_enu=q_flu_to_enu,
            rate_flu_rad_s=frd_to_flu(self.rate_frd_rad_s),
            euler_rad=euler_zyx_from_quat(q_flu_to_enu),  # eq. 2.9
            acc_enu_m_s2=ned_to_enu(self.acc_ned_m_s2),
        )


@dataclass(frozen=True, slots=True)
class EstimatorCounters:
    """Counts of input the estimator refused or could not use (since the last reset).

    Attributes
    ----------
    imu_rejected, mag_rejected, baro_rejected, gps_rejected : int
        Sample groups ignored because a value was non-finite or physically impossible.
    time_rejected : int
        Sensor samples whose time did not increase (or was non-finite).
    dt_clamped : int
        IMU gaps longer than ``max_dt_s`` (integrated as ``max_dt_s``).
    mag_disturbed : int
        Mag samples skipped because their inclination or strength was implausible.
    gps_unfit : int
        Finite GPS fixes that failed the fix/satellite/accuracy checks.
    gps_innov_rejected, baro_innov_rejected : int
        Measurements refused by the innovation gate.
    gps_resets : int
        Position/velocity resets to GPS (first fix and after an outage).
    numeric_resets : int
        Filter restarts because a state became non-finite (should stay 0).
    """

    imu_rejected: int = 0
    mag_rejected: int = 0
    baro_rejected: int = 0
    gps_rejected: int = 0
    time_rejected: int = 0
    dt_clamped: int = 0
    mag_disturbed: int = 0
    gps_unfit: int = 0
    gps_innov_rejected: int = 0
    baro_innov_rejected: int = 0
    gps_resets: int = 0
    numeric_resets: int = 0


# --------------------------------------------------------------------------- small KF helpers
# State per axis: [p, v, b] (+ [o] for down). Model: p' = v, v' = a_meas - b, b' = w_b,
# o' = w_o. Covariances are lists of rows; they are touched only at measurement events.
def _kf_predict(p: list[list[float]], tau: float, qa: float, qb: float, qo: float) -> None:
    """In place P <- F(tau) P F(tau)^T + Q(tau) (closed form for white accel/bias noise)."""
    n = len(p)
    h = 0.5 * tau * tau
    # F P: row0 += tau*row1 - h*row2, row1 -= tau*row2
    r0, r1, r2 = p[0], p[1], p[2]
    r0 = [r0[j] + tau * r1[j] - h * r2[j] for j in range(n)]
    r1 = [r1[j] - tau * r2[j] for j in range(n)]
    p[0], p[1] = r0, r1
    # (F P) F^T: the same on columns
    for row in p:
        c0, c1, c2 = row[0], row[1], row[2]
        row[0] = c0 + tau * c1 - h * c2
        row[1] = c1 - tau * c2
    t2 = tau * tau
    t3 = t2 * tau
    # white acceleration noise (PSD qa) on v
    p[0][0] += qa * t3 / 3.0
    p[0][1] += qa * t2 / 2.0
    p[1][0] += qa * t2 / 2.0
    p[1][1] += qa * tau
    # random-walk bias (PSD qb), entering v with a minus sign
    if qb > 0.0:
        t4 = t3 * tau
        p[0][0] += qb * t4 * tau / 20.0
        p[0][1] += qb * t4 / 8.0
        p[1][0] += qb * t4 / 8.0
        p[0][2] -= qb * t3 / 6.0
        p[2][0] -= qb * t3 / 6.0
        p[1][1] += qb * t3 / 3.0
        p[1][2] -= qb * t2 / 2.0
        p[2][1] -= qb * t2 / 2.0
        p[2][2] += qb * tau
    if n == 4:
        p[3][3] += qo * tau


def _kf_gain(p: list[list[float]], hvec: tuple[float, ...], r: float) -> tuple[list[float], float]:
    """Kalman gain K = P H^T / S and S = H P H^T + r of a scalar measurement z = H x + v.

    ``hvec`` is sparse in practice: an int i means the unit row e_i; a tuple is general.
    """
    if isinstance(hvec, int):
        s = p[hvec][hvec] + r
        return [row[hvec] / s for row in p], s
    ph = [sum(row[j] * h for j, h in enumerate(hvec) if h) for row in p]
    s = sum(h * ph[i] for i, h in enumerate(hvec) if h) + r
    return [v / s for v in ph], s


def _kf_update_cov(p: list[list[float]], k: list[float], s: float) -> None:
    """In place P <- P - K S K^T (= (I - K H) P for the optimal gain), kept symmetric."""
    n = len(p)
    for i in range(n):
        ks = k[i] * s
        row = p[i]
        for j in range(i, n):
            v = row[j] - ks * k[j]
            row[j] = v
            p[j][i] = v
    for i in range(n):
        if p[i][i] < 1e-12:
            p[i][i] = 1e-12


def _kf_update_cov_joseph(p: list[list[float]], k: list[float], i_meas: int, r: float) -> None:
    """In place Joseph update (I - K H) P (I - K H)^T + K r K^T for H = e_i, any gain K.

    Expanded: P - K c^T - c K^T + (P_ii + r) K K^T with c = P e_i.
    """
    n = len(p)
    c = [row[i_meas] for row in p]
    s = c[i_meas] + r
    for i in range(n):
        ki, ci = k[i], c[i]
        row = p[i]
        for j in range(i, n):
            v = row[j] - ki * c[j] - ci * k[j] + s * ki * k[j]
            row[j] = v
            p[j][i] = v


def _rotation(q0: float, q1: float, q2: float, q3: float) -> tuple[float, ...]:
    """Row-major rotation matrix (9 floats) of the unit quaternion (w, x, y, z)."""
    q00, q11, q22, q33 = q0 * q0, q1 * q1, q2 * q2, q3 * q3
    q01, q02, q03 = q0 * q1, q0 * q2, q0 * q3
    q12, q13, q23 = q1 * q2, q1 * q3, q2 * q3
    return (
        q00 + q11 - q22 - q33, 2.0 * (q12 - q03), 2.0 * (q13 + q02),
        2.0 * (q12 + q03), q00 - q11 + q22 - q33, 2.0 * (q23 - q01),
        2.0 * (q13 - q02), 2.0 * (q23 + q01), q00 - q11 - q22 + q33,
    )  # fmt: skip


def _finite3(v: Vec3, limit: float) -> bool:
    x, y, z = v
    # every comparison with NaN is False; +-inf fail the bound
    return -limit <= x <= limit and -limit <= y <= limit and -limit <= z <= limit


_H_P = 0  # measurement rows: position ...
_H_V = 1  # ... and velocity
_H_BARO = (-1.0, 0.0, 0.0, 1.0)  # baro alt = home_alt - p_d + offset


class Estimator:
    """Complementary attitude filter + linear Kalman filters for velocity and position.

    Parameters
    ----------
    config : EstimatorConfig
        Noise assumptions, gains, home and magnetic field.
    """

    def __init__(self, config: EstimatorConfig):
        self._cfg = config
        c = config
        self._decl = math.radians(c.mag_declination_deg)
        self._incl = math.radians(c.mag_inclination_deg)
        self._incl_gate = math.radians(c.mag_inclination_gate_deg)
        self._qa = c.accel_noise_m_s2_rthz**2
        self._qb = c.accel_bias_rw_m_s3_rthz**2
        self._qo = c.baro_offset_rw_m_rthz**2
        self._cos_valid = math.cos(math.radians(c.att_valid_err_deg))
        # corrections are kept for the GPS delay plus a margin (see _lookup_delayed)
        self._log_keep_s = c.gps_delay_s + 0.3
        self._buf_len = int((c.gps_delay_s + 0.25) / 0.001) + 4  # up to a 1 kHz IMU
        self.reset()

    # ------------------------------------------------------------------ public API
    def reset(self) -> None:
        """Forget everything: back to the state before the first sample."""
        c = self._cfg
        self._initialized = False
        self._t = 0.0
        self._t0 = 0.0
        self._q0, self._q1, self._q2, self._q3 = 1.0, 0.0, 0.0, 0.0
        self._rot = _rotation(1.0, 0.0, 0.0, 0.0)
        self._gbx = self._gby = self._gbz = 0.0  # gyro bias [rad/s] FRD
        self._rx = self._ry = self._rz = 0.0  # last bias-corrected rate
        self._an = self._ae = self._ad = 0.0  # last bias-corrected NED accel
        self._acc_err_cos = 1.0  # cos(angle between accel and estimated down), filtered
        self._att_valid = False  # latched once the alignment has converged
        # gyro calibration during the alignment phase (vehicle at rest)
        self._cal_n = 0
        self._cal_sx = self._cal_sy = self._cal_sz = 0.0
        self._cal_moving = False
        self._cal_f0: Vec3 = (0.0, 0.0, 0.0)
        self._cal_g0: Vec3 = (0.0, 0.0, 0.0)
        # mag and accel sums over the two halves of the alignment window: a slow turn
        # the gyro check cannot see moves the mean field between them
        # per half: [n_imu, sum fx, fy, fz, n_mag, sum mx, my, mz]
        self._cal_halves = [[0, 0.0, 0.0, 0.0, 0, 0.0, 0.0, 0.0] for _ in range(2)]
        # translation: [p, v, b] north/east, [p, v, b, o] down
        self._pn = self._pe = self._pd = 0.0
        self._vn = self._ve = self._vd = 0.0
        self._bn = self._be = self._bd = 0.0
        self._bo = 0.0  # baro offset [m]: baro alt - true MSL alt
        bi2 = c.accel_bias_init_m_s2**2
        self._ph = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, bi2]]
        # the vehicle is assumed to boot at rest at home altitude (GPS may reset this)
        sa2 = c.start_alt_sigma_m**2
        self._pv = [
            [sa2, 0.0, 0.0, 0.0],
            [0.0, 0.25, 0.0, 0.0],
            [0.0, 0.0, bi2, 0.0],
            [0.0, 0.0, 0.0, 1.0e4],
        ]
        self._th_cov = 0.0  # time up to which _ph is propagated
        self._tv_cov = 0.0  # time up to which _pv is propagated
        # baro accumulation
        self._baro_init = False
        self._baro_sum = 0.0
        self._baro_n = 0
        self._t_baro_fuse = 0.0
        # GPS
        self._aiding = False  # GPS currently fused
        self._t_gps_fused = -math.inf
        self._t_gps_good_since = math.inf  # start of the current run of fit fixes
        self._t_gps_last = -math.inf  # newest fit fix (arrival time)
        self._hold_n = self._hold_e = 0.0  # pseudo-measurement target without GPS
        self._t_noaid_fuse = 0.0
        # delay buffer: ring of (seq, t, pn, pe, pd, vn, ve, vd); log of later corrections
        self._buf: list[tuple[float, ...] | None] = [None] * self._buf_len
        self._head = 0
        self._seq = 0  # number of entries recorded so far
        self._log: list[tuple[float, ...]] = []
        self._cnt = dict.fromkeys(EstimatorCounters.__dataclass_fields__, 0)
        self._out: EstimatorOutput | None = None

    def accuracy(self) -> tuple[float, float]:
        """1-sigma position uncertainty [m] (horizontal: north variance, vertical) from
        the filter covariances as last updated (ESTIMATOR_STATUS pos_*_accuracy)."""
        return math.sqrt(max(self._ph[0][0], 0.0)), math.sqrt(max(self._pv[0][0], 0.0))

    def counters(self) -> EstimatorCounters:
        """Counts of refused or unusable input since the last :meth:`reset`."""
        return EstimatorCounters(**self._cnt)

    def update_sensors(self, sample: SensorSample) -> None:
        """Fuse one HIL_SENSOR frame (IMU, mag, baro; body FRD; ``t_s`` = sample time [s])."""
        t = sample.t_s
        cnt = self._cnt
        if not (abs(t) < 1e12) or (self._initialized and t <= self._t):
            cnt["time_rejected"] += 1
            return
        fields = sample.fields_updated
        imu_fresh = (fields & IMU_FIELDS) == IMU_FIELDS
        acc = sample.accel_frd_m_s2
        gyr = sample.gyro_frd_rad_s
        if imu_fresh and not (_finite3(acc, _ACCEL_MAX_M_S2) and _finite3(gyr, _GYRO_MAX_RAD_S)):
            cnt["imu_rejected"] += 1
            imu_fresh = False
        mag_ok = False
        if (fields & MAG_FIELDS) == MAG_FIELDS:
            mag_ok = _finite3(sample.mag_frd_gauss, _MAG_MAX_GAUSS)
            if not mag_ok:
                cnt["mag_rejected"] += 1
        baro_alt = math.nan
        if (fields & BARO_FIELDS) == BARO_FIELDS:
            pr = sample.abs_pressure_hpa
            if _PRESSURE_RANGE_HPA[0] <= pr <= _PRESSURE_RANGE_HPA[1]:
                baro_alt = _ISA_H_SCALE_M * (1.0 - (pr / _ISA_P0_HPA) ** _ISA_EXP)
            else:
                cnt["baro_rejected"] += 1
        if not imu_fresh:
            # Without a usable IMU reading nothing can be propagated; mag/baro of this
            # frame are dropped too (they would be fused against a stale state).
            return
        if not self._initialized:
            self._align(t, acc, sample.mag_frd_gauss if mag_ok else None)
            if self._initialized:
                if baro_alt == baro_alt:
                    self._baro_sample(t, baro_alt)
                self._record()
            self._out = None
            return
        dt = t - self._t
        if dt > self._cfg.max_dt_s:
            dt = self._cfg.max_dt_s
            cnt["dt_clamped"] += 1
        self._t = t
        self._out = None
        if not self._propagate(dt, acc, gyr, sample.mag_frd_gauss if mag_ok else None):
            return  # numerical restart (never seen): wait for the next sample
        if baro_alt == baro_alt:
            self._baro_sample(t, baro_alt)
        if self._aiding and t - self._t_gps_fused > self._cfg.gps_timeout_s:
            self._aiding = False  # GPS lost: hold the last position weakly
            self._hold_n, self._hold_e = self._pn, self._pe
        if not self._aiding and t - self._t_noaid_fuse >= 0.1:
            self._noaid_fuse(t)
        self._record()

    def _record(self) -> None:
        """Append the present (pn, pe, pd, vn, ve, vd) to the delay buffer."""
        head = self._head
        self._buf[head] = (
            self._seq,
            self._t,
            self._pn,
            self._pe,
            self._pd,
            self._vn,
            self._ve,
            self._vd,
        )
        self._seq += 1
        self._head = head + 1 if head + 1 < self._buf_len else 0

    def update_gps(self, sample: GpsSample) -> None:
        """Fuse one GPS fix (HIL_GPS in SI units); it is taken as ``gps_delay_s`` old."""
        c = self._cfg
        cnt = self._cnt
        vel = sample.vel_ned_m_s
        if not (
            abs(sample.t_s) < 1e12
            and abs(sample.lat_deg) <= 90.0
            and abs(sample.lon_deg) <= 360.0
            and abs(sample.alt_msl_m) < 1e6
            and _finite3(vel, _VEL_ABS_MAX_M_S)
            and 0.0 <= sample.eph_m < 1e6
            and 0.0 <= sample.epv_m < 1e6
        ):
            cnt["gps_rejected"] += 1
            return
        if not self._initialized:
            return  # no attitude yet: nothing to fuse against
        t_arr = self._t  # arrival: the newest sensor time (the IMU drives the clock)
        fit = (
            sample.fix_type >= c.gps_min_fix
            and sample.satellites >= c.gps_min_sats
            and sample.eph_m <= c.gps_max_eph_m
            and sample.epv_m <= c.gps_max_epv_m
        )
        if not fit:
            cnt["gps_unfit"] += 1
            self._t_gps_good_since = math.inf
            return
        if self._t_gps_good_since == math.inf or t_arr - self._t_gps_last > c.gps_timeout_s:
            self._t_gps_good_since = t_arr
        self._t_gps_last = t_arr
        n, e, d = geodetic_to_ned(
            sample.lat_deg, sample.lon_deg, sample.alt_msl_m,
            c.home_lat_deg, c.home_lon_deg, c.home_alt_m,
        )  # fmt: skip
        if not (abs(n) < _POS_ABS_MAX_M and abs(e) < _POS_ABS_MAX_M):
            cnt["gps_rejected"] += 1
            return
        vn, ve, vd = vel
        # time of validity: t_s if it already is one (older than arrival - delay, but not
        # absurdly), else arrival - gps_delay_s (HIL_GPS time_usec is the send time)
        t_m = t_arr - c.gps_delay_s
        if t_m - 1.0 <= sample.t_s < t_m:
            t_m = sample.t_s
        if t_arr - self._t_gps_good_since < c.gps_check_time_s:
            return
        r_h = max(sample.eph_m, c.gps_pos_noise_m) ** 2
        r_v = max(sample.epv_m, c.gps_alt_noise_m) ** 2
        r_vel = c.gps_vel_noise_m_s**2
        if not self._aiding or t_arr - self._t_gps_fused > c.gps_timeout_s:
            self._gps_reset(t_arr, t_m, (n, e, d), (vn, ve, vd), r_h, r_v, r_vel)
        else:
            self._gps_fuse(t_arr, t_m, (n, e, d), (vn, ve, vd), r_h, r_v, r_vel)
        self._out = None

    def output(self) -> EstimatorOutput:
        """The current estimate (cached until the next update)."""
        out = self._out
        if out is not None:
            return out
        t = self._t
        att_valid = self._att_valid
        pos_valid = att_valid and self._aiding and t - self._t_gps_fused <= self._cfg.gps_timeout_s
        out = EstimatorOutput(
            t_s=t,
            pos_ned_m=(self._pn, self._pe, self._pd),
            vel_ned_m_s=(self._vn, self._ve, self._vd),
            q_frd_to_ned=(self._q0, self._q1, self._q2, self._q3),
            rate_frd_rad_s=(self._rx, self._ry, self._rz),
            acc_ned_m_s2=(self._an, self._ae, self._ad),
            attitude_valid=att_valid,
            velocity_valid=pos_valid,
            position_valid=pos_valid,
        )
        self._out = out
        return out

    # ------------------------------------------------------------------ attitude
    def _align(self, t: float, acc: Vec3, mag: Vec3 | None) -> None:
        """Initial attitude straight from accel (tilt) and mag (heading)."""
        ax, ay, az = acc
        norm = math.sqrt(ax * ax + ay * ay + az * az)
        if norm < 0.5 * self._cfg.gravity_m_s2:
            self._cnt["imu_rejected"] += 1  # free fall: cannot level; wait
            return
        # measured "down" in body = -f/|f|; roll and pitch from it (FRD, NED)
        dx, dy, dz = -ax / norm, -ay / norm, -az / norm
        roll = math.atan2(dy, dz)
        pitch = math.atan2(-dx, math.sqrt(dy * dy + dz * dz))
        yaw = 0.0
        if mag is not None:
            mx, my, mz = mag
            cr, sr = math.cos(roll), math.sin(roll)
            cp, sp = math.cos(pitch), math.sin(pitch)
            # de-rotate the tilt: horizontal components of the field in the heading frame
            hx = mx * cp + my * sr * sp + mz * cr * sp
            hy = my * cr - mz * sr
            if hx * hx + hy * hy > 1e-12:
                yaw = math.atan2(-hy, hx) + self._decl
        cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
        cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
        cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
        q0 = cr * cp * cy + sr * sp * sy
        q1 = sr * cp * cy - cr * sp * sy
        q2 = cr * sp * cy + sr * cp * sy
        q3 = cr * cp * sy - sr * sp * cy
        if q0 < 0.0:
            q0, q1, q2, q3 = -q0, -q1, -q2, -q3
        self._q0, self._q1, self._q2, self._q3 = q0, q1, q2, q3
        self._rot = _rotation(q0, q1, q2, q3)
        self._t = t
        self._t0 = t
        self._th_cov = self._tv_cov = t
        self._t_baro_fuse = t
        self._t_noaid_fuse = t
        self._initialized = True

    def _propagate(self, dt: float, acc: Vec3, gyr: Vec3, mag: Vec3 | None) -> bool:
        """One IMU step: attitude correction + integration + NED prediction; False if reset."""
        c = self._cfg
        q0, q1, q2, q3 = self._q0, self._q1, self._q2, self._q3
        fx, fy, fz = acc
        # rotation matrix FRD -> NED of the estimate before this step
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = self._rot
        # specific force in NED (for the corrections)
        fn = r00 * fx + r01 * fy + r02 * fz
        fe = r10 * fx + r11 * fy + r12 * fz
        fd = r20 * fx + r21 * fy + r22 * fz
        g = c.gravity_m_s2
        aligning = self._t - self._t0 < c.att_init_time_s
        kp_acc = c.att_kp_init if aligning else c.att_kp_acc
        kp_mag = c.att_kp_init if aligning else c.att_kp_mag
        cn = ce = cd = c_vel_d = 0.0
        velocity_aided = self._aiding and not aligning
        if velocity_aided:
            # Velocity-aided attitude: the velocity filter's horizontal NED accel bias b is
            # (mostly) the attitude error dtheta x f, so f x b = |f|^2 dtheta (the part of
            # dtheta normal to f). Rotate the attitude by -dtheta at rate att_k_vel; b is
            # updated below so that the predicted acceleration is unchanged.
            f2 = fn * fn + fe * fe + fd * fd
            if f2 > 1.0:
                bn, be = self._bn, self._be
                k = -c.att_k_vel / f2
                cn = k * (-fd * be)
                ce = k * (fd * bn)
                cd = c_vel_d = k * (fn * be - fe * bn)
        else:
            # Mahony: measured down (-f) x estimated down (0, 0, 1), in NED
            dnorm = math.sqrt(fn * fn + fe * fe + fd * fd)
            if dnorm > 1e-6:
                self._acc_err_cos += 0.05 * (-fd / dnorm - self._acc_err_cos)
                if abs(dnorm - g) < c.acc_gate_m_s2:
                    k = kp_acc / dnorm
                    cn = -k * fe
                    ce = k * fn
        if not self._att_valid and not aligning:
            # converged: the accel agrees with the estimate, or GPS velocity aids the tilt
            self._att_valid = velocity_aided or self._acc_err_cos >= self._cos_valid
        # heading: mag rotated into NED, compared with the declination (about down only)
        if mag is not None and kp_mag > 0.0:
            mx, my, mz = mag
            mn = r00 * mx + r01 * my + r02 * mz
            me = r10 * mx + r11 * my + r12 * mz
            md = r20 * mx + r21 * my + r22 * mz
            mh2 = mn * mn + me * me
            if mh2 > 1e-8 and abs(math.atan2(md, math.sqrt(mh2)) - self._incl) < self._incl_gate:
                err = math.atan2(me, mn) - self._decl
                err = (err + math.pi) % (2.0 * math.pi) - math.pi
                cd = c_vel_d - kp_mag * err
            else:
                self._cnt["mag_disturbed"] += 1
        # correction back into the body frame (R^T)
        cx = r00 * cn + r10 * ce + r20 * cd
        cy = r01 * cn + r11 * ce + r21 * cd
        cz = r02 * cn + r12 * ce + r22 * cd
        # gyro bias (integral term), clamped
        ki = c.att_ki
        gbx, gby, gbz = self._gbx, self._gby, self._gbz
        if ki > 0.0:
            bmax = c.gyro_bias_max_rad_s
            kdt = ki * dt
            gbx -= kdt * cx
            gby -= kdt * cy
            gbz -= kdt * cz
            if not (-bmax <= gbx <= bmax and -bmax <= gby <= bmax and -bmax <= gbz <= bmax):
                gbx = min(bmax, max(-bmax, gbx))
                gby = min(bmax, max(-bmax, gby))
                gbz = min(bmax, max(-bmax, gbz))
            self._gbx, self._gby, self._gbz = gbx, gby, gbz
        if aligning:
            self._calibrate(gyr, fx, fy, fz, g)
            half = self._cal_halves[0 if self._t - self._t0 < 0.5 * c.att_init_time_s else 1]
            half[0] += 1
            half[1] += fx
            half[2] += fy
            half[3] += fz
            if mag is not None:
                half[4] += 1
                half[5] += mag[0]
                half[6] += mag[1]
                half[7] += mag[2]
        elif self._cal_n:
            if not self._cal_moving and self._cal_still_halves():
                # at rest through the alignment: the mean gyro reading is its bias
                bmax = c.gyro_bias_max_rad_s
                inv_n = 1.0 / self._cal_n
                gbx = min(bmax, max(-bmax, self._cal_sx * inv_n))
                gby = min(bmax, max(-bmax, self._cal_sy * inv_n))
                gbz = min(bmax, max(-bmax, self._cal_sz * inv_n))
                self._gbx, self._gby, self._gbz = gbx, gby, gbz
            self._cal_n = 0
        rx, ry, rz = gyr[0] - gbx, gyr[1] - gby, gyr[2] - gbz
        self._rx, self._ry, self._rz = rx, ry, rz
        wx, wy, wz = rx + cx, ry + cy, rz + cz
        # q <- q * exp(w dt / 2), exact for a constant rate over the step
        wn = math.sqrt(wx * wx + wy * wy + wz * wz)
        half = 0.5 * wn * dt
        if half > 1e-9:
            s = math.sin(half) / wn
            dw, dx_, dy_, dz_ = math.cos(half), wx * s, wy * s, wz * s
        else:
            dw, dx_, dy_, dz_ = 1.0, 0.5 * dt * wx, 0.5 * dt * wy, 0.5 * dt * wz
        n0 = q0 * dw - q1 * dx_ - q2 * dy_ - q3 * dz_
        n1 = q0 * dx_ + q1 * dw + q2 * dz_ - q3 * dy_
        n2 = q0 * dy_ - q1 * dz_ + q2 * dw + q3 * dx_
        n3 = q0 * dz_ + q1 * dy_ - q2 * dx_ + q3 * dw
        inv = 1.0 / math.sqrt(n0 * n0 + n1 * n1 + n2 * n2 + n3 * n3)
        if n0 < 0.0:
            inv = -inv
        q0, q1, q2, q3 = n0 * inv, n1 * inv, n2 * inv, n3 * inv
        self._q0, self._q1, self._q2, self._q3 = q0, q1, q2, q3
        rot = _rotation(q0, q1, q2, q3)
        self._rot = rot
        # specific force in NED at the sample time (attitude after the step)
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = rot
        fn = r00 * fx + r01 * fy + r02 * fz
        fe = r10 * fx + r11 * fy + r12 * fz
        fd = r20 * fx + r21 * fy + r22 * fz
        if velocity_aided:
            # the transfer rho = (cn, ce, cd_vel) dt changes R f by rho x f: so does b
            rn, re, rd = cn * dt, ce * dt, c_vel_d * dt
            self._bn += re * fd - rd * fe
            self._be += rd * fn - rn * fd
            self._bd += rn * fe - re * fn
        # translation prediction with the bias-corrected NED acceleration (a = R f + g - b)
        an = fn - self._bn
        ae = fe - self._be
        ad = fd + g - self._bd
        self._an, self._ae, self._ad = an, ae, ad
        h = 0.5 * dt * dt
        vn, ve, vd = self._vn, self._ve, self._vd
        pn = self._pn + vn * dt + an * h
        pe = self._pe + ve * dt + ae * h
        pd = self._pd + vd * dt + ad * h
        vn += an * dt
        ve += ae * dt
        vd += ad * dt
        self._pn, self._pe, self._pd = pn, pe, pd
        self._vn, self._ve, self._vd = vn, ve, vd
        if not abs(pn + pe + pd + vn + ve + vd + n0 + n1 + n2 + n3) < 1e12:
            self._numeric_reset()
            return False
        return True

    def _cal_still_halves(self) -> bool:
        """True if the mean accel and mean mag stayed put between the window's halves."""
        a, b = self._cal_halves
        if a[0] == 0 or b[0] == 0:
            return False
        for i in (1, 2, 3):
            if abs(b[i] / b[0] - a[i] / a[0]) > _CAL_ACC_MEAN_TOL_M_S2:
                return False
        if a[4] and b[4]:
            for i in (5, 6, 7):
                if abs(b[i] / b[4] - a[i] / a[4]) > _CAL_MAG_MEAN_TOL_GAUSS:
                    return False
        return True

    def _calibrate(self, gyr: Vec3, fx: float, fy: float, fz: float, g: float) -> None:
        """Accumulate the gyro mean while aligning; any sign of motion cancels it.

        Motion: a rate beyond ``gyro_bias_max_rad_s``, a rate or specific force that
        departs from the first sample (a turning vehicle's accel direction changes),
        or a specific force that is not gravity.
        """
        gx, gy, gz = gyr
        if self._cal_n == 0:
            self._cal_f0 = (fx, fy, fz)
            self._cal_g0 = (gx, gy, gz)
        else:
            bmax = self._cfg.gyro_bias_max_rad_s
            g0x, g0y, g0z = self._cal_g0
            f0x, f0y, f0z = self._cal_f0
            tol_w, tol_f = _CAL_RATE_TOL_RAD_S, _CAL_ACC_TOL_M_S2
            still = (
                -bmax <= gx <= bmax and -bmax <= gy <= bmax and -bmax <= gz <= bmax
                and -tol_w <= gx - g0x <= tol_w and -tol_w <= gy - g0y <= tol_w
                and -tol_w <= gz - g0z <= tol_w
                and -tol_f <= fx - f0x <= tol_f and -tol_f <= fy - f0y <= tol_f
                and -tol_f <= fz - f0z <= tol_f
                and abs(math.sqrt(fx * fx + fy * fy + fz * fz) - g) <= tol_f
            )  # fmt: skip
            if not still:
                self._cal_moving = True
        self._cal_n += 1
        self._cal_sx += gx
        self._cal_sy += gy
        self._cal_sz += gz

    def _numeric_reset(self) -> None:
        cnt = dict(self._cnt)
        self.reset()
        cnt["numeric_resets"] += 1
        self._cnt = cnt

    # ------------------------------------------------------------------ translation
    def _prop_cov_h(self, t: float) -> None:
        tau = t - self._th_cov
        if tau > 0.0:
            _kf_predict(self._ph, tau, self._qa, self._qb, 0.0)
            self._th_cov = t

    def _prop_cov_v(self, t: float) -> None:
        tau = t - self._tv_cov
        if tau > 0.0:
            _kf_predict(self._pv, tau, self._qa, self._qb, self._qo)
            self._tv_cov = t

    def _apply(self, t_ref: float, dh_n: Vec3, dh_e: Vec3, dv: tuple[float, ...]) -> None:
        """Add corrections valid at t_ref to the present state (propagated by F(t - t_ref))."""
        tau = self._t - t_ref
        h = 0.5 * tau * tau
        bmax = self._cfg.accel_bias_max_m_s2
        dp, dvv, db = dh_n
        self._pn += dp + dvv * tau - db * h
        self._vn += dvv - db * tau
        self._bn = min(bmax, max(-bmax, self._bn + db))
        dp, dvv, db = dh_e
        self._pe += dp + dvv * tau - db * h
        self._ve += dvv - db * tau
        self._be = min(bmax, max(-bmax, self._be + db))
        dp, dvv, db, do = dv
        self._pd += dp + dvv * tau - db * h
        self._vd += dvv - db * tau
        self._bd = min(bmax, max(-bmax, self._bd + db))
        self._bo += do
        log = self._log
        log.append((self._seq, self._t, t_ref, *dh_n, *dh_e, *dv[:3]))
        keep = self._t - self._log_keep_s
        while log and log[0][1] < keep:
            log.pop(0)

    def _lookup_delayed(self, t_m: float) -> tuple[float, ...]:
        """Estimate (pn, pe, pd, vn, ve, vd) at t_m: buffered, corrected, interpolated."""
        buf, n = self._buf, self._buf_len
        s_new = self._seq - 1  # the entry with sequence number s sits at buf[s % n]
        if s_new < 0:
            return (self._pn, self._pe, self._pd, self._vn, self._ve, self._vd)
        newest = buf[s_new % n]
        if newest[1] <= t_m:
            return tuple(self._corrected(newest))
        s_old = max(0, self._seq - n)
        oldest = buf[s_old % n]
        if oldest[1] > t_m or s_old == s_new:
            return tuple(self._corrected(oldest))  # older than the buffer: nearest entry
        # guess the index from the mean spacing, then walk to older[1] <= t_m < newer[1]
        spacing = (newest[1] - oldest[1]) / (s_new - s_old)
        k = s_new - int((newest[1] - t_m) / spacing) if spacing > 0.0 else s_new
        k = min(s_new - 1, max(s_old, k))
        while buf[k % n][1] > t_m:
            k -= 1
        while buf[(k + 1) % n][1] <= t_m:
            k += 1
        older, newer = buf[k % n], buf[(k + 1) % n]
        xo = self._corrected(older)
        xn = self._corrected(newer)
        span = newer[1] - older[1]
        w = (t_m - older[1]) / span if span > 0.0 else 0.0
        return tuple(o + w * (nw - o) for o, nw in zip(xo, xn, strict=True))

    def _corrected(self, entry: tuple[float, ...]) -> list[float]:
        """A buffer entry plus every correction applied after it was recorded."""
        seq_k, t_k, *x = entry
        log = self._log
        i = len(log) - 1
        while i >= 0:
            seq_app, _t_app, t_ref, pn, vn, bn, pe, ve, be, pd, vd, bd = log[i]
            if seq_app <= seq_k:
                break  # the log is in application order
            tau = t_k - t_ref
            h = 0.5 * tau * tau
            x[0] += pn + vn * tau - bn * h
            x[1] += pe + ve * tau - be * h
            x[2] += pd + vd * tau - bd * h
            x[3] += vn - bn * tau
            x[4] += ve - be * tau
            x[5] += vd - bd * tau
            i -= 1
        return x

    def _baro_sample(self, t: float, alt: float) -> None:
        if not self._baro_init:
            # the first reading fixes the offset relative to the assumed start height
            self._bo = alt - (self._cfg.home_alt_m - self._pd)
            pv = self._pv
            p00 = pv[0][0]
            for i in range(4):
                pv[i][3] = pv[3][i] = pv[i][0]  # offset error = height error (+ noise)
            pv[3][3] = p00 + self._cfg.baro_noise_m**2
            self._baro_init = True
        self._baro_sum += alt
        self._baro_n += 1
        if t - self._t_baro_fuse >= self._cfg.baro_fuse_period_s:
            z = self._baro_sum / self._baro_n
            r = self._cfg.baro_noise_m**2 / self._baro_n
            self._baro_sum = 0.0
            self._baro_n = 0
            self._t_baro_fuse = t
            self._fuse_baro(t, z, r)

    def _fuse_baro(self, t: float, z: float, r: float) -> None:
        self._prop_cov_v(t)
        pv = self._pv
        nu = z - (self._cfg.home_alt_m - self._pd + self._bo)
        k, s = _kf_gain(pv, _H_BARO, r)
        if nu * nu > s * self._cfg.baro_gate_sigma**2:
            self._cnt["baro_innov_rejected"] += 1
            return
        _kf_update_cov(pv, k, s)
        z3 = (0.0, 0.0, 0.0)
        self._apply(t, z3, z3, (k[0] * nu, k[1] * nu, k[2] * nu, k[3] * nu))

    def _noaid_fuse(self, t: float) -> None:
        """Without GPS: weakly hold the last position (EKF2's fake position fusion)."""
        self._t_noaid_fuse = t
        self._prop_cov_h(t)
        r = self._cfg.noaid_pos_noise_m**2
        k, s = _kf_gain(self._ph, _H_P, r)
        _kf_update_cov(self._ph, k, s)
        nu_n = self._hold_n - self._pn
        nu_e = self._hold_e - self._pe
        self._apply(
            t,
            (k[0] * nu_n, k[1] * nu_n, k[2] * nu_n),
            (k[0] * nu_e, k[1] * nu_e, k[2] * nu_e),
            (0.0, 0.0, 0.0, 0.0),
        )

    def _gps_reset(self, t: float, t_m: float, pos: Vec3, vel: Vec3,
                   r_h: float, r_v: float, r_vel: float) -> None:  # fmt: skip
        """Start (or restart) GPS aiding: set position/velocity to the fix, now."""
        tau = t - t_m
        n, e, d = pos
        vn, ve, vd = vel
        # the fix is tau old: extrapolate it to now with its own velocity
        new = (n + vn * tau, e + ve * tau, d + vd * tau)
        dn, de, dd = new[0] - self._pn, new[1] - self._pe, new[2] - self._pd
        dvn, dve = vn - self._vn, ve - self._ve
        self._prop_cov_v(t)
        v_reset = dd * dd > self._cfg.gps_gate_sigma**2 * (self._pv[0][0] + r_v)
        dv = (0.0, 0.0, 0.0, 0.0)
        if v_reset:
            # GPS height disagrees with the baro-held height: take the GPS height; the
            # baro offset follows the jump, so the baro agrees with the new height
            dv = (dd, vd - self._vd, 0.0, dd)
        self._apply(t, (dn, dvn, 0.0), (de, dve, 0.0), dv)
        bh = self._ph[2][2]
        self._ph = [[r_h, 0.0, 0.0], [0.0, r_vel, 0.0], [0.0, 0.0, bh]]
        if v_reset:
            # the new offset is baro minus GPS height: its error is the GPS height error
            bv = self._pv[2][2]
            rb = self._cfg.baro_noise_m**2
            self._pv = [
                [r_v, 0.0, 0.0, r_v],
                [0.0, r_vel, 0.0, 0.0],
                [0.0, 0.0, bv, 0.0],
                [r_v, 0.0, 0.0, r_v + rb],
            ]
        self._th_cov = t
        self._aiding = True
        self._t_gps_fused = t
        self._cnt["gps_resets"] += 1

    def _gps_fuse(self, t: float, t_m: float, pos: Vec3, vel: Vec3,
                  r_h: float, r_v: float, r_vel: float) -> None:  # fmt: skip
        """Sequential scalar updates at the fix's time of validity, applied now."""
        gate2 = self._cfg.gps_gate_sigma**2
        xpn, xpe, xpd, xvn, xve, xvd = self._lookup_delayed(t_m)
        # ---- horizontal (north and east share one covariance)
        self._prop_cov_h(t)
        ph = self._ph
        fused = False
        kp, s = _kf_gain(ph, _H_P, r_h)
        nun, nue = pos[0] - xpn, pos[1] - xpe
        dn = [0.0, 0.0, 0.0]
        de = [0.0, 0.0, 0.0]
        if nun * nun + nue * nue <= 2.0 * s * gate2:
            if self._cfg.gps_pos_no_bias:
                kp[2] = 0.0  # Schmidt ("consider") update: position leaves the bias alone
            _kf_update_cov_joseph(ph, kp, _H_P, r_h)
            dn = [kp[0] * nun, kp[1] * nun, kp[2] * nun]
            de = [kp[0] * nue, kp[1] * nue, kp[2] * nue]
            fused = True
        else:
            self._cnt["gps_innov_rejected"] += 1
        kv, s = _kf_gain(ph, _H_V, r_vel)
        nun = vel[0] - (xvn + dn[1])
        nue = vel[1] - (xve + de[1])
        if nun * nun + nue * nue <= 2.0 * s * gate2:
            _kf_update_cov(ph, kv, s)
            for i in range(3):
                dn[i] += kv[i] * nun
                de[i] += kv[i] * nue
            fused = True
        else:
            self._cnt["gps_innov_rejected"] += 1
        # ---- vertical
        self._prop_cov_v(t)
        pv = self._pv
        dv = [0.0, 0.0, 0.0, 0.0]
        kp4, s = _kf_gain(pv, _H_P, r_v)
        nu = pos[2] - xpd
        if nu * nu <= s * gate2:
            _kf_update_cov(pv, kp4, s)
            dv = [kp4[i] * nu for i in range(4)]
        else:
            self._cnt["gps_innov_rejected"] += 1
        kv4, s = _kf_gain(pv, _H_V, r_vel)
        nu = vel[2] - (xvd + dv[1])
        if nu * nu <= s * gate2:
            _kf_update_cov(pv, kv4, s)
            for i in range(4):
                dv[i] += kv4[i] * nu
        else:
            self._cnt["gps_innov_rejected"] += 1
        self._apply(t_m, tuple(dn), tuple(de), tuple(dv))
        if fused:
            self._t_gps_fused = t
            self._hold_n, self._hold_e = self._pn, self._pe
