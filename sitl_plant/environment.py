"""Wind, gusts and external torque as pure functions of time.

The thesis names "an external disturbance" without a model, so the world pushes on
the vehicle with forces given directly (not through a wind-speed / drag model):

* a constant force ``wind_force_enu_n`` [N] (ENU) from t = 0,
* a constant torque ``torque_flu_n_m`` [N m] (body FLU) from t = 0,
* any number of gusts: a force (and optional torque) pulse from ``start_s`` for
  ``duration_s`` seconds, either a rectangular ``"step"`` pulse or the smooth
  ``"1-cos"`` discrete-gust shape (MIL-F-8785C): ``F (1 - cos(2 pi tau / T)) / 2``.

Overlapping gusts add. Gust intervals are half-open, ``[start_s, start_s + duration_s)``.
The config dataclasses are loadable by :mod:`autopilot.yamlio`; in a scenario file::

    wind_force_enu_n: [1.0, 0.0, 0.0]
    torque_flu_n_m: [0.0, 0.0, 0.0]
    gusts:
      - {start_s: 10.0, duration_s: 1.0, force_enu_n: [2.0, 0.0, 0.0]}
      - {start_s: 20.0, duration_s: 2.0, force_enu_n: [0.0, -1.5, 0.0], shape: 1-cos}
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass, field
from typing import Literal

from autopilot.types import ZERO3, Vec3
from sitl_plant.dynamics import Disturbance


def _check_vec(name: str, v: Vec3) -> None:
    if len(v) != 3 or not all(math.isfinite(c) for c in v):
        raise ValueError(f"{name} must be three finite numbers, got {v!r}")


@dataclass(frozen=True, slots=True)
class Gust:
    """One force/torque pulse.

    Attributes
    ----------
    start_s : float
        Onset [s], simulation time.
    duration_s : float
        Length T [s] (> 0).
    force_enu_n : Vec3
        Peak force [N], ENU.
    torque_flu_n_m : Vec3
        Peak torque [N m], body FLU.
    shape : "step" | "1-cos"
        Rectangular pulse, or the smooth (1 - cos) pulse peaking at T/2.
    """

    start_s: float = field(metadata={"ge": 0.0})
    duration_s: float = field(metadata={"gt": 0.0})
    force_enu_n: Vec3 = ZERO3
    torque_flu_n_m: Vec3 = ZERO3
    shape: Literal["step", "1-cos"] = "step"

    def __post_init__(self) -> None:
        if not (math.isfinite(self.start_s) and self.start_s >= 0.0):
            raise ValueError(f"gust start_s must be >= 0, got {self.start_s}")
        if not (math.isfinite(self.duration_s) and self.duration_s > 0.0):
            raise ValueError(f"gust duration_s must be > 0, got {self.duration_s}")
        _check_vec("gust force_enu_n", self.force_enu_n)
        _check_vec("gust torque_flu_n_m", self.torque_flu_n_m)
        if self.shape not in ("step", "1-cos"):
            raise ValueError(f"gust shape must be 'step' or '1-cos', got {self.shape!r}")

    @property
    def end_s(self) -> float:
        """End of the pulse [s] (exclusive)."""
        return self.start_s + self.duration_s

    def factor(self, t_s: float) -> float:
        """Fraction of the peak acting at ``t_s`` [s] (0 outside the pulse)."""
        tau = t_s - self.start_s
        if not (0.0 <= tau < self.duration_s):
            return 0.0
        if self.shape == "step":
            return 1.0
        return 0.5 * (1.0 - math.cos(2.0 * math.pi * tau / self.duration_s))


@dataclass(frozen=True, slots=True)
class WindConfig:
    """The disturbance part of a scenario's world (yamlio-loadable).

    Attributes
    ----------
    wind_force_enu_n : Vec3
        Constant force [N], ENU, from t = 0.
    gusts : tuple[Gust, ...]
        Pulses added on top.
    torque_flu_n_m : Vec3
        Constant torque [N m], body FLU, from t = 0.
    """

    wind_force_enu_n: Vec3 = ZERO3
    gusts: tuple[Gust, ...] = ()
    torque_flu_n_m: Vec3 = ZERO3

    def __post_init__(self) -> None:
        _check_vec("wind_force_enu_n", self.wind_force_enu_n)
        _check_vec("torque_flu_n_m", self.torque_flu_n_m)


class Environment:
    """``disturbance_at(t_s) -> Disturbance`` for a :class:`WindConfig` (pure).

    The time axis is cut at every gust start and end; each piece without a "1-cos"
    gust gets one precomputed :class:`Disturbance`, so a lookup is a bisection and
    allocates nothing. Pieces with a "1-cos" gust are evaluated on demand.
    """

    __slots__ = ("config", "_breaks", "_pieces", "_active", "_const")

    def __init__(self, config: WindConfig | None = None):
        cfg = config if config is not None else WindConfig()
        self.config = cfg
        self._const = Disturbance(cfg.wind_force_enu_n, cfg.torque_flu_n_m)
        breaks = sorted({g.start_s for g in cfg.gusts} | {g.end_s for g in cfg.gusts})
        self._breaks = breaks
        pieces: list[Disturbance | None] = []
        actives: list[tuple[Gust, ...]] = []
        # piece i covers [breaks[i-1], breaks[i]); piece 0 is before the first break
        for i in range(len(breaks) + 1):
            lo = breaks[i - 1] if i > 0 else -math.inf
            active = tuple(g for g in cfg.gusts if g.start_s <= lo < g.end_s)
            actives.append(active)
            if not active:
                pieces.append(self._const)
            elif all(g.shape == "step" for g in active):
                pieces.append(self._sum(active, None))
            else:
                pieces.append(None)  # time-varying: evaluated on demand
        self._pieces = pieces
        self._active = actives

    def _sum(self, gusts: tuple[Gust, ...], t_s: float | None) -> Disturbance:
        """Constant part plus ``gusts`` at ``t_s`` (None: every gust at its peak)."""
        f = list(self.config.wind_force_enu_n)
        tq = list(self.config.torque_flu_n_m)
        for g in gusts:
            k = 1.0 if t_s is None else g.factor(t_s)
            for j in range(3):
                f[j] += k * g.force_enu_n[j]
                tq[j] += k * g.torque_flu_n_m[j]
        return Disturbance((f[0], f[1], f[2]), (tq[0], tq[1], tq[2]))

    def disturbance_at(self, t_s: float) -> Disturbance:
        """External force [N] ENU and torque [N m] FLU acting at ``t_s`` [s].

        A non-finite ``t_s`` returns the constant part only (no gust).
        """
        if not self._breaks:
            return self._const
        if not math.isfinite(t_s):
            return self._const
        i = bisect_right(self._breaks, t_s)
        d = self._pieces[i]
        if d is not None:
            return d
        return self._sum(self._active[i], t_s)
