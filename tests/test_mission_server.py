"""Pure mission-protocol server: upload, download, clear, set-current, retries, legacy."""

from __future__ import annotations

import math
from pathlib import Path

from pymavlink.dialects.v20 import common as m

from autopilot.mission import load_mission
from autopilot.mission.mavlink_items import MissionItemInt, mission_to_items
from sitl_plant.vehicle.mission_server import MissionServer

MISSIONS = Path(__file__).resolve().parent.parent / "config" / "missions"
GCS = (255, 190)
OTHER = (254, 1)


def _items():
    return mission_to_items(load_mission(MISSIONS / "step.yaml"))


def _item_msg(it: MissionItemInt, **over):
    f = dict(
        target_system=1, target_component=1, seq=it.seq, frame=it.frame, command=it.command,
        current=it.current, autocontinue=it.autocontinue, param1=it.param1, param2=it.param2,
        param3=it.param3, param4=it.param4, x=it.x, y=it.y, z=it.z, mission_type=0,
    )  # fmt: skip
    f.update(over)
    return m.MAVLink_mission_item_int_message(**f)


def _one(out, kind):
    assert len(out) == 1, out
    assert out[0].get_type() == kind, out
    return out[0]


def _upload(s: MissionServer, items, t=0.0, src=GCS):
    req = _one(
        s.handle(m.MAVLink_mission_count_message(1, 1, len(items), 0), t, src),
        "MISSION_REQUEST_INT",
    )
    assert req.seq == 0 and (req.target_system, req.target_component) == src
    out = []
    for it in items:
        t += 0.01
        out = s.handle(_item_msg(it), t, src)
    return _one(out, "MISSION_ACK"), t


def test_upload_then_download_round_trip():
    s = MissionServer()
    items = _items()
    ack, t = _upload(s, items)
    assert ack.type == m.MAV_MISSION_ACCEPTED and ack.target_system == GCS[0]
    assert s.items == items and s.generation == 1 and not s.busy
    cnt = _one(s.handle(m.MAVLink_mission_request_list_message(1, 1, 0), t, GCS), "MISSION_COUNT")
    assert cnt.count == len(items) and s.state == "download"
    got = []
    for k in range(cnt.count):
        it = _one(
            s.handle(m.MAVLink_mission_request_int_message(1, 1, k, 0), t, GCS), "MISSION_ITEM_INT"
        )
        got.append(MissionItemInt(it.seq, it.frame, it.command, it.current, it.autocontinue,
                                  it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z,
                                  it.mission_type))  # fmt: skip
    assert tuple(got) == items
    assert s.handle(m.MAVLink_mission_ack_message(1, 1, 0, 0), t, GCS) == []
    assert s.state == "idle"


def test_upload_requests_each_seq_in_order():
    s = MissionServer()
    items = _items()
    s.handle(m.MAVLink_mission_count_message(1, 1, len(items), 0), 0.0, GCS)
    for it in items[:-1]:
        req = _one(s.handle(_item_msg(it), 0.1, GCS), "MISSION_REQUEST_INT")
        assert req.seq == it.seq + 1


def test_retry_every_250ms_and_timeout_keeps_old_mission():
    s = MissionServer()
    old = _items()
    _upload(s, old)
    gen = s.generation
    s.handle(m.MAVLink_mission_count_message(1, 1, 3, 0), 10.0, GCS)
    assert s.tick(10.2) == []
    req = _one(s.tick(10.25), "MISSION_REQUEST_INT")
    assert req.seq == 0
    assert s.tick(10.4) == []
    assert _one(s.tick(10.5), "MISSION_REQUEST_INT").seq == 0
    # one item arrives, then silence: re-requests seq 1, aborts 5 s after the last item
    assert _one(s.handle(_item_msg(old[0]), 11.0, GCS), "MISSION_REQUEST_INT").seq == 1
    assert _one(s.tick(11.25), "MISSION_REQUEST_INT").seq == 1
    assert s.tick(15.9)[0].get_type() == "MISSION_REQUEST_INT"
    ack = _one(s.tick(16.0), "MISSION_ACK")
    assert ack.type == m.MAV_MISSION_OPERATION_CANCELLED
    assert s.items == old and s.generation == gen and not s.busy  # never half-written
    assert "timed out" in s.last_event
    assert s.tick(20.0) == []


