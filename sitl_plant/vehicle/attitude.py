"""The virtual Pixhawk's inner loops: attitude target -> collective thrust + body torques (pure).

Two selectable implementations, both ``update(t_s, state, AttitudeTarget) -> TorqueCommand``:

* :class:`Px4AttitudeControl` (default): PX4's ``AttitudeControl`` -- a quaternion
  P controller on the reduced (tilt-first) attitude error with a yaw weight, yaw-rate
  feed-forward, body-rate limits -- followed by a PID rate loop (PX4's
  ``RateControl``). PX4 outputs normalised torques; ours are physical, so the rate gains
  are angular accelerations per rate error and the output is ``tau = J (K_p e + K_i
  \\int e - K_d d\\omega/dt)`` [N m]. Gains suit the thesis airframe, whose motor lag
  (T_m = 0.076 s) is far slower than a PX4 ESC (see docs/virtual-pixhawk.md).
* :class:`SmcAttitudeLoop`: the thesis's attitude SMC (eq. 3.10-3.12, engineer B's
  :class:`autopilot.control.smc.SmcAttitudeController`) fed with the Euler angles of the
  target quaternion (eq. 2.9); body-rate targets are not supported by the SMC and fall
  back to the PX4 rate loop.

Thrust: a normalised collective thrust u (PX4's ``thrust``, motor-throttle units) is
converted to newtons by the motor curve of the airframe (:mod:`autopilot.thrust`), so
``u = Airframe.hover_throttle`` carries the weight exactly.

Frames: thesis ENU/FLU throughout (the MAVLink quaternion was converted by
:mod:`sitl_plant.vehicle.offboard`). No clock: time is ``t_s`` [s].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot.config import QuadConfig
from autopilot.frames import euler_zyx_from_quat, quat_conj, quat_mul, quat_rotate_inverse
from autopilot.thrust import make_thrust_map
from autopilot.types import AttitudeCommand, Quat, TorqueCommand, Vec3, VehicleState
from sitl_plant.vehicle.offboard import AttitudeTarget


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
    """PX4-like attitude P + rate PID; see the module docstring.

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


class SmcAttitudeLoop:
    """The thesis attitude SMC (eq. 3.10-3.12) behind the same interface.

    Attitude targets go to :class:`autopilot.control.smc.SmcAttitudeController` as Euler
    angles (eq. 2.9); a body-rate target (no quaternion) uses the PX4 rate loop.
    """

    def __init__(self, config: QuadConfig):
        from autopilot.control.smc import SmcAttitudeController

        self.smc = SmcAttitudeController(config)
        self.fallback = Px4AttitudeControl(config)
        self.thrust_map = self.fallback.thrust_map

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


def make_attitude_loop(name: str, config: QuadConfig) -> Px4AttitudeControl | SmcAttitudeLoop:
    """``"px4"`` (default) or ``"smc"``; ValueError otherwise."""
    if name == "px4":
        return Px4AttitudeControl(config)
    if name == "smc":
        return SmcAttitudeLoop(config)
    raise ValueError(f"unknown attitude loop {name!r} (allowed: px4, smc)")
