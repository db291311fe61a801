"""What the virtual Pixhawk does on each MAV_CMD: one handler per command, PX4's answers.

Every COMMAND_LONG / COMMAND_INT addressed to us ends in :func:`execute`, which looks the
command up in :data:`HANDLERS` and returns the MAV_RESULT that goes into the COMMAND_ACK
(a command without a handler is UNSUPPORTED, as on PX4). A handler gets the vehicle, the
link the command came in on (replies such as AUTOPILOT_VERSION go there), the seven params
(COMMAND_INT's x, y, z as params 5-7) and the current :class:`Readiness`.

The table of results is in ``docs/virtual-pixhawk.md`` (section "Commands"); the
conformance suite (``tests/conformance/``) checks them against PX4 v1.14.3.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as M

from sitl_plant.vehicle import modes as md
from sitl_plant.vehicle.modes import FlightMode, Readiness
from sitl_plant.vehicle.position import NavItem
from sitl_plant.vehicle.telemetry import KNOWN_STREAMS

if TYPE_CHECKING:
    from sitl_plant.vehicle.core import Link, VirtualPixhawk

#: a handler returns the MAV_RESULT, or None for "no COMMAND_ACK" (as PX4 does for some)
Handler = Callable[["VirtualPixhawk", "Link", list[float], Readiness], int | None]


def _finite(*vals: float) -> bool:
    return all(math.isfinite(v) for v in vals)


# ----------------------------------------------------------------- arming and modes
def arm_disarm(vp: VirtualPixhawk, ln: Link, p: list[float], r: Readiness) -> int | None:
    """COMPONENT_ARM_DISARM: param1 1 arm / 0 disarm, param2 21196 force.

    Any other param1: no COMMAND_ACK at all (PX4 v1.14.3 SIH sends none)."""
    force = p[1] == md.FORCE_MAGIC
    if p[0] == 1.0:
        return vp.commander.arm(r, vp.t_s, force)
    if p[0] == 0.0:
        return vp.commander.disarm(r, vp.t_s, force)
    vp.count("arm_bad_param1")
    return None


def do_set_mode(vp: VirtualPixhawk, ln: Link, p: list[float], r: Readiness) -> int:
    """DO_SET_MODE: param1 base mode (custom bit), param2 main mode, param3 sub mode."""
    if not _finite(*p[:3]):
        return md.DENIED
    base = int(p[0])
    if base & md.FLAG_CUSTOM:
        mode = md.mode_from_px4(int(p[1]), int(p[2]))
    elif base & md.FLAG_AUTO:
        mode = FlightMode.AUTO_MISSION
    else:
        mode = None
    if mode is None:
        vp.count("unknown_mode")
        return md.TEMPORARILY_REJECTED
    return vp.commander.request_mode(mode, r, vp.t_s)


def nav_takeoff(vp: VirtualPixhawk, ln: Link, p: list[float], r: Readiness) -> int:
    """NAV_TAKEOFF: param7 altitude AMSL (NaN: home + MIS_TAKEOFF_ALT).

    As PX4's navigator: a param7 below home + MIS_TAKEOFF_ALT is raised to it, with the
    warning "Using minimum takeoff altitude: X m".
    """
    if not (r.global_position_valid and r.home_valid):
        return md.TEMPORARILY_REJECTED
    res = vp.commander.request_mode(FlightMode.AUTO_TAKEOFF, r, vp.t_s)
    if res == md.ACCEPTED and math.isfinite(p[6]):
        alt = float(p[6])
        min_alt = vp.params["MIS_TAKEOFF_ALT"]
        if vp.home_geo is not None and alt < vp.home_geo.alt_m + min_alt:
            alt = vp.home_geo.alt_m + min_alt
            vp.commander.events.append(
                md.StatusText(md.SEV_CRITICAL, f"Using minimum takeoff altitude: {min_alt:.2f} m")
            )
        vp.set_takeoff_altitude(alt)
    return res


def nav_land(vp: VirtualPixhawk, ln: Link, p: list[float], r: Readiness) -> int:
    return vp.commander.request_mode(FlightMode.AUTO_LAND, r, vp.t_s)


def nav_return_to_launch(vp: VirtualPixhawk, ln: Link, p: list[float], r: Readiness) -> int:
    return vp.commander.request_mode(FlightMode.AUTO_RTL, r, vp.t_s)


# ----------------------------------------------------------------- missions
def mission_start(vp: VirtualPixhawk, ln: Link, p: list[float], r: Readiness) -> int:
    """MISSION_START: param1 first item; DENIED without a mission (PX4)."""
    if not vp.mission.items:
        return md.DENIED
    if math.isfinite(p[0]) and p[0] >= 0 and vp.mission.set_current(int(p[0])):
        vp.navigator.set_current(int(p[0]))
    vp._load_mission()
    return vp.commander.request_mode(FlightMode.AUTO_MISSION, r, vp.t_s)


def do_change_speed(vp: VirtualPixhawk, ln: Link, p: list[float], r: Readiness) -> int:
    """DO_CHANGE_SPEED: as the mission item, for the mission being flown (PX4 navigator)."""
    if not _finite(*p[:2]) or int(p[0]) not in (0, 1, 2, 3):
        return md.DENIED
    vp.navigator.change_speed(NavItem(0, 2, M.MAV_CMD_DO_CHANGE_SPEED, p[0], p[1], p[2]))
    return md.ACCEPTED


def do_set_home(vp: VirtualPixhawk, ln: Link, p: list[float], r: Readiness) -> int:
    """DO_SET_HOME param1 = 1: home at the current position."""
    if p[0] == 1.0 and vp.position_valid:
        vp._set_home()
        return md.ACCEPTED
    return md.DENIED


# ----------------------------------------------------------------- messages and rates
def request_autopilot_capabilities(
    vp: VirtualPixhawk, ln: Link, p: list[float], r: Readiness
) -> int:
    ln.pack(vp._builder.autopilot_version())
    return md.ACCEPTED


def request_message(vp: VirtualPixhawk, ln: Link, p: list[float], r: Readiness) -> int:
    """REQUEST_MESSAGE param1 message id: one copy on this link (DENIED if unknown)."""
    if not math.isfinite(p[0]) or int(p[0]) not in KNOWN_STREAMS:
        return md.DENIED
    mid = int(p[0])
    if mid == M.MAVLINK_MSG_ID_MISSION_CURRENT:
        ln.pack(vp.mission.mission_current_message())
        return md.ACCEPTED
    msg = vp._builder.build(mid, vp._snapshot())
    if msg is None:
        return md.DENIED
    ln.pack(msg)
    return md.ACCEPTED


def set_message_interval(vp: VirtualPixhawk, ln: Link, p: list[float], r: Readiness) -> int:
    """SET_MESSAGE_INTERVAL param1 id, param2 interval [us] (-1 off, 0 default)."""
    if not _finite(p[0], p[1]):
        return md.FAILED
    return md.ACCEPTED if ln.scheduler.set_interval(int(p[0]), p[1]) else md.FAILED


def get_message_interval(vp: VirtualPixhawk, ln: Link, p: list[float], r: Readiness) -> int:
    if not math.isfinite(p[0]):
        return md.FAILED
    mid = int(p[0])
    ln.pack(vp._builder.mav.message_interval_encode(mid, ln.scheduler.interval_us(mid)))
    return md.ACCEPTED


#: MAV_CMD -> handler; anything else is UNSUPPORTED (PX4's answer to an unknown command)
HANDLERS: dict[int, Handler] = {
    M.MAV_CMD_COMPONENT_ARM_DISARM: arm_disarm,
    M.MAV_CMD_DO_SET_MODE: do_set_mode,
    M.MAV_CMD_NAV_TAKEOFF: nav_takeoff,
    M.MAV_CMD_NAV_LAND: nav_land,
    M.MAV_CMD_NAV_RETURN_TO_LAUNCH: nav_return_to_launch,
    M.MAV_CMD_MISSION_START: mission_start,
    M.MAV_CMD_DO_CHANGE_SPEED: do_change_speed,
    M.MAV_CMD_DO_SET_HOME: do_set_home,
    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: request_autopilot_capabilities,
    M.MAV_CMD_REQUEST_MESSAGE: request_message,
    M.MAV_CMD_SET_MESSAGE_INTERVAL: set_message_interval,
    M.MAV_CMD_GET_MESSAGE_INTERVAL: get_message_interval,
}


def execute(vp: VirtualPixhawk, ln: Link, cmd: int, p: list[float]) -> int | None:
    """Run command ``cmd`` with params ``p`` (7 floats); returns the MAV_RESULT (None: send
    no COMMAND_ACK). MAV_CMD_DO_SET_MISSION_CURRENT is UNSUPPORTED, as on PX4 v1.14.3 (the
    MISSION_SET_CURRENT message sets the current item)."""
    handler = HANDLERS.get(cmd)
    if handler is None:
        return md.UNSUPPORTED
    return handler(vp, ln, p, vp._readiness())
