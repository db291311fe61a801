"""MANUAL_CONTROL in POSCTL (pure): sticks -> PX4-style position-mode setpoint.

MANUAL_CONTROL (#69) as PX4 reads a MAVLink joystick (COM_RC_IN_MODE 1): ``x`` pitch
(forward +), ``y`` roll (right +), ``r`` yaw (clockwise +) in [-1000, 1000]; ``z`` throttle
in [0, 1000] (500 = centre). In POSCTL:

* horizontal: sticks outside the dead zone (MPC_HOLD_DZ, 0.1) command a velocity
  ``stick * MPC_VEL_MANUAL`` in the heading frame; centred, the position where the sticks
  were released is held;
* vertical: throttle outside the dead zone around centre commands a climb / descent rate
  up to MPC_Z_VEL_MAX_UP / MPC_Z_VEL_MAX_DN; centred, the altitude is held;
* yaw: ``r * MPC_MAN_Y_MAX`` [deg/s] yaw rate, else the heading is held.

PX4's default MPC_POS_MODE (4) maps the sticks to an acceleration with jerk limits; we
map to a velocity limited by the position controller's acceleration limit (documented
difference in ``docs/virtual-pixhawk.md``). Sticks older than COM_RC_LOSS_T count as
absent: POSCTL then holds (the navigator's hold).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot.types import Vec3
from sitl_plant.vehicle.offboard import AttitudeTarget
from sitl_plant.vehicle.position_offboard import NAN, TrajectorySetpoint


@dataclass(frozen=True, slots=True)
class Sticks:
    """One MANUAL_CONTROL, normalised: x, y, r in [-1, 1]; throttle z in [0, 1]; t_s [s]."""

    t_s: float
    x: float
    y: float
    z: float
    r: float


def parse_manual_control(t_s: float, x: int, y: int, z: int, r: int) -> Sticks | None:
    """Normalise MANUAL_CONTROL axes (None if any is out of MAVLink's range)."""
    vals = (x, y, z, r)
    if not all(isinstance(v, int) and -1000 <= v <= 1000 for v in vals):
        return None
    return Sticks(t_s, x / 1000.0, y / 1000.0, max(0.0, z / 1000.0), r / 1000.0)


class PosctlSticks:
    """Turns :class:`Sticks` into a :class:`TrajectorySetpoint` (NED) for POSCTL."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self._hold_xy: tuple[float, float] | None = None
        self._hold_z: float | None = None

    def setpoint(
        self,
        t_s: float,
        sticks: Sticks,
        pos_ned_m: Vec3,
        yaw_ned_rad: float,
        params: dict[str, float],
    ) -> TrajectorySetpoint:
        """The setpoint for ``sticks`` at the vehicle's position and heading (NED)."""
        dz = params.get("MPC_HOLD_DZ", 0.1)
        vmax = params.get("MPC_VEL_MANUAL", 10.0)
        px, py, pz = pos_ned_m
        sx, sy = sticks.x, sticks.y
        if math.hypot(sx, sy) <= dz:
            if self._hold_xy is None:
                self._hold_xy = (px, py)
            pos_xy, vel_xy = self._hold_xy, (NAN, NAN)
        else:
            self._hold_xy = None
            c, s = math.cos(yaw_ned_rad), math.sin(yaw_ned_rad)
            vx, vy = sx * vmax, sy * vmax
            pos_xy, vel_xy = (NAN, NAN), (c * vx - s * vy, s * vx + c * vy)
        thr = (sticks.z - 0.5) * 2.0  # -1 .. 1, up positive
        if abs(thr) <= dz:
            if self._hold_z is None:
                self._hold_z = pz
            pos_z, vel_z = self._hold_z, NAN
        else:
            self._hold_z = None
            up = params.get("MPC_Z_VEL_MAX_UP", 3.0)
            dn = params.get("MPC_Z_VEL_MAX_DN", 1.5)
            pos_z, vel_z = NAN, -(thr * (up if thr > 0 else dn))
        yaw_rate = NAN
        if abs(sticks.r) > dz:
            yaw_rate = math.radians(sticks.r * params.get("MPC_MAN_Y_MAX", 150.0))
        return TrajectorySetpoint(
            t_s,
            AttitudeTarget(None, (0.0, 0.0, 0.0), 0.0),
            0,
            (pos_xy[0], pos_xy[1], pos_z),
            (vel_xy[0], vel_xy[1], vel_z),
            (NAN, NAN, NAN),
            NAN,
            yaw_rate,
        )
