"""Vehicle-side MAVLink mission protocol server: a PURE state machine (no sockets, no clock).

Events in, actions out: ``handle(msg, now_s)`` takes one received pymavlink message and
returns the messages to send; ``tick(now_s)`` (call it at >= 20 Hz) returns retries and
timeouts. The runner packs and sends what is returned (its own system/component id in
the MAVLink header) and never needs to look inside. Time is only ever an argument.

API for the virtual Pixhawk runner (``sitl_plant/vehicle/runner.py``)::

    server = MissionServer(system_id=1, component_id=1)
    for out in server.handle(msg, now_s): send(out)     # every received message
    for out in server.tick(now_s): send(out)            # periodically (>= 20 Hz)
    server.items          # tuple[MissionItemInt, ...]: the accepted mission (never partial)
    server.fence_items, server.rally_items   # the stored FENCE / RALLY lists (PX4's form)
    server.generation     # +1 every time the stored mission changes (upload or clear)
    server.current_seq    # current item index (0 after an upload; set_current() moves it)
    server.set_current(seq) -> bool   # e.g. for MAV_CMD_DO_SET_MISSION_CURRENT / progress
    server.mission_current_message()  # MISSION_CURRENT for the 1 Hz progress stream
    server.item_reached_message(seq)  # MISSION_ITEM_REACHED when the vehicle reaches seq
    server.busy, server.state         # "idle" | "upload" | "download"

Messages handled (all others return ``[]``; messages addressed to another system or
component are ignored):

* Upload: MISSION_COUNT -> MISSION_REQUEST_INT(0..n-1), each answered by MISSION_ITEM_INT
  -> MISSION_ACK(ACCEPTED). The new list replaces the stored one only when complete; a
  failed or timed-out upload leaves the old mission in place. A count of 0 clears.
* Download: MISSION_REQUEST_LIST -> MISSION_COUNT; each MISSION_REQUEST_INT is answered
  with MISSION_ITEM_INT; the client's MISSION_ACK ends the transfer.
* MISSION_CLEAR_ALL -> ACK(ACCEPTED); MISSION_SET_CURRENT -> MISSION_CURRENT (or
  ACK(INVALID_SEQUENCE) for a bad index).

PX4 behaviour reproduced:

* during an upload the server re-requests the expected item every ``retry_s`` = 250 ms
  and aborts after ``timeout_s`` = 5 s without a valid item (MISSION_ACK
  OPERATION_CANCELLED is sent, the old mission is kept); a download is dropped after 5 s
  of client silence (the client drives download retries);
* one transfer at a time: a MISSION_COUNT or MISSION_REQUEST_LIST from another partner
  while busy gets MISSION_ACK(DENIED); the same partner restarting is allowed;
* out-of-sequence (and duplicate) items are ignored: the expected one is re-requested;
  the last item re-sent after the upload completed (our ACK was lost) is ACKed again;
* legacy messages are ANSWERED, not rejected: a legacy MISSION_REQUEST gets a legacy
  MISSION_ITEM (float lat/lon in degrees, the non-INT variant of the frame), and a legacy
  MISSION_ITEM received during an upload is accepted as the equivalent INT item;
* mission types MISSION (0), FENCE (1) and RALLY (2) are stored separately, uploaded,
  downloaded and cleared per type (CLEAR_ALL with MAV_MISSION_TYPE_ALL clears all three),
  every request / ACK carrying the transfer's mission_type. Fence and rally items are
  stored as PX4 stores them: downloaded in MAV_FRAME_GLOBAL_INT (5), autocontinue 0,
  current 1 on item 0; a rally item is always returned as NAV_RALLY_POINT (5100). A fence
  or rally command (5000-5004, 5100) in a MISSION upload: ACK(MAV_MISSION_ERROR);
  positioned mission items keep only the params PX4 sends back
  (:func:`autopilot.mission.mavlink_items.px4_returned_form`: e.g. DO_SET_ROI at a
  location comes back with param1 = 0, as on PX4);
* frames and commands exactly as PX4 v1.14.3's ``parse_mavlink_mission_item``
  (:data:`autopilot.mission.mavlink_items.PX4_GLOBAL_FRAME_COMMANDS` /
  ``PX4_MISSION_FRAME_COMMANDS``): global frames 0, 3 (and 5, 6 in MISSION_ITEM_INT,
  stored as 5 / 6) take the positional commands, MAV_FRAME_MISSION (2) the DO / CONDITION
  commands (and NAV_RETURN_TO_LAUNCH, NAV_DELAY); a command outside the frame's list:
  ACK(UNSUPPORTED); DO_SET_ROI / NAV_ROI with a mode the frame does not allow:
  ACK(INVALID_PARAM1); any other frame (local, terrain 10 / 11, ...):
  ACK(UNSUPPORTED_FRAME); each aborts the upload and keeps the old list;
* stricter than PX4 (documented in ``docs/missions.md``): a navigation item with
  a NaN altitude gets ACK(INVALID_PARAM7) and one with latitude / longitude out of range
  ACK(INVALID_PARAM5_X / 6_Y); PX4 accepts both and then fails its feasibility check.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from pymavlink.dialects.v20 import common as mavlink2

from autopilot.mission.mavlink_items import (
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_INT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MAV_FRAME_MISSION,
    MAV_MISSION_TYPE_ALL,
    MAV_MISSION_TYPE_FENCE,
    MAV_MISSION_TYPE_MISSION,
    MAV_MISSION_TYPE_RALLY,
    PX4_GLOBAL_FRAME_COMMANDS,
    PX4_MISSION_FRAME_COMMANDS,
    MissionItemInt,
    px4_returned_form,
)

MAV_CMD_DO_JUMP = 177
MAV_CMD_NAV_RALLY_POINT = 5100
_TYPES = (MAV_MISSION_TYPE_MISSION, MAV_MISSION_TYPE_FENCE, MAV_MISSION_TYPE_RALLY)
#: fence / rally commands, refused in a MISSION upload with MAV_MISSION_ERROR (as PX4)
_GEO_COMMANDS = frozenset({5000, 5001, 5002, 5003, 5004, 5100})
_ROI_COMMANDS = frozenset({80, 201})
#: Commands accepted in an upload: PX4 v1.14.3's, per frame (see the module docstring).
SUPPORTED_COMMANDS = PX4_GLOBAL_FRAME_COMMANDS | PX4_MISSION_FRAME_COMMANDS
_POSITION_FRAMES = (
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_GLOBAL_INT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
)
#: frames 0 / 3 of a MISSION_ITEM_INT are stored (and downloaded) as 5 / 6, as PX4 does
_STORE_FRAME = {MAV_FRAME_GLOBAL: MAV_FRAME_GLOBAL_INT,
                MAV_FRAME_GLOBAL_RELATIVE_ALT: MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}  # fmt: skip
_INT_FRAMES = (MAV_FRAME_GLOBAL_INT, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
#: INT frame -> legacy float frame, for answering a legacy MISSION_REQUEST
_LEGACY_FRAME = {
    MAV_FRAME_GLOBAL_INT: MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: MAV_FRAME_GLOBAL_RELATIVE_ALT,
}
_INT_FRAME = {v: k for k, v in _LEGACY_FRAME.items()}


@dataclass(slots=True)
class _Transfer:
    kind: str  # "upload" | "download"
    partner: tuple[int, int]
    count: int
    next_seq: int = 0
    last_rx_s: float = 0.0
    last_tx_s: float = 0.0
    staged: list | None = None
    mission_type: int = MAV_MISSION_TYPE_MISSION


class MissionServer:
    """PX4-like mission protocol server (see module docstring).

    Parameters
    ----------
    system_id, component_id : int
        This vehicle's ids (messages addressed elsewhere are ignored).
    retry_s : float
        Re-request period during an upload [s] (PX4: 0.25).
    timeout_s : float
        Abort a transfer after this much partner silence [s] (PX4: 5).
    max_items : int
        Largest list accepted per mission type (larger counts get MAV_MISSION_NO_SPACE).
    """

    def __init__(
        self,
        system_id: int = 1,
        component_id: int = 1,
        retry_s: float = 0.25,
        timeout_s: float = 5.0,
        max_items: int = 500,
    ):
        self.system_id = system_id
        self.component_id = component_id
        self.retry_s = retry_s
        self.timeout_s = timeout_s
        self.max_items = max_items
        self._lists: dict[int, tuple[MissionItemInt, ...]] = {t: () for t in _TYPES}
        self._t: _Transfer | None = None
        self.current_seq = 0
        self.generation = 0
        #: +1 per stored change of each type (``generation`` is the MISSION one)
        self.generations: dict[int, int] = {t: 0 for t in _TYPES}
        self._last_upload: tuple[tuple[int, int], int, int] | None = None
        #: last transfer outcome for logs: e.g. "upload accepted (5 items)"
        self.last_event = ""

    # ------------------------------------------------------------------ state
    @property
    def items(self) -> tuple[MissionItemInt, ...]:
        """The stored (complete, accepted) mission."""
        return self._lists[MAV_MISSION_TYPE_MISSION]

    @property
    def _items(self) -> tuple[MissionItemInt, ...]:
        return self._lists[MAV_MISSION_TYPE_MISSION]

    @property
    def fence_items(self) -> tuple[MissionItemInt, ...]:
        """The stored geofence (MAV_MISSION_TYPE_FENCE), as it is downloaded."""
        return self._lists[MAV_MISSION_TYPE_FENCE]

    @property
    def rally_items(self) -> tuple[MissionItemInt, ...]:
        """The stored rally points (MAV_MISSION_TYPE_RALLY), as they are downloaded."""
        return self._lists[MAV_MISSION_TYPE_RALLY]

    @property
    def state(self) -> str:
        """ "idle", "upload" or "download"."""
        return self._t.kind if self._t is not None else "idle"

    @property
    def busy(self) -> bool:
        """True while a transfer runs."""
        return self._t is not None

    def set_current(self, seq: int) -> bool:
        """Make ``seq`` the current item; False (no change) if out of range."""
        if 0 <= seq < len(self._items):
            self.current_seq = seq
            return True
        return False

    def mission_current_message(self) -> mavlink2.MAVLink_mission_current_message:
        """MISSION_CURRENT(current_seq, total) for the 1 Hz progress stream."""
        return mavlink2.MAVLink_mission_current_message(self.current_seq, len(self._items), 0, 0)

    @staticmethod
    def item_reached_message(seq: int) -> mavlink2.MAVLink_mission_item_reached_message:
        """MISSION_ITEM_REACHED(seq)."""
        return mavlink2.MAVLink_mission_item_reached_message(seq)

    # ------------------------------------------------------------------ events
    def handle(self, msg, now_s: float, src: tuple[int, int] | None = None) -> list:
        """React to one received message; returns the messages to send.

        ``src`` = (system, component) of the sender; default: from the message header.
        """
        t = msg.get_type()
        handler = _HANDLERS.get(t)
        if handler is None:
            return []
        if getattr(msg, "target_system", self.system_id) not in (self.system_id, 0):
            return []
        if getattr(msg, "target_component", self.component_id) not in (self.component_id, 0):
            return []
        if src is None:
            src = (msg.get_srcSystem(), msg.get_srcComponent())
        return handler(self, msg, now_s, src)

    def tick(self, now_s: float) -> list:
        """Retries and timeouts; returns the messages to send."""
        tr = self._t
        if tr is None:
            return []
        if now_s - tr.last_rx_s >= self.timeout_s:
            self._t = None
            self.last_event = f"{tr.kind} timed out after {self.timeout_s:g} s of silence"
            if tr.kind == "upload":
                return [
                    self._ack(tr.partner, mavlink2.MAV_MISSION_OPERATION_CANCELLED, tr.mission_type)
                ]
            return []
        if tr.kind == "upload" and now_s - tr.last_tx_s >= self.retry_s:
            tr.last_tx_s = now_s
            return [self._request(tr.partner, tr.next_seq, tr.mission_type)]
        return []

    # ------------------------------------------------------------------ upload
    def _on_count(self, msg, now: float, src) -> list:
        mtype = int(getattr(msg, "mission_type", 0))
        if mtype not in _TYPES:
            return [self._ack(src, mavlink2.MAV_MISSION_UNSUPPORTED, mtype)]
        if self._t is not None and self._t.partner != src:
            return [self._ack(src, mavlink2.MAV_MISSION_DENIED, mtype)]
        count = int(msg.count)
        if count == 0:
            self._t = None
            self._replace(mtype, ())
            self.last_event = f"{_NAMES[mtype]} cleared (count 0)"
            return [self._ack(src, mavlink2.MAV_MISSION_ACCEPTED, mtype)]
        if count > self.max_items:
            self._t = None
            return [self._ack(src, mavlink2.MAV_MISSION_NO_SPACE, mtype)]
        self._last_upload = None
        self._t = _Transfer("upload", src, count, 0, now, now, [], mtype)
        return [self._request(src, 0, mtype)]

    def _on_item(self, msg, now: float, src) -> list:
        tr = self._t
        mtype = int(getattr(msg, "mission_type", 0))
        if tr is None and self._last_upload == (src, int(msg.seq) + 1, mtype):
            # our final ACK was lost and the client re-sent the last item: ACK again
            return [self._ack(src, mavlink2.MAV_MISSION_ACCEPTED, mtype)]
        if tr is None or tr.kind != "upload" or tr.partner != src:
            return []
        if mtype != tr.mission_type:
            return []
        if msg.seq != tr.next_seq:
            return []  # out of sequence / duplicate: ignored; the retry re-requests
        item = _record(msg)
        if item is None:  # legacy item in a frame PX4 does not take from MISSION_ITEM
            return self._abort(src, mavlink2.MAV_MISSION_UNSUPPORTED_FRAME)
        err = self._check(item, mtype)
        if err is not None:
            return self._abort(src, err)
        assert tr.staged is not None
        tr.staged.append(_stored(item, mtype))
        tr.next_seq += 1
        tr.last_rx_s = now
        if tr.next_seq == tr.count:
            self._t = None
            self._replace(mtype, tuple(tr.staged))
            self._last_upload = (src, tr.count, mtype)
            self.last_event = f"{_NAMES[mtype]} upload accepted ({tr.count} items)"
            return [self._ack(src, mavlink2.MAV_MISSION_ACCEPTED, mtype)]
        tr.last_tx_s = now
        return [self._request(src, tr.next_seq, mtype)]

    def _check(self, it: MissionItemInt, mtype: int = MAV_MISSION_TYPE_MISSION) -> int | None:
        """PX4 v1.14.3's answer to one item (None = accepted)."""
        if it.frame in _POSITION_FRAMES:
            if it.command not in PX4_GLOBAL_FRAME_COMMANDS:
                return mavlink2.MAV_MISSION_UNSUPPORTED
            if it.command in _ROI_COMMANDS and int(it.param1) not in (
                mavlink2.MAV_ROI_NONE,
                mavlink2.MAV_ROI_LOCATION,
            ):
                return mavlink2.MAV_MISSION_INVALID_PARAM1
        elif it.frame == MAV_FRAME_MISSION:
            if it.command not in PX4_MISSION_FRAME_COMMANDS:
                return mavlink2.MAV_MISSION_UNSUPPORTED
            if it.command in _ROI_COMMANDS and int(it.param1) not in (
                mavlink2.MAV_ROI_NONE,
                mavlink2.MAV_ROI_WPNEXT,
                mavlink2.MAV_ROI_WPINDEX,
            ):
                return mavlink2.MAV_MISSION_INVALID_PARAM1
            return None
        else:
            return mavlink2.MAV_MISSION_UNSUPPORTED_FRAME
        if mtype == MAV_MISSION_TYPE_MISSION and it.command in _GEO_COMMANDS:
            return mavlink2.MAV_MISSION_ERROR
        # stricter than PX4 (which accepts these and then fails its feasibility check)
        if not math.isfinite(it.z):
            return mavlink2.MAV_MISSION_INVALID_PARAM7
        if not (-900_000_000 <= it.x <= 900_000_000):
            return mavlink2.MAV_MISSION_INVALID_PARAM5_X
        if not (-1_800_000_000 <= it.y <= 1_800_000_000):
            return mavlink2.MAV_MISSION_INVALID_PARAM6_Y
        return None

    def _abort(self, src, result: int) -> list:
        mtype = self._t.mission_type if self._t is not None else 0
        self._t = None
        self.last_event = f"{_NAMES[mtype]} upload rejected (MISSION_ACK {result})"
        return [self._ack(src, result, mtype)]

    def _replace(self, mtype: int, items: tuple[MissionItemInt, ...]) -> None:
        self._last_upload = None
        self._lists[mtype] = items
        self.generations[mtype] += 1
        if mtype == MAV_MISSION_TYPE_MISSION:
            self.current_seq = 0
            self.generation += 1

    # ------------------------------------------------------------------ download
    def _on_request_list(self, msg, now: float, src) -> list:
        mtype = int(getattr(msg, "mission_type", 0))
        if mtype not in _TYPES:
            return [self._ack(src, mavlink2.MAV_MISSION_UNSUPPORTED, mtype)]
        if self._t is not None and (self._t.partner != src or self._t.kind == "upload"):
            return [self._ack(src, mavlink2.MAV_MISSION_DENIED, mtype)]
        n = len(self._lists[mtype])
        self._t = _Transfer("download", src, n, 0, now, now, None, mtype) if n else None
        return [mavlink2.MAVLink_mission_count_message(src[0], src[1], n, mtype)]

    def _on_request(self, msg, now: float, src, legacy: bool) -> list:
        mtype = int(getattr(msg, "mission_type", 0))
        if mtype not in _TYPES:
            return [self._ack(src, mavlink2.MAV_MISSION_UNSUPPORTED, mtype)]
        tr = self._t
        if tr is not None and tr.partner != src:
            return []
        if tr is not None and tr.kind == "upload":
            return []
        if tr is not None:
            tr.last_rx_s = now
        seq = int(msg.seq)
        stored = self._lists[mtype]
        if not 0 <= seq < len(stored):
            return [self._ack(src, mavlink2.MAV_MISSION_INVALID_SEQUENCE, mtype)]
        it = stored[seq]
        if mtype == MAV_MISSION_TYPE_MISSION:
            cur = 1 if seq == self.current_seq else 0
        else:
            cur = 1 if seq == 0 else 0
        if legacy:
            frame = _LEGACY_FRAME.get(it.frame, it.frame)
            scale = 1e-7 if it.frame in _LEGACY_FRAME else 1.0
            return [
                mavlink2.MAVLink_mission_item_message(
                    src[0], src[1], it.seq, frame, it.command, cur, it.autocontinue,
                    it.param1, it.param2, it.param3, it.param4,
                    it.x * scale, it.y * scale, it.z, mtype,
                )
            ]  # fmt: skip
        return [
            mavlink2.MAVLink_mission_item_int_message(
                src[0], src[1], it.seq, it.frame, it.command, cur, it.autocontinue,
                it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, mtype,
            )
        ]  # fmt: skip

    def _on_ack(self, msg, now: float, src) -> list:
        tr = self._t
        if tr is not None and tr.kind == "download" and tr.partner == src:
            self._t = None
            self.last_event = f"{_NAMES[tr.mission_type]} download finished (ACK {msg.type})"
        return []

    # ------------------------------------------------------------------ others
    def _on_clear(self, msg, now: float, src) -> list:
        mtype = int(getattr(msg, "mission_type", 0))
        if mtype not in (*_TYPES, MAV_MISSION_TYPE_ALL):
            return [self._ack(src, mavlink2.MAV_MISSION_UNSUPPORTED, mtype)]
        if self._t is not None and self._t.partner != src:
            return [self._ack(src, mavlink2.MAV_MISSION_DENIED, mtype)]
        self._t = None
        for t in _TYPES if mtype == MAV_MISSION_TYPE_ALL else (mtype,):
            self._replace(t, ())
        self.last_event = f"{_NAMES.get(mtype, 'all')} cleared"
        return [self._ack(src, mavlink2.MAV_MISSION_ACCEPTED, mtype)]

    def _on_set_current(self, msg, now: float, src) -> list:
        if not self.set_current(int(msg.seq)):
            return [self._ack(src, mavlink2.MAV_MISSION_INVALID_SEQUENCE)]
        return [self.mission_current_message()]

    # ------------------------------------------------------------------ builders
    def _ack(self, dst, result: int, mission_type: int = 0):
        return mavlink2.MAVLink_mission_ack_message(dst[0], dst[1], result, mission_type)

    def _request(self, dst, seq: int, mission_type: int = 0):
        return mavlink2.MAVLink_mission_request_int_message(dst[0], dst[1], seq, mission_type)


