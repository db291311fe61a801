"""Cascaded PID baseline: position PID -> attitude PID (stands in for Quad-Sim's PID).

Position loop (:class:`PidPositionController`), per axis i in (x, y, z), ENU:
    a_i = x_di'' + kp_i e_i + ki_i int(e_i) + kd_i e_i'   [m/s^2]
with e = x_d - x and e' = x_d' - x'. The desired accelerations are turned into U1 and
phi_d, theta_d by the same geometric inversion the SMC uses (eq. 3.16 and 3.19 with
O_i = a_i), limited to the same +-12 deg tilt and thrust range. Anti-wind-up by
conditional integration: an axis integrates only while it is quasi-steady
(|e'| < ``pos_i_speed_gate``) and its output is not saturated (tilt or thrust limit), and
the integrator is clamped to ``pos_i_limit``. On a double integrator an always-on
integrator must overshoot (the error's integral has to return to zero); the gate keeps
it out of large transients and lets it remove steady errors (mass, wind).

Attitude loop (:class:`PidAttitudeController`), per axis (phi, theta, psi):
    U = I (kp e + ki int(e) + kd (eta_d' - eta'))   [N m]
with the derivative on the measured Euler rate (eq. 2.12): the position loop sends no
rate feed-forward, so a jump of the attitude reference never kicks the D term.

Gains are ``PidGains`` in config/quad_thesis.yaml; the tuning is in docs/controllers.md.
"""

from __future__ import annotations

import math

from autopilot.config import QuadConfig
from autopilot.control.base import Cascade
from autopilot.control.se3 import limit_yaw
from autopilot.control.smc import _finite_or, nominal_limits, thrust_and_tilt
from autopilot.frames import euler_rates_from_body_rates, wrap_pi
from autopilot.types import AttitudeCommand, Reference, TorqueCommand, VehicleState

_isfinite = math.isfinite

#: The yaw setpoint is kept within this of the measured heading [deg] (product loop: a
#: vehicle on the ground cannot turn, and PX4 winds up its yaw-rate integrator and gives
#: collective thrust away to the unreachable yaw torque; see ``se3.limit_yaw``).
YAW_ERR_MAX_DEG = 20.0


def _clip(v: float, lim: float) -> float:
    return lim if v > lim else (-lim if v < -lim else v)


class PidPositionController:
    """Position PID -> AttitudeCommand (thrust + tilt-limited attitude, no derivatives).

    Parameters
    ----------
    config : QuadConfig
        Uses the nominal airframe, ``limits`` and ``pid``.
    """

    def __init__(self, config: QuadConfig):
        p = config.pid
        (
            self.mass_kg,
            self.g_m_s2,
            self.thrust_min_n,
            self.thrust_max_n,
            self.tilt_max_rad,
        ) = nominal_limits(config)
        self.kp = p.pos_kp
        self.ki = p.pos_ki
        self.kd = p.pos_kd
        self.i_limit = p.pos_i_limit
        self.i_speed_gate = p.pos_i_speed_gate
        self.reset()

    def reset(self) -> None:
        """Zero the integrators."""
        self.integral = [0.0, 0.0, 0.0]
        self._t_prev: float | None = None
        self._saturated = (False, False, False)
        self._internals: dict[str, float] = {}

    def internals(self) -> dict[str, float]:
        """Integrator states of the last update [m s]."""
        return self._internals

    def update(self, t_s: float, state: VehicleState, reference: Reference) -> AttitudeCommand:
        """One position-loop step at ``t_s`` [s]."""
        px, py, pz = state.pos_enu_m
        vx, vy, vz = state.vel_enu_m_s
        rx, ry, rz = reference.pos_enu_m
        rvx, rvy, rvz = reference.vel_enu_m_s
        rax, ray, raz = reference.acc_enu_m_s2
        e = (rx - px, ry - py, rz - pz)
        de = (rvx - vx, rvy - vy, rvz - vz)
        if not _isfinite(sum(e) + sum(de) + rax + ray + raz + reference.yaw_rad + t_s):
            # refuse before touching the integrators
            return AttitudeCommand(self.mass_kg * self.g_m_s2, (0.0, 0.0, 0.0), valid=False)
        dt = 0.0 if self._t_prev is None else t_s - self._t_prev
        self._t_prev = t_s
        integ = self.integral
        if dt > 0.0:
            sat = self._saturated
            gate = self.i_speed_gate
            for i in range(3):
                # conditional integration: only while quasi-steady (|e'| below the gate) and
                # while the output that axis drives is not saturated
                if not sat[i] and -gate[i] < de[i] < gate[i]:
                    integ[i] = _clip(integ[i] + e[i] * dt, self.i_limit[i])
        kp, ki, kd = self.kp, self.ki, self.kd
        a_x = rax + kp[0] * e[0] + ki[0] * integ[0] + kd[0] * de[0]
        a_y = ray + kp[1] * e[1] + ki[1] * integ[1] + kd[1] * de[1]
        a_z = raz + kp[2] * e[2] + ki[2] * integ[2] + kd[2] * de[2]
        psi_d = limit_yaw(reference.yaw_rad, state.euler_rad[2], math.radians(YAW_ERR_MAX_DEG))
        u1, phi_d, theta_d, phi_raw, theta_raw = thrust_and_tilt(
            self.mass_kg,
            self.g_m_s2,
            a_x,
            a_y,
            a_z,
            psi_d,
            self.tilt_max_rad,
            self.thrust_min_n,
            self.thrust_max_n,
        )
        tilt_sat = phi_d != phi_raw or theta_d != theta_raw
        thrust_sat = u1 >= self.thrust_max_n or u1 <= self.thrust_min_n
        self._saturated = (tilt_sat, tilt_sat, thrust_sat)
        self._internals = {"i_x": integ[0], "i_y": integ[1], "i_z": integ[2]}
        if not _isfinite(u1 + phi_d + theta_d + psi_d):
            return AttitudeCommand(self.mass_kg * self.g_m_s2, (0.0, 0.0, 0.0), valid=False)
        return AttitudeCommand(u1, (phi_d, theta_d, psi_d))


