"""Mission <-> MISSION_ITEM_INT-equivalent records (pure: no sockets, no pymavlink).

:func:`mission_to_items` turns a validated :class:`~autopilot.mission.schema.Mission`
into the list PX4 flies in AUTO.MISSION; :func:`items_to_mission` turns a downloaded list
back into a mission, and :func:`mission_to_yaml` writes it as our YAML (which
:func:`autopilot.mission.load_mission_text` reads and validates again).

Mapping (``docs/missions.md``, "MAVLink item mapping"):

=============  ===========================================================================
item 0         DO_CHANGE_SPEED(ground speed, ``defaults.cruise_speed_m_s``), MAV_FRAME_MISSION
``takeoff``    NAV_TAKEOFF at the current horizontal position, z = ``altitude_m``,
               param4 = yaw [deg, compass heading]
``goto``       [DO_CHANGE_SPEED if the speed changes] NAV_WAYPOINT: param1 = ``hold_s``,
               param2 = acceptance radius, param4 = yaw heading
``step``       NAV_WAYPOINT at the jump target, param1 = ``hold_s`` (PX4 flies it at its
               own speed: the exact jump exists only in the offboard reference)
``path``       [DO_CHANGE_SPEED] one NAV_WAYPOINT per point (hold 0, the last one ``hold_s``)
``hover``      NAV_WAYPOINT at the current position, param1 = ``duration_s``
``land``       NAV_LAND at the current horizontal position, z = 0
``rtl``        [DO_CHANGE_SPEED] NAV_RETURN_TO_LAUNCH, MAV_FRAME_MISSION (no position)
``command``    the command verbatim: MAV_FRAME_MISSION with params 5..7 as x, y, z, or
               (DO_SET_ROI_LOCATION, DO_SET_ROI mode 3) GLOBAL_RELATIVE_ALT_INT at the
               location
=============  ===========================================================================

Fences (MAV_MISSION_TYPE_FENCE, :func:`fence_to_items`): each polygon as its vertices,
NAV_FENCE_POLYGON_VERTEX_INCLUSION (5001) / _EXCLUSION (5002) with param1 = vertex count;
each circle as NAV_FENCE_CIRCLE_INCLUSION (5003) / _EXCLUSION (5004) with param1 =
radius [m]; all in MAV_FRAME_GLOBAL_INT (PX4 stores and returns them so). Rally points
(MAV_MISSION_TYPE_RALLY, :func:`rally_to_items`): NAV_RALLY_POINT (5100) in
GLOBAL_RELATIVE_ALT_INT, z = altitude above home.

DO_CHANGE_SPEED is not a pass-through item: it IS our speed. On decoding, its ground
speed (param2 > 0) becomes the ``speed_m_s`` of the following moves (and the first one
``defaults.cruise_speed_m_s``), so the offboard reference flies the speed PX4 would.

Navigation items with a position use MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: ``x``/``y`` are
latitude/longitude in 1e-7 deg, ``z`` the altitude [m] above home. Local positions are
converted around home with :func:`autopilot.frames.ned_to_geodetic` /
:func:`autopilot.frames.geodetic_to_ned` (after :func:`autopilot.frames.enu_to_ned`).
Yaw always carries the effective heading (the same heading the offboard reference flies),
so that PX4 and the daemon point the same way. Float fields are rounded to float32 as on
the wire, so a list survives upload/download bit for bit. Sequence numbers are contiguous
from 0 and exactly item 0 has ``current = 1`` (MAVSDK ``mission_raw`` requires both).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, replace

from autopilot import frames
from autopilot.mission.schema import (
    PASS_THROUGH,
    Command,
    Defaults,
    FenceCircle,
    FencePolygon,
    Geofence,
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
    yaw_from_enu_rad,
    yaw_to_enu_rad,
)
from autopilot.types import Vec3

# MAVLink enum values (common.xml)
MAV_FRAME_GLOBAL = 0
MAV_FRAME_MISSION = 2
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_FRAME_GLOBAL_INT = 5
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_LOITER_TIME = 19
MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION = 5001
MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION = 5002
MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION = 5003
MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION = 5004
MAV_CMD_NAV_RALLY_POINT = 5100
MAV_MISSION_TYPE_MISSION = 0
MAV_MISSION_TYPE_FENCE = 1
MAV_MISSION_TYPE_RALLY = 2
MAV_MISSION_TYPE_ALL = 255
MISSION_TYPE_NAMES = {0: "mission", 1: "fence", 2: "rally"}

#: What PX4 v1.14.3's mission manager (``MavlinkMissionManager::parse_mavlink_mission_item``)
#: accepts, per frame. Global frames 0/3 (and 5/6 in MISSION_ITEM_INT): these commands,
#: any other -> MAV_MISSION_UNSUPPORTED. MAV_FRAME_MISSION: the second set, any other ->
#: UNSUPPORTED. Any other frame (LOCAL_*, terrain 10/11, ...) -> UNSUPPORTED_FRAME.
#: Checked against the bundled SITL (e.g. RTL in frame 6 -> UNSUPPORTED, DO_GRIPPER in
#: frame 2 -> ACCEPTED, terrain frame 11 -> UNSUPPORTED_FRAME).
PX4_GLOBAL_FRAME_COMMANDS = frozenset(
    {16, 17, 19, 21, 22, 31, 80, 201, 195, 84, 85, 4501, 5000, 5001, 5002, 5003, 5004, 5100}
)
PX4_MISSION_FRAME_COMMANDS = frozenset(
    {177, 80, 201, 42600, 211, 178, 179, 183, 189, 2003, 203, 204, 205, 1000, 532, 1001,
     2000, 2001, 2500, 2501, 200, 206, 260, 214, 530, 531, 3000, 93, 20, 196, 197, 112, 114}
)  # fmt: skip
PX4_ACCEPTED_FRAMES = frozenset({0, 2, 3, 5, 6})
#: Params PX4 v1.14.3 sends back for a positioned (global-frame) item
#: (``format_mavlink_mission_item``); the others come back as 0. E.g. DO_SET_ROI with mode 3
#: at a location is downloaded with param1 = 0 (observed on the bundled SITL).
PX4_RETURNED_PARAMS = {16: (1, 2, 4), 17: (3, 4), 19: (1, 2, 3, 4), 21: (2, 4), 22: (4,),
                       31: (1, 2, 4), 84: (4,), 85: (4,), 5001: (1, 3), 5002: (1, 3),
                       5003: (1, 3), 5004: (1, 3)}  # fmt: skip
FENCE_COMMANDS = frozenset({5001, 5002, 5003, 5004, 5000})

#: Commands this module writes and reads back.
NAV_COMMANDS = (
    MAV_CMD_NAV_WAYPOINT,
    MAV_CMD_NAV_LOITER_TIME,
    MAV_CMD_NAV_RETURN_TO_LAUNCH,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_TAKEOFF,
)
DO_COMMANDS = (MAV_CMD_DO_CHANGE_SPEED,)

#: Equivalence tolerances of :func:`items_equivalent`: 1 LSB of 1e-7 deg, 1 mm, float32.
LATLON_TOL_E7 = 1
ALT_TOL_M = 1e-3


@dataclass(frozen=True, slots=True)
class MissionItemInt:
    """One MISSION_ITEM_INT (fields and units as in the MAVLink message).

    Attributes
    ----------
    seq : int
        Index, contiguous from 0.
    frame : int
        MAV_FRAME_* (6 GLOBAL_RELATIVE_ALT_INT for positions, 2 MISSION otherwise).
    command : int
        MAV_CMD_*.
    current : int
        1 for the first item, else 0.
    autocontinue : int
        1: continue to the next item automatically.
    param1, param2, param3, param4 : float
        Command parameters (float32 values; NaN allowed where MAVLink allows it).
    x, y : int
        Latitude / longitude [1e-7 deg] for global frames, else 0.
    z : float
        Altitude [m] (relative to home in GLOBAL_RELATIVE_ALT_INT).
    mission_type : int
        MAV_MISSION_TYPE (0 = mission).
    """

    seq: int
    frame: int
    command: int
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    mission_type: int = MAV_MISSION_TYPE_MISSION


def px4_returned_form(it: MissionItemInt) -> MissionItemInt:
    """``it`` as PX4 sends it back on download (params PX4 does not keep zeroed)."""
    if it.frame == MAV_FRAME_MISSION:
        return it
    keep = PX4_RETURNED_PARAMS.get(it.command, ())
    return replace(it, **{f"param{k}": 0.0 for k in (1, 2, 3, 4) if k not in keep})


def f32(v: float) -> float:
    """Round ``v`` to the nearest float32 (as MAVLink carries params and z)."""
    return struct.unpack("<f", struct.pack("<f", v))[0]


def f32_shortest(v: float) -> float:
    """The shortest decimal with the same float32 as ``v`` (0.2, not 0.20000000298...).

    Used when decoding MAVLink's float32 fields, so that a downloaded mission reads as it
    was written; encoding the result again gives the very same float32.
    """
    if not math.isfinite(v):
        return v
    try:
        x = f32(v)
    except OverflowError:  # beyond float32: nothing to shorten
        return v
    for digits in range(1, 10):
        c = float(f"{x:.{digits}g}")
        try:
            if f32(c) == x:
                return c
        except OverflowError:  # rounded past the largest float32
            continue
    return x  # pragma: no cover - 9 significant digits always round-trip a float32


def _deg_e7(v: float) -> int:
    return int(round(v * 1e7))


# --------------------------------------------------------------------------- encode
def mission_to_items(
    mission: Mission, home: Home | None = None, start_pos_enu_m: Vec3 | None = None
) -> tuple[MissionItemInt, ...]:
    """Encode ``mission`` as MISSION_ITEM_INT records (see module docstring).

    Parameters
    ----------
    mission : Mission
        Validated mission.
    home : Home | None
        Home to convert local positions around; default ``mission.home``.
    start_pos_enu_m : Vec3 | None
        Vehicle position [m, ENU from home] before the first item (default: home on the
        ground, (0, 0, 0)); required for ``start: airborne`` missions whose first item
        has no position.

    Raises
    ------
    ValueError
        If no home is known, or an airborne mission needs the unknown start position.
    """
    h = home or mission.home
    if h is None:
        raise ValueError(
            f"mission '{mission.name}' has no home: pass the vehicle's home to convert it"
        )
    d = mission.defaults
    frame = mission.frame
    out: list[dict] = []

    def geo(p: Vec3) -> tuple[int, int, float]:
        lat, lon, _alt = frames.ned_to_geodetic(frames.enu_to_ned(p), h.lat_deg, h.lon_deg, 0.0)
        return _deg_e7(lat), _deg_e7(lon), f32(p[2])

    def nav(cmd: int, p: Vec3, p1: float = 0.0, p2: float = 0.0, p4: float = 0.0) -> None:
        x, y, z = geo(p)
        out.append(
            dict(
                frame=MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                command=cmd,
                param1=f32(p1),
                param2=f32(p2),
                param4=f32(p4),
                x=x,
                y=y,
                z=z,
            )
        )

    def speed(v: float) -> None:
        out.append(
            dict(
                frame=MAV_FRAME_MISSION,
                command=MAV_CMD_DO_CHANGE_SPEED,
                param1=1.0,  # ground speed
                param2=f32(v),
                param3=-1.0,  # throttle unchanged
            )
        )

    if start_pos_enu_m is not None:
        cur: Vec3 | None = start_pos_enu_m
    else:
        cur = (0.0, 0.0, 0.0) if mission.start == "ground" else None
    yaw_enu = yaw_to_enu_rad(frame, d.yaw_deg)
    cur_speed = d.cruise_speed_m_s
    speed(cur_speed)

    def heading(yaw_deg: float | None) -> float:
        nonlocal yaw_enu
        if yaw_deg is not None:
            yaw_enu = yaw_to_enu_rad(frame, yaw_deg)
        return _heading_deg(yaw_enu)

    def change_speed(v: float | None) -> None:
        nonlocal cur_speed
        v = v or d.cruise_speed_m_s
        if f32(v) != f32(cur_speed):
            speed(v)
            cur_speed = v

    def pos(p) -> Vec3:
        q = position_to_enu(mission, p, h)
        assert q is not None
        return q

    def here(index: int, kind: str) -> Vec3:
        if cur is None:
            raise ValueError(
                f"item {index} ({kind}) needs the vehicle's position: the mission starts "
                "airborne; pass start_pos_enu_m"
            )
        return cur

    for index, item in enumerate(mission.items):
        if isinstance(item, Takeoff):
            c = here(index, "takeoff")
            cur = (c[0], c[1], item.altitude_m)
            nav(MAV_CMD_NAV_TAKEOFF, cur, p4=heading(item.yaw_deg))
        elif isinstance(item, Goto):
            change_speed(item.speed_m_s)
            cur = pos(item.position)
            acc = item.acceptance_radius_m or d.acceptance_radius_m
            nav(MAV_CMD_NAV_WAYPOINT, cur, item.hold_s, acc, heading(item.yaw_deg))
        elif isinstance(item, Step):
            if item.to is not None:
                cur = pos(item.to)
            else:
                dd = offset_to_enu(mission, item.by)  # type: ignore[arg-type]
                c = here(index, "step by")
                cur = (c[0] + dd[0], c[1] + dd[1], c[2] + dd[2])
            nav(
                MAV_CMD_NAV_WAYPOINT, cur, item.hold_s, d.acceptance_radius_m, heading(item.yaw_deg)
            )
        elif isinstance(item, PathItem):
            change_speed(item.speed_m_s)
            acc = item.acceptance_radius_m or d.acceptance_radius_m
            hd = heading(item.yaw_deg)
            for j, pt in enumerate(item.points):
                cur = pos(pt)
                hold = item.hold_s if j == len(item.points) - 1 else 0.0
                nav(MAV_CMD_NAV_WAYPOINT, cur, hold, acc, hd)
        elif isinstance(item, Hover):
            c = here(index, "hover")
            nav(MAV_CMD_NAV_WAYPOINT, c, item.duration_s, d.acceptance_radius_m, heading(None))
        elif isinstance(item, Land):
            c = here(index, "land")
            cur = (c[0], c[1], 0.0)
            nav(MAV_CMD_NAV_LAND, cur, p4=heading(None))
        elif isinstance(item, Rtl):
            change_speed(item.speed_m_s)
            out.append(dict(frame=MAV_FRAME_MISSION, command=MAV_CMD_NAV_RETURN_TO_LAUNCH))
            cur = (0.0, 0.0, 0.0)
        elif isinstance(item, Command):
            out.append(_command_fields(item, pos, geo))
    return tuple(
        MissionItemInt(seq=i, current=1 if i == 0 else 0, **fields) for i, fields in enumerate(out)
    )


def _nan(v: float | None) -> float:
    return math.nan if v is None else float(v)


def _command_fields(item: Command, pos, geo) -> dict:
    pr = [_nan(v) for v in item.params]
    fields = dict(
        command=item.id, param1=f32(pr[0]), param2=f32(pr[1]), param3=f32(pr[2]), param4=f32(pr[3])
    )
    if item.has_position:
        x, y, z = geo(pos(tuple(pr[4:7])))
        return dict(fields, frame=MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, x=x, y=y, z=z)
    x = int(round(pr[4])) if math.isfinite(pr[4]) else 0
    y = int(round(pr[5])) if math.isfinite(pr[5]) else 0
    return dict(fields, frame=MAV_FRAME_MISSION, x=x, y=y, z=f32(pr[6]))


def fence_to_items(mission: Mission, home: Home | None = None) -> tuple[MissionItemInt, ...]:
    """The mission's polygon and circle fences as MAV_MISSION_TYPE_FENCE items.

    Local-frame vertices are placed around ``home`` (default ``mission.home``). The
    radius / box / maximum altitude are not sent (PX4 has GF_MAX_HOR_DIST /
    GF_MAX_VER_DIST parameters for those, which this tool does not set).
    """
    g = mission.geofence
    if g is None or not (g.polygons or g.circles):
        return ()
    h = home or mission.home

    def latlon(pt: tuple[float, float]) -> tuple[int, int]:
        if mission.frame == "global":
            return _deg_e7(pt[0]), _deg_e7(pt[1])
        if h is None:
            raise ValueError("local-frame fences need a home to be placed on Earth")
        e, n = (pt[0], pt[1]) if mission.frame == "local_enu" else (pt[1], pt[0])
        lat, lon, _ = frames.ned_to_geodetic((n, e, 0.0), h.lat_deg, h.lon_deg, 0.0)
        return _deg_e7(lat), _deg_e7(lon)

    out: list[dict] = []
    for poly in g.polygons:
        cmd = (MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION if poly.inclusion
               else MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION)  # fmt: skip
        for v in poly.points:
            x, y = latlon(v)
            out.append(dict(command=cmd, param1=float(len(poly.points)), x=x, y=y))
    for c in g.circles:
        cmd = (
            MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
            if c.inclusion
            else MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
        )
        x, y = latlon(c.center)
        out.append(dict(command=cmd, param1=f32(c.radius_m), x=x, y=y))
    return tuple(
        MissionItemInt(seq=i, frame=MAV_FRAME_GLOBAL_INT, current=1 if i == 0 else 0,
                       autocontinue=0, mission_type=MAV_MISSION_TYPE_FENCE, **f)
        for i, f in enumerate(out)
    )  # fmt: skip


def rally_to_items(mission: Mission, home: Home | None = None) -> tuple[MissionItemInt, ...]:
    """The mission's rally points as MAV_MISSION_TYPE_RALLY items (NAV_RALLY_POINT)."""
    if not mission.rally:
        return ()
    h = home or mission.home
    out = []
    for i, pt in enumerate(mission.rally):
        if mission.frame == "global":
            x, y, z = _deg_e7(pt[0]), _deg_e7(pt[1]), f32(pt[2])
        else:
            if h is None:
                raise ValueError("local-frame rally points need a home to be placed on Earth")
            p = position_to_enu(mission, pt, h)
            assert p is not None
            lat, lon, _ = frames.ned_to_geodetic(frames.enu_to_ned(p), h.lat_deg, h.lon_deg, 0.0)
            x, y, z = _deg_e7(lat), _deg_e7(lon), f32(p[2])
        out.append(
            MissionItemInt(seq=i, frame=MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                           command=MAV_CMD_NAV_RALLY_POINT, current=1 if i == 0 else 0,
                           autocontinue=0, x=x, y=y, z=z, mission_type=MAV_MISSION_TYPE_RALLY)
        )  # fmt: skip
    return tuple(out)


