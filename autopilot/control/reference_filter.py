"""Attitude references and their derivatives for the attitude law (eq. 3.10-3.11).

The attitude SMC needs phi_d, theta_d *and* their first and second time derivatives.
Eq. 3.19 only gives the angles, so the derivatives must be generated. Two methods:

``filtered`` (the thesis)
    The Simulink "filtered derivative" block, D(s) = N s / (s + N), applied once for
    the rate and once more (to the rate) for the acceleration. The angle itself is passed
    through unfiltered. On a step command the angles jump, and the derivative spikes
    (about N x the jump, and N^2 x for the second derivative): the limitation the thesis
    names in section 5.2.

``second_order`` (default, ours)
    A critically damped second-order reference filter,
    x'' = omega_n^2 (u - x) - 2 omega_n x', that outputs the smoothed angle, its rate and
    its acceleration together (consistent with one another). For a step it reaches 99 %
    in about 6.6 / omega_n; its impulse response is non-negative, so the output never
    leaves the range of the input (the +-12 deg tilt limit still holds after filtering).

Both are discretised exactly for a zero-order-hold input, so they are stable and
correct at any control rate (``dt_s`` is an argument, never a clock read).
All angles in [rad], rates in [rad/s], accelerations in [rad/s^2].
"""

from __future__ import annotations

import math

from autopilot.config import AttitudeReferenceConfig


class FilteredDerivative:
    """Thesis-style filtered derivative D(s) = N s / (s + N), exact ZOH discretisation.

    The output is the slope of the first-order low-passed input, which is exact for
    a ramp in steady state at any ``dt_s``.

    Parameters
    ----------
    n_rad_s : float
        Filter coefficient N [rad/s] (Simulink's "N").
    """

    __slots__ = ("n_rad_s", "_x", "_y", "_init", "_dt", "_k")

    def __init__(self, n_rad_s: float):
        if not n_rad_s > 0.0:
            raise ValueError(f"filter N must be > 0, got {n_rad_s}")
        self.n_rad_s = n_rad_s
        self._dt = -1.0  # dt of the cached gain _k
        self._k = 0.0
        self.reset()

    def reset(self) -> None:
        """Forget the filter state; the next input initialises it (zero output)."""
        self._x = 0.0
        self._y = 0.0
        self._init = False

    def update(self, u: float, dt_s: float) -> float:
        """Feed ``u`` held over the last ``dt_s`` [s]; return the filtered derivative."""
        if not self._init:
            self._x = u
            self._y = 0.0
            self._init = True
            return 0.0
        if dt_s <= 0.0:
            return self._y
        if abs(dt_s - self._dt) > 1e-9 * dt_s:  # gain cached per dt (to rounding)
            self._dt = dt_s
            self._k = 1.0 - math.exp(-self.n_rad_s * dt_s)
        x_old = self._x
        self._x = x_old + self._k * (u - x_old)
        self._y = (self._x - x_old) / dt_s
        return self._y


class SecondOrderReference:
    """Critically damped 2nd-order reference filter with exact ZOH discretisation.

    State (x, v); dynamics x'' = w^2 (u - x) - 2 w x'. For a constant u over dt the exact
    solution is, with e = x - u: [e, v](t+dt) = exp(-w dt) [[1 + w dt, dt], [-w^2 dt,
    1 - w dt]] [e, v](t).

    Parameters
    ----------
    omega_n_rad_s : float
        Natural frequency w [rad/s].
    """

    __slots__ = ("omega_n_rad_s", "x", "v", "a", "_init", "_dt", "_m")

    def __init__(self, omega_n_rad_s: float):
        if not omega_n_rad_s > 0.0:
            raise ValueError(f"omega_n must be > 0, got {omega_n_rad_s}")
        self.omega_n_rad_s = omega_n_rad_s
        self._dt = -1.0  # dt of the cached transition matrix _m
        self._m = (1.0, 0.0, 0.0, 1.0)
        self.reset()

    def reset(self) -> None:
        """Forget the state; the next input initialises it at rest."""
        self.x = 0.0
        self.v = 0.0
        self.a = 0.0
        self._init = False

    def update(self, u: float, dt_s: float) -> tuple[float, float, float]:
        """Advance by ``dt_s`` [s] with input ``u``; return (x, x', x'')."""
        w = self.omega_n_rad_s
        if not self._init:
            self.x, self.v, self.a = u, 0.0, 0.0
            self._init = True
            return (u, 0.0, 0.0)
        if dt_s > 0.0:
            if abs(dt_s - self._dt) > 1e-9 * dt_s:  # exp(A dt), cached per dt (to rounding)
                wdt = w * dt_s
                k = math.exp(-wdt)
                self._m = (k * (1.0 + wdt), k * dt_s, -k * w * wdt, k * (1.0 - wdt))
                self._dt = dt_s
            m00, m01, m10, m11 = self._m
            e = self.x - u
            v = self.v
            e_new = m00 * e + m01 * v
            v_new = m10 * e + m11 * v
            self.x = u + e_new
            self.v = v_new
            self.a = -w * w * e_new - 2.0 * w * v_new
        return (self.x, self.v, self.a)


