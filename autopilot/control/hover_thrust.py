"""Online hover-thrust estimate: a scalar Kalman filter on vertical acceleration vs thrust.

The same idea as PX4's ``mc_hover_thrust_estimator`` (a zero-order Kalman filter whose
state is the hover thrust, fed with the vertical acceleration and the thrust setpoint),
written for the offboard side, which knows only what it sends and what the vehicle
reports: the normalised thrust it streams and the vertical velocity of
LOCAL_POSITION_NED. Pure: time is an argument, no clock, no I/O.

Model
-----
With the thrust curve ``shape(u)`` (proportional to the collective thrust at normalised
thrust u; e.g. the motor model of :mod:`autopilot.thrust`), body tilt c = cos(phi) cos(theta)
(the z-z element of R, eq. 2.9) and the unknown hover thrust u_h,

    a_up + g = g * shape(u) * c / shape(u_h)                  [m/s^2]

State r = shape(u_h0) / shape(u_h) (1 when the initial hover thrust u_h0 is right), so
the measurement is *linear* in the state:

    z = dv_up / dt + g = H r,   H = g * mean(shape(u) c) / shape(u_h0)

where dv_up / dt is the change of the vertical velocity over a window of at least
``window_s`` and the mean is over the same window shifted back by ``delay_s`` (the time the
vehicle takes to turn a thrust command into acceleration, plus the estimate's delay).
Integrating over a window instead of differentiating each sample keeps the measurement
noise small without a low-pass filter and makes the pairing of thrust and acceleration
exact in a hold. Windows with a vertical speed above ``max_climb_m_s`` are skipped
(drag). Random-walk process noise ``process_noise_per_s`` lets r follow a slow
change (battery sag); innovations beyond ``gate_sigma`` standard deviations are rejected
(a gust, a landing impact); windows with |1 - c| > 1 - cos(``max_tilt_deg``) or a saturated
thrust are skipped. u_h is clamped to [``hover_min``, ``hover_max``].
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class HoverThrustConfig:
    """Tuning of :class:`HoverThrustEstimator` (units in the names).

    Attributes
    ----------
    sigma_init : float
        Initial standard deviation of r (relative error of the hover thrust's thrust) [-].
    process_noise_per_s : float
        Random-walk standard deviation of r per sqrt(second) [1/sqrt(s)].
    acc_noise_m_s2 : float
        Standard deviation of one window's mean vertical acceleration [m/s^2].
    window_s : float
        Shortest window over which the velocity change is taken [s].
    delay_s : float
        Thrust command -> measured acceleration delay [s].
    gate_sigma : float
        Innovation gate [standard deviations].
    max_tilt_deg : float
        No update while tilted more than this [deg].
    hover_min, hover_max : float
        Bounds of the estimate [normalised thrust].
    thrust_sat : float
        Windows whose thrust reaches within this of 0 or 1 are skipped [-].
    max_climb_m_s : float
        Windows that start or end with a vertical speed above this are skipped [m/s]:
        drag and the rotors' inflow change the thrust while climbing or sinking, which the
        model (thrust alone) would read as a wrong hover thrust.
    gravity_m_s2 : float
        g [m/s^2].
    """

    sigma_init: float = 0.3
    process_noise_per_s: float = 0.01
    acc_noise_m_s2: float = 1.0
    window_s: float = 0.1
    delay_s: float = 0.1
    gate_sigma: float = 3.0
    max_tilt_deg: float = 35.0
    hover_min: float = 0.1
    hover_max: float = 0.9
    thrust_sat: float = 0.02
    max_climb_m_s: float = 0.4
    gravity_m_s2: float = 9.81

    def __post_init__(self) -> None:
        for name in ("sigma_init", "acc_noise_m_s2", "window_s", "gate_sigma", "gravity_m_s2"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"hover thrust estimator: {name} must be > 0, got {v!r}")
        for name in ("process_noise_per_s", "delay_s", "thrust_sat", "max_climb_m_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"hover thrust estimator: {name} must be >= 0, got {v!r}")
        if not 0.0 < self.hover_min < self.hover_max < 1.0:
            raise ValueError("hover thrust estimator: need 0 < hover_min < hover_max < 1")
        if not 0.0 < self.max_tilt_deg < 90.0:
            raise ValueError("hover thrust estimator: max_tilt_deg must be in (0, 90)")


class HoverThrustEstimator:
    """Scalar Kalman filter of the hover thrust (see module docstring).

    Parameters
    ----------
    hover_init : float
        Initial hover thrust u_h0 [normalised], e.g. MPC_THR_HOVER.
    shape : callable
        ``shape(u) -> float``, proportional to the collective thrust at normalised thrust
        u, increasing on [0, 1].
    config : HoverThrustConfig
    """

    def __init__(
        self,
        hover_init: float,
        shape: Callable[[float], float],
        config: HoverThrustConfig | None = None,
    ):
        self.cfg = config or HoverThrustConfig()
        if not (
            math.isfinite(hover_init) and self.cfg.hover_min <= hover_init <= self.cfg.hover_max
        ):
            raise ValueError(
                f"hover thrust {hover_init!r} outside [{self.cfg.hover_min}, {self.cfg.hover_max}]"
            )
        self.hover_init = float(hover_init)
        self.shape = shape
        self._f0 = shape(self.hover_init)
        if not (math.isfinite(self._f0) and self._f0 > 0.0):
            raise ValueError("thrust shape must be positive at the hover thrust")
        lo, hi = self.cfg.hover_min, self.cfg.hover_max
        self._r_lo = self._f0 / shape(hi)
        self._r_hi = self._f0 / shape(lo)
        self._cos_min = math.cos(math.radians(self.cfg.max_tilt_deg))
        self.reset()

    def reset(self) -> None:
        """Back to the initial hover thrust and its uncertainty."""
        self.r = 1.0
        self.var = self.cfg.sigma_init**2
        self._hist: deque[tuple[float, float, bool]] = deque()
        self._t_v: float | None = None
        self._v0 = 0.0
        self.updates = 0
        self.rejected = 0
        self.last_innovation_m_s2 = 0.0

    @property
    def hover_thrust(self) -> float:
        """Current estimate u_h [normalised], within [hover_min, hover_max]."""
        return self._hover_from_r(self.r)

    @property
    def sigma(self) -> float:
        """Standard deviation of r [-]."""
        return math.sqrt(self.var)

    def _hover_from_r(self, r: float) -> float:
        # solve shape(u) = f0 / r on [hover_min, hover_max] by bisection (shape increasing)
        want = self._f0 / r
        lo, hi = self.cfg.hover_min, self.cfg.hover_max
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            if self.shape(mid) < want:
                lo = mid
            else:
                hi = mid
        return 0.5 * (lo + hi)

    def update(
        self, t_s: float, vel_up_m_s: float, cos_tilt: float, thrust_norm: float, airborne: bool
    ) -> bool:
        """Feed one sample; True if a window closed and updated the estimate.

        Parameters
        ----------
        t_s : float
            Time of validity of the velocity [s] (vehicle clock).
        vel_up_m_s : float
            Vertical velocity [m/s], up positive (ENU z).
        cos_tilt : float
            cos(phi) cos(theta) of the vehicle now [-].
        thrust_norm : float
            Normalised thrust sent at ``t_s`` [0..1].
        airborne : bool
            False on the ground (no update: the ground carries the weight).
        """
        if not all(math.isfinite(v) for v in (t_s, vel_up_m_s, cos_tilt, thrust_norm)):
            return False
        cfg = self.cfg
        hist = self._hist
        if hist and t_s <= hist[-1][0]:
            if t_s < hist[-1][0]:  # time went back: start over (keep the estimate)
                hist.clear()
                self._t_v = None
            return False
        sat = thrust_norm <= cfg.thrust_sat or thrust_norm >= 1.0 - cfg.thrust_sat
        usable = airborne and not sat and cos_tilt >= self._cos_min
        hist.append((t_s, self.shape(thrust_norm) * cos_tilt / self._f0, usable))
        # keep what the delayed window can still need
        while len(hist) > 2 and hist[1][0] < t_s - cfg.delay_s - 4.0 * cfg.window_s:
            hist.popleft()
        if self._t_v is None:
            self._t_v, self._v0 = t_s, vel_up_m_s
            return False
        dt = t_s - self._t_v
        if dt < cfg.window_s:
            return False
        t0, v0 = self._t_v, self._v0
        self._t_v, self._v0 = t_s, vel_up_m_s
        mean, ok = self._mean(t0 - cfg.delay_s, t_s - cfg.delay_s)
        if not ok or dt > 5.0 * cfg.window_s:
            return False
        vmax = cfg.max_climb_m_s
        if vmax > 0.0 and (abs(v0) > vmax or abs(vel_up_m_s) > vmax):
            return False
        g = cfg.gravity_m_s2
        z = (vel_up_m_s - v0) / dt + g
        h = g * mean
        # predict: random walk over dt
        self.var += cfg.process_noise_per_s**2 * dt
        s = h * h * self.var + cfg.acc_noise_m_s2**2
        innov = z - h * self.r
        self.last_innovation_m_s2 = innov
        if innov * innov > cfg.gate_sigma**2 * s:
            self.rejected += 1
            return False
        k = self.var * h / s
        r = self.r + k * innov
        self.var *= 1.0 - k * h
        self.r = min(self._r_hi, max(self._r_lo, r))
        self.updates += 1
        return True

    def _mean(self, t_a: float, t_b: float) -> tuple[float, bool]:
        """Time-weighted mean of the thrust term over [t_a, t_b] (zero-order hold)."""
        hist = self._hist
        if not hist or hist[0][0] > t_a:
            return 0.0, False
        acc = 0.0
        ok = True
        n = len(hist)
        for i in range(n):
            t_i, f_i, use_i = hist[i]
            t_next = hist[i + 1][0] if i + 1 < n else math.inf
            a = max(t_a, t_i)
            b = min(t_b, t_next)
            if b > a:
                acc += f_i * (b - a)
                ok = ok and use_i
        return acc / (t_b - t_a), ok
