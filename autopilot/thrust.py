"""Collective thrust [N] <-> PX4 normalised thrust [0..1] (pure).

PX4's SET_ATTITUDE_TARGET ``thrust`` is a normalised collective command that, with PX4's
default ``THR_MDL_FAC = 0``, maps linearly onto the motor throttle of every rotor. We
therefore invert the airframe's motor model (Quad-Sim, ``autopilot.config.MotorModel``):

    Omega  = C_R * (100 * u) + omega_b            [rpm]   (motor model, u in 0..1)
    thrust = 4 * C_T_eff * Omega^2                [N]     (eq. 2.18, four rotors)

so that  u(T) = (sqrt(T / (4 C_T_eff)) - omega_b) / (100 C_R).

Calibration
-----------
The curve's *shape* (C_R, omega_b) comes from the motor model; its *scale* C_T_eff is
chosen so that the vehicle's weight maps exactly onto the hover throttle ``u_hover``:

    C_T_eff = m g / (4 (100 C_R u_hover + omega_b)^2)

``u_hover`` is PX4's ``MPC_THR_HOVER`` when the vehicle reports it (PX4 learns it in
flight with ``MPC_USE_HTE``), or a configured value, or the model's own hover throttle
(with the thesis airframe: 0.389). With ``u_hover`` equal to the model's own value,
C_T_eff is the airframe's C_T. See ``docs/daemon.md`` for calibrating other airframes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot.config import Airframe


@dataclass(frozen=True, slots=True)
class ThrustMap:
    """Calibrated newton <-> normalised-thrust map.

    Attributes
    ----------
    c_r_rpm_per_pct : float
        Motor-model slope C_R [rpm per % throttle].
    omega_b_rpm : float
        Motor-model offset omega_b [rpm].
    c_t_eff_n_per_rpm2 : float
        Effective thrust coefficient [N/rpm^2] of one rotor (after calibration).
    hover_thrust_norm : float
        Normalised thrust [0..1] that carries the weight.
    weight_n : float
        m g [N].
    source : str
        Where ``hover_thrust_norm`` came from ("model", "config", "MPC_THR_HOVER").
    """

    c_r_rpm_per_pct: float
    omega_b_rpm: float
    c_t_eff_n_per_rpm2: float
    hover_thrust_norm: float
    weight_n: float
    source: str = "model"

    @property
    def max_thrust_n(self) -> float:
        """Collective thrust [N] at normalised thrust 1."""
        return self.thrust_n(1.0)

    @property
    def min_thrust_n(self) -> float:
        """Collective thrust [N] at normalised thrust 0 (armed idle)."""
        return self.thrust_n(0.0)

    def thrust_norm(self, thrust_n: float) -> float:
        """Normalised thrust in [0, 1] for a collective thrust [N]; 0 for non-finite input."""
        if not math.isfinite(thrust_n) or thrust_n <= 0.0:
            return 0.0
        omega = math.sqrt(thrust_n / (4.0 * self.c_t_eff_n_per_rpm2))  # eq. 2.18 inverted
        u = (omega - self.omega_b_rpm) / (100.0 * self.c_r_rpm_per_pct)  # motor model inverted
        return min(1.0, max(0.0, u))

    def thrust_n(self, thrust_norm: float) -> float:
        """Collective thrust [N] produced by a normalised thrust (clamped to [0, 1])."""
        u = 0.0 if not math.isfinite(thrust_norm) else min(1.0, max(0.0, thrust_norm))
        omega = 100.0 * self.c_r_rpm_per_pct * u + self.omega_b_rpm  # motor model
        return 4.0 * self.c_t_eff_n_per_rpm2 * omega * omega  # eq. 2.18, four rotors


def model_hover_thrust_norm(airframe: Airframe) -> float:
    """Hover throttle [0..1] predicted by the airframe's own motor model and C_T."""
    return airframe.hover_throttle


def make_thrust_map(
    airframe: Airframe, hover_thrust_norm: float | None = None, source: str | None = None
) -> ThrustMap:
    """Calibrated map for ``airframe``; ``hover_thrust_norm=None`` uses the model's hover.

    Raises ValueError if the hover throttle is outside (0.05, 0.95) or non-finite.
    """
    motor = airframe.motor
    if hover_thrust_norm is None:
        u_h = model_hover_thrust_norm(airframe)
        src = source or "model"
    else:
        u_h = float(hover_thrust_norm)
        src = source or "config"
    if not (math.isfinite(u_h) and 0.05 < u_h < 0.95):
        raise ValueError(f"hover thrust {u_h!r} is outside (0.05, 0.95)")
    omega_h = 100.0 * motor.c_r_rpm_per_pct * u_h + motor.omega_b_rpm
    c_t_eff = airframe.weight_n / (4.0 * omega_h * omega_h)
    return ThrustMap(
        c_r_rpm_per_pct=motor.c_r_rpm_per_pct,
        omega_b_rpm=motor.omega_b_rpm,
        c_t_eff_n_per_rpm2=c_t_eff,
        hover_thrust_norm=u_h,
        weight_n=airframe.weight_n,
        source=src,
    )


