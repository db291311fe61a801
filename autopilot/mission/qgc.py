"""QGroundControl ``.plan`` (JSON) <-> our mission YAML (pure, apart from reading a file).

Import (``autopilot mission import PLAN``): every ``SimpleItem`` of ``mission.items``
becomes a MISSION_ITEM_INT record (float-degree frames 0/3 become the INT frames 5/6);
survey-style ``ComplexItem`` entries are flattened through the simple items QGC stores
in ``TransectStyleComplexItem.Items``. The records are decoded by
:func:`autopilot.mission.mavlink_items.items_to_mission` around
``plannedHomePosition`` and the resulting YAML is validated by our own loader, so an
imported plan obeys the same rules as a hand-written file (speed limit, first item
takeoff, ...). Geofence and rally points in the plan are not imported.

Export (``autopilot mission export FILE --format qgc``): the mission's items
(:func:`~autopilot.mission.mavlink_items.mission_to_items`) as ``SimpleItem`` entries in
MAV_FRAME_GLOBAL_RELATIVE_ALT (3) / MAV_FRAME_MISSION (2), ``plannedHomePosition`` =
the mission's home, and the geofence radius or box as a QGC inclusion circle or polygon.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from autopilot import frames
from autopilot.mission.mavlink_items import (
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
)
from autopilot.mission.schema import Home, Mission, load_mission_text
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


class _PlanError(Exception):
    def __init__(self, key_path: str, message: str):
        super().__init__(message)
        self.key_path = key_path
        self.message = message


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
    """QGC plan JSON text -> validated mission YAML text; raises ConfigError."""
    try:
        plan = json.loads(text, parse_constant=_no_constant)
    except json.JSONDecodeError as exc:
        issue = ConfigIssue(file, exc.lineno, exc.colno, "", f"JSON syntax error: {exc.msg}")
        raise ConfigError([issue], True) from exc
    except ValueError as exc:
        raise ConfigError([ConfigIssue(file, 1, 1, "", str(exc))], True) from exc
    except RecursionError as exc:
        raise ConfigError([ConfigIssue(file, 1, 1, "", "JSON nested too deeply")], True) from exc
    try:
        items, home, speed = plan_to_items(plan)
        mission = items_to_mission(items, home, frame="global", name=name, cruise_speed_m_s=speed)
    except _PlanError as exc:
        raise ConfigError([ConfigIssue(file, 1, 1, exc.key_path, exc.message)]) from exc
    except ItemsError as exc:
        raise ConfigError([ConfigIssue(file, 1, 1, "mission.items", str(exc))]) from exc
    yaml_text = mission_to_yaml(mission)
    load_mission_text(yaml_text, f"{file} (imported)")  # our own validation
    return yaml_text


def _no_constant(c: str) -> Any:
    raise ValueError(f"non-finite number {c} is not allowed")


def plan_to_items(plan: Any) -> tuple[tuple[MissionItemInt, ...], Home, float | None]:
    """Parsed plan JSON -> (items, planned home, hover speed [m/s] or None)."""
    if not isinstance(plan, dict):
        raise _PlanError("", "expected a JSON object (a QGroundControl .plan)")
    if plan.get("fileType") != "Plan":
        raise _PlanError("fileType", f"expected 'Plan', got {plan.get('fileType')!r}")
    mission = plan.get("mission")
    if not isinstance(mission, dict):
        raise _PlanError("mission", "expected an object")
    hp = mission.get("plannedHomePosition")
    if not (isinstance(hp, list) and len(hp) == 3 and all(_is_num(v) for v in hp)):
        raise _PlanError("mission.plannedHomePosition", "expected [lat_deg, lon_deg, alt_m]")
    if not (-90 <= hp[0] <= 90 and -180 <= hp[1] <= 180):
        raise _PlanError("mission.plannedHomePosition", f"latitude/longitude out of range: {hp}")
    home = Home(float(hp[0]), float(hp[1]), float(hp[2]))
    raw = mission.get("items")
    if not isinstance(raw, list):
        raise _PlanError("mission.items", "expected a list")
    simple: list[tuple[str, dict]] = []
    for i, it in enumerate(raw):
        kp = f"mission.items[{i}]"
        if not isinstance(it, dict):
            raise _PlanError(kp, "expected an object")
        kind = it.get("type")
        if kind == "SimpleItem":
            simple.append((kp, it))
        elif kind == "ComplexItem":
            sub = (it.get("TransectStyleComplexItem") or {}).get("Items")
            if not isinstance(sub, list):
                what = it.get("complexItemType", "?")
                raise _PlanError(
                    kp, f"complex item '{what}' has no TransectStyleComplexItem.Items to expand"
                )
            for j, s in enumerate(sub):
                if not isinstance(s, dict) or s.get("type") != "SimpleItem":
                    raise _PlanError(f"{kp}.TransectStyleComplexItem.Items[{j}]", "expected a "
                                     "SimpleItem")  # fmt: skip
                simple.append((f"{kp}.TransectStyleComplexItem.Items[{j}]", s))
        else:
            raise _PlanError(f"{kp}.type", f"expected 'SimpleItem' or 'ComplexItem', got {kind!r}")
    items = tuple(_simple_to_item(seq, kp, s) for seq, (kp, s) in enumerate(simple))
    speed = mission.get("hoverSpeed")
    return items, home, float(speed) if _is_num(speed) and speed > 0 else None


def _is_num(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _simple_to_item(seq: int, kp: str, s: dict) -> MissionItemInt:
    cmd = s.get("command")
    frame = s.get("frame")
    params = s.get("params")
    if not isinstance(cmd, int) or isinstance(cmd, bool):
        raise _PlanError(f"{kp}.command", f"expected an integer MAV_CMD, got {cmd!r}")
    if frame not in _TO_INT_FRAME:
        raise _PlanError(f"{kp}.frame", f"unsupported frame {frame!r}; expected one of "
                         f"{sorted(_TO_INT_FRAME)}")  # fmt: skip
    if not (isinstance(params, list) and len(params) == 7):
        raise _PlanError(f"{kp}.params", "expected a list of 7 values (null for NaN)")
    vals = []
    for k, v in enumerate(params):
        if v is None:
            vals.append(math.nan)
        elif _is_num(v):
            vals.append(float(v))
        else:
            raise _PlanError(f"{kp}.params[{k}]", f"expected a number or null, got {v!r}")
    iframe = _TO_INT_FRAME[frame]
    if iframe == MAV_FRAME_MISSION:
        x, y = 0, 0
    else:
        lat, lon = vals[4], vals[5]
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            raise _PlanError(f"{kp}.params", f"latitude/longitude out of range: {lat}, {lon}")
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
            pos = [0, 0, 0]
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
            {"circle": {"center": [h.lat_deg, h.lon_deg], "radius": g.radius_m},
             "inclusion": True, "version": 1}
        )  # fmt: skip
    elif g is not None and g.box is not None:
        (e0, e1), (n0, n1) = g.box.east_m, g.box.north_m
        poly = []
        for e, n in ((e0, n0), (e1, n0), (e1, n1), (e0, n1)):
            lat, lon, _ = frames.ned_to_geodetic((n, e, 0.0), h.lat_deg, h.lon_deg, 0.0)
            poly.append([lat, lon])
        fence["polygons"].append({"inclusion": True, "polygon": poly, "version": 1})
    return {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "QGroundControl",
        "geoFence": fence,
        "rallyPoints": {"points": [], "version": 2},
        "mission": {
            "version": 2,
            "firmwareType": 12,  # PX4
            "vehicleType": 2,  # quadrotor
            "cruiseSpeed": mission.defaults.cruise_speed_m_s,
            "hoverSpeed": mission.defaults.cruise_speed_m_s,
            "plannedHomePosition": [h.lat_deg, h.lon_deg, h.alt_m],
            "items": out,
        },
    }


def mission_to_plan_json(mission: Mission, home: Home | None = None) -> str:
    """Mission -> QGC plan JSON text (NaN params written as null)."""
    return json.dumps(mission_to_plan(mission, home), indent=2, allow_nan=False) + "\n"


def _json_num(v: float) -> float | None:
    return None if not math.isfinite(v) else v