def test_out_of_sequence_and_duplicate_items_ignored():
    s = MissionServer()
    items = _items()
    s.handle(m.MAVLink_mission_count_message(1, 1, len(items), 0), 0.0, GCS)
    assert s.handle(_item_msg(items[2]), 0.1, GCS) == []  # ahead: ignored
    s.handle(_item_msg(items[0]), 0.2, GCS)
    assert s.handle(_item_msg(items[0]), 0.3, GCS) == []  # duplicate: ignored
    assert _one(s.tick(0.45), "MISSION_REQUEST_INT").seq == 1
    for it in items[1:]:
        out = s.handle(_item_msg(it), 0.5, GCS)
    assert _one(out, "MISSION_ACK").type == m.MAV_MISSION_ACCEPTED
    assert s.items == items
    # final ACK lost: the client re-sends the last item and gets the ACK again
    again = _one(s.handle(_item_msg(items[-1]), 0.6, GCS), "MISSION_ACK")
    assert again.type == m.MAV_MISSION_ACCEPTED and s.generation == 1


def test_one_transfer_at_a_time():
    s = MissionServer()
    items = _items()
    s.handle(m.MAVLink_mission_count_message(1, 1, len(items), 0), 0.0, GCS)
    deny = _one(s.handle(m.MAVLink_mission_count_message(1, 1, 2, 0), 0.1, OTHER), "MISSION_ACK")
    assert deny.type == m.MAV_MISSION_DENIED and deny.target_system == OTHER[0]
    deny = _one(
        s.handle(m.MAVLink_mission_request_list_message(1, 1, 0), 0.1, OTHER), "MISSION_ACK"
    )
    assert deny.type == m.MAV_MISSION_DENIED
    assert s.handle(_item_msg(items[0]), 0.1, OTHER) == []  # not the partner
    assert s.handle(m.MAVLink_mission_request_int_message(1, 1, 0, 0), 0.1, OTHER) == []
    # the same partner may restart
    req = _one(
        s.handle(m.MAVLink_mission_count_message(1, 1, 2, 0), 0.2, GCS), "MISSION_REQUEST_INT"
    )
    assert req.seq == 0 and s.state == "upload"


def test_wrong_target_ignored():
    s = MissionServer(system_id=1, component_id=1)
    assert s.handle(m.MAVLink_mission_count_message(2, 1, 3, 0), 0.0, GCS) == []
    assert s.handle(m.MAVLink_mission_count_message(1, 5, 3, 0), 0.0, GCS) == []
    assert not s.busy
    assert s.handle(m.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3), 0.0, GCS) == []


def test_unsupported_frame_command_and_nan_abort_upload():
    items = _items()
    for bad, result in (
        (dict(frame=m.MAV_FRAME_LOCAL_NED), m.MAV_MISSION_UNSUPPORTED_FRAME),
        # PX4 v1.14.3: a DO command in a global frame is UNSUPPORTED (not _FRAME), and so is
        # RTL in a global frame; a terrain frame is UNSUPPORTED_FRAME (bundled SITL)
        (
            dict(frame=m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, seq=0, command=178),
            m.MAV_MISSION_UNSUPPORTED,
        ),
        (dict(frame=m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=20), m.MAV_MISSION_UNSUPPORTED),
        (dict(frame=m.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT), m.MAV_MISSION_UNSUPPORTED_FRAME),
        (dict(frame=m.MAV_FRAME_GLOBAL_TERRAIN_ALT), m.MAV_MISSION_UNSUPPORTED_FRAME),
        (dict(command=5100), m.MAV_MISSION_ERROR),  # a rally point in a MISSION upload
        (dict(frame=2, command=201, param1=3.0), m.MAV_MISSION_INVALID_PARAM1),
        (dict(frame=6, command=201, param1=1.0), m.MAV_MISSION_INVALID_PARAM1),
        (dict(command=m.MAV_CMD_NAV_SPLINE_WAYPOINT), m.MAV_MISSION_UNSUPPORTED),
        (dict(z=math.nan), m.MAV_MISSION_INVALID_PARAM7),
        (dict(x=950_000_000), m.MAV_MISSION_INVALID_PARAM5_X),
    ):
        s = MissionServer()
        _upload(s, items)
        s.handle(m.MAVLink_mission_count_message(1, 1, len(items), 0), 1.0, GCS)
        if bad.get("seq") == 0:
            out = s.handle(_item_msg(items[0], **bad), 1.1, GCS)
        else:
            s.handle(_item_msg(items[0]), 1.1, GCS)
            out = s.handle(_item_msg(items[1], **bad), 1.2, GCS)
        ack = _one(out, "MISSION_ACK")
        assert ack.type == result, bad
        assert s.items == items and not s.busy


