"""Validated :class:`Mission` -> time-parameterised :class:`autopilot.types.Reference`.

Pure (no clock, no I/O): ``MissionReference(mission).sample(t_s)`` gives the desired
position, velocity, acceleration and yaw (thesis frame, ENU [m], psi [rad]) at mission
time ``t_s`` [s]; t = 0 is the start of the first item. The in-process simulation
(``sitl-plant sim``) and the offboard daemon both use this class, so a scenario that
names a mission file and the daemon flying that file get identical references.

Timeline, item by item (positions converted from the mission frame to ENU through
:mod:`autopilot.frames` only):

* ``takeoff``: vertical min-jerk move from the start position to ``altitude_m``;
  duration ``T = 1.875 d / v`` so that the peak vertical speed is ``v``
  (``speed_m_s`` or ``defaults.climb_speed_m_s``); yaw blends to the item's yaw.
* ``goto``: min-jerk move (zero velocity and acceleration at both ends, peak speed
  ``v``), ``T = 1.875 max(d / v, |dpsi| / YAW_RATE_MAX_RAD_S)``, yaw blended with the
  same profile, then ``hold_s`` of hold.
* ``step``: an EXACT jump of position (and yaw, if given) at the item's start time,
  zero velocity and acceleration, then ``hold_s`` of hold (thesis trajectory command 1).
  At exactly t = onset the new position is returned (right-continuous).
* ``path``: constant speed ``v`` along straight segments from the current position
  through every point; velocity jumps at the corners, acceleration is zero
  (thesis trajectory command 2). Yaw (if given) jumps at the start of the path.
  Then ``hold_s`` of hold at the last point.
* ``hover``: hold the current position and yaw for ``duration_s``.
* ``land``: vertical min-jerk descent to altitude 0 at ``defaults.land_speed_m_s``.
* ``rtl``: horizontal min-jerk move to above home at cruise speed, then ``land``.
* ``command``: nothing (the vehicle acts on it: camera, gripper, ROI), except
  NAV_DELAY, a hold of ``params[0]`` seconds.

After the last item the reference holds the final position. Yaw is kept continuous
(unwrapped): a target heading is reached along the shortest turn.

Metrics (``step_onset_s``, ``pre_step_hold``)
    ``step_onset_s`` is the time of the first ``step`` item, or the start of the first
    ``path`` when the mission has no step. Step-response metrics are measured from
    that time, relative to the position held just before it: ``pre_step_hold``.

Starting the simulation at the hold point (engineer B's in-process simulation)
    A simulation that starts the vehicle already hovering at the pre-step hold point
    skips takeoff and settling like this::

        ref = MissionReference(load_mission("config/missions/step.yaml"))
        hold = ref.pre_step_hold          # PreStepHold(t_start_s, t_onset_s, pos, yaw)
        t0 = hold.t_onset_s - lead_s      # any lead_s in [0, hold.t_onset_s - hold.t_start_s]
        # initial state: pos_enu_m = hold.pos_enu_m, zero velocity, psi = hold.yaw_rad
        # at sim time tau >= 0 use ref.sample(t0 + tau); the step happens at tau = lead_s

    For ``config/missions/step.yaml`` the hold point is (0, 0, 2) m ENU and the step
    jumps to (1, 1, 5) m.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

from autopilot import frames
from autopilot.mission.schema import (
    MAV_CMD_NAV_DELAY,
    Command,
    Goto,
    Home,
    Hover,
    Land,
    Mission,
    PathItem,
    Rtl,
    Step,
    Takeoff,
    offset_to_enu,
    position_to_enu,
    yaw_to_enu_rad,
)
from autopilot.types import ZERO3, Reference, Vec3

#: Peak-to-mean speed ratio of the min-jerk profile (30/16).
MIN_JERK_PEAK = 1.875
#: Peak yaw rate [rad/s] of a smooth (min-jerk) heading change.
YAW_RATE_MAX_RAD_S = 1.0


@dataclass(frozen=True, slots=True)
class Segment:
    """One piece of the timeline.

    Attributes
    ----------
    t0_s, t1_s : float
        Start / end time [s] (t1 >= t0).
    shape : "hold" | "min_jerk" | "linear"
        How position and yaw go from the start to the end values.
    p0_enu_m, p1_enu_m : Vec3
        Start / end position [m], ENU.
    yaw0_rad, yaw1_rad : float
        Start / end psi [rad] (unwrapped).
    item_index : int
        Index of the mission item that produced it.
    """

    t0_s: float
    t1_s: float
    shape: str
    p0_enu_m: Vec3
    p1_enu_m: Vec3
    yaw0_rad: float
    yaw1_rad: float
    item_index: int


@dataclass(frozen=True, slots=True)
class PreStepHold:
    """The hold just before the step/path onset (for metrics and for starting a sim there).

    Attributes
    ----------
    t_start_s : float
        Time [s] from which the reference holds ``pos_enu_m`` without interruption up to
        the onset (equals ``t_onset_s`` if there is no hold before the onset).
    t_onset_s : float
        The onset [s] (= :attr:`MissionReference.step_onset_s`).
    pos_enu_m : Vec3
        Held position [m], ENU.
    yaw_rad : float
        Held psi [rad].
    """

    t_start_s: float
    t_onset_s: float
    pos_enu_m: Vec3
    yaw_rad: float


class MissionReference:
    """Time-parameterised reference of a validated mission (pure; see module docstring).

    Parameters
    ----------
    mission : Mission
        A mission from :func:`autopilot.mission.load_mission`.
    start_pos_enu_m : Vec3 | None
        Where the vehicle is at t = 0 [m, ENU from home]. None = home on the ground
        (0, 0, 0); required for ``start: airborne`` missions.
    start_yaw_rad : float | None
        psi at t = 0 [rad]; None = ``defaults.yaw_deg``.
    home : Home | None
        Home for ``global`` missions that carry none (the vehicle's home).
    """

    def __init__(
        self,
        mission: Mission,
        start_pos_enu_m: Vec3 | None = None,
        start_yaw_rad: float | None = None,
        home: Home | None = None,
    ):
        self.mission = mission
        self._home = home or mission.home
        if mission.frame == "global" and self._home is None:
            raise ValueError("a 'global' mission without home needs home= (the vehicle's home)")
        if start_pos_enu_m is None:
            if mission.start == "airborne":
                raise ValueError("an airborne mission needs start_pos_enu_m")
            start_pos_enu_m = (0.0, 0.0, 0.0)
        if not all(math.isfinite(v) for v in start_pos_enu_m):
            raise ValueError(f"start_pos_enu_m must be finite, got {start_pos_enu_m}")
        d = mission.defaults
        yaw = yaw_to_enu_rad(mission.frame, d.yaw_deg) if start_yaw_rad is None else start_yaw_rad
        self._segments: list[Segment] = []
        self._onset: float | None = None
        self._onset_item = -1
        t = 0.0
        p = tuple(float(v) for v in start_pos_enu_m)
        self._start_pos, self._start_yaw = p, yaw
        for idx, item in enumerate(mission.items):
            if isinstance(item, Takeoff):
                target = (p[0], p[1], item.altitude_m)
                v = item.speed_m_s or d.climb_speed_m_s
                t, p, yaw = self._min_jerk(t, p, target, yaw, self._yaw(item.yaw_deg, yaw), v, idx)
            elif isinstance(item, Goto):
                target = self._pos(item.position)
                v = item.speed_m_s or d.cruise_speed_m_s
                t, p, yaw = self._min_jerk(t, p, target, yaw, self._yaw(item.yaw_deg, yaw), v, idx)
                t = self._hold(t, p, yaw, item.hold_s, idx)
            elif isinstance(item, Step):
                if self._onset is None:
                    self._onset, self._onset_item = t, idx
                if item.to is not None:
                    p = self._pos(item.to)
                else:
                    dd = offset_to_enu(mission, item.by)  # type: ignore[arg-type]
                    p = (p[0] + dd[0], p[1] + dd[1], p[2] + dd[2])
                yaw = self._yaw(item.yaw_deg, yaw)
                # zero-length hold marks the jump even when hold_s == 0
                self._segments.append(Segment(t, t, "hold", p, p, yaw, yaw, idx))
                t = self._hold(t, p, yaw, item.hold_s, idx)
            elif isinstance(item, PathItem):
                if self._onset is None:
                    self._onset, self._onset_item = t, idx
                yaw = self._yaw(item.yaw_deg, yaw)
                v = item.speed_m_s or d.cruise_speed_m_s
                self._segments.append(Segment(t, t, "hold", p, p, yaw, yaw, idx))
                for pt in item.points:
                    q = self._pos(pt)
                    dist = _dist(p, q)
                    if dist > 0.0:
                        t1 = t + dist / v
                        self._segments.append(Segment(t, t1, "linear", p, q, yaw, yaw, idx))
                        t = t1
                    p = q
                t = self._hold(t, p, yaw, item.hold_s, idx)
            elif isinstance(item, Hover):
                t = self._hold(t, p, yaw, item.duration_s, idx)
            elif isinstance(item, Land):
                v = item.speed_m_s or d.land_speed_m_s
                t, p, yaw = self._min_jerk(t, p, (p[0], p[1], 0.0), yaw, yaw, v, idx)
            elif isinstance(item, Command):
                # passed through to the vehicle; only NAV_DELAY takes time (a hold)
                if item.id == MAV_CMD_NAV_DELAY:
                    t = self._hold(t, p, yaw, max(0.0, item.params[0] or 0.0), idx)
            elif isinstance(item, Rtl):
                v = item.speed_m_s or d.cruise_speed_m_s
                t, p, yaw = self._min_jerk(t, p, (0.0, 0.0, p[2]), yaw, yaw, v, idx)
                t, p, yaw = self._min_jerk(t, p, (0.0, 0.0, 0.0), yaw, yaw, d.land_speed_m_s, idx)
        self.duration_s = t
        self.final_pos_enu_m: Vec3 = p  # type: ignore[assignment]
        self.final_yaw_rad = yaw
        if not self._segments:
            self._segments.append(Segment(0.0, 0.0, "hold", p, p, yaw, yaw, 0))
        self._t0s = [s.t0_s for s in self._segments]

    # ------------------------------------------------------------------ building
    def _pos(self, pos: Vec3) -> Vec3:
        p = position_to_enu(self.mission, pos, self._home)
        assert p is not None
        return p

    def _yaw(self, yaw_deg: float | None, current: float) -> float:
        if yaw_deg is None:
            return current
        target = yaw_to_enu_rad(self.mission.frame, yaw_deg)
        return current + frames.wrap_pi(target - current)  # shortest turn, unwrapped

    def _min_jerk(self, t, p, q, yaw0, yaw1, v, idx):
        dist = _dist(p, q)
        dur = MIN_JERK_PEAK * max(dist / v, abs(yaw1 - yaw0) / YAW_RATE_MAX_RAD_S)
        if dur <= 0.0:
            return t, q, yaw1
        self._segments.append(Segment(t, t + dur, "min_jerk", p, q, yaw0, yaw1, idx))
        return t + dur, q, yaw1

    def _hold(self, t, p, yaw, dur, idx) -> float:
        if dur > 0.0:
            self._segments.append(Segment(t, t + dur, "hold", p, p, yaw, yaw, idx))
        return t + dur

    # ------------------------------------------------------------------ queries
    @property
    def segments(self) -> tuple[Segment, ...]:
        """The timeline (read-only)."""
        return tuple(self._segments)

    @property
    def step_onset_s(self) -> float | None:
        """Time [s] of the first ``step`` (else the first ``path`` start); None if neither."""
        return self._onset

    @property
    def pre_step_hold(self) -> PreStepHold | None:
        """The position held just before :attr:`step_onset_s` (None if no onset)."""
        if self._onset is None:
            return None
        before = [s for s in self._segments if s.item_index < self._onset_item]
        pos, yaw = self._start_pos, self._start_yaw
        if before:
            pos, yaw = before[-1].p1_enu_m, before[-1].yaw1_rad
        t_start = self._onset
        for s in reversed(before):
            if s.shape != "hold" and s.t1_s > s.t0_s:
                break
            t_start = s.t0_s
        if not before:
            t_start = 0.0
        return PreStepHold(t_start, self._onset, pos, yaw)

    def sample(self, t_s: float) -> Reference:
        """Reference at mission time ``t_s`` [s] (held before 0 and after the end)."""
        if not math.isfinite(t_s):
            raise ValueError(f"t_s must be finite, got {t_s}")
        i = bisect.bisect_right(self._t0s, t_s) - 1
        if i < 0:
            s = self._segments[0]
            return Reference(t_s, s.p0_enu_m, ZERO3, ZERO3, s.yaw0_rad)
        s = self._segments[i]
        if t_s >= s.t1_s:
            return Reference(t_s, s.p1_enu_m, ZERO3, ZERO3, s.yaw1_rad)
        if s.shape == "hold":  # fast path (hot loop): the same as the fallback at the end
            return Reference(t_s, s.p0_enu_m, ZERO3, ZERO3, s.yaw0_rad)
        dur = s.t1_s - s.t0_s
        tau = (t_s - s.t0_s) / dur
        dp = tuple(b - a for a, b in zip(s.p0_enu_m, s.p1_enu_m, strict=True))
        if s.shape == "linear":
            pos = tuple(a + d * tau for a, d in zip(s.p0_enu_m, dp, strict=True))
            vel = tuple(d / dur for d in dp)
            return Reference(t_s, pos, vel, ZERO3, s.yaw0_rad)  # type: ignore[arg-type]
        if s.shape == "min_jerk":
            t2, t3 = tau * tau, tau * tau * tau
            sp = 10.0 * t3 - 15.0 * t3 * tau + 6.0 * t3 * t2
            sv = (30.0 * t2 - 60.0 * t3 + 30.0 * t2 * t2) / dur
            sa = (60.0 * tau - 180.0 * t2 + 120.0 * t3) / (dur * dur)
            pos = tuple(a + d * sp for a, d in zip(s.p0_enu_m, dp, strict=True))
            vel = tuple(d * sv for d in dp)
            acc = tuple(d * sa for d in dp)
            dy = s.yaw1_rad - s.yaw0_rad
            return Reference(
                t_s,
                pos,
                vel,
                acc,
                s.yaw0_rad + dy * sp,
                dy * sv,
                dy * sa,  # type: ignore[arg-type]
            )
        return Reference(t_s, s.p0_enu_m, ZERO3, ZERO3, s.yaw0_rad)


def _dist(a: Vec3, b: Vec3) -> float:
    return math.sqrt(sum((y - x) ** 2 for x, y in zip(a, b, strict=True)))
