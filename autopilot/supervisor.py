"""The daemon's safety supervisor: every flight-safety check in one pure module.

No clocks, sockets or logging: times are arguments. The daemon builds an
:class:`Observation` once per loop iteration and calls :meth:`Supervisor.update`; the
returned :class:`Decision` says whether to keep flying, hold level at hover thrust, or
hand the vehicle back (LOITER / LAND) with an exit code. The checks, in priority order:

(none once handed back for the landing: PX4 flies the descent)
1. link: sends failing for longer than ``send_fail_abort_s`` (serial cable pulled);
2. stale telemetry: older than ``stale_abort_s`` -> ``link_loss_mode``, stop streaming;
   older than ``stale_hold_s`` -> hold level at hover thrust;
3. vehicle clock: a time going back (or leaping forward) in flight -> FLIGHT_ABORTED;
4. implausible telemetry: samples rejected by the plausibility limits (no number of
   repetitions makes them plausible) for longer than ``implausible_abort_s``; and the
   vehicle's own estimator (ESTIMATOR_STATUS) no longer vouching for the attitude,
   velocity or position the controller flies on -> ESTIMATOR_FAULT, AUTO.LAND;
5. latency: loop latency measured on the vehicle clock (TIMESYNC) above
   ``latency_limit_s`` for a whole window -> LATENCY;
6. invalid controller output for longer than ``max_invalid_s`` -> CONTROLLER_FAULT;
7. geofence (the mission's, else a cylinder) -> AUTO.LAND;
8. tracking: error above ``tracking_error_m`` without ``tracking_progress_m`` of
   progress for ``tracking_time_s`` (vehicle time) -> NOT_FOLLOWING.

Also here: the per-sample plausibility limits (:class:`PlausibilityLimits`,
:func:`position_problem`, :func:`attitude_problem`), the link-identity lock
(:class:`LinkIdentity`) and the latency-limit derivation (:func:`delay_margin_s`).
"""

from __future__ import annotations

import enum
import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from autopilot.link.offboard import ExitCode, Phase, Stream

Vec3 = tuple[float, float, float]


# =========================================================================== limits
@dataclass(frozen=True, slots=True)
class PlausibilityLimits:
    """Physical limits no telemetry sample may exceed (repetition never overrides them).

    Attributes
    ----------
    max_speed_m_s : float
        Largest believable speed [m/s]: reported velocity, and position change between
        two accepted samples (plus ``jump_margin_m``).
    jump_margin_m : float
        Extra position allowance [m] on top of speed * dt.
    max_acc_m_s2 : float
        Largest believable velocity change rate [m/s^2] (plus ``vel_margin_m_s``).
    vel_margin_m_s : float
        Extra velocity allowance [m/s].
    max_rate_rad_s : float
        Largest believable body rate and attitude change rate [rad/s].
    att_margin_rad : float
        Extra attitude allowance [rad].
    max_home_distance_m : float
        Largest believable distance [m] from the first accepted position (home).
    quat_norm_tol : float
        |q| must lie within 1 +- this; anything else is rejected, never normalised.
    max_gap_s : float
        A sample more than this [s] of vehicle time after the last accepted one is a
        clock leap (rejected, reported as a clock fault).
    max_back_s : float
        A sample up to this [s] older than the last accepted one is a reordered or
        duplicated datagram (dropped quietly); older is a clock that went back.
    """

    max_speed_m_s: float = 20.0
    jump_margin_m: float = 0.5
    max_acc_m_s2: float = 40.0
    vel_margin_m_s: float = 1.0
    max_rate_rad_s: float = 20.0
    att_margin_rad: float = 0.3
    max_home_distance_m: float = 1000.0
    quat_norm_tol: float = 1e-3
    max_gap_s: float = 2.0
    max_back_s: float = 1.0

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"PlausibilityLimits.{name} must be finite and > 0, got {v!r}")


def _norm(v: tuple[float, ...]) -> float:
    return math.sqrt(sum(x * x for x in v))


