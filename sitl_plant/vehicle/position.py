"""Built-in position control and navigation for POSCTL (hold) and the AUTO modes (pure).

:class:`PositionControl` is a simplified PX4 ``PositionControl``: position P ->
velocity setpoint (limited by MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP / _DN) -> velocity PID
-> acceleration -> thrust vector ``T = u_hover (a + g e_z) / g`` (PX4's hover-thrust
scaling with MPC_THR_HOVER) -> attitude (body z along T, heading ``yaw``) + collective
thrust. Gains are PX4's defaults (MPC_XY_P 0.95, MPC_XY_VEL_P/I/D_ACC 1.8/0.4/0.2,
MPC_Z_P 1.0, MPC_Z_VEL_P/I_ACC 4/2); tilt limited to ``tilt_max_deg``.

:class:`Navigator` turns the current mode into position setpoints:
hold (POSCTL, AUTO.LOITER, the failsafe Position/Hold), takeoff to MIS_TAKEOFF_ALT,
land at MPC_LAND_SPEED, RTL (climb to the return altitude -- RTL_RETURN_ALT above home,
lowered inside PX4's cone RTL_CONE_ANG -- fly home, land) and AUTO.MISSION over
MISSION_ITEM_INT-like items (NAV_WAYPOINT, NAV_TAKEOFF, NAV_LAND, NAV_LOITER_TIME,
NAV_LOITER_UNLIM, NAV_RETURN_TO_LAUNCH; DO_CHANGE_SPEED sets the mission's speed limit;
other DO/CONDITION items are stepped over), reporting which item is current and which
were reached.

Frames: ENU local position around the estimator origin [m]; geodetic items are
converted by :mod:`autopilot.frames`. No clock: ``t_s`` is sim time [s].
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from autopilot.frames import geodetic_to_ned, ned_to_enu, quat_from_euler_zyx
from autopilot.types import Vec3, VehicleState
from sitl_plant.vehicle.modes import FlightMode
from sitl_plant.vehicle.offboard import AttitudeTarget

G = 9.81

# MAV_CMD
NAV_WAYPOINT = 16
NAV_LOITER_UNLIM = 17
NAV_LOITER_TIME = 19
NAV_RETURN_TO_LAUNCH = 20
NAV_LAND = 21
NAV_TAKEOFF = 22
DO_CHANGE_SPEED = 178
# MAV_FRAME
FRAME_GLOBAL = 0
FRAME_LOCAL_NED = 1
FRAME_MISSION = 2
FRAME_GLOBAL_RELATIVE_ALT = 3
FRAME_GLOBAL_INT = 5
FRAME_GLOBAL_RELATIVE_ALT_INT = 6
NAV_COMMANDS = frozenset(
    {NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_RETURN_TO_LAUNCH, NAV_LAND, NAV_TAKEOFF}
)


@dataclass(frozen=True, slots=True)
class PositionGains:
    """PX4-default position/velocity gains (see module docstring)."""

    pos_p_xy: float = 0.95
    pos_p_z: float = 1.0
    vel_p_xy: float = 1.8
    vel_i_xy: float = 0.4
    vel_d_xy: float = 0.2
    vel_p_z: float = 4.0
    vel_i_z: float = 2.0
    tilt_max_deg: float = 35.0
    acc_xy_max: float = 5.0


@dataclass(frozen=True, slots=True)
class PositionSetpoint:
    """What a navigation mode asks of :class:`PositionControl` (ENU, SI).

    Attributes
    ----------
    pos_enu_m : Vec3
        Target position [m]; its z is ignored when ``vel_up_m_s`` is set.
    yaw_rad : float
        Heading psi [rad], thesis convention (0 = east, CCW).
    vel_up_m_s : float | None
        Vertical velocity command [m/s, up] replacing the z position loop (landing).
    vel_up_max, vel_down_max, vel_xy_max : float
        Speed limits [m/s].
    """

    pos_enu_m: Vec3
    yaw_rad: float
    vel_up_m_s: float | None = None
    vel_up_max: float = 3.0
    vel_down_max: float = 1.5
    vel_xy_max: float = 12.0


def _clamp(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else (hi if v > hi else v)


class PositionControl:
    """Position -> attitude target (see module docstring).

    Parameters
    ----------
    gains : PositionGains
    """

    def __init__(self, gains: PositionGains | None = None):
        self.gains = gains or PositionGains()
        self.reset()

    def reset(self) -> None:
        """Zero the velocity integrators."""
        self._i = [0.0, 0.0, 0.0]
        self._prev_t: float | None = None
        self._prev_vel: Vec3 | None = None

    def update(
        self, t_s: float, state: VehicleState, sp: PositionSetpoint, hover_thrust: float
    ) -> AttitudeTarget:
        """Attitude target for setpoint ``sp`` at ``t_s`` [s]; ``hover_thrust`` in [0, 1]."""
        g = self.gains
        dt = 0.004 if self._prev_t is None else _clamp(t_s - self._prev_t, 0.0, 0.05)
        self._prev_t = t_s
        px, py, pz = state.pos_enu_m
        vx, vy, vz = state.vel_enu_m_s
        # position P -> velocity setpoint, with PX4's limits
        vsx = g.pos_p_xy * (sp.pos_enu_m[0] - px)
        vsy = g.pos_p_xy * (sp.pos_enu_m[1] - py)
        n = math.hypot(vsx, vsy)
        if n > sp.vel_xy_max > 0.0:
            vsx *= sp.vel_xy_max / n
            vsy *= sp.vel_xy_max / n
        vsz = sp.vel_up_m_s if sp.vel_up_m_s is not None else g.pos_p_z * (sp.pos_enu_m[2] - pz)
        vsz = _clamp(vsz, -sp.vel_down_max, sp.vel_up_max)
        # velocity PID -> acceleration setpoint
        prev = self._prev_vel if self._prev_vel is not None else state.vel_enu_m_s
        self._prev_vel = state.vel_enu_m_s
        ex, ey, ez = vsx - vx, vsy - vy, vsz - vz
        dvx = (vx - prev[0]) / dt if dt > 0 else 0.0
        dvy = (vy - prev[1]) / dt if dt > 0 else 0.0
        ax = g.vel_p_xy * ex + self._i[0] - g.vel_d_xy * dvx
        ay = g.vel_p_xy * ey + self._i[1] - g.vel_d_xy * dvy
        az = g.vel_p_z * ez + self._i[2]
        na = math.hypot(ax, ay)
        if na > g.acc_xy_max:
            ax *= g.acc_xy_max / na
            ay *= g.acc_xy_max / na
        # thrust vector in hover-thrust units (PX4: thr = acc * hover / g)
        tz = max(0.1 * G, az + G)
        tilt_max = math.radians(g.tilt_max_deg)
        txy = math.hypot(ax, ay)
        if txy > tz * math.tan(tilt_max):
            s = tz * math.tan(tilt_max) / txy
            ax *= s
            ay *= s
            txy *= s
        thrust = hover_thrust * math.sqrt(ax * ax + ay * ay + tz * tz) / G
        # anti-windup: integrate only while the thrust is not saturated
        if dt > 0 and 0.0 < thrust < 1.0:
            self._i[0] = _clamp(self._i[0] + g.vel_i_xy * ex * dt, -3.0, 3.0)
            self._i[1] = _clamp(self._i[1] + g.vel_i_xy * ey * dt, -3.0, 3.0)
            self._i[2] = _clamp(self._i[2] + g.vel_i_z * ez * dt, -0.9 * G, 0.9 * G)
        thrust = _clamp(thrust, 0.0, 1.0)
        # attitude with body z along the thrust vector and heading yaw: ZYX angles
        psi = sp.yaw_rad
        c, s_ = math.cos(psi), math.sin(psi)
        # thrust direction expressed in the heading frame
        fx = c * ax + s_ * ay
        fy = -s_ * ax + c * ay
        theta = math.atan2(fx, tz)
        phi = math.atan2(-fy, math.hypot(fx, tz))
        q = quat_from_euler_zyx(phi, theta, psi)  # eq. 2.9
        return AttitudeTarget(q, (0.0, 0.0, 0.0), thrust)


@dataclass(frozen=True, slots=True)
class NavItem:
    """A mission item in MISSION_ITEM_INT terms (x, y: degE7 or m; z: m)."""

    seq: int
    frame: int
    command: int
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = math.nan
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    autocontinue: int = 1

    @classmethod
    def from_any(cls, item: object) -> NavItem:
        """Copy the MISSION_ITEM_INT attributes of any object (message or dataclass)."""
        get = item.__getattribute__
        return cls(
            int(get("seq")),
            int(get("frame")),
            int(get("command")),
            float(get("param1")),
            float(get("param2")),
            float(get("param3")),
            float(get("param4")),
            float(get("x")),
            float(get("y")),
            float(get("z")),
            int(getattr(item, "autocontinue", 1)),
        )


@dataclass(frozen=True, slots=True)
class GeoOrigin:
    """Local-frame origin (the estimator's reference) and home, both geodetic."""

    lat_deg: float
    lon_deg: float
    alt_m: float


@dataclass(frozen=True, slots=True)
class NavOutput:
    """One navigator step.

    Attributes
    ----------
    setpoint : PositionSetpoint | None
        None means "motors idle / nothing to fly" (disarmed).
    next_mode : FlightMode | None
        Mode the navigator switches to by itself (takeoff done -> AUTO.LOITER, ...).
    reached : tuple[int, ...]
        Mission seqs reached in this step (MISSION_ITEM_REACHED).
    current_seq : int
        The mission item in progress (MISSION_CURRENT).
    takeoff_done : bool
        True in the step the takeoff altitude was reached.
    """

    setpoint: PositionSetpoint | None
    next_mode: FlightMode | None = None
    reached: tuple[int, ...] = ()
    current_seq: int = 0
    takeoff_done: bool = False


def land_speed(height_m: float, params: dict[str, float]) -> float:
    """PX4's AUTO.LAND descent speed [m/s] at ``height_m`` above home: MPC_Z_V_AUTO_DN
    above MPC_LAND_ALT1, MPC_LAND_SPEED below MPC_LAND_ALT2, linear in between."""
    slow = params.get("MPC_LAND_SPEED", 0.7)
    fast = max(params.get("MPC_Z_V_AUTO_DN", 1.5), slow)
    alt1, alt2 = params.get("MPC_LAND_ALT1", 10.0), params.get("MPC_LAND_ALT2", 5.0)
    if height_m <= alt2 or alt1 <= alt2:
        return slow
    if height_m >= alt1:
        return fast
    return slow + (fast - slow) * (height_m - alt2) / (alt1 - alt2)


@dataclass(slots=True)
class Navigator:
    """Mode -> position setpoint, with takeoff/land/RTL/mission progress.

    Call :meth:`enter` on every mode change, then :meth:`update` every step.
    """

    mode: FlightMode = FlightMode.AUTO_LOITER
    hold_enu_m: Vec3 = (0.0, 0.0, 0.0)
    hold_yaw_rad: float = 0.0
    takeoff_alt_enu_m: float = 2.5
    rtl_phase: str = "climb"
    mission: list[NavItem] = field(default_factory=list)
    mission_seq: int = 0
    mission_done: bool = False
    #: DO_CHANGE_SPEED overrides [m/s] of the mission's limits (None = parameter default)
    speed_xy_m_s: float | None = None
    speed_up_m_s: float | None = None
    speed_down_m_s: float | None = None
    _wp_reached_at: float | None = None
    #: height above home [m] at the last update (land speed)
    height_m: float = 0.0

    def set_mission(self, items: list[NavItem], current: int = 0) -> None:
        """Replace the mission (restarts from ``current``, default speeds)."""
        self.mission = sorted(items, key=lambda i: i.seq)
        self.mission_seq = current
        self.mission_done = False
        self._wp_reached_at = None
        self.speed_xy_m_s = self.speed_up_m_s = self.speed_down_m_s = None

    def change_speed(self, item: NavItem) -> None:
        """MAV_CMD_DO_CHANGE_SPEED: param1 speed type (0 air / 1 ground: horizontal, 2
        climb, 3 descent), param2 speed [m/s]; as PX4's navigator, a speed <= 0 (-1, -2)
        or a non-finite one restores the default. The throttle (param3) is not used: the
        position controller sets the thrust."""
        v = item.param2 if math.isfinite(item.param2) and item.param2 > 0.0 else None
        kind = int(item.param1) if math.isfinite(item.param1) else 1
        if kind == 2:
            self.speed_up_m_s = v
        elif kind == 3:
            self.speed_down_m_s = v
        else:
            self.speed_xy_m_s = v

    def set_current(self, seq: int) -> None:
        """MISSION_SET_CURRENT."""
        self.mission_seq = seq
        self.mission_done = False
        self._wp_reached_at = None

    def enter(
        self,
        mode: FlightMode,
        state: VehicleState,
        home_enu_m: Vec3,
        params: dict[str, float],
        takeoff_alt_amsl_m: float | None = None,
        origin: GeoOrigin | None = None,
    ) -> None:
        """Capture hold point / takeoff target for a new ``mode``."""
        self.mode = mode
        self.hold_enu_m = state.pos_enu_m
        # heading psi (ENU) from the current attitude
        self.hold_yaw_rad = state.euler_rad[2]
        self.rtl_phase = "climb"
        if mode is FlightMode.AUTO_TAKEOFF:
            alt = home_enu_m[2] + params.get("MIS_TAKEOFF_ALT", 2.5)
            if (
                takeoff_alt_amsl_m is not None
                and origin is not None
                and math.isfinite(takeoff_alt_amsl_m)
            ):
                alt = takeoff_alt_amsl_m - origin.alt_m
            self.takeoff_alt_enu_m = max(alt, state.pos_enu_m[2] + 0.5)
        if mode is FlightMode.AUTO_MISSION:
            self._wp_reached_at = None
            if self.mission_done:
                self.mission_seq = 0
                self.mission_done = False

    def _limits(self, params: dict[str, float]) -> dict[str, float]:
        return {
            "vel_up_max": params.get("MPC_Z_VEL_MAX_UP", 3.0),
            "vel_down_max": params.get("MPC_Z_VEL_MAX_DN", 1.5),
            "vel_xy_max": params.get("MPC_XY_VEL_MAX", 12.0),
        }

    def _hold(self, params: dict[str, float]) -> PositionSetpoint:
        return PositionSetpoint(self.hold_enu_m, self.hold_yaw_rad, **self._limits(params))

    def _land(self, params: dict[str, float]) -> PositionSetpoint:
        lim = self._limits(params)
        speed = land_speed(self.height_m, params)
        lim["vel_down_max"] = max(lim["vel_down_max"], speed)
        return PositionSetpoint(self.hold_enu_m, self.hold_yaw_rad, -speed, **lim)

    def item_position_enu(self, item: NavItem, origin: GeoOrigin, home: GeoOrigin) -> Vec3:
        """ENU position [m] of a navigation item around ``origin``."""
        if item.frame == FRAME_LOCAL_NED:
            return ned_to_enu((item.x, item.y, item.z))
        if item.frame in (FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT_INT):
            lat, lon = item.x * 1e-7, item.y * 1e-7
        else:
            lat, lon = item.x, item.y
        rel = item.frame in (FRAME_GLOBAL_RELATIVE_ALT, FRAME_GLOBAL_RELATIVE_ALT_INT)
        alt = item.z + (home.alt_m if rel else 0.0)
        if lat == 0.0 and lon == 0.0:  # "current position" convention
            lat, lon = home.lat_deg, home.lon_deg
        ned = geodetic_to_ned(lat, lon, alt, origin.lat_deg, origin.lon_deg, origin.alt_m)
        return ned_to_enu(ned)

    def update(
        self,
        t_s: float,
        state: VehicleState,
        home_enu_m: Vec3,
        params: dict[str, float],
        landed: bool,
        origin: GeoOrigin | None = None,
        home: GeoOrigin | None = None,
    ) -> NavOutput:
        """Setpoint for the current mode at ``t_s`` [s]."""
        m = self.mode
        self.height_m = state.pos_enu_m[2] - home_enu_m[2]
        lim = self._limits(params)
        if m is FlightMode.AUTO_TAKEOFF:
            lim["vel_up_max"] = min(lim["vel_up_max"], params.get("MPC_TKO_SPEED", 1.5))
            x, y, _ = self.hold_enu_m
            sp = PositionSetpoint((x, y, self.takeoff_alt_enu_m), self.hold_yaw_rad, **lim)
            # PX4: reached within NAV_MC_ALT_RAD; AUTO.LOITER then holds where it is
            if state.pos_enu_m[2] > self.takeoff_alt_enu_m - params.get("NAV_MC_ALT_RAD", 0.8):
                self.hold_enu_m = (x, y, state.pos_enu_m[2])
                return NavOutput(sp, FlightMode.AUTO_LOITER, takeoff_done=True)
            return NavOutput(sp)
        if m is FlightMode.AUTO_LAND:
            return NavOutput(self._land(params))
        if m is FlightMode.AUTO_RTL:
            return NavOutput(self._rtl(state, home_enu_m, params, lim))
        if m is FlightMode.AUTO_MISSION:
            return self._mission(t_s, state, home_enu_m, params, lim, landed, origin, home)
        return NavOutput(self._hold(params))  # POSCTL, ALTCTL, AUTO.LOITER

    def _rtl(
        self, state: VehicleState, home: Vec3, params: dict[str, float], lim: dict[str, float]
    ) -> PositionSetpoint:
        ret_alt = home[2] + params.get("RTL_RETURN_ALT", 30.0)
        x, y, z = state.pos_enu_m
        dist = math.hypot(home[0] - x, home[1] - y)
        acc = params.get("NAV_ACC_RAD", 2.0)
        if self.rtl_phase == "climb":
            cone_deg = params.get("RTL_CONE_ANG", 0.0)
            if 0.0 < cone_deg < 90.0:
                # PX4's RTL cone: close to home the return altitude is the height of a cone
                # of half-angle RTL_CONE_ANG standing on home, capped at RTL_RETURN_ALT
                ret_alt = min(ret_alt, home[2] + dist / math.tan(math.radians(cone_deg)))
            target_alt = max(ret_alt, self.hold_enu_m[2]) if dist > acc else self.hold_enu_m[2]
            self.hold_enu_m = (self.hold_enu_m[0], self.hold_enu_m[1], target_alt)
            if z > target_alt - 0.3:
                self.rtl_phase = "return"
            return PositionSetpoint(self.hold_enu_m, self.hold_yaw_rad, **lim)
        if self.rtl_phase == "return":
            self.hold_enu_m = (home[0], home[1], self.hold_enu_m[2])
            if dist < min(acc, 0.5) and math.hypot(*state.vel_enu_m_s[:2]) < 0.3:
                self.rtl_phase = "land"
            return PositionSetpoint(self.hold_enu_m, self.hold_yaw_rad, **lim)
        return self._land(params)

    def _mission(
        self,
        t_s: float,
        state: VehicleState,
        home_enu: Vec3,
        params: dict[str, float],
        lim: dict[str, float],
        landed: bool,
        origin: GeoOrigin | None,
        home: GeoOrigin | None,
    ) -> NavOutput:
        reached: list[int] = []
        # DO/CONDITION items complete instantly: DO_CHANGE_SPEED applies, others are skipped
        while (
            self.mission_seq < len(self.mission)
            and self.mission[self.mission_seq].command not in NAV_COMMANDS
        ):
            it = self.mission[self.mission_seq]
            if it.command == DO_CHANGE_SPEED:
                self.change_speed(it)
            reached.append(it.seq)
            self.mission_seq += 1
        # a speed set by the mission can only lower the parameter limits (PX4 caps the
        # cruise speed at MPC_XY_VEL_MAX / MPC_Z_VEL_MAX_*)
        for key, v in (
            ("vel_xy_max", self.speed_xy_m_s),
            ("vel_up_max", self.speed_up_m_s),
            ("vel_down_max", self.speed_down_m_s),
        ):
            if v is not None:
                lim[key] = min(lim[key], v)
        if self.mission_seq >= len(self.mission) or origin is None or home is None:
            self.mission_done = True
            return NavOutput(
                self._hold(params),
                FlightMode.AUTO_LOITER,
                tuple(reached),
                max(0, len(self.mission) - 1),
            )
        item = self.mission[self.mission_seq]
        seq = item.seq
        if item.command == NAV_LAND:
            if item.x != 0.0 or item.y != 0.0:
                tgt = self.item_position_enu(item, origin, home)
                self.hold_enu_m = (tgt[0], tgt[1], state.pos_enu_m[2])
            dist = math.hypot(self.hold_enu_m[0] - state.pos_enu_m[0],
                              self.hold_enu_m[1] - state.pos_enu_m[1])  # fmt: skip
            if dist > 0.5:
                return NavOutput(
                    PositionSetpoint(self.hold_enu_m, self.hold_yaw_rad, **lim), None,
                    tuple(reached), seq,
                )  # fmt: skip
            if landed and not self.mission_done:
                self.mission_done = True
                return NavOutput(self._land(params), None, (*reached, seq), seq)
            return NavOutput(self._land(params), None, tuple(reached), seq)
        if item.command == NAV_RETURN_TO_LAUNCH:
            reached.append(seq)
            self.mission_seq += 1
            self.mission_done = True
            return NavOutput(self._hold(params), FlightMode.AUTO_RTL, tuple(reached), seq)
        if item.command == NAV_TAKEOFF:
            tgt = self.item_position_enu(item, origin, home)
            x, y, _ = self.hold_enu_m
            tgt = (x, y, tgt[2])
            lim["vel_up_max"] = min(lim["vel_up_max"], params.get("MPC_TKO_SPEED", 1.5))
        elif item.command == NAV_LOITER_UNLIM:
            tgt = self.item_position_enu(item, origin, home)
        else:
            tgt = self.item_position_enu(item, origin, home)
        yaw = self.hold_yaw_rad
        sp = PositionSetpoint(tgt, yaw, **lim)
        dx = tgt[0] - state.pos_enu_m[0]
        dy = tgt[1] - state.pos_enu_m[1]
        dz = tgt[2] - state.pos_enu_m[2]
        acc_rad = params.get("NAV_ACC_RAD", 2.0)
        if item.command == NAV_WAYPOINT and item.param2 > 0.0:
            acc_rad = item.param2
        if math.hypot(dx, dy) <= acc_rad and abs(dz) <= 0.8:
            hold_s = item.param1 if item.command in (NAV_WAYPOINT, NAV_LOITER_TIME) else 0.0
            if item.command == NAV_LOITER_UNLIM:
                return NavOutput(sp, None, tuple(reached), seq)
            if self._wp_reached_at is None:
                self._wp_reached_at = t_s
                reached.append(seq)
            if t_s - self._wp_reached_at >= max(0.0, hold_s) and item.autocontinue:
                self.hold_enu_m = tgt
                self._wp_reached_at = None
                self.mission_seq += 1
                if self.mission_seq >= len(self.mission):
                    self.mission_done = True
                    return NavOutput(sp, FlightMode.AUTO_LOITER, tuple(reached), seq)
                return NavOutput(sp, None, tuple(reached), self.mission[self.mission_seq].seq)
        return NavOutput(sp, None, tuple(reached), seq)
