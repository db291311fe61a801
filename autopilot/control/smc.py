"""The thesis's sliding-mode controller (chapter 3), position and attitude loops.

Position loop (:class:`SmcPositionController`)
    per axis i in (x, y, z): e_i = x_di - x_i, s_i = alpha_i e_i + e_i' (eq. 3.3), tanh
    reaching law s_i' = -beta_i tanh(s_i) (eq. 3.6), giving
    O_i = alpha_i e_i' + x_di'' + beta_i tanh(s_i) (eq. 3.13). Gravity enters exactly once,
    as (O_z + g) (errata: the printed O_z already contains g). Then
    U1 = m sqrt(O_x^2 + O_y^2 + (O_z + g)^2) (eq. 3.16) and phi_d, theta_d by eq. 3.19,
    each limited to +-tilt_max (thesis section 5.2: 12 deg). The derivatives of
    phi_d, theta_d come from :mod:`autopilot.control.reference_filter`.

Attitude loop (:class:`SmcAttitudeController`)
    the same surface and reaching law on phi, theta, psi, eq. 3.10-3.12:
    U2 = I_x [alpha_phi e_phi' + phi_d'' + beta_phi tanh(s_phi)], and so on.
    As in the thesis (eq. 3.2, d(x) ignored) the coupling, gyroscopic and drag terms are
    not compensated; the Euler rates are computed from the body rates by eq. 2.12
    (exact), not by the small-angle shortcut of eq. 2.32.

Frames: ENU inertial, FLU body (thesis). Units: m, m/s, rad, N, N m. All plain floats
(the hot loop runs at 1 kHz; no numpy on 3-vectors). The controllers know only the
*nominal* airframe (mass and inertia from the config), never the plant's scaling.
"""

from __future__ import annotations

import math

from autopilot.config import QuadConfig
from autopilot.control.base import Cascade
from autopilot.control.reference_filter import AttitudeReference
from autopilot.frames import euler_rates_from_body_rates, wrap_pi
from autopilot.types import AttitudeCommand, Reference, TorqueCommand, VehicleState

_tanh = math.tanh
_sqrt = math.sqrt
_atan = math.atan
_cos = math.cos
_sin = math.sin
_isfinite = math.isfinite

#: Lowest vertical specific acceleration O_z + g [m/s^2] fed to eq. 3.16/3.19, as a
#: fraction of g. Below it the demand (falling faster than free fall) cannot be produced
#: by a thrust along body +z, and eq. 3.19's arctan would flip the attitude. The thesis
#: step never comes near it (O_z + g stays above 2 m/s^2).
MIN_VERTICAL_ACC_FRAC_G = 0.1


def _finite_or(v: float, default: float) -> float:
    return v if _isfinite(v) else default


def nominal_limits(config: QuadConfig) -> tuple[float, float, float, float, float]:
    """What a position loop knows of the vehicle: the *nominal* airframe and the limits.

    Returns
    -------
    (mass_kg, g_m_s2, thrust_min_n, thrust_max_n, tilt_max_rad)
        Nominal m [kg], g [m/s^2], the U1 range [N] and the |phi_d|, |theta_d| limit [rad]
        (thesis section 5.2: 12 deg), as :func:`thrust_and_tilt` takes them.
    """
    af = config.airframe
    lim = config.limits
    return (
        af.mass_kg,
        af.gravity_m_s2,
        lim.thrust_min_frac * af.max_thrust_n,
        lim.thrust_max_frac * af.max_thrust_n,
        math.radians(lim.tilt_max_deg),
    )


def attitude_command(
    u1_n: float,
    euler_rad: tuple[float, float, float],
    rate_rad_s: tuple[float, float],
    acc_rad_s2: tuple[float, float],
    reference: Reference,
    hover_n: float,
) -> AttitudeCommand:
    """The position loop's output, or ``valid=False`` at hover thrust if anything is non-finite.

    ``euler_rad`` is (phi_d, theta_d, psi_d); ``rate_rad_s`` / ``acc_rad_s2`` are the
    roll/pitch derivatives from the attitude reference; the yaw derivatives come from the
    reference. One validity rule shared by every SMC position loop.
    """
    p, t, psi_d = euler_rad
    dp, dt = rate_rad_s
    ddp, ddt = acc_rad_s2
    yr, ya = reference.yaw_rate_rad_s, reference.yaw_acc_rad_s2
    if not _isfinite(u1_n + p + t + psi_d + dp + dt + ddp + ddt + yr + ya):
        return AttitudeCommand(hover_n, (0.0, 0.0, 0.0), valid=False)
    return AttitudeCommand(u1_n, (p, t, psi_d), (dp, dt, yr), (ddp, ddt, ya))