def items_to_fence(
    items: list[MissionItemInt] | tuple[MissionItemInt, ...],
) -> tuple[tuple[FencePolygon, ...], tuple[FenceCircle, ...]]:
    """FENCE items -> (polygons, circles) in the ``global`` frame; raises :class:`ItemsError`.

    Consecutive vertices of one kind form a polygon of param1 vertices (PX4's encoding).
    """
    polys: list[FencePolygon] = []
    circles: list[FenceCircle] = []
    i = 0
    items = list(items)
    while i < len(items):
        it = items[i]
        if it.command in (5001, 5002):
            n = int(round(it.param1))
            group = items[i : i + n]
            if n < 3 or len(group) < n or any(g.command != it.command for g in group):
                raise ItemsError(
                    f"fence item {it.seq}: polygon of {n} vertices is not followed by "
                    f"{n} vertices of the same kind"
                )
            pts = tuple((g.x / 1e7, g.y / 1e7) for g in group)
            polys.append(FencePolygon(inclusion=it.command == 5001, points=pts))
            i += n
        elif it.command in (5003, 5004):
            circles.append(FenceCircle(it.command == 5003, (it.x / 1e7, it.y / 1e7),
                                       f32_shortest(it.param1)))  # fmt: skip
            i += 1
        else:
            raise ItemsError(f"fence item {it.seq}: command {it.command} is not a fence")
    return tuple(polys), tuple(circles)


