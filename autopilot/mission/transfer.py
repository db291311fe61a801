"""Mission upload / download / clear over MAVLink with MAVSDK ``mission_raw`` (I/O adapter).

The protocol work (retries, sequencing, MISSION_ACK handling) is MAVSDK's; this module
connects, converts our records (:mod:`autopilot.mission.mavlink_items`) to and from
MAVSDK's ``MissionItem``, verifies an upload by downloading it again, bounds every await
with a timeout and turns each failure into one clear :class:`TransferError`:

* ``no_vehicle``  -- no autopilot heartbeat at the URL in time (vehicle not responding);
* ``timeout``     -- the vehicle stopped answering during the transfer;
* ``nack``        -- the vehicle refused (MISSION_ACK error), with MAVSDK's reason;
* ``mismatch``    -- the downloaded mission differs from what was uploaded;
* ``no_home``     -- the vehicle reported no HOME_POSITION, needed to place the mission;
* ``refused``     -- the mission breaks a rule of the vehicle (first waypoint beyond
  MIS_DIST_1WP), checked before anything is sent;
* ``error``       -- anything else (bad URL, no home to convert around, ...).

An upload is reported as success ONLY after the download matched item for item (within
1e-7 deg, 1 mm), so a half-written mission is never reported as uploaded.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from autopilot import frames
from autopilot.link.urls import LinkUrlError, check_serial_device, parse_url
from autopilot.mission.mavlink_items import (
    MAV_MISSION_TYPE_FENCE,
    MAV_MISSION_TYPE_MISSION,
    MAV_MISSION_TYPE_RALLY,
    MISSION_TYPE_NAMES,
    ItemsError,
    MissionItemInt,
    fence_to_items,
    items_equivalent,
    items_to_fence,
    items_to_mission,
    items_to_rally,
    mission_to_items,
    mission_to_yaml,
    px4_returned_form,
    rally_to_items,
    with_fence_and_rally,
)
from autopilot.mission.schema import Home, Mission

#: Commands whose item has a position for PX4's first-waypoint check (MissionBlock::
#: item_contains_position): waypoint, loiters, land, takeoff, loiter-to-alt, VTOL.
_POSITION_COMMANDS = frozenset({16, 17, 19, 21, 22, 31, 84, 85})
_NAV_TAKEOFF = 22
#: PX4 v1.14.3's default MIS_DIST_1WP [m] (read from the bundled SITL); used only in
#: messages, the vehicle's own value is always read.
PX4_DEFAULT_MIS_DIST_1WP_M = 900.0
#: Longest wait [s] for the vehicle's HOME_POSITION when a mission is placed around it.
HOME_WAIT_S = 10.0


class TransferError(RuntimeError):
    """A failed transfer. ``kind`` is one of no_vehicle, timeout, nack, mismatch, error."""

    def __init__(self, kind: str, message: str):
        super().__init__(message)
        self.kind = kind


@dataclass(frozen=True, slots=True)
class UploadResult:
    """What an upload did: items sent and verified, and the home used for conversion.

    ``fence`` / ``rally`` are the FENCE / RALLY items sent (empty: that type was not sent).
    """

    items: tuple[MissionItemInt, ...]
    home: Home
    fence: tuple[MissionItemInt, ...] = ()
    rally: tuple[MissionItemInt, ...] = ()


def to_mavsdk(items: tuple[MissionItemInt, ...] | list[MissionItemInt]) -> list:
    """Our records -> ``mavsdk.plugins.mission_raw.MissionItem`` list."""
    from mavsdk.plugins.mission_raw import MissionItem

    return [
        MissionItem(
            it.seq, it.frame, it.command, it.current, it.autocontinue,
            it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, it.mission_type,
        )
        for it in items
    ]  # fmt: skip


def from_mavsdk(items: list) -> tuple[MissionItemInt, ...]:
    """``mavsdk`` MissionItem list -> our records."""
    return tuple(
        MissionItemInt(
            seq=int(i.seq),
            frame=int(i.frame),
            command=int(i.command),
            current=int(i.current),
            autocontinue=int(i.autocontinue),
            param1=float(i.param1),
            param2=float(i.param2),
            param3=float(i.param3),
            param4=float(i.param4),
            x=int(i.x),
            y=int(i.y),
            z=float(i.z),
            mission_type=int(i.mission_type),
        )
        for i in items
    )


_REASONS = {
    "TIMEOUT": ("timeout", "the vehicle stopped answering (MAVSDK retries exhausted)"),
    "NO_SYSTEM": ("no_vehicle", "the vehicle is not connected"),
    "DENIED": ("nack", "the vehicle denied the transfer (busy with another transfer?)"),
    "UNSUPPORTED": ("nack", "the vehicle rejected an item as unsupported (command or frame)"),
    "TOO_MANY_MISSION_ITEMS": ("nack", "the mission has more items than the vehicle stores"),
    "INVALID_ARGUMENT": ("nack", "the vehicle rejected an item parameter as invalid"),
    "INVALID_SEQUENCE": ("nack", "sequence error (items not contiguous)"),
    "CURRENT_INVALID": ("nack", "no single item has current=1"),
    "PROTOCOL_ERROR": ("nack", "mission protocol error"),
    "INT_MESSAGES_NOT_SUPPORTED": ("nack", "the vehicle does not support MISSION_ITEM_INT"),
    "TRANSFER_CANCELLED": ("error", "transfer cancelled"),
    "BUSY": ("nack", "a transfer is already running"),
    "NO_MISSION_AVAILABLE": ("nack", "the vehicle has no mission"),
}


def _mission_raw_error(exc: Exception, op: str) -> TransferError:
    result = getattr(exc, "result", None)
    name = getattr(result, "name", str(result))
    kind, text = _REASONS.get(name, ("error", "failed"))
    verb = "timed out" if kind == "timeout" else "failed"
    return TransferError(kind, f"{op} {verb}: {text} [MAVSDK {name}]")


async def _retry(op: Callable, attempts: int, log: Callable[[str], None], what: str) -> Any:
    """Run ``op()`` up to ``attempts`` times while it fails with a timeout."""
    for k in range(1, attempts + 1):
        try:
            return await op()
        except TransferError as exc:
            if exc.kind != "timeout" or k == attempts:
                raise
            log(f"{what}: {exc}; retrying ({k + 1}/{attempts})")
    raise AssertionError("unreachable")


class Link:
    """One MAVSDK connection to one vehicle (async context manager).

    Parameters
    ----------
    url : str
        Connection URL in any form of :mod:`autopilot.link.urls` (``udpin://127.0.0.1:14540``,
        ``udpin:127.0.0.1:14540``, ``/dev/ttyACM0,921600``, ...); given to MAVSDK in its own
        syntax. Raises :class:`autopilot.link.urls.LinkUrlError` if malformed.
    timeout_s : float
        Bound for waiting for the vehicle and for every operation [s].
    system_id : int | None
        Accept only this vehicle system id (None: the first autopilot).
    """

    def __init__(self, url: str, timeout_s: float = 30.0, system_id: int | None = 1):
        self.link_url = parse_url(url)
        self.url = self.link_url.to_mavsdk()
        self.timeout_s = timeout_s
        self.system_id = system_id
        self._sdk: Any = None
        self.system: Any = None

    async def __aenter__(self) -> Link:
        from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        if self.link_url.is_serial:  # absent / busy: say so, not "no heartbeat"
            try:
                check_serial_device(self.link_url.device)
            except OSError as exc:
                raise TransferError("error", str(exc)) from None
        self._sdk = Mavsdk(cfg)
        try:
            await asyncio.wait_for(self._sdk.add_any_connection(self.url), self.timeout_s)
        except Exception as exc:
            await self._close()
            raise TransferError("error", f"cannot open {self.url}: {exc}") from exc
        try:
            system = await asyncio.wait_for(
                self._sdk.first_autopilot(timeout_s=self.timeout_s), self.timeout_s + 1.0
            )
        except TimeoutError:
            system = None
        if system is None:
            await self._close()
            raise TransferError(
                "no_vehicle",
                f"no vehicle: no autopilot heartbeat at {self.url} within {self.timeout_s:g} s",
            )
        if self.system_id is not None:
            sysid = await asyncio.wait_for(system.get_system_id(), self.timeout_s)
            if sysid != self.system_id:
                await self._close()
                raise TransferError(
                    "no_vehicle", f"vehicle has system id {sysid}, expected {self.system_id}"
                )
        self.system = system
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self._close()

    async def _close(self) -> None:
        if self._sdk is not None:
            with contextlib.suppress(Exception):
                self._sdk.destroy()
            self._sdk = None

    def _plugin(self):
        from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync

        return MissionRawAsync(self.system)

    async def home(self, timeout_s: float | None = None) -> Home:
        """The vehicle's home (HOME_POSITION) [deg, deg, m AMSL], waiting at most ``timeout_s``."""
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

        tel = TelemetryAsync(self.system)
        bound = self.timeout_s if timeout_s is None else min(timeout_s, self.timeout_s)

        async def first():
            async for h in tel.subscribe_home():
                if math.isfinite(h.latitude_deg) and math.isfinite(h.longitude_deg):
                    return Home(h.latitude_deg, h.longitude_deg, h.absolute_altitude_m)
            raise TransferError("error", "home stream ended")

        try:
            return await asyncio.wait_for(first(), bound)
        except TimeoutError as exc:
            raise TransferError(
                "no_home",
                f"the vehicle reported no home position (HOME_POSITION) within {bound:g} s",
            ) from exc

    async def param_float(self, name: str) -> float | None:
        """A float parameter of the vehicle (None if it has no such parameter)."""
        from mavsdk.asyncio.plugins.param import ParamAsync

        try:
            return float(await asyncio.wait_for(ParamAsync(self.system).get_param_float(name),
                                                min(10.0, self.timeout_s)))  # fmt: skip
        except Exception:  # noqa: BLE001 - absent parameter, wrong type or timeout
            return None

    async def upload(
        self,
        items: tuple[MissionItemInt, ...],
        progress: Callable[[float], None] | None = None,
        mission_type: int = MAV_MISSION_TYPE_MISSION,
    ) -> None:
        """Upload ``items`` of one MAV_MISSION_TYPE (MAVSDK handles retries).

        MISSION goes through ``upload_mission_with_progress``, FENCE / RALLY through
        MAVSDK mission_raw's ``upload_geofence`` / ``upload_rally_points`` (raw items, so
        polygons, circles, inclusion and exclusion all pass). Raises :class:`TransferError`.
        """
        from mavsdk.plugins.mission_raw import MissionPlan

        mr = self._plugin()
        what = f"{MISSION_TYPE_NAMES[mission_type]} upload"

        async def run():
            if mission_type == MAV_MISSION_TYPE_FENCE:
                await mr.upload_geofence(to_mavsdk(items))
            elif mission_type == MAV_MISSION_TYPE_RALLY:
                await mr.upload_rally_points(to_mavsdk(items))
            else:
                async for _result, data in mr.upload_mission_with_progress(
                    MissionPlan(to_mavsdk(items))
                ):
                    if progress is not None and math.isfinite(data.progress):
                        progress(float(data.progress))

        try:
            await asyncio.wait_for(run(), self.timeout_s)
        except TimeoutError as exc:
            with contextlib.suppress(Exception):
                await asyncio.wait_for(mr.cancel_mission_upload(), 2.0)
            raise TransferError(
                "timeout", f"{what} timed out after {self.timeout_s:g} s (vehicle not answering)"
            ) from exc
        except TransferError:
            raise
        except Exception as exc:  # MissionRawError
            raise _mission_raw_error(exc, what) from exc

    async def download(
        self, mission_type: int = MAV_MISSION_TYPE_MISSION
    ) -> tuple[MissionItemInt, ...]:
        """Download the vehicle's items of one MAV_MISSION_TYPE; raises :class:`TransferError`."""
        mr = self._plugin()
        op = {
            MAV_MISSION_TYPE_FENCE: mr.download_geofence,
            MAV_MISSION_TYPE_RALLY: mr.download_rallypoints,
        }.get(mission_type, mr.download_mission)
        what = f"{MISSION_TYPE_NAMES[mission_type]} download"
        try:
            got = await asyncio.wait_for(op(), self.timeout_s)
        except TimeoutError as exc:
            with contextlib.suppress(Exception):
                await asyncio.wait_for(mr.cancel_mission_download(), 2.0)
            raise TransferError("timeout", f"{what} timed out after {self.timeout_s:g} s") from exc
        except Exception as exc:
            if getattr(getattr(exc, "result", None), "name", "") == "NO_MISSION_AVAILABLE":
                return ()
            raise _mission_raw_error(exc, what) from exc
        return from_mavsdk(got)

    async def clear(self, mission_type: int = MAV_MISSION_TYPE_MISSION) -> None:
        """Clear one MAV_MISSION_TYPE on the vehicle; raises :class:`TransferError`.

        MISSION: mission_raw ``clear_mission``; FENCE: the geofence plugin's
        ``clear_geofence``; RALLY: MISSION_CLEAR_ALL(mission_type 2) through MAVSDK's
        mavlink_direct plugin (MAVSDK has no rally clear, and refuses an empty rally
        upload with NO_MISSION_AVAILABLE), waiting for the vehicle's MISSION_ACK.
        """
        what = f"{MISSION_TYPE_NAMES[mission_type]} clear"

        async def run():
            if mission_type == MAV_MISSION_TYPE_FENCE:
                from mavsdk.asyncio.plugins.geofence import GeofenceAsync

                await GeofenceAsync(self.system).clear_geofence()
            elif mission_type == MAV_MISSION_TYPE_RALLY:
                await self._clear_all(MAV_MISSION_TYPE_RALLY)
            else:
                await self._plugin().clear_mission()

        try:
            await asyncio.wait_for(run(), self.timeout_s)
        except TimeoutError as exc:
            raise TransferError("timeout", f"{what} timed out after {self.timeout_s:g} s") from exc
        except TransferError:
            raise
        except Exception as exc:
            raise _mission_raw_error(exc, what) from exc

    async def _clear_all(self, mission_type: int, attempts: int = 3, wait_s: float = 1.5) -> None:
        """MISSION_CLEAR_ALL(mission_type) and its MISSION_ACK, through mavlink_direct."""
        from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
        from mavsdk.plugins.mavlink_direct import MavlinkMessage

        md = MavlinkDirectAsync(self.system)
        sysid = await self.system.get_system_id()
        acks: asyncio.Queue = asyncio.Queue()

        async def listen():
            async for msg in md.subscribe_message("MISSION_ACK"):
                fields = json.loads(msg.fields_json or "{}")
                if int(fields.get("mission_type", -1)) == mission_type:
                    await acks.put(int(fields.get("type", -1)))

        task = asyncio.ensure_future(listen())
        try:
            await asyncio.sleep(0.1)  # subscribed before the request goes out
            body = {"target_system": sysid, "target_component": 1, "mission_type": mission_type}
            for _ in range(attempts):
                await md.send_message(
                    MavlinkMessage("MISSION_CLEAR_ALL", 0, 0, sysid, 1, json.dumps(body))
                )
                try:
                    result = await asyncio.wait_for(acks.get(), wait_s)
                except TimeoutError:
                    continue
                if result != 0:
                    raise TransferError("nack", f"the vehicle refused the clear (MISSION_ACK "
                                        f"type {result})")  # fmt: skip
                return
            raise TransferError("timeout", f"no MISSION_ACK to the clear after {attempts} tries")
        finally:
            task.cancel()
            with contextlib.suppress(BaseException):
                await task


