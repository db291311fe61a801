"""Sensor models of the simulated vehicle: IMU, magnetometer, barometer, GPS (pure, seeded).

Everything here is pure: no clock, no I/O, no logging, no global randomness. Time is an
argument and the only source of noise is the injected :class:`numpy.random.Generator`.

Frames. The plant's truth is in the thesis frames (ENU inertial, FLU body); what a
sensor reports is in MAVLink frames (NED inertial, FRD body), because that is what
HIL_SENSOR / HIL_GPS carry. Every conversion goes through :mod:`autopilot.frames`.

Noise model (per axis, per channel), as in the Gazebo/RotorS IMU plugin::

    reading = truth + turn_on_bias + b_k + w_k
    w_k ~ N(0, sigma_white^2 + density^2 / dt_nominal)            white noise
    b_k = phi b_{k-1} + N(0, sigma_b^2),  phi = exp(-dt / tau)     bias (Gauss-Markov)
    sigma_b^2 = rw^2 tau / 2 (1 - exp(-2 dt / tau))   (-> rw^2 dt as tau -> inf)
    turn_on_bias ~ N(0, sigma_turn_on^2), drawn once

Profiles (:data:`PROFILES`): ``ideal`` (no noise), ``default`` (jMAVSim's figures:
accel 0.05 m/s^2, gyro 0.01 rad/s, mag 0.005 G, baro 0.1 m, white per sample) and
``gazebo`` (the PX4 Gazebo-classic plugins' noise densities, random walks and rates).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from autopilot.frames import (
    enu_to_ned,
    flu_to_frd,
    ned_to_geodetic,
    q_flu_enu_to_frd_ned,
    quat_rotate_inverse,
)
from autopilot.types import GpsSample, Quat, SensorSample, Vec3

# HIL_SENSOR fields_updated groups (MAVLink HIL_SENSOR_UPDATED_FLAGS); a group counts
# for PX4 only when all of its bits are set.
FIELDS_ACCEL = 0x0007
FIELDS_GYRO = 0x0038
FIELDS_MAG = 0x01C0
FIELDS_BARO = 0x1A00  # abs_pressure (bit 9), pressure_alt (bit 11), temperature (bit 12)
FIELDS_DIFF = 0x0400
FIELDS_ALL_BUT_DIFF = FIELDS_ACCEL | FIELDS_GYRO | FIELDS_MAG | FIELDS_BARO  # 0x1BFF

# International Standard Atmosphere, troposphere (ISO 2533).
ISA_P0_HPA = 1013.25  # sea-level pressure [hPa]
ISA_T0_K = 288.15  # sea-level temperature [K]
ISA_LAPSE_K_M = 0.0065  # temperature lapse rate [K/m]
ISA_EXPONENT = 5.255877  # g M / (R L)
KELVIN = 273.15


def isa_pressure_hpa(alt_msl_m: float, p0_hpa: float = ISA_P0_HPA) -> float:
    """ISA static pressure [hPa] at ``alt_msl_m`` [m] (troposphere)."""
    return p0_hpa * (1.0 - ISA_LAPSE_K_M * alt_msl_m / ISA_T0_K) ** ISA_EXPONENT


def isa_altitude_m(pressure_hpa: float, p0_hpa: float = ISA_P0_HPA) -> float:
    """Inverse of :func:`isa_pressure_hpa`: pressure altitude [m] of ``pressure_hpa``."""
    return ISA_T0_K / ISA_LAPSE_K_M * (1.0 - (pressure_hpa / p0_hpa) ** (1.0 / ISA_EXPONENT))


def isa_temperature_c(alt_msl_m: float) -> float:
    """ISA temperature [deg C] at ``alt_msl_m`` [m]."""
    return ISA_T0_K - ISA_LAPSE_K_M * alt_msl_m - KELVIN


def earth_field_ned_gauss(
    intensity_gauss: float, inclination_deg: float, declination_deg: float
) -> Vec3:
    """Earth magnetic field [gauss] in NED from total intensity, inclination (down
    positive) and declination (east of true north positive)."""
    inc = math.radians(inclination_deg)
    dec = math.radians(declination_deg)
    h = intensity_gauss * math.cos(inc)
    return (h * math.cos(dec), h * math.sin(dec), intensity_gauss * math.sin(inc))


# --------------------------------------------------------------------------- configuration
@dataclass(frozen=True, slots=True)
class NoiseChannel:
    """Noise of one 3-axis (or scalar) channel, in the channel's unit.

    Attributes
    ----------
    sigma : float
        White noise standard deviation per sample [unit].
    density : float
        White noise density [unit/sqrt(Hz)]; adds density / sqrt(dt) per sample.
    bias_rw : float
        Bias random walk [unit/sqrt(s)].
    bias_tau_s : float
        Bias correlation time [s]; ``inf`` for a pure random walk.
    turn_on_sigma : float
        Standard deviation of the constant turn-on bias [unit].
    """

    sigma: float = 0.0
    density: float = 0.0
    bias_rw: float = 0.0
    bias_tau_s: float = math.inf
    turn_on_sigma: float = 0.0

    def __post_init__(self) -> None:
        for name in ("sigma", "density", "bias_rw", "turn_on_sigma"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"NoiseChannel.{name} must be finite and >= 0, got {v!r}")
        if not self.bias_tau_s > 0.0:
            raise ValueError(f"NoiseChannel.bias_tau_s must be > 0, got {self.bias_tau_s!r}")

    def white_sigma(self, dt_s: float) -> float:
        """Per-sample white noise sigma [unit] at sample period ``dt_s`` [s]."""
        return math.sqrt(self.sigma**2 + self.density**2 / dt_s)

    def bias_step(self, dt_s: float) -> tuple[float, float]:
        """(phi, sigma_b) of the discrete Gauss-Markov bias over ``dt_s`` [s]."""
        if math.isinf(self.bias_tau_s):
            return 1.0, self.bias_rw * math.sqrt(dt_s)
        phi = math.exp(-dt_s / self.bias_tau_s)
        var = self.bias_rw**2 * self.bias_tau_s / 2.0 * (1.0 - phi * phi)
        return phi, math.sqrt(var)


QUIET = NoiseChannel()


@dataclass(frozen=True, slots=True)
class SensorProfile:
    """A named set of noise figures and update rates.

    Attributes
    ----------
    name : str
        Profile name.
    accel, gyro, mag : NoiseChannel
        [m/s^2], [rad/s], [gauss], per body axis.
    baro_alt : NoiseChannel
        Barometric altitude noise [m] (mapped to pressure through the ISA).
    gps_h, gps_v : NoiseChannel
        GPS horizontal / vertical position noise [m].
    gps_vel : NoiseChannel
        GPS velocity noise [m/s], per NED axis.
    mag_rate_hz, baro_rate_hz : float | None
        Update rates; ``None`` means "fresh in every HIL_SENSOR frame".
    """

    name: str
    accel: NoiseChannel = QUIET
    gyro: NoiseChannel = QUIET
    mag: NoiseChannel = QUIET
    baro_alt: NoiseChannel = QUIET
    gps_h: NoiseChannel = QUIET
    gps_v: NoiseChannel = QUIET
    gps_vel: NoiseChannel = QUIET
    mag_rate_hz: float | None = None
    baro_rate_hz: float | None = None


#: The three shipped profiles. Sources: jMAVSim ``SimpleSensors`` (default) and the PX4
#: Gazebo-classic ``gazebo_imu_plugin`` / ``gazebo_magnetometer_plugin`` /
#: ``gazebo_barometer_plugin`` / ``gazebo_gps_plugin`` defaults (gazebo).
PROFILES: dict[str, SensorProfile] = {
    "ideal": SensorProfile("ideal"),
    "default": SensorProfile(
        "default",
        accel=NoiseChannel(sigma=0.05),
        gyro=NoiseChannel(sigma=0.01),
        mag=NoiseChannel(sigma=0.005),
        baro_alt=NoiseChannel(sigma=0.1),
        gps_h=NoiseChannel(sigma=0.1),
        gps_v=NoiseChannel(sigma=0.15),
        gps_vel=NoiseChannel(sigma=0.05),
    ),
    "gazebo": SensorProfile(
        "gazebo",
        accel=NoiseChannel(density=0.004, bias_rw=0.006, bias_tau_s=300.0, turn_on_sigma=0.196),
        gyro=NoiseChannel(
            density=0.0003394, bias_rw=3.8785e-5, bias_tau_s=1000.0, turn_on_sigma=0.0087
        ),
        mag=NoiseChannel(density=0.0004, bias_rw=6.4e-6, bias_tau_s=600.0),
        baro_alt=NoiseChannel(sigma=0.085, bias_rw=0.0),  # 1 Pa RMS at sea level
        gps_h=NoiseChannel(sigma=0.02, bias_rw=0.4, bias_tau_s=60.0),
        gps_v=NoiseChannel(sigma=0.04, bias_rw=0.8, bias_tau_s=60.0),
        gps_vel=NoiseChannel(sigma=0.06),
        mag_rate_hz=100.0,
        baro_rate_hz=50.0,
    ),
}


@dataclass(frozen=True, slots=True)
class SensorConfig:
    """Where the vehicle is and how the GPS behaves.

    Attributes
    ----------
    home_lat_deg, home_lon_deg : float
        WGS-84 position [deg] of the ENU origin (default: PX4 SITL's Zurich home).
    home_alt_m : float
        Altitude [m] AMSL of the ENU origin.
    mag_intensity_gauss, mag_inclination_deg, mag_declination_deg : float
        Earth field at home: total intensity [G], inclination [deg] (down positive),
        declination [deg] (east positive). Defaults: WMM at the default home.
    sea_level_pressure_hpa : float
        QNH [hPa] used for the ISA pressure.
    gps_rate_hz : float
        HIL_GPS rate [Hz].
    gps_delay_s : float
        Measurement-to-report latency [s].
    gps_eph_m, gps_epv_m : float
        Reported accuracy [m] (sent as cm).
    gps_satellites : int
        Reported satellites visible.
    """

    home_lat_deg: float = 47.397742
    home_lon_deg: float = 8.545594
    home_alt_m: float = 488.0
    mag_intensity_gauss: float = 0.484
    mag_inclination_deg: float = 63.6
    mag_declination_deg: float = 3.2
    sea_level_pressure_hpa: float = ISA_P0_HPA
    gps_rate_hz: float = 10.0
    gps_delay_s: float = 0.0
    gps_eph_m: float = 0.3
    gps_epv_m: float = 0.4
    gps_satellites: int = 10

    def __post_init__(self) -> None:
        if not (-90.0 <= self.home_lat_deg <= 90.0 and -180.0 <= self.home_lon_deg <= 180.0):
            raise ValueError(f"home lat/lon out of range: {self.home_lat_deg}, {self.home_lon_deg}")
        if not (-500.0 <= self.home_alt_m <= 10000.0):
            raise ValueError(f"home_alt_m out of range [-500, 10000]: {self.home_alt_m}")
        if not (0.0 < self.mag_intensity_gauss < 2.0):
            raise ValueError(f"mag_intensity_gauss out of range: {self.mag_intensity_gauss}")
        if not (-90.0 <= self.mag_inclination_deg <= 90.0):
            raise ValueError(f"mag_inclination_deg out of range: {self.mag_inclination_deg}")
        if not (0.0 < self.gps_rate_hz <= 100.0):
            raise ValueError(f"gps_rate_hz must be in (0, 100], got {self.gps_rate_hz}")
        if not (0.0 <= self.gps_delay_s <= 2.0):
            raise ValueError(f"gps_delay_s must be in [0, 2], got {self.gps_delay_s}")
        if self.gps_satellites < 6:
            raise ValueError(f"gps_satellites must be >= 6 (EKF2 gate), got {self.gps_satellites}")

    @property
    def mag_field_ned_gauss(self) -> Vec3:
        """Earth field [gauss], NED."""
        return earth_field_ned_gauss(
            self.mag_intensity_gauss, self.mag_inclination_deg, self.mag_declination_deg
        )


@dataclass(frozen=True, slots=True)
class Truth:
    """The plant's true kinematic state as the sensors need it (thesis frames).

    Attributes
    ----------
    t_s : float
        Sim time [s].
    pos_enu_m : Vec3
        Position [m] relative to home, ENU.
    vel_enu_m_s : Vec3
        Velocity [m/s], ENU.
    q_flu_to_enu : Quat
        Attitude (w, x, y, z), body FLU -> ENU.
    rate_flu_rad_s : Vec3
        Body rates [rad/s], FLU.
    specific_force_flu_m_s2 : Vec3
        Specific force (non-gravitational acceleration) [m/s^2], body FLU; an ideal
        accelerometer at rest reads (0, 0, +g) here.
    """

    t_s: float
    pos_enu_m: Vec3
    vel_enu_m_s: Vec3
    q_flu_to_enu: Quat
    rate_flu_rad_s: Vec3
    specific_force_flu_m_s2: Vec3


# --------------------------------------------------------------------------- the models
@dataclass(slots=True)
class _Channel:
    """Mutable per-channel noise state: turn-on bias, drifting bias, held output."""

    noise: NoiseChannel
    n: int
    turn_on: list[float] = field(default_factory=list)
    bias: list[float] = field(default_factory=list)
    last_t_s: float | None = None
    quiet: bool = False  # no noise at all: readings are the truth
    white: float = 0.0  # per-sample white sigma at the channel's period
    step_dt: float = -1.0  # dt of the cached (phi, sigma_b)
    phi: float = 1.0
    sigma_b: float = 0.0


class SensorSuite:
    """IMU + magnetometer + barometer + GPS of one vehicle.

    Parameters
    ----------
    profile : SensorProfile
        Noise figures and rates.
    config : SensorConfig
        Home, Earth field, GPS timing.
    rng : numpy.random.Generator
        The only randomness source (seed it for reproducible runs).
    imu_period_s : float
        Nominal HIL_SENSOR period [s] (turns noise densities into per-sample sigmas).
    """

    def __init__(
        self,
        profile: SensorProfile,
        config: SensorConfig,
        rng: np.random.Generator,
        imu_period_s: float = 0.004,
    ) -> None:
        if not imu_period_s > 0.0:
            raise ValueError(f"imu_period_s must be > 0, got {imu_period_s}")
        self.profile = profile
        self.config = config
        self.imu_period_s = imu_period_s
        self._rng = rng
        self._pool: list[float] = []
        self._pool_i = 0
        self._mag_ned = config.mag_field_ned_gauss
        self._ch = {
            name: self._make_channel(getattr(profile, name), n)
            for name, n in (
                ("accel", 3),
                ("gyro", 3),
                ("mag", 3),
                ("baro_alt", 1),
                ("gps_h", 2),
                ("gps_v", 1),
                ("gps_vel", 3),
            )
        }
        rate = {"mag": profile.mag_rate_hz, "baro_alt": profile.baro_rate_hz}
        self._period = {
            name: imu_period_s if rate.get(name) is None else max(imu_period_s, 1.0 / rate[name])
            for name in ("accel", "gyro", "mag", "baro_alt")
        }
        for name, ch in self._ch.items():
            ch.quiet = ch.noise == QUIET
            ch.white = ch.noise.white_sigma(
                1.0 / config.gps_rate_hz if name in _GPS else self._period[name]
            )
        self._next_mag_t = -math.inf
        self._next_baro_t = -math.inf
        self._held_mag: Vec3 = (0.0, 0.0, 0.0)
        self._held_baro: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._next_gps_t = -math.inf
        self._gps_queue: list[GpsSample] = []

    def _make_channel(self, noise: NoiseChannel, n: int) -> _Channel:
        if noise.turn_on_sigma > 0.0:
            turn_on = [noise.turn_on_sigma * w for w in self._normals(n)]
        else:
            turn_on = [0.0] * n
        return _Channel(noise, n, turn_on, [0.0] * n)

    def _normals(self, n: int) -> list[float]:
        """n standard normal draws (from a block drawn from the injected generator)."""
        pool = self._pool
        if len(pool) - self._pool_i < n:
            self._pool = pool = pool[self._pool_i :] + self._rng.standard_normal(1024).tolist()
            self._pool_i = 0
        i = self._pool_i
        self._pool_i = i + n
        return pool[i : i + n]

    def _noisy(self, name: str, values: tuple[float, ...], t_s: float) -> tuple[float, ...]:
        """values + turn-on bias + bias (advanced to t_s) + white noise, per axis."""
        ch = self._ch[name]
        dt_s = 0.0 if ch.last_t_s is None else max(0.0, t_s - ch.last_t_s)
        ch.last_t_s = t_s
        if ch.quiet:
            return values
        nz = ch.noise
        if dt_s > 0.0 and nz.bias_rw > 0.0:
            if dt_s != ch.step_dt:  # (phi, sigma_b) are cached for the usual period
                ch.step_dt = dt_s
                ch.phi, ch.sigma_b = nz.bias_step(dt_s)
            phi, sb = ch.phi, ch.sigma_b
            ch.bias = [phi * b + sb * w for b, w in zip(ch.bias, self._normals(ch.n), strict=True)]
        # (list comprehensions: faster than generators here, 4 calls per HIL_SENSOR frame)
        sw = ch.white
        if sw > 0.0:
            parts = zip(values, ch.turn_on, ch.bias, self._normals(ch.n), strict=True)
            return tuple([v + t + b + sw * w for v, t, b, w in parts])
        return tuple([v + t + b for v, t, b in zip(values, ch.turn_on, ch.bias, strict=True)])

    # ------------------------------------------------------------------ HIL_SENSOR
    def sample(self, truth: Truth) -> SensorSample:
        """One HIL_SENSOR frame at ``truth.t_s`` (call once per sensor period).

        Magnetometer and barometer are refreshed at the profile's rates; between
        refreshes their last values are repeated and their ``fields_updated`` bits clear.
        """
        t = truth.t_s
        accel = self._noisy("accel", flu_to_frd(truth.specific_force_flu_m_s2), t)
        gyro = self._noisy("gyro", flu_to_frd(truth.rate_flu_rad_s), t)
        fields = FIELDS_ACCEL | FIELDS_GYRO

        if t + _SLACK_S >= self._next_mag_t:
            self._next_mag_t = _next_due(self._next_mag_t, t, self.profile.mag_rate_hz)
            q_frd_to_ned = q_flu_enu_to_frd_ned(truth.q_flu_to_enu)
            mag_true = quat_rotate_inverse(q_frd_to_ned, self._mag_ned)
            self._held_mag = self._noisy("mag", mag_true, t)  # type: ignore[assignment]
            fields |= FIELDS_MAG

        if t + _SLACK_S >= self._next_baro_t:
            self._next_baro_t = _next_due(self._next_baro_t, t, self.profile.baro_rate_hz)
            alt_true = self.config.home_alt_m + truth.pos_enu_m[2]
            (alt_meas,) = self._noisy("baro_alt", (alt_true,), t)
            p_hpa = isa_pressure_hpa(alt_meas, self.config.sea_level_pressure_hpa)
            self._held_baro = (p_hpa, isa_altitude_m(p_hpa), isa_temperature_c(alt_true))
            fields |= FIELDS_BARO

        p_hpa, p_alt, temp_c = self._held_baro
        return SensorSample(
            t_s=t,
            accel_frd_m_s2=accel,  # type: ignore[arg-type]
            gyro_frd_rad_s=gyro,  # type: ignore[arg-type]
            mag_frd_gauss=self._held_mag,
            abs_pressure_hpa=p_hpa,
            pressure_alt_m=p_alt,
            temperature_c=temp_c,
            fields_updated=fields,
        )

    # ------------------------------------------------------------------ HIL_GPS
    def gps(self, truth: Truth) -> GpsSample | None:
        """The GPS fix to report at ``truth.t_s``, or None if none is due.

        Fixes are measured at ``gps_rate_hz`` and released ``gps_delay_s`` later; call
        this once per sensor period. The returned sample's ``t_s`` is its measurement
        time.
        """
        t = truth.t_s
        cfg = self.config
        if t + _SLACK_S >= self._next_gps_t:
            self._next_gps_t = _next_due(self._next_gps_t, t, cfg.gps_rate_hz)
            n, e, d = enu_to_ned(truth.pos_enu_m)
            n, e = self._noisy("gps_h", (n, e), t)
            (d,) = self._noisy("gps_v", (d,), t)
            vel = self._noisy("gps_vel", enu_to_ned(truth.vel_enu_m_s), t)
            lat, lon, alt = ned_to_geodetic(
                (n, e, d), cfg.home_lat_deg, cfg.home_lon_deg, cfg.home_alt_m
            )
            self._gps_queue.append(
                GpsSample(
                    t_s=t,
                    lat_deg=lat,
                    lon_deg=lon,
                    alt_msl_m=alt,
                    vel_ned_m_s=vel,  # type: ignore[arg-type]
                    eph_m=cfg.gps_eph_m,
                    epv_m=cfg.gps_epv_m,
                    fix_type=3,
                    satellites=cfg.gps_satellites,
                )
            )
        out = None
        while self._gps_queue and self._gps_queue[0].t_s + cfg.gps_delay_s <= t + _SLACK_S:
            out = self._gps_queue.pop(0)  # the newest released fix wins
        return out


_GPS = frozenset({"gps_h", "gps_v", "gps_vel"})
#: tolerance [s] on due times: sample times are sums of float periods
_SLACK_S = 1e-9


def _next_due(prev_due: float, t_s: float, rate_hz: float | None) -> float:
    """Next refresh time [s] after a refresh at ``t_s`` (no catch-up bursts)."""
    if rate_hz is None:
        return -math.inf
    period = 1.0 / rate_hz
    nxt = prev_due + period if math.isfinite(prev_due) else t_s + period
    if nxt <= t_s + _SLACK_S:  # fell behind (e.g. after a pause): re-anchor
        nxt = t_s + period
    return nxt


def profile_by_name(name: str) -> SensorProfile:
    """The shipped profile ``name``; ValueError naming the choices otherwise."""
    try:
        return PROFILES[name]
    except KeyError:
        raise ValueError(
            f"unknown sensor profile {name!r}; choose from {sorted(PROFILES)}"
        ) from None


__all__ = [
    "FIELDS_ACCEL",
    "FIELDS_ALL_BUT_DIFF",
    "FIELDS_BARO",
    "FIELDS_GYRO",
    "FIELDS_MAG",
    "NoiseChannel",
    "PROFILES",
    "SensorConfig",
    "SensorProfile",
    "SensorSuite",
    "Truth",
    "earth_field_ned_gauss",
    "isa_altitude_m",
    "isa_pressure_hpa",
    "isa_temperature_c",
    "profile_by_name",
]
