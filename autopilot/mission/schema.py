"""Mission YAML -> validated, frozen :class:`Mission` (see ``docs/missions.md``).

Reading, composing and the dataclass building are :mod:`autopilot.yamlio`'s (tabs,
duplicate keys, aliases, merge keys, non-UTF-8 and files over 1 MiB are refused there,
and unknown keys get a did-you-mean). This module adds, by composition, what is
specific to missions: the item list (one-key mappings ``- goto: {...}`` or bare
``- land``), and the semantic checks that need the whole mission (first item on the
ground, speeds against the maximum, waypoints against the geofence and the maximum
altitude). Every problem is reported as a :class:`autopilot.yamlio.ConfigIssue`
(``file:line:column: key.path: message``) and all of them are raised together in one
:class:`autopilot.yamlio.ConfigError`.

Positions are given in the mission's ``frame``:

* ``local_enu`` -- (east, north, up) [m] from home, the thesis's frame;
* ``local_ned`` -- (north, east, down) [m] from home, MAVLink's local frame;
* ``global``    -- (lat_deg, lon_deg, alt_m) with ``alt_m`` above home (as
  MAV_FRAME_GLOBAL_RELATIVE_ALT).

``yaw_deg`` follows the frame too: in ``local_enu`` it is the thesis's psi (0 = east,
counter-clockwise); in ``local_ned`` and ``global`` it is a compass heading (0 = north,
clockwise). :func:`item_yaw_enu_rad` converts (through :mod:`autopilot.frames`).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import pathlib
import typing
from dataclasses import dataclass, field
from typing import Literal

import yaml

from autopilot import frames
from autopilot.config import QuadConfig
from autopilot.control.registry import CONTROLLERS
from autopilot.types import Vec3
from autopilot.yamlio import (
    ConfigError,
    ConfigIssue,
    build_dataclass,
    compose_yaml,
    mapping_items,
    read_yaml_text,
    scalar_value,
)

POS = {"gt": 0.0}
NONNEG = {"ge": 0.0}

#: Highest speed [m/s] any mission may ask for, unless the caller configures a lower one:
#: the thesis (section 5.2) reports that reference speeds above 5 m/s destabilise the
#: SMC with the Table 4.2 gains.
MAX_SPEED_M_S = 5.0

#: Supported ``version`` values.
SUPPORTED_VERSIONS = (1,)

Frame = Literal["local_ned", "local_enu", "global"]


# --------------------------------------------------------------------------- records
@dataclass(frozen=True, slots=True)
class Home:
    """Home position (the origin of the local frames), WGS-84.

    Attributes
    ----------
    lat_deg, lon_deg : float
        Latitude / longitude [deg].
    alt_m : float | None
        Altitude [m] above mean sea level; None (``null``, as a QGC plan's null
        ``plannedHomePosition`` altitude) = the vehicle's home altitude at upload time.
        Mission altitudes are above home, so only AMSL conversions need it.
    """

    lat_deg: float = field(metadata={"ge": -90.0, "le": 90.0})
    lon_deg: float = field(metadata={"ge": -180.0, "le": 180.0})
    alt_m: float | None = 0.0


@dataclass(frozen=True, slots=True)
class ControllerSpec:
    """Controller to fly the mission with (offboard daemon), with optional gain overrides.

    Attributes
    ----------
    name : str
        Registry name (see ``autopilot/control/registry.py``), e.g. ``smc-nn``.
    gains : dict[str, float]
        ``key.path: value`` overrides of the airframe file's numbers, e.g.
        ``smc.x.alpha: 0.3`` (the keys of ``config/quad_thesis.yaml``, as ``--set``
        takes them). The loader checks that each key names a number of
        :class:`autopilot.config.QuadConfig` and that the value is within its limits.
    """

    name: str = field(default="smc-nn", metadata={"choices": tuple(CONTROLLERS)})
    gains: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class Defaults:
    """Values every item uses unless it says otherwise.

    Attributes
    ----------
    cruise_speed_m_s : float
        Speed [m/s] of ``goto`` and ``path`` items.
    climb_speed_m_s : float
        Peak vertical speed [m/s] of ``takeoff``.
    land_speed_m_s : float
        Peak descent speed [m/s] of ``land`` / ``rtl``.
    acceptance_radius_m : float
        Waypoint acceptance radius [m] (MAVLink NAV_WAYPOINT param2).
    yaw_deg : float
        Heading [deg] in the mission frame's convention (see module docstring).
    max_speed_m_s : float
        Highest speed [m/s] an item may ask for (capped by the loader's maximum).
    controller : ControllerSpec | None
        Controller for offboard flight; None = the daemon's default.
    """

    cruise_speed_m_s: float = field(default=1.0, metadata=POS)
    climb_speed_m_s: float = field(default=1.0, metadata=POS)
    land_speed_m_s: float = field(default=0.5, metadata=POS)
    acceptance_radius_m: float = field(default=0.3, metadata=POS)
    yaw_deg: float = 0.0
    max_speed_m_s: float = field(default=MAX_SPEED_M_S, metadata=POS)
    controller: ControllerSpec | None = None


@dataclass(frozen=True, slots=True)
class FenceBox:
    """Horizontal box around home [m]: ``east_m = [min, max]``, ``north_m = [min, max]``."""

    east_m: tuple[float, float]
    north_m: tuple[float, float]

    def __post_init__(self) -> None:
        for name, (lo, hi) in (("east_m", self.east_m), ("north_m", self.north_m)):
            if not lo < hi:
                raise ValueError(f"{name}: expected [min, max] with min < max, got [{lo}, {hi}]")


@dataclass(frozen=True, slots=True)
class FencePolygon:
    """A polygon fence (PX4 MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION / _EXCLUSION).

    Attributes
    ----------
    inclusion : bool
        True: the vehicle must stay inside; False: it must stay outside.
    points : tuple[tuple[float, float], ...]
        At least 3 vertices, horizontal positions in the mission frame: ``global``
        [lat_deg, lon_deg], ``local_enu`` [east_m, north_m], ``local_ned`` [north_m, east_m].
    """

    inclusion: bool
    points: tuple[tuple[float, float], ...] = field(metadata={"min_len": 3})


@dataclass(frozen=True, slots=True)
class FenceCircle:
    """A circular fence (MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION / _EXCLUSION).

    ``center`` is a horizontal position in the mission frame (as :class:`FencePolygon`
    points), ``radius_m`` [m] its radius.
    """

    inclusion: bool
    center: tuple[float, float]
    radius_m: float = field(metadata=POS)


@dataclass(frozen=True, slots=True)
class Geofence:
    """Fences: a maximum altitude, a radius or a box around home, polygons and circles.

    Attributes
    ----------
    max_altitude_m : float
        Highest allowed altitude [m] above home; absent (inf) = no altitude limit.
    radius_m : float | None
        Largest horizontal distance [m] from home.
    box : FenceBox | None
        Horizontal box around home (east/north [m]).
    polygons : tuple[FencePolygon, ...]
        Inclusion / exclusion polygons (uploaded as MAV_MISSION_TYPE_FENCE).
    circles : tuple[FenceCircle, ...]
        Inclusion / exclusion circles (uploaded as MAV_MISSION_TYPE_FENCE).

    A position is inside the fence when it is inside at least one inclusion area (if
    there is any), outside every exclusion area, within ``radius_m`` / ``box`` and below
    ``max_altitude_m`` (PX4's rule for polygons and circles, ``Geofence::checkPolygons``).
    The daemon's own offboard watchdog checks ``max_altitude_m``, ``radius_m`` and
    ``box`` only; polygons and circles are enforced by the vehicle (PX4's geofence) and
    checked against every waypoint by the validator.
    """

    max_altitude_m: float = field(default=math.inf, metadata=POS)
    radius_m: float | None = field(default=None, metadata=POS)
    box: FenceBox | None = None
    polygons: tuple[FencePolygon, ...] = ()
    circles: tuple[FenceCircle, ...] = ()

    def __post_init__(self) -> None:
        if self.radius_m is not None and self.box is not None:
            raise ValueError("expected at most one of 'radius_m' or 'box'")
        if (
            math.isinf(self.max_altitude_m)
            and self.radius_m is None
            and self.box is None
            and not self.polygons
            and not self.circles
        ):
            raise ValueError(
                "an empty geofence; expected at least one of max_altitude_m, radius_m, box, "
                "polygons, circles"
            )

    def horizontal_violation(self, east_m: float, north_m: float) -> str | None:
        """Why (east, north) [m from home] is outside the radius / box, or None if inside.

        Polygons and circles are not considered here (they need the home to be placed;
        see :func:`area_violation`).
        """
        if self.radius_m is not None:
            d = math.hypot(east_m, north_m)
            if d > self.radius_m:
                return f"{d:.2f} m from home, expected at most {self.radius_m:g} m (fence radius)"
            return None
        if self.box is None:
            return None
        (e0, e1), (n0, n1) = self.box.east_m, self.box.north_m
        if not (e0 <= east_m <= e1 and n0 <= north_m <= n1):
            return (
                f"(east {east_m:.2f}, north {north_m:.2f}) m is outside the fence box, expected "
                f"east in [{e0:g}, {e1:g}] and north in [{n0:g}, {n1:g}]"
            )
        return None


@dataclass(frozen=True, slots=True)
class Takeoff:
    """Vertical climb to ``altitude_m`` [m above home], smooth (min-jerk) profile.

    ``speed_m_s`` overrides ``defaults.climb_speed_m_s`` (peak vertical speed).
    """

    altitude_m: float = field(metadata=POS)
    yaw_deg: float | None = None
    speed_m_s: float | None = field(default=None, metadata=POS)


@dataclass(frozen=True, slots=True)
class Goto:
    """Smooth (min-jerk) move to ``position`` with peak speed ``speed_m_s``, then hold.

    Attributes
    ----------
    position : Vec3
        Target in the mission frame (see module docstring).
    speed_m_s : float | None
        Peak speed [m/s]; None = ``defaults.cruise_speed_m_s``.
    yaw_deg : float | None
        Heading at arrival (interpolated smoothly); None = keep the current one.
    hold_s : float
        Hold time [s] at the target (NAV_WAYPOINT param1).
    acceptance_radius_m : float | None
        None = ``defaults.acceptance_radius_m``.
    """

    position: tuple[float, float, float]
    speed_m_s: float | None = field(default=None, metadata=POS)
    yaw_deg: float | None = None
    hold_s: float = field(default=0.0, metadata=NONNEG)
    acceptance_radius_m: float | None = field(default=None, metadata=POS)


@dataclass(frozen=True, slots=True)
class Step:
    """Exact, instantaneous setpoint jump (thesis trajectory command 1), then hold.

    Exactly one of ``by`` (offset from the position held before, mission-frame axes
    [m]; not allowed in ``global``) or ``to`` (absolute, mission frame) is given.
    ``yaw_deg`` (None = keep) jumps too. ``hold_s`` [s] is the hold after the jump.
    """

    by: tuple[float, float, float] | None = None
    to: tuple[float, float, float] | None = None
    yaw_deg: float | None = None
    hold_s: float = field(default=0.0, metadata=NONNEG)

    def __post_init__(self) -> None:
        if (self.by is None) == (self.to is None):
            raise ValueError("expected exactly one of 'by' or 'to'")


@dataclass(frozen=True, slots=True)
class PathItem:
    """Continuous piecewise-linear reference through ``points`` at constant speed.

    The path starts at the position held before it; velocity changes direction
    abruptly at every point (thesis trajectory command 2). ``yaw_deg`` (None = keep)
    is applied at the start of the path; ``hold_s`` [s] is held at the last point.
    """

    points: tuple[tuple[float, float, float], ...] = field(metadata={"min_len": 1})
    speed_m_s: float | None = field(default=None, metadata=POS)
    yaw_deg: float | None = None
    hold_s: float = field(default=0.0, metadata=NONNEG)
    acceptance_radius_m: float | None = field(default=None, metadata=POS)


@dataclass(frozen=True, slots=True)
class Hover:
    """Hold the current position and heading for ``duration_s`` [s]."""

    duration_s: float = field(metadata=NONNEG)


@dataclass(frozen=True, slots=True)
class Land:
    """Smooth vertical descent to the ground (altitude 0 above home) and stay there."""

    speed_m_s: float | None = field(default=None, metadata=POS)


@dataclass(frozen=True, slots=True)
class Rtl:
    """Return to launch: smooth horizontal move to above home at cruise speed, then land."""

    speed_m_s: float | None = field(default=None, metadata=POS)


#: Commands a ``command`` item may carry: passed to the vehicle verbatim (our reference
#: generator does nothing for them, except NAV_DELAY, which holds for param1 seconds).
#: All are accepted by PX4 v1.14.3's mission manager (checked against the bundled SITL).
PASS_THROUGH: dict[int, str] = {
    93: "NAV_DELAY",
    195: "DO_SET_ROI_LOCATION",
    197: "DO_SET_ROI_NONE",
    201: "DO_SET_ROI",
    203: "DO_DIGICAM_CONTROL",
    206: "DO_SET_CAM_TRIGG_DIST",
    211: "DO_GRIPPER",
    214: "DO_SET_CAM_TRIGG_INTERVAL",
    2000: "IMAGE_START_CAPTURE",
    2001: "IMAGE_STOP_CAPTURE",
}
MAV_CMD_NAV_DELAY = 93
MAV_CMD_DO_SET_ROI_LOCATION = 195
MAV_CMD_DO_SET_ROI = 201
MAV_ROI_LOCATION = 3

P7 = tuple[float | None, float | None, float | None, float | None, float | None, float | None,
           float | None]  # fmt: skip


@dataclass(frozen=True, slots=True)
class Command:
    """A MAVLink command passed to the vehicle as it is (see :data:`PASS_THROUGH`).

    Attributes
    ----------
    id : int
        MAV_CMD number (one of :data:`PASS_THROUGH`).
    params : tuple of 7 float | None
        param1..param7 as in a QGC plan (``null`` = NaN). For the commands with a
        location (DO_SET_ROI_LOCATION, and DO_SET_ROI with param1 = 3 = MAV_ROI_LOCATION)
        params 5..7 are a position in the mission frame (``global``: lat_deg, lon_deg,
        altitude above home); for the others they are sent as MISSION_ITEM_INT x, y
        (rounded to integers, as MAV_FRAME_MISSION carries them) and z.

    Our reference does nothing for these items, except NAV_DELAY (param1 = delay [s]),
    which holds the current position for that time, as PX4 does.
    """

    id: int = field(metadata={"choices": tuple(PASS_THROUGH)})
    params: P7 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    @property
    def has_position(self) -> bool:
        """True when params 5..7 are a location (sent in a global frame)."""
        return self.id == MAV_CMD_DO_SET_ROI_LOCATION or (
            self.id == MAV_CMD_DO_SET_ROI and self.params[0] == MAV_ROI_LOCATION
        )

    @property
    def name(self) -> str:
        """MAV_CMD name without the prefix, e.g. ``DO_GRIPPER``."""
        return PASS_THROUGH.get(self.id, str(self.id))


Item = Takeoff | Goto | Step | PathItem | Hover | Land | Rtl | Command

#: YAML item kind -> record class
ITEM_KINDS: dict[str, type] = {
    "takeoff": Takeoff,
    "goto": Goto,
    "step": Step,
    "path": PathItem,
    "hover": Hover,
    "land": Land,
    "rtl": Rtl,
    "command": Command,
}
KIND_OF: dict[type, str] = {v: k for k, v in ITEM_KINDS.items()}


@dataclass(frozen=True, slots=True)
class Mission:
    """A validated mission. Build with :func:`load_mission` / :func:`load_mission_text`.

    Attributes
    ----------
    version : int
        Schema version (1).
    name : str
        Free-form name.
    frame : "local_ned" | "local_enu" | "global"
        Frame of every position and yaw in ``items``.
    items : tuple[Item, ...]
        What to fly, in order (at least one).
    home : Home | None
        Origin of the local frames; None = the vehicle's home when flown.
    start : "ground" | "airborne"
        Whether the vehicle starts landed (then the first item must be ``takeoff``).
    defaults : Defaults
        Speeds, acceptance radius, yaw, controller.
    geofence : Geofence | None
        Optional fence, checked by the validator.
    rally : tuple[Vec3, ...]
        Rally (safe) points in the mission frame, altitude above home (uploaded as
        MAV_MISSION_TYPE_RALLY, MAV_CMD_NAV_RALLY_POINT).
    source : str
        File name the mission was read from (not part of the YAML).
    """

    version: int
    name: str
    frame: Frame
    items: tuple[Item, ...]
    home: Home | None = None
    start: Literal["ground", "airborne"] = "ground"
    defaults: Defaults = Defaults()
    geofence: Geofence | None = None
    rally: tuple[tuple[float, float, float], ...] = ()
    source: str = "<mission>"


@dataclass(frozen=True, slots=True)
class _Top:
    """Top-level keys other than ``items`` (``items`` is listed for did-you-mean only)."""

    version: int
    name: str
    frame: Frame
    home: Home | None = None
    start: Literal["ground", "airborne"] = "ground"
    defaults: Defaults = Defaults()
    geofence: Geofence | None = None
    rally: tuple[tuple[float, float, float], ...] = ()
    items: int | None = None


# --------------------------------------------------------------------------- frames
def position_to_enu(mission: Mission, pos: Vec3, home: Home | None = None) -> Vec3 | None:
    """A mission-frame position -> ENU [m] from home (None if ``global`` without home)."""
    if mission.frame == "local_enu":
        return (float(pos[0]), float(pos[1]), float(pos[2]))
    if mission.frame == "local_ned":
        return frames.ned_to_enu(pos)
    h = home or mission.home
    if h is None:
        return None
    a = h.alt_m or 0.0  # altitudes are above home: the home's AMSL value cancels
    ned = frames.geodetic_to_ned(pos[0], pos[1], a + pos[2], h.lat_deg, h.lon_deg, a)
    return frames.ned_to_enu(ned)


def horizontal_to_enu(
    frame: str, pt: tuple[float, float], home: Home | None
) -> tuple[float, float] | None:
    """A mission-frame horizontal position (fence vertex, circle centre) -> (east, north) [m].

    ``global``: [lat_deg, lon_deg] around ``home`` (None if no home); ``local_enu``:
    [east, north]; ``local_ned``: [north, east].
    """
    if frame == "local_enu":
        return (float(pt[0]), float(pt[1]))
    if frame == "local_ned":
        return (float(pt[1]), float(pt[0]))
    if home is None:
        return None
    n, e, _ = frames.geodetic_to_ned(pt[0], pt[1], 0.0, home.lat_deg, home.lon_deg, 0.0)
    return (e, n)


def point_in_polygon(p: tuple[float, float], poly: list[tuple[float, float]]) -> bool:
    """Even-odd rule: is ``p`` inside the polygon ``poly`` (same 2-D coordinates)?"""
    inside = False
    x, y = p
    n = len(poly)
    for i in range(n):
        (x0, y0), (x1, y1) = poly[i], poly[(i + 1) % n]
        if (y0 > y) != (y1 > y) and x < x0 + (y - y0) * (x1 - x0) / (y1 - y0):
            inside = not inside
    return inside


def area_violation(
    frame: str, fence: Geofence, east_m: float, north_m: float, home: Home | None
) -> str | None:
    """Why (east, north) [m from home] breaks the polygon / circle fences (None if not).

    PX4's rule: inside at least one inclusion area (when there is one), outside every
    exclusion area. Areas that cannot be placed (``global`` without home) are skipped.
    """
    inclusion_seen, inside_inclusion = False, False
    for kind, idx, incl, inside in _areas(frame, fence, east_m, north_m, home):
        if incl:
            inclusion_seen = True
            inside_inclusion = inside_inclusion or inside
        elif inside:
            return f"inside exclusion fence geofence.{kind}[{idx}]"
    if inclusion_seen and not inside_inclusion:
        return "outside every inclusion fence (geofence.polygons / geofence.circles)"
    return None


def _areas(frame: str, fence: Geofence, e: float, n: float, home: Home | None):
    for i, poly in enumerate(fence.polygons):
        pts = [horizontal_to_enu(frame, v, home) for v in poly.points]
        if any(q is None for q in pts):
            continue
        yield "polygons", i, poly.inclusion, point_in_polygon((e, n), pts)  # type: ignore[arg-type]
    for i, c in enumerate(fence.circles):
        ctr = horizontal_to_enu(frame, c.center, home)
        if ctr is None:
            continue
        yield "circles", i, c.inclusion, math.hypot(e - ctr[0], n - ctr[1]) <= c.radius_m


def offset_to_enu(mission: Mission, delta: Vec3) -> Vec3:
    """A mission-frame offset (``step.by``) -> ENU [m] (local frames only)."""
    if mission.frame == "local_ned":
        return frames.ned_to_enu(delta)
    return (float(delta[0]), float(delta[1]), float(delta[2]))


def yaw_to_enu_rad(frame: str, yaw_deg: float) -> float:
    """Mission-frame heading [deg] -> thesis psi [rad] (ENU, 0 = east, CCW)."""
    if frame == "local_enu":
        return frames.wrap_pi(math.radians(yaw_deg))
    return frames.yaw_ned_to_enu(math.radians(yaw_deg))


def yaw_from_enu_rad(frame: str, psi_rad: float) -> float:
    """Thesis psi [rad] -> mission-frame heading [deg] (inverse of :func:`yaw_to_enu_rad`)."""
    if frame == "local_enu":
        return math.degrees(frames.wrap_pi(psi_rad))
    return math.degrees(frames.wrap_pi(frames.yaw_enu_to_ned(psi_rad)))


# --------------------------------------------------------------------------- loading
def load_mission(path: str | pathlib.Path, max_speed_m_s: float = MAX_SPEED_M_S) -> Mission:
    """Read and validate a mission file.

    Parameters
    ----------
    path : str | Path
        YAML file.
    max_speed_m_s : float
        Configured maximum speed [m/s]; items (and ``defaults.max_speed_m_s``) above it
        are errors.

    Raises
    ------
    ConfigError
        Listing every issue (``unreadable=True`` if the file could not be read/parsed).
    """
    return load_mission_text(read_yaml_text(path), str(path), max_speed_m_s)


def load_mission_text(text: str, name: str, max_speed_m_s: float = MAX_SPEED_M_S) -> Mission:
    """Validate mission YAML ``text``; ``name`` is the file name used in errors."""
    if len(text.encode("utf-8", "surrogatepass")) > (1 << 20):
        raise ConfigError([ConfigIssue(name, 1, 1, "", "mission text is over 1 MiB")], True)
    root = compose_yaml(text, name)
    return _Loader(name, max_speed_m_s).load(root)


class _Loader:
    def __init__(self, file: str, max_speed_m_s: float):
        self.file = file
        self.max_speed = max_speed_m_s
        self.issues: list[ConfigIssue] = []

    def err(self, node: yaml.Node | None, key_path: str, msg: str) -> None:
        if node is None or node.start_mark is None:
            self.issues.append(ConfigIssue(self.file, 1, 1, key_path, msg))
        else:
            m = node.start_mark
            self.issues.append(ConfigIssue(self.file, m.line + 1, m.column + 1, key_path, msg))

    def build(self, cls: type, node: yaml.Node, key_path: str) -> object | None:
        try:
            return build_dataclass(cls, node, self.file, key_path)
        except ConfigError as exc:
            self.issues.extend(exc.issues)
            return None

    def load(self, root: yaml.Node | None) -> Mission:
        self.check_scalars(root)
        if not isinstance(root, yaml.MappingNode):
            self.err(root, "", "expected a mapping with version, name, frame and items")
            raise ConfigError(self.issues)
        top_pairs = []
        items_node: yaml.Node | None = None
        items_key: yaml.Node | None = None
        for key, kn, vn in mapping_items(root):
            if key == "items":
                items_node, items_key = vn, kn
            else:
                top_pairs.append((kn, vn))
        top_node = yaml.MappingNode(
            "tag:yaml.org,2002:map", top_pairs, root.start_mark, root.end_mark
        )
        top = self.build(_Top, top_node, "")
        if isinstance(top, _Top) and top.version not in SUPPORTED_VERSIONS:
            self.err(
                _value_node(root, "version"),
                "version",
                f"expected one of {', '.join(map(str, SUPPORTED_VERSIONS))}, got {top.version}",
            )
            top = None
        parsed: list[tuple[object, yaml.Node, yaml.Node, str] | None] = []
        if items_node is None:
            self.err(root, "items", "missing required key")
        elif not isinstance(items_node, yaml.SequenceNode):
            self.err(items_node, "items", f"expected a list of items, got {_kind(items_node)}")
        elif not items_node.value:
            self.err(items_node if items_node.start_mark else items_key, "items", _EMPTY)
        else:
            for i, node in enumerate(items_node.value):
                parsed.append(self.item(node, f"items[{i}]"))
        if not isinstance(top, _Top):
            issues = sorted(self.issues, key=lambda i: (i.line, i.column))
            raise ConfigError(issues or [ConfigIssue(self.file, 1, 1, "", "invalid")])
        mission = Mission(
            version=top.version,
            name=top.name,
            frame=top.frame,
            items=tuple(p[0] for p in parsed if p is not None),  # type: ignore[misc]
            home=top.home,
            start=top.start,
            defaults=top.defaults,
            geofence=top.geofence,
            rally=top.rally,
            source=self.file,
        )
        # semantic checks run on whatever parsed, so that every error is listed at once
        self.semantics(mission, root, parsed)
        if self.issues:
            raise ConfigError(sorted(self.issues, key=lambda i: (i.line, i.column)))
        return mission

    def check_scalars(self, root: yaml.Node | None) -> None:
        """Refuse scalars the safe constructor cannot build (e.g. date 2020-13-45)."""
        stack: list[tuple[yaml.Node, str]] = [(root, "")] if root is not None else []
        while stack:
            n, kp = stack.pop()
            if isinstance(n, yaml.MappingNode):
                for k, v in n.value:
                    sub = f"{kp}.{k.value}" if kp else str(k.value)
                    stack.extend(((k, sub), (v, sub)))
            elif isinstance(n, yaml.SequenceNode):
                stack.extend((v, f"{kp}[{i}]") for i, v in enumerate(n.value))
            elif isinstance(n, yaml.ScalarNode):
                try:
                    scalar_value(n)
                except Exception as exc:  # noqa: BLE001 - any constructor failure
                    self.err(n, kp, f"invalid value {n.value!r} ({exc}); expected a plain value")
        if self.issues:
            raise ConfigError(self.issues)

    def item(self, node: yaml.Node, kp: str) -> tuple[object, yaml.Node, yaml.Node, str] | None:
        kinds = ", ".join(ITEM_KINDS)
        if isinstance(node, yaml.ScalarNode):
            kind = scalar_value(node)
            if not isinstance(kind, str):
                self.err(node, kp, f"expected an item ({kinds}), got {_kind(node)}")
                return None
            params: yaml.Node = yaml.MappingNode(
                "tag:yaml.org,2002:map", [], node.start_mark, node.end_mark
            )
            kind_node = node
        elif isinstance(node, yaml.MappingNode):
            if len(node.value) != 1:
                keys = ", ".join(str(k.value) for k, _ in node.value) or "none"
                self.err(
                    node,
                    kp,
                    f"expected exactly one item kind per list entry ({kinds}), got keys: {keys}",
                )
                return None
            kind_node, params = node.value[0]
            kind = str(kind_node.value)
            if isinstance(params, yaml.ScalarNode) and params.tag.endswith(":null"):
                params = yaml.MappingNode(
                    "tag:yaml.org,2002:map", [], params.start_mark, params.end_mark
                )
        else:
            self.err(node, kp, f"expected an item ({kinds}), got {_kind(node)}")
            return None
        if kind not in ITEM_KINDS:
            hint = difflib.get_close_matches(kind, list(ITEM_KINDS), n=1)
            extra = f"; did you mean '{hint[0]}'?" if hint else ""
            self.err(kind_node, f"{kp}.{kind}", f"unknown item kind{extra} (allowed: {kinds})")
            return None
        if not isinstance(params, yaml.MappingNode):
            self.err(
                params, f"{kp}.{kind}", f"expected a mapping of {kind} keys, got {_kind(params)}"
            )
            return None
        obj = self.build(ITEM_KINDS[kind], params, f"{kp}.{kind}")
        if obj is None:
            return None
        return (obj, node, params, f"{kp}.{kind}")

    # ----------------------------------------------------------------- semantics
    def semantics(
        self,
        m: Mission,
        root: yaml.Node,
        parsed: list[tuple[object, yaml.Node, yaml.Node, str] | None],
    ) -> None:
        vmax = min(self.max_speed, m.defaults.max_speed_m_s)
        d = m.defaults
        dnode = _value_node(root, "defaults")
        if d.max_speed_m_s > self.max_speed and _value_node(dnode, "max_speed_m_s") is not None:
            self.err(
                _value_node(dnode, "max_speed_m_s"),
                "defaults.max_speed_m_s",
                f"speed {d.max_speed_m_s:g} m/s is above the configured maximum; "
                f"expected at most {self.max_speed:g} m/s",
            )
        for key in ("cruise_speed_m_s", "climb_speed_m_s", "land_speed_m_s"):
            v = getattr(d, key)
            if v > vmax:
                self.err(
                    _value_node(dnode, key) or dnode or root,
                    f"defaults.{key}",
                    f"speed {v:g} m/s is above the maximum; expected at most {vmax:g} m/s",
                )
        if d.controller is not None:
            gnode = _value_node(_value_node(dnode, "controller"), "gains")
            pairs = mapping_items(gnode) if isinstance(gnode, yaml.MappingNode) else ()
            for key, kn, vn in pairs:
                problem = gain_override_problem(key, d.controller.gains[key])
                if problem is not None:
                    where, msg = problem
                    kp = f"defaults.controller.gains.{key}"
                    self.err(vn if where == "value" else kn, kp, msg)
        fence = m.geofence
        on_ground = m.start == "ground"
        cur: Vec3 | None = (0.0, 0.0, 0.0) if on_ground else None
        for index, entry in enumerate(parsed):
            if entry is None:  # invalid item (already reported): state unknown after it
                on_ground, cur = False, None
                continue
            item, node, params, kp = entry
            kind = KIND_OF[type(item)]
            if isinstance(item, Command):
                self.check_command(m, item, params, kp)
                continue
            if on_ground and kind != "takeoff":
                where = (
                    "the vehicle starts on the ground"
                    if index == 0
                    else "the vehicle is on the ground after the previous item"
                )
                self.err(
                    node, kp.rsplit(".", 1)[0], f"'{kind}' item but {where}; expected 'takeoff'"
                )
                on_ground = False  # report once per ground phase
            speed = getattr(item, "speed_m_s", None)
            if speed is not None and speed > vmax:
                self.err(
                    _value_node(params, "speed_m_s"),
                    f"{kp}.speed_m_s",
                    f"speed {speed:g} m/s is above the maximum; expected at most {vmax:g} m/s",
                )
            targets: list[tuple[Vec3 | None, float, yaml.Node | None, str]] = []
            if isinstance(item, Takeoff):
                xy = cur if cur is not None else None
                p = (xy[0], xy[1], item.altitude_m) if xy is not None else None
                targets.append(
                    (p, item.altitude_m, _value_node(params, "altitude_m"), f"{kp}.altitude_m")
                )
                on_ground = False
            elif isinstance(item, Goto):
                targets.append(self.resolve(m, item.position, params, "position", kp))
            elif isinstance(item, Step):
                if item.to is not None:
                    targets.append(self.resolve(m, item.to, params, "to", kp))
                else:
                    assert item.by is not None
                    vn = _value_node(params, "by")
                    if m.frame == "global":
                        self.err(
                            vn,
                            f"{kp}.by",
                            "a relative 'by' step is not defined in frame 'global'; expected 'to'",
                        )
                        targets.append((None, math.nan, vn, f"{kp}.by"))
                    elif cur is None:
                        targets.append((None, math.nan, vn, f"{kp}.by"))
                    else:
                        dd = offset_to_enu(m, item.by)
                        p = (cur[0] + dd[0], cur[1] + dd[1], cur[2] + dd[2])
                        targets.append((p, p[2], vn, f"{kp}.by"))
            elif isinstance(item, PathItem):
                pn = _value_node(params, "points")
                for j, pt in enumerate(item.points):
                    sub = pn.value[j] if isinstance(pn, yaml.SequenceNode) else pn
                    targets.append(self.resolve_node(m, pt, sub, f"{kp}.points[{j}]"))
            elif isinstance(item, Land | Rtl):
                on_ground = True
                if cur is not None:
                    cur = (0.0, 0.0, 0.0) if isinstance(item, Rtl) else (cur[0], cur[1], 0.0)
                continue
            for p, alt, vn, vkp in targets:
                if p is not None or alt == alt:  # alt known (not NaN)
                    self.check_position(m, fence, p, alt, vn, vkp)
                cur = p
        self.check_fence_and_rally(m, root)

    def check_command(self, m: Mission, item: Command, params: yaml.Node, kp: str) -> None:
        pn = _value_node(params, "params")
        name = f"{item.name} ({item.id})"

        def at(k: int) -> yaml.Node | None:
            if isinstance(pn, yaml.SequenceNode) and k < len(pn.value):
                return pn.value[k]
            return pn or params

        p1 = item.params[0]
        if item.id == MAV_CMD_NAV_DELAY and (p1 is None or p1 < 0):
            self.err(at(0), f"{kp}.params[0]", f"{name}: a delay [s] >= 0 is required; the "
                     "time-of-day form (param1 = -1) is not supported")  # fmt: skip
        if item.id == MAV_CMD_DO_SET_ROI and p1 not in (0, 1, 2, 3):
            self.err(at(0), f"{kp}.params[0]", f"{name}: ROI mode {p1}; expected 0 (none), "
                     "1 (next waypoint), 2 (waypoint index) or 3 (location)")  # fmt: skip
        if item.has_position:
            pos = item.params[4:7]
            if any(v is None for v in pos):
                self.err(at(4), f"{kp}.params", f"{name}: params 5..7 must be a location, got "
                         f"{list(pos)}")  # fmt: skip
            else:
                self.resolve_node(m, pos, at(4), f"{kp}.params[4]")  # type: ignore[arg-type]

    def check_fence_and_rally(self, m: Mission, root: yaml.Node) -> None:
        gnode = _value_node(root, "geofence")
        g = m.geofence
        if g is not None and m.frame == "global":
            for key, areas in (("polygons", g.polygons), ("circles", g.circles)):
                an = _value_node(gnode, key)
                for i, area in enumerate(areas):
                    node_i = an.value[i] if isinstance(an, yaml.SequenceNode) else an
                    pts = area.points if isinstance(area, FencePolygon) else (area.center,)
                    for lat, lon in pts:
                        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
                            self.err(node_i, f"geofence.{key}[{i}]", f"latitude/longitude "
                                     f"({lat:g}, {lon:g}) out of range")  # fmt: skip
                            break
        rn = _value_node(root, "rally")
        for i, pt in enumerate(m.rally):
            vn = rn.value[i] if isinstance(rn, yaml.SequenceNode) else rn
            p, alt, vn, vkp = self.resolve_node(m, pt, vn, f"rally[{i}]")
            if alt == alt and alt < 0.0:
                self.err(vn, vkp, f"altitude {alt:g} m is below home; expected at least 0 m")

    def resolve(self, m: Mission, pos: Vec3, params: yaml.Node, key: str, kp: str):
        return self.resolve_node(m, pos, _value_node(params, key), f"{kp}.{key}")

    def resolve_node(self, m: Mission, pos: Vec3, vn: yaml.Node | None, vkp: str):
        if m.frame == "global":
            ok = True
            if not -90.0 <= pos[0] <= 90.0:
                self.err(vn, vkp, f"latitude {pos[0]:g} deg, expected within [-90, 90]")
                ok = False
            if not -180.0 <= pos[1] <= 180.0:
                self.err(vn, vkp, f"longitude {pos[1]:g} deg, expected within [-180, 180]")
                ok = False
            if not ok:
                return (None, math.nan, vn, vkp)
        p = position_to_enu(m, pos)
        alt = p[2] if p is not None else float(pos[2])
        return (p, alt, vn, vkp)

    def check_position(
        self,
        m: Mission,
        fence: Geofence | None,
        p: Vec3 | None,
        alt: float,
        vn: yaml.Node | None,
        vkp: str,
    ) -> None:
        if alt < 0.0:
            self.err(vn, vkp, f"altitude {alt:g} m is below home; expected at least 0 m")
        if fence is None:
            return
        if alt > fence.max_altitude_m:
            self.err(
                vn,
                vkp,
                f"altitude {alt:g} m is above the geofence; expected at most "
                f"{fence.max_altitude_m:g} m",
            )
        if p is not None:
            why = fence.horizontal_violation(p[0], p[1])
            if why:
                self.err(vn, vkp, f"waypoint outside the geofence: {why}")
            why = area_violation(m.frame, fence, p[0], p[1], m.home)
            if why:
                self.err(vn, vkp, f"waypoint {why}")


_EMPTY = "mission has no items; expected at least one (e.g. '- takeoff: {altitude_m: 2}')"


def gain_overrides(mission: Mission) -> list[str]:
    """The mission's ``defaults.controller.gains`` as ``key.path=value`` overrides.

    Apply them to the quad config before any command-line ``--set`` (which wins).
    """
    spec = mission.defaults.controller
    return [f"{k}={v!r}" for k, v in spec.gains.items()] if spec is not None else []


def gain_override_problem(key: str, value: float) -> tuple[str, str] | None:
    """What is wrong with the gain override ``key: value`` (None if nothing).

    ``key`` is a dotted path to a number of :class:`autopilot.config.QuadConfig` (e.g.
    ``smc.x.alpha``; ``extra_gains.SECTION.NAME`` for the free sections). Returns
    ``("key", message)`` for a key that names no number, ``("value", message)`` for a
    value outside the field's limits.
    """
    cls: object = QuadConfig
    parts = key.split(".")
    done: list[str] = []
    for i, part in enumerate(parts):
        if not dataclasses.is_dataclass(cls):
            if cls is _FREE_SECTIONS and len(parts) - i == 2:
                return None  # extra_gains.SECTION.NAME: validated by the controller
            where = ".".join(done)
            return ("key", f"'{where}' has no key '{part}'; expected a path to a number")
        hints = typing.get_type_hints(cls)
        fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
        if part not in fields:
            hint = difflib.get_close_matches(part, list(fields), n=1)
            extra = f"; did you mean '{hint[0]}'?" if hint else ""
            where = f" of '{'.'.join(done)}'" if done else ""
            allowed = ", ".join(fields)
            return ("key", f"unknown gain key{where}{extra} (allowed: {allowed})")
        meta = fields[part].metadata
        cls = hints[part]
        if cls == dict[str, dict[str, float]]:
            cls = _FREE_SECTIONS
        done.append(part)
    if cls is not float:
        return ("key", f"'{key}' is not a single number; expected a path to a number")
    for op, test, text in _LIMITS:
        if op in meta and not test(value, meta[op]):
            return ("value", f"expected a value {text} {meta[op]}, got {value}")
    return None


#: Marker for ``QuadConfig.extra_gains`` (free sections of numbers).
_FREE_SECTIONS = object()
_LIMITS = (
    ("gt", lambda v, b: v > b, "greater than"),
    ("ge", lambda v, b: v >= b, "at least"),
    ("lt", lambda v, b: v < b, "less than"),
    ("le", lambda v, b: v <= b, "at most"),
)


def _value_node(node: yaml.Node | None, key: str) -> yaml.Node | None:
    if not isinstance(node, yaml.MappingNode):
        return None
    for k, _kn, vn in mapping_items(node):
        if k == key:
            return vn
    return None


def _kind(node: yaml.Node | None) -> str:
    if isinstance(node, yaml.MappingNode):
        return "a mapping"
    if isinstance(node, yaml.SequenceNode):
        return "a list"
    if node is None:
        return "nothing"
    v = scalar_value(node)
    return "null" if v is None else f"{type(v).__name__} {v!r}"