def items_to_rally(
    items: list[MissionItemInt] | tuple[MissionItemInt, ...],
) -> tuple[tuple[float, float, float], ...]:
    """RALLY items -> (lat_deg, lon_deg, alt_m) points (z as the vehicle reports it)."""
    out = []
    for it in items:
        if it.command != MAV_CMD_NAV_RALLY_POINT:
            raise ItemsError(f"rally item {it.seq}: command {it.command} is not a rally point")
        out.append((it.x / 1e7, it.y / 1e7, f32_shortest(it.z)))
    return tuple(out)


def with_fence_and_rally(
    mission: Mission,
    polygons: tuple[FencePolygon, ...],
    circles: tuple[FenceCircle, ...],
    rally: tuple[tuple[float, float, float], ...],
) -> Mission:
    """``mission`` (``global`` frame) with these fences and rally points added."""
    g = mission.geofence
    if polygons or circles:
        g = (replace(g, polygons=polygons, circles=circles) if g is not None
             else Geofence(polygons=polygons, circles=circles))  # fmt: skip
    return replace(mission, geofence=g, rally=rally)


def _heading_deg(yaw_enu_rad: float) -> float:
    """psi (ENU) -> compass heading [deg] in [0, 360)."""
    return math.degrees(frames.yaw_enu_to_ned(yaw_enu_rad)) % 360.0


