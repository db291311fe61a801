"""QGroundControl ``.plan`` (JSON) <-> our mission YAML (pure, apart from reading a file).

Import (``autopilot mission import PLAN``), see ``docs/missions.md`` ("QGroundControl
plans") for the table of what is imported, passed through and refused:

* ``mission.items``: every ``SimpleItem`` (and the simple items of survey-style
  ``ComplexItem`` entries, ``TransectStyleComplexItem.Items``) becomes a MISSION_ITEM_INT
  record (float-degree frames 0/3 become 5/6) decoded by
  :func:`autopilot.mission.mavlink_items.items_to_mission`: NAV_TAKEOFF / WAYPOINT /
  LOITER_TIME / LAND / RETURN_TO_LAUNCH become our items, DO_CHANGE_SPEED our speeds, and
  the commands of :data:`autopilot.mission.schema.PASS_THROUGH` ``command`` items.
  Any other command, terrain frames (10/11), other frames and the legacy format (items
  with a ``coordinate`` key, ``fileType`` "Mission") are refused.
* ``geoFence``: polygons and circles (inclusion and exclusion) -> ``geofence.polygons`` /
  ``geofence.circles``; ``rallyPoints`` -> ``rally``.
* ``plannedHomePosition`` -> ``home``; a null altitude stays null (the vehicle's home
  altitude is taken at upload time); AMSL items then cannot be converted and are refused.

The JSON is parsed by :mod:`autopilot.mission.jsonpos`, which keeps the position of every
value: every problem is reported at the offending item as ``file:line:column``, including
the problems our own validator finds on the converted mission (mapped back from the
generated YAML to the plan item, fence or rally point it came from).

Export (``autopilot mission export FILE --format qgc``): the mission's items
(:func:`~autopilot.mission.mavlink_items.mission_to_items`) as ``SimpleItem`` entries in
MAV_FRAME_GLOBAL_RELATIVE_ALT (3) / MAV_FRAME_MISSION (2), ``plannedHomePosition`` =
the mission's home, the geofence radius or box as an inclusion circle or polygon, the
polygons and circles as they are, and the rally points. ``geofence.max_altitude_m`` has
no place in a plan (PX4 reads GF_MAX_VER_DIST) and is not exported.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

from autopilot import frames
from autopilot.mission import jsonpos
from autopilot.mission.mavlink_items import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_INT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MAV_FRAME_MISSION,
    ItemsError,
    MissionItemInt,
    items_to_mission,
    mission_to_items,
    mission_to_yaml,
    with_fence_and_rally,
)
from autopilot.mission.schema import (
    PASS_THROUGH,
    FenceCircle,
    FencePolygon,
    Home,
    Mission,
    horizontal_to_enu,
    load_mission_text,
)
from autopilot.yamlio import MAX_YAML_BYTES, ConfigError, ConfigIssue

_TO_INT_FRAME = {
    MAV_FRAME_GLOBAL: MAV_FRAME_GLOBAL_INT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT: MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MAV_FRAME_GLOBAL_INT: MAV_FRAME_GLOBAL_INT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MAV_FRAME_MISSION: MAV_FRAME_MISSION,
}
_TO_FLOAT_FRAME = {
    MAV_FRAME_GLOBAL_INT: MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_MISSION: MAV_FRAME_MISSION,
}


#: Commands imported from a plan: our navigation items, DO_CHANGE_SPEED (our speed), and
#: the pass-through commands of :data:`autopilot.mission.schema.PASS_THROUGH`.
IMPORTED_COMMANDS = {
    16: "NAV_WAYPOINT",
    19: "NAV_LOITER_TIME",
    20: "NAV_RETURN_TO_LAUNCH",
    21: "NAV_LAND",
    22: "NAV_TAKEOFF",
    178: "DO_CHANGE_SPEED",
    **PASS_THROUGH,
}
_TERRAIN_FRAMES = {10: "MAV_FRAME_GLOBAL_TERRAIN_ALT", 11: "MAV_FRAME_GLOBAL_TERRAIN_ALT_INT"}
_AMSL_FRAMES = (MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_INT)

Path_ = tuple[str | int, ...]


class _PlanError(Exception):
    def __init__(self, path: Path_, message: str):
        super().__init__(message)
        self.path = path
        self.message = message


def _kp(path: Path_) -> str:
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out


def _cmd_name(cmd: object) -> str:
    if isinstance(cmd, int) and not isinstance(cmd, bool):
        return f"{IMPORTED_COMMANDS.get(cmd) or _MAV_CMD_NAMES.get(cmd) or 'MAV_CMD'} {cmd}"
    return f"command {cmd!r}"


def _mav_cmd_names() -> dict[int, str]:
    try:
        from pymavlink.dialects.v20 import common

        return {
            v: k.removeprefix("MAV_CMD_")
            for k, v in vars(common).items()
            if k.startswith("MAV_CMD_") and isinstance(v, int)
        }
    except Exception:  # noqa: BLE001 - names are only decoration
        return {}


_MAV_CMD_NAMES = _mav_cmd_names()


# --------------------------------------------------------------------------- import
def plan_file_to_yaml(path: str | Path, name: str | None = None) -> str:
    """Read a ``.plan`` file and return validated mission YAML; raises ConfigError."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise ConfigError(
            [ConfigIssue(str(p), 1, 1, "", f"cannot read file: {exc}")], True
        ) from exc
    if len(data) > MAX_YAML_BYTES:
        msg = f"file is {len(data)} bytes; the limit is 1 MiB"
        raise ConfigError([ConfigIssue(str(p), 1, 1, "", msg)], True)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(
            [ConfigIssue(str(p), 1, 1, "", f"not valid UTF-8 (byte offset {exc.start})")], True
        ) from exc
    return plan_text_to_yaml(text, str(p), name or p.stem)