_NAMES = {0: "mission", 1: "fence", 2: "rally", 255: "all"}


def _stored(it: MissionItemInt, mtype: int) -> MissionItemInt:
    """An accepted item as PX4 stores it and will send it back (see the module docstring)."""
    frame = _STORE_FRAME.get(it.frame, it.frame)
    if mtype == MAV_MISSION_TYPE_MISSION:
        return px4_returned_form(replace(it, frame=frame, mission_type=mtype))
    if mtype == MAV_MISSION_TYPE_RALLY:
        return replace(it, frame=MAV_FRAME_GLOBAL_INT, command=MAV_CMD_NAV_RALLY_POINT,
                       current=0, autocontinue=0, param1=0.0, param2=0.0, param3=0.0,
                       param4=0.0, mission_type=mtype)  # fmt: skip
    fence_frame = MAV_FRAME_GLOBAL_INT if frame in _INT_FRAMES else frame
    return replace(it, frame=fence_frame, current=0, autocontinue=0, mission_type=mtype)


def _record(msg) -> MissionItemInt | None:
    """A received MISSION_ITEM_INT (or legacy MISSION_ITEM) as a :class:`MissionItemInt`."""
    if msg.get_type() == "MISSION_ITEM":
        frame = msg.frame
        if frame in _INT_FRAME:
            frame = _INT_FRAME[frame]
            x, y = int(round(msg.x * 1e7)), int(round(msg.y * 1e7))
        elif frame == MAV_FRAME_MISSION:  # params 5 / 6 in x / y (PX4 keeps them)
            x, y = int(round(msg.x)), int(round(msg.y))
        else:
            return None
    else:
        frame, x, y = msg.frame, int(msg.x), int(msg.y)
    return MissionItemInt(
        seq=int(msg.seq),
        frame=int(frame),
        command=int(msg.command),
        current=int(msg.current),
        autocontinue=int(msg.autocontinue),
        param1=float(msg.param1),
        param2=float(msg.param2),
        param3=float(msg.param3),
        param4=float(msg.param4),
        x=x,
        y=y,
        z=float(msg.z),
        mission_type=int(getattr(msg, "mission_type", 0)),
    )


_HANDLERS = {
    "MISSION_COUNT": MissionServer._on_count,
    "MISSION_ITEM_INT": MissionServer._on_item,
    "MISSION_ITEM": MissionServer._on_item,
    "MISSION_REQUEST_LIST": MissionServer._on_request_list,
    "MISSION_REQUEST_INT": lambda s, m, n, src: s._on_request(m, n, src, legacy=False),
    "MISSION_REQUEST": lambda s, m, n, src: s._on_request(m, n, src, legacy=True),
    "MISSION_ACK": MissionServer._on_ack,
    "MISSION_CLEAR_ALL": MissionServer._on_clear,
    "MISSION_SET_CURRENT": MissionServer._on_set_current,
}