class PidAttitudeController:
    """Attitude PID -> TorqueCommand, derivative on the measured Euler rates.

    Parameters
    ----------
    config : QuadConfig
        Uses the nominal inertia and ``pid.att_*``.
    """

    def __init__(self, config: QuadConfig):
        p = config.pid
        self.inertia = config.airframe.inertia_kg_m2
        self.kp = p.att_kp
        self.ki = p.att_ki
        self.kd = p.att_kd
        self.i_limit = p.att_i_limit
        self.reset()

    def reset(self) -> None:
        """Zero the integrators."""
        self.integral = [0.0, 0.0, 0.0]
        self._t_prev: float | None = None

    def update(self, t_s: float, state: VehicleState, command: AttitudeCommand) -> TorqueCommand:
        """Torques (U2, U3, U4) [N m] at ``t_s`` [s]."""
        if not command.valid:
            return TorqueCommand(_finite_or(command.thrust_n, 0.0), (0.0, 0.0, 0.0), valid=False)
        phi, theta, psi = state.euler_rad
        rates = euler_rates_from_body_rates(state.euler_rad, state.rate_flu_rad_s)
        phi_d, theta_d, psi_d = command.euler_rad
        rd = command.euler_rate_rad_s
        if not _isfinite(phi_d + theta_d + psi_d + phi + theta + psi + sum(rates) + sum(rd)):
            return TorqueCommand(_finite_or(command.thrust_n, 0.0), (0.0, 0.0, 0.0), valid=False)
        e = (phi_d - phi, theta_d - theta, wrap_pi(psi_d - psi))
        dt = 0.0 if self._t_prev is None else t_s - self._t_prev
        self._t_prev = t_s
        integ = self.integral
        kp, ki, kd, inertia = self.kp, self.ki, self.kd, self.inertia
        out = [0.0, 0.0, 0.0]
        for i in range(3):
            if dt > 0.0 and ki[i] != 0.0:
                integ[i] = _clip(integ[i] + e[i] * dt, self.i_limit[i])
            out[i] = inertia[i] * (kp[i] * e[i] + ki[i] * integ[i] + kd[i] * (rd[i] - rates[i]))
        if not _isfinite(out[0] + out[1] + out[2] + command.thrust_n):
            return TorqueCommand(_finite_or(command.thrust_n, 0.0), (0.0, 0.0, 0.0), valid=False)
        return TorqueCommand(command.thrust_n, (out[0], out[1], out[2]))


def build_pid(config: QuadConfig) -> Cascade:
    """The cascaded PID baseline as a :class:`Cascade`."""
    return Cascade("pid", PidPositionController(config), PidAttitudeController(config))
