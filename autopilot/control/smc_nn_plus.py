"""``smc-nn-plus``: the thesis SMC-NN with its own future work (section 5.3) and more.

Start point: the thesis SMC-NN (eq. 3.3-3.25, :mod:`autopilot.control.smc_nn`). Each
addition is a flag in ``extra_gains.smc_nn_plus`` (1 = on, 0 = off) so that the ablation
of ``docs/beyond-thesis.md`` runs from code (``python benchmarks/sweep.py ablation``):

``use_integral`` (section 5.3, first bullet)
    Integral term in the surface, s = alpha e + e' + k_i sigma with sigma = int e dt.
    Setting s' = -beta tanh(s) gives O = alpha e' + k_i e + x_d'' + beta tanh(s). On s = 0
    the error obeys e'' + alpha e' + k_i e = 0: no steady-state error under a constant
    disturbance (mass error, wind), which the thesis found it lacked.
``use_beta_nn`` (section 5.3, second bullet)
    The network also tunes beta. With the same backpropagation chain as eq. 3.24 and
    dx/d(beta) taken as tanh(s): beta' = gamma_b e tanh(s) f'(H) - leak (beta - beta_0),
    clipped to [adapt_min, adapt_max] x beta_0. beta grows while the error and the surface
    have one sign (the vehicle is being pushed away or is still approaching) and falls
    back to beta_0 once the error is gone: an adaptive reaching gain.
``use_alpha_nn``
    The thesis's alpha adaptation (eq. 3.20-3.25, corrected sign, per-second form), with
    the same leakage so that alpha returns to alpha_0 after a transient.
``use_smooth_ref``
    Smooth references and their derivatives instead of the filtered derivative.
    (a) The position set-point goes through :class:`PositionReferenceModel`: a jump is
    turned into a 7th-order (jerk-continuous) plan whose peak acceleration is
    ``ref_acc_*``, so x_d, x_d', x_d'' are exact and feasible; so is a velocity jump (the
    corners of a path): the plan is stretched until its actual peak acceleration, from
    whatever deviation, velocity, acceleration and jerk it starts, is within
    ``ref_acc_*``; (b) phi_d, theta_d get their
    derivatives from the 2nd-order reference filter of
    :mod:`autopilot.control.reference_filter` (``att_ref_omega``), the angles themselves
    passing unfiltered when ``att_raw_angles`` = 1 (no lag). Off: the raw reference and
    the thesis's filtered derivative.
``use_boundary_layer``
    Attitude reaching term beta sat(s / Phi) (linear inside |s| < Phi) and the known
    rigid-body coupling of eq. 3.2 cancelled, against chattering. Off: the thesis's
    attitude SMC (eq. 3.10-3.12, :class:`~autopilot.control.smc.SmcAttitudeController`)
    with the plus variant's gains.
``use_antiwindup``
    Thrust and tilt limits without wind-up: sigma integrates only while the axis is not
    saturated in the direction of its error (conditional integration), |k_i sigma| is
    clipped to ``int_max_*``, and sigma pauses while |e| > ``int_band_m`` for less than
    ``int_hold_s`` (conditional integration: a gust or a transient far from the
    reference is left to the sliding law instead of being stored in sigma and unwound
    afterwards; an offset that persists, a constant wind, is integrated after the hold,
    so the band cannot lock the integral out; ``int_band_m`` = 0: no band),
    and the thrust vector is limited altitude first: o_z + g >= ``vert_acc_min_g`` g (near
    free fall eq. 3.19 turns a small horizontal demand into a full-tilt swing), then the
    horizontal demand is scaled, direction kept, into the cone
    |o_h| <= (o_z + g) tan(tilt_max), so U1 of eq. 3.16 keeps the vertical demand and the
    true tilt stays within ``tilt_max_deg``. Off: sigma integrates freely, U1 is eq. 3.16
    of the unlimited demand and phi_d, theta_d are clipped one by one (eq. 3.19).
``use_lag_comp`` (boundary-layer attitude loop only)
    The rotors follow their command with the motor time constant T_m (config
    ``airframe.motor.time_constant_s``), which leaves the attitude loop little phase
    margin. The demanded angular acceleration u is sent as u + T_m u' (a lead that
    cancels the nominal lag; u' is the difference of two updates). Its high-frequency
    gain is T_m / dt (76 at 1 kHz): with an estimated (noisy) state set ``lag_filter_s``
    = T_f > 0, which makes it the lead-lag (1 + T_m s) / (1 + T_f s), gain T_m / T_f.

Tilt limit: ``tilt_max_deg`` (default 40 deg, a cone on the true tilt with the
anti-windup on; not the thesis's 12 deg: the 12 deg of
section 5.2 guards the Euler singularity at 90 deg, and 12 deg cannot even hold a 3 N
wind, g tan 12 deg = 2.1 m/s^2 < 3 N / 1.02 kg; PX4's default MPC_TILTMAX_AIR is 45 deg).
Frames ENU/FLU; plain floats only (no numpy in the update).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from autopilot.config import AttitudeReferenceConfig, AxisGains, QuadConfig, SmcGains
from autopilot.control.base import Cascade
from autopilot.control.nn import activation_derivative
from autopilot.control.reference_filter import AttitudeReference
from autopilot.control.se3 import gains_from_extra, limit_yaw
from autopilot.control.smc import SmcAttitudeController, attitude_command, thrust_and_tilt
from autopilot.frames import euler_rates_from_body_rates, wrap_pi
from autopilot.types import AttitudeCommand, Reference, TorqueCommand, VehicleState

_tanh = math.tanh
_isfinite = math.isfinite

_POS = {"gt": 0.0}
_NONNEG = {"ge": 0.0}
_FLAG = {"ge": 0.0, "le": 1.0}

FLAGS = (
    "use_integral",
    "use_beta_nn",
    "use_alpha_nn",
    "use_smooth_ref",
    "use_boundary_layer",
    "use_antiwindup",
    "use_lag_comp",
)


def _f(default: float, meta: dict[str, float]) -> float:
    return dataclasses.field(default=default, metadata=meta)  # type: ignore[return-value]


@dataclass(frozen=True, slots=True)
class SmcNnPlusGains:
    """``extra_gains.smc_nn_plus``: every number of the improved variant.

    Position loop (``_xy`` for x and y, ``_z`` for z): ``alpha`` [1/s] surface slope,
    ``beta`` [m/s^2] reaching gain, ``ki`` [1/s^2] integral gain, ``int_max`` [m/s^2]
    bound on |k_i sigma|, ``ref_acc`` [m/s^2] peak acceleration of the reference plan,
    ``gamma_alpha`` [1/(m^2 s)], ``gamma_beta`` [1/(m s^2)] learning rates, bounds on the
    adapted values as multiples of their nominal (``adapt_min``, ``adapt_max``),
    ``leak`` [1/s] pull back to nominal, ``nn_a`` the tanh shape a of eq. 3.21.
    Attitude loop (``_rp`` roll/pitch, ``_yaw``): ``att_alpha`` [1/s], ``att_beta``
    [rad/s^2], ``att_phi`` [rad/s] boundary-layer width; ``att_ref_omega`` [rad/s] is the
    2nd-order attitude-reference frequency. ``tilt_max_deg`` [deg]. ``lag_filter_s`` [s]
    pole of the lag compensation (0 = pure lead), ``int_band_m`` [m] conditional-
    integration band (0 = none; part of the anti-windup), ``int_hold_s`` [s] how long an
    error beyond the band pauses the integral, ``vert_acc_min_g`` [-] floor on the
    vertical specific force o_z + g as a fraction of g (with the anti-windup).
    Flags: see module doc.
    """

    alpha_xy: float = _f(4.0, _POS)
    alpha_z: float = _f(5.0, _POS)
    beta_xy: float = _f(4.0, _POS)
    beta_z: float = _f(10.0, _POS)
    ki_xy: float = _f(4.0, _NONNEG)
    ki_z: float = _f(4.0, _NONNEG)
    int_max_xy: float = _f(3.0, _POS)
    int_max_z: float = _f(4.0, _POS)
    ref_acc_xy: float = _f(2.2, _POS)
    ref_acc_z: float = _f(4.5, _POS)
    gamma_alpha_xy: float = _f(100.0, _NONNEG)
    gamma_alpha_z: float = _f(0.5, _NONNEG)
    gamma_beta_xy: float = _f(100.0, _NONNEG)
    gamma_beta_z: float = _f(4.0, _NONNEG)
    adapt_min: float = _f(0.5, _POS)
    adapt_max: float = _f(2.0, _POS)
    leak: float = _f(1.0, _NONNEG)
    nn_a: float = _f(1.0, _POS)
    att_alpha_rp: float = _f(6.0, _POS)
    att_beta_rp: float = _f(20.0, _POS)
    att_phi_rp: float = _f(0.5, _POS)
    att_alpha_yaw: float = _f(2.0, _POS)
    att_beta_yaw: float = _f(4.0, _POS)
    att_phi_yaw: float = _f(1.0, _POS)
    att_ref_omega: float = _f(20.0, _POS)
    att_raw_angles: float = _f(1.0, _FLAG)
    lag_filter_s: float = _f(0.0, _NONNEG)
    int_band_m: float = _f(0.05, _NONNEG)
    int_hold_s: float = _f(1.5, _NONNEG)
    tilt_max_deg: float = _f(40.0, {"gt": 0.0, "lt": 80.0})
    tilt_margin_deg: float = _f(0.5, _NONNEG)
    predict_s: float = _f(0.0, _NONNEG)
    vel_obs_omega: float = _f(0.0, _NONNEG)
    dob_omega: float = _f(0.0, _NONNEG)
    dob_omega_z: float = _f(0.0, _NONNEG)
    thrust_adapt_rate: float = _f(0.0, _NONNEG)
    drag_gamma: float = _f(0.0, _NONNEG)
    drag_max: float = _f(2.0, _NONNEG)
    dob_max: float = _f(3.0, _POS)
    yaw_err_max_deg: float = _f(0.0, {"ge": 0.0, "le": 180.0})
    vert_acc_min_g: float = _f(0.5, {"gt": 0.0, "le": 1.0})
    use_integral: float = _f(1.0, _FLAG)
    use_beta_nn: float = _f(1.0, _FLAG)
    use_alpha_nn: float = _f(1.0, _FLAG)
    use_smooth_ref: float = _f(1.0, _FLAG)
    use_boundary_layer: float = _f(1.0, _FLAG)
    use_antiwindup: float = _f(1.0, _FLAG)
    use_lag_comp: float = _f(1.0, _FLAG)

    def __post_init__(self) -> None:
        for name in (*FLAGS, "att_raw_angles"):
            if getattr(self, name) not in (0.0, 1.0):
                raise ValueError(f"extra_gains.smc_nn_plus.{name}: must be 0 or 1")
        if not self.adapt_min <= 1.0 <= self.adapt_max:
            raise ValueError("extra_gains.smc_nn_plus.adapt_min/adapt_max: need min <= 1 <= max")


def _solve4(m: list[list[float]], r: list[float]) -> list[float]:
    """Gauss-Jordan solve of a 4x4 system (import-time helper, plain floats)."""
    a = [row[:] + [r[i]] for i, row in enumerate(m)]
    for c in range(4):
        piv = max(range(c, 4), key=lambda k: abs(a[k][c]))
        a[c], a[piv] = a[piv], a[c]
        f = a[c][c]
        a[c] = [v / f for v in a[c]]
        for k in range(4):
            if k != c:
                g = a[k][c]
                a[k] = [vk - g * vc for vk, vc in zip(a[k], a[c], strict=True)]
    return [a[k][4] for k in range(4)]


#: End conditions d, d', d'', d''' = 0 at tau = T of the septic, in the terms
#: b_k = c_k T^k (k = 4..7); rows of its inverse map the scaled residuals to b_4..b_7.
_SEPTIC_M = [
    [1.0, 1.0, 1.0, 1.0],
    [4.0, 5.0, 6.0, 7.0],
    [12.0, 20.0, 30.0, 42.0],
    [24.0, 60.0, 120.0, 210.0],
]
_SEPTIC_INV = tuple(
    tuple(col)
    for col in zip(
        *[_solve4(_SEPTIC_M, [1.0 if i == j else 0.0 for i in range(4)]) for j in range(4)],
        strict=True,
    )
)
#: Peak |acceleration| of the rest-to-rest septic over distance D in time T: 7.513 D / T^2.
_SEPTIC_PEAK = 7.5132
#: Peak |acceleration| of the septic from (d = 0, d' = v) to rest in time T: 5.04 |v| / T.
_SEPTIC_PEAK_V = 5.0416


def _septic(d0: float, v0: float, a0: float, j0: float, T: float) -> list[float]:
    """Coefficients c_0..c_7 of the septic from (d0, v0, a0, j0) to rest at 0 at tau = T."""
    c = [d0, v0, 0.5 * a0, j0 / 6.0]
    r = (
        -(c[0] + T * (c[1] + T * (c[2] + T * c[3]))),
        -(c[1] + T * (2.0 * c[2] + T * 3.0 * c[3])) * T,
        -(2.0 * c[2] + 6.0 * c[3] * T) * T * T,
        -6.0 * c[3] * T * T * T,
    )
    tk = T**4
    for k in range(4):
        row = _SEPTIC_INV[k]
        c.append((row[0] * r[0] + row[1] * r[1] + row[2] * r[2] + row[3] * r[3]) / tk)
        tk *= T
    return c


def _septic_acc_grid(n: int = 97) -> tuple[tuple[float, float, float, float], ...]:
    """d''(u) of the unit septics (T = 1) from d0, v0, a0, j0 = 1 at u = k / (n - 1).

    The plan is linear in its initial state and scales with T: its acceleration at
    tau = u T is d0 A_d(u) / T^2 + v0 A_v(u) / T + a0 A_a(u) + j0 T A_j(u).
    """
    basis = [_septic(*(1.0 if i == j else 0.0 for i in range(4)), 1.0) for j in range(4)]
    rows = []
    for k in range(n):
        u = k / (n - 1)
        rows.append(
            tuple(sum(m * (m - 1) * c[m] * u ** (m - 2) for m in range(2, 8)) for c in basis)
        )
    return tuple(rows)


_SEPTIC_ACC = _septic_acc_grid()


def septic_peak_acc(d0: float, v0: float, a0: float, j0: float, T: float) -> float:
    """Peak |d''| [m/s^2] of the septic from (d0, v0, a0, j0) to rest in ``T`` [s] (sampled)."""
    kd = d0 / (T * T)
    kv = v0 / T
    kj = j0 * T
    peak = 0.0
    for ad, av, aa, aj in _SEPTIC_ACC:
        x = kd * ad + kv * av + a0 * aa + kj * aj
        if x < 0.0:
            x = -x
        if x > peak:
            peak = x
    return peak


class PositionReferenceModel:
    """Smooth reference of one position axis: the raw reference plus a decaying deviation.

    The output is p_r + d (and v_r + d', a_r + d''). Whatever the raw reference does that
    its own derivatives did not predict (a set-point jump, a velocity jump at a corner)
    is moved into the deviation d, and a 7th-order polynomial plan then takes d and its
    first three derivatives to zero in time T, the shortest (on a 5 % grid) whose actual
    peak acceleration is at most ``acc_max``: T = sqrt(7.51 |d| / acc_max) for a jump
    from rest, 5.04 |d'| / acc_max for a velocity jump, longer when a jump interrupts a
    running plan (and never less than ``t_min_s``). Jerk is continuous, so the attitude
    reference (which
    follows the acceleration) has a continuous rate and the torques get no impulse. A step
    of D thus becomes a motion without overshoot that arrives exactly after T (1 m at
    3 m/s^2: 1.58 s); a smooth, consistent reference (p_r' = v_r, v_r' = a_r) passes
    unchanged and without lag. On its first call the plan starts at the vehicle.

    Parameters
    ----------
    acc_max_m_s2 : float
        Peak acceleration of a plan [m/s^2].
    t_min_s : float
        Shortest plan [s].
    """

    __slots__ = ("acc_max", "t_min", "c", "T", "tau", "_pp", "_vp", "_ap", "_init")

    def __init__(self, acc_max_m_s2: float, t_min_s: float = 0.2):
        if not acc_max_m_s2 > 0.0:
            raise ValueError(f"acc_max must be > 0, got {acc_max_m_s2}")
        self.acc_max = acc_max_m_s2
        self.t_min = t_min_s
        self.reset()

    def reset(self) -> None:
        """Forget the plan; the next call starts at the vehicle."""
        self.c = (0.0,) * 8
        self.T = 0.0
        self.tau = 0.0
        self._pp = self._vp = self._ap = 0.0  # the previous raw reference
        self._init = False

    def _deviation(self) -> tuple[float, float, float, float]:
        """(d, d', d'', d''') of the current plan at its time tau."""
        if self.tau >= self.T:
            return (0.0, 0.0, 0.0, 0.0)
        c0, c1, c2, c3, c4, c5, c6, c7 = self.c
        t = self.tau
        d = c0 + t * (c1 + t * (c2 + t * (c3 + t * (c4 + t * (c5 + t * (c6 + t * c7))))))
        v = c1 + t * (
            2.0 * c2
            + t * (3.0 * c3 + t * (4.0 * c4 + t * (5.0 * c5 + t * (6.0 * c6 + t * 7.0 * c7))))
        )
        a = 2.0 * c2 + t * (
            6.0 * c3 + t * (12.0 * c4 + t * (20.0 * c5 + t * (30.0 * c6 + t * 42.0 * c7)))
        )
        j = 6.0 * c3 + t * (24.0 * c4 + t * (60.0 * c5 + t * (120.0 * c6 + t * 210.0 * c7)))
        return (d, v, a, j)

    def _plan(self, d0: float, v0: float, a0: float, j0: float) -> None:
        """Septic from (d0, v0, a0, j0) to rest at 0, the shortest whose peak |d''| <= acc_max.

        Start from the rest-to-rest and velocity-only bounds and stretch the plan (x 1.05)
        until its actual peak acceleration, which mixes all four initial terms, is within
        ``acc_max`` (or no longer falls: an initial |a0| > acc_max cannot be undone); if
        the first guess is already within it, shorten (x 0.95) while it stays so. A step
        from rest keeps T = sqrt(7.51 |d0| / acc_max) exactly.
        """
        am = self.acc_max
        T = T0 = max(
            self.t_min,
            math.sqrt(_SEPTIC_PEAK * abs(d0) / am),
            _SEPTIC_PEAK_V * abs(v0) / am,
        )
        best_t, best = T, septic_peak_acc(d0, v0, a0, j0, T)
        # the plan starts at d'' = a0: its peak is never below |a0|
        lim = 1.001 * (am if am > abs(a0) else abs(a0))
        stall = 0
        for _ in range(80):  # at most 1.05^80 = 50 x the first guess; replans only
            if best <= lim or stall >= 5:
                break
            T *= 1.05
            peak = septic_peak_acc(d0, v0, a0, j0, T)
            if peak < 0.999 * best:
                best_t, best, stall = T, peak, 0
            else:  # no longer falling (the j0 T term grows with T)
                stall += 1
        if best_t == T0:
            # the first guess bounds each term alone; mixed terms may partly cancel: shorten
            # while the plan stays within the limit
            for _ in range(40):
                T = best_t * 0.95
                if T < self.t_min or septic_peak_acc(d0, v0, a0, j0, T) > lim:
                    break
                best_t = T
        self.c = tuple(_septic(d0, v0, a0, j0, best_t))
        self.T = best_t
        self.tau = 0.0

    def preview(self, lead_s: float) -> tuple[float, float, float]:
        """The shaped reference ``lead_s`` [s] ahead of the last :meth:`update` (no state change).

        The raw reference is extrapolated with its own velocity and acceleration; the
        plan's deviation is evaluated at tau + lead_s (zero once the plan has ended).
        """
        p_r, v_r, a_r = self._pp, self._vp, self._ap
        p = p_r + lead_s * (v_r + 0.5 * lead_s * a_r)
        v = v_r + lead_s * a_r
        if self.tau + lead_s >= self.T:
            return (p, v, a_r)
        tau = self.tau
        self.tau = tau + lead_s
        d, dv, da, _ = self._deviation()
        self.tau = tau
        return (p + d, v + dv, a_r + da)

    def update(
        self, p_r: float, v_r: float, a_r: float, dt_s: float, x0: float, v0: float
    ) -> tuple[float, float, float]:
        """Advance by ``dt_s`` [s]; return the shaped (position, velocity, acceleration).

        ``p_r``, ``v_r``, ``a_r``: raw reference [m, m/s, m/s^2]; ``x0``, ``v0``: the
        vehicle's position [m] and velocity [m/s], used only on the first call.
        """
        if (
            p_r == self._pp and v_r == 0.0 == self._vp and a_r == 0.0 == self._ap
            and self.tau >= self.T and self._init
        ):  # fmt: skip
            # holding still with no plan running (the common case): the jump test below
            # would find exactly 0, so the raw reference passes as it is
            if dt_s > 0.0:
                self.tau += dt_s
            return (p_r, v_r, a_r)
        if not self._init:
            self._init = True
            self._plan(x0 - p_r, v0 - v_r, 0.0, 0.0)
        elif dt_s > 0.0:
            self.tau += dt_s
            vp = self._vp
            ap = self._ap
            # the part of the raw reference its derivatives did not predict
            jump_p = p_r - (self._pp + dt_s * vp + 0.5 * dt_s * dt_s * ap)
            jump_v = v_r - (vp + dt_s * ap)
            if not (-1e-6 <= jump_p <= 1e-6 and -1e-4 <= jump_v <= 1e-4):
                d, dv, da, dj = self._deviation()
                self._plan(d - jump_p, dv - jump_v, da, dj)
        self._pp = p_r
        self._vp = v_r
        self._ap = a_r
        if self.tau >= self.T:  # no plan running: the raw reference as it is
            return (p_r, v_r, a_r)
        d, dv, da, _ = self._deviation()
        return (p_r + d, v_r + dv, a_r + da)


class _Axis:
    """State and constants of one position axis (x, y or z) of :class:`SmcNnPlusPosition`.

    One object per axis with slots, so that the hot loop reads plain attributes instead
    of indexing a dozen per-axis tuples and lists (the arithmetic is unchanged).
    """

    __slots__ = (
        "ref", "alpha0", "beta0", "ki", "lim", "ga", "gb", "alo", "ahi", "blo", "bhi",
        "leak", "kind", "nn_a", "band", "hold", "out_s", "alpha", "beta", "sigma", "sat",
        "vd",
    )  # fmt: skip

    def __init__(
        self,
        ref: PositionReferenceModel,
        alpha0: float,
        beta0: float,
        ki: float,
        lim: float,
        ga: float,
        gb: float,
        lo: float,
        hi: float,
        leak: float,
        kind: str,
        nn_a: float,
        band: float,
        hold: float,
    ):
        """Nominal gains (alpha_0 [1/s], beta_0 [m/s^2], k_i [1/s^2]), |sigma| limit [m s],
        learning rates, adaptation bounds (multiples of nominal), leak [1/s], NN shape,
        integral band [m] (0 = none) and hold [s]; see :class:`SmcNnPlusGains`."""
        self.ref = ref
        self.leak, self.kind, self.nn_a = leak, kind, nn_a
        self.band = band if band > 0.0 else math.inf  # pause sigma while |e| > band ...
        self.hold = hold  # ... for at most this long [s]
        self.alpha0, self.beta0, self.ki, self.lim = alpha0, beta0, ki, lim
        self.ga, self.gb = ga, gb  # learning rates, 0 = no adaptation
        self.alo, self.ahi = lo * alpha0, hi * alpha0
        self.blo, self.bhi = lo * beta0, hi * beta0
        self.reset()

    def reset(self) -> None:
        """Nominal alpha, beta; sigma = 0; a fresh reference plan."""
        self.alpha, self.beta, self.sigma, self.sat = self.alpha0, self.beta0, 0.0, 0
        self.vd = 0.0
        self.out_s = 0.0  # time the error has been beyond the band [s]
        self.ref.reset()

    def step(
        self,
        p_r: float,
        v_r: float,
        a_r: float,
        x: float,
        v: float,
        dt: float,
        flags: int,
        lead: float = 0.0,
    ) -> tuple[float, float]:
        """One axis of the position law: returns (O_i [m/s^2], s_i [m/s]).

        ``flags``: bit 0 smooth reference, bit 1 anti-windup, bit 2 adapt (dt > 0 and a
        learning rate on), bit 3 fast f'(H) = 1 - tanh^2 (tanh, a = 1). ``lead`` [s]: the
        state (x, v) is predicted that far ahead, so the reference is taken there too.
        """
        if flags & 1:
            xd, vd, ad = self.ref.update(p_r, v_r, a_r, dt, x, v)
            if lead > 0.0:
                xd, vd, ad = self.ref.preview(lead)
        elif lead > 0.0:
            xd = p_r + lead * (v_r + 0.5 * lead * a_r)
            vd, ad = v_r + lead * a_r, a_r
        else:
            xd, vd, ad = p_r, v_r, a_r
        self.vd = vd  # the shaped reference velocity (drag feed-forward)
        e = xd - x  # eq. 3.3 error, e = x_d - x
        de = vd - v
        k_i = self.ki
        if k_i > 0.0 and dt > 0.0:
            sa = self.sat
            band = self.band
            if -band <= e <= band:
                self.out_s = 0.0
                far = False
            else:  # beyond the band: pause until the error has persisted for `hold`
                self.out_s += dt
                far = self.out_s < self.hold
            if not (flags & 2 and sa != 0 and sa * e > 0.0) and not far:
                sig = self.sigma + e * dt  # integral of the error
                lim = self.lim  # inf without anti-windup
                self.sigma = lim if sig > lim else (-lim if sig < -lim else sig)
        a_i = self.alpha
        b_i = self.beta
        s = a_i * e + de + k_i * self.sigma  # eq. 3.3 + integral term (section 5.3)
        r = _tanh(s)  # reaching law eq. 3.6
        o = a_i * de + k_i * e + ad + b_i * r  # eq. 3.13 O_i (+ k_i e)
        if flags & 4:
            # f'(H) with H = s (eq. 3.20); tanh(1 * s) is r already
            fp = 1.0 - r * r if flags & 8 else activation_derivative(s, self.kind, self.nn_a)
            ga = self.ga
            if ga > 0.0:
                # eq. 3.23-3.24, corrected sign, with the leak to alpha_0
                new = a_i + dt * (ga * e * e * fp - self.leak * (a_i - self.alpha0))
                lo, hi = self.alo, self.ahi
                self.alpha = lo if new < lo else (hi if new > hi else new)
            gb = self.gb
            if gb > 0.0:
                # beta by the NN (section 5.3), with the leak to beta_0
                new = b_i + dt * (gb * e * r * fp - self.leak * (b_i - self.beta0))
                lo, hi = self.blo, self.bhi
                self.beta = lo if new < lo else (hi if new > hi else new)
        return o, s


class SmcNnPlusPosition:
    """Improved SMC-NN position loop: Reference -> AttitudeCommand.

    Parameters
    ----------
    config : QuadConfig
        Nominal airframe (m, g, max thrust), ``limits.thrust_*``, ``nn.activation``.
    gains : SmcNnPlusGains
        Validated ``extra_gains.smc_nn_plus``.
    """

    def __init__(self, config: QuadConfig, gains: SmcNnPlusGains):
        af = config.airframe
        self.gains = gains
        self.mass_kg = af.mass_kg
        self.g_m_s2 = af.gravity_m_s2
        self.thrust_min_n = config.limits.thrust_min_frac * af.max_thrust_n
        self.thrust_max_n = config.limits.thrust_max_frac * af.max_thrust_n
        # the tilt budget: never more than the setpoint limit the link enforces
        # (limits.tilt_max_deg, which the daemon clamps each angle to), less a margin, so
        # that the clamp never has to act on what this loop sends
        tilt_deg = min(gains.tilt_max_deg, config.limits.tilt_max_deg - gains.tilt_margin_deg)
        if not tilt_deg > 0.0:
            raise ValueError("extra_gains.smc_nn_plus.tilt_margin_deg leaves no tilt")
        self.tilt_max_rad = math.radians(tilt_deg)
        self.predict_s = gains.predict_s
        self.ref_acc_xy = gains.ref_acc_xy
        self.yaw_err_max = math.radians(gains.yaw_err_max_deg)
        # velocity observer on the position estimate (0 = use the reported velocity):
        # p' = v + L1 (p_m - p), v' = a + L2 (p_m - p), critically damped-ish (zeta 0.7)
        w = gains.vel_obs_omega
        self._obs_l1, self._obs_l2, self._obs_l3 = 1.4 * w, w * w, 0.0
        wd = gains.dob_omega
        if wd > 0.0:
            # disturbance observer: a third state b (the acceleration the model misses:
            # attitude-estimate bias, thrust error, wind), triple pole at -dob_omega
            self._obs_l1, self._obs_l2, self._obs_l3 = 3.0 * wd, 3.0 * wd * wd, wd**3
        # the vertical axis has no attitude loop in its path: its observer may be faster
        wz = gains.dob_omega_z if gains.dob_omega_z > 0.0 and wd > 0.0 else wd
        self._obs_z = (3.0 * wz, 3.0 * wz * wz, wz**3) if wd > 0.0 else None
        self.dob_max = gains.dob_max
        self.drag_gamma = gains.drag_gamma if wd > 0.0 else 0.0
        self.drag_max = gains.drag_max
        self.thrust_adapt = gains.thrust_adapt_rate if wd > 0.0 else 0.0
        self.tan_tilt = math.tan(self.tilt_max_rad)
        self.oz_min = gains.vert_acc_min_g * self.g_m_s2  # floor on o_z + g [m/s^2]
        g = gains
        self.alpha0 = (g.alpha_xy, g.alpha_xy, g.alpha_z)
        self.beta0 = (g.beta_xy, g.beta_xy, g.beta_z)
        self.ki = (g.ki_xy, g.ki_xy, g.ki_z) if g.use_integral else (0.0, 0.0, 0.0)
        self.int_max = (g.int_max_xy, g.int_max_xy, g.int_max_z)
        self.gamma_a = (
            (g.gamma_alpha_xy, g.gamma_alpha_xy, g.gamma_alpha_z) if g.use_alpha_nn else None
        )
        self.gamma_b = (g.gamma_beta_xy, g.gamma_beta_xy, g.gamma_beta_z) if g.use_beta_nn else None
        self.kind = config.nn.activation
        self.smooth = bool(g.use_smooth_ref)
        self.antiwindup = bool(g.use_antiwindup)
        self.raw_angles = bool(g.att_raw_angles)
        self.att_ref = AttitudeReference(
            AttitudeReferenceConfig(
                method="second_order" if self.smooth else "filtered",
                filter_n_rad_s=config.attitude_reference.filter_n_rad_s,
                omega_n_rad_s=g.att_ref_omega,
            )
        )
        acc = (g.ref_acc_xy, g.ref_acc_xy, g.ref_acc_z)
        self._ref = tuple(PositionReferenceModel(a) for a in acc)
        # one object per axis holding its constants and state (see _Axis)
        ga = self.gamma_a or (0.0, 0.0, 0.0)
        gb = self.gamma_b or (0.0, 0.0, 0.0)
        self._axes = tuple(
            _Axis(
                self._ref[i],
                self.alpha0[i],
                self.beta0[i],
                self.ki[i],
                self.int_max[i] / self.ki[i] if self.antiwindup and self.ki[i] > 0.0 else math.inf,
                ga[i],
                gb[i],
                g.adapt_min,
                g.adapt_max,
                g.leak,
                self.kind,
                g.nn_a,
                g.int_band_m if self.antiwindup else 0.0,
                g.int_hold_s,
            )
            for i in range(3)
        )
        self._flags = (1 if self.smooth else 0) | (2 if self.antiwindup else 0)
        if self.gamma_a is not None or self.gamma_b is not None:
            self._flags |= 4
        if self.kind == "tanh" and g.nn_a == 1.0:
            self._flags |= 8
        self.reset()

    def reset(self) -> None:
        """Nominal alpha/beta, zero integrators, fresh reference filters."""
        for ax in self._axes:  # nominal alpha, beta; sigma = 0; fresh plans
            ax.reset()
        self._t_prev: float | None = None
        self._f_last = self.g_m_s2  # last commanded specific thrust U1 / m [m/s^2]
        self._obs: list[float] | None = None  # observer p (3), v (3), b (3)
        self.drag_per_s = 0.0  # learned linear drag k [1/s]: a_drag = -k v (eq. 3.2, 2.26)
        self.thrust_gain = 1.0  # learned thrust effectiveness rho: specific thrust = rho U1/m
        self.att_ref.reset()
        self._internals: dict[str, float] = {}

    @property
    def alpha(self) -> list[float]:
        """Adapted alpha_x, alpha_y, alpha_z [1/s] (a copy)."""
        return [ax.alpha for ax in self._axes]

    @property
    def beta(self) -> list[float]:
        """Adapted beta_x, beta_y, beta_z [m/s^2] (a copy)."""
        return [ax.beta for ax in self._axes]

    @property
    def sigma(self) -> list[float]:
        """Integrals of the error sigma_x, sigma_y, sigma_z [m s] (a copy)."""
        return [ax.sigma for ax in self._axes]

    @sigma.setter
    def sigma(self, values: list[float]) -> None:
        for ax, v in zip(self._axes, values, strict=True):
            ax.sigma = float(v)

    def internals(self) -> dict[str, float]:
        """s_i, alpha_i, beta_i, sigma_i of the last update."""
        return self._internals

    def _observe(self, ob, px, py, pz, acx, acy, acz, dt, f, qx, qy) -> None:
        """One observer step of ``dt`` [s] (see :meth:`update`): p, v, b, rho, drag."""
        l2 = self._obs_l2
        l1, l3 = self._obs_l1, self._obs_l3
        rx, ry, rz = px - ob[0], py - ob[1], pz - ob[2]
        ob[0] += dt * (ob[3] + l1 * rx)
        ob[1] += dt * (ob[4] + l1 * ry)
        l1z, l2z, l3z = self._obs_z or (l1, l2, l3)
        ob[2] += dt * (ob[5] + l1z * rz)
        kd = self.drag_per_s  # the drag term of eq. 3.2, -C_d/m x', C_d/m learned
        ob[3] += dt * (acx + ob[6] - kd * ob[3] + l2 * rx)
        ob[4] += dt * (acy + ob[7] - kd * ob[4] + l2 * ry)
        ob[5] += dt * (acz + ob[8] - kd * ob[5] + l2z * rz)
        ta = self.thrust_adapt
        if ta > 0.0 and l3 > 0.0:
            # move the lasting vertical disturbance into the thrust effectiveness
            # rho (a wrong hover thrust, a heavier vehicle: a scale on U1, which
            # then also scales the horizontal accelerations), keeping the model's
            # vertical acceleration unchanged by the transfer
            rho = self.thrust_gain
            fz = f * (1.0 - 2.0 * (qx * qx + qy * qy))
            if fz > 0.5 * self.g_m_s2:
                d_rho = dt * ta * ob[8] / self.g_m_s2
                new = min(2.0, max(0.5, rho + d_rho))
                ob[8] -= (new - rho) / rho * fz
                self.thrust_gain = new
        gk = self.drag_gamma
        if gk > 0.0:
            # gradient adaptation of k on the innovation: more deceleration than
            # modelled leaves the position behind the observer, r opposite to v
            vv = ob[3] * ob[3] + ob[4] * ob[4] + ob[5] * ob[5]
            k = kd - dt * gk * (rx * ob[3] + ry * ob[4] + rz * ob[5]) / (0.25 + vv)
            self.drag_per_s = 0.0 if k < 0.0 else (self.drag_max if k > self.drag_max else k)
        if l3 > 0.0:
            bm = self.dob_max
            for k, r, g3 in ((6, rx, l3), (7, ry, l3), (8, rz, l3z)):
                b = ob[k] + dt * g3 * r
                ob[k] = bm if b > bm else (-bm if b < -bm else b)

    def update(self, t_s: float, state: VehicleState, reference: Reference) -> AttitudeCommand:
        """One position-loop step at ``t_s`` [s]; ``valid=False`` on non-finite output."""
        pos = state.pos_enu_m
        vel = state.vel_enu_m_s
        rp = reference.pos_enu_m
        rv = reference.vel_enu_m_s
        ra = reference.acc_enu_m_s2
        px, py, pz = pos
        vx, vy, vz = vel
        a0, a1, a2 = rp
        b0, b1, b2 = rv
        c0, c1, c2 = ra
        if not _isfinite(
            t_s + px + py + pz + vx + vy + vz + a0 + a1 + a2 + b0 + b1 + b2 + c0 + c1 + c2
            + reference.yaw_rad
        ):  # fmt: skip
            # refuse before touching the integrators, adapted gains or the plans
            return AttitudeCommand(self.mass_kg * self.g_m_s2, (0.0, 0.0, 0.0), valid=False)
        t_prev = self._t_prev
        dt = 0.0 if t_prev is None or t_s < t_prev else t_s - t_prev
        self._t_prev = t_s
        flags = self._flags if dt > 0.0 else self._flags & ~4  # no adaptation at dt = 0
        ax, ay, az = self._axes
        lead = self.predict_s
        l2 = self._obs_l2
        if lead > 0.0 or l2 > 0.0:
            # the acceleration the vehicle has now: the last thrust command along the
            # measured body z (R e3, eq. 2.9) minus g [m/s^2, ENU]
            qw, qx, qy, qz = state.q_flu_to_enu
            f = self._f_last
            acx = f * 2.0 * (qx * qz + qw * qy)
            acy = f * 2.0 * (qy * qz - qw * qx)
            acz = f * (1.0 - 2.0 * (qx * qx + qy * qy)) - self.g_m_s2
        if l2 > 0.0:
            # velocity from the position estimate and the known acceleration: the reported
            # velocity can carry a bias the position does not (PX4 SIH: 0.3 m/s for seconds)
            ob = self._obs
            if ob is None:
                ob = self._obs = [px, py, pz, vx, vy, vz, 0.0, 0.0, 0.0]
            elif dt > 0.5:
                # a telemetry gap: start the observer again at the measurement (keep v, b)
                # instead of integrating the large innovation into b (PX4 external on a
                # loaded machine: a 0.77 s gap took b_z to its -3 m/s^2 bound, full thrust)
                ob[0], ob[1], ob[2] = px, py, pz
            elif dt > 0.0:
                # sub-steps of <= 10 ms, the measurement held meanwhile: explicit Euler of
                # the triple-pole observer is stable only for dt < 2 / omega (0.67 s at
                # 3 rad/s) and inaccurate well before
                n = int(dt / 0.01) + 1 if dt > 0.01 else 1
                dt_obs = dt / n
                for _ in range(n):
                    self._observe(ob, px, py, pz, acx, acy, acz, dt_obs, f, qx, qy)
            vx, vy, vz = ob[3], ob[4], ob[5]
            kd = self.drag_per_s
            acx += ob[6] - kd * vx
            acy += ob[7] - kd * vy
            acz += ob[8] - kd * vz
        if lead > 0.0:
            # delay-aware: predict the state lead seconds ahead (the inner attitude loop's
            # lag and the estimate's delay) with that acceleration
            h = 0.5 * lead * lead
            px, py, pz = (
                px + lead * vx + h * acx,
                py + lead * vy + h * acy,
                pz + lead * vz + h * acz,
            )
            vx, vy, vz = vx + lead * acx, vy + lead * acy, vz + lead * acz
        ob = self._obs
        if ob is not None and self._obs_l3 > 0.0:
            # the tilt budget left for a new horizontal plan: what the cone allows (with a
            # 15 % margin for the feedback) less what the estimated disturbance takes,
            # shared by x and y; a plan that fits it never meets the tilt limit
            avail = 0.85 * self.g_m_s2 * self.tan_tilt - math.hypot(ob[6], ob[7])
            acc = min(self.ref_acc_xy, max(0.2, avail * 0.7071))
            ax.ref.acc_max = ay.ref.acc_max = acc
        o_x, s_x = ax.step(a0, b0, c0, px, vx, dt, flags, lead)
        o_y, s_y = ay.step(a1, b1, c1, py, vy, dt, flags, lead)
        o_z, s_z = az.step(a2, b2, c2, pz, vz, dt, flags, lead)
        ob = self._obs
        if ob is not None and self._obs_l3 > 0.0:
            # cancel the estimated disturbance (the matched part of d(x) in eq. 3.1) and
            # the learned drag along the reference velocity (feed-forward)
            kd = self.drag_per_s
            o_x += kd * ax.vd - ob[6]
            o_y += kd * ay.vd - ob[7]
            o_z += kd * az.vd - ob[8]
        antiwindup = self.antiwindup
        psi_d = limit_yaw(reference.yaw_rad, state.euler_rad[2], self.yaw_err_max)
        gm = self.g_m_s2
        tilt_cut = False
        vert_cut = False
        if antiwindup:
            # thrust-vector limits, altitude first: the vertical specific force o_z + g is
            # kept >= vert_acc_min_g g (near free fall the tilt of eq. 3.19,
            # atan(o_h / (o_z + g)), turns a small horizontal demand into a full-tilt
            # swing), and the horizontal demand is scaled, keeping its direction, into
            # the cone |o_h| <= (o_z + g) tan(tilt_max): the true tilt stays within
            # tilt_max (a per-angle clip lets it reach 54 deg at 40 / 40 deg).
            oz_min = self.oz_min
            if o_z + gm < oz_min:
                o_z = oz_min - gm
                vert_cut = True
            h2 = o_x * o_x + o_y * o_y
            hmax = (o_z + gm) * self.tan_tilt
            if h2 > hmax * hmax:
                k = hmax / math.sqrt(h2)
                o_xc, o_yc = o_x * k, o_y * k
                tilt_cut = True
            else:
                o_xc, o_yc = o_x, o_y
        else:
            o_xc, o_yc = o_x, o_y
        rho = self.thrust_gain
        u1, phi_d, theta_d, phi_raw, theta_raw = thrust_and_tilt(  # eq. 3.16, 3.19
            self.mass_kg / rho,
            gm,
            o_xc,
            o_yc,
            o_z,
            psi_d,
            self.tilt_max_rad,
            self.thrust_min_n,
            self.thrust_max_n,
        )
        self._f_last = u1 * rho / self.mass_kg
        tilt_cut = tilt_cut or phi_d != phi_raw or theta_d != theta_raw
        # per axis, the sign of the demand the tilt / thrust limits cut off (anti-windup)
        ax.sat = (1 if o_x > 0.0 else -1) if tilt_cut else 0
        ay.sat = (1 if o_y > 0.0 else -1) if tilt_cut else 0
        if u1 >= self.thrust_max_n:
            az.sat = 1
        elif u1 <= self.thrust_min_n or vert_cut or o_z + gm <= 0.1 * gm:
            az.sat = -1
        else:
            az.sat = 0
        p, t, dp, dtt, ddp, ddt = self.att_ref.update(t_s, phi_d, theta_d)
        if self.smooth and self.raw_angles:
            # the angles themselves go through unfiltered (no lag); the filter supplies
            # only their derivatives (the angles are smooth: smooth reference, smooth law)
            p, t = phi_d, theta_d
        self._internals = {
            "s_x": s_x,
            "s_y": s_y,
            "s_z": s_z,
            "alpha_x": ax.alpha,
            "alpha_y": ay.alpha,
            "alpha_z": az.alpha,
            "beta_x": ax.beta,
            "beta_y": ay.beta,
            "beta_z": az.beta,
            "sigma_x": ax.sigma,
            "sigma_y": ay.sigma,
            "sigma_z": az.sigma,
        }
        if ob is not None:
            self._internals["dob_x"] = ob[6]
            self._internals["dob_y"] = ob[7]
            self._internals["dob_z"] = ob[8]
            self._internals["drag_per_s"] = self.drag_per_s
            self._internals["thrust_gain"] = self.thrust_gain
        return attitude_command(
            u1, (p, t, psi_d), (dp, dtt), (ddp, ddt), reference, self.mass_kg * self.g_m_s2
        )


class SmcNnPlusAttitude:
    """Attitude SMC with a boundary layer and the eq. 3.2 coupling terms compensated.

    s = alpha e' ... as eq. 3.3 on (phi, theta, psi); U = I [alpha e' + x_d'' +
    beta sat(s / Phi) - coupling] (eq. 3.10-3.12 with the reaching law eq. 3.6 replaced
    by a boundary layer of width Phi, and the known (I_y - I_z)/I_x theta' psi' etc. of
    eq. 3.2 cancelled).
    """

    def __init__(self, config: QuadConfig, gains: SmcNnPlusGains):
        self.inertia = config.airframe.inertia_kg_m2
        g = gains
        self.alpha = (g.att_alpha_rp, g.att_alpha_rp, g.att_alpha_yaw)
        self.beta = (g.att_beta_rp, g.att_beta_rp, g.att_beta_yaw)
        self.inv_phi = (1.0 / g.att_phi_rp, 1.0 / g.att_phi_rp, 1.0 / g.att_phi_yaw)
        # the same as plain floats for the hot loop
        self._a_rp, self._a_yaw = g.att_alpha_rp, g.att_alpha_yaw
        self._b_rp, self._b_yaw = g.att_beta_rp, g.att_beta_yaw
        self._k_rp, self._k_yaw = 1.0 / g.att_phi_rp, 1.0 / g.att_phi_yaw
        ixx, iyy, izz = self.inertia
        # eq. 3.2 coupling coefficients (I_y - I_z)/I_x, (I_z - I_x)/I_y, (I_x - I_y)/I_z
        self._c0 = (iyy - izz) / ixx
        self._c1 = (izz - ixx) / iyy
        self._c2 = (ixx - iyy) / izz
        self.lag_s = config.airframe.motor.time_constant_s if g.use_lag_comp else 0.0
        # lead-lag (1 + T_m s) / (1 + T_f s): T_f = lag_filter_s bounds the lead's
        # high-frequency gain to T_m / T_f (T_f = 0: the pure lead, gain T_m / dt)
        self.lag_filter_s = min(g.lag_filter_s, self.lag_s)
        self.reset()

    def reset(self) -> None:
        """Forget the previous demand (used by the motor-lag lead)."""
        self._u_prev: tuple[float, float, float] | None = None
        self._t_prev = 0.0
        self._du = (0.0, 0.0, 0.0)  # low-passed u' [rad/s^3] of the lead-lag

    def update(self, t_s: float, state: VehicleState, command: AttitudeCommand) -> TorqueCommand:
        """Torques (U2, U3, U4) [N m], body FLU."""
        if not command.valid:
            return TorqueCommand(command.thrust_n, (0.0, 0.0, 0.0), valid=False)
        phi, theta, psi = state.euler_rad
        d0, d1, d2 = euler_rates_from_body_rates(state.euler_rad, state.rate_flu_rad_s)  # eq. 2.12
        r0, r1, r2 = command.euler_rad
        w0, w1, w2 = command.euler_rate_rad_s
        f0, f1, f2 = command.euler_acc_rad_s2
        ixx, iyy, izz = self.inertia
        a_rp, a_yaw = self._a_rp, self._a_yaw
        b_rp, b_yaw = self._b_rp, self._b_yaw
        k_rp, k_yaw = self._k_rp, self._k_yaw
        # per axis (eq. 3.10-3.12): s = alpha e + e' (eq. 3.3 on the attitude), the reaching
        # term beta sat(s / Phi) (boundary layer), minus the eq. 3.2 coupling (rows 8, 10,
        # 12; drag and rotor gyro unknown: left out)
        de = w0 - d0
        k = (a_rp * (r0 - phi) + de) * k_rp
        u0 = a_rp * de + f0 + b_rp * (-1.0 if k < -1.0 else (1.0 if k > 1.0 else k))
        u0 -= self._c0 * d1 * d2
        de = w1 - d1
        k = (a_rp * (r1 - theta) + de) * k_rp
        u1 = a_rp * de + f1 + b_rp * (-1.0 if k < -1.0 else (1.0 if k > 1.0 else k))
        u1 -= self._c1 * d0 * d2
        de = w2 - d2
        k = (a_yaw * wrap_pi(r2 - psi) + de) * k_yaw
        u2 = a_yaw * de + f2 + b_yaw * (-1.0 if k < -1.0 else (1.0 if k > 1.0 else k))
        u2 -= self._c2 * d0 * d1
        lead = self.lag_s
        prev = self._u_prev
        dt = t_s - self._t_prev
        self._u_prev = (u0, u1, u2)
        self._t_prev = t_s
        if lead > 0.0 and prev is not None and dt > 0.0:
            # motor-lag lead: the rotors follow their command with T_m, so command
            # u + T_m u' to get u at the airframe (u' by the difference of two updates)
            t_f = self.lag_filter_s
            if t_f > 0.0:
                # lead-lag: u_c = u + (T_m - T_f) u'_f with u'_f = u' / (1 + T_f s)
                # (backward Euler), i.e. u_c = (1 + T_m s) / (1 + T_f s) u
                c = dt / (t_f + dt)
                f0, f1, f2 = self._du
                f0 += c * ((u0 - prev[0]) / dt - f0)
                f1 += c * ((u1 - prev[1]) / dt - f1)
                f2 += c * ((u2 - prev[2]) / dt - f2)
                self._du = (f0, f1, f2)
                k = lead - t_f
                uc = (u0 + k * f0, u1 + k * f1, u2 + k * f2)
            else:
                k = lead / dt
                uc = (u0 + k * (u0 - prev[0]), u1 + k * (u1 - prev[1]),
                      u2 + k * (u2 - prev[2]))  # fmt: skip
        else:
            uc = (u0, u1, u2)
        tau = (ixx * uc[0], iyy * uc[1], izz * uc[2])
        if not _isfinite(tau[0] + tau[1] + tau[2] + command.thrust_n):
            return TorqueCommand(command.thrust_n, (0.0, 0.0, 0.0), valid=False)
        return TorqueCommand(command.thrust_n, tau)


def thesis_attitude_with_plus_gains(config: QuadConfig, gains: SmcNnPlusGains):
    """The thesis's attitude SMC (eq. 3.10-3.12, tanh reaching) with the plus gains."""
    smc = config.smc
    new = SmcGains(
        x=smc.x,
        y=smc.y,
        z=smc.z,
        phi=AxisGains(gains.att_alpha_rp, gains.att_beta_rp),
        theta=AxisGains(gains.att_alpha_rp, gains.att_beta_rp),
        psi=AxisGains(gains.att_alpha_yaw, gains.att_beta_yaw),
    )
    return SmcAttitudeController(dataclasses.replace(config, smc=new))


def build_smc_nn_plus(config: QuadConfig, gains: SmcNnPlusGains | None = None) -> Cascade:
    """Registry factory (``--controller smc-nn-plus``); ``gains`` overrides the YAML."""
    if gains is None:
        gains = gains_from_extra(config, "smc_nn_plus", SmcNnPlusGains)
    att = (
        SmcNnPlusAttitude(config, gains)
        if gains.use_boundary_layer
        else thesis_attitude_with_plus_gains(config, gains)
    )
    return Cascade("smc-nn-plus", SmcNnPlusPosition(config, gains), att)
