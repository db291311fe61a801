"""PX4 flight modes, arming, land detection and failsafe: the virtual Pixhawk's commander.

Pure: no sockets, no clock, no logging. Time ``t_s`` [s] is the sim clock (the
HIL_SENSOR ``time_usec``), passed into every call, so all timeouts run in sim time.

Encoding (PX4 ``px4_custom_mode.h``): ``custom_mode = main << 16 | sub << 24``.
HEARTBEAT ``base_mode`` follows what PX4 v1.14.3 sent in the reference log:
CUSTOM_MODE_ENABLED always; SAFETY_ARMED when armed; MANUAL_INPUT | STABILIZE for the
manual-input modes (POSCTL: 81, armed 209); STABILIZE | GUIDED | AUTO for AUTO.*
(idle AUTO.LOITER: 29); for OFFBOARD, STABILIZE only while an attitude/rate setpoint
stream is active (17, armed 145) and nothing otherwise (1, as observed before any
setpoint arrived). ``system_status``: STANDBY (3) disarmed, ACTIVE (4) armed,
CRITICAL (5) while a failsafe is active.

Command results (MAV_RESULT) are PX4's: a denied transition is TEMPORARILY_REJECTED (1).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

# MAV_RESULT
ACCEPTED = 0
TEMPORARILY_REJECTED = 1
DENIED = 2
UNSUPPORTED = 3
FAILED = 4

# MAV_MODE_FLAG
FLAG_CUSTOM = 1
FLAG_AUTO = 4
FLAG_GUIDED = 8
FLAG_STABILIZE = 16
FLAG_MANUAL = 64
FLAG_ARMED = 128

# MAV_STATE
STATE_STANDBY = 3
STATE_ACTIVE = 4
STATE_CRITICAL = 5

# MAV_LANDED_STATE
LANDED_ON_GROUND = 1
LANDED_IN_AIR = 2
LANDED_TAKEOFF = 3
LANDED_LANDING = 4

# MAV_SEVERITY
SEV_CRITICAL = 2
SEV_WARNING = 4
SEV_NOTICE = 5
SEV_INFO = 6

#: the force-arm / force-disarm magic number of MAV_CMD_COMPONENT_ARM_DISARM param2
FORCE_MAGIC = 21196


class FlightMode(enum.Enum):
    """PX4 navigation modes as (main, sub); ``.custom_mode`` is the heartbeat value."""

    MANUAL = (1, 0)
    ALTCTL = (2, 0)
    POSCTL = (3, 0)
    AUTO_TAKEOFF = (4, 2)
    AUTO_LOITER = (4, 3)
    AUTO_MISSION = (4, 4)
    AUTO_RTL = (4, 5)
    AUTO_LAND = (4, 6)
    ACRO = (5, 0)
    OFFBOARD = (6, 0)
    STABILIZED = (7, 0)

    @property
    def main(self) -> int:
        return self.value[0]

    @property
    def sub(self) -> int:
        return self.value[1]

    @property
    def custom_mode(self) -> int:
        """HEARTBEAT custom_mode (main << 16 | sub << 24)."""
        return (self.value[0] << 16) | (self.value[1] << 24)

    @property
    def label(self) -> str:
        """PX4-style name, e.g. ``AUTO.LOITER``."""
        return self.name.replace("_", ".", 1) if self.name.startswith("AUTO_") else self.name

    @property
    def is_auto(self) -> bool:
        return self.value[0] == 4


#: modes the virtual Pixhawk can fly (the manual ones need RC, which it has none of)
SUPPORTED_MODES = frozenset(
    {
        FlightMode.POSCTL,
        FlightMode.OFFBOARD,
        FlightMode.AUTO_TAKEOFF,
        FlightMode.AUTO_LOITER,
        FlightMode.AUTO_MISSION,
        FlightMode.AUTO_RTL,
        FlightMode.AUTO_LAND,
    }
)


#: modes PX4 v1.14 allows arming in: the mode a vehicle returns to when it is disarmed
#: in another one (PX4's "user intended mode"; e.g. AUTO.LAND -> OFFBOARD after an
#: offboard flight, as observed on PX4 v1.14.3 SIH)
ARMING_ALLOWED = frozenset(
    {
        FlightMode.MANUAL,
        FlightMode.ALTCTL,
        FlightMode.POSCTL,
        FlightMode.OFFBOARD,
        FlightMode.STABILIZED,
        FlightMode.ACRO,
        FlightMode.AUTO_MISSION,
        FlightMode.AUTO_LOITER,
    }
)


def mode_from_px4(main: int, sub: int) -> FlightMode | None:
    """Mode for DO_SET_MODE param2/param3 (main, sub); AUTO with sub 0 -> AUTO.LOITER...

    PX4 treats ``AUTO`` without a sub mode as AUTO.MISSION; other main modes ignore sub.
    """
    if main == 4 and sub == 0:
        return FlightMode.AUTO_MISSION
    for m in FlightMode:
        if m.main == main and (main == 4 and m.sub == sub or main != 4):
            return m
    return None


def mode_from_custom(custom_mode: int) -> FlightMode | None:
    """Inverse of :attr:`FlightMode.custom_mode`."""
    return mode_from_px4((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)


def base_mode(mode: FlightMode, armed: bool, offboard_active: bool) -> int:
    """HEARTBEAT base_mode as PX4 v1.14.3 reports it (see module docstring)."""
    flags = FLAG_CUSTOM | (FLAG_ARMED if armed else 0)
    if mode in (FlightMode.MANUAL, FlightMode.ALTCTL, FlightMode.POSCTL, FlightMode.STABILIZED):
        flags |= FLAG_MANUAL | FLAG_STABILIZE
    elif mode is FlightMode.ACRO:
        flags |= FLAG_MANUAL
    elif mode.is_auto:
        flags |= FLAG_AUTO | FLAG_GUIDED | FLAG_STABILIZE
    elif mode is FlightMode.OFFBOARD and offboard_active:
        flags |= FLAG_STABILIZE
    return flags


def system_status(armed: bool, failsafe: bool) -> int:
    """HEARTBEAT system_status (MAV_STATE)."""
    if failsafe:
        return STATE_CRITICAL
    return STATE_ACTIVE if armed else STATE_STANDBY


@dataclass(frozen=True, slots=True)
class Readiness:
    """What the rest of the vehicle knows at one instant, for the commander's checks.

    Attributes
    ----------
    attitude_valid, local_position_valid, global_position_valid : bool
        Estimator validity flags.
    home_valid : bool
        A home position is set.
    offboard_stream_ok : bool
        The setpoint stream satisfies PX4's entry rule (>= 2 Hz, newest younger than
        COM_OF_LOSS_T).
    offboard_fresh : bool
        The newest keep-alive setpoint is younger than COM_OF_LOSS_T.
    mission_valid : bool
        A non-empty mission is stored.
    landed : bool
        The land detector says "on ground".
    """

    attitude_valid: bool = True
    local_position_valid: bool = True
    global_position_valid: bool = True
    home_valid: bool = True
    offboard_stream_ok: bool = False
    offboard_fresh: bool = False
    mission_valid: bool = False
    landed: bool = True


@dataclass(frozen=True, slots=True)
class StatusText:
    """A STATUSTEXT event (severity is MAV_SEVERITY)."""

    severity: int
    text: str


#: COM_OBL_RC_ACT value -> failsafe action name (PX4's table)
OFFBOARD_LOSS_ACTIONS = {
    0: "Position",
    1: "Altitude",
    2: "Manual",
    3: "Return",
    4: "Land",
    5: "Hold",
    6: "Terminate",
    7: "Disarm",
}


@dataclass(slots=True)
class Commander:
    """Arming, mode and failsafe state machine (PX4 commander semantics, see docs).

    Attributes
    ----------
    mode : FlightMode
        Current navigation mode (boot: AUTO.LOITER, like PX4 in the reference log).
    armed : bool
    failsafe : bool
        True while a failsafe action holds the vehicle (system_status CRITICAL).
    events : list[StatusText]
        STATUSTEXT queue; the runner drains it.
    counts : dict[str, int]
        Refused requests by reason.
    """

    mode: FlightMode = FlightMode.AUTO_LOITER
    armed: bool = False
    failsafe: bool = False
    armed_at_s: float = 0.0
    took_off: bool = False
    landed_since_s: float | None = None
    terminated: bool = False
    #: the last mode requested (or booted in) that allows arming; restored on disarm
    mode_after_disarm: FlightMode = FlightMode.AUTO_LOITER
    events: list[StatusText] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)

    # ---------------------------------------------------------------- helpers
    def _say(self, severity: int, text: str) -> None:
        self.events.append(StatusText(severity, text))

    def _refuse(self, reason: str, text: str) -> int:
        self.counts[reason] = self.counts.get(reason, 0) + 1
        self._say(SEV_CRITICAL, text)
        return TEMPORARILY_REJECTED

    def mode_requirements_met(
        self, mode: FlightMode, r: Readiness, arming: bool = False
    ) -> str | None:
        """None if ``mode`` may be entered (or armed in, ``arming``), else the reason."""
        if mode not in SUPPORTED_MODES:
            # PX4 v1.14.3 SIH accepts MANUAL / STABILIZED / ALTCTL / ACRO while disarmed
            # without RC; arming (or switching armed) needs the manual control we lack
            return "no manual control input" if (self.armed or arming) else None
        if not r.attitude_valid:
            return "attitude estimate invalid"
        if mode is FlightMode.OFFBOARD:
            # Observed on PX4 v1.14.3: disarmed, OFFBOARD is accepted without a stream.
            if (self.armed or arming) and not r.offboard_stream_ok:
                return "no offboard signal"
            return None
        if mode is FlightMode.AUTO_LAND:
            return None
        if not r.local_position_valid:
            return "no local position"
        if mode is FlightMode.POSCTL:
            return None
        if not (r.global_position_valid and r.home_valid):
            return "no global position / home"
        if mode is FlightMode.AUTO_MISSION and not r.mission_valid:
            return "no valid mission"
        return None

    # ---------------------------------------------------------------- requests
    def request_mode(self, mode: FlightMode, r: Readiness, t_s: float) -> int:
        """DO_SET_MODE (and the mode-switching commands) -> MAV_RESULT."""
        if mode is self.mode and not self.failsafe:
            return ACCEPTED
        why = self.mode_requirements_met(mode, r)
        if why is not None:
            return self._refuse(
                "mode", f"Switching to {mode.label} is currently not possible: {why}"
            )
        self.mode = mode
        self.failsafe = False
        if mode in ARMING_ALLOWED:
            self.mode_after_disarm = mode
        return ACCEPTED

    def arm(self, r: Readiness, t_s: float, force: bool = False) -> int:
        """ARM (COMPONENT_ARM_DISARM param1=1) with PX4's pre-arm checks."""
        if self.armed:
            return ACCEPTED
        if self.terminated:
            return self._refuse("arm", "Arming denied: flight termination active")
        if not r.landed:
            return self._refuse("arm", "Arming denied: vehicle not landed")
        # PX4 runs the preflight checks even when forced from MAVLink (see notes).
        if not r.attitude_valid:
            return self._refuse("arm", "Arming denied: attitude estimate invalid")
        why = self.mode_requirements_met(self.mode, r, arming=True)
        if why is not None:
            return self._refuse("arm", f"Arming denied: {self.mode.label}: {why}")
        self.armed = True
        self.armed_at_s = t_s
        self.took_off = False
        self.landed_since_s = t_s  # arming requires "landed"
        self._say(SEV_INFO, "Armed by external command")
        return ACCEPTED

    def disarm(self, r: Readiness, t_s: float, force: bool = False) -> int:
        """DISARM; refused in the air unless forced (param2 = 21196)."""
        if not self.armed:
            return ACCEPTED
        if not r.landed and not force:
            return self._refuse("disarm", "Disarming denied: not landed")
        self._disarm("Disarmed by external command")
        return ACCEPTED

    def _disarm(self, why: str) -> None:
        self.armed = False
        self.failsafe = False
        self.took_off = False
        self.landed_since_s = None
        self._say(SEV_INFO, why)
        if self.mode not in ARMING_ALLOWED:  # PX4: back to the user's last armable mode
            self.mode = self.mode_after_disarm

    def set_mode_internal(self, mode: FlightMode) -> None:
        """Mode change decided onboard (takeoff done, mission done, RTL reached home)."""
        self.mode = mode

    # ---------------------------------------------------------------- periodic
    def update(self, r: Readiness, t_s: float, params: dict[str, float] | None = None) -> None:
        """Run failsafe and auto-disarm logic at sim time ``t_s``.

        ``params`` supplies COM_OBL_RC_ACT, COM_DISARM_LAND, COM_DISARM_PRFLT.
        """
        p = params or {}
        if not self.armed:
            return
        if not r.landed:
            self.took_off = True
            self.landed_since_s = None
        elif self.landed_since_s is None:
            self.landed_since_s = t_s
        # Offboard loss (PX4: offboard_control_mode older than COM_OF_LOSS_T).
        if self.mode is FlightMode.OFFBOARD and not r.offboard_fresh:
            self._offboard_lost(r, int(p.get("COM_OBL_RC_ACT", 0)))
            if not self.armed:
                return
        # Auto-disarm after landing / when never taking off.
        disarm_land = p.get("COM_DISARM_LAND", 2.0)
        disarm_prflt = p.get("COM_DISARM_PRFLT", 10.0)
        if self.landed_since_s is not None:
            landed_for = t_s - self.landed_since_s
            if self.took_off and disarm_land > 0 and landed_for >= disarm_land:
                self._disarm("Disarmed by landing")
                self.took_off = False
                return
            if (
                not self.took_off
                and disarm_prflt > 0
                and t_s - self.armed_at_s >= disarm_prflt
                and landed_for >= disarm_prflt
            ):
                self._disarm("Disarmed by auto preflight disarming")

    def _offboard_lost(self, r: Readiness, action: int) -> None:
        self.counts["offboard_loss"] = self.counts.get("offboard_loss", 0) + 1
        self._say(SEV_CRITICAL, "Failsafe activated")
        name = OFFBOARD_LOSS_ACTIONS.get(action, "Position")
        self._say(SEV_WARNING, f"Offboard control lost: {name}")
        if action == 7 or (action == 6):
            self.terminated = action == 6
            self._disarm("Disarmed by failsafe" if action == 7 else "Flight termination")
            return
        self.failsafe = True
        target = {
            0: FlightMode.POSCTL,
            1: FlightMode.ALTCTL,
            3: FlightMode.AUTO_RTL,
            4: FlightMode.AUTO_LAND,
            5: FlightMode.AUTO_LOITER,
        }.get(action, FlightMode.AUTO_LAND)
        # Without position, PX4's fallback chain ends in Land (descend).
        if target is not FlightMode.AUTO_LAND and not r.local_position_valid:
            target = FlightMode.AUTO_LAND
        if target is FlightMode.AUTO_RTL and not (r.global_position_valid and r.home_valid):
            target = FlightMode.AUTO_LAND
        self.mode = target