class AttitudeReference:
    """phi_d, theta_d -> (angles, rates, accelerations) by the configured method.

    Parameters
    ----------
    config : AttitudeReferenceConfig
        ``method`` is ``"filtered"`` (thesis) or ``"second_order"`` (default).
    """

    __slots__ = ("method", "_d1", "_d2", "_f", "_t_prev")

    def __init__(self, config: AttitudeReferenceConfig):
        self.method = config.method
        if self.method == "filtered":
            n = config.filter_n_rad_s
            self._d1 = (FilteredDerivative(n), FilteredDerivative(n))
            self._d2 = (FilteredDerivative(n), FilteredDerivative(n))
            self._f = ()
        elif self.method == "second_order":
            w = config.omega_n_rad_s
            self._f = (SecondOrderReference(w), SecondOrderReference(w))
            self._d1 = self._d2 = ()
        else:
            raise ValueError(f"unknown attitude reference method {self.method!r}")
        self._t_prev: float | None = None

    def reset(self) -> None:
        """Forget every filter state."""
        for f in self._d1 + self._d2 + self._f:
            f.reset()
        self._t_prev = None

    def update(
        self, t_s: float, phi_d: float, theta_d: float
    ) -> tuple[float, float, float, float, float, float]:
        """New raw references at ``t_s`` [s].

        Returns
        -------
        (phi, theta, phi_dot, theta_dot, phi_ddot, theta_ddot)
            References for eq. 3.10 and 3.11 [rad, rad/s, rad/s^2].
        """
        dt = 0.0 if self._t_prev is None else t_s - self._t_prev
        self._t_prev = t_s
        if self._f:
            fp, ft = self._f
            if fp._init and dt > 0.0 and abs(dt - fp._dt) <= 1e-9 * dt:
                # fast path (hot loop): both channels with the cached exp(A dt), inlined
                m00, m01, m10, m11 = fp._m
                w = fp.omega_n_rad_s
                ww, w2 = w * w, 2.0 * w
                e, v = fp.x - phi_d, fp.v
                e_new = m00 * e + m01 * v
                fp.v = v_new = m10 * e + m11 * v
                fp.x = p = phi_d + e_new
                fp.a = ddp = -ww * e_new - w2 * v_new
                e, v = ft.x - theta_d, ft.v
                e_new = m00 * e + m01 * v
                ft.v = v_t = m10 * e + m11 * v
                ft.x = t = theta_d + e_new
                ft.a = ddt = -ww * e_new - w2 * v_t
                return (p, t, v_new, v_t, ddp, ddt)
            p, dp, ddp = fp.update(phi_d, dt)
            t, dtt, ddt = ft.update(theta_d, dt)
            return (p, t, dp, dtt, ddp, ddt)
        d1p, d1t = self._d1
        d2p, d2t = self._d2
        dp = d1p.update(phi_d, dt)
        dtt = d1t.update(theta_d, dt)
        return (phi_d, theta_d, dp, dtt, d2p.update(dp, dt), d2t.update(dtt, dt))