# --------------------------------------------------------------------------- operations
async def upload_home(
    link: Link, mission: Mission, log: Callable[[str], None] = lambda s: None
) -> Home:
    """The home a mission is placed around for an upload (see ``docs/missions.md``).

    * ``local_enu`` / ``local_ned``: ALWAYS the vehicle's HOME_POSITION (bounded wait;
      :class:`TransferError` ``no_home`` when it reports none) -- the mission's own
      ``home`` only serves offline conversions and the simulation;
    * ``global``: the mission's ``home`` if it has one (a null altitude takes the
      vehicle's home altitude), else the vehicle's.
    """
    if mission.frame != "global" or mission.home is None or mission.home.alt_m is None:
        try:
            vh = await link.home(timeout_s=HOME_WAIT_S)
        except TransferError as exc:
            if exc.kind != "no_home":
                raise
            why = (
                f"a '{mission.frame}' mission is placed around the vehicle's own home"
                if mission.frame != "global"
                else "the mission has no home altitude (null) to take from the vehicle"
                if mission.home is not None
                else "the mission has no home"
            )
            raise TransferError(
                "no_home",
                f"{exc}; {why}: refusing to upload (wait until the vehicle has a "
                "position fix and a home, then retry)",
            ) from exc
        if mission.frame != "global":
            log(f"placing the '{mission.frame}' mission at the vehicle's home "
                f"({vh.lat_deg:.7f}, {vh.lon_deg:.7f}, {vh.alt_m:.2f} m AMSL)")  # fmt: skip
            return vh
        if mission.home is not None:
            log(f"mission home altitude is null: using the vehicle's {vh.alt_m:.2f} m AMSL")
            return Home(mission.home.lat_deg, mission.home.lon_deg, vh.alt_m)
        log("mission has no home: using the vehicle's HOME_POSITION")
        return vh
    return mission.home


