"""Control allocation (the mixer): U1..U4 <-> rotor speeds, with saturation priority.

The mixer owns the airframe: rotor geometry, the coefficients of eq. 2.24 and the
rotor speed limits. Controllers emit a :class:`TorqueCommand`; :class:`Allocator`
turns it into a :class:`RotorCommand` that is always finite and inside
``[motor.omega_min_rpm, motor.omega_max_rpm]``.

Rotor numbering (thesis order, index 0..3 = rotor 1..4)
--------------------------------------------------------
``geometry == "plus"`` (the thesis, Fig. 2.3): rotor 1 on body +x, rotor 2 on +y,
rotor 3 on -x, rotor 4 on -y; rotors 1 and 3 spin counter-clockwise seen from the top,
2 and 4 clockwise. Eq. 2.21-2.24::

    U1 = C_T (w1 + w2 + w3 + w4)            w_i = Omega_i^2, Omega in rpm
    U2 = l C_T (w2 - w4)
    U3 = l C_T (w3 - w1)
    U4 = C_H (w2 + w4 - w1 - w3)

``geometry == "x"`` (quad-X equivalent, our definition): the same four rotors turned
by -45 deg about body z, so rotor 1 is front-right (azimuth -45 deg, i.e. +x/-y),
rotor 2 front-left (+45 deg), rotor 3 rear-left (+135 deg), rotor 4 rear-right
(-135 deg). Spin directions are unchanged (1 and 3 CCW), so U1 and U4 keep the
"+" form and, with s = 1/sqrt(2) (the moment arm of each rotor about x and y is l s),
derived from r_i x (0, 0, T_i)::

    U2 = l s C_T (-w1 + w2 + w3 - w4)
    U3 = l s C_T (-w1 - w2 + w3 + w4)

With this numbering PX4's quad-X (iris) outputs map as in
``MOTOR_ORDERS["px4_quad_x"]``: output 0 front-right CCW = rotor 1, output 1
rear-left CCW = rotor 3, output 2 front-left CW = rotor 2, output 3 rear-right
CW = rotor 4.

Saturation priority (roll/pitch > collective > yaw, as PX4's allocation)
----------------------------------------------------------------------
The inverse of eq. 2.24 is solved in w = Omega^2 space, where the problem is linear.
The four mixer columns (collective, roll, pitch, yaw) are mutually orthogonal for both
geometries, so the demand splits exactly into ``w = t*1 + a_rp + k*d_yaw`` and the
allocator solves a small lexicographic problem in closed form:

1. roll/pitch ``a_rp`` is kept whole if its spread fits in ``[w_min, w_max]``;
   only if it cannot fit at any collective is it scaled down (direction preserved);
2. the collective ``t`` is moved (raised or lowered) as little as needed so that
   roll/pitch fit together with *some* yaw fraction ``k`` in [0, 1];
3. the yaw fraction ``k`` is then the largest in [0, 1] that fits (never reversed).

Unlike a purely sequential desaturation, step 2 accounts for yaw, so every feasible
command is reproduced exactly (``forward(allocate(cmd)) == cmd``), and the result is
continuous across the feasibility boundary.
So yaw gives way first, collective second, roll/pitch last. ``saturated=True``
whenever any part of the demand was given up. A non-finite or ``valid=False``
command gives every rotor the minimum armed speed (``omega_min_rpm``) and
``saturated=True``.
"""

from __future__ import annotations

import math
from typing import Literal

from autopilot.config import Airframe, MotorModel
from autopilot.types import RotorCommand, TorqueCommand, Vec3, Vec4

Geometry = Literal["plus", "x"]

_S = 1.0 / math.sqrt(2.0)

#: Per-rotor factors (roll, pitch, yaw) of eq. 2.24, thesis rotor order 1..4:
#: U2 = l C_T sum(kx_i w_i), U3 = l C_T sum(ky_i w_i), U4 = C_H sum(kz_i w_i).
GEOMETRY_FACTORS: dict[str, tuple[Vec4, Vec4, Vec4]] = {
    "plus": ((0.0, 1.0, 0.0, -1.0), (-1.0, 0.0, 1.0, 0.0), (-1.0, 1.0, -1.0, 1.0)),  # eq. 2.24
    "x": ((-_S, _S, _S, -_S), (-_S, -_S, _S, _S), (-1.0, 1.0, -1.0, 1.0)),  # quad-X equivalent
}