# --------------------------------------------------------------------------- decode
class ItemsError(ValueError):
    """A downloaded/imported item list that cannot be turned into our mission."""


def items_to_mission(
    items: list[MissionItemInt] | tuple[MissionItemInt, ...],
    home: Home | None,
    frame: str = "global",
    name: str = "downloaded",
    cruise_speed_m_s: float | None = None,
    origins: list[int] | None = None,
) -> Mission:
    """Decode MISSION_ITEM_INT records into a :class:`Mission` (see module docstring).

    Parameters
    ----------
    items : sequence of MissionItemInt
        Contiguous items (as downloaded).
    home : Home | None
        Vehicle home; required for ``local_*`` output frames and GLOBAL_INT (AMSL) items.
    frame : "global" | "local_enu" | "local_ned"
        Frame of the positions of the returned mission.
    name : str
        Mission name.
    cruise_speed_m_s : float | None
        Cruise speed [m/s] if the items set none (no DO_CHANGE_SPEED); default 1 m/s.
    origins : list[int] | None
        If given, filled with the ``seq`` of the item each mission item came from (one
        entry per ``Mission.items`` entry), so that callers can locate problems.

    Raises
    ------
    ItemsError
        Unsupported command or frame, or a missing home.
    """
    if frame not in ("global", "local_enu", "local_ned"):
        raise ItemsError(f"unknown frame {frame!r}")
    if frame != "global" and home is None:
        raise ItemsError(f"frame {frame!r} needs the vehicle's home")
    seqs = [it.seq for it in items]
    if seqs != list(range(len(items))):
        raise ItemsError(f"sequence numbers are not contiguous from 0: {seqs}")
    cruise: float | None = None
    acc_default: float | None = None
    cur_speed: float | None = None
    # first pass: defaults (first speed before any motion, first acceptance radius)
    for it in items:
        if it.command == MAV_CMD_DO_CHANGE_SPEED and cruise is None and it.param2 > 0:
            cruise = f32_shortest(it.param2)
        if it.command == MAV_CMD_NAV_WAYPOINT and acc_default is None and it.param2 > 0:
            acc_default = f32_shortest(it.param2)
    defaults = Defaults(
        cruise_speed_m_s=cruise or cruise_speed_m_s or Defaults().cruise_speed_m_s,
        acceptance_radius_m=acc_default or Defaults().acceptance_radius_m,
        yaw_deg=0.0,
    )
    cruise = defaults.cruise_speed_m_s
    cur_speed = cruise
    out: list = []
    cur_h: tuple[float, float] | None = None  # (lat, lon) of the current position
    cur_alt = 0.0
    first_nav = True
    start = "ground"
    first_yaw: float | None = None

    def to_frame(lat: float, lon: float, alt_rel: float) -> tuple[float, float, float]:
        if frame == "global":
            return (lat, lon, alt_rel)
        assert home is not None
        ned = frames.geodetic_to_ned(lat, lon, 0.0, home.lat_deg, home.lon_deg, 0.0)
        ned = (ned[0], ned[1], -alt_rel)
        if frame == "local_ned":
            return ned
        return frames.ned_to_enu(ned)

    def yaw_of(p4: float) -> float | None:
        if not math.isfinite(p4):
            return None
        return _heading_to_frame(frame, f32_shortest(p4))

    n_out = 0

    def note(seq: int) -> None:
        nonlocal n_out
        if origins is not None:
            origins.extend([seq] * (len(out) - n_out))
        n_out = len(out)

    for it in items:
        note(it.seq - 1 if it.seq else 0)
        cmd = it.command
        if cmd in PASS_THROUGH:
            out.append(_decode_command(it, home, to_frame))
            continue
        if cmd in DO_COMMANDS:
            if it.frame != MAV_FRAME_MISSION and it.frame not in _GLOBAL_FRAMES:
                raise ItemsError(f"item {it.seq}: unsupported frame {it.frame} for DO command")
            if it.param2 > 0:
                cur_speed = f32_shortest(it.param2)
            continue
        if cmd == MAV_CMD_NAV_RETURN_TO_LAUNCH:
            out.append(Rtl(speed_m_s=None if cur_speed == cruise else cur_speed))
            cur_h, cur_alt = None, 0.0
            continue
        if cmd not in NAV_COMMANDS:
            raise ItemsError(f"item {it.seq}: command {cmd} is not supported")
        if it.frame not in _GLOBAL_FRAMES:
            raise ItemsError(f"item {it.seq}: unsupported frame {it.frame} for command {cmd}")
        lat, lon = it.x / 1e7, it.y / 1e7
        alt = f32_shortest(it.z)
        if it.frame == MAV_FRAME_GLOBAL_INT:
            if home is None:
                raise ItemsError(f"item {it.seq}: AMSL altitude (GLOBAL_INT) needs the home")
            alt -= home.alt_m
        yaw = yaw_of(it.param4)
        if first_nav:
            start = "ground" if cmd == MAV_CMD_NAV_TAKEOFF else "airborne"
            first_yaw = yaw
            first_nav = False
        if cmd == MAV_CMD_NAV_TAKEOFF:
            out.append(Takeoff(altitude_m=alt, yaw_deg=yaw))
            cur_alt = alt
            if it.x != 0 or it.y != 0:
                cur_h = (lat, lon)
        elif cmd in (MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_TIME):
            acc = f32_shortest(it.param2) if cmd == MAV_CMD_NAV_WAYPOINT else 0.0
            out.append(
                Goto(
                    position=to_frame(lat, lon, alt),
                    speed_m_s=None if cur_speed == cruise else cur_speed,
                    yaw_deg=yaw,
                    hold_s=max(0.0, f32_shortest(it.param1)),
                    acceptance_radius_m=acc
                    if acc > 0 and acc != defaults.acceptance_radius_m
                    else None,
                )
            )
            cur_h, cur_alt = (lat, lon), alt
        elif cmd == MAV_CMD_NAV_LAND:
            if (it.x != 0 or it.y != 0) and cur_h is not None and _moved(cur_h, (lat, lon)):
                out.append(
                    Goto(
                        position=to_frame(lat, lon, cur_alt),
                        speed_m_s=None if cur_speed == cruise else cur_speed,
                        yaw_deg=yaw,
                    )
                )
            out.append(Land())
            cur_alt = 0.0
    note(items[-1].seq if items else 0)
    if first_yaw is not None:
        defaults = replace(defaults, yaw_deg=first_yaw)
    return Mission(
        version=1,
        name=name,
        frame=frame,  # type: ignore[arg-type]
        items=tuple(out),
        home=home,
        start=start,  # type: ignore[arg-type]
        defaults=defaults,
        geofence=None,
        source=f"<{name}>",
    )


