"""PX4 v1.14 ``RateControl`` and the gyro filters in front of it (pure).

Rate PID (PX4 ``src/lib/rate_control/rate_control.cpp``, ``MulticopterRateControl``),
per axis, in normalised torque units::

    torque = P e + I_state - D * d(omega)/dt + FF * omega_sp,   e = omega_sp - omega

* the derivative acts on the measurement (PX4's filtered angular acceleration), not on
  the error, so a setpoint step gives no derivative kick;
* P, I, D are multiplied by MC_*RATE_K (the "ideal form" gain);
* the integrator is updated *after* the output is formed (the output uses the previous
  state), only when not landed, with ``I += f(e) * K_I * e * dt`` where
  ``f(e) = max(0, 1 - (e / 400 deg/s)^2)`` damps it for large errors, and is clamped to
  +-MC_*_INT_LIM;
* anti-windup from the allocator: an axis whose torque could not be allocated in the
  positive (negative) direction only integrates negative (positive) errors.

Gyro filters (PX4 ``vehicle_angular_velocity``): the rate is low-passed at
IMU_GYRO_CUTOFF and its derivative (backward difference of the unfiltered rate) at
IMU_DGYRO_CUTOFF, both second-order Butterworth (PX4's ``LowPassFilter2p``) at the gyro
sample rate. Body FRD, rad/s. dt is an argument; no clock.
"""

from __future__ import annotations

import math

from autopilot.types import Vec3
from sitl_plant.px4_model.params import InnerLoopParams

#: PX4's I-term attenuation scale [rad/s] (400 deg/s).
I_FACTOR_RATE_RAD_S = math.radians(400.0)
#: PX4's dt guard of the rate loop [s].
DT_MIN_S, DT_MAX_S = 0.000125, 0.02


class LowPass2p:
    """Second-order Butterworth low-pass (direct form II), like PX4's LowPassFilter2p.

    ``cutoff_hz <= 0`` or ``>= sample_hz / 2`` passes the input through unchanged.
    The first sample initialises the state to steady state at that value.
    """

    __slots__ = ("b0", "b1", "b2", "a1", "a2", "d1", "d2", "active", "started")

    def __init__(self, sample_hz: float, cutoff_hz: float):
        self.active = cutoff_hz > 0.0 and sample_hz > 2.0 * cutoff_hz
        self.b0 = 1.0
        self.b1 = self.b2 = self.a1 = self.a2 = 0.0
        if self.active:
            ohm = math.tan(math.pi * cutoff_hz / sample_hz)
            c = 1.0 + 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm
            self.b0 = ohm * ohm / c
            self.b1 = 2.0 * self.b0
            self.b2 = self.b0
            self.a1 = 2.0 * (ohm * ohm - 1.0) / c
            self.a2 = (1.0 - 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm) / c
        self.reset()

    def reset(self) -> None:
        """Forget the state (the next sample re-initialises it)."""
        self.d1 = self.d2 = 0.0
        self.started = False

    def apply(self, x: float) -> float:
        """Filter one sample."""
        if not self.active:
            return x
        if not self.started:  # steady state at x: d = x / (1 + a1 + a2)
            self.d1 = self.d2 = x / (1.0 + self.a1 + self.a2)
            self.started = True
        d0 = x - self.a1 * self.d1 - self.a2 * self.d2
        if not math.isfinite(d0):
            d0 = x
        y = self.b0 * d0 + self.b1 * self.d1 + self.b2 * self.d2
        self.d2 = self.d1
        self.d1 = d0
        return y


