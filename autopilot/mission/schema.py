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
    alt_m : float
        Altitude [m] above mean sea level.
    """

    lat_deg: float = field(metadata={"ge": -90.0, "le": 90.0})
    lon_deg: float = field(metadata={"ge": -180.0, "le": 180.0})
    alt_m: float = 0.0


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
class Geofence:
    """Maximum altitude above home plus either a radius or a box around home.

    Attributes
    ----------
    max_altitude_m : float
        Highest allowed altitude [m] above home.
    radius_m : float | None
        Largest horizontal distance [m] from home.
    box : FenceBox | None
        Horizontal box around home (east/north [m]).
    """

    max_altitude_m: float = field(metadata=POS)
    radius_m: float | None = field(default=None, metadata=POS)
    box: FenceBox | None = None

    def __post_init__(self) -> None:
        if (self.radius_m is None) == (self.box is None):
            raise ValueError("expected exactly one of 'radius_m' or 'box'")

    def horizontal_violation(self, east_m: float, north_m: float) -> str | None:
        """Why (east, north) [m from home] is outside the fence, or None if inside."""
        if self.radius_m is not None:
            d = math.hypot(east_m, north_m)
            if d > self.radius_m:
                return f"{d:.2f} m from home, expected at most {self.radius_m:g} m (fence radius)"
            return None
        assert self.box is not None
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


Item = Takeoff | Goto | Step | PathItem | Hover | Land | Rtl

#: YAML item kind -> record class
ITEM_KINDS: dict[str, type] = {
    "takeoff": Takeoff,
    "goto": Goto,
    "step": Step,
    "path": PathItem,
    "hover": Hover,
    "land": Land,
    "rtl": Rtl,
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
    ned = frames.geodetic_to_ned(pos[0], pos[1], h.alt_m + pos[2], h.lat_deg, h.lon_deg, h.alt_m)
    return frames.ned_to_enu(ned)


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
                    self.check_position(fence, p, alt, vn, vkp)
                cur = p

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
        self, fence: Geofence | None, p: Vec3 | None, alt: float, vn: yaml.Node | None, vkp: str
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
