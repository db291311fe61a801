"""Mission upload / download / clear over MAVLink with MAVSDK ``mission_raw`` (I/O adapter).

The protocol work (retries, sequencing, MISSION_ACK handling) is MAVSDK's; this module
connects, converts our records (:mod:`autopilot.mission.mavlink_items`) to and from
MAVSDK's ``MissionItem``, verifies an upload by downloading it again, bounds every await
with a timeout and turns each failure into one clear :class:`TransferError`:

* ``no_vehicle``  -- no autopilot heartbeat at the URL in time (vehicle not responding);
* ``timeout``     -- the vehicle stopped answering during the transfer;
* ``nack``        -- the vehicle refused (MISSION_ACK error), with MAVSDK's reason;
* ``mismatch``    -- the downloaded mission differs from what was uploaded;
* ``error``       -- anything else (bad URL, no home to convert around, ...).

An upload is reported as success ONLY after the download matched item for item (within
1e-7 deg, 1 mm), so a half-written mission is never reported as uploaded.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from autopilot.link.urls import LinkUrlError, check_serial_device, parse_url
from autopilot.mission.mavlink_items import (
    MissionItemInt,
    items_equivalent,
    items_to_mission,
    mission_to_items,
    mission_to_yaml,
)
from autopilot.mission.schema import Home, Mission


class TransferError(RuntimeError):
    """A failed transfer. ``kind`` is one of no_vehicle, timeout, nack, mismatch, error."""

    def __init__(self, kind: str, message: str):
        super().__init__(message)
        self.kind = kind


@dataclass(frozen=True, slots=True)
class UploadResult:
    """What an upload did: items sent and verified, and the home used for conversion."""

    items: tuple[MissionItemInt, ...]
    home: Home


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

    async def home(self) -> Home:
        """The vehicle's home (HOME_POSITION) [deg, deg, m AMSL]."""
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

        tel = TelemetryAsync(self.system)

        async def first():
            async for h in tel.subscribe_home():
                if math.isfinite(h.latitude_deg) and math.isfinite(h.longitude_deg):
                    return Home(h.latitude_deg, h.longitude_deg, h.absolute_altitude_m)
            raise TransferError("error", "home stream ended")

        try:
            return await asyncio.wait_for(first(), self.timeout_s)
        except TimeoutError as exc:
            raise TransferError(
                "timeout", f"no HOME_POSITION from the vehicle within {self.timeout_s:g} s"
            ) from exc

    async def upload(
        self,
        items: tuple[MissionItemInt, ...],
        progress: Callable[[float], None] | None = None,
    ) -> None:
        """Upload ``items`` (MAVSDK handles retries); raises :class:`TransferError`."""
        from mavsdk.plugins.mission_raw import MissionPlan

        mr = self._plugin()
        plan = MissionPlan(to_mavsdk(items))

        async def run():
            async for _result, data in mr.upload_mission_with_progress(plan):
                if progress is not None and math.isfinite(data.progress):
                    progress(float(data.progress))

        try:
            await asyncio.wait_for(run(), self.timeout_s)
        except TimeoutError as exc:
            with contextlib.suppress(Exception):
                await asyncio.wait_for(mr.cancel_mission_upload(), 2.0)
            raise TransferError(
                "timeout", f"upload timed out after {self.timeout_s:g} s (vehicle not answering)"
            ) from exc
        except TransferError:
            raise
        except Exception as exc:  # MissionRawError
            raise _mission_raw_error(exc, "upload") from exc

    async def download(self) -> tuple[MissionItemInt, ...]:
        """Download the vehicle's mission items; raises :class:`TransferError`."""
        mr = self._plugin()
        try:
            got = await asyncio.wait_for(mr.download_mission(), self.timeout_s)
        except TimeoutError as exc:
            with contextlib.suppress(Exception):
                await asyncio.wait_for(mr.cancel_mission_download(), 2.0)
            raise TransferError(
                "timeout", f"download timed out after {self.timeout_s:g} s"
            ) from exc
        except Exception as exc:
            raise _mission_raw_error(exc, "download") from exc
        return from_mavsdk(got)

    async def clear(self) -> None:
        """Clear the vehicle's mission; raises :class:`TransferError`."""
        mr = self._plugin()
        try:
            await asyncio.wait_for(mr.clear_mission(), self.timeout_s)
        except TimeoutError as exc:
            raise TransferError("timeout", f"clear timed out after {self.timeout_s:g} s") from exc
        except Exception as exc:
            raise _mission_raw_error(exc, "clear") from exc


# --------------------------------------------------------------------------- operations
async def upload_and_verify(
    link: Link,
    mission: Mission,
    progress: Callable[[float], None] | None = None,
    log: Callable[[str], None] = lambda s: None,
    attempts: int = 3,
) -> UploadResult:
    """Convert, upload, download and compare. Raises :class:`TransferError` on any failure.

    A timed-out upload or verification download is retried (whole transfer) up to
    ``attempts`` times; success is returned only after the download matched.
    """
    home = mission.home
    if home is None:
        log("mission has no home: using the vehicle's HOME_POSITION")
        home = await link.home()
    try:
        items = mission_to_items(mission, home=home)
    except ValueError as exc:
        raise TransferError("error", str(exc)) from exc
    log(f"uploading {len(items)} items")
    await _retry(lambda: link.upload(items, progress), attempts, log, "upload")
    log("verifying: downloading the mission back")
    got = await _retry(link.download, attempts, log, "verification download")
    diffs = items_equivalent(items, got)
    if diffs:
        shown = "; ".join(diffs[:5]) + (" ..." if len(diffs) > 5 else "")
        raise TransferError("mismatch", f"verification failed: {shown}")
    return UploadResult(items, home)


async def download_mission(
    link: Link,
    frame: str = "global",
    name: str = "downloaded",
    attempts: int = 3,
    log: Callable[[str], None] = lambda s: None,
) -> Mission:
    """Download and decode the vehicle's mission (home from HOME_POSITION)."""
    items = await _retry(link.download, attempts, log, "download")
    if not items:
        raise TransferError("nack", "the vehicle has no mission")
    home = await link.home()
    try:
        return items_to_mission(items, home, frame=frame, name=name)
    except ValueError as exc:
        raise TransferError("error", f"cannot convert the downloaded mission: {exc}") from exc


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
    log(f"uploaded and verified {len(res.items)} items ({mission.name})")
    return 0


async def download_to_yaml(
    link: Link, out: str, frame: str = "global", log: Callable[[str], None] = print
) -> int:
    """``mission download --out FILE.yaml``."""
    m = await download_mission(link, frame=frame, log=log)
    with open(out, "w", encoding="utf-8") as f:
        f.write(mission_to_yaml(m))
    log(f"downloaded {len(m.items)} items to {out}")
    return 0


async def clear(link: Link, log: Callable[[str], None] = print) -> int:
    """``mission clear``."""
    await link.clear()
    log("mission cleared")
    return 0
