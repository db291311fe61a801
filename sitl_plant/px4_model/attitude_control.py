"""PX4 v1.14 ``AttitudeControl``: quaternion attitude P with yaw weight (pure).

Structure (PX4 ``src/modules/mc_att_control/AttitudeControl/AttitudeControl.cpp``,
Brescianini, Hehn & D'Andrea 2013), written here from that description:

1. reduced attitude: the shortest rotation taking the body z axis onto the desired
   one (tilt first); if that rotation is 180 deg the full setpoint is used;
2. yaw is blended in with weight ``w = clamp(MC_YAW_WEIGHT, 0, 1)``: the rotation from
   the reduced to the full setpoint about z is scaled by ``w`` (angle ``w * acos(q_w)``,
   axis part ``w * asin(q_z)``, as PX4 writes it);
3. rate setpoint = ``2 * imag(canonical(q^-1 q_d)) * K`` with
   ``K = (MC_ROLL_P, MC_PITCH_P, MC_YAW_P / w)`` (PX4 divides the yaw gain by the weight
   so that the small-angle yaw gain stays MC_YAW_P);
4. a yaw-rate feed-forward (``yaw_sp_move_rate``, about the world z axis) is added
   through ``R^T e_z``;
5. each axis is clamped to MC_ROLLRATE_MAX, MC_PITCHRATE_MAX, MC_YAWRATE_MAX.

Frames: quaternions (w, x, y, z) rotate body FRD into NED (PX4's convention); the output
is a body FRD rate [rad/s]. The algebra is frame-agnostic, so FLU/ENU quaternions give the
FLU rate, but the inner loop uses FRD/NED throughout. No state, no clock.
"""

from __future__ import annotations

import math

from autopilot.frames import quat_conj, quat_mul
from autopilot.types import Quat, Vec3
from sitl_plant.px4_model.params import InnerLoopParams


def _clamp(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else (hi if v > hi else v)


def dcm_z(q: Quat) -> Vec3:
    """Third column of R(q): the body z axis expressed in the world frame."""
    w, x, y, z = q
    return (2.0 * (w * y + x * z), 2.0 * (y * z - w * x), w * w - x * x - y * y + z * z)


def quat_between(a: Vec3, b: Vec3) -> Quat:
    """Shortest-arc unit quaternion rotating unit vector ``a`` onto ``b``.

    For opposite vectors it returns a 180 deg rotation about an axis orthogonal to ``a``
    (PX4's ``Quaternion(a, b)`` does the same).
    """
    cx = a[1] * b[2] - a[2] * b[1]
    cy = a[2] * b[0] - a[0] * b[2]
    cz = a[0] * b[1] - a[1] * b[0]
    d = a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    if d < -1.0 + 1e-6:
        if abs(a[0]) < 0.9:  # a x (1, 0, 0)
            cx, cy, cz = 0.0, a[2], -a[1]
        else:  # a x (0, 1, 0)
            cx, cy, cz = -a[2], 0.0, a[0]
        n = math.sqrt(cx * cx + cy * cy + cz * cz)
        return (0.0, cx / n, cy / n, cz / n)
    w = 1.0 + d
    n = math.sqrt(w * w + cx * cx + cy * cy + cz * cz)
    return (w / n, cx / n, cy / n, cz / n)


def canonical(q: Quat) -> Quat:
    """``q`` or ``-q``, whichever has a non-negative scalar part."""
    return q if q[0] >= 0.0 else (-q[0], -q[1], -q[2], -q[3])


class AttitudeControl:
    """PX4's attitude P controller; ``update(q, q_sp, yaw_rate_ff) -> rate_sp``.

    Parameters
    ----------
    params : InnerLoopParams
        MC_ROLL_P, MC_PITCH_P, MC_YAW_P, MC_YAW_WEIGHT, MC_*RATE_MAX.
    """

    __slots__ = ("gain", "yaw_w", "rate_max")

    def __init__(self, params: InnerLoopParams):
        self.yaw_w = _clamp(params.mc_yaw_weight, 0.0, 1.0)
        kp = params.att_p
        # PX4 compensates the yaw weight's rescaling of the output
        kz = kp[2] / self.yaw_w if self.yaw_w > 1e-4 else kp[2]
        self.gain: Vec3 = (kp[0], kp[1], kz)
        self.rate_max: Vec3 = params.rate_max_rad_s

    def update(self, q: Quat, q_sp: Quat, yaw_rate_ff: float = math.nan) -> Vec3:
        """Body-rate setpoint [rad/s] (body frame of ``q``).

        Parameters
        ----------
        q, q_sp : Quat
            Estimated and desired attitude (w, x, y, z), body -> world, unit.
        yaw_rate_ff : float
            Yaw-rate feed-forward [rad/s] about the world z axis; NaN = none (PX4's
            ``yaw_sp_move_rate``).
        """
        e_z = dcm_z(q)
        e_z_d = dcm_z(q_sp)
        qd_red = quat_between(e_z, e_z_d)
        if abs(qd_red[1]) > 1.0 - 1e-5 or abs(qd_red[2]) > 1.0 - 1e-5:
            qd_red = q_sp  # 180 deg tilt error: full attitude at once
        else:
            qd_red = quat_mul(qd_red, q)  # reduced setpoint: current heading, desired tilt
        q_mix = canonical(quat_mul(quat_conj(qd_red), q_sp))
        w = self.yaw_w
        a = w * math.acos(_clamp(q_mix[0], -1.0, 1.0))
        b = w * math.asin(_clamp(q_mix[3], -1.0, 1.0))
        qd = quat_mul(qd_red, (math.cos(a), 0.0, 0.0, math.sin(b)))
        qe = canonical(quat_mul(quat_conj(q), qd))
        g = self.gain
        rx = 2.0 * qe[1] * g[0]
        ry = 2.0 * qe[2] * g[1]
        rz = 2.0 * qe[3] * g[2]
        if math.isfinite(yaw_rate_ff):
            # world z in body axes: R^T e_z = third row of R
            qw, qx, qy, qz = q
            rx += 2.0 * (qx * qz - qw * qy) * yaw_rate_ff
            ry += 2.0 * (qy * qz + qw * qx) * yaw_rate_ff
            rz += (qw * qw - qx * qx - qy * qy + qz * qz) * yaw_rate_ff
        m = self.rate_max
        return (_clamp(rx, -m[0], m[0]), _clamp(ry, -m[1], m[1]), _clamp(rz, -m[2], m[2]))
