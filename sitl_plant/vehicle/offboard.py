"""SET_ATTITUDE_TARGET semantics and OFFBOARD stream gating, as PX4 v1.14 does them (pure).

``type_mask`` bits say what to IGNORE (MAVLink ATTITUDE_TARGET_TYPEMASK):
1 roll rate, 2 pitch rate, 4 yaw rate, 64 throttle, 128 attitude.

* attitude setpoint: bit 128 clear; the yaw rate (bit 4 clear) is a feed-forward.
* body-rate setpoint: bit 128 set and both roll and pitch rates used (yaw rate 0 if
  ignored).
* anything else (e.g. thrust only) is not an offboard keep-alive and is dropped, as in
  PX4's ``MavlinkReceiver::handle_message_set_attitude_target``.
* thrust is normalised [0, 1]; ignored (bit 64) or from a MAV_TYPE_GENERIC sender, the
  previous thrust is kept.

Bad input never reaches the motors: a non-finite used field, a quaternion whose norm
is not 1 within :data:`Q_NORM_TOL`, or a thrust outside [0, 1] rejects the whole
message; each rejection is counted by reason.

The quaternion rotates body FRD into NED (w, x, y, z); :func:`autopilot.frames`
converts it into the thesis attitude (FLU -> ENU) used by the inner loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from autopilot.frames import frd_to_flu, q_frd_ned_to_flu_enu
from autopilot.types import Quat, Vec3

IGNORE_ROLL_RATE = 1
IGNORE_PITCH_RATE = 2
IGNORE_YAW_RATE = 4
IGNORE_THRUST = 64
IGNORE_ATTITUDE = 128

#: accepted |‖q‖ - 1|
Q_NORM_TOL = 1e-3

#: MAV_TYPE_GENERIC
MAV_TYPE_GENERIC = 0


@dataclass(frozen=True, slots=True)
class AttitudeTarget:
    """Inner-loop setpoint in thesis frames (what OFFBOARD and the AUTO modes produce).

    Attributes
    ----------
    q_flu_to_enu : Quat | None
        Desired attitude (w, x, y, z), or None for a body-rate setpoint.
    rate_flu_rad_s : Vec3
        Body-rate setpoint [rad/s] FLU (rate mode) or yaw-rate feed-forward (attitude
        mode, only the z component).
    thrust_norm : float
        Collective thrust, normalised [0, 1] (motor throttle units).
    """

    q_flu_to_enu: Quat | None
    rate_flu_rad_s: Vec3
    thrust_norm: float


@dataclass(frozen=True, slots=True)
class OffboardSetpoint:
    """One accepted SET_ATTITUDE_TARGET.

    Attributes
    ----------
    t_s : float
        Sim time of arrival [s].
    target : AttitudeTarget
        The setpoint in thesis frames.
    time_boot_ms : int
        The sender's ``time_boot_ms`` (the lockstep echo of the telemetry it acted on).
    """

    t_s: float
    target: AttitudeTarget
    time_boot_ms: int


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def parse_set_attitude_target(
    t_s: float,
    time_boot_ms: int,
    type_mask: int,
    q_frd_to_ned: tuple[float, float, float, float] | list[float],
    body_rates_frd_rad_s: Vec3,
    thrust_norm: float,
    previous_thrust_norm: float,
    sender_is_generic: bool = False,
) -> tuple[OffboardSetpoint | None, str]:
    """Validate one SET_ATTITUDE_TARGET; returns (setpoint or None, reason).

    ``reason`` is "ok", or the counter name of why the message was dropped:
    "not_keepalive" (thrust-only or partial rates), "nonfinite", "bad_quaternion",
    "thrust_range".
    """
    use_att = not (type_mask & IGNORE_ATTITUDE)
    use_roll = not (type_mask & IGNORE_ROLL_RATE)
    use_pitch = not (type_mask & IGNORE_PITCH_RATE)
    use_yaw = not (type_mask & IGNORE_YAW_RATE)
    use_thrust = not (type_mask & IGNORE_THRUST) and not sender_is_generic
    rates_mode = not use_att and use_roll and use_pitch
    if not use_att and not rates_mode:
        return None, "not_keepalive"
    p, q, r = (float(x) for x in body_rates_frd_rad_s)
    thrust = float(thrust_norm)
    if use_thrust:
        if not math.isfinite(thrust):
            return None, "nonfinite"
        if not 0.0 <= thrust <= 1.0:
            return None, "thrust_range"
    else:
        thrust = previous_thrust_norm
    yaw_rate = r if use_yaw else 0.0
    if use_yaw and not _finite(r):
        return None, "nonfinite"
    if use_att:
        qq = tuple(float(x) for x in q_frd_to_ned)
        if len(qq) != 4 or not _finite(*qq):
            return None, "nonfinite"
        n = math.sqrt(sum(x * x for x in qq))
        if abs(n - 1.0) > Q_NORM_TOL:
            return None, "bad_quaternion"
        q_enu = q_frd_ned_to_flu_enu(qq)  # type: ignore[arg-type]
        target = AttitudeTarget(q_enu, frd_to_flu((0.0, 0.0, yaw_rate)), thrust)
    else:
        if not _finite(p, q):
            return None, "nonfinite"
        target = AttitudeTarget(None, frd_to_flu((p, q, yaw_rate)), thrust)
    return OffboardSetpoint(t_s, target, int(time_boot_ms)), "ok"


@dataclass(slots=True)
class OffboardMonitor:
    """Tracks the keep-alive stream and decides freshness (sim time).

    ``stream_ok``: at least two setpoints, the newest younger than COM_OF_LOSS_T and the
    last interval <= 0.5 s (the ">= 2 Hz" rule of PX4's documentation).
    ``fresh``: the newest setpoint is younger than COM_OF_LOSS_T (loss detection).
    """

    last: OffboardSetpoint | None = None
    prev_t_s: float | None = None
    counts: dict[str, int] = field(default_factory=dict)

    def count(self, reason: str) -> None:
        """Increment the counter ``reason``."""
        self.counts[reason] = self.counts.get(reason, 0) + 1

    def accept(self, sp: OffboardSetpoint) -> None:
        """Record an accepted setpoint."""
        if self.last is not None:
            self.prev_t_s = self.last.t_s
        self.last = sp
        self.count("accepted")

    def fresh(self, t_s: float, loss_timeout_s: float) -> bool:
        """Newest setpoint younger than ``loss_timeout_s`` [s]."""
        return self.last is not None and t_s - self.last.t_s <= loss_timeout_s

    def stream_ok(self, t_s: float, loss_timeout_s: float) -> bool:
        """PX4's entry condition: >= 2 Hz and fresh."""
        return (
            self.fresh(t_s, loss_timeout_s)
            and self.prev_t_s is not None
            and self.last is not None
            and self.last.t_s - self.prev_t_s <= 0.5
        )

    @property
    def thrust_norm(self) -> float:
        """Last accepted thrust [0..1] (0 before any setpoint)."""
        return self.last.target.thrust_norm if self.last is not None else 0.0