def thrust_and_tilt(
    mass_kg: float,
    g_m_s2: float,
    o_x: float,
    o_y: float,
    o_z: float,
    psi_d_rad: float,
    tilt_max_rad: float,
    thrust_min_n: float,
    thrust_max_n: float,
) -> tuple[float, float, float, float, float]:
    """Collective thrust and attitude reference from the virtual controls O_x, O_y, O_z.

    Parameters
    ----------
    mass_kg, g_m_s2 : float
        Nominal m [kg] and g [m/s^2].
    o_x, o_y, o_z : float
        Virtual controls [m/s^2] (desired inertial accelerations, ENU, without gravity).
    psi_d_rad : float
        Desired yaw psi_d [rad].
    tilt_max_rad : float
        Limit on |phi_d| and |theta_d| [rad].
    thrust_min_n, thrust_max_n : float
        Limits on U1 [N].

    Returns
    -------
    (u1_n, phi_d_rad, theta_d_rad, phi_d_raw_rad, theta_d_raw_rad)
        U1 of eq. 3.16 (clipped to the thrust limits), the tilt-limited phi_d, theta_d of
        eq. 3.19 and the same before the tilt limit.
    """
    oz_g = o_z + g_m_s2  # eq. 3.13: gravity added once (errata)
    oz_min = MIN_VERTICAL_ACC_FRAC_G * g_m_s2
    if oz_g < oz_min:
        oz_g = oz_min
    u1 = mass_kg * _sqrt(o_x * o_x + o_y * o_y + oz_g * oz_g)  # eq. 3.16
    if u1 > thrust_max_n:
        u1 = thrust_max_n
    elif u1 < thrust_min_n:
        u1 = thrust_min_n
    c = _cos(psi_d_rad)
    s = _sin(psi_d_rad)
    a = c * o_x + s * o_y  # eq. 3.18, first row (times m / U1)
    b = s * o_x - c * o_y  # eq. 3.18, second row
    phi_raw = _atan(b / _sqrt(a * a + oz_g * oz_g))  # eq. 3.19
    theta_raw = _atan(a / oz_g)  # eq. 3.19
    phi = tilt_max_rad if phi_raw > tilt_max_rad else phi_raw  # section 5.2: +-12 deg
    if phi < -tilt_max_rad:
        phi = -tilt_max_rad
    theta = tilt_max_rad if theta_raw > tilt_max_rad else theta_raw
    if theta < -tilt_max_rad:
        theta = -tilt_max_rad
    return u1, phi, theta, phi_raw, theta_raw


class SmcPositionController:
    """Thesis SMC position loop: Reference -> AttitudeCommand (eq. 3.3, 3.6, 3.13-3.19).

    Parameters
    ----------
    config : QuadConfig
        Uses ``airframe`` (nominal m, g, max thrust), ``limits``, ``smc`` (Table 4.2)
        and ``attitude_reference``.

    Attributes
    ----------
    alpha : list[float]
        Current sliding-surface slopes (alpha_x, alpha_y, alpha_z) [1/s]; constant here,
        adapted by the SMC-NN subclass.
    """

    def __init__(self, config: QuadConfig):
        g = config.smc
        (
            self.mass_kg,
            self.g_m_s2,
            self.thrust_min_n,
            self.thrust_max_n,
            self.tilt_max_rad,
        ) = nominal_limits(config)
        self.alpha0 = (g.x.alpha, g.y.alpha, g.z.alpha)
        self.beta = (g.x.beta, g.y.beta, g.z.beta)
        self.attitude_reference = AttitudeReference(config.attitude_reference)
        self.alpha = list(self.alpha0)
        self._internals: dict[str, float] = {}
        self.reset()

    def reset(self) -> None:
        """Restore the nominal alphas and forget the reference filters."""
        self.alpha = list(self.alpha0)
        self.attitude_reference.reset()
        self._t_prev: float | None = None
        self._internals = {}

    def internals(self) -> dict[str, float]:
        """Scalars of the last update: s_i, alpha_i, raw (unfiltered, unlimited) angles."""
        return self._internals

    #: True in subclasses that adapt alpha (then :meth:`_adapt` is called every update).
    adaptive = False

    def _adapt(self, dt_s: float, e: tuple[float, float, float], s: tuple[float, ...]) -> None:
        """Hook for alpha adaptation (none in plain SMC)."""

    def update(self, t_s: float, state: VehicleState, reference: Reference) -> AttitudeCommand:
        """One position-loop step at ``t_s`` [s]; ``valid=False`` on non-finite output."""
        px, py, pz = state.pos_enu_m
        vx, vy, vz = state.vel_enu_m_s
        rx, ry, rz = reference.pos_enu_m
        rvx, rvy, rvz = reference.vel_enu_m_s
        rax, ray, raz = reference.acc_enu_m_s2
        ex, ey, ez = rx - px, ry - py, rz - pz
        dex, dey, dez = rvx - vx, rvy - vy, rvz - vz
        psi_d = reference.yaw_rad
        if not _isfinite(ex + ey + ez + dex + dey + dez + rax + ray + raz + psi_d + t_s):
            # refuse before touching alpha or the filters, so one bad sample cannot poison them
            return AttitudeCommand(self.mass_kg * self.g_m_s2, (0.0, 0.0, 0.0), valid=False)
        dt = 0.0 if self._t_prev is None else t_s - self._t_prev
        self._t_prev = t_s
        ax, ay, az = self.alpha
        sx = ax * ex + dex  # eq. 3.3 (x)
        sy = ay * ey + dey  # eq. 3.3 (y)
        sz = az * ez + dez  # eq. 3.3 (z)
        if self.adaptive and dt > 0.0:
            self._adapt(dt, (ex, ey, ez), (sx, sy, sz))
        bx, by, bz = self.beta
        o_x = ax * dex + rax + bx * _tanh(sx)  # eq. 3.13 O_x, reaching law eq. 3.6
        o_y = ay * dey + ray + by * _tanh(sy)  # eq. 3.13 O_y
        o_z = az * dez + raz + bz * _tanh(sz)  # eq. 3.13 O_z (g added once, below)
        u1, phi_d, theta_d, phi_raw, theta_raw = thrust_and_tilt(
            self.mass_kg,
            self.g_m_s2,
            o_x,
            o_y,
            o_z,
            psi_d,
            self.tilt_max_rad,
            self.thrust_min_n,
            self.thrust_max_n,
        )
        p, t, dp, dtt, ddp, ddt = self.attitude_reference.update(t_s, phi_d, theta_d)
        self._internals = {
            "s_x": sx,
            "s_y": sy,
            "s_z": sz,
            "alpha_x": ax,
            "alpha_y": ay,
            "alpha_z": az,
            "phi_d_raw": phi_raw,
            "theta_d_raw": theta_raw,
        }
        cmd = attitude_command(
            u1, (p, t, psi_d), (dp, dtt), (ddp, ddt), reference, self.mass_kg * self.g_m_s2
        )
        if not cmd.valid:
            self.attitude_reference.reset()
        return cmd