def plan_text_to_yaml(text: str, file: str = "<plan>", name: str = "imported") -> str:
    """QGC plan JSON text -> validated mission YAML text; raises ConfigError.

    Every problem is located in the ``.plan`` (``file:line:column``) at the offending
    value, and problems found by our own mission validator on the converted mission are
    reported at the plan item (or fence / rally point) they came from.
    """
    try:
        plan, positions = jsonpos.loads(text)
    except jsonpos.JsonError as exc:
        issue = ConfigIssue(file, exc.line, exc.column, "", f"JSON syntax error: {exc.message}")
        raise ConfigError([issue], True) from exc
    imp = _Importer(file, positions)
    mission = imp.convert(plan, name)
    yaml_text = mission_to_yaml(mission)
    try:
        load_mission_text(yaml_text, f"{file} (imported)")  # our own validation
    except ConfigError as exc:
        raise ConfigError([imp.relocate(i, yaml_text) for i in exc.issues]) from exc
    return yaml_text


def plan_text_to_mission(text: str, file: str = "<plan>", name: str = "imported") -> Mission:
    """QGC plan JSON text -> validated :class:`Mission`; raises ConfigError."""
    return load_mission_text(plan_text_to_yaml(text, file, name), file)


def _is_num(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


class _Importer:
    def __init__(self, file: str, positions: dict):
        self.file = file
        self.pos = positions
        self.issues: list[ConfigIssue] = []
        self.item_paths: list[Path_] = []  # by seq
        self.item_cmds: list[object] = []
        self.origins: list[int] = []
        self.speed_path: Path_ | None = None
        self.fence_paths: dict[str, list[Path_]] = {"polygons": [], "circles": []}
        self.rally_paths: list[Path_] = []

    # ------------------------------------------------------------ issues
    def at(self, path: Path_) -> tuple[int, int]:
        p = tuple(path)
        while p and p not in self.pos:
            p = p[:-1]
        return self.pos.get(p, (1, 1))

    def err(self, path: Path_, message: str) -> None:
        line, col = self.at(path)
        self.issues.append(ConfigIssue(self.file, line, col, _kp(path), message))

    def fail_if_any(self) -> None:
        if self.issues:
            raise ConfigError(sorted(self.issues, key=lambda i: (i.line, i.column)))

    # ------------------------------------------------------------ structure
    def convert(self, plan: Any, name: str) -> Mission:
        if not isinstance(plan, dict):
            self.err((), "expected a JSON object (a QGroundControl .plan)")
            self.fail_if_any()
        if plan.get("fileType") == "Mission" or (
            "items" in plan and "mission" not in plan and isinstance(plan.get("items"), list)
        ):
            self.err(
                ("fileType",) if "fileType" in plan else (),
                "legacy QGroundControl mission file (fileType 'Mission', before QGC 3.2); "
                "open it in QGroundControl and save it as a .plan",
            )
            self.fail_if_any()
        if plan.get("fileType") != "Plan":
            self.err(("fileType",), f"expected 'Plan', got {plan.get('fileType')!r}")
            self.fail_if_any()
        mission = plan.get("mission")
        if not isinstance(mission, dict):
            self.err(("mission",), "expected an object")
            self.fail_if_any()
        home = self.home(mission.get("plannedHomePosition"))
        items = self.items(mission.get("items"), home)
        polygons, circles = self.fence(plan.get("geoFence"))
        rally = self.rally(plan.get("rallyPoints"))
        self.fail_if_any()
        speed = mission.get("hoverSpeed")
        if not _is_num(speed) or speed <= 0:
            speed = None
        elif not any(it.command == 178 for it in items):
            self.speed_path = ("mission", "hoverSpeed")
        try:
            m = items_to_mission(
                items,
                home,
                frame="global",
                name=name,
                cruise_speed_m_s=float(speed) if speed else None,
                origins=self.origins,
            )
        except ItemsError as exc:
            mt = re.match(r"item (\d+): (.*)", str(exc))
            if mt and int(mt.group(1)) < len(self.item_paths):
                seq = int(mt.group(1))
                self.err(
                    self.item_paths[seq],
                    f"item {seq} ({_cmd_name(self.item_cmds[seq])}): {mt.group(2)}",
                )
            else:
                self.err(("mission", "items"), str(exc))
            self.fail_if_any()
            raise  # pragma: no cover - fail_if_any raised
        return with_fence_and_rally(m, polygons, circles, rally)

    def home(self, hp: Any) -> Home:
        path = ("mission", "plannedHomePosition")
        if not (
            isinstance(hp, list)
            and len(hp) == 3
            and _is_num(hp[0])
            and _is_num(hp[1])
            and (hp[2] is None or _is_num(hp[2]))
        ):
            self.err(path, "expected [lat_deg, lon_deg, alt_m] (alt_m may be null)")
            self.fail_if_any()
        if not (-90 <= hp[0] <= 90 and -180 <= hp[1] <= 180):
            self.err(path, f"latitude/longitude out of range: {hp[0]}, {hp[1]}")
            self.fail_if_any()
        return Home(float(hp[0]), float(hp[1]), None if hp[2] is None else float(hp[2]))

    def items(self, raw: Any, home: Home) -> tuple[MissionItemInt, ...]:
        base = ("mission", "items")
        if not isinstance(raw, list):
            self.err(base, "expected a list")
            self.fail_if_any()
        simple: list[tuple[Path_, dict]] = []
        for i, it in enumerate(raw):
            path = (*base, i)
            if not isinstance(it, dict):
                self.err(path, "expected an object")
                continue
            kind = it.get("type")
            if kind == "SimpleItem":
                simple.append((path, it))
            elif kind == "ComplexItem":
                sub = (it.get("TransectStyleComplexItem") or {}).get("Items")
                if not isinstance(sub, list):
                    what = it.get("complexItemType", "?")
                    self.err(
                        path,
                        f"complex item '{what}' has no TransectStyleComplexItem.Items to expand",
                    )
                    continue
                for j, sitem in enumerate(sub):
                    spath = (*path, "TransectStyleComplexItem", "Items", j)
                    if not isinstance(sitem, dict) or sitem.get("type") != "SimpleItem":
                        self.err(spath, "expected a SimpleItem")
                    else:
                        simple.append((spath, sitem))
            elif "coordinate" in it and "params" not in it:
                self.err(
                    path,
                    f"item {len(simple)} ({_cmd_name(it.get('command'))}): legacy "
                    "QGroundControl item format (a 'coordinate' key); open the plan in "
                    "QGroundControl and save it again",
                )
            else:
                self.err((*path, "type"), f"expected 'SimpleItem' or 'ComplexItem', got {kind!r}")
        out = []
        for seq, (path, s) in enumerate(simple):
            self.item_paths.append(path)
            self.item_cmds.append(s.get("command"))
            r = self.simple(seq, path, s, home)
            if r is not None:
                out.append(r)
        return tuple(out)

    def simple(self, seq: int, path: Path_, s: dict, home: Home) -> MissionItemInt | None:
        cmd = s.get("command")
        frame = s.get("frame")
        params = s.get("params")
        who = f"item {seq} ({_cmd_name(cmd)})"
        if "coordinate" in s and "params" not in s:
            self.err(
                path,
                f"{who}: legacy QGroundControl item format (a 'coordinate' key); "
                "open the plan in QGroundControl and save it again",
            )
            return None
        if not isinstance(cmd, int) or isinstance(cmd, bool):
            self.err((*path, "command"), f"{who}: expected an integer MAV_CMD")
            return None
        if cmd not in IMPORTED_COMMANDS:
            self.err(
                (*path, "command"),
                f"{who}: command not supported; supported: "
                + ", ".join(f"{v} {k}" for k, v in IMPORTED_COMMANDS.items()),
            )
            return None
        if frame in _TERRAIN_FRAMES:
            self.err(
                (*path, "frame"),
                f"{who}: terrain-relative frame {frame} "
                f"({_TERRAIN_FRAMES[frame]}) is not supported; use altitudes above home "
                "(frame 3, QGC 'Relative')",
            )
            return None
        if frame not in _TO_INT_FRAME:
            self.err(
                (*path, "frame"),
                f"{who}: unsupported frame {frame!r}; expected one of {sorted(_TO_INT_FRAME)}",
            )
            return None
        if not (isinstance(params, list) and len(params) == 7):
            self.err((*path, "params"), f"{who}: expected a list of 7 values (null for NaN)")
            return None
        vals = []
        for k, v in enumerate(params):
            if v is None:
                vals.append(math.nan)
            elif _is_num(v):
                vals.append(float(v))
            else:
                self.err((*path, "params", k), f"{who}: expected a number or null, got {v!r}")
                return None
        iframe = _TO_INT_FRAME[frame]
        if iframe in _AMSL_FRAMES and home.alt_m is None:
            self.err(
                (*path, "frame"),
                f"{who}: altitude above mean sea level (frame {frame}) "
                "but plannedHomePosition has no altitude (null); use frame 3 (relative "
                "to home) or give the home altitude",
            )
            return None
        if iframe == MAV_FRAME_MISSION:
            # MAV_FRAME_MISSION carries params 5/6 as integers (PX4 copies them as such)
            x = int(round(vals[4])) if math.isfinite(vals[4]) else 0
            y = int(round(vals[5])) if math.isfinite(vals[5]) else 0
            z = vals[6]
        else:
            lat, lon = vals[4], vals[5]
            if not (-90 <= lat <= 90 and -180 <= lon <= 180):
                self.err(
                    (*path, "params", 4), f"{who}: latitude/longitude out of range: {lat}, {lon}"
                )
                return None
            x, y = int(round(lat * 1e7)), int(round(lon * 1e7))
            z = vals[6] if math.isfinite(vals[6]) else 0.0
        return MissionItemInt(
            seq=seq,
            frame=iframe,
            command=cmd,
            current=1 if seq == 0 else 0,
            autocontinue=1 if s.get("autoContinue", True) else 0,
            param1=vals[0],
            param2=vals[1],
            param3=vals[2],
            param4=vals[3],
            x=x,
            y=y,
            z=z,
        )

    def fence(self, gf: Any) -> tuple[tuple[FencePolygon, ...], tuple[FenceCircle, ...]]:
        polys: list[FencePolygon] = []
        circles: list[FenceCircle] = []
        if gf is None:
            return (), ()
        base: Path_ = ("geoFence",)
        if not isinstance(gf, dict):
            self.err(base, "expected an object with 'polygons' and 'circles'")
            return (), ()
        if gf.get("breachReturn") not in (None, []):
            self.err(
                (*base, "breachReturn"),
                "a fence breach return point is not supported "
                "(PX4 returns to home or a rally point)",
            )
        for i, pg in enumerate(gf.get("polygons") or []):
            path = (*base, "polygons", i)
            pts = pg.get("polygon") if isinstance(pg, dict) else None
            incl = pg.get("inclusion", True) if isinstance(pg, dict) else None
            if not (
                isinstance(pts, list)
                and len(pts) >= 3
                and all(
                    isinstance(p, list) and len(p) == 2 and all(_is_num(v) for v in p) for p in pts
                )
            ):
                self.err(
                    (*path, "polygon") if isinstance(pg, dict) else path,
                    f"fence polygon {i}: expected at least 3 [lat_deg, lon_deg] vertices",
                )
                continue
            if not isinstance(incl, bool):
                self.err((*path, "inclusion"), f"fence polygon {i}: expected true or false")
                continue
            bad = [
                k for k, (la, lo) in enumerate(pts) if not (-90 <= la <= 90 and -180 <= lo <= 180)
            ]
            if bad:
                self.err(
                    (*path, "polygon", bad[0]),
                    f"fence polygon {i}: vertex {bad[0]} latitude/longitude out of range",
                )
                continue
            polys.append(FencePolygon(incl, tuple((float(a), float(b)) for a, b in pts)))
            self.fence_paths["polygons"].append(path)
        for i, cg in enumerate(gf.get("circles") or []):
            path = (*base, "circles", i)
            c = cg.get("circle") if isinstance(cg, dict) else None
            ctr = c.get("center") if isinstance(c, dict) else None
            rad = c.get("radius") if isinstance(c, dict) else None
            incl = cg.get("inclusion", True) if isinstance(cg, dict) else None
            if not (
                isinstance(ctr, list)
                and len(ctr) == 2
                and all(_is_num(v) for v in ctr)
                and -90 <= ctr[0] <= 90
                and -180 <= ctr[1] <= 180
            ):
                self.err(
                    (*path, "circle", "center") if isinstance(c, dict) else path,
                    f"fence circle {i}: expected center [lat_deg, lon_deg]",
                )
                continue
            if not (_is_num(rad) and rad > 0):
                self.err(
                    (*path, "circle", "radius"),
                    f"fence circle {i}: expected a radius [m] > 0, got {rad!r}",
                )
                continue
            if not isinstance(incl, bool):
                self.err((*path, "inclusion"), f"fence circle {i}: expected true or false")
                continue
            circles.append(FenceCircle(incl, (float(ctr[0]), float(ctr[1])), float(rad)))
            self.fence_paths["circles"].append(path)
        return tuple(polys), tuple(circles)

    def rally(self, rp: Any) -> tuple[tuple[float, float, float], ...]:
        if rp is None:
            return ()
        base: Path_ = ("rallyPoints",)
        pts = rp.get("points") if isinstance(rp, dict) else None
        if not isinstance(pts, list):
            self.err(base, "expected an object with a 'points' list")
            return ()
        out = []
        for i, p in enumerate(pts):
            if not (
                isinstance(p, list)
                and len(p) == 3
                and all(_is_num(v) for v in p)
                and -90 <= p[0] <= 90
                and -180 <= p[1] <= 180
            ):
                self.err(
                    (*base, "points", i),
                    f"rally point {i}: expected [lat_deg, lon_deg, alt_m above home]",
                )
                continue
            out.append((float(p[0]), float(p[1]), float(p[2])))
            self.rally_paths.append((*base, "points", i))
        return tuple(out)

    # ------------------------------------------------------------ relocation
    def relocate(self, issue: ConfigIssue, yaml_text: str) -> ConfigIssue:
        """An issue of the generated YAML -> the same issue at its origin in the plan."""
        lines = yaml_text.splitlines()
        section, sub, first = "", "", {}
        for n, ln in enumerate(lines, start=1):
            if not ln.startswith(" ") and ":" in ln:
                section, sub = ln.split(":", 1)[0], ""
                first[section] = n
            elif section == "geofence" and ln.startswith("  ") and not ln.startswith("   "):
                sub = ln.strip().split(":", 1)[0]
                first[f"geofence.{sub}"] = n
            if n == issue.line:
                break
        msg = issue.message
        path: Path_ = ()
        if section == "items":
            k = issue.line - first["items"] - 1
            if 0 <= k < len(self.origins):
                seq = self.origins[k]
                path = self.item_paths[seq]
                mp = re.search(r"\.params\[(\d)\]$", issue.key_path)
                if mp:  # a command's param: point at it
                    path = (*path, "params", int(mp.group(1)))
                elif issue.key_path.endswith((".position", ".altitude_m", ".to")):
                    path = (*path, "params", 6 if issue.key_path.endswith("altitude_m") else 4)
                cmd = self.item_cmds[seq]
                named = f"{PASS_THROUGH.get(cmd, '')} ({cmd}): " if isinstance(cmd, int) else ""
                msg = msg.removeprefix(named) if named else msg  # named once, in front
                msg = f"item {seq} ({_cmd_name(cmd)}): {msg}"
        elif section == "geofence" and sub in ("polygons", "circles"):
            k = issue.line - first[f"geofence.{sub}"] - 1
            if 0 <= k < len(self.fence_paths[sub]):
                path = self.fence_paths[sub][k]
                msg = f"fence {sub[:-1]} {k}: {msg}"
        elif section == "rally":
            k = issue.line - first["rally"] - 1
            if 0 <= k < len(self.rally_paths):
                path = self.rally_paths[k]
                msg = f"rally point {k}: {msg}"
        elif section == "home":
            path = ("mission", "plannedHomePosition")
        elif section == "defaults" and "cruise_speed" in issue.key_path:
            if self.speed_path is not None:
                path = self.speed_path
                msg = f"hoverSpeed: {msg}"
            else:
                first_speed = next(
                    (i for i, c in enumerate(self.item_cmds) if c == MAV_CMD_DO_CHANGE_SPEED), None
                )
                if first_speed is not None:
                    path = self.item_paths[first_speed]
                    msg = f"item {first_speed} ({_cmd_name(MAV_CMD_DO_CHANGE_SPEED)}): {msg}"
        line, col = self.at(path)
        return ConfigIssue(self.file, line, col, _kp(path) or issue.key_path, msg)


# --------------------------------------------------------------------------- export
def mission_to_plan(mission: Mission, home: Home | None = None) -> dict:
    """Mission -> QGC plan as a JSON-ready dict (needs a home)."""
    h = home or mission.home
    if h is None:
        raise ValueError("the mission has no home; QGC plans need one (plannedHomePosition)")
    items = mission_to_items(mission, home=h)
    out = []
    for it in items:
        frame = _TO_FLOAT_FRAME[it.frame]
        if it.frame == MAV_FRAME_MISSION:
            pos = [it.x, it.y, it.z]  # params 5..7
        else:
            pos = [it.x / 1e7, it.y / 1e7, it.z]
        params = [_json_num(v) for v in (it.param1, it.param2, it.param3, it.param4, *pos)]
        entry: dict[str, Any] = {
            "type": "SimpleItem",
            "autoContinue": bool(it.autocontinue),
            "command": it.command,
            "doJumpId": it.seq + 1,
            "frame": frame,
            "params": params,
        }
        if it.frame != MAV_FRAME_MISSION:
            entry.update({"AMSLAltAboveTerrain": None, "Altitude": it.z, "AltitudeMode": 1})
        out.append(entry)
    fence: dict[str, Any] = {"circles": [], "polygons": [], "version": 2}
    g = mission.geofence
    if g is not None and g.radius_m is not None:
        fence["circles"].append(
            {
                "circle": {"center": [h.lat_deg, h.lon_deg], "radius": g.radius_m},
                "inclusion": True,
                "version": 1,
            }
        )
    elif g is not None and g.box is not None:
        (e0, e1), (n0, n1) = g.box.east_m, g.box.north_m
        poly = []
        for e, n in ((e0, n0), (e1, n0), (e1, n1), (e0, n1)):
            lat, lon, _ = frames.ned_to_geodetic((n, e, 0.0), h.lat_deg, h.lon_deg, 0.0)
            poly.append([lat, lon])
        fence["polygons"].append({"inclusion": True, "polygon": poly, "version": 1})
    if g is not None:
        for pg in g.polygons:
            pts = [list(_latlon(mission.frame, v, h)) for v in pg.points]
            fence["polygons"].append({"inclusion": pg.inclusion, "polygon": pts, "version": 1})
        for c in g.circles:
            ctr = list(_latlon(mission.frame, c.center, h))
            fence["circles"].append(
                {
                    "circle": {"center": ctr, "radius": c.radius_m},
                    "inclusion": c.inclusion,
                    "version": 1,
                }
            )
    rally = []
    for pt in mission.rally:
        lat, lon = _latlon(mission.frame, (pt[0], pt[1]), h)
        alt = pt[2] if mission.frame != "local_ned" else -pt[2]
        rally.append([lat, lon, alt])
    return {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "QGroundControl",
        "geoFence": fence,
        "rallyPoints": {"points": rally, "version": 2},
        "mission": {
            "version": 2,
            "firmwareType": 12,  # PX4
            "vehicleType": 2,  # quadrotor
            "cruiseSpeed": mission.defaults.cruise_speed_m_s,
            "hoverSpeed": mission.defaults.cruise_speed_m_s,
            "plannedHomePosition": [h.lat_deg, h.lon_deg, h.alt_m],  # None -> null
            "items": out,
        },
    }


def mission_to_plan_json(mission: Mission, home: Home | None = None) -> str:
    """Mission -> QGC plan JSON text (NaN params written as null)."""
    return json.dumps(mission_to_plan(mission, home), indent=2, allow_nan=False) + "\n"


def _latlon(frame: str, pt: tuple[float, float], h: Home) -> tuple[float, float]:
    """A mission-frame horizontal position -> (lat_deg, lon_deg)."""
    if frame == "global":
        return (float(pt[0]), float(pt[1]))
    en = horizontal_to_enu(frame, pt, h)
    assert en is not None
    lat, lon, _ = frames.ned_to_geodetic((en[1], en[0], 0.0), h.lat_deg, h.lon_deg, 0.0)
    return (lat, lon)


def _json_num(v: float) -> float | None:
    return None if not math.isfinite(v) else v
