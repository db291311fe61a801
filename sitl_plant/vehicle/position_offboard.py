"""Position / velocity / acceleration OFFBOARD: SET_POSITION_TARGET_LOCAL_NED and
SET_POSITION_TARGET_GLOBAL_INT as PX4 v1.14 reads them, and the controller that flies them
(pure: no sockets, no clock).

PX4's rules (``MavlinkReceiver::handle_message_set_position_target_*``):

* ``type_mask`` bits IGNORE (POSITION_TARGET_TYPEMASK): 1/2/4 x/y/z, 8/16/32 vx/vy/vz,
  64/128/256 ax/ay/az, 512 force, 1024 yaw, 2048 yaw rate. An ignored axis is NaN
  (uncontrolled), per axis.
* LOCAL_NED: frames MAV_FRAME_LOCAL_NED (1) and MAV_FRAME_BODY_NED (8) only; in BODY_NED
  the velocity (used only if none of vx/vy/vz is ignored) and the acceleration are rotated
  by the current yaw / attitude and the position is ignored. Another frame is dropped with
  STATUSTEXT "SET_POSITION_TARGET_LOCAL_NED coordinate frame N unsupported".
* GLOBAL_INT: the position is used only if x, y and z are all used, in frames GLOBAL_INT
  (5, altitude AMSL) or GLOBAL_RELATIVE_ALT_INT (6, above home); another frame is dropped
  with STATUSTEXT "SET_POSITION_TARGET_GLOBAL_INT invalid coordinate frame N".
* A used acceleration with the force bit is dropped ("... force not supported"). A message
  with no used position, velocity or acceleration is not a keep-alive
  ("SET_POSITION_TARGET_LOCAL_NED invalid").

Every accepted message is an OFFBOARD keep-alive, like SET_ATTITUDE_TARGET. A non-finite
used field is rejected (PX4 would propagate it; we never fly one).

:class:`TrajectoryControl` flies a :class:`TrajectorySetpoint` the way PX4's
``PositionControl`` does: position P (+ velocity feed-forward) -> velocity PID
(+ acceleration feed-forward) -> thrust vector scaled by MPC_THR_HOVER -> attitude; an axis
without position uses its velocity, one without both its acceleration. Yaw: the yaw
setpoint, else the integrated yaw rate, else the heading held since OFFBOARD began.
Gains: :class:`sitl_plant.vehicle.position.PositionGains` (PX4's defaults).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot.frames import (
    geodetic_to_ned,
    ned_to_enu,
    quat_from_euler_zyx,
    wrap_pi,
    yaw_enu_to_ned,
    yaw_ned_to_enu,
)
from autopilot.types import Vec3, VehicleState
from sitl_plant.vehicle.offboard import AttitudeTarget
from sitl_plant.vehicle.position import G, GeoOrigin, PositionGains

NAN = math.nan
NAN3 = (NAN, NAN, NAN)

X_IGNORE, Y_IGNORE, Z_IGNORE = 1, 2, 4
VX_IGNORE, VY_IGNORE, VZ_IGNORE = 8, 16, 32
AX_IGNORE, AY_IGNORE, AZ_IGNORE = 64, 128, 256
FORCE_SET = 512
YAW_IGNORE = 1024
YAW_RATE_IGNORE = 2048

FRAME_LOCAL_NED = 1
FRAME_BODY_NED = 8
FRAME_GLOBAL_INT = 5
FRAME_GLOBAL_RELATIVE_ALT_INT = 6


@dataclass(frozen=True, slots=True)
class TrajectorySetpoint:
    """One accepted position-target message (PX4's ``trajectory_setpoint``), NED.

    Attributes
    ----------
    t_s : sim time of arrival [s].
    target : the attitude target last computed for it (thrust continuity for a following
        SET_ATTITUDE_TARGET that ignores the thrust); placeholder at arrival.
    time_boot_ms : the sender's ``time_boot_ms``.
    pos_ned_m, vel_ned_m_s, acc_ned_m_s2 : per axis, NaN = uncontrolled.
    yaw_ned_rad, yaw_rate_ned_rad_s : NaN = not given.
    """

    t_s: float
    target: AttitudeTarget
    time_boot_ms: int
    pos_ned_m: Vec3 = NAN3
    vel_ned_m_s: Vec3 = NAN3
    acc_ned_m_s2: Vec3 = NAN3
    yaw_ned_rad: float = NAN
    yaw_rate_ned_rad_s: float = NAN


def _pick(mask: int, bits: tuple[int, int, int], vals) -> Vec3:
    return tuple(NAN if mask & b else float(v) for b, v in zip(bits, vals, strict=True))  # type: ignore[return-value]


def _used(v: Vec3) -> bool:
    return not all(math.isnan(x) for x in v)


def _finish(
    t_s: float,
    time_boot_ms: int,
    type_mask: int,
    pos: Vec3,
    vel: Vec3,
    acc: Vec3,
    yaw: float,
    yaw_rate: float,
    previous_thrust_norm: float,
    name: str,
) -> tuple[TrajectorySetpoint | None, str, str | None]:
    yaw_sp = NAN if type_mask & YAW_IGNORE else float(yaw)
    rate_sp = NAN if type_mask & YAW_RATE_IGNORE else float(yaw_rate)
    if _used(acc) and type_mask & FORCE_SET:
        return None, "force", f"{name} force not supported"
    if not (_used(pos) or _used(vel) or _used(acc)):
        return None, "not_keepalive", f"{name} invalid"
    for v in (*pos, *vel, *acc, yaw_sp, rate_sp):
        if math.isinf(v):
            return None, "nonfinite", None
    used_vals = [v for v in (*pos, *vel, *acc) if not math.isnan(v)]
    if not all(math.isfinite(v) for v in used_vals):
        return None, "nonfinite", None
    placeholder = AttitudeTarget(None, (0.0, 0.0, 0.0), previous_thrust_norm)
    sp = TrajectorySetpoint(t_s, placeholder, int(time_boot_ms), pos, vel, acc, yaw_sp, rate_sp)
    return sp, "ok", None


def parse_set_position_target_local_ned(
    t_s: float,
    time_boot_ms: int,
    frame: int,
    type_mask: int,
    pos: Vec3,
    vel: Vec3,
    acc: Vec3,
    yaw: float,
    yaw_rate: float,
    yaw_ned_now_rad: float,
    previous_thrust_norm: float = 0.0,
) -> tuple[TrajectorySetpoint | None, str, str | None]:
    """Validate one SET_POSITION_TARGET_LOCAL_NED (PX4's rules, see module docstring).

    Returns (setpoint or None, reason counter, STATUSTEXT PX4 sends or None).
    """
    name = "SET_POSITION_TARGET_LOCAL_NED"
    m = int(type_mask)
    if frame == FRAME_LOCAL_NED:
        p = _pick(m, (X_IGNORE, Y_IGNORE, Z_IGNORE), pos)
        v = _pick(m, (VX_IGNORE, VY_IGNORE, VZ_IGNORE), vel)
        a = _pick(m, (AX_IGNORE, AY_IGNORE, AZ_IGNORE), acc)
    elif frame == FRAME_BODY_NED:
        c, s = math.cos(yaw_ned_now_rad), math.sin(yaw_ned_now_rad)
        p = NAN3
        if m & (VX_IGNORE | VY_IGNORE | VZ_IGNORE):
            v = NAN3
        else:
            bx, by, bz = (float(x) for x in vel)
            v = (c * bx - s * by, s * bx + c * by, bz)
        if m & (AX_IGNORE | AY_IGNORE | AZ_IGNORE):
            a = NAN3
        else:  # PX4 rotates by the full attitude; level flight: by the yaw
            bx, by, bz = (float(x) for x in acc)
            a = (c * bx - s * by, s * bx + c * by, bz)
    else:
        return None, "frame", f"{name} coordinate frame {int(frame)} unsupported"
    return _finish(t_s, time_boot_ms, m, p, v, a, yaw, yaw_rate, previous_thrust_norm, name)


def parse_set_position_target_global_int(
    t_s: float,
    time_boot_ms: int,
    frame: int,
    type_mask: int,
    lat_int: int,
    lon_int: int,
    alt_m: float,
    vel: Vec3,
    acc: Vec3,
    yaw: float,
    yaw_rate: float,
    origin: GeoOrigin,
    home_alt_amsl_m: float | None,
    previous_thrust_norm: float = 0.0,
) -> tuple[TrajectorySetpoint | None, str, str | None]:
    """Validate one SET_POSITION_TARGET_GLOBAL_INT (PX4's rules, see module docstring).

    ``origin``: the local frame's origin; ``home_alt_amsl_m``: home altitude (None: no
    home yet, relative altitudes are dropped as PX4 does).
    """
    name = "SET_POSITION_TARGET_GLOBAL_INT"
    m = int(type_mask)
    p: Vec3 = NAN3
    if not m & (X_IGNORE | Y_IGNORE | Z_IGNORE):
        if frame == FRAME_GLOBAL_INT:
            alt_amsl = float(alt_m)
        elif frame == FRAME_GLOBAL_RELATIVE_ALT_INT:
            if home_alt_amsl_m is None:
                return None, "no_home", None
            alt_amsl = home_alt_amsl_m + float(alt_m)
        else:
            return None, "frame", f"{name} invalid coordinate frame {int(frame)}"
        lat, lon = int(lat_int) * 1e-7, int(lon_int) * 1e-7
        if not (math.isfinite(alt_amsl) and abs(lat) <= 90.0 and abs(lon) <= 180.0):
            return None, "nonfinite", None
        p = geodetic_to_ned(lat, lon, alt_amsl, origin.lat_deg, origin.lon_deg, origin.alt_m)
    v = _pick(m, (VX_IGNORE, VY_IGNORE, VZ_IGNORE), vel)
    a = _pick(m, (AX_IGNORE, AY_IGNORE, AZ_IGNORE), acc)
    return _finish(t_s, time_boot_ms, m, p, v, a, yaw, yaw_rate, previous_thrust_norm, name)


def _clamp(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else (hi if v > hi else v)


class TrajectoryControl:
    """Fly a :class:`TrajectorySetpoint` (see module docstring); ENU inside, thesis yaw."""

    def __init__(self, gains: PositionGains | None = None):
        self.gains = gains or PositionGains()
        self.reset()

    def reset(self) -> None:
        """Forget integrators and the held heading (on entering OFFBOARD)."""
        self._i = [0.0, 0.0, 0.0]
        self._prev_t: float | None = None
        self._yaw_hold: float | None = None

    def update(
        self,
        t_s: float,
        state: VehicleState,
        sp: TrajectorySetpoint,
        hover_thrust: float,
        params: dict[str, float],
    ) -> AttitudeTarget:
        """Attitude target at ``t_s`` [s]; ``hover_thrust`` in [0, 1]; PX4's MPC_* limits."""
        g = self.gains
        dt = 0.004 if self._prev_t is None else _clamp(t_s - self._prev_t, 0.0, 0.05)
        self._prev_t = t_s
        pos_sp = ned_to_enu(sp.pos_ned_m)
        vel_ff = ned_to_enu(sp.vel_ned_m_s)
        acc_ff = ned_to_enu(sp.acc_ned_m_s2)
        kp = (g.pos_p_xy, g.pos_p_xy, g.pos_p_z)
        vel_sp = [NAN, NAN, NAN]
        for k in range(3):
            ff = vel_ff[k]
            if not math.isnan(pos_sp[k]):
                vel_sp[k] = kp[k] * (pos_sp[k] - state.pos_enu_m[k]) + (
                    0.0 if math.isnan(ff) else ff
                )
            elif not math.isnan(ff):
                vel_sp[k] = ff
        # PX4's limits: MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP / _DN
        xy_max = params.get("MPC_XY_VEL_MAX", 12.0)
        if not (math.isnan(vel_sp[0]) or math.isnan(vel_sp[1])):
            n = math.hypot(vel_sp[0], vel_sp[1])
            if n > xy_max > 0.0:
                vel_sp[0] *= xy_max / n
                vel_sp[1] *= xy_max / n
        if not math.isnan(vel_sp[2]):
            vel_sp[2] = _clamp(
                vel_sp[2], -params.get("MPC_Z_VEL_MAX_DN", 1.5), params.get("MPC_Z_VEL_MAX_UP", 3.0)
            )
        vi = (g.vel_i_xy, g.vel_i_xy, g.vel_i_z)
        vp = (g.vel_p_xy, g.vel_p_xy, g.vel_p_z)
        acc = [0.0, 0.0, 0.0]
        errs = [0.0, 0.0, 0.0]
        for k in range(3):
            ff = 0.0 if math.isnan(acc_ff[k]) else acc_ff[k]
            if math.isnan(vel_sp[k]):
                acc[k] = ff
                continue
            errs[k] = vel_sp[k] - state.vel_enu_m_s[k]
            acc[k] = vp[k] * errs[k] + self._i[k] + ff
        ax, ay, az = acc
        na = math.hypot(ax, ay)
        if na > g.acc_xy_max:
            ax *= g.acc_xy_max / na
            ay *= g.acc_xy_max / na
        tz = max(0.1 * G, az + G)
        lim = tz * math.tan(math.radians(g.tilt_max_deg))
        txy = math.hypot(ax, ay)
        if txy > lim:
            ax *= lim / txy
            ay *= lim / txy
        thrust = hover_thrust * math.sqrt(ax * ax + ay * ay + tz * tz) / G
        if dt > 0 and 0.0 < thrust < 1.0:
            for k in range(3):
                bound = 0.9 * G if k == 2 else 3.0
                self._i[k] = _clamp(self._i[k] + vi[k] * errs[k] * dt, -bound, bound)
        thrust = _clamp(thrust, 0.0, 1.0)
        psi = self._yaw(state, sp, dt)
        c, s = math.cos(psi), math.sin(psi)
        fx = c * ax + s * ay
        fy = -s * ax + c * ay
        theta = math.atan2(fx, tz)
        phi = math.atan2(-fy, math.hypot(fx, tz))
        rate_ff = 0.0 if math.isnan(sp.yaw_rate_ned_rad_s) else -sp.yaw_rate_ned_rad_s
        return AttitudeTarget(quat_from_euler_zyx(phi, theta, psi), (0.0, 0.0, rate_ff), thrust)

    def _yaw(self, state: VehicleState, sp: TrajectorySetpoint, dt: float) -> float:
        """Heading psi [rad] (thesis: ENU, 0 = east, CCW)."""
        if self._yaw_hold is None:
            self._yaw_hold = state.euler_rad[2]
        if math.isfinite(sp.yaw_ned_rad):
            self._yaw_hold = yaw_ned_to_enu(sp.yaw_ned_rad)
        elif math.isfinite(sp.yaw_rate_ned_rad_s):
            yaw_ned = yaw_enu_to_ned(self._yaw_hold) + sp.yaw_rate_ned_rad_s * dt
            self._yaw_hold = yaw_ned_to_enu(wrap_pi(yaw_ned))
        return self._yaw_hold