def first_waypoint_problem(
    items: tuple[MissionItemInt, ...], vehicle_home: Home, max_dist_m: float | None
) -> str | None:
    """PX4's MIS_DIST_1WP rule: why the first positioned item is too far (None if fine).

    Like PX4 v1.14 (``MissionFeasibilityChecker::checkDistanceToFirstWaypoint``): the
    horizontal distance from the vehicle's home to the first item with a position must be
    below ``max_dist_m``; ``max_dist_m`` <= 0 (or unknown) disables the check. A takeoff
    within 1 m of the home (ours: placed there) is skipped, so that the check applies to
    the first waypoint the mission author placed.
    """
    if max_dist_m is None or not max_dist_m > 0:
        return None
    for it in items:
        if it.command in _POSITION_COMMANDS and it.frame in (0, 3, 5, 6):
            d = _great_circle_m(it.x / 1e7, it.y / 1e7, vehicle_home.lat_deg,
                                vehicle_home.lon_deg)  # fmt: skip
            if it.command == _NAV_TAKEOFF and d < 1.0:
                # our own takeoff is placed at the vehicle's home (the YAML takeoff has no
                # horizontal position): PX4's check would pass trivially, so it applies to
                # the first item after it (stricter than PX4, on purpose)
                continue
            if d < max_dist_m:
                return None
            return (
                f"the first waypoint (item {it.seq}, at {it.x / 1e7:.7f}, {it.y / 1e7:.7f}) is "
                f"{d:,.0f} m from the vehicle's home ({vehicle_home.lat_deg:.7f}, "
                f"{vehicle_home.lon_deg:.7f}); the vehicle's MIS_DIST_1WP is {max_dist_m:g} m, "
                "so PX4 would refuse to fly it: plan the mission where the vehicle is"
            )
    return None


