"""6-DOF quadcopter plant: rigid body, rotor lag, gyroscopic torque, drag, ground (pure).

No clock, no I/O: :func:`step` maps ``(params, state, rotor command, dt, disturbance)``
to the next :class:`PlantState`. The model and every choice are described in
``docs/dynamics.md``; in short:

* translation in the inertial ENU frame, ``m dv/dt = R (0, 0, U1) + F_drag + F_ext
  - m g e_z`` (equivalent to eq. 2.13/2.16 with eq. 2.17);
* rotation by Euler's equation eq. 2.14 with the diagonal inertia eq. 2.15, driven by
  eq. 2.21-2.23 (or the quad-X equivalent, see :mod:`autopilot.control.allocation`),
  the gyroscopic torque eq. 2.25 and the drag torque eq. 2.26;
* attitude by quaternion kinematics ``dq/dt = q (x) (0, omega_B) / 2`` -- not the
  small-angle eq. 2.32;
* rotor speeds [rpm] follow a first-order lag ``dOmega/dt = (Omega_cmd - Omega)/T_m``,
  integrated exactly (the command is held over the step), and the RK4 stages use
  the exact rotor speed at the stage time;
* classic RK4 on the 13 rigid-body states, quaternion renormalised after the step;
* a ground plane at z = 0 (optional): rest, lift-off, touchdown without bounce.

The hot path is one flat-float kernel (:func:`rk4_flat`) with no numpy and no
allocations besides its result; an optional numba build of the same source is used
when numba is importable (see :func:`available_kernels`).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Any, Literal

from autopilot.config import Airframe
from autopilot.control.allocation import geometry_factors
from autopilot.frames import euler_zyx_from_quat, quat_from_euler_zyx, quat_rotate_inverse
from autopilot.types import ZERO3, Quat, RotorCommand, Vec3, Vec4, VehicleState

#: Default integration step [s].
DEFAULT_DT_S = 0.001

#: Environment variable that forces the pure-Python kernel when set to "1".
NO_NUMBA_ENV = "SITL_PLANT_NO_NUMBA"

KernelChoice = Literal["auto", "python", "numba"]

_RPM_TO_RAD_S = math.pi / 30.0  # eq. 2.25
_INF = math.inf


# --------------------------------------------------------------------------- records
@dataclass(frozen=True, slots=True)
class PlantParams:
    """What the plant really is (the controller may not know the scaling).

    Attributes
    ----------
    airframe : Airframe
        Nominal airframe (Table 4.1, motor model, geometry).
    mass_scale : float
        True mass = ``airframe.mass_kg * mass_scale`` [-].
    inertia_scale : float
        True inertia = ``airframe.inertia_kg_m2 * inertia_scale`` [-].
    motor_time_constant_s : float or None
        Rotor lag T_m [s]; None uses ``airframe.motor.time_constant_s``.
    ground_enabled : bool
        Ground plane at z_enu = 0.
    kernel : "auto" | "python" | "numba"
        Step implementation. "auto" uses numba when importable unless the
        environment variable ``SITL_PLANT_NO_NUMBA=1``; "numba" raises ValueError
        when numba is missing. Both compute the same thing.
    """

    airframe: Airframe
    mass_scale: float = field(default=1.0, metadata={"gt": 0.0})
    inertia_scale: float = field(default=1.0, metadata={"gt": 0.0})
    motor_time_constant_s: float | None = field(default=None, metadata={"gt": 0.0})
    ground_enabled: bool = True
    kernel: KernelChoice = "auto"
    # Derived, not part of the configuration: flat constants and the chosen kernel.
    _k: tuple[float, ...] = field(init=False, repr=False, compare=False, default=())
    _impl: Any = field(init=False, repr=False, compare=False, default=None)
    _impl_name: str = field(init=False, repr=False, compare=False, default="")

    def __post_init__(self) -> None:
        for name in ("mass_scale", "inertia_scale"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} must be a positive finite number, got {v}")
        tm = self.motor_time_constant_s
        if tm is not None and not (math.isfinite(tm) and tm > 0.0):
            raise ValueError(f"motor_time_constant_s must be positive, got {tm}")
        if self.kernel not in ("auto", "python", "numba"):
            raise ValueError(f"kernel must be auto, python or numba, got {self.kernel!r}")
        impl, impl_name = _select_kernel(self.kernel)
        object.__setattr__(self, "_k", _constants(self))
        object.__setattr__(self, "_impl", impl)
        object.__setattr__(self, "_impl_name", impl_name)

    def __reduce__(self):  # pickle/copy without the derived fields (a numba dispatcher)
        return (
            PlantParams,
            (
                self.airframe,
                self.mass_scale,
                self.inertia_scale,
                self.motor_time_constant_s,
                self.ground_enabled,
                self.kernel,
            ),
        )

    @property
    def mass_kg(self) -> float:
        """True mass m [kg]."""
        return self.airframe.mass_kg * self.mass_scale

    @property
    def inertia_kg_m2(self) -> Vec3:
        """True (I_xx, I_yy, I_zz) [kg m^2], body FLU (eq. 2.15)."""
        s = self.inertia_scale
        ix, iy, iz = self.airframe.inertia_kg_m2
        return (ix * s, iy * s, iz * s)

    @property
    def time_constant_s(self) -> float:
        """Rotor lag T_m [s] in use."""
        if self.motor_time_constant_s is not None:
            return self.motor_time_constant_s
        return self.airframe.motor.time_constant_s

    @property
    def hover_omega_rpm(self) -> float:
        """Rotor speed [rpm] at which the true mass hovers (eq. 2.20 = m g)."""
        g = self.airframe.gravity_m_s2
        return math.sqrt(self.mass_kg * g / (4.0 * self.airframe.c_t_n_per_rpm2))

    @property
    def kernel_in_use(self) -> str:
        """ "python" or "numba": the implementation :func:`step` runs."""
        return self._impl_name


@dataclass(frozen=True, slots=True)
class Disturbance:
    """External load held constant over one step.

    Attributes
    ----------
    force_enu_n : Vec3
        External force (wind, gust) [N], inertial ENU.
    torque_flu_n_m : Vec3
        External torque [N m], body FLU.
    """

    force_enu_n: Vec3 = ZERO3
    torque_flu_n_m: Vec3 = ZERO3


NO_DISTURBANCE = Disturbance()


@dataclass(frozen=True, slots=True)
class PlantState:
    """True plant state, thesis frames.

    Attributes
    ----------
    t_s : float
        Simulation time [s].
    pos_enu_m : Vec3
        Centre of gravity [m], ENU (z up).
    vel_enu_m_s : Vec3
        Velocity [m/s], ENU.
    q_flu_to_enu : Quat
        Unit quaternion (w, x, y, z), body FLU -> ENU (R of eq. 2.9).
    rate_flu_rad_s : Vec3
        Body rates (p, q, r) [rad/s], FLU.
    omega_rpm : Vec4
        Actual rotor speeds [rpm], thesis order 1..4.
    acc_enu_m_s2 : Vec3
        Linear acceleration [m/s^2], ENU, at the end of the step (includes gravity).
    on_ground : bool
        Resting on the ground plane.
    """

    t_s: float
    pos_enu_m: Vec3
    vel_enu_m_s: Vec3
    q_flu_to_enu: Quat
    rate_flu_rad_s: Vec3
    omega_rpm: Vec4
    acc_enu_m_s2: Vec3 = ZERO3
    on_ground: bool = False


# --------------------------------------------------------------------------- public API
def initial_state(
    pos_enu_m: Vec3 = ZERO3,
    yaw_rad: float = 0.0,
    *,
    hover: bool = False,
    params: PlantParams | None = None,
) -> PlantState:
    """A level state at rest at ``pos_enu_m`` [m] with heading ``yaw_rad`` [rad] (ENU psi).

    ``hover=False``: rotors stopped; ``on_ground`` is True when z <= 0 (with a ground
    plane, which is assumed when ``params`` is None). ``hover=True``: rotors at the
    hover speed of ``params`` (required) and airborne (ground on: needs z > 0). In
    hover the acceleration is zero; when landed it is zero too (the ground carries
    the weight); otherwise it is free fall.
    """
    px, py, pz = (float(v) for v in pos_enu_m)
    if not all(math.isfinite(v) for v in (px, py, pz, yaw_rad)):
        raise ValueError(f"non-finite initial position/yaw {pos_enu_m!r}, {yaw_rad!r}")
    ground = True if params is None else params.ground_enabled
    if ground and pz < 0.0:
        raise ValueError(f"initial z = {pz} m is below the ground plane (z = 0)")
    q = quat_from_euler_zyx(0.0, 0.0, yaw_rad)
    if hover:
        if params is None:
            raise ValueError("initial_state(hover=True) needs params (for the hover speed)")
        if ground and pz <= 0.0:
            raise ValueError("a hovering initial state needs z > 0 with the ground plane on")
        w = params.hover_omega_rpm
        return PlantState(0.0, (px, py, pz), ZERO3, q, ZERO3, (w, w, w, w), ZERO3, False)
    on_ground = ground and pz <= 0.0
    g = 9.81 if params is None else params.airframe.gravity_m_s2
    acc = ZERO3 if on_ground else (0.0, 0.0, -g)
    return PlantState(0.0, (px, py, pz), ZERO3, q, ZERO3, (0.0, 0.0, 0.0, 0.0), acc, on_ground)


def step(
    params: PlantParams,
    state: PlantState,
    rotor_cmd: RotorCommand,
    dt_s: float = DEFAULT_DT_S,
    disturbance: Disturbance = NO_DISTURBANCE,
) -> PlantState:
    """Advance the plant by ``dt_s`` [s] (one RK4 step incl. rotor lag and ground).

    ``rotor_cmd.omega_rpm`` [rpm] is held over the step; each entry is clamped to
    [0, omega_max] and a non-finite entry is treated as 0. ``disturbance`` is held
    over the step. Raises ValueError for a non-positive or non-finite ``dt_s``.
    """
    if not (dt_s > 0.0 and dt_s < 1.0e3):
        raise ValueError(f"dt_s must be positive and finite, got {dt_s!r}")
    try:
        pos, vel, q, rate, omega, acc, on_ground = params._impl(
            state.pos_enu_m,
            state.vel_enu_m_s,
            state.q_flu_to_enu,
            state.rate_flu_rad_s,
            state.omega_rpm,
            rotor_cmd.omega_rpm,
            state.on_ground,
            dt_s,
            disturbance.force_enu_n,
            disturbance.torque_flu_n_m,
            params._k,
        )
    except TypeError:  # numba could not convert an argument: let the Python kernel decide
        pos, vel, q, rate, omega, acc, on_ground = rk4_flat(
            state.pos_enu_m,
            state.vel_enu_m_s,
            state.q_flu_to_enu,
            state.rate_flu_rad_s,
            state.omega_rpm,
            rotor_cmd.omega_rpm,
            state.on_ground,
            dt_s,
            disturbance.force_enu_n,
            disturbance.torque_flu_n_m,
            params._k,
        )
    return PlantState(state.t_s + dt_s, pos, vel, q, rate, omega, acc, on_ground)


def to_vehicle_state(state: PlantState) -> VehicleState:
    """Perfect-state view for controllers (Euler angles via :mod:`autopilot.frames`)."""
    return VehicleState(
        state.t_s,
        state.pos_enu_m,
        state.vel_enu_m_s,
        state.q_flu_to_enu,
        state.rate_flu_rad_s,
        euler_zyx_from_quat(state.q_flu_to_enu),
        state.acc_enu_m_s2,
    )


def specific_force_flu(params: PlantParams, state: PlantState) -> Vec3:
    """What an ideal accelerometer at the CG reads [m/s^2], body FLU.

    (thrust + drag + external + ground reaction) / m = R^T (a - g_vec), with
    g_vec = (0, 0, -g) ENU. Level at rest it reads (0, 0, +g).
    """
    ax, ay, az = state.acc_enu_m_s2
    return quat_rotate_inverse(state.q_flu_to_enu, (ax, ay, az + params.airframe.gravity_m_s2))


def available_kernels() -> tuple[str, ...]:
    """Kernels that can run here: always "python", plus "numba" when importable."""
    try:
        _numba_kernel()
    except ImportError:
        return ("python",)
    return ("python", "numba")


# --------------------------------------------------------------------------- internals
def _constants(p: PlantParams) -> tuple[float, ...]:
    """Flat constants of the kernel (order fixed by :func:`rk4_flat`)."""
    af = p.airframe
    m = p.mass_kg
    ix, iy, iz = p.inertia_kg_m2
    ct = af.c_t_n_per_rpm2
    lct = af.arm_length_m * ct
    ch = af.c_h_nm_per_rpm2
    kx, ky, kz = geometry_factors(af.geometry)
    for k in (kx, ky):  # the kernel's A/B form must represent the geometry exactly
        if k != (-k[2], k[1], k[2], -k[1]):
            raise ValueError(f"unsupported rotor geometry factors {k}")
    if kz != (-1.0, 1.0, -1.0, 1.0):
        raise ValueError("rotors 1 and 3 must spin counter-clockwise, 2 and 4 clockwise")
    jm = af.rotor_inertia_kg_m2 * _RPM_TO_RAD_S  # eq. 2.25
    cdx, cdy, cdz = af.drag_force_n_s_m
    cax, cay, caz = af.drag_torque_n_m_s
    return (
        ct / m,  # thrust acceleration per rpm^2
        af.gravity_m_s2,
        1.0 / m,
        # U2 = l C_T (alpha_x A + beta_x B), U3 = l C_T (alpha_y A + beta_y B) with
        # A = w2 - w4, B = w3 - w1 (eq. 2.21-2.22; quad-X: alpha, beta = +-1/sqrt 2)
        lct * kx[1] / ix,
        lct * kx[2] / ix,
        lct * ky[1] / iy,
        lct * ky[2] / iy,
        ch / iz,  # U4 = C_H (w2 + w4 - w1 - w3), eq. 2.23
        jm / ix,  # gyroscopic, eq. 2.25
        jm / iy,
        (iy - iz) / ix,  # Euler coupling, eq. 2.14 / 2.28
        (iz - ix) / iy,
        (ix - iy) / iz,
        1.0 / ix,
        1.0 / iy,
        1.0 / iz,
        cdx / m,  # drag force, eq. 2.26
        cdy / m,
        cdz / m,
        cax / ix,  # drag torque, eq. 2.26
        cay / iy,
        caz / iz,
        p.time_constant_s,
        af.motor.omega_max_rpm,
        1.0 if p.ground_enabled else 0.0,
    )


#: Number of entries of :func:`_constants` (fixed by the unpacking in :func:`rk4_flat`).
N_CONSTANTS = 25


def rk4_flat(pos, vel, quat, rate, omega, cmd, on_ground, dt, force, torque, k):  # noqa: C901
    """One plant step on flat floats (the hot path; also compiled by numba).

    Arguments are the fields of :class:`PlantState`, the rotor command [rpm], the
    ground flag, dt [s], the external force [N] ENU and torque [N m] FLU, and the
    constants of :func:`_constants`. Returns ``(pos, vel, quat, rate, omega, acc,
    on_ground)``. Written without helpers or containers so that numba can compile
    the very same source.
    """
    (
        ct_m,
        g,
        inv_m,
        roll_a,
        roll_b,
        pitch_a,
        pitch_b,
        yaw_c,
        jx,
        jy,
        cx,
        cy,
        cz,
        inv_ix,
        inv_iy,
        inv_iz,
        dfx,
        dfy,
        dfz,
        dax,
        day,
        daz,
        t_m,
        om_max,
        ground,
    ) = k
    px, py, pz = pos
    vx, vy, vz = vel
    qw, qx, qy, qz = quat
    wp, wq, wr = rate
    # Rotor command: clamp to [0, omega_max], non-finite -> 0 (defensive). Chained
    # comparisons are false for NaN, and +inf fails "< inf": no function calls needed.
    c1, c2, c3, c4 = cmd
    c1 = c1 if 0.0 < c1 <= om_max else (om_max if om_max < c1 < _INF else 0.0)
    c2 = c2 if 0.0 < c2 <= om_max else (om_max if om_max < c2 < _INF else 0.0)
    c3 = c3 if 0.0 < c3 <= om_max else (om_max if om_max < c3 < _INF else 0.0)
    c4 = c4 if 0.0 < c4 <= om_max else (om_max if om_max < c4 < _INF else 0.0)
    o1, o2, o3, o4 = omega  # a state's speeds: non-finite or negative -> 0 (defensive)
    o1 = o1 if 0.0 <= o1 < _INF else 0.0
    o2 = o2 if 0.0 <= o2 < _INF else 0.0
    o3 = o3 if 0.0 <= o3 < _INF else 0.0
    o4 = o4 if 0.0 <= o4 < _INF else 0.0
    # First-order rotor lag dOmega/dt = (Omega_cmd - Omega)/T_m, exact for a held command.
    e_half = math.exp(-0.5 * dt / t_m)
    e_full = e_half * e_half
    h1 = c1 + (o1 - c1) * e_half
    h2 = c2 + (o2 - c2) * e_half
    h3 = c3 + (o3 - c3) * e_half
    h4 = c4 + (o4 - c4) * e_half
    n1 = c1 + (o1 - c1) * e_full
    n2 = c2 + (o2 - c2) * e_full
    n3 = c3 + (o3 - c3) * e_full
    n4 = c4 + (o4 - c4) * e_full
    fx, fy, fz = force  # external load: a non-finite component counts as 0 (defensive)
    tx, ty, tz = torque
    fx = fx if -_INF < fx < _INF else 0.0
    fy = fy if -_INF < fy < _INF else 0.0
    fz = fz if -_INF < fz < _INF else 0.0
    tx = tx if -_INF < tx < _INF else 0.0
    ty = ty if -_INF < ty < _INF else 0.0
    tz = tz if -_INF < tz < _INF else 0.0
    ex = fx * inv_m
    ey = fy * inv_m
    ez = fz * inv_m - g
    tx *= inv_ix
    ty *= inv_iy
    tz *= inv_iz

    if ground > 0.5 and on_ground and pz <= 0.0:
        # Resting (a state flagged on_ground above z = 0 just flies): lift off only if the
        # thrust at the end of the step beats the weight.
        s_end = n1 * n1 + n2 * n2 + n3 * n3 + n4 * n4
        bz = 1.0 - 2.0 * (qx * qx + qy * qy)
        if ct_m * s_end * bz + ez <= 0.0:
            return (
                (px, py, 0.0),
                (0.0, 0.0, 0.0),
                (qw, qx, qy, qz),
                (0.0, 0.0, 0.0),
                (n1, n2, n3, n4),
                (0.0, 0.0, 0.0),
                True,
            )

    # Rotor terms at t, t + dt/2 and t + dt, per unit mass / inertia: U1/m (eq. 2.20),
    # (U2 + tau_x)/I_x, (U3 + tau_y)/I_y, (U4 + tau_z)/I_z (eq. 2.21-2.23 or quad-X) and
    # the gyroscopic factor J_m (pi/30)(O1 - O2 + O3 - O4)/I (eq. 2.25).
    w1 = o1 * o1
    w2 = o2 * o2
    w3 = o3 * o3
    w4 = o4 * o4
    w13 = w1 + w3
    w24 = w2 + w4
    wa = w2 - w4
    wb = w3 - w1
    a_0 = ct_m * (w13 + w24)
    l_0 = roll_a * wa + roll_b * wb + tx
    m_0 = pitch_a * wa + pitch_b * wb + ty
    n_0 = yaw_c * (w24 - w13) + tz
    gyr = o1 - o2 + o3 - o4
    gx_0 = jx * gyr
    gy_0 = jy * gyr
    w1 = h1 * h1
    w2 = h2 * h2
    w3 = h3 * h3
    w4 = h4 * h4
    w13 = w1 + w3
    w24 = w2 + w4
    wa = w2 - w4
    wb = w3 - w1
    a_h = ct_m * (w13 + w24)
    l_h = roll_a * wa + roll_b * wb + tx
    m_h = pitch_a * wa + pitch_b * wb + ty
    n_h = yaw_c * (w24 - w13) + tz
    gyr = h1 - h2 + h3 - h4
    gx_h = jx * gyr
    gy_h = jy * gyr
    w1 = n1 * n1
    w2 = n2 * n2
    w3 = n3 * n3
    w4 = n4 * n4
    w13 = w1 + w3
    w24 = w2 + w4
    wa = w2 - w4
    wb = w3 - w1
    a_e = ct_m * (w13 + w24)
    l_e = roll_a * wa + roll_b * wb + tx
    m_e = pitch_a * wa + pitch_b * wb + ty
    n_e = yaw_c * (w24 - w13) + tz
    gyr = n1 - n2 + n3 - n4
    gx_e = jx * gyr
    gy_e = jy * gyr
    # Classic RK4, unrolled (weights 1, 2, 2, 1 over 6) on v, q and omega_B.
    # k1: translational dv/dt = R e_z U1/m + F_ext/m - C_d v/m - g e_z
    # (eq. 2.13, 2.16-2.17, 2.26); quaternion kinematics dq/dt = q (x) (0, w_B) / 2;
    # Euler's equation eq. 2.14/2.28 with gyroscopic (2.25) and drag (2.26) torque.
    a2 = a_0 + a_0
    k1vx = a2 * (qx * qz + qw * qy) + ex - dfx * vx
    k1vy = a2 * (qy * qz - qw * qx) + ey - dfy * vy
    k1vz = a_0 - a2 * (qx * qx + qy * qy) + ez - dfz * vz
    hp = 0.5 * wp
    hq = 0.5 * wq
    hr = 0.5 * wr
    k1qw = -(qx * hp + qy * hq + qz * hr)
    k1qx = qw * hp + qy * hr - qz * hq
    k1qy = qw * hq + qz * hp - qx * hr
    k1qz = qw * hr + qx * hq - qy * hp
    k1p = l_0 + (cx * wr - gx_0) * wq - dax * wp
    k1q = m_0 + (cy * wr + gy_0) * wp - day * wq
    k1r = n_0 + cz * wp * wq - daz * wr
    hh = 0.5 * dt
    # stage 2 state: y + dt/2 * k1
    Vx = vx + hh * k1vx
    Vy = vy + hh * k1vy
    Vz = vz + hh * k1vz
    Qw = qw + hh * k1qw
    Qx = qx + hh * k1qx
    Qy = qy + hh * k1qy
    Qz = qz + hh * k1qz
    P = wp + hh * k1p
    Q = wq + hh * k1q
    R = wr + hh * k1r
    # k2 (same equations as k1)
    a2 = a_h + a_h
    k2vx = a2 * (Qx * Qz + Qw * Qy) + ex - dfx * Vx
    k2vy = a2 * (Qy * Qz - Qw * Qx) + ey - dfy * Vy
    k2vz = a_h - a2 * (Qx * Qx + Qy * Qy) + ez - dfz * Vz
    hp = 0.5 * P
    hq = 0.5 * Q
    hr = 0.5 * R
    k2qw = -(Qx * hp + Qy * hq + Qz * hr)
    k2qx = Qw * hp + Qy * hr - Qz * hq
    k2qy = Qw * hq + Qz * hp - Qx * hr
    k2qz = Qw * hr + Qx * hq - Qy * hp
    k2p = l_h + (cx * R - gx_h) * Q - dax * P
    k2q = m_h + (cy * R + gy_h) * P - day * Q
    k2r = n_h + cz * P * Q - daz * R
    # stage 3 state: y + dt/2 * k2
    Vx = vx + hh * k2vx
    Vy = vy + hh * k2vy
    Vz = vz + hh * k2vz
    Qw = qw + hh * k2qw
    Qx = qx + hh * k2qx
    Qy = qy + hh * k2qy
    Qz = qz + hh * k2qz
    P = wp + hh * k2p
    Q = wq + hh * k2q
    R = wr + hh * k2r
    # k3 (same equations as k1)
    a2 = a_h + a_h
    k3vx = a2 * (Qx * Qz + Qw * Qy) + ex - dfx * Vx
    k3vy = a2 * (Qy * Qz - Qw * Qx) + ey - dfy * Vy
    k3vz = a_h - a2 * (Qx * Qx + Qy * Qy) + ez - dfz * Vz
    hp = 0.5 * P
    hq = 0.5 * Q
    hr = 0.5 * R
    k3qw = -(Qx * hp + Qy * hq + Qz * hr)
    k3qx = Qw * hp + Qy * hr - Qz * hq
    k3qy = Qw * hq + Qz * hp - Qx * hr
    k3qz = Qw * hr + Qx * hq - Qy * hp
    k3p = l_h + (cx * R - gx_h) * Q - dax * P
    k3q = m_h + (cy * R + gy_h) * P - day * Q
    k3r = n_h + cz * P * Q - daz * R
    # stage 4 state: y + dt * k3
    Vx = vx + dt * k3vx
    Vy = vy + dt * k3vy
    Vz = vz + dt * k3vz
    Qw = qw + dt * k3qw
    Qx = qx + dt * k3qx
    Qy = qy + dt * k3qy
    Qz = qz + dt * k3qz
    P = wp + dt * k3p
    Q = wq + dt * k3q
    R = wr + dt * k3r
    # k4 (same equations as k1)
    a2 = a_e + a_e
    k4vx = a2 * (Qx * Qz + Qw * Qy) + ex - dfx * Vx
    k4vy = a2 * (Qy * Qz - Qw * Qx) + ey - dfy * Vy
    k4vz = a_e - a2 * (Qx * Qx + Qy * Qy) + ez - dfz * Vz
    hp = 0.5 * P
    hq = 0.5 * Q
    hr = 0.5 * R
    k4qw = -(Qx * hp + Qy * hq + Qz * hr)
    k4qx = Qw * hp + Qy * hr - Qz * hq
    k4qy = Qw * hq + Qz * hp - Qx * hr
    k4qz = Qw * hr + Qx * hq - Qy * hp
    k4p = l_e + (cx * R - gx_e) * Q - dax * P
    k4q = m_e + (cy * R + gy_e) * P - day * Q
    k4r = n_e + cz * P * Q - daz * R
    h6 = dt / 6.0
    # position: the RK4 mean of the stage velocities is v + dt (k1v + k2v + k3v) / 6
    px += dt * (vx + h6 * (k1vx + k2vx + k3vx))
    py += dt * (vy + h6 * (k1vy + k2vy + k3vy))
    pz += dt * (vz + h6 * (k1vz + k2vz + k3vz))
    vx += h6 * (k1vx + k4vx + 2.0 * (k2vx + k3vx))
    vy += h6 * (k1vy + k4vy + 2.0 * (k2vy + k3vy))
    vz += h6 * (k1vz + k4vz + 2.0 * (k2vz + k3vz))
    qw += h6 * (k1qw + k4qw + 2.0 * (k2qw + k3qw))
    qx += h6 * (k1qx + k4qx + 2.0 * (k2qx + k3qx))
    qy += h6 * (k1qy + k4qy + 2.0 * (k2qy + k3qy))
    qz += h6 * (k1qz + k4qz + 2.0 * (k2qz + k3qz))
    wp += h6 * (k1p + k4p + 2.0 * (k2p + k3p))
    wq += h6 * (k1q + k4q + 2.0 * (k2q + k3q))
    wr += h6 * (k1r + k4r + 2.0 * (k2r + k3r))
    # renormalise (keeps |q| = 1 to rounding; w >= 0 is not enforced, q and -q are equal)
    qn = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    if qn > 0.0 and math.isfinite(qn):
        qn = 1.0 / qn
        qw *= qn
        qx *= qn
        qy *= qn
        qz *= qn
    else:  # unreachable with finite inputs; never emit a non-finite attitude
        qw, qx, qy, qz = 1.0, 0.0, 0.0, 0.0
    # acceleration at the end of the step (end rotor speeds, end attitude and velocity)
    a_end = ct_m * (n1 * n1 + n2 * n2 + n3 * n3 + n4 * n4)
    bz = 1.0 - 2.0 * (qx * qx + qy * qy)
    ax = a_end * 2.0 * (qx * qz + qw * qy) + ex - dfx * vx
    ay = a_end * 2.0 * (qy * qz - qw * qx) + ey - dfy * vy
    az = a_end * bz + ez - dfz * vz
    landed = False
    if ground > 0.5 and pz <= 0.0:
        # Touchdown (or no lift-off yet): no penetration, no bounce.
        pz = 0.0
        if vz < 0.0:
            vz = 0.0
        if a_end * bz + ez <= 0.0:  # thrust cannot carry the weight: rest
            landed = True
            vx = vy = vz = 0.0
            wp = wq = wr = 0.0
            ax = ay = az = 0.0
        elif az < 0.0:
            az = 0.0
    return (
        (px, py, pz),
        (vx, vy, vz),
        (qw, qx, qy, qz),
        (wp, wq, wr),
        (n1, n2, n3, n4),
        (ax, ay, az),
        landed,
    )


def _numba_kernel() -> Any:
    """The numba build of :func:`rk4_flat` (raises ImportError without numba)."""
    from sitl_plant._kernel_numba import rk4_flat_numba

    return rk4_flat_numba


def _select_kernel(choice: str) -> tuple[Any, str]:
    if choice == "python":
        return rk4_flat, "python"
    if choice == "numba":
        try:
            return _numba_kernel(), "numba"
        except ImportError as exc:
            raise ValueError(f"kernel 'numba' requested but numba is unavailable: {exc}") from exc
    if os.environ.get(NO_NUMBA_ENV, "") == "1":
        return rk4_flat, "python"
    try:
        return _numba_kernel(), "numba"
    except ImportError:
        return rk4_flat, "python"
