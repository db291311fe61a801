"""The mission protocol for MAV_MISSION_TYPE_MISSION, FENCE and RALLY (vehicle as server),
with the same pymavlink client on both vehicles. The virtual Pixhawk's mission server is
being extended elsewhere (frames 0/3, fence, rally); its current gaps are marked."""

from __future__ import annotations

import time

import pytest
from pymavlink.dialects.v20 import common as M

from tests.conformance.client import Client

pytestmark = [pytest.mark.conformance, pytest.mark.timeout(300)]

MISSION, FENCE, RALLY = (
    M.MAV_MISSION_TYPE_MISSION,
    M.MAV_MISSION_TYPE_FENCE,
    M.MAV_MISSION_TYPE_RALLY,
)
ACCEPTED = M.MAV_MISSION_ACCEPTED


def _item(c: Client, seq, frame, cmd, lat=0, lon=0, alt=0.0, p=(0, 0, 0, 0), mt=MISSION,
          current=0):  # fmt: skip
    return M.MAVLink_mission_item_int_message(
        c.target, 1, seq, frame, cmd, current, 1, *p, lat, lon, alt, mt
    )


def upload(c: Client, items, mission_type: int = MISSION, timeout_s: float = 15.0) -> int | None:
    """MISSION_COUNT, answer every request, return the MISSION_ACK type (None: none)."""
    since = time.monotonic()
    c.send("mission_count_send", c.target, 1, len(items), mission_type)
    end = time.monotonic() + timeout_s
    seen = 0
    while time.monotonic() < end:
        for _, _, m, n in c._new(since, seen):
            seen = n
            t = m.get_type()
            if t in ("MISSION_REQUEST_INT", "MISSION_REQUEST") and m.mission_type == mission_type:
                with c._lock:
                    c.c.mav.send(items[m.seq])
            elif t == "MISSION_ACK" and m.mission_type == mission_type:
                return m.type
        time.sleep(0.005)
    return None


def download(c: Client, mission_type: int = MISSION, tries: int = 3):
    """MISSION_REQUEST_LIST -> items (None on failure or a MISSION_ACK instead); every
    request retried like a GCS does."""

    def ask(send, pred):
        for _ in range(tries):
            since = time.monotonic()
            send()
            m = c.wait_msg(pred, 2.0, since)
            if m is not None:
                return m
        return None

    cnt = ask(
        lambda: c.send("mission_request_list_send", c.target, 1, mission_type),
        lambda m: (
            m.get_type() in ("MISSION_COUNT", "MISSION_ACK") and m.mission_type == mission_type
        ),
    )
    if cnt is None or cnt.get_type() == "MISSION_ACK":
        return None
    items = []
    for seq in range(cnt.count):
        it = ask(
            lambda s=seq: c.send("mission_request_int_send", c.target, 1, s, mission_type),
            lambda m, s=seq: m.get_type() == "MISSION_ITEM_INT" and m.seq == s
            and m.mission_type == mission_type,
        )  # fmt: skip
        if it is None:
            return None
        items.append(it)
    c.send("mission_ack_send", c.target, 1, ACCEPTED, mission_type)
    return items


def clear(c: Client, mission_type: int = MISSION) -> int | None:
    since = time.monotonic()
    c.send("mission_clear_all_send", c.target, 1, mission_type)
    ack = c.wait_msg(
        lambda m: m.get_type() == "MISSION_ACK" and m.mission_type == mission_type, 3.0, since
    )
    return None if ack is None else ack.type


def _home(c: Client) -> tuple[int, int, float]:
    h = c.last["HOME_POSITION"]
    return h.latitude, h.longitude, h.altitude * 1e-3


def _mission(c: Client, frame: int = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
    lat, lon, alt = _home(c)
    a = 5.0 if frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT) \
        else alt + 5.0  # fmt: skip
    return [
        _item(c, 0, frame, M.MAV_CMD_NAV_TAKEOFF, lat, lon, a, current=1),
        _item(c, 1, frame, M.MAV_CMD_NAV_WAYPOINT, lat + 900, lon, a),
        _item(c, 2, M.MAV_FRAME_MISSION, M.MAV_CMD_DO_CHANGE_SPEED, p=(1, 3, -1, 0)),
        _item(c, 3, frame, M.MAV_CMD_NAV_LAND, lat, lon, 0.0),
    ]


def test_mission_upload_download_clear(off):
    items = _mission(off)
    assert upload(off, items) == ACCEPTED
    got = download(off)
    assert got is not None and len(got) == len(items)
    for a, b in zip(items, got, strict=True):
        assert (a.command, a.frame, a.x, a.y) == (b.command, b.frame, b.x, b.y)
        assert abs(a.z - b.z) < 1e-3
    cur = off.wait_msg("MISSION_CURRENT", 3.0)
    assert cur is not None and cur.seq == 0
    assert clear(off) == ACCEPTED
    got = download(off)
    assert got == []


@pytest.mark.parametrize(
    "frame",
    [
        M.MAV_FRAME_GLOBAL,
        M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        M.MAV_FRAME_GLOBAL_INT,
        M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    ],
    ids=["frame0", "frame3", "frame5", "frame6"],
)  # fmt: skip
def test_mission_frames_accepted(off, frame):
    try:
        assert upload(off, _mission(off, frame)) == ACCEPTED
    finally:
        clear(off)


def test_mission_start_flies_and_reports_progress(off):
    assert upload(off, _mission(off)) == ACCEPTED
    try:
        assert off.arm() == 0
        assert off.result(M.MAV_CMD_MISSION_START, 0, 0) == 0
        assert off.wait_mode("MISSION", 3.0)
        t0 = time.monotonic()
        assert off.wait_until(
            lambda: off.wait_msg(
                lambda m: m.get_type() == "MISSION_ITEM_REACHED" and m.seq >= 1, 0.01, t0
            ) is not None,
            40.0,
        ), "waypoint 1 never reached"  # fmt: skip
        cur = off.wait_msg(lambda m: m.get_type() == "MISSION_CURRENT" and m.seq >= 1, 3.0, t0)
        assert cur is not None
    finally:
        clear(off)


def _fence(c: Client):
    lat, lon, _ = _home(c)
    d = 2000  # 1e-7 deg: ~22 m
    pts = [(lat - d, lon - d), (lat - d, lon + d), (lat + d, lon + d), (lat + d, lon - d)]
    return [
        _item(c, i, M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
              la, lo, 0.0, p=(4, 0, 0, 0), mt=FENCE)
        for i, (la, lo) in enumerate(pts)
    ]  # fmt: skip


def test_fence_upload_download_clear(off):
    items = _fence(off)
    assert upload(off, items, FENCE) == ACCEPTED
    got = download(off, FENCE)
    assert got is not None and [i.x for i in got] == [i.x for i in items]
    assert clear(off, FENCE) == ACCEPTED


def test_rally_upload_download_clear(off):
    lat, lon, _ = _home(off)
    items = [_item(off, 0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_RALLY_POINT,
                   lat + 500, lon, 10.0, mt=RALLY)]  # fmt: skip
    assert upload(off, items, RALLY) == ACCEPTED
    got = download(off, RALLY)
    assert got is not None and len(got) == 1 and got[0].x == lat + 500
    assert clear(off, RALLY) == ACCEPTED