def _great_circle_m(lat0: float, lon0: float, lat1: float, lon1: float) -> float:
    """Great-circle distance [m] (haversine, PX4's ``get_distance_to_next_waypoint``)."""
    p0, p1 = math.radians(lat0), math.radians(lat1)
    dp, dl = p1 - p0, math.radians(lon1 - lon0)
    a = math.sin(dp / 2) ** 2 + math.cos(p0) * math.cos(p1) * math.sin(dl / 2) ** 2
    return 2.0 * frames.EARTH_RADIUS_M * math.asin(min(1.0, math.sqrt(a)))


def _fence_diffs(a: tuple[MissionItemInt, ...], b: tuple[MissionItemInt, ...]) -> list[str]:
    """FENCE / RALLY lists as PX4 returns them: frame 5, autocontinue 0; compare content."""
    if len(a) != len(b):
        return [f"{len(a)} items vs {len(b)} items"]
    out = []
    for ia, ib in zip(a, b, strict=True):
        if (ia.command, ia.x, ia.y) != (ib.command, ib.x, ib.y) or abs(
            ia.param1 - ib.param1
        ) > 1e-3:
            out.append(f"item {ia.seq}: {ia.command} at ({ia.x}, {ia.y}) p1 {ia.param1} != "
                       f"{ib.command} at ({ib.x}, {ib.y}) p1 {ib.param1}")  # fmt: skip
        elif ia.mission_type == MAV_MISSION_TYPE_RALLY and abs(ia.z - ib.z) > 1e-3:
            out.append(f"item {ia.seq}: z {ia.z} != {ib.z}")
    return out