_GLOBAL_FRAMES = (MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MAV_FRAME_GLOBAL_INT)


def _decode_command(it: MissionItemInt, home: Home | None, to_frame) -> Command:
    """A pass-through item -> :class:`Command` (see :func:`_command_fields`)."""
    name = f"command {it.command}"
    p14 = [it.param1, it.param2, it.param3, it.param4]
    if it.command == 201 and it.frame in _GLOBAL_FRAMES:
        # DO_SET_ROI at a location: PX4 downloads it with param1 = 0, yet a positioned
        # DO_SET_ROI is MAV_ROI_LOCATION (PX4 accepts only that mode, or NONE, there)
        p14[0] = 3.0
    probe = Command(id=it.command, params=(*[_opt(v) for v in p14], 0.0, 0.0, 0.0))
    if probe.has_position:
        if it.frame not in _GLOBAL_FRAMES:
            raise ItemsError(
                f"item {it.seq}: {name} with a location needs a global frame "
                f"(0, 3, 5 or 6), got frame {it.frame}"
            )
        alt = f32_shortest(it.z)
        if it.frame == MAV_FRAME_GLOBAL_INT:
            if home is None or home.alt_m is None:
                raise ItemsError(f"item {it.seq}: AMSL altitude (frame {it.frame}) needs the "
                                 "home altitude")  # fmt: skip
            alt -= home.alt_m
        p57 = tuple(float(v) for v in to_frame(it.x / 1e7, it.y / 1e7, alt))
    else:
        if it.frame != MAV_FRAME_MISSION:
            raise ItemsError(
                f"item {it.seq}: {name} must be in MAV_FRAME_MISSION (2), got frame "
                f"{it.frame} (PX4 answers MAV_MISSION_UNSUPPORTED)"
            )
        p57 = (float(it.x), float(it.y), _opt(it.z))
    return Command(id=it.command, params=(*[_opt(v) for v in p14], *p57))  # type: ignore[arg-type]


