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