async def upload_and_verify(
    link: Link,
    mission: Mission,
    progress: Callable[[float], None] | None = None,
    log: Callable[[str], None] = lambda s: None,
    attempts: int = 3,
) -> UploadResult:
    """Place, check, upload and verify the mission, its fences and its rally points.

    The home comes from :func:`upload_home`; the first waypoint is checked against the
    vehicle's MIS_DIST_1WP; then MISSION, FENCE (if the mission has polygons / circles) and
    RALLY (if it has rally points) are each uploaded and downloaded again for comparison.
    A timed-out transfer is retried up to ``attempts`` times; success is returned only
    after every download matched. Raises :class:`TransferError` on any failure.
    """
    home = await upload_home(link, mission, log)
    try:
        items = mission_to_items(mission, home=home)
        fence = fence_to_items(mission, home=home)
        rally = rally_to_items(mission, home=home)
    except ValueError as exc:
        raise TransferError("error", str(exc)) from exc
    vehicle_home = home
    if mission.frame == "global":
        with contextlib.suppress(TransferError):
            vehicle_home = await link.home(timeout_s=HOME_WAIT_S)
    max_dist = await link.param_float("MIS_DIST_1WP")
    if max_dist is None:
        log("the vehicle has no MIS_DIST_1WP parameter: first-waypoint distance not checked")
    problem = first_waypoint_problem(items, vehicle_home, max_dist)
    if problem is not None:
        raise TransferError("refused", problem)
    log(f"uploading {len(items)} items")
    await _retry(lambda: link.upload(items, progress), attempts, log, "upload")
    log("verifying: downloading the mission back")
    got = await _retry(link.download, attempts, log, "verification download")
    # compared with what PX4 can send back (it drops e.g. DO_SET_ROI's mode at a location)
    diffs = items_equivalent(tuple(px4_returned_form(it) for it in items), got)
    if diffs:
        shown = "; ".join(diffs[:5]) + (" ..." if len(diffs) > 5 else "")
        raise TransferError("mismatch", f"verification failed: {shown}")
    for mtype, sent in ((MAV_MISSION_TYPE_FENCE, fence), (MAV_MISSION_TYPE_RALLY, rally)):
        name = MISSION_TYPE_NAMES[mtype]
        if not sent:
            log(f"{name}: none in the mission; the vehicle's {name} is left as it is")
            continue
        log(f"uploading {len(sent)} {name} items")
        await _retry(lambda s=sent, t=mtype: link.upload(s, mission_type=t), attempts, log,
                     f"{name} upload")  # fmt: skip
        back = await _retry(lambda t=mtype: link.download(t), attempts, log, f"{name} download")
        diffs = _fence_diffs(sent, back)
        if diffs:
            raise TransferError("mismatch", f"{name} verification failed: {'; '.join(diffs[:5])}")
    return UploadResult(items, home, fence, rally)