def _opt(v: float) -> float | None:
    return f32_shortest(v) if math.isfinite(v) else None


def _moved(a: tuple[float, float], b: tuple[float, float]) -> bool:
    return abs(a[0] - b[0]) > 1.5e-7 or abs(a[1] - b[1]) > 1.5e-7


def _heading_to_frame(frame: str, heading_deg: float) -> float:
    """Compass heading [deg] -> the frame's yaw_deg convention."""
    if frame == "local_enu":
        return yaw_from_enu_rad("local_enu", frames.yaw_ned_to_enu(math.radians(heading_deg)))
    return heading_deg


# --------------------------------------------------------------------------- compare
def items_equivalent(
    a: list[MissionItemInt] | tuple[MissionItemInt, ...],
    b: list[MissionItemInt] | tuple[MissionItemInt, ...],
) -> list[str]:
    """Differences between two item lists beyond encoding precision (empty = equivalent).

    Latitude/longitude may differ by 1e-7 deg, altitude by 1 mm, params by float32
    rounding (relative 1e-6); yaw params compare modulo 360 deg; NaN equals NaN.
    """
    diffs: list[str] = []
    if len(a) != len(b):
        diffs.append(f"{len(a)} items vs {len(b)} items")
    for ia, ib in zip(a, b, strict=False):
        for name in ("seq", "frame", "command", "current", "autocontinue", "mission_type"):
            if getattr(ia, name) != getattr(ib, name):
                diffs.append(f"item {ia.seq}: {name} {getattr(ia, name)} != {getattr(ib, name)}")
        if abs(ia.x - ib.x) > LATLON_TOL_E7 or abs(ia.y - ib.y) > LATLON_TOL_E7:
            diffs.append(f"item {ia.seq}: position ({ia.x}, {ia.y}) != ({ib.x}, {ib.y})")
        if abs(ia.z - ib.z) > ALT_TOL_M:
            diffs.append(f"item {ia.seq}: z {ia.z} != {ib.z}")
        for k in (1, 2, 3, 4):
            pa, pb = getattr(ia, f"param{k}"), getattr(ib, f"param{k}")
            if math.isnan(pa) and math.isnan(pb):
                continue
            if k == 4 and ia.command in NAV_COMMANDS:
                delta = abs((pa - pb + 180.0) % 360.0 - 180.0)
            else:
                delta = abs(pa - pb)
            if not delta <= 1e-6 * max(1.0, abs(pa), abs(pb)):
                diffs.append(f"item {ia.seq}: param{k} {pa} != {pb}")
    return diffs


