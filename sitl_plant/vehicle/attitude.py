"""The virtual Pixhawk's inner loops: attitude target -> motor commands (pure).

Two selectable loops, both with ``motor_outputs(t_s, state, target, params, landed) ->
motor commands [0, 1] in HIL output order`` (what HIL_ACTUATOR_CONTROLS carries):

* :class:`Px4InnerLoopControl` (``"px4"``, default): PX4 v1.14's mc_att_control +
  mc_rate_control + control allocator, modelled in :mod:`sitl_plant.px4_model`, with
  PX4's parameters (MC_*, MC_AIRMODE, THR_MDL_FAC, IMU_*GYRO_CUTOFF) read from the
  vehicle's parameter store and PX4's defaults for any it lacks. The normalised thrust
  of SET_ATTITUDE_TARGET goes through PX4's allocation and thrust curve to the motors,
  exactly as on PX4: the vehicle knows nothing of the plant's motor model. The rotor
  geometry is the airframe's (``CA_ROTOR*`` from geometry and arm length, in output
  order), or ``CA_ROTOR*`` parameters when the store has them.
* :class:`SmcAttitudeLoop` (``"smc"``): the thesis's attitude SMC (eq. 3.10-3.12) fed
  with the Euler angles of the target quaternion (eq. 2.9), allocated by the thesis mixer
  (:class:`autopilot.control.allocation.Allocator`) and converted to throttle with the
  airframe's motor model. Not PX4; kept for the thesis comparison. Body-rate targets
  fall back to :class:`Px4AttitudeControl`, a PX4-structured loop in physical torques.

Frames: the targets and state are in thesis ENU/FLU (converted by
:mod:`sitl_plant.vehicle.offboard`); the PX4 model runs in NED/FRD, converted here by
:mod:`autopilot.frames` only. No clock: time is ``t_s`` [s].
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from autopilot.config import QuadConfig
from autopilot.control.allocation import (
    MOTOR_ORDER_GEOMETRY,
    MOTOR_ORDERS,
    Allocator,
    rotor_throttle,
    to_output_order,
)
from autopilot.frames import (
    euler_zyx_from_quat,
    flu_to_frd,
    frd_to_flu,
    q_flu_enu_to_frd_ned,
    quat_conj,
    quat_mul,
    quat_rotate_inverse,
)
from autopilot.thrust import make_thrust_map
from autopilot.types import AttitudeCommand, Quat, TorqueCommand, Vec3, VehicleState
from sitl_plant.px4_model import (
    InnerLoopParams,
    InnerLoopSetpoint,
    Px4InnerLoop,
    rotors_for_airframe,
)
from sitl_plant.vehicle.offboard import AttitudeTarget

#: PX4 SITL's control rate on our HIL link: one cycle per HIL_SENSOR (250 Hz).
DEFAULT_SAMPLE_HZ = 250.0


@dataclass(frozen=True, slots=True)
class AttitudeGains:
    """Gains of :class:`Px4AttitudeControl`.

    Attributes
    ----------
    att_p : Vec3
        Attitude P (roll, pitch, yaw) [1/s] (PX4 MC_ROLL_P, MC_PITCH_P, MC_YAW_P).
    rate_p, rate_i, rate_d : Vec3
        Rate loop [1/s], [1/s^2], [-] per axis (angular acceleration per rate error).
    rate_i_limit : Vec3
        Integrator clamp [rad/s * 1/s^2 * s] (angular acceleration) per axis.
    rate_max : Vec3
        Body-rate setpoint limits [rad/s] (PX4 MC_*RATE_MAX: 220, 220, 200 deg/s).
    """

    att_p: Vec3 = (4.0, 4.0, 3.0)
    rate_p: Vec3 = (12.0, 12.0, 10.0)
    rate_i: Vec3 = (4.0, 4.0, 2.0)
    rate_d: Vec3 = (0.25, 0.25, 0.0)
    rate_i_limit: Vec3 = (3.0, 3.0, 2.0)
    rate_max: Vec3 = (math.radians(220.0), math.radians(220.0), math.radians(200.0))


def _clamp(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else (hi if v > hi else v)


def _dcm_z(q: Quat) -> Vec3:
    """Third column of R(q): the body z axis in the inertial frame."""
    w, x, y, z = q
    return (2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y))


def _quat_between(a: Vec3, b: Vec3) -> Quat:
    """Shortest-arc unit quaternion rotating unit vector a onto b (PX4 Quaternion(a, b))."""
    cx = a[1] * b[2] - a[2] * b[1]
    cy = a[2] * b[0] - a[0] * b[2]
    cz = a[0] * b[1] - a[1] * b[0]
    d = a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    if d < -1.0 + 1e-6:  # opposite: any orthogonal axis
        ax = (1.0, 0.0, 0.0) if abs(a[0]) < 0.9 else (0.0, 1.0, 0.0)
        cx = a[1] * ax[2] - a[2] * ax[1]
        cy = a[2] * ax[0] - a[0] * ax[2]
        cz = a[0] * ax[1] - a[1] * ax[0]
        n = math.sqrt(cx * cx + cy * cy + cz * cz)
        return (0.0, cx / n, cy / n, cz / n)
    w = 1.0 + d
    n = math.sqrt(w * w + cx * cx + cy * cy + cz * cz)
    return (w / n, cx / n, cy / n, cz / n)


def _canonical(q: Quat) -> Quat:
    return q if q[0] >= 0.0 else (-q[0], -q[1], -q[2], -q[3])


def attitude_rate_setpoint(q: Quat, q_sp: Quat, att_p: Vec3, yaw_rate_ff: float) -> Vec3:
    """PX4 ``AttitudeControl::update``: body-rate setpoint [rad/s] from an attitude error.

    ``q``, ``q_sp`` are FLU->ENU (w, x, y, z). Tilt is corrected first, yaw with weight
    ``att_p[2] / att_p[0]``; ``yaw_rate_ff`` [rad/s] is about the inertial z axis.
    """
    e_z = _dcm_z(q)
    e_z_d = _dcm_z(q_sp)
    qd_red = _quat_between(e_z, e_z_d)
    if abs(qd_red[1]) > 1.0 - 1e-5 or abs(qd_red[2]) > 1.0 - 1e-5:
        qd_red = q_sp  # 180 deg tilt error: full attitude
    else:
        qd_red = quat_mul(qd_red, q)
    q_mix = _canonical(quat_mul(quat_conj(qd_red), q_sp))
    yaw_w = _clamp(att_p[2] / att_p[0], 0.0, 1.0) if att_p[0] > 0 else 1.0
    a = yaw_w * math.acos(_clamp(q_mix[0], -1.0, 1.0))
    b = yaw_w * math.asin(_clamp(q_mix[3], -1.0, 1.0))
    qd = quat_mul(qd_red, (math.cos(a), 0.0, 0.0, math.sin(b)))
    qe = _canonical(quat_mul(quat_conj(q), qd))
    ex, ey, ez = 2.0 * qe[1], 2.0 * qe[2], 2.0 * qe[3]
    rx, ry, rz = ex * att_p[0], ey * att_p[1], ez * att_p[2]
    if yaw_rate_ff != 0.0:
        zb = quat_rotate_inverse(q, (0.0, 0.0, 1.0))  # inertial z in body axes
        rx += zb[0] * yaw_rate_ff
        ry += zb[1] * yaw_rate_ff
        rz += zb[2] * yaw_rate_ff
    return (rx, ry, rz)


class Px4AttitudeControl:
    """PX4-structured attitude P + rate PID in *physical* torques (the SMC loop's
    body-rate fallback; the PX4 model proper is :class:`Px4InnerLoopControl`).

    PX4 outputs normalised torques; these are angular accelerations per rate error times
    the nominal inertia, ``tau = J (K_p e + K_i \\int e - K_d d\\omega/dt)`` [N m].

    Parameters
    ----------
    config : QuadConfig
        Nominal inertia and the motor curve (thrust mapping).
    gains : AttitudeGains
        Loop gains.
    """

    def __init__(self, config: QuadConfig, gains: AttitudeGains | None = None):
        self.gains = gains or AttitudeGains()
        self.inertia = config.airframe.inertia_kg_m2
        self.thrust_map = make_thrust_map(config.airframe)
        self.reset()

    def reset(self) -> None:
        """Zero the integrators and the derivative memory."""
        self._integ = [0.0, 0.0, 0.0]
        self._prev_rate: Vec3 | None = None
        self._prev_t: float | None = None
        self.rate_sp: Vec3 = (0.0, 0.0, 0.0)

    def update(self, t_s: float, state: VehicleState, target: AttitudeTarget) -> TorqueCommand:
        """Thrust [N] and torques [N m] (FLU) for ``target`` at sim time ``t_s`` [s]."""
        g = self.gains
        dt = 0.004 if self._prev_t is None else _clamp(t_s - self._prev_t, 0.0, 0.05)
        self._prev_t = t_s
        if target.q_flu_to_enu is not None:
            rate_sp = attitude_rate_setpoint(
                state.q_flu_to_enu, target.q_flu_to_enu, g.att_p, target.rate_flu_rad_s[2]
            )
        else:
            rate_sp = target.rate_flu_rad_s
        rate_sp = tuple(_clamp(r, -m, m) for m, r in zip(g.rate_max, rate_sp, strict=True))
        self.rate_sp = rate_sp  # type: ignore[assignment]
        rate = state.rate_flu_rad_s
        prev = self._prev_rate if self._prev_rate is not None else rate
        self._prev_rate = rate
        thrust_n = self.thrust_map.thrust_n(target.thrust_norm)
        # PX4 freezes the rate integrator at (near) zero thrust, i.e. on the ground.
        integrate = target.thrust_norm > 0.05
        torque = []
        for i in range(3):
            e = rate_sp[i] - rate[i]
            if integrate and dt > 0.0:
                lim = g.rate_i_limit[i]
                self._integ[i] = _clamp(self._integ[i] + g.rate_i[i] * e * dt, -lim, lim)
            d_rate = (rate[i] - prev[i]) / dt if dt > 0.0 else 0.0
            acc = g.rate_p[i] * e + self._integ[i] - g.rate_d[i] * d_rate
            torque.append(self.inertia[i] * acc)
        cmd = TorqueCommand(thrust_n, (torque[0], torque[1], torque[2]))
        if not all(math.isfinite(v) for v in (thrust_n, *torque)):
            self.reset()
            return TorqueCommand(0.0, (0.0, 0.0, 0.0), valid=False)
        return cmd


def _default_order(quad: QuadConfig) -> tuple[int, int, int, int]:
    geometry = quad.airframe.geometry
    name = next(k for k, g in MOTOR_ORDER_GEOMETRY.items() if g == geometry)
    return MOTOR_ORDERS[name]


class Px4InnerLoopControl:
    """PX4 v1.14's inner loop (:class:`sitl_plant.px4_model.Px4InnerLoop`) for the vehicle.

    Parameters
    ----------
    config : QuadConfig
        The airframe: only its geometry and arm length (the default CA_ROTOR layout).
    output_order : tuple[int, ...] | None
        HIL output k drives thesis rotor ``output_order[k]``
        (:data:`autopilot.control.allocation.MOTOR_ORDERS`); None = the geometry's default.
    sample_hz : float
        Control-cycle rate the gyro filters are designed for [Hz] (one cycle per
        HIL_SENSOR: 250 Hz by default).
    """

    def __init__(
        self,
        config: QuadConfig,
        output_order: tuple[int, ...] | None = None,
        sample_hz: float = DEFAULT_SAMPLE_HZ,
    ):
        af = config.airframe
        order = tuple(output_order) if output_order is not None else _default_order(config)
        self.default_params = InnerLoopParams(
            rotors=rotors_for_airframe(af.geometry, af.arm_length_m, order)
        )
        self.sample_hz = sample_hz
        self.loop = Px4InnerLoop(self.default_params, sample_hz)
        self._params_src: Mapping[str, float] | None = None
        self.reset()

    @property
    def params(self) -> InnerLoopParams:
        """The PX4 parameters in use."""
        return self.loop.params

    def reset(self) -> None:
        """Zero the integrators and filters (PX4 resets them when disarmed)."""
        self.loop.reset()
        self._prev_t: float | None = None
        self.rate_sp: Vec3 = (0.0, 0.0, 0.0)  # FLU, for ATTITUDE_TARGET telemetry
        self.last = None

    def set_params(self, params: Mapping[str, float]) -> None:
        """Use the PX4 parameters in ``params`` (rebuilt only when the mapping changes).

        Raises ValueError (naming the key) for a bad value; the previous loop is kept.
        """
        if params is self._params_src:
            return
        new = InnerLoopParams.from_px4(params, self.default_params)
        self._params_src = params
        if new != self.loop.params:
            integ = list(self.loop.rate.integral)
            self.loop = Px4InnerLoop(new, self.sample_hz)
            self.loop.rate.integral = integ  # PX4 keeps its integrator across param changes

    def motor_outputs(
        self,
        t_s: float,
        state: VehicleState,
        target: AttitudeTarget,
        params: Mapping[str, float] | None = None,
        landed: bool = False,
    ) -> tuple[float, ...]:
        """Motor commands [0, 1] (output order) for ``target`` at sim time ``t_s`` [s].

        ``params``: the vehicle's PX4 parameters (MC_* ...); ``landed``: the land
        detector's flag (freezes the rate integrator, as PX4's landed/maybe-landed).
        """
        if params is not None:
            self.set_params(params)
        if self._prev_t is None:
            dt = 1.0 / self.sample_hz
        else:
            dt = _clamp(t_s - self._prev_t, 0.0, 0.05)
        self._prev_t = t_s
        q_sp = target.q_flu_to_enu
        if q_sp is not None:
            yaw_ff = flu_to_frd(target.rate_flu_rad_s)[2]
            sp = InnerLoopSetpoint(
                q_flu_enu_to_frd_ned(q_sp),
                target.thrust_norm,
                (0.0, 0.0, 0.0),
                yaw_ff if yaw_ff != 0.0 else math.nan,
            )
        else:
            sp = InnerLoopSetpoint(None, target.thrust_norm, flu_to_frd(target.rate_flu_rad_s))
        out = self.loop.update(
            dt,
            q_flu_enu_to_frd_ned(state.q_flu_to_enu),
            flu_to_frd(state.rate_flu_rad_s),
            sp,
            landed,
        )
        self.rate_sp = frd_to_flu(out.rate_sp_frd_rad_s)
        self.last = out
        return out.motors


class SmcAttitudeLoop:
    """The thesis attitude SMC (eq. 3.10-3.12) behind the same interface.

    Attitude targets go to :class:`autopilot.control.smc.SmcAttitudeController` as Euler
    angles (eq. 2.9); a body-rate target (no quaternion) uses :class:`Px4AttitudeControl`.
    Thrust and torques are allocated by the thesis mixer and turned into throttle by the
    airframe's motor model (not what PX4 does: see :class:`Px4InnerLoopControl`).
    """

    def __init__(self, config: QuadConfig, output_order: tuple[int, ...] | None = None):
        from autopilot.control.smc import SmcAttitudeController

        self.smc = SmcAttitudeController(config)
        self.fallback = Px4AttitudeControl(config)
        self.thrust_map = self.fallback.thrust_map
        self.allocator = Allocator(config.airframe)
        self.motor = config.airframe.motor
        self.order = tuple(output_order) if output_order is not None else _default_order(config)

    @property
    def rate_sp(self) -> Vec3:
        """Body-rate setpoint of the fallback loop [rad/s] FLU."""
        return self.fallback.rate_sp

    def reset(self) -> None:
        """Reset both loops."""
        self.smc.reset()
        self.fallback.reset()

    def update(self, t_s: float, state: VehicleState, target: AttitudeTarget) -> TorqueCommand:
        """Thrust [N] and torques [N m] (FLU) at ``t_s`` [s]."""
        if target.q_flu_to_enu is None:
            return self.fallback.update(t_s, state, target)
        euler = euler_zyx_from_quat(target.q_flu_to_enu)  # eq. 2.9
        thrust_n = self.thrust_map.thrust_n(target.thrust_norm)
        return self.smc.update(t_s, state, AttitudeCommand(thrust_n, euler))

    def motor_outputs(
        self,
        t_s: float,
        state: VehicleState,
        target: AttitudeTarget,
        params: Mapping[str, float] | None = None,
        landed: bool = False,
    ) -> tuple[float, ...]:
        """Throttle [0, 1] per output (thesis mixer + the airframe's motor model)."""
        rc = self.allocator.allocate(self.update(t_s, state, target))
        return to_output_order(rotor_throttle(rc.omega_rpm, self.motor), self.order)  # type: ignore[arg-type]


def make_attitude_loop(
    name: str, config: QuadConfig, output_order: tuple[int, ...] | None = None
) -> Px4InnerLoopControl | SmcAttitudeLoop:
    """``"px4"`` (default: the PX4 v1.14 model) or ``"smc"``; ValueError otherwise."""
    if name == "px4":
        return Px4InnerLoopControl(config, output_order)
    if name == "smc":
        return SmcAttitudeLoop(config, output_order)
    raise ValueError(f"unknown attitude loop {name!r} (allowed: px4, smc)")