@dataclass(slots=True)
class LandDetector:
    """Multicopter land detector (simplified PX4 ``MulticopterLandDetector``).

    Landed when, for ``hold_s`` of sim time: |v_z| < ``vz_max`` [m/s], |v_xy| < ``vxy_max``,
    and commanded collective thrust below ``low_thrust_frac`` x hover; or disarmed.
    In air as soon as the vehicle climbs ``takeoff_height_m`` above where it was armed or
    rises faster than ``takeoff_vz`` [m/s].
    """

    vz_max: float = 0.25
    vxy_max: float = 0.5
    low_thrust_frac: float = 0.75
    hold_s: float = 0.5
    takeoff_height_m: float = 0.3
    takeoff_vz: float = 0.5
    landed: bool = True
    _candidate_since: float | None = None
    ground_alt_m: float = 0.0

    def update(
        self,
        t_s: float,
        armed: bool,
        alt_up_m: float,
        vel_up_m_s: float,
        speed_xy_m_s: float,
        thrust_norm: float,
        hover_thrust: float,
    ) -> bool:
        """Feed one estimate; returns ``landed``. Altitude/velocity are up-positive [m, m/s]."""
        if not armed:
            self.landed = True
            self._candidate_since = None
            self.ground_alt_m = alt_up_m
            return True
        if self.landed:
            if alt_up_m - self.ground_alt_m > self.takeoff_height_m or vel_up_m_s > self.takeoff_vz:
                self.landed = False
                self._candidate_since = None
            return self.landed
        still = (
            abs(vel_up_m_s) < self.vz_max
            and speed_xy_m_s < self.vxy_max
            and thrust_norm < self.low_thrust_frac * hover_thrust
        )
        if not still:
            self._candidate_since = None
        elif self._candidate_since is None:
            self._candidate_since = t_s
        elif t_s - self._candidate_since >= self.hold_s:
            self.landed = True
            self.ground_alt_m = alt_up_m
            self._candidate_since = None
        return self.landed