class GyroFilter:
    """Rate and angular-acceleration filters of PX4's ``vehicle_angular_velocity``.

    ``update(rate_raw, dt)`` -> (filtered rate [rad/s], filtered angular acceleration
    [rad/s^2]), body FRD.
    """

    __slots__ = ("_lp_rate", "_lp_acc", "_prev")

    def __init__(self, sample_hz: float, gyro_cutoff_hz: float, dgyro_cutoff_hz: float):
        self._lp_rate = [LowPass2p(sample_hz, gyro_cutoff_hz) for _ in range(3)]
        self._lp_acc = [LowPass2p(sample_hz, dgyro_cutoff_hz) for _ in range(3)]
        self._prev: Vec3 | None = None

    def reset(self) -> None:
        """Forget the filter states and the previous sample."""
        for f in (*self._lp_rate, *self._lp_acc):
            f.reset()
        self._prev = None

    def update(self, rate_raw: Vec3, dt_s: float) -> tuple[Vec3, Vec3]:
        """Filter one gyro sample taken ``dt_s`` [s] after the previous one."""
        prev = self._prev if self._prev is not None else rate_raw
        self._prev = rate_raw
        inv = 1.0 / dt_s if dt_s > 0.0 else 0.0
        lr, la = self._lp_rate, self._lp_acc
        rate = (lr[0].apply(rate_raw[0]), lr[1].apply(rate_raw[1]), lr[2].apply(rate_raw[2]))
        acc = (
            la[0].apply((rate_raw[0] - prev[0]) * inv),
            la[1].apply((rate_raw[1] - prev[1]) * inv),
            la[2].apply((rate_raw[2] - prev[2]) * inv),
        )
        return rate, acc


class RateControl:
    """PX4's rate PID with feed-forward, I-term attenuation and allocator anti-windup.

    Parameters
    ----------
    params : InnerLoopParams
        MC_*RATE_P/I/D/FF/K and MC_*_INT_LIM.
    """

    __slots__ = ("kp", "ki", "kd", "kff", "int_lim", "integral", "sat_pos", "sat_neg")

    def __init__(self, params: InnerLoopParams):
        self.kp, self.ki, self.kd, self.kff = params.rate_gains
        self.int_lim: Vec3 = params.rate_int_lim
        self.reset()

    def reset(self) -> None:
        """Zero the integrator and the saturation flags (PX4 resets it when disarmed)."""
        self.integral = [0.0, 0.0, 0.0]
        self.sat_pos = [False, False, False]
        self.sat_neg = [False, False, False]

    def set_saturation(self, positive: tuple[bool, ...], negative: tuple[bool, ...]) -> None:
        """Allocator feedback: which axes could not get more (less) torque."""
        self.sat_pos = list(positive)
        self.sat_neg = list(negative)

    def update(
        self, rate: Vec3, rate_sp: Vec3, angular_accel: Vec3, dt_s: float, landed: bool
    ) -> Vec3:
        """Normalised torque (roll, pitch, yaw) for one step.

        Parameters
        ----------
        rate, rate_sp : Vec3
            Filtered body rate and its setpoint [rad/s], FRD.
        angular_accel : Vec3
            Filtered body angular acceleration [rad/s^2], FRD (D term).
        dt_s : float
            Time since the previous step [s] (clamped to PX4's [0.125 ms, 20 ms]).
        landed : bool
            Landed or maybe landed: the integrator is frozen.
        """
        kp, kd, kff, integ = self.kp, self.kd, self.kff, self.integral
        e0 = rate_sp[0] - rate[0]
        e1 = rate_sp[1] - rate[1]
        e2 = rate_sp[2] - rate[2]
        out = (
            kp[0] * e0 + integ[0] - kd[0] * angular_accel[0] + kff[0] * rate_sp[0],
            kp[1] * e1 + integ[1] - kd[1] * angular_accel[1] + kff[1] * rate_sp[1],
            kp[2] * e2 + integ[2] - kd[2] * angular_accel[2] + kff[2] * rate_sp[2],
        )
        if not landed:
            dt = DT_MIN_S if dt_s < DT_MIN_S else (DT_MAX_S if dt_s > DT_MAX_S else dt_s)
            self._integrate((e0, e1, e2), dt)
        return out

    def _integrate(self, err: Vec3, dt: float) -> None:
        ki, lim, integ = self.ki, self.int_lim, self.integral
        for i in range(3):
            e = err[i]
            if self.sat_pos[i] and e > 0.0:
                e = 0.0  # no further positive saturation
            if self.sat_neg[i] and e < 0.0:
                e = 0.0  # no further negative saturation
            f = e / I_FACTOR_RATE_RAD_S
            f = 1.0 - f * f
            if f < 0.0:
                f = 0.0
            v = integ[i] + f * ki[i] * e * dt
            if math.isfinite(v):
                integ[i] = -lim[i] if v < -lim[i] else (lim[i] if v > lim[i] else v)