async def download_mission(
    link: Link,
    frame: str = "global",
    name: str = "downloaded",
    attempts: int = 3,
    log: Callable[[str], None] = lambda s: None,
    types: tuple[int, ...] = (MAV_MISSION_TYPE_MISSION,),
) -> Mission:
    """Download and decode the vehicle's mission (home from HOME_POSITION).

    With FENCE / RALLY in ``types`` their items are added as ``geofence.polygons`` /
    ``circles`` and ``rally`` (only for ``frame='global'``).
    """
    items = await _retry(link.download, attempts, log, "download")
    if not items:
        raise TransferError("nack", "the vehicle has no mission")
    home = await link.home()
    try:
        m = items_to_mission(items, home, frame=frame, name=name)
    except ValueError as exc:
        raise TransferError("error", f"cannot convert the downloaded mission: {exc}") from exc
    if frame != "global" or not ({MAV_MISSION_TYPE_FENCE, MAV_MISSION_TYPE_RALLY} & set(types)):
        return m
    got: dict[int, tuple[MissionItemInt, ...]] = {}
    for t in (MAV_MISSION_TYPE_FENCE, MAV_MISSION_TYPE_RALLY):
        if t not in types:
            continue
        name = MISSION_TYPE_NAMES[t]
        try:
            got[t] = await _retry(lambda t=t: link.download(t), attempts, log, f"{name} download")
        except TransferError as exc:  # e.g. a vehicle without fences: the mission still counts
            log(f"warning: {exc}; the YAML has no {name}")
    fence, rally = got.get(MAV_MISSION_TYPE_FENCE, ()), got.get(MAV_MISSION_TYPE_RALLY, ())
    try:
        polys, circles = items_to_fence(fence)
        points = items_to_rally(rally)
    except ItemsError as exc:
        raise TransferError("error", f"cannot convert the downloaded fence/rally: {exc}") from exc
    # PX4 returns rally points in frame 5 with the altitude value as uploaded (relative)
    log(f"fence: {len(polys)} polygons, {len(circles)} circles; rally: {len(points)} points")
    return with_fence_and_rally(m, polys, circles, points)