# --------------------------------------------------------------------------- YAML out
def mission_to_yaml(mission: Mission) -> str:
    """Our YAML for ``mission`` (loadable by :func:`autopilot.mission.load_mission_text`)."""
    lines = [
        f"# {mission.name}: written by autopilot.mission.mavlink_items",
        "version: 1",
        f"name: {_q(mission.name)}",
        f"frame: {mission.frame}",
    ]
    if mission.home is not None:
        h = mission.home
        alt = "null" if h.alt_m is None else _n(h.alt_m)
        lines.append(f"home: {{lat_deg: {_n(h.lat_deg)}, lon_deg: {_n(h.lon_deg)}, alt_m: {alt}}}")
    lines.append(f"start: {mission.start}")
    d = mission.defaults
    lines.append("defaults:")
    for key in (
        "cruise_speed_m_s",
        "climb_speed_m_s",
        "land_speed_m_s",
        "acceptance_radius_m",
        "yaw_deg",
        "max_speed_m_s",
    ):
        lines.append(f"  {key}: {_n(getattr(d, key))}")
    if d.controller is not None:
        gains = ", ".join(f"{_q(k)}: {_n(v)}" for k, v in d.controller.gains.items())
        lines.append(f"  controller: {{name: {_q(d.controller.name)}, gains: {{{gains}}}}}")
    g = mission.geofence
    if g is not None:
        lines.append("geofence:")
        if math.isfinite(g.max_altitude_m):
            lines.append(f"  max_altitude_m: {_n(g.max_altitude_m)}")
        if g.radius_m is not None:
            lines.append(f"  radius_m: {_n(g.radius_m)}")
        if g.box is not None:
            e, n = g.box.east_m, g.box.north_m
            lines.append(
                f"  box: {{east_m: [{_n(e[0])}, {_n(e[1])}], north_m: [{_n(n[0])}, {_n(n[1])}]}}"
            )
        if g.polygons:
            lines.append("  polygons:")
            for poly in g.polygons:
                pts = ", ".join(_vec(v) for v in poly.points)
                lines.append(f"    - {{inclusion: {_n(poly.inclusion)}, points: [{pts}]}}")
        if g.circles:
            lines.append("  circles:")
            for c in g.circles:
                lines.append(
                    f"    - {{inclusion: {_n(c.inclusion)}, center: {_vec(c.center)}, "
                    f"radius_m: {_n(c.radius_m)}}}"
                )
    if mission.rally:
        lines.append("rally:")
        for pt in mission.rally:
            lines.append(f"  - {_vec(pt)}")
    lines.append("items:")
    for item in mission.items:
        lines.append("  " + _item_yaml(item))
    return "\n".join(lines) + "\n"


def _item_yaml(item) -> str:
    from autopilot.mission.schema import KIND_OF

    kind = KIND_OF[type(item)]
    if isinstance(item, Command):
        return f"- command: {{id: {item.id}, params: {_vec(item.params)}}}  # {item.name}"
    fields = []
    for name in item.__dataclass_fields__:
        v = getattr(item, name)
        if v is None:
            continue
        if name == "hold_s" and v == 0.0:
            continue
        if isinstance(v, tuple) and v and isinstance(v[0], tuple):
            fields.append(f"{name}: [" + ", ".join(_vec(p) for p in v) + "]")
        elif isinstance(v, tuple):
            fields.append(f"{name}: {_vec(v)}")
        else:
            fields.append(f"{name}: {_n(v)}")
    if not fields:
        return f"- {kind}"
    return f"- {kind}: {{{', '.join(fields)}}}"


def _vec(v) -> str:
    return "[" + ", ".join(_n(x) for x in v) + "]"


def _n(v: float | None) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    r = repr(float(v))
    if "e" in r and "." not in r:  # YAML 1.1 needs a dot in an exponent float
        r = r.replace("e", ".0e")
    return r


def _q(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'