def _dist(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    return math.sqrt(sum((x - y) * (x - y) for x, y in zip(a, b, strict=True)))


def quat_angle_rad(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    """Rotation angle [rad] between two unit quaternions (sign-insensitive)."""
    d = abs(sum(x * y for x, y in zip(a, b, strict=True)))
    return 2.0 * math.acos(min(1.0, d))


def _finite(vals: tuple[float, ...]) -> bool:
    return all(math.isfinite(x) for x in vals)


def position_problem(
    lim: PlausibilityLimits,
    pos_ned_m: Vec3,
    vel_ned_m_s: Vec3,
    home_ned_m: Vec3 | None,
    prev: tuple[float, Vec3, Vec3] | None,
    t_s: float,
) -> str:
    """Why a position sample is implausible ('' if it is plausible).

    ``prev`` is (t_s, pos, vel) of the last accepted sample or None (first sample or
    right after an estimator reset: only the absolute limits apply).
    """
    if not (_finite(pos_ned_m) and _finite(vel_ned_m_s) and math.isfinite(t_s)):
        return "non-finite position/velocity"
    speed = _norm(vel_ned_m_s)
    if speed > lim.max_speed_m_s:
        return f"speed {speed:.3g} m/s above {lim.max_speed_m_s:g} m/s"
    if home_ned_m is not None:
        d = _dist(pos_ned_m, home_ned_m)
        if d > lim.max_home_distance_m:
            return f"position {d:.3g} m from home, above {lim.max_home_distance_m:g} m"
    if prev is None:
        return ""
    dt = t_s - prev[0]
    if dt <= 0.0:
        return f"position time not increasing ({prev[0]:.3f} -> {t_s:.3f})"
    jump = _dist(pos_ned_m, prev[1])
    if jump > lim.max_speed_m_s * dt + lim.jump_margin_m:
        return f"position jump {jump:.3g} m in {dt:.3f} s"
    dv = _dist(vel_ned_m_s, prev[2])
    if dv > lim.max_acc_m_s2 * dt + lim.vel_margin_m_s:
        return f"velocity jump {dv:.3g} m/s in {dt:.3f} s"
    return ""


def attitude_problem(
    lim: PlausibilityLimits,
    q_frd_to_ned: tuple[float, float, float, float],
    rate_frd_rad_s: Vec3,
    prev: tuple[float, tuple[float, float, float, float]] | None,
    t_s: float,
) -> str:
    """Why an attitude sample is implausible ('' if plausible). ``prev``: (t_s, q)."""
    if not (_finite(q_frd_to_ned) and _finite(rate_frd_rad_s) and math.isfinite(t_s)):
        return "non-finite attitude"
    n = _norm(q_frd_to_ned)
    if abs(n - 1.0) > lim.quat_norm_tol:
        return f"quaternion norm {n:.6g} outside 1 +- {lim.quat_norm_tol:g}"
    rate = _norm(rate_frd_rad_s)
    if rate > lim.max_rate_rad_s:
        return f"body rate {rate:.3g} rad/s above {lim.max_rate_rad_s:g} rad/s"
    if prev is None:
        return ""
    dt = t_s - prev[0]
    if dt <= 0.0:
        return f"attitude time not increasing ({prev[0]:.3f} -> {t_s:.3f})"
    ang = quat_angle_rad(q_frd_to_ned, prev[1])
    if ang > lim.max_rate_rad_s * dt + lim.att_margin_rad:
        return f"attitude jump {math.degrees(ang):.1f} deg in {dt:.3f} s"
    return ""


def clock_problem(lim: PlausibilityLimits, t_prev_s: float, t_s: float) -> tuple[str, bool]:
    """(reason, is_fault) for a sample at vehicle time ``t_s`` after ``t_prev_s``.

    ('', False): fine. (reason, False): duplicate / reordered datagram, drop quietly.
    (reason, True): the vehicle clock went back or leapt forward (a clock fault).
    """
    if not math.isfinite(t_s):
        return "non-finite time", True
    if not math.isfinite(t_prev_s):
        return "", False
    dt = t_s - t_prev_s
    if dt > lim.max_gap_s:
        return f"vehicle clock leapt {dt:.2f} s forward ({t_prev_s:.3f} -> {t_s:.3f})", True
    if dt <= -lim.max_back_s:
        return f"vehicle clock went back {-dt:.2f} s ({t_prev_s:.3f} -> {t_s:.3f})", True
    if dt <= 0.0:
        return "duplicate or reordered sample", False
    return "", False


def delay_margin_s(alpha: float, beta: float) -> float:
    """Delay margin [s] of one SMC position axis in its linear region.

    With tanh(s) ~ s, eq. 3.3 and 3.13 make the commanded acceleration
    a = (alpha + beta) e' + alpha beta e, so the loop around the double integrator is
    L(s) = ((alpha + beta) s + alpha beta) / s^2. Its crossover w_c solves
    w^4 = ((alpha + beta) w)^2 + (alpha beta)^2, its phase margin is
    PM = atan((alpha + beta) w_c / (alpha beta)), and a pure delay tau costs w_c tau of
    phase: the loop goes unstable at tau = PM / w_c.
    """
    if not (math.isfinite(alpha) and math.isfinite(beta) and alpha > 0 and beta > 0):
        raise ValueError("alpha and beta must be finite and > 0")
    p, k = alpha + beta, alpha * beta
    w2 = 0.5 * (p * p + math.sqrt(p**4 + 4.0 * k * k))
    wc = math.sqrt(w2)
    pm = math.atan2(p * wc, k)
    return pm / wc


def default_latency_limit_s(axis_gains: list[tuple[float, float]], factor: float = 0.75) -> float:
    """Three quarters of the smallest delay margin over the position axes
    (:func:`delay_margin_s`).

    The last quarter is left for what the guard cannot see (PX4's attitude and thrust
    response, the motors' time constant, the telemetry sample-and-hold). At the limit the
    Table 4.2 z loop keeps about 22 deg of its 85.8 deg phase margin: a loop that slow
    rings but stays stable; anything slower is handed back (docs/daemon.md).
    """
    return factor * min(delay_margin_s(a, b) for a, b in axis_gains)


# =========================================================================== link identity
class LinkVerdict(enum.Enum):
    """What to do with one received message."""

    ACCEPT = "accept"  # from the vehicle (or any source before the lock)
    OTHER_IDS = "other_ids"  # vehicle's address, other system/component: conflict checks only
    FOREIGN = "foreign"  # another address after the lock: drop


@dataclass(slots=True)
class LinkIdentity:
    """After the handshake only the vehicle's address and (sysid, compid) are heard.

    ``address`` is None on links without addresses (serial, TCP): then only the ids
    count. Counters say how much was dropped (reported in summary.json).
    """

    address: Any = None
    sysid: int | None = None
    compid: int | None = None
    dropped_foreign_address: int = 0
    dropped_other_ids: int = 0

    @property
    def locked(self) -> bool:
        """True once :meth:`lock` was called."""
        return self.sysid is not None

    def lock(self, address: Any, sysid: int, compid: int) -> None:
        """Pin the peer (called when the vehicle's heartbeat is accepted)."""
        self.address, self.sysid, self.compid = address, sysid, compid

    def classify(self, address: Any, sysid: int, compid: int) -> LinkVerdict:
        """Verdict for a message from ``address`` with ids (sysid, compid); counts drops."""
        if not self.locked:
            return LinkVerdict.ACCEPT
        if self.address is not None and address is not None and address != self.address:
            self.dropped_foreign_address += 1
            return LinkVerdict.FOREIGN
        if (sysid, compid) != (self.sysid, self.compid):
            self.dropped_other_ids += 1
            return LinkVerdict.OTHER_IDS
        return LinkVerdict.ACCEPT


# =========================================================================== supervisor
#: ESTIMATOR_STATUS_FLAGS bits and names (MAVLink common.xml)
ESTIMATOR_FLAG_NAMES = (
    (1, "attitude"),
    (2, "horizontal velocity"),
    (4, "vertical velocity"),
    (8, "relative horizontal position"),
    (16, "absolute horizontal position"),
    (32, "absolute vertical position"),
    (64, "relative vertical position"),
)


@dataclass(frozen=True, slots=True)
class SupervisorConfig:
    """Thresholds of the supervisor (seconds, metres).

    Attributes
    ----------
    stale_hold_s, stale_abort_s : float
        Telemetry age (local monotonic) for the level hold and for the hand-back.
    link_loss_mode : str
        Mode requested on telemetry loss ("AUTO.LOITER" or "AUTO.LAND").
    land_below_m : float
        Below this height above the origin every hand-back is AUTO.LAND.
    send_fail_abort_s : float
        Sends failing this long (monotonic): LINK_LOST.
    implausible_abort_s : float
        Every sample rejected this long (monotonic): TELEMETRY_IMPLAUSIBLE.
    latency_limit_s : float
        Loop latency limit [s] on the vehicle clock (TIMESYNC); inf disables the guard.
    latency_window : int
        The guard trips when this many consecutive measurements all exceed the limit.
    max_invalid_s : float
        Invalid controller output this long (vehicle time): CONTROLLER_FAULT.
    fence_radius_m, fence_max_alt_m, fence_margin_m : float
        Cylinder fence used when the mission has none, and the tolerance beyond any fence.
    tracking_error_m, tracking_time_s, tracking_progress_m : float
        NOT_FOLLOWING when |reference - position| stays above ``tracking_error_m`` for
        ``tracking_time_s`` of vehicle time without shrinking by ``tracking_progress_m``.
    estimator_needed_flags : int
        ESTIMATOR_STATUS flags that must all be set in flight (0 disables the check);
        default attitude, horizontal / vertical velocity, relative horizontal and
        absolute vertical position (what the position loop flies on).
    estimator_bad_reports : int
        Consecutive ESTIMATOR_STATUS reports lacking a needed flag before the hand-over
        (PX4 sends 1 per second on the offboard link).
    """

    stale_hold_s: float = 0.3
    stale_abort_s: float = 1.0
    link_loss_mode: str = "AUTO.LOITER"
    land_below_m: float = 0.5
    send_fail_abort_s: float = 0.3
    implausible_abort_s: float = 0.5
    latency_limit_s: float = 0.0695
    latency_window: int = 5
    max_invalid_s: float = 0.5
    fence_radius_m: float = 50.0
    fence_max_alt_m: float = 30.0
    fence_margin_m: float = 0.5
    tracking_error_m: float = 1.0
    tracking_time_s: float = 3.0
    tracking_progress_m: float = 0.3
    estimator_needed_flags: int = 1 | 2 | 4 | 8 | 32
    estimator_bad_reports: int = 1

    def __post_init__(self) -> None:
        if self.link_loss_mode not in ("AUTO.LOITER", "AUTO.LAND"):
            raise ValueError("link_loss_mode must be AUTO.LOITER or AUTO.LAND")
        if not 0.0 < self.stale_hold_s < self.stale_abort_s:
            raise ValueError("expected 0 < stale_hold_s < stale_abort_s")
        if not (self.latency_limit_s > 0 and not math.isnan(self.latency_limit_s)):
            raise ValueError("latency_limit_s must be > 0 (inf disables the guard)")
        if self.latency_window < 1:
            raise ValueError("latency_window must be >= 1")
        if self.estimator_bad_reports < 1 or not 0 <= self.estimator_needed_flags < 2**16:
            raise ValueError("estimator_bad_reports must be >= 1, flags a 16-bit mask")
        for name in (
            "land_below_m",
            "send_fail_abort_s",
            "implausible_abort_s",
            "max_invalid_s",
            "fence_radius_m",
            "fence_max_alt_m",
            "fence_margin_m",
            "tracking_error_m",
            "tracking_time_s",
            "tracking_progress_m",
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {v!r}")


@dataclass(frozen=True, slots=True)
class Observation:
    """What the daemon knows at one loop iteration (monotonic ``t_s`` is update's argument).

    Attributes
    ----------
    phase : Phase
        Hand-over phase.
    armed : bool
        The vehicle's last heartbeat showed it armed.
    telemetry_ready : bool
        A position and an attitude have been accepted.
    telemetry_age_s : float
        Telemetry staleness [s] (inf before any).
    vehicle_t_s : float
        Vehicle time [s] of the newest accepted sample (-inf before any).
    altitude_m : float
        Height above the mission origin [m] (0 before the mission).
    rejecting_since_s : float | None
        Monotonic time [s] since every received sample of some kind has been rejected.
    clock_fault : str
        Non-empty when the vehicle clock went back or leapt (from the telemetry gates).
    send_failing_since_s : float | None
        Monotonic time [s] since every send has failed (None: the last send worked).
    latency_s : float | None
        A new loop-latency measurement [s] (vehicle clock) or None.
    output_valid : bool | None
        Validity of a controller output computed this iteration (None: none computed).
    pos_rel_enu_m, ref_rel_enu_m : Vec3 | None
        Position and reference relative to the origin [m] ENU, in the mission.
    estimator : tuple[float, int] | None
        A new ESTIMATOR_STATUS this iteration: (vehicle time [s], flags), else None.
    """

    phase: Phase
    armed: bool = False
    telemetry_ready: bool = False
    telemetry_age_s: float = math.inf
    vehicle_t_s: float = -math.inf
    altitude_m: float = 0.0
    rejecting_since_s: float | None = None
    clock_fault: str = ""
    send_failing_since_s: float | None = None
    latency_s: float | None = None
    output_valid: bool | None = None
    pos_rel_enu_m: Vec3 | None = None
    ref_rel_enu_m: Vec3 | None = None
    estimator: tuple[float, int] | None = None


class Verdict(enum.Enum):
    """The supervisor's verdict for one iteration."""

    FLY = "fly"  # carry on
    HOLD = "hold"  # level attitude at hover thrust instead of the controller
    ABORT = "abort"  # hand the vehicle back (see the Decision's mode / code / stream)
    REANCHOR = "reanchor"  # before the flight: forget the telemetry history (clock fault)


@dataclass(frozen=True, slots=True)
class Decision:
    """What to do now. ``events``: human-readable notes to log (state changes only)."""

    verdict: Verdict = Verdict.FLY
    reason: str = ""
    code: ExitCode = ExitCode.OK
    mode: str = ""
    stream: Stream = Stream.HOLD
    wait_landed: bool = False
    events: tuple[str, ...] = ()


_FLYING = (Phase.MISSION, Phase.LANDING)
_BEFORE = (Phase.PRESTREAM, Phase.OFFBOARD, Phase.ARM)


@dataclass(slots=True)
class Supervisor:
    """Stateful but pure: feed :meth:`update` one observation per loop iteration.

    ``fence`` is the mission's geofence object (``max_altitude_m`` and
    ``horizontal_violation(east_m, north_m)``) or None for the default cylinder.
    """

    cfg: SupervisorConfig = field(default_factory=SupervisorConfig)
    fence: Any = None
    holding: bool = False
    invalid_since_t: float | None = None
    latencies: deque = field(default_factory=deque)
    latency_tripped: float | None = None
    track_anchor: tuple[float, float] | None = None  # (vehicle t, error) of the window start
    max_track_error_m: float = 0.0
    estimator_bad: int = 0  # consecutive in-flight reports lacking a needed flag
    aborted: bool = False

    def safe_mode(self, preferred: str, altitude_m: float) -> str:
        """``preferred``, or AUTO.LAND when below ``land_below_m``."""
        return "AUTO.LAND" if altitude_m < self.cfg.land_below_m else preferred

    def update(self, t_s: float, ob: Observation) -> Decision:
        """The decision at monotonic time ``t_s`` [s] for observation ``ob``."""
        c = self.cfg
        if ob.phase not in _FLYING + _BEFORE or (self.aborted and ob.phase is not Phase.MISSION):
            return Decision()
        in_flight = ob.phase in _FLYING or (ob.phase is Phase.ARM and ob.armed)

        def abort(reason: str, code: ExitCode, mode: str, stream=Stream.HOLD, land=False):
            self.aborted = True
            return Decision(
                Verdict.ABORT, reason, code, self.safe_mode(mode, ob.altitude_m), stream, land
            )

        if ob.phase is Phase.LANDING:
            return Decision()  # handed back: PX4 flies the descent (LinkDead ends the wait)
        # 1. the link itself
        if ob.send_failing_since_s is not None and t_s - ob.send_failing_since_s > (
            c.send_fail_abort_s
        ):
            return abort(
                f"link send failing for {t_s - ob.send_failing_since_s:.2f} s",
                ExitCode.LINK_LOST,
                c.link_loss_mode,
                Stream.OFF,
            )
        # 2. stale telemetry
        if ob.telemetry_ready:
            age = ob.telemetry_age_s
            if age > c.stale_abort_s:
                return abort(
                    f"telemetry lost for {age:.2f} s", ExitCode.LINK_LOST, c.link_loss_mode,
                    Stream.OFF,
                )  # fmt: skip
            if age > c.stale_hold_s and not self.holding:
                self.holding = True
                return Decision(
                    Verdict.HOLD,
                    events=(f"telemetry stale ({age:.2f} s): holding level at hover thrust",),
                )
            if age <= c.stale_hold_s and self.holding:
                self.holding = False
                return Decision(events=("telemetry fresh again: resuming the mission",))
        # 3. the vehicle clock
        if ob.clock_fault:
            if in_flight:
                return abort(ob.clock_fault, ExitCode.FLIGHT_ABORTED, "AUTO.LOITER")
            return Decision(
                Verdict.REANCHOR,
                events=(f"{ob.clock_fault} before the flight: telemetry history reset",),
            )
        # 4. implausible telemetry
        if ob.rejecting_since_s is not None and t_s - ob.rejecting_since_s > c.implausible_abort_s:
            return abort(
                f"implausible telemetry for {t_s - ob.rejecting_since_s:.2f} s",
                ExitCode.TELEMETRY_IMPLAUSIBLE,
                "AUTO.LOITER",
            )
        d = self._estimator(ob, in_flight)
        if d is not None:
            return abort(d, ExitCode.ESTIMATOR_FAULT, "AUTO.LAND")
        # 5. latency
        d = self._latency(ob)
        if d is not None:
            return abort(d, ExitCode.LATENCY, "AUTO.LOITER")
        if ob.phase is not Phase.MISSION:
            return Decision(Verdict.HOLD) if self.holding else Decision()
        # 6. controller output
        if ob.output_valid is not None:
            if ob.output_valid:
                self.invalid_since_t = None
            elif self.invalid_since_t is None:
                self.invalid_since_t = ob.vehicle_t_s
            elif ob.vehicle_t_s - self.invalid_since_t > c.max_invalid_s:
                return abort(
                    f"controller output invalid for {ob.vehicle_t_s - self.invalid_since_t:.2f} s",
                    ExitCode.CONTROLLER_FAULT,
                    "AUTO.LOITER",
                )
        # 7. geofence, 8. tracking
        if ob.pos_rel_enu_m is not None and not self.holding:
            why = self.fence_violation(ob.pos_rel_enu_m)
            if why is not None:
                return abort(
                    f"geofence exit: {why}", ExitCode.GEOFENCE, "AUTO.LAND", Stream.HOLD, True
                )
            if ob.ref_rel_enu_m is not None:
                why = self._tracking(ob.vehicle_t_s, ob.pos_rel_enu_m, ob.ref_rel_enu_m)
                if why is not None:
                    return abort(why, ExitCode.NOT_FOLLOWING, "AUTO.LOITER")
        return Decision(Verdict.HOLD) if self.holding else Decision()

    # ------------------------------------------------------------------ checks
    def _estimator(self, ob: Observation, in_flight: bool) -> str | None:
        """The vehicle's estimator lost what we fly on (ESTIMATOR_STATUS), in flight.

        Position-based holds (LOITER) need the very estimate that was lost, so the
        hand-over is AUTO.LAND (PX4 then lands on what it still has)."""
        need = self.cfg.estimator_needed_flags
        if ob.estimator is None or not need:
            return None
        if not in_flight:
            self.estimator_bad = 0
            return None
        t, flags = ob.estimator
        missing = need & ~flags
        if not missing:
            self.estimator_bad = 0
            return None
        self.estimator_bad += 1
        if self.estimator_bad < self.cfg.estimator_bad_reports:
            return None
        names = [n for bit, n in ESTIMATOR_FLAG_NAMES if missing & bit]
        return (
            f"vehicle estimator lost {', '.join(names)} (ESTIMATOR_STATUS flags 0x{flags:x} "
            f"at vehicle t={t:.2f} s)"
        )

    def _latency(self, ob: Observation) -> str | None:
        c = self.cfg
        if ob.latency_s is None or not math.isfinite(c.latency_limit_s):
            return None
        self.latencies.append(ob.latency_s)
        while len(self.latencies) > c.latency_window:
            self.latencies.popleft()
        if len(self.latencies) == c.latency_window and min(self.latencies) > c.latency_limit_s:
            return (
                f"loop latency {min(self.latencies) * 1e3:.0f}-{max(self.latencies) * 1e3:.0f} ms "
                f"(vehicle clock) over {c.latency_window} measurements, limit "
                f"{c.latency_limit_s * 1e3:.0f} ms"
            )
        return None

    def fence_violation(self, pos_rel_enu_m: Vec3) -> str | None:
        """Why ``pos_rel_enu_m`` (ENU from the origin) is outside the fence, else None."""
        c = self.cfg
        e, n, u = pos_rel_enu_m
        if not _finite(pos_rel_enu_m):
            return "non-finite position"
        m = c.fence_margin_m
        if self.fence is not None:
            if u > self.fence.max_altitude_m + m:
                return f"altitude {u:.2f} m above the fence's {self.fence.max_altitude_m:g} m"
            r_e = e - math.copysign(min(abs(e), m), e)
            r_n = n - math.copysign(min(abs(n), m), n)
            return self.fence.horizontal_violation(r_e, r_n)
        if u > c.fence_max_alt_m + m:
            return f"altitude {u:.2f} m above {c.fence_max_alt_m:g} m"
        if math.hypot(e, n) > c.fence_radius_m + m:
            return f"{math.hypot(e, n):.2f} m from the start, fence radius {c.fence_radius_m:g} m"
        return None

    def _tracking(self, t_s: float, pos: Vec3, ref: Vec3) -> str | None:
        c = self.cfg
        err = _dist(pos, ref)
        self.max_track_error_m = max(self.max_track_error_m, err)
        if err <= c.tracking_error_m:
            self.track_anchor = None
            return None
        if self.track_anchor is None or err < self.track_anchor[1] - c.tracking_progress_m:
            self.track_anchor = (t_s, err)  # (re)start the window: progress was made
            return None
        t0, e0 = self.track_anchor
        if t_s - t0 >= c.tracking_time_s:
            return (
                f"vehicle not following: tracking error {err:.2f} m (above "
                f"{c.tracking_error_m:g} m for {t_s - t0:.1f} s without "
                f"{c.tracking_progress_m:g} m of progress, from {e0:.2f} m)"
            )
        return None


__all__ = [
    "Decision",
    "LinkIdentity",
    "LinkVerdict",
    "Observation",
    "PlausibilityLimits",
    "Supervisor",
    "SupervisorConfig",
    "Verdict",
    "attitude_problem",
    "clock_problem",
    "default_latency_limit_s",
    "delay_margin_s",
    "position_problem",
    "quat_angle_rad",
]