def _upload_typed(s: MissionServer, items, mtype, t=0.0, src=GCS):
    out = s.handle(m.MAVLink_mission_count_message(1, 1, len(items), mtype), t, src)
    for it in items:
        req = _one(out, "MISSION_REQUEST_INT")
        assert req.seq == it.seq and req.mission_type == mtype
        t += 0.01
        out = s.handle(_item_msg(it, mission_type=mtype), t, src)
    return _one(out, "MISSION_ACK"), t


def _download_typed(s: MissionServer, mtype, t=10.0, src=GCS):
    cnt = _one(s.handle(m.MAVLink_mission_request_list_message(1, 1, mtype), t, src),
               "MISSION_COUNT")  # fmt: skip
    assert cnt.mission_type == mtype
    got = []
    for seq in range(cnt.count):
        got.append(_one(s.handle(m.MAVLink_mission_request_int_message(1, 1, seq, mtype), t, src),
                        "MISSION_ITEM_INT"))  # fmt: skip
    s.handle(m.MAVLink_mission_ack_message(1, 1, 0, mtype), t, src)
    return got


def _geo(seq, cmd, p1, lat, lon, frame=6, z=0.0):
    return MissionItemInt(seq, frame, cmd, 0, 1, p1, 0.0, 0.0, 0.0, lat, lon, z)


_TRI = ((0, 0), (1000, 0), (0, 1000))
FENCE = [_geo(i, 5001, 3.0, 473977000 + d, 85456000 + e) for i, (d, e) in enumerate(_TRI)]
FENCE.append(_geo(3, 5004, 25.0, 473978000, 85457000))


def test_fence_and_rally_stored_per_type_as_px4():
    """Observed on PX4 v1.14.3 SITL: FENCE / RALLY items come back in frame 5, autocontinue 0,
    current 1 on item 0; rally items as NAV_RALLY_POINT; each type cleared on its own."""
    s = MissionServer()
    _upload(s, _items())
    gen = s.generation
    ack, _ = _upload_typed(s, FENCE, m.MAV_MISSION_TYPE_FENCE)
    assert (ack.type, ack.mission_type) == (m.MAV_MISSION_ACCEPTED, m.MAV_MISSION_TYPE_FENCE)
    rally = [_geo(0, 5100, 0.0, 473979000, 85456000, frame=3, z=15.0)]
    ack, _ = _upload_typed(s, rally, m.MAV_MISSION_TYPE_RALLY)
    assert ack.type == m.MAV_MISSION_ACCEPTED and s.generation == gen  # mission untouched
    assert s.items == _items() and len(s.fence_items) == 4 and len(s.rally_items) == 1
    fence = _download_typed(s, m.MAV_MISSION_TYPE_FENCE)
    assert [(f.frame, f.command, f.param1, f.current, f.autocontinue) for f in fence] == [
        (5, 5001, 3.0, 1, 0), (5, 5001, 3.0, 0, 0), (5, 5001, 3.0, 0, 0), (5, 5004, 25.0, 0, 0)
    ]  # fmt: skip
    assert [(f.x, f.y) for f in fence] == [(it.x, it.y) for it in FENCE]
    (r,) = _download_typed(s, m.MAV_MISSION_TYPE_RALLY)
    assert (r.frame, r.command, r.x, r.y, r.z) == (5, 5100, 473979000, 85456000, 15.0)
    ack = _one(s.handle(m.MAVLink_mission_clear_all_message(1, 1, 2), 20.0, GCS), "MISSION_ACK")
    assert (ack.type, ack.mission_type) == (0, 2)
    assert s.rally_items == () and len(s.fence_items) == 4 and s.items == _items()
    ack = _one(s.handle(m.MAVLink_mission_clear_all_message(1, 1, 255), 21.0, GCS), "MISSION_ACK")
    assert (ack.type, ack.mission_type) == (0, 255)
    assert s.items == s.fence_items == s.rally_items == ()