# --------------------------------------------------------------------------- CLI glue
def run_cli(op: Callable, args: Any, **kw: Any) -> int:
    """Run one CLI operation (``upload_and_verify``, ``download_to_yaml``, ``clear``)."""

    def log(s: str) -> None:
        print(s, file=sys.stderr)

    try:
        parse_url(args.connect)
    except LinkUrlError as exc:
        log(f"error (usage): {exc}")
        return 2

    async def main() -> int:
        async with Link(args.connect, args.timeout, args.system_id) as link:
            log(f"connected to system {args.system_id} at {args.connect}")
            return await op(link, log=log, **kw)

    try:
        return asyncio.run(asyncio.wait_for(main(), 4.0 * args.timeout + 10.0))
    except TransferError as exc:
        log(f"error ({exc.kind}): {exc}")
        return 1
    except TimeoutError:
        log(f"error (timeout): no result within {4.0 * args.timeout + 10.0:g} s")
        return 1


async def cli_upload(link: Link, mission: Mission, log: Callable[[str], None]) -> int:
    """``mission upload``: progress to stderr; 0 only after the verification matched."""
    last = [-1]

    def progress(p: float) -> None:
        pct = int(round(100 * p))
        if pct // 10 != last[0] // 10 or pct == 100:
            log(f"upload: {pct:3d} %")
        last[0] = pct

    res = await upload_and_verify(link, mission, progress, log)
    extra = "".join(
        f", {len(x)} {n} items" for x, n in ((res.fence, "fence"), (res.rally, "rally")) if x
    )
    log(f"uploaded and verified {len(res.items)} items{extra} ({mission.name})")
    return 0


async def download_to_yaml(
    link: Link,
    out: str,
    frame: str = "global",
    log: Callable[[str], None] = print,
    types: tuple[int, ...] = (MAV_MISSION_TYPE_MISSION,),
) -> int:
    """``mission download --out FILE.yaml [--type ...]``."""
    m = await download_mission(link, frame=frame, log=log, types=types)
    with open(out, "w", encoding="utf-8") as f:
        f.write(mission_to_yaml(m))
    log(f"downloaded {len(m.items)} items to {out}")
    return 0


async def clear(
    link: Link,
    log: Callable[[str], None] = print,
    types: tuple[int, ...] = (MAV_MISSION_TYPE_MISSION,),
) -> int:
    """``mission clear [--type ...]``."""
    for t in types:
        await link.clear(t)
        log(f"{MISSION_TYPE_NAMES[t]} cleared")
    return 0