#: Output index -> 0-based thesis rotor index (= rotor number - 1) into ``omega_rpm``.
#: ``"thesis_plus"``: outputs 0..3 are rotors 1..4. ``"px4_quad_x"``: PX4 iris order
#: (0 front-right CCW, 1 rear-left CCW, 2 front-left CW, 3 rear-right CW) for an
#: airframe with ``geometry == "x"``: rotors 1, 3, 2, 4.
MOTOR_ORDERS: dict[str, tuple[int, int, int, int]] = {
    "thesis_plus": (0, 1, 2, 3),
    "px4_quad_x": (0, 2, 1, 3),
}

#: Which geometry each motor-order preset is meant for.
MOTOR_ORDER_GEOMETRY: dict[str, str] = {"thesis_plus": "plus", "px4_quad_x": "x"}

#: Motors stopped (disarmed): the only RotorCommand below ``omega_min_rpm``.
STOPPED = RotorCommand((0.0, 0.0, 0.0, 0.0), saturated=False)


def geometry_factors(geometry: str) -> tuple[Vec4, Vec4, Vec4]:
    """(kx, ky, kz) per-rotor factors of eq. 2.24 for ``geometry`` ("plus" or "x")."""
    try:
        return GEOMETRY_FACTORS[geometry]
    except KeyError:
        raise ValueError(f"unknown rotor geometry {geometry!r} (allowed: plus, x)") from None


def motor_order(name: str, geometry: str) -> tuple[int, int, int, int]:
    """The ``MOTOR_ORDERS`` preset ``name``, checked against the airframe ``geometry``.

    Raises ValueError for an unknown preset or one meant for the other geometry.
    """
    if name not in MOTOR_ORDERS:
        raise ValueError(f"unknown motor order {name!r} (allowed: {', '.join(MOTOR_ORDERS)})")
    if MOTOR_ORDER_GEOMETRY[name] != geometry:
        raise ValueError(
            f"motor order {name!r} is for geometry {MOTOR_ORDER_GEOMETRY[name]!r}, "
            f"but the airframe geometry is {geometry!r}"
        )
    return MOTOR_ORDERS[name]


def to_output_order(values: Vec4, order: tuple[int, int, int, int]) -> Vec4:
    """Thesis rotor order -> output order: ``out[k] = values[order[k]]``."""
    return (values[order[0]], values[order[1]], values[order[2]], values[order[3]])


def from_output_order(outputs: Vec4, order: tuple[int, int, int, int]) -> Vec4:
    """Output order -> thesis rotor order (inverse of :func:`to_output_order`)."""
    v = [0.0, 0.0, 0.0, 0.0]
    for k, i in enumerate(order):
        v[i] = outputs[k]
    return (v[0], v[1], v[2], v[3])


def rotor_throttle(omega_rpm: Vec4, motor: MotorModel) -> Vec4:
    """Rotor speeds [rpm] -> normalised throttle 0..1 (Quad-Sim: Omega = C_R u% + omega_b).

    Non-finite speeds map to 0 (motor off); values are clamped to [0, 1].
    """
    f = motor.throttle_from_omega
    return tuple(f(w) if math.isfinite(w) else 0.0 for w in omega_rpm)  # type: ignore[return-value]


def rotor_omega_from_throttle(throttle_01: Vec4, motor: MotorModel) -> Vec4:
    """Normalised throttle 0..1 -> steady-state rotor speeds [rpm] (inverse of the above).

    Non-finite throttle is treated as 0 (``omega_b``); values are clamped to [0, 1].
    """
    f = motor.omega_from_throttle
    return tuple(f(u) for u in throttle_01)  # type: ignore[return-value]


