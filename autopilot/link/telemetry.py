"""Telemetry -> :class:`VehicleState` with validity gates (pure; times are arguments).

Inputs are the decoded records of :mod:`autopilot.link.codec` (NED/FRD). The state the
controllers get is in thesis frames, converted only through :mod:`autopilot.frames`.

Each sample carries two times: its telemetry time ``t_boot_s`` (the vehicle clock; the
controller and the mission run in it, so lockstep SITL can run faster than real time)
and the monotonic *arrival* time ``now_s`` the runner passes in (staleness is judged on
it, because a dead link has no telemetry time).

Rejected samples never reach the controller, and **no number of repetitions makes an
implausible sample acceptable** (the limits are :class:`autopilot.supervisor.PlausibilityLimits`):
* non-finite values or a zero quaternion (:class:`BadTelemetry` from the decoder);
* a quaternion whose norm is outside 1 +- 1e-3 (rejected, never normalised);
* speed, body rate or distance from home above the physical limits;
* jumps from the last *accepted* sample beyond what the limits allow in the elapsed
  vehicle time (the allowance grows with time, so a real manoeuvre after a short gap
  is accepted, a 1e30 m position never);
* time repeating or going back by less than ``max_back_s`` (reordered datagrams:
  dropped quietly); going back further, or leaping forward by more than ``max_gap_s``,
  is a **clock fault** (``clock_fault``), which the supervisor turns into a failsafe.

An ODOMETRY estimator reset (``reset_counter`` change: the estimator itself says its
position jumped) lets the next sample through the *jump* gates (the absolute limits
still apply): that is how a real estimator reset is told from a fault.
``rejecting_since_s`` says since when every sample of some kind was rejected.
"""

from __future__ import annotations

import math

from autopilot import frames
from autopilot.link.codec import AttitudeFrd, BadTelemetry, Odometry, PositionNed
from autopilot.supervisor import (
    PlausibilityLimits,
    attitude_problem,
    clock_problem,
    position_problem,
)
from autopilot.types import VehicleState

#: the gates' limits (kept under this name for the daemon's config)
TelemetryGates = PlausibilityLimits