def test_fence_item_in_mission_frame_unsupported_and_timeout_keeps_fence():
    s = MissionServer()
    _upload_typed(s, FENCE, m.MAV_MISSION_TYPE_FENCE)
    s.handle(m.MAVLink_mission_count_message(1, 1, 1, 1), 5.0, GCS)
    bad = _item_msg(FENCE[3], seq=0, frame=2, mission_type=1)
    ack = _one(s.handle(bad, 5.1, GCS), "MISSION_ACK")
    assert (ack.type, ack.mission_type) == (m.MAV_MISSION_UNSUPPORTED, 1)
    s.handle(m.MAVLink_mission_count_message(1, 1, 2, 1), 6.0, GCS)
    s.handle(_item_msg(FENCE[3], seq=0, mission_type=1), 6.1, GCS)
    retry = _one(s.tick(6.4), "MISSION_REQUEST_INT")
    assert (retry.seq, retry.mission_type) == (1, 1)
    ack = _one(s.tick(11.2), "MISSION_ACK")
    assert (ack.type, ack.mission_type) == (m.MAV_MISSION_OPERATION_CANCELLED, 1)
    assert len(s.fence_items) == 4


def test_frames_0_3_stored_as_int_frames_and_pass_through_commands_accepted():
    """PX4 takes frames 0/3 in MISSION_ITEM_INT and returns them as 5/6; DO_GRIPPER, camera,
    ROI and NAV_DELAY items are accepted in the frames PX4 accepts them in."""
    s = MissionServer()
    base = _items()
    extra = [
        MissionItemInt(0, 3, 22, 1, 1, 0, 0, 0, math.nan, 473977420, 85455940, 5.0),
        MissionItemInt(1, 0, 16, 0, 1, 0, 0, 0, 0, 473978000, 85455940, 493.0),
        MissionItemInt(2, 2, 211, 0, 1, 1, 0, 0, 0, 0, 0, 0.0),
        MissionItemInt(3, 2, 203, 0, 1, 0, 0, 0, 0, 1, 0, math.nan),
        MissionItemInt(4, 6, 195, 0, 1, 0, 0, 0, 0, 473978000, 85456000, 2.0),
        MissionItemInt(5, 6, 201, 0, 1, 3, 0, 0, 0, 473978000, 85456000, 2.0),
        MissionItemInt(6, 2, 93, 0, 1, 4, -1, -1, -1, 0, 0, 0.0),
        MissionItemInt(7, 2, 206, 0, 1, 8, 0, 1, 0, 0, 0, 0.0),
        MissionItemInt(8, 2, 2000, 0, 1, 0, 2, 0, 0, 0, 0, 0.0),
        MissionItemInt(9, 2, 20, 0, 1, 0, 0, 0, 0, 0, 0, 0.0),
    ]
    assert base
    ack, _ = _upload(s, extra)
    assert ack.type == m.MAV_MISSION_ACCEPTED
    assert [it.frame for it in s.items] == [6, 5, 2, 2, 6, 6, 2, 2, 2, 2]
    got = _download_typed(s, 0)
    assert got[3].x == 1 and math.isnan(got[3].z)


def test_clear_all_and_count_zero():
    s = MissionServer()
    _upload(s, _items())
    ack = _one(s.handle(m.MAVLink_mission_clear_all_message(1, 1, 0), 1.0, GCS), "MISSION_ACK")
    assert ack.type == m.MAV_MISSION_ACCEPTED and s.items == () and s.generation == 2
    _upload(s, _items())
    ack = _one(s.handle(m.MAVLink_mission_count_message(1, 1, 0, 0), 2.0, GCS), "MISSION_ACK")
    assert ack.type == m.MAV_MISSION_ACCEPTED and s.items == ()
    _upload(s, _items())
    ack = _one(s.handle(m.MAVLink_mission_clear_all_message(1, 1, 255), 3.0, GCS), "MISSION_ACK")
    assert ack.type == m.MAV_MISSION_ACCEPTED and s.items == ()
    # download of an empty mission: count 0, no transfer left open
    cnt = _one(s.handle(m.MAVLink_mission_request_list_message(1, 1, 0), 4.0, GCS), "MISSION_COUNT")
    assert cnt.count == 0 and not s.busy
    big = _one(s.handle(m.MAVLink_mission_count_message(1, 1, 10_000, 0), 5.0, GCS), "MISSION_ACK")
    assert big.type == m.MAV_MISSION_NO_SPACE and not s.busy


