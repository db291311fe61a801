"""Online adaptation of the sliding-surface slope alpha (thesis section 3.4, eq. 3.20-3.25).

The "analog neural network" of Fig. 3.2 has inputs e and e' and one weight, alpha:
H = alpha e + e' (eq. 3.20), output s = f(H) with f the tanh (eq. 3.21) or the
"sigmoid" (eq. 3.22, which is a scaled tanh: a tanh(a H / 2)). alpha is moved by
gradient descent on E = e^2 / 2 (eq. 3.23-3.24).

Two update rules (``NnConfig.update``), see docs/thesis-deviations.md:

``corrected`` (default)
    With e = x_d - x, dE/dx = -e; with dx/ds taken as 1 (as the thesis does) and
    dH/dalpha = e, dE/dalpha = -e^2 f'(H), so gradient descent *raises* alpha while the
    error is large: alpha' = +gamma e^2 f'(H), with the true derivative f'.
``printed``
    Eq. 3.25 as printed: alpha' = -gamma e^2 (a - a tanh(H)). For the sigmoid, which has
    no printed derivative, the printed sign is used with the sigmoid's true derivative.
    alpha then only ever shrinks.

Per-second form. The thesis's update is per sample; here gamma is a rate
[1/(m^2 s)] and each update adds ``dt_s * alpha'``, so the adaptation (and the flight)
does not depend on the control rate. A per-sample gamma_thesis equals gamma * dt.
alpha is clipped to [alpha_min, alpha_max] after every update (on every axis, also
those with gamma = 0).
"""

from __future__ import annotations

import math

from autopilot.config import NnConfig

_tanh = math.tanh


def activation(h: float, kind: str, a: float) -> float:
    """f(H) of eq. 3.21 (``"tanh"``: tanh(a H)) or eq. 3.22 (``"sigmoid"``)."""
    if kind == "tanh":
        return _tanh(a * h)  # eq. 3.21
    if kind == "sigmoid":
        ex = math.exp(-a * h) if a * h > -700.0 else math.inf
        if ex == math.inf:
            return -a
        return a * (1.0 - ex) / (1.0 + ex)  # eq. 3.22 (= a tanh(a H / 2))
    raise ValueError(f"unknown activation {kind!r}")


def activation_derivative(h: float, kind: str, a: float) -> float:
    """True df/dH: a (1 - tanh^2(a H)) for tanh, (a^2 / 2)(1 - tanh^2(a H / 2)) for sigmoid."""
    if kind == "tanh":
        t = _tanh(a * h)
        return a * (1.0 - t * t)
    if kind == "sigmoid":
        t = _tanh(0.5 * a * h)
        return 0.5 * a * a * (1.0 - t * t)
    raise ValueError(f"unknown activation {kind!r}")


def printed_derivative(h: float, kind: str, a: float) -> float:
    """The derivative eq. 3.25 uses: "a - a tanh(H)" for tanh; the true one for sigmoid."""
    if kind == "tanh":
        return a - a * _tanh(h)  # eq. 3.25, as printed
    return activation_derivative(h, kind, a)


def alpha_rate(e: float, h: float, gamma: float, kind: str, a: float, update: str) -> float:
    """d(alpha)/dt [1/s^2] for error ``e`` [m] and network input ``h`` = H of eq. 3.20.

    ``update="corrected"``: +gamma e^2 f'(H) (gradient descent on E = e^2/2, eq. 3.23-3.24
    with the sign fixed); ``"printed"``: -gamma e^2 (a - a tanh(H)) (eq. 3.25).
    """
    if update == "corrected":
        return gamma * e * e * activation_derivative(h, kind, a)  # eq. 3.23-3.24, corrected
    if update == "printed":
        return -gamma * e * e * printed_derivative(h, kind, a)  # eq. 3.25 as printed
    raise ValueError(f"unknown NN update {update!r}")


class AlphaAdaptation:
    """Per-axis online alpha update for the three position axes (x, y, z).

    Parameters
    ----------
    config : NnConfig
        gamma per axis [1/(m^2 s)], activation, a, alpha bounds and update rule.
    """

    __slots__ = ("gamma", "kind", "a", "alpha_min", "alpha_max", "update_rule")

    def __init__(self, config: NnConfig):
        if config.update not in ("corrected", "printed"):
            raise ValueError(f"unknown NN update {config.update!r}")
        if config.activation not in ("tanh", "sigmoid"):
            raise ValueError(f"unknown activation {config.activation!r}")
        for lo, hi in zip(config.alpha_min, config.alpha_max, strict=True):
            if not 0.0 < lo <= hi:
                raise ValueError(f"need 0 < alpha_min <= alpha_max, got {lo}, {hi}")
        if any(gm < 0.0 for gm in config.gamma):
            raise ValueError(f"gamma must be >= 0, got {config.gamma}")
        self.gamma = config.gamma
        self.kind = config.activation
        self.a = config.a
        self.alpha_min = config.alpha_min
        self.alpha_max = config.alpha_max
        self.update_rule = config.update

    def step(
        self, alpha: list[float], e: tuple[float, float, float], h: tuple[float, ...], dt_s: float
    ) -> None:
        """Advance ``alpha`` (modified in place) by ``dt_s`` [s].

        Parameters
        ----------
        alpha : list of 3 float
            Current (alpha_x, alpha_y, alpha_z) [1/s].
        e : 3 floats
            Position errors x_d - x [m], ENU.
        h : 3 floats
            H = alpha e + e' (eq. 3.20) per axis [m/s], i.e. the sliding variables.
        dt_s : float
            Time since the previous update [s] (per-second form, see module docs).
        """
        kind, a, rule = self.kind, self.a, self.update_rule
        lo_, hi_ = self.alpha_min, self.alpha_max
        if kind == "tanh" and rule == "corrected":  # the default, unrolled for the hot loop
            gx, gy, gz = self.gamma
            ex, ey, ez = e
            tx = _tanh(a * h[0])
            ty = _tanh(a * h[1])
            tz = _tanh(a * h[2])
            k = dt_s * a
            # eq. 3.23-3.24 corrected, tanh (eq. 3.21): alpha' = gamma e^2 a (1 - tanh^2(a H))
            nx = alpha[0] + k * gx * ex * ex * (1.0 - tx * tx)
            ny = alpha[1] + k * gy * ey * ey * (1.0 - ty * ty)
            nz = alpha[2] + k * gz * ez * ez * (1.0 - tz * tz)
            alpha[0] = lo_[0] if nx < lo_[0] else (hi_[0] if nx > hi_[0] else nx)
            alpha[1] = lo_[1] if ny < lo_[1] else (hi_[1] if ny > hi_[1] else ny)
            alpha[2] = lo_[2] if nz < lo_[2] else (hi_[2] if nz > hi_[2] else nz)
            return
        for i in range(3):
            g = self.gamma[i]
            rate = alpha_rate(e[i], h[i], g, kind, a, rule) if g != 0.0 else 0.0
            new = alpha[i] + dt_s * rate  # eq. 3.23, per-second form
            alpha[i] = lo_[i] if new < lo_[i] else (hi_[i] if new > hi_[i] else new)
