"""Telemetry -> :class:`VehicleState` with validity gates (pure; times are arguments).

Inputs are the decoded records of :mod:`autopilot.link.codec` (NED/FRD). The state the
controllers get is in thesis frames, converted only through :mod:`autopilot.frames`.

Each sample carries two times: its telemetry time ``t_boot_s`` (the vehicle clock; the
controller and the mission run in it, so lockstep SITL can run faster than real time)
and the monotonic *arrival* time ``now_s`` the runner passes in (staleness is judged on
it, because a dead link has no telemetry time).

Rejected samples (never reach the controller):
* non-finite values (already refused by the decoder);
* time going backwards or repeating;
* jumps: position moving faster than ``max_speed_m_s`` (+ ``jump_margin_m``), velocity
  changing faster than ``max_acc_m_s2``, attitude turning faster than
  ``max_rate_rad_s``, between consecutive accepted samples. An ODOMETRY estimator
  reset (``reset_counter`` change) or ``reanchor_after`` consecutive rejections
  re-anchors the gate on the new data (reported as an event).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot import frames
from autopilot.link.codec import AttitudeFrd, Odometry, PositionNed
from autopilot.types import VehicleState


@dataclass(frozen=True, slots=True)
class TelemetryGates:
    """Plausibility limits for incoming telemetry.

    Attributes
    ----------
    max_speed_m_s : float
        Largest believable speed [m/s] between two position samples.
    jump_margin_m : float
        Extra position allowance [m] on top of speed * dt.
    max_acc_m_s2 : float
        Largest believable velocity change rate [m/s^2].
    vel_margin_m_s : float
        Extra velocity allowance [m/s].
    max_rate_rad_s : float
        Largest believable attitude change rate [rad/s].
    att_margin_rad : float
        Extra attitude allowance [rad].
    reanchor_after : int
        Consecutive rejections after which the gate accepts the new data.
    """

    max_speed_m_s: float = 20.0
    jump_margin_m: float = 0.5
    max_acc_m_s2: float = 40.0
    vel_margin_m_s: float = 1.0
    max_rate_rad_s: float = 20.0
    att_margin_rad: float = 0.3
    reanchor_after: int = 5


def _dist(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    return math.sqrt(sum((x - y) * (x - y) for x, y in zip(a, b, strict=True)))


def _quat_angle(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    d = abs(sum(x * y for x, y in zip(a, b, strict=True)))
    return 2.0 * math.acos(min(1.0, d))


class TelemetryState:
    """Latest accepted position and attitude, with arrival times and an event list."""

    def __init__(self, gates: TelemetryGates | None = None):
        self.gates = gates or TelemetryGates()
        self.pos: PositionNed | None = None
        self.att: AttitudeFrd | None = None
        self.pos_arrival_s = -math.inf
        self.att_arrival_s = -math.inf
        self.events: list[str] = []
        self._rejects = {"position": 0, "attitude": 0}  # consecutive rejections per kind
        self._reset_counter: int | None = None
        self.rejected = 0
        self.odom_t_s = -math.inf  # time of the last ODOMETRY (a complete frame by itself)

    # ---- inputs
    def on_position(self, s: PositionNed, now_s: float, force: bool = False) -> bool:
        """Offer a position sample that arrived at monotonic ``now_s`` [s]; True if accepted."""
        g = self.gates
        prev = self.pos
        if prev is not None and not force:
            dt = s.t_boot_s - prev.t_boot_s
            reason = ""
            if dt <= 0.0:
                reason = f"position time not increasing ({prev.t_boot_s:.3f} -> {s.t_boot_s:.3f})"
            elif _dist(s.pos_ned_m, prev.pos_ned_m) > g.max_speed_m_s * dt + g.jump_margin_m:
                reason = f"position jump {_dist(s.pos_ned_m, prev.pos_ned_m):.2f} m in {dt:.3f} s"
            elif _dist(s.vel_ned_m_s, prev.vel_ned_m_s) > g.max_acc_m_s2 * dt + g.vel_margin_m_s:
                reason = f"velocity jump {_dist(s.vel_ned_m_s, prev.vel_ned_m_s):.2f} m/s"
            if reason and self._drop("position", reason, dt):
                return False
        self._rejects["position"] = 0
        self.pos = s
        self.pos_arrival_s = now_s
        return True

    def on_attitude(self, s: AttitudeFrd, now_s: float, force: bool = False) -> bool:
        """Offer an attitude sample that arrived at ``now_s`` [s]; True if accepted."""
        g = self.gates
        prev = self.att
        if prev is not None and not force:
            dt = s.t_boot_s - prev.t_boot_s
            reason = ""
            if dt <= 0.0:
                reason = f"attitude time not increasing ({prev.t_boot_s:.3f} -> {s.t_boot_s:.3f})"
            else:
                ang = _quat_angle(s.q_frd_to_ned, prev.q_frd_to_ned)
                if ang > g.max_rate_rad_s * dt + g.att_margin_rad:
                    reason = f"attitude jump {math.degrees(ang):.1f} deg in {dt:.3f} s"
            if reason and self._drop("attitude", reason, dt):
                return False
        self._rejects["attitude"] = 0
        self.att = s
        self.att_arrival_s = now_s
        return True

    def _drop(self, kind: str, reason: str, dt: float) -> bool:
        """A sample of ``kind`` failed a gate: True to drop it, False to re-anchor on it."""
        if -1.0 < dt <= 0.0:
            return True  # duplicate / reordered datagram: drop quietly
        self._rejects[kind] += 1
        self.rejected += 1
        if self._rejects[kind] < self.gates.reanchor_after:
            self.events.append("rejected: " + reason)
            return True
        self.events.append(f"re-anchored {kind} after {self._rejects[kind]} rejections")
        return False

    def on_odometry(self, s: Odometry, now_s: float) -> bool:
        """Offer an ODOMETRY sample (pose + twist); an estimator reset re-anchors the gates."""
        reset = self._reset_counter is not None and s.reset_counter != self._reset_counter
        if reset:
            self.events.append(f"estimator reset (counter {s.reset_counter}): re-anchored")
        self._reset_counter = s.reset_counter
        self.odom_t_s = s.t_boot_s
        ok_p = True
        if self.pos is None or s.t_boot_s > self.pos.t_boot_s:
            ok_p = self.on_position(
                PositionNed(s.t_boot_s, s.pos_ned_m, s.vel_ned_m_s), now_s, reset
            )
        ok_a = True
        if self.att is None or s.t_boot_s > self.att.t_boot_s:
            ok_a = self.on_attitude(
                AttitudeFrd(s.t_boot_s, s.q_frd_to_ned, s.rate_frd_rad_s), now_s, reset
            )
        return ok_p and ok_a

    # ---- outputs
    @property
    def ready(self) -> bool:
        """True once both a position and an attitude have been accepted."""
        return self.pos is not None and self.att is not None

    def age_s(self, now_s: float) -> float:
        """Staleness [s]: time since the older of position / attitude arrived (inf if none),
        or, if larger, how far the older one lags the newer in telemetry time (a vehicle
        that keeps sending attitude but no longer position is stale too)."""
        if self.pos is None or self.att is None:
            return math.inf
        arrival = now_s - min(self.pos_arrival_s, self.att_arrival_s)
        return max(arrival, abs(self.pos.t_boot_s - self.att.t_boot_s))

    @property
    def t_boot_s(self) -> float:
        """Telemetry time [s] of the newest accepted sample (-inf before any)."""
        tp = self.pos.t_boot_s if self.pos else -math.inf
        ta = self.att.t_boot_s if self.att else -math.inf
        return max(tp, ta)

    def take_events(self) -> list[str]:
        """Events since the last call (rejections, re-anchors)."""
        ev, self.events = self.events, []
        return ev

    def vehicle_state(self) -> VehicleState | None:
        """The latest state in thesis frames (ENU / FLU), or None until ready."""
        if self.pos is None or self.att is None:
            return None
        q_enu = frames.q_frd_ned_to_flu_enu(self.att.q_frd_to_ned)
        return VehicleState(
            t_s=self.t_boot_s,
            pos_enu_m=frames.ned_to_enu(self.pos.pos_ned_m),
            vel_enu_m_s=frames.ned_to_enu(self.pos.vel_ned_m_s),
            q_flu_to_enu=q_enu,
            rate_flu_rad_s=frames.frd_to_flu(self.att.rate_frd_rad_s),
            euler_rad=frames.euler_zyx_from_quat(q_enu),
        )


class FrameTrigger:
    """Decides when a fresh telemetry frame is complete enough to act on (pure).

    A lockstep vehicle sends position and attitude of one step with the *same*
    timestamp and waits for the answer; real PX4 streams them at unrelated rates.
    The trigger learns which case it is in: once it has seen equal timestamps (from
    separate messages; one ODOMETRY is complete by itself and proves nothing) it is
    ``synced`` and acts on each complete frame (waiting at most ``grace_s`` for the
    second half); otherwise it acts on each new attitude sample.
    """

    def __init__(self, grace_s: float = 0.004):
        self.grace_s = grace_s
        self.synced = False
        self.last_acted_t = -math.inf
        self._pending_since: float | None = None

    def should_act(self, tel: TelemetryState, now_s: float, new_att: bool) -> bool:
        """Call after each accepted sample (and on timeouts); True means compute now."""
        if not tel.ready:
            return False
        assert tel.pos is not None and tel.att is not None
        tp, ta = tel.pos.t_boot_s, tel.att.t_boot_s
        newest = max(tp, ta)
        if newest < self.last_acted_t - 1.0:
            # the gates re-anchored on a vehicle clock that went back: follow it (the
            # runner sees the time jump and decides what to do)
            self.last_acted_t = -math.inf
        if newest <= self.last_acted_t:
            return False
        if tp == ta:
            if tp != tel.odom_t_s:  # separate messages sharing one time: a lockstep frame
                self.synced = True
            return self._act(newest)
        if self.synced:
            if self._pending_since is None:
                self._pending_since = now_s
            if now_s - self._pending_since >= self.grace_s:
                self.synced = False  # the stream is not frame-synchronous after all
                return self._act(newest)
            return False
        if new_att:
            return self._act(newest)
        return False

    def pending_deadline(self) -> float | None:
        """Monotonic time by which :meth:`should_act` must be polled again, if waiting."""
        if self._pending_since is None:
            return None
        return self._pending_since + self.grace_s

    def _act(self, t: float) -> bool:
        self.last_acted_t = t
        self._pending_since = None
        return True