def test_set_current_and_progress_messages():
    s = MissionServer()
    items = _items()
    _upload(s, items)
    cur = _one(
        s.handle(m.MAVLink_mission_set_current_message(1, 1, 3), 1.0, GCS), "MISSION_CURRENT"
    )
    assert cur.seq == 3 and cur.total == len(items) and s.current_seq == 3
    bad = _one(s.handle(m.MAVLink_mission_set_current_message(1, 1, 99), 1.0, GCS), "MISSION_ACK")
    assert bad.type == m.MAV_MISSION_INVALID_SEQUENCE and s.current_seq == 3
    # download marks the current item
    s.handle(m.MAVLink_mission_request_list_message(1, 1, 0), 2.0, GCS)
    it3 = _one(
        s.handle(m.MAVLink_mission_request_int_message(1, 1, 3, 0), 2.0, GCS), "MISSION_ITEM_INT"
    )
    it0 = _one(
        s.handle(m.MAVLink_mission_request_int_message(1, 1, 0, 0), 2.0, GCS), "MISSION_ITEM_INT"
    )
    assert it3.current == 1 and it0.current == 0
    assert s.item_reached_message(2).seq == 2
    assert s.mission_current_message().seq == 3


def test_download_bad_seq_and_timeout():
    s = MissionServer()
    _upload(s, _items())
    s.handle(m.MAVLink_mission_request_list_message(1, 1, 0), 1.0, GCS)
    ack = _one(
        s.handle(m.MAVLink_mission_request_int_message(1, 1, 50, 0), 1.1, GCS), "MISSION_ACK"
    )
    assert ack.type == m.MAV_MISSION_INVALID_SEQUENCE
    assert s.tick(6.0) == [] and s.state == "download"  # 4.9 s since last request
    assert s.tick(6.2) == [] and s.state == "idle"  # download dropped silently
    # an upload is denied while a download runs for someone else
    s.handle(m.MAVLink_mission_request_list_message(1, 1, 0), 7.0, GCS)
    deny = _one(s.handle(m.MAVLink_mission_count_message(1, 1, 1, 0), 7.0, OTHER), "MISSION_ACK")
    assert deny.type == m.MAV_MISSION_DENIED


def test_legacy_request_answered_with_legacy_item():
    s = MissionServer()
    items = _items()
    _upload(s, items)
    s.handle(m.MAVLink_mission_request_list_message(1, 1, 0), 1.0, GCS)
    it = _one(s.handle(m.MAVLink_mission_request_message(1, 1, 1, 0), 1.0, GCS), "MISSION_ITEM")
    assert it.frame == m.MAV_FRAME_GLOBAL_RELATIVE_ALT and it.command == m.MAV_CMD_NAV_TAKEOFF
    assert abs(it.x - items[1].x * 1e-7) < 1e-9 and abs(it.y - items[1].y * 1e-7) < 1e-9
    do = _one(s.handle(m.MAVLink_mission_request_message(1, 1, 0, 0), 1.0, GCS), "MISSION_ITEM")
    assert do.frame == m.MAV_FRAME_MISSION and do.command == m.MAV_CMD_DO_CHANGE_SPEED


def test_legacy_items_accepted_in_upload():
    s = MissionServer()
    items = _items()
    s.handle(m.MAVLink_mission_count_message(1, 1, len(items), 0), 0.0, GCS)
    for it in items:
        legacy_frame = {6: 3, 5: 0}.get(it.frame, it.frame)
        msg = m.MAVLink_mission_item_message(
            1, 1, it.seq, legacy_frame, it.command, it.current, it.autocontinue,
            it.param1, it.param2, it.param3, it.param4, it.x * 1e-7, it.y * 1e-7, it.z, 0,
        )  # fmt: skip
        out = s.handle(msg, 0.1, GCS)
    assert _one(out, "MISSION_ACK").type == m.MAV_MISSION_ACCEPTED
    assert s.items == items


def test_header_source_used_by_default():
    mav = m.MAVLink(None, srcSystem=42, srcComponent=7)
    raw = m.MAVLink_mission_count_message(1, 1, 2, 0).pack(mav)
    msg = m.MAVLink(None).decode(bytearray(raw))
    req = _one(MissionServer().handle(msg, 0.0), "MISSION_REQUEST_INT")
    assert (req.target_system, req.target_component) == (42, 7)