class Allocator:
    """Inverse of eq. 2.24 with roll/pitch > collective > yaw saturation priority.

    Parameters
    ----------
    airframe : Airframe
        Geometry, C_T, C_H, l and the motor limits. The allocator uses the nominal
        airframe (the controller side does not know a plant's mass scaling).
    """

    __slots__ = (
        "airframe",
        "_ct",
        "_lct",
        "_ch",
        "_kx",
        "_ky",
        "_kz",
        "_m",
        "_yaw_w",
        "_w_min",
        "_w_max",
        "_om_min",
        "_om_max",
        "_u1_cap",
        "_tau_cap",
        "_invalid",
    )

    def __init__(self, airframe: Airframe):
        self.airframe = airframe
        kx, ky, kz = geometry_factors(airframe.geometry)
        ct = airframe.c_t_n_per_rpm2
        ch = airframe.c_h_nm_per_rpm2
        lct = airframe.arm_length_m * ct
        self._ct, self._lct, self._ch = ct, lct, ch
        self._kx, self._ky, self._kz = kx, ky, kz
        if tuple(kz) != (-1.0, 1.0, -1.0, 1.0):  # the saturation logic relies on this
            raise ValueError("rotors 1 and 3 must spin counter-clockwise, 2 and 4 clockwise")
        # Roll/pitch act on opposite rotors antisymmetrically: the roll/pitch part of
        # w is (-hb, ha, hb, -ha), so U2 = 2 l C_T (kx[1] ha + kx[2] hb) and U3 likewise
        # with ky (kx = (-kx[2], kx[1], kx[2], -kx[1]) in both geometries). Invert that
        # 2x2 system.
        for k in (kx, ky):
            if tuple(k) != (-k[2], k[1], k[2], -k[1]):
                raise ValueError(f"unsupported rotor geometry factors {k}")
        det = kx[1] * ky[2] - kx[2] * ky[1]
        c = 1.0 / (2.0 * lct * det)
        self._m = (ky[2] * c, -kx[2] * c, -ky[1] * c, kx[1] * c)
        self._yaw_w = 1.0 / (ch * sum(k * k for k in kz))  # rpm^2 per N m of U4 per rotor
        om_min = airframe.motor.omega_min_rpm
        om_max = airframe.motor.omega_max_rpm
        self._om_min, self._om_max = om_min, om_max
        self._w_min, self._w_max = om_min * om_min, om_max * om_max
        # Input caps far beyond what the rotors can produce. Capping there changes no
        # result (the demand saturates anyway) but keeps huge inputs from overflowing.
        w_max = self._w_max
        self._u1_cap = 8.0 * ct * w_max
        self._tau_cap = 1e3 * max(lct, ch) * w_max
        self._invalid = RotorCommand((om_min, om_min, om_min, om_min), saturated=True)

    def forward(self, omega_rpm: Vec4) -> tuple[float, Vec3]:
        """Eq. 2.24: (U1 [N], (U2, U3, U4) [N m]) produced by rotor speeds [rpm]."""
        w1, w2, w3, w4 = (o * o for o in omega_rpm)
        kx, ky, kz = self._kx, self._ky, self._kz
        u1 = self._ct * (w1 + w2 + w3 + w4)  # eq. 2.20
        u2 = self._lct * (kx[0] * w1 + kx[1] * w2 + kx[2] * w3 + kx[3] * w4)  # eq. 2.21
        u3 = self._lct * (ky[0] * w1 + ky[1] * w2 + ky[2] * w3 + ky[3] * w4)  # eq. 2.22
        u4 = self._ch * (kz[0] * w1 + kz[1] * w2 + kz[2] * w3 + kz[3] * w4)  # eq. 2.23
        return u1, (u2, u3, u4)

    def allocate(self, cmd: TorqueCommand) -> RotorCommand:
        """Rotor speeds [rpm] for (U1, U2, U3, U4), always within the motor limits.

        See the module docstring for the saturation priority.
        """
        u1 = cmd.thrust_n
        u2, u3, u4 = cmd.torque_flu_n_m
        isfinite = math.isfinite
        if not (cmd.valid and isfinite(u1) and isfinite(u2) and isfinite(u3) and isfinite(u4)):
            return self._invalid
        # Caps that cannot change the result, only avoid overflow (see __init__).
        cap = self._u1_cap
        u1 = cap if u1 > cap else (-cap if u1 < -cap else u1)
        tcap = self._tau_cap
        big = abs(u2) if abs(u2) > abs(u3) else abs(u3)
        if big > tcap:  # scale roll and pitch together: the direction is preserved
            s = tcap / big
            u2 *= s
            u3 *= s
        u4 = tcap if u4 > tcap else (-tcap if u4 < -tcap else u4)

        w_min, w_max = self._w_min, self._w_max
        saturated = False
        # 1. roll/pitch part (inverse of eq. 2.21-2.22), zero net thrust and zero yaw:
        #    w_rp = (-hb, ha, hb, -ha). Its spread is the same within each spin pair
        #    (1, 3) and (2, 4), so yaw cannot make room for roll/pitch.
        m00, m01, m10, m11 = self._m
        ha = m00 * u2 + m01 * u3
        hb = m10 * u2 + m11 * u3
        abs_a = ha if ha >= 0.0 else -ha
        abs_b = hb if hb >= 0.0 else -hb
        half_room = 0.5 * (w_max - w_min)
        big = abs_a if abs_a > abs_b else abs_b
        if big > half_room:
            s = half_room / big
            ha *= s
            hb *= s
            abs_a *= s
            abs_b *= s
            saturated = True
        # 2. collective (inverse of eq. 2.20), t = U1 / (4 C_T), moved as little as needed
        #    so that roll/pitch fit with SOME yaw fraction k in [0, 1]. Yaw adds +D k to one
        #    spin pair ("up") and -D k to the other ("down") (eq. 2.23 inverse); the pair
        #    constraints are t + D k in [l_up, h_up] and t - D k in [l_dn, h_dn].
        t_req = u1 / (4.0 * self._ct)
        l24, h24 = w_min + abs_a, w_max - abs_a
        l13, h13 = w_min + abs_b, w_max - abs_b
        if u4 >= 0.0:  # positive yaw: clockwise rotors 2, 4 speed up
            l_up, h_up, l_dn, h_dn = l24, h24, l13, h13
        else:
            l_up, h_up, l_dn, h_dn = l13, h13, l24, h24
        yaw = (u4 if u4 >= 0.0 else -u4) * self._yaw_w  # D [rpm^2]
        # feasible t: every lower bound on k below every upper bound on k
        t_lo = l_up - yaw if l_up - yaw > l_dn else l_dn
        mid = 0.5 * (l_up + l_dn)
        t_lo = mid if mid > t_lo else t_lo
        t_hi = h_dn + yaw if h_dn + yaw < h_up else h_up
        mid = 0.5 * (h_up + h_dn)
        t_hi = mid if mid < t_hi else t_hi
        if t_hi < t_lo:  # only by rounding after the roll/pitch scaling
            t_lo = t_hi = 0.5 * (t_lo + t_hi)
        t = t_req
        if t < t_lo:
            t = t_lo
            saturated = True
        elif t > t_hi:
            t = t_hi
            saturated = True
        # 3. yaw: the largest fraction k <= 1 that still fits at this collective
        dk = yaw
        if yaw > 0.0:
            k = 1.0
            k_up = (h_up - t) / yaw
            k_dn = (t - l_dn) / yaw
            if k_up < k:
                k = k_up
            if k_dn < k:
                k = k_dn
            if k < 1.0 - 1e-12:
                saturated = True
            dk = yaw * k if k > 0.0 else 0.0
        if u4 < 0.0:
            dk = -dk
        om_min, om_max = self._om_min, self._om_max
        sqrt = math.sqrt
        w1 = t - hb - dk  # the clamps below only absorb rounding
        w2 = t + ha + dk
        w3 = t + hb - dk
        w4 = t - ha + dk
        o1 = om_min if w1 <= w_min else (om_max if w1 >= w_max else sqrt(w1))
        o2 = om_min if w2 <= w_min else (om_max if w2 >= w_max else sqrt(w2))
        o3 = om_min if w3 <= w_min else (om_max if w3 >= w_max else sqrt(w3))
        o4 = om_min if w4 <= w_min else (om_max if w4 >= w_max else sqrt(w4))
        return RotorCommand((o1, o2, o3, o4), saturated)