#: Exponent n of the thrust curve the in-flight map assumes, thrust ~ u^n. PX4's normalised
#: thrust is proportional to thrust (n = 1) when THR_MDL_FAC matches the motors: PX4's own
#: position controller and hover-thrust estimator assume exactly that (PX4 v1.14
#: mc_pos_control scales thrust linearly with the hover thrust).
PX4_THRUST_EXPONENT = 1.0


class AdaptiveThrustMap:
    """Newton <-> normalised thrust for a PX4 vehicle, with the hover thrust learned in flight.

    The daemon uses it exactly like a :class:`ThrustMap` (``thrust_norm``, ``thrust_n``,
    ``hover_thrust_norm``, ``source``) and feeds it every setpoint it sends with
    :meth:`observe`. The curve is PX4's convention, thrust = W (u / u_h)^n with n =
    ``exponent`` (1: PX4's normalised thrust is proportional to thrust), so the only
    airframe number it needs is the hover thrust u_h: the prior comes from MPC_THR_HOVER
    (or ``--hover-thrust``, or the motor model), and a
    :class:`~autopilot.control.hover_thrust.HoverThrustEstimator` (a scalar Kalman filter
    on vertical acceleration vs thrust, as PX4's hover-thrust estimator) learns it in the
    air. A wrong MPC_THR_HOVER (or a heavier vehicle) then costs no steady-state thrust
    error once the estimate has converged (a few seconds in the air). W is the nominal
    weight m g of the config: the controllers compute U1 with the same nominal mass, so
    only the ratio U1 / W (the demanded specific thrust over g) matters.

    Parameters
    ----------
    airframe : Airframe
        Nominal weight.
    base : ThrustMap
        The initial calibration (its hover thrust and source are the estimator's prior).
    config : HoverThrustConfig | None
        Estimator tuning.
    exponent : float
        n of the curve (> 0).
    """

    def __init__(self, airframe: Airframe, base: ThrustMap, config=None, exponent=None):
        from autopilot.control.hover_thrust import HoverThrustEstimator

        n = PX4_THRUST_EXPONENT if exponent is None else float(exponent)
        if not (math.isfinite(n) and 0.2 <= n <= 3.0):
            raise ValueError(f"thrust curve exponent {n!r} outside [0.2, 3]")
        self.airframe = airframe
        self.base = base
        self.exponent = n
        self.weight_n = airframe.weight_n
        self.estimator = HoverThrustEstimator(base.hover_thrust_norm, self._shape, config)
        self._h = base.hover_thrust_norm

    def _shape(self, u: float) -> float:
        return u**self.exponent if u > 0.0 else 0.0

    @property
    def hover_thrust_norm(self) -> float:
        """Current hover throttle [0..1] (estimated)."""
        return self._h

    @property
    def source(self) -> str:
        """Where the prior came from, plus ``+estimate`` once the estimator updated."""
        return self.base.source + ("+estimate" if self.estimator.updates else "")

    @property
    def max_thrust_n(self) -> float:
        """Collective thrust [N] at normalised thrust 1."""
        return self.thrust_n(1.0)

    @property
    def min_thrust_n(self) -> float:
        """Collective thrust [N] at normalised thrust 0."""
        return 0.0

    def thrust_norm(self, thrust_n: float) -> float:
        """Normalised thrust in [0, 1] for a collective thrust [N]; 0 for non-finite input."""
        if not math.isfinite(thrust_n) or thrust_n <= 0.0:
            return 0.0
        u = self._h * (thrust_n / self.weight_n) ** (1.0 / self.exponent)
        return min(1.0, max(0.0, u))

    def thrust_n(self, thrust_norm: float) -> float:
        """Collective thrust [N] of a normalised thrust (clamped to [0, 1])."""
        u = 0.0 if not math.isfinite(thrust_norm) else min(1.0, max(0.0, thrust_norm))
        return self.weight_n * (u / self._h) ** self.exponent

    def observe(
        self, t_s: float, vel_up_m_s: float, cos_tilt: float, thrust_norm: float, airborne: bool
    ) -> None:
        """Feed the estimator one sent setpoint and the state it answered (see its update)."""
        if self.estimator.update(t_s, vel_up_m_s, cos_tilt, thrust_norm, airborne):
            self._h = self.estimator.hover_thrust


def make_adaptive_thrust_map(
    airframe: Airframe,
    hover_thrust_norm: float | None = None,
    source: str | None = None,
    config=None,
    exponent: float | None = None,
) -> AdaptiveThrustMap:
    """The daemon's map: PX4's thrust curve, prior hover thrust as :func:`make_thrust_map`."""
    return AdaptiveThrustMap(
        airframe, make_thrust_map(airframe, hover_thrust_norm, source), config, exponent
    )