class SmcAttitudeController:
    """Thesis SMC attitude loop: AttitudeCommand -> TorqueCommand (eq. 3.10-3.12).

    Parameters
    ----------
    config : QuadConfig
        Uses the nominal inertia and ``smc.phi/theta/psi`` (Table 4.2).
    """

    def __init__(self, config: QuadConfig):
        g = config.smc
        self.inertia = config.airframe.inertia_kg_m2
        self.alpha = (g.phi.alpha, g.theta.alpha, g.psi.alpha)
        self.beta = (g.phi.beta, g.theta.beta, g.psi.beta)

    def reset(self) -> None:
        """Stateless: nothing to forget."""

    def update(self, t_s: float, state: VehicleState, command: AttitudeCommand) -> TorqueCommand:
        """Torques (U2, U3, U4) [N m] for the commanded attitude at ``t_s`` [s]."""
        if not command.valid:
            return TorqueCommand(_finite_or(command.thrust_n, 0.0), (0.0, 0.0, 0.0), valid=False)
        euler = state.euler_rad
        phi, theta, psi = euler
        dphi, dtheta, dpsi = euler_rates_from_body_rates(euler, state.rate_flu_rad_s)  # eq. 2.12
        phi_d, theta_d, psi_d = command.euler_rad
        dphi_d, dtheta_d, dpsi_d = command.euler_rate_rad_s
        ddphi_d, ddtheta_d, ddpsi_d = command.euler_acc_rad_s2
        e_phi = phi_d - phi
        e_theta = theta_d - theta
        e_psi = psi_d - psi
        if not -math.pi <= e_psi < math.pi:
            e_psi = wrap_pi(e_psi)  # shortest turn
        de_phi = dphi_d - dphi
        de_theta = dtheta_d - dtheta
        de_psi = dpsi_d - dpsi
        a_phi, a_theta, a_psi = self.alpha
        b_phi, b_theta, b_psi = self.beta
        ixx, iyy, izz = self.inertia
        s_phi = a_phi * e_phi + de_phi  # eq. 3.3 applied to phi
        s_theta = a_theta * e_theta + de_theta  # eq. 3.3 applied to theta
        s_psi = a_psi * e_psi + de_psi  # eq. 3.3 applied to psi
        u2 = ixx * (a_phi * de_phi + ddphi_d + b_phi * _tanh(s_phi))  # eq. 3.10
        u3 = iyy * (a_theta * de_theta + ddtheta_d + b_theta * _tanh(s_theta))  # eq. 3.11
        u4 = izz * (a_psi * de_psi + ddpsi_d + b_psi * _tanh(s_psi))  # eq. 3.12
        if not _isfinite(u2 + u3 + u4 + command.thrust_n):
            return TorqueCommand(_finite_or(command.thrust_n, 0.0), (0.0, 0.0, 0.0), valid=False)
        return TorqueCommand(command.thrust_n, (u2, u3, u4))


def build_smc(config: QuadConfig) -> Cascade:
    """The thesis SMC (Table 4.2 gains, fixed alpha) as a :class:`Cascade`."""
    return Cascade("smc", SmcPositionController(config), SmcAttitudeController(config))
