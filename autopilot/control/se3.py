"""Geometric SE(3) tracking controller (Lee, Leok, McClamroch, CDC 2010), our own code.

Written from the paper's equations (numbers below are the paper's), in the thesis's
frames: inertial ENU with e3 = (0, 0, 1) pointing *up*, body FLU, R maps body -> ENU
(eq. 2.9 of the thesis). The paper uses a z-down inertial frame; with z up, gravity
enters the desired force with a plus sign. Everything is plain floats on tuples.

Position loop (:class:`Se3Position`, Lee eq. 11-13)::

    e_x = x - x_d,   e_v = v - v_d
    F_d = -k_x e_x - k_v e_v + m g e3 + m a_d       (desired force, ENU)
    f   = F_d . (R e3)                              (collective thrust, Lee eq. 11)
    b3d = F_d / |F_d|,  b1c = (cos psi_d, sin psi_d, 0)
    b2d = b3d x b1c / |b3d x b1c|,  b1d = b2d x b3d,  R_d = [b1d b2d b3d]

R_d is handed to the attitude loop as ZYX Euler angles in an :class:`AttitudeCommand`
(so that the same command can be streamed to PX4 as SET_ATTITUDE_TARGET), with
|phi_d|, |theta_d| clamped to ``tilt_max_deg``.

Attitude loop (:class:`Se3Attitude`, Lee eq. 10, 12-13)::

    e_R = 1/2 vee(R_d^T R - R^T R_d),   e_W = W - R^T R_d W_d
    M   = -k_R e_R - k_W e_W + W x J W - J (hat(W) R^T R_d W_d - R^T R_d Wdot_d)

Deviations (documented in docs/beyond-thesis.md): gains are normalised by mass and
inertia (k_x = m kp, k_R = J kr per axis) so that they read as natural frequencies;
W_d comes from the command's Euler-rate feed-forward (zero for a set-point, as
RotorPy's stock controller does) and Wdot_d from its Euler accelerations without the
rate-product terms; the rotor gyroscopic torque is not modelled.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, TypeVar

from autopilot.config import QuadConfig
from autopilot.control.base import Cascade
from autopilot.frames import body_rates_from_euler_rates, euler_zyx_to_rotation, quat_to_rotation
from autopilot.types import AttitudeCommand, Reference, TorqueCommand, Vec3, VehicleState

T = TypeVar("T")


def gains_from_extra(config: QuadConfig, section: str, cls: type[T]) -> T:
    """Validate ``config.extra_gains[section]`` into the frozen dataclass ``cls``.

    Missing keys take the dataclass defaults. Unknown keys, non-numbers, non-finite
    values and values outside a field's ``metadata`` bounds (``gt``/``ge``/``le``)
    raise ValueError naming ``extra_gains.<section>.<key>``.
    """
    raw: Mapping[str, Any] = config.extra_gains.get(section, {}) or {}
    if not isinstance(raw, Mapping):
        raise ValueError(f"extra_gains.{section}: expected a mapping, got {type(raw).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    values: dict[str, float] = {}
    for key, value in raw.items():
        where = f"extra_gains.{section}.{key}"
        if key not in fields:
            raise ValueError(f"{where}: unknown key; expected one of {', '.join(sorted(fields))}")
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"{where}: expected a number, got {value!r}")
        v = float(value)
        if not math.isfinite(v):
            raise ValueError(f"{where}: must be finite, got {value!r}")
        meta = fields[key].metadata
        if "gt" in meta and not v > meta["gt"]:
            raise ValueError(f"{where}: must be > {meta['gt']}, got {v}")
        if "ge" in meta and not v >= meta["ge"]:
            raise ValueError(f"{where}: must be >= {meta['ge']}, got {v}")
        if "le" in meta and not v <= meta["le"]:
            raise ValueError(f"{where}: must be <= {meta['le']}, got {v}")
        if "lt" in meta and not v < meta["lt"]:
            raise ValueError(f"{where}: must be < {meta['lt']}, got {v}")
        values[key] = v
    return cls(**values)


_POS = {"gt": 0.0}


@dataclass(frozen=True, slots=True)
class Se3Gains:
    """SE(3) gains, normalised by mass / inertia (``extra_gains.se3`` in the YAML).

    Attributes
    ----------
    kp_xy, kp_z : float
        Position gain k_x / m [1/s^2], horizontal and vertical.
    kd_xy, kd_z : float
        Velocity gain k_v / m [1/s].
    kr_rp, kr_yaw : float
        Attitude gain k_R / J [1/s^2], roll-pitch and yaw.
    kw_rp, kw_yaw : float
        Rate gain k_W / J [1/s].
    tilt_max_deg : float
        Tilt budget [deg]: the desired force is limited to a cone of this half-angle,
        never wider than ``limits.tilt_max_deg`` - ``tilt_margin_deg`` (the setpoint limit
        the offboard link clamps each angle to), so that the link never has to clamp.
    tilt_margin_deg : float
        Margin [deg] below ``limits.tilt_max_deg``.
    ki_xy, ki_z : float
        Integral gain k_i / m [1/s^3] on the position error (0 = Lee's law as published):
        rejects a constant force and a wrong hover thrust (issue 10).
    int_max_xy, int_max_z : float
        Bound on |k_i int e| [m/s^2]; the integral stops while the force is limited.
    yaw_err_max_deg : float
        The yaw setpoint is kept within this of the measured heading [deg] (0 = off):
        see :func:`limit_yaw`.
    int_band_m : float
        An axis integrates only while its |e| is within this band [m], or while its
        velocity error is below 0.1 m/s (quasi-steady: a constant force): a step's
        transient is left to the PD part (no overshoot from wind-up).
    """

    kp_xy: float = dataclasses.field(default=8.0, metadata=_POS)
    kp_z: float = dataclasses.field(default=6.5, metadata=_POS)
    kd_xy: float = dataclasses.field(default=5.0, metadata=_POS)
    kd_z: float = dataclasses.field(default=4.5, metadata=_POS)
    kr_rp: float = dataclasses.field(default=400.0, metadata=_POS)
    kr_yaw: float = dataclasses.field(default=100.0, metadata=_POS)
    kw_rp: float = dataclasses.field(default=40.0, metadata=_POS)
    kw_yaw: float = dataclasses.field(default=20.0, metadata=_POS)
    tilt_max_deg: float = dataclasses.field(default=30.0, metadata={"gt": 0.0, "lt": 80.0})
    tilt_margin_deg: float = dataclasses.field(default=0.5, metadata={"ge": 0.0})
    ki_xy: float = dataclasses.field(default=0.0, metadata={"ge": 0.0})
    ki_z: float = dataclasses.field(default=0.0, metadata={"ge": 0.0})
    int_max_xy: float = dataclasses.field(default=2.0, metadata=_POS)
    int_max_z: float = dataclasses.field(default=3.0, metadata=_POS)
    int_band_m: float = dataclasses.field(default=0.2, metadata=_POS)
    yaw_err_max_deg: float = dataclasses.field(default=0.0, metadata={"ge": 0.0, "le": 180.0})


_isfinite = math.isfinite


def _clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else (hi if x > hi else x)


def limit_yaw(psi_d_rad: float, psi_rad: float, max_err_rad: float) -> float:
    """psi_d moved to within ``max_err_rad`` of the heading ``psi_rad`` [rad] (0 = no limit).

    A heading change is then followed at the speed the vehicle turns, and a vehicle that
    cannot turn (on the ground, where PX4 winds up its yaw-rate integrator and its mixer
    gives collective thrust away to an unreachable yaw torque) never sees a large yaw error.
    """
    if not max_err_rad > 0.0:
        return psi_d_rad
    err = math.remainder(psi_d_rad - psi_rad, math.tau)
    if err > max_err_rad:
        return psi_rad + max_err_rad
    if err < -max_err_rad:
        return psi_rad - max_err_rad
    return psi_d_rad


def desired_rotation(force_enu: Vec3, yaw_rad: float) -> tuple[Vec3, Vec3, Vec3] | None:
    """Columns (b1d, b2d, b3d) of R_d from a desired force and heading (Lee eq. 12-13).

    Returns None when the force is (near) zero or parallel to b1c.
    """
    fx, fy, fz = force_enu
    n = math.sqrt(fx * fx + fy * fy + fz * fz)
    if not n > 1e-9:
        return None
    b3 = (fx / n, fy / n, fz / n)
    c1x, c1y = math.cos(yaw_rad), math.sin(yaw_rad)  # b1c, c1z = 0
    # b3 x b1c
    cx = -b3[2] * c1y
    cy = b3[2] * c1x
    cz = b3[0] * c1y - b3[1] * c1x
    nc = math.sqrt(cx * cx + cy * cy + cz * cz)
    if not nc > 1e-9:
        return None
    b2 = (cx / nc, cy / nc, cz / nc)
    b1 = (  # b2 x b3
        b2[1] * b3[2] - b2[2] * b3[1],
        b2[2] * b3[0] - b2[0] * b3[2],
        b2[0] * b3[1] - b2[1] * b3[0],
    )
    return b1, b2, b3


def attitude_error(r_d, r) -> Vec3:  # noqa: ANN001 - Mat3 rows
    """e_R = 1/2 vee(R_d^T R - R^T R_d) (Lee eq. 10); R, R_d as row tuples."""
    # M = R_d^T R, element (i, j) = sum_k R_d[k][i] R[k][j]; the bracket is M - M^T.
    (d00, d01, d02), (d10, d11, d12), (d20, d21, d22) = r_d
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = r
    m21 = d02 * r01 + d12 * r11 + d22 * r21
    m12 = d01 * r02 + d11 * r12 + d21 * r22
    m02 = d00 * r02 + d10 * r12 + d20 * r22
    m20 = d02 * r00 + d12 * r10 + d22 * r20
    m10 = d01 * r00 + d11 * r10 + d21 * r20
    m01 = d00 * r01 + d10 * r11 + d20 * r21
    return (0.5 * (m21 - m12), 0.5 * (m02 - m20), 0.5 * (m10 - m01))


class Se3Position:
    """Lee et al. position loop: Reference -> thrust + (phi_d, theta_d, psi_d)."""

    def __init__(self, config: QuadConfig, gains: Se3Gains):
        af = config.airframe
        self._m = af.mass_kg
        self._g = af.gravity_m_s2
        self._kp = (gains.kp_xy, gains.kp_xy, gains.kp_z)
        self._kd = (gains.kd_xy, gains.kd_xy, gains.kd_z)
        self._kp_xy, self._kp_z = gains.kp_xy, gains.kp_z
        self._kd_xy, self._kd_z = gains.kd_xy, gains.kd_z
        tilt = min(gains.tilt_max_deg, config.limits.tilt_max_deg - gains.tilt_margin_deg, 89.0)
        if not tilt > 0.0:
            raise ValueError("extra_gains.se3.tilt_margin_deg leaves no tilt")
        self._tilt = math.radians(tilt)
        self._tan_tilt = math.tan(self._tilt)
        self._f_min = config.limits.thrust_min_frac * af.max_thrust_n
        self._f_max = config.limits.thrust_max_frac * af.max_thrust_n
        self._ki = (gains.ki_xy, gains.ki_xy, gains.ki_z)
        self._imax = tuple(
            (lim / k if k > 0.0 else 0.0)
            for lim, k in zip(
                (gains.int_max_xy, gains.int_max_xy, gains.int_max_z), self._ki, strict=True
            )
        )
        self._band = gains.int_band_m
        self._yaw_err = math.radians(gains.yaw_err_max_deg)
        self.reset()

    def reset(self) -> None:
        """Zero the position-error integral and the logged internals."""
        self._last: dict[str, float] = {}
        self._int = [0.0, 0.0, 0.0]  # int e_x dt [m s], e_x = x - x_d
        self._t_prev: float | None = None
        self._limited = False

    def internals(self) -> dict[str, float]:
        """e_x components of the last update [m]."""
        return self._last

    def update(self, t_s: float, state: VehicleState, reference: Reference) -> AttitudeCommand:
        """One step [s]; returns ``valid=False`` on non-finite input."""
        px, py, pz = state.pos_enu_m
        vx, vy, vz = state.vel_enu_m_s
        pdx, pdy, pdz = reference.pos_enu_m
        vdx, vdy, vdz = reference.vel_enu_m_s
        adx, ady, adz = reference.acc_enu_m_s2
        psi_d = limit_yaw(reference.yaw_rad, state.euler_rad[2], self._yaw_err)
        m = self._m
        kp_xy, kp_z = self._kp_xy, self._kp_z
        kd_xy, kd_z = self._kd_xy, self._kd_z
        ex, ey, ez = px - pdx, py - pdy, pz - pdz  # Lee eq. 6
        if not _isfinite(ex + ey + ez + vx + vy + vz + vdx + vdy + vdz + adx + ady + adz + t_s):
            return AttitudeCommand(0.0, (0.0, 0.0, 0.0), valid=False)
        # integral of the position error (not in Lee et al.): conditional integration, it
        # holds while the force is limited (tilt cone / vertical floor) and is bounded
        dt = 0.0 if self._t_prev is None or t_s < self._t_prev else t_s - self._t_prev
        self._t_prev = t_s
        ia = self._int
        if dt > 0.0 and not self._limited:
            band = self._band
            for i, (e, de) in enumerate(((ex, vx - vdx), (ey, vy - vdy), (ez, vz - vdz))):
                # near the reference, or quasi-steady away from it (a constant force)
                if not (-band <= e <= band or -0.1 <= de <= 0.1):
                    continue
                lim = self._imax[i]
                v = ia[i] + e * dt
                ia[i] = lim if v > lim else (-lim if v < -lim else v)
        kix, _, kiz = self._ki
        fx = m * (-kp_xy * ex - kd_xy * (vx - vdx) - kix * ia[0] + adx)  # Lee eq. 7, 12, z up
        fy = m * (-kp_xy * ey - kd_xy * (vy - vdy) - kix * ia[1] + ady)
        fz = m * (-kp_z * ez - kd_z * (vz - vdz) - kiz * ia[2] + self._g + adz)
        if not _isfinite(fx + fy + fz + psi_d + reference.yaw_rate_rad_s):  # one NaN/inf: all
            return AttitudeCommand(0.0, (0.0, 0.0, 0.0), valid=False)
        limited = False
        if fz < 0.5 * m * self._g:  # never ask for less than half g vertically
            fz = 0.5 * m * self._g
            limited = True
        # the tilt budget: the horizontal force into the cone |f_h| <= f_z tan(tilt),
        # direction kept (the true tilt, not each angle apart)
        h2 = fx * fx + fy * fy
        hmax = fz * self._tan_tilt
        if h2 > hmax * hmax:
            k = hmax / math.sqrt(h2)
            fx, fy = fx * k, fy * k
            limited = True
        self._limited = limited
        cols = desired_rotation((fx, fy, fz), psi_d)
        if cols is None:
            return AttitudeCommand(0.0, (0.0, 0.0, 0.0), valid=False)
        b1, b2, b3 = cols
        # ZYX Euler angles of R_d = [b1 b2 b3] (R_d[i][j] = b_j[i])
        phi_d = math.atan2(b2[2], b3[2])
        theta_d = -math.asin(_clamp(b1[2], -1.0, 1.0))
        tilt = self._tilt
        phi_d = _clamp(phi_d, -tilt, tilt)
        theta_d = _clamp(theta_d, -tilt, tilt)
        # Lee eq. 11: f = F_d . R e3 (third column of the current R)
        w, qx, qy, qz = state.q_flu_to_enu
        r02 = 2.0 * (qx * qz + w * qy)
        r12 = 2.0 * (qy * qz - w * qx)
        r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
        f = fx * r02 + fy * r12 + fz * r22
        f = _clamp(f, self._f_min, self._f_max)
        self._last = {
            "e_x": ex,
            "e_y": ey,
            "e_z": ez,
            "int_x": ia[0],
            "int_y": ia[1],
            "int_z": ia[2],
        }
        return AttitudeCommand(
            f, (phi_d, theta_d, psi_d), (0.0, 0.0, reference.yaw_rate_rad_s), (0.0, 0.0, 0.0)
        )


class Se3Attitude:
    """Lee et al. attitude loop on SO(3): AttitudeCommand -> thrust + body torques."""

    def __init__(self, config: QuadConfig, gains: Se3Gains):
        self._j = config.airframe.inertia_kg_m2
        j = self._j
        self._kr = (j[0] * gains.kr_rp, j[1] * gains.kr_rp, j[2] * gains.kr_yaw)
        self._kw = (j[0] * gains.kw_rp, j[1] * gains.kw_rp, j[2] * gains.kw_yaw)

    def reset(self) -> None:
        """Stateless."""

    def update(self, t_s: float, state: VehicleState, command: AttitudeCommand) -> TorqueCommand:
        """One step [s]; passes ``command.thrust_n`` through."""
        if not command.valid:
            return TorqueCommand(0.0, (0.0, 0.0, 0.0), valid=False)
        euler_d = command.euler_rad
        r_d = euler_zyx_to_rotation(euler_d[0], euler_d[1], euler_d[2])
        r = quat_to_rotation(state.q_flu_to_enu)
        erx, ery, erz = attitude_error(r_d, r)  # Lee eq. 10
        wx, wy, wz = state.rate_flu_rad_s
        jx, jy, jz = self._j
        krx, kry, krz = self._kr
        kwx, kwy, kwz = self._kw
        # W x J W (Lee eq. 13)
        gx = wy * jz * wz - wz * jy * wy
        gy = wz * jx * wx - wx * jz * wz
        gz = wx * jy * wy - wy * jx * wx
        rate_d = command.euler_rate_rad_s
        acc_d = command.euler_acc_rad_s2
        if rate_d == (0.0, 0.0, 0.0) and acc_d == (0.0, 0.0, 0.0):
            # set-point: W_d = Wdot_d = 0, so e_W = W and the feed-forward vanishes
            tx = -krx * erx - kwx * wx + gx
            ty = -kry * ery - kwy * wy + gy
            tz = -krz * erz - kwz * wz + gz
        else:
            wd = body_rates_from_euler_rates(euler_d, rate_d)
            wdd = body_rates_from_euler_rates(euler_d, acc_d)
            # Q = R^T R_d; Q[i][j] = sum_k R[k][i] R_d[k][j]; a = Q W_d, b = Q Wdot_d
            a = [0.0, 0.0, 0.0]
            b = [0.0, 0.0, 0.0]
            for i in range(3):
                r0i, r1i, r2i = r[0][i], r[1][i], r[2][i]
                for jj in range(3):
                    qij = r0i * r_d[0][jj] + r1i * r_d[1][jj] + r2i * r_d[2][jj]
                    a[i] += qij * wd[jj]
                    b[i] += qij * wdd[jj]
            # hat(W) Q W_d
            hx = wy * a[2] - wz * a[1]
            hy = wz * a[0] - wx * a[2]
            hz = wx * a[1] - wy * a[0]
            # Lee eq. 10 (e_W = W - Q W_d) and eq. 13
            tx = -krx * erx - kwx * (wx - a[0]) + gx - jx * (hx - b[0])
            ty = -kry * ery - kwy * (wy - a[1]) + gy - jy * (hy - b[1])
            tz = -krz * erz - kwz * (wz - a[2]) + gz - jz * (hz - b[2])
        if not _isfinite(command.thrust_n + tx + ty + tz):
            return TorqueCommand(0.0, (0.0, 0.0, 0.0), valid=False)
        return TorqueCommand(command.thrust_n, (tx, ty, tz))


def build_se3(config: QuadConfig) -> Cascade:
    """Registry factory: SE(3) position loop + SO(3) attitude loop (``--controller se3``)."""
    gains = gains_from_extra(config, "se3", Se3Gains)
    return Cascade("se3", Se3Position(config, gains), Se3Attitude(config, gains))