class TelemetryState:
    """Latest accepted position and attitude, with arrival times and an event list."""

    def __init__(self, gates: PlausibilityLimits | None = None, max_events: int = 1000):
        self.gates = gates or PlausibilityLimits()
        self.pos: PositionNed | None = None
        self.att: AttitudeFrd | None = None
        self.pos_arrival_s = -math.inf
        self.att_arrival_s = -math.inf
        self.home_ned_m: tuple[float, float, float] | None = None
        self.events: list[str] = []
        self.max_events = max_events
        self._reset_counter: int | None = None
        self._reset_pending = False
        self.rejected = 0  # implausible samples (not counting quiet duplicates)
        self.duplicates = 0
        self.estimator_resets = 0
        self.clock_fault = ""
        self._rejecting = {"position": None, "attitude": None}  # first rejection since accept
        self.odom_t_s = -math.inf  # time of the last ODOMETRY (a complete frame by itself)

    # ---- inputs
    def _clock(self, kind: str, prev_t: float | None, t: float, now_s: float) -> bool:
        """True if the sample's time is acceptable (else it was dropped and noted)."""
        if prev_t is None:
            return True
        reason, fault = clock_problem(self.gates, prev_t, t)
        if not reason:
            return True
        if fault:
            if not self.clock_fault:
                self.clock_fault = reason
                self._note(f"clock fault: {reason}")
            self._reject(kind, now_s, None)
        else:
            self.duplicates += 1
        return False

    def on_position(self, s: PositionNed, now_s: float, reset: bool = False) -> bool:
        """Offer a position sample that arrived at monotonic ``now_s`` [s]; True if accepted."""
        prev = self.pos
        if not self._clock("position", prev.t_boot_s if prev else None, s.t_boot_s, now_s):
            return False
        ref = None if (prev is None or reset) else (prev.t_boot_s, prev.pos_ned_m, prev.vel_ned_m_s)
        why = position_problem(
            self.gates, s.pos_ned_m, s.vel_ned_m_s, self.home_ned_m, ref, s.t_boot_s
        )
        if why:
            self._reject("position", now_s, why)
            return False
        self._rejecting["position"] = None
        if self.home_ned_m is None:
            self.home_ned_m = s.pos_ned_m
        self.pos = s
        self.pos_arrival_s = now_s
        return True

    def on_attitude(self, s: AttitudeFrd, now_s: float, reset: bool = False) -> bool:
        """Offer an attitude sample that arrived at ``now_s`` [s]; True if accepted."""
        prev = self.att
        if not self._clock("attitude", prev.t_boot_s if prev else None, s.t_boot_s, now_s):
            return False
        ref = None if (prev is None or reset) else (prev.t_boot_s, prev.q_frd_to_ned)
        why = attitude_problem(self.gates, s.q_frd_to_ned, s.rate_frd_rad_s, ref, s.t_boot_s)
        if why:
            self._reject("attitude", now_s, why)
            return False
        self._rejecting["attitude"] = None
        q = frames.quat_normalize(s.q_frd_to_ned)  # |q| within 1 +- tol: round-off only
        self.att = AttitudeFrd(s.t_boot_s, q, s.rate_frd_rad_s)
        self.att_arrival_s = now_s
        return True

    def on_bad(self, b: BadTelemetry, now_s: float) -> None:
        """A sample the decoder could not use at all (non-finite, zero quaternion)."""
        kind = "attitude" if b.msg_type == "ATTITUDE_QUATERNION" else "position"
        self._reject(kind, now_s, f"{b.msg_type}: {b.reason}")
        if b.msg_type == "ODOMETRY":
            self._reject("attitude", now_s, None)

    def _reject(self, kind: str, now_s: float, reason: str | None) -> None:
        if self._rejecting[kind] is None:
            self._rejecting[kind] = now_s
        if reason is not None:
            self.rejected += 1
            if self.rejected <= 20 or self.rejected % 100 == 0:  # bounded event rate
                self._note(f"rejected ({self.rejected}): {reason}")

    def _note(self, text: str) -> None:
        if len(self.events) < self.max_events:
            self.events.append(text)

    def on_odometry(self, s: Odometry, now_s: float) -> bool:
        """Offer an ODOMETRY sample (pose + twist); an estimator reset opens the jump gates."""
        reset = self._reset_counter is not None and s.reset_counter != self._reset_counter
        if reset:
            self.estimator_resets += 1
            self._note(f"estimator reset (counter {s.reset_counter}): jump gates re-anchored")
        self._reset_counter = s.reset_counter
        self.odom_t_s = s.t_boot_s
        ok_p = True
        if self.pos is None or s.t_boot_s != self.pos.t_boot_s:
            ok_p = self.on_position(
                PositionNed(s.t_boot_s, s.pos_ned_m, s.vel_ned_m_s), now_s, reset
            )
        ok_a = True
        if self.att is None or s.t_boot_s != self.att.t_boot_s:
            ok_a = self.on_attitude(
                AttitudeFrd(s.t_boot_s, s.q_frd_to_ned, s.rate_frd_rad_s), now_s, reset
            )
        return ok_p and ok_a

    def reanchor(self) -> None:
        """Forget the history (before a flight, after a clock fault): next samples start anew."""
        self.pos = self.att = None
        self.pos_arrival_s = self.att_arrival_s = -math.inf
        self.clock_fault = ""
        self._rejecting = {"position": None, "attitude": None}
        self.home_ned_m = None

    # ---- outputs
    @property
    def rejecting_since_s(self) -> float | None:
        """Monotonic time since when every sample of some kind was rejected (None: not)."""
        v = [t for t in self._rejecting.values() if t is not None]
        return min(v) if v else None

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
        """Events since the last call (rejections, resets, clock faults)."""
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

    ``frames_synced`` counts the complete lockstep frames acted on, ``frames_late`` the
    frames acted on without their late second half (machine-speed dependent).
    """

    def __init__(self, grace_s: float = 0.004, desync_after: int = 3):
        self.grace_s = grace_s
        self.desync_after = desync_after
        self._late = 0
        self.synced = False
        self.frames_synced = 0
        self.frames_late = 0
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
            # the gates were re-anchored (before a flight) on a clock that went back
            self.last_acted_t = -math.inf
        if newest <= self.last_acted_t:
            return False
        if tp == ta:
            if tp != tel.odom_t_s:  # separate messages sharing one time: a lockstep frame
                self.synced = True
                self.frames_synced += 1
            return self._act(newest)
        if self.synced:
            if self._pending_since is None:
                self._pending_since = now_s
            if now_s - self._pending_since >= self.grace_s:
                # the second half is late: act on what we have; only several late frames
                # in a row mean the stream is not frame-synchronous after all (one late
                # datagram on a loaded machine does not)
                self._late += 1
                self.frames_late += 1
                if self._late >= self.desync_after:
                    self.synced = False
                return self._act(newest, late=True)
            return False
        if new_att:
            return self._act(newest)
        return False

    def pending_deadline(self) -> float | None:
        """Monotonic time by which :meth:`should_act` must be polled again, if waiting."""
        if self._pending_since is None:
            return None
        return self._pending_since + self.grace_s

    def _act(self, t: float, late: bool = False) -> bool:
        self.last_acted_t = t
        self._pending_since = None
        if not late:
            self._late = 0
        return True
