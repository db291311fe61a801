"""The VirtualPixhawk core in memory: HIL reply rules, every command path and ACK, the
PARAM and mission protocols over a link, bad input, signing, lockstep-offboard holds.

The plant is replaced by synthetic frames of a vehicle at rest (ground truth), so these
tests exercise protocol logic only; closed-loop flight is in test_vehicle_flight.py.
"""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as M

from sitl_plant.hil import codec
from sitl_plant.vehicle import modes as md
from tests.test_vehicle_helpers import Gcs, make_vehicle, rest_feed

ARM = M.MAV_CMD_COMPONENT_ARM_DISARM
SET_MODE = M.MAV_CMD_DO_SET_MODE


def booted(**kw):
    vp = make_vehicle(ground_truth=True, **kw)
    rest_feed(vp, 4000, 100)
    return vp, Gcs(vp)


def parse_hil(chunks):
    mav = M.MAVLink(None)
    out = []
    for c in chunks:
        out.extend(mav.parse_buffer(c) or [])
    return out


# ------------------------------------------------------------------ HIL side
def stream_50hz(vp, gcs, t_us: int, n: int = 10) -> int:
    """Level setpoints (thrust 0.3) at 50 Hz over ``n`` 20 ms rest frames; returns the next t."""
    for _ in range(n):
        gcs.setpoint(0.3)
        rest_feed(vp, t_us, 5)
        t_us += 20000
    return t_us


def test_hil_greeting_then_one_actuator_reply_per_sensor_frame():
    vp = make_vehicle(ground_truth=True)
    msgs = parse_hil(rest_feed(vp, 4000, 10))
    assert msgs[0].get_type() == "COMMAND_LONG"
    assert msgs[0].command == M.MAV_CMD_SET_MESSAGE_INTERVAL
    assert (msgs[0].param1, msgs[0].param2) == (115, 5000)
    assert msgs[1].get_type() == "HEARTBEAT" and msgs[1].autopilot == M.MAV_AUTOPILOT_PX4
    acts = [m for m in msgs if m.get_type() == "HIL_ACTUATOR_CONTROLS"]
    assert [a.time_usec for a in acts] == [4000 + 4000 * k for k in range(10)]
    assert all(a.mode == 1 and a.flags == 1 and not any(a.controls) for a in acts)


def test_only_sensor_id_0_drives_the_clock_and_resent_frames_are_answered_again():
    vp = make_vehicle(ground_truth=True)
    rest_feed(vp, 4000, 3)
    enc = codec.HilEncoder()
    s = codec.decode_hil_sensor(parse_hil([enc.hil_sensor(20000, _sample())])[0])[2]
    assert parse_hil(vp.handle_hil(enc.hil_sensor(20000, s, sensor_id=1))) == []
    again = parse_hil(vp.handle_hil(enc.hil_sensor(12000, s)))  # the last frame re-sent
    assert [m.time_usec for m in again] == [12000]
    assert vp.handle_hil(enc.hil_sensor(8000, s)) == []  # backwards: ignored, counted
    c = vp.counters()
    assert c["hil_resent_frames"] == 1 and c["hil_time_backwards"] == 1


def _sample():
    from autopilot.types import SensorSample

    return SensorSample(0.0, (0.0, 0.0, -9.81), (0.0, 0.0, 0.0), (0.2, 0.0, 0.4), 955, 488, 15)


def test_armed_reply_mode_129_and_motor_outputs_in_range():
    vp, gcs = booted()
    assert gcs.command(ARM, 1).result == md.ACCEPTED
    acts = [
        m for m in parse_hil(rest_feed(vp, 404000, 5)) if m.get_type() == "HIL_ACTUATOR_CONTROLS"
    ]
    assert all(a.mode == 129 and a.flags == 1 for a in acts)
    assert all(0.0 <= u <= 1.0 for a in acts for u in a.controls[:4])
    assert all(u == 0.0 for a in acts for u in a.controls[4:])


# ------------------------------------------------------------------ commands
def test_heartbeat_and_px4_mode_after_boot():
    vp, gcs = booted()
    hbs = gcs.of_type("HEARTBEAT") or [m for m in gcs.poll() if m.get_type() == "HEARTBEAT"]
    hb = hbs[-1]
    assert (hb.type, hb.autopilot, hb.base_mode, hb.custom_mode, hb.system_status) == (
        2, 12, 29, 50593792, 3,
    )  # fmt: skip
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1


def test_offboard_gating_exactly_as_observed_on_px4():
    vp, gcs = booted()
    # disarmed, no stream: OFFBOARD accepted, ARM temporarily rejected
    assert gcs.command(SET_MODE, 1, 6, 0).result == md.ACCEPTED
    rest_feed(vp, 404000, 10)
    hb = [m for m in gcs.poll() if m.get_type() == "HEARTBEAT"]
    assert vp.commander.mode.custom_mode == 393216
    assert gcs.command(ARM, 1).result == md.TEMPORARILY_REJECTED
    assert any("Arming denied" in m.text for m in gcs.of_type("STATUSTEXT"))
    # stream at 50 Hz: ARM accepted
    stream_50hz(vp, gcs, 444000)
    assert gcs.command(ARM, 1).result == md.ACCEPTED
    assert vp.commander.armed
    del hb


def test_thrust_only_and_foreign_setpoints_are_not_keepalive():
    vp, gcs = booted()
    gcs.command(SET_MODE, 1, 6, 0)
    other = Gcs(vp, sysid=77)
    t = 404000
    for _ in range(10):
        gcs.setpoint(0.3, type_mask=0x80 | 0x07)  # thrust only
        other.setpoint(0.3)  # wrong system id
        gcs.setpoint(0.3, target=(9, 1))  # addressed to another vehicle
        rest_feed(vp, t, 5)
        t += 20000
    assert gcs.command(ARM, 1).result == md.TEMPORARILY_REJECTED
    c = vp.counters()
    assert c["setpoint_not_keepalive"] == 10
    assert c["setpoint_wrong_system"] == 10
    assert c["setpoint_wrong_target"] == 10
    assert "setpoint_accepted" not in c


def test_generic_sender_thrust_is_ignored():
    vp, gcs = booted()
    gcs.heartbeat(M.MAV_TYPE_GENERIC)
    gcs.setpoint(0.8)
    assert vp.offboard.thrust_norm == 0.0
    gcs.heartbeat(M.MAV_TYPE_ONBOARD_CONTROLLER)
    gcs.setpoint(0.8)
    assert vp.offboard.thrust_norm == pytest.approx(0.8)


@pytest.mark.parametrize(
    ("main", "sub", "result", "custom"),
    [
        (3, 0, md.ACCEPTED, 196608),
        (4, 3, md.ACCEPTED, 50593792),
        (4, 6, md.ACCEPTED, 100925440),
        (4, 5, md.ACCEPTED, 84148224),
        (4, 2, md.ACCEPTED, 33816576),
        (4, 4, md.TEMPORARILY_REJECTED, 50593792),  # no mission uploaded
        (1, 0, md.ACCEPTED, 65536),  # MANUAL disarmed, no RC: accepted (PX4 SIH)
        (9, 0, md.TEMPORARILY_REJECTED, 50593792),  # unknown main mode
    ],
)
def test_do_set_mode_results(main, sub, result, custom):
    vp, gcs = booted()
    ack = gcs.command(SET_MODE, 1, main, sub)
    assert ack.command == SET_MODE and ack.result == result
    assert ack.target_system == 245 and ack.target_component == 190
    assert vp.commander.mode.custom_mode == custom


def test_command_int_path_and_unknown_command():
    vp, gcs = booted()
    assert gcs.command(SET_MODE, 1, 3, 0, as_int=True).result == md.ACCEPTED
    assert gcs.command(31000).result == md.UNSUPPORTED
    assert gcs.command(M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1).result == md.UNSUPPORTED
    assert gcs.command(ARM, 0.5) is None  # neither arm nor disarm: no ACK (PX4)


def test_commands_for_another_vehicle_or_component_are_ignored():
    vp, gcs = booted()
    assert gcs.command(ARM, 1, target=(3, 1)) is None
    assert gcs.command(ARM, 1, target=(1, 100)) is None
    assert not vp.commander.armed
    assert vp.counters()["wrong_target"] == 2
    assert gcs.command(M.MAV_CMD_REQUEST_MESSAGE, 148, target=(0, 0)).result == md.ACCEPTED


def test_arm_disarm_force_and_auto_preflight_disarm():
    vp, gcs = booted()
    assert gcs.command(ARM, 1).result == md.ACCEPTED
    assert gcs.command(ARM, 1).result == md.ACCEPTED  # retry: no change
    assert gcs.command(ARM, 0).result == md.ACCEPTED
    assert gcs.command(ARM, 1, 21196).result == md.ACCEPTED
    rest_feed(vp, 404000, 2600)  # > COM_DISARM_PRFLT = 10 s on the ground
    assert not vp.commander.armed
    assert any("preflight" in m.text for m in gcs.poll() + gcs.received
               if m.get_type() == "STATUSTEXT")  # fmt: skip


def test_takeoff_land_rtl_mission_start_commands():
    vp, gcs = booted()
    assert (
        gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 495).result == 0
    )
    assert vp.commander.mode.custom_mode == 33816576
    assert gcs.command(M.MAV_CMD_NAV_LAND).result == md.ACCEPTED
    assert vp.commander.mode.custom_mode == 100925440
    assert gcs.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH).result == md.ACCEPTED
    assert vp.commander.mode.custom_mode == 84148224
    assert gcs.command(M.MAV_CMD_MISSION_START, 0, 0).result == md.DENIED  # PX4: no mission


def test_takeoff_refused_without_position():
    vp = make_vehicle(ground_truth=True)
    gcs = Gcs(vp)
    assert gcs.command(M.MAV_CMD_NAV_TAKEOFF).result == md.TEMPORARILY_REJECTED


def test_capabilities_request_message_and_message_interval():
    vp, gcs = booted()
    gcs.received.clear()
    assert gcs.command(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1).result == md.ACCEPTED
    (v,) = gcs.of_type("AUTOPILOT_VERSION")
    assert v.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert v.capabilities & M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    assert gcs.command(M.MAV_CMD_REQUEST_MESSAGE, 148).result == md.ACCEPTED
    assert len(gcs.of_type("AUTOPILOT_VERSION")) == 2
    assert gcs.command(M.MAV_CMD_REQUEST_MESSAGE, 242).result == md.ACCEPTED
    assert gcs.of_type("HOME_POSITION")
    assert gcs.command(M.MAV_CMD_REQUEST_MESSAGE, 395).result == md.DENIED
    # the reference log: SET_MESSAGE_INTERVAL(HEARTBEAT) -> FAILED
    assert gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 100000).result == md.FAILED
    assert gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 30, 200000).result == md.ACCEPTED
    assert gcs.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, 30).result == md.ACCEPTED
    assert gcs.of_type("MESSAGE_INTERVAL")[-1].interval_us == 200000
    gcs.poll()
    gcs.received.clear()
    rest_feed(vp, 404000, 250)  # 1 s
    n_att = len([m for m in gcs.poll() if m.get_type() == "ATTITUDE"])
    assert 4 <= n_att <= 6  # 5 Hz now instead of 100


def test_home_position_sent_at_once_when_set_and_on_arming():
    vp = make_vehicle(ground_truth=True)
    gcs = Gcs(vp)
    rest_feed(vp, 4000, 3)
    assert [m for m in gcs.poll() if m.get_type() == "HOME_POSITION"]  # first fix
    rest_feed(vp, 16000, 50)
    gcs.poll()
    assert gcs.command(ARM, 1).result == md.ACCEPTED
    rest_feed(vp, 216000, 1)
    (home,) = [m for m in gcs.poll() if m.get_type() == "HOME_POSITION"]
    assert home.latitude == 473977420 and home.altitude == 488000


def test_telemetry_rates_over_one_second():
    vp, gcs = booted()
    gcs.poll()
    rest_feed(vp, 404000, 250)
    n = {}
    for m in gcs.poll():
        n[m.get_type()] = n.get(m.get_type(), 0) + 1
    assert n["ATTITUDE"] == pytest.approx(100, abs=2)
    assert n["ATTITUDE_QUATERNION"] == pytest.approx(50, abs=2)
    assert n["HIGHRES_IMU"] == pytest.approx(50, abs=2)
    assert n["GLOBAL_POSITION_INT"] == pytest.approx(50, abs=2)
    assert n["LOCAL_POSITION_NED"] == pytest.approx(30, abs=2)
    assert n["ODOMETRY"] == pytest.approx(30, abs=2)
    for name in ("ALTITUDE", "ATTITUDE_TARGET", "VFR_HUD"):
        assert n[name] == pytest.approx(10, abs=1)
    for name in ("SYS_STATUS", "EXTENDED_SYS_STATE"):
        assert n[name] == pytest.approx(5, abs=1)
    assert n["HEARTBEAT"] == 1
    es = [m for m in gcs.received if m.get_type() == "EXTENDED_SYS_STATE"][-1]
    assert es.landed_state == M.MAV_LANDED_STATE_ON_GROUND


# ------------------------------------------------------------------ params over the link
def test_param_protocol_over_link():
    vp, gcs = booted()
    gcs.poll()
    out = gcs.send(gcs.mav.param_request_list_encode(1, 1))
    ids = [m.param_id for m in out if m.get_type() == "PARAM_VALUE"]
    assert "MPC_THR_HOVER" in ids and len(ids) == out[0].param_count
    (v,) = gcs.send(gcs.mav.param_request_read_encode(1, 1, b"MPC_THR_HOVER", -1))
    assert v.param_value == pytest.approx(vp.quad.airframe.hover_throttle, abs=1e-6)
    assert v.param_type == 9
    (v,) = gcs.send(gcs.mav.param_set_encode(1, 1, b"MPC_THR_HOVER", 0.45, 9))
    assert v.param_value == pytest.approx(0.45)
    assert vp.params["MPC_THR_HOVER"] == pytest.approx(0.45) and vp.params_dirty
    wire4 = struct.unpack("<f", struct.pack("<i", 4))[0]
    (v,) = gcs.send(gcs.mav.param_set_encode(1, 1, b"COM_OBL_RC_ACT", wire4, 6))
    assert vp.params["COM_OBL_RC_ACT"] == 4 and v.param_type == 6
    assert gcs.send(gcs.mav.param_request_read_encode(1, 1, b"NOT_A_PARAM", -1)) == []
    assert gcs.send(gcs.mav.param_set_encode(7, 1, b"MPC_THR_HOVER", 0.3, 9)) == []


# ------------------------------------------------------------------ mission integration
def _upload(gcs, items):
    out = gcs.send(gcs.mav.mission_count_encode(1, 1, len(items), 0))
    for it in items:
        req = [m for m in out if m.get_type() == "MISSION_REQUEST_INT"]
        assert req and req[-1].seq == it.seq
        out = gcs.send(it)
    return [m for m in out if m.get_type() == "MISSION_ACK"][-1]


def _items(gcs, n=3):
    return [
        gcs.mav.mission_item_int_encode(
            1,
            1,
            k,
            M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            M.MAV_CMD_NAV_WAYPOINT,
            int(k == 0),
            1,
            0,
            0.5,
            0,
            math.nan,
            473977420 + 50 * k,
            85455940,
            3.0,
            0,
        )  # fmt: skip
        for k in range(n)
    ]


def test_mission_upload_download_and_mission_mode():
    vp, gcs = booted()
    ack = _upload(gcs, _items(gcs))
    assert ack.type == M.MAV_MISSION_ACCEPTED
    assert len(vp.mission.items) == 3
    out = gcs.send(gcs.mav.mission_request_list_encode(1, 1, 0))
    assert [m.count for m in out if m.get_type() == "MISSION_COUNT"] == [3]
    got = gcs.send(gcs.mav.mission_request_int_encode(1, 1, 1, 0))
    assert got[0].get_type() == "MISSION_ITEM_INT" and got[0].x == 473977470
    gcs.send(gcs.mav.mission_ack_encode(1, 1, 0, 0))
    assert gcs.command(SET_MODE, 1, 4, 4).result == md.ACCEPTED
    assert vp.navigator.mission and len(vp.navigator.mission) == 3
    # a FENCE upload is a transfer of its own, as on PX4: the vehicle asks for item 0
    # of that type, and the stored mission is untouched
    fence = gcs.send(gcs.mav.mission_count_encode(1, 1, 2, M.MAV_MISSION_TYPE_FENCE))
    req = fence[-1]
    assert req.get_type() == "MISSION_REQUEST_INT"
    assert (req.seq, req.mission_type) == (0, M.MAV_MISSION_TYPE_FENCE)
    assert len(vp.mission.items) == 3


# ------------------------------------------------------------------ bad input
def test_bad_input_is_counted_and_never_reaches_the_motors():
    vp, gcs = booted()
    gcs.command(SET_MODE, 1, 6, 0)
    t = stream_50hz(vp, gcs, 404000)
    assert gcs.command(ARM, 1).result == md.ACCEPTED
    good = vp.offboard.last
    frame = gcs.mav.set_attitude_target_encode(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.3).pack(gcs.mav)
    gcs.send_raw(b"\x00garbage\xfd\xfe\xff" * 20)
    gcs.send_raw(frame[:-5])  # truncated
    gcs.send_raw(frame * 400)  # oversized datagram
    gcs.send_raw(bytes([0xFD, 9, 0, 0, 0, 245, 190, 0x39, 0x30, 0]) + bytes(11))  # unknown id
    for bad in ([math.nan, 0, 0, 0], [1.0, 0.3, 0, 0], [0, 0, 0, 0]):
        gcs.setpoint(0.5, q=bad)
    gcs.setpoint(math.inf)
    gcs.setpoint(1.5)
    gcs.setpoint(-0.2)
    gcs.setpoint(0.5, type_mask=0x80, rates=(math.nan, 0.0, 0.0))
    gcs.setpoint(0.9, target=(2, 1))  # wrong target system
    gcs.setpoint(0.9, target=(1, 5))  # wrong target component
    for _ in range(300):
        gcs.command(M.MAV_CMD_REQUEST_MESSAGE, 148)  # command flood
    assert vp.offboard.last is good  # nothing bad was taken as a setpoint
    acts = [m for m in parse_hil(rest_feed(vp, t, 5)) if m.get_type() == "HIL_ACTUATOR_CONTROLS"]
    assert all(math.isfinite(u) and 0.0 <= u <= 1.0 for a in acts for u in a.controls)
    c = vp.counters()
    assert c["bad_frames"] >= 1
    assert c["truncated_frames"] >= 1
    assert c["oversized_datagrams"] == 1
    assert c["setpoint_nonfinite"] == 3
    assert c["setpoint_bad_quaternion"] == 2
    assert c["setpoint_thrust_range"] == 2
    assert c["command_flood_dropped"] >= 100
    assert c["unknown_messages"] == 1
    assert c["setpoint_wrong_target"] == 2


# ------------------------------------------------------------------ signing
def test_signing_on_rejects_unsigned_commands_but_sees_heartbeats():
    key = bytes(range(32))
    vp = make_vehicle(ground_truth=True, signing_key=key)
    rest_feed(vp, 4000, 100)
    plain = Gcs(vp)
    plain.heartbeat()
    assert (245, 190) in vp._sender_type
    assert plain.command(ARM, 1) is None  # rejected, no ACK
    assert not vp.commander.armed
    signed = Gcs(vp, key=key)
    ack = signed.command(ARM, 1)
    assert ack is not None and ack.result == md.ACCEPTED
    c = vp.counters()
    assert c["offboard_rejected"] >= 1 and c["bad_signature"] >= 1
    # the vehicle's own output is signed: an unsigned-only parser still reads it, and
    # the signed client accepted the ACK above through signature checking
    assert signed.rx.signing.goodsig_count >= 1


def test_signing_off_accepts_unsigned():
    vp, gcs = booted()
    assert gcs.command(ARM, 1).result == md.ACCEPTED
    assert not vp.signing


# ------------------------------------------------------------------ lockstep-offboard
def _attitude_times(msgs) -> list[int]:
    return [m.time_boot_ms for m in msgs if m.get_type() == "ATTITUDE"]


def test_lockstep_offboard_waits_for_the_answer_to_each_frame():
    vp = make_vehicle(ground_truth=True, lockstep_offboard=True, lockstep_deadline_ms=10)
    gcs = Gcs(vp)
    rest_feed(vp, 4000, 100)  # no echoing sender yet: free running
    assert not vp.held
    gcs.poll()
    gcs.setpoint(0.0, time_boot_ms=400)  # an echo of our telemetry attaches
    frames, t, replies = [], 404000, []
    while t < 500000:
        got = [m for m in parse_hil(rest_feed(vp, t, 1)) if m.get_type() == "HIL_ACTUATOR_CONTROLS"]
        frames += _attitude_times(gcs.poll())
        if not got:
            break
        replies += [m.time_usec for m in got]
        t += 4000
    assert vp.held  # a frame went unanswered for the deadline
    assert frames and frames[0] + 10 <= t * 1e-3 < frames[0] + 14
    assert replies == list(range(404000, t, 4000))
    # a re-sent frame while held changes nothing; an answer to the frame releases it
    assert parse_hil(rest_feed(vp, t, 1)) == []
    gcs.setpoint(0.0, time_boot_ms=frames[0])
    (rel,) = [m for m in parse_hil(vp.drain("hil")) if m.get_type() == "HIL_ACTUATOR_CONTROLS"]
    assert rel.time_usec == t and not vp.held
    # the runner's wall-clock timeout runs the step without the answer and detaches
    t += 4000
    while not vp.held and t < 600000:
        rest_feed(vp, t, 1)
        t += 4000
    assert vp.held
    assert len(vp.release_held(detach=True)) == 1
    rest_feed(vp, t, 50)
    assert not vp.held


def test_lockstep_offboard_ignores_senders_that_do_not_echo_sim_time():
    vp = make_vehicle(ground_truth=True, lockstep_offboard=True)
    gcs = Gcs(vp)
    rest_feed(vp, 4000, 10)
    gcs.setpoint(0.3, time_boot_ms=99_000_000)  # e.g. MAVSDK's own clock
    rest_feed(vp, 44000, 50)
    assert not vp.held
    assert vp.offboard.thrust_norm == pytest.approx(0.3)  # applied at once


def _lockstep_run(late: bool) -> list[bytes]:
    """Armed in OFFBOARD; the sender answers every ATTITUDE frame with a thrust that
    depends on the frame, either at once or only when the vehicle waits for it."""
    vp = make_vehicle(ground_truth=True, lockstep_offboard=True, lockstep_deadline_ms=10)
    gcs = Gcs(vp)
    rest_feed(vp, 4000, 100)
    gcs.setpoint(0.3, time_boot_ms=400)
    gcs.command(SET_MODE, 1, 6, 0)
    out, todo, t, seen = [], [], 404000, 0
    armed = False

    def new_frames() -> list[int]:  # every ATTITUDE the sender has received so far
        nonlocal seen
        gcs.poll()
        fresh = _attitude_times(gcs.received[seen:])
        seen = len(gcs.received)
        return fresh

    while t < 1_400_000:
        out += rest_feed(vp, t, 1)
        todo += new_frames()
        if late:  # answer only the frames the vehicle is waiting for
            while vp.held:
                f = todo.pop(0)
                gcs.setpoint(0.2 + 0.02 * (f % 7), time_boot_ms=f)
                out += vp.drain("hil")
                todo += new_frames()
        else:
            while todo:
                f = todo.pop(0)
                gcs.setpoint(0.2 + 0.02 * (f % 7), time_boot_ms=f)
                out += vp.drain("hil")
                todo += new_frames()
        if not armed and t > 600000:
            armed = gcs.command(ARM, 1).result == md.ACCEPTED
        t += 4000
    assert armed
    assert (vp.counters().get("lockstep_holds", 0) > 0) is late
    return [
        bytes(m.get_msgbuf()) for m in parse_hil(out) if m.get_type() == "HIL_ACTUATOR_CONTROLS"
    ]


def test_lockstep_offboard_is_deterministic_whatever_the_answer_timing():
    early, late = _lockstep_run(False), _lockstep_run(True)
    assert len(early) == len(late) == 249  # one reply per frame, 404 ms .. 1396 ms
    assert early == late
    assert len(set(early)) > 50  # the thrust really changed the outputs


def test_drop_frames_peeks_whole_frames_only():
    from sitl_plant.vehicle.runner import _drop_frames

    enc = codec.HilEncoder()
    gt = codec.GroundTruth((0, 0, 0), (0, 0, 0), (1, 0, 0, 0), (0, 0, 0), (0, 0, 9.81))
    state = enc.hil_state_quaternion(4000, gt, 47.0, 8.0, 400.0)
    sensor = enc.hil_sensor(4000, _sample())
    assert _drop_frames(state + sensor, 115) == (sensor, 1)
    assert _drop_frames(sensor, 115) == (sensor, 0)
    assert _drop_frames(state, 115) == (b"", 1)
    junk = b"\x01\x02" + state
    assert _drop_frames(junk, 115) == (junk, 0)  # left to the decoder to count
    assert _drop_frames(state[:-3], 115) == (state[:-3], 0)


_FLOATS = st.floats(allow_nan=True, allow_infinity=True, width=32)


@settings(max_examples=150, deadline=None)
@given(
    cmds=st.lists(
        st.tuples(
            st.sampled_from([400, 176, 22, 21, 20, 300, 224, 511, 510, 512, 520, 179, 0, 65535]),
            st.lists(_FLOATS, min_size=7, max_size=7),
        ),
        max_size=6,
    ),
    junk=st.binary(max_size=300),
)
def test_fuzzed_commands_and_bytes_never_break_the_vehicle(cmds, junk):
    vp, gcs = booted()
    gcs.send_raw(junk)
    for cmd, p in cmds:
        gcs.send(gcs.mav.command_long_encode(1, 1, cmd, 0, *p))
        gcs.send(gcs.mav.command_int_encode(1, 1, 0, cmd, 0, 0, *p[:4], 0, 0, p[6]))
    acts = [
        m for m in parse_hil(rest_feed(vp, 404000, 3)) if m.get_type() == "HIL_ACTUATOR_CONTROLS"
    ]
    assert len(acts) == 3
    assert all(math.isfinite(u) and 0.0 <= u <= 1.0 for a in acts for u in a.controls)
    assert "message_errors" not in vp.counters()


def test_a_simulator_restarting_from_zero_restarts_the_clock():
    vp = make_vehicle(ground_truth=True)
    rest_feed(vp, 4000, 500)  # to 2 s
    acts = [m for m in parse_hil(rest_feed(vp, 4000, 3)) if m.get_type() == "HIL_ACTUATOR_CONTROLS"]
    assert [a.time_usec for a in acts] == [4000, 8000, 12000]
    assert vp.counters()["hil_clock_restarts"] == 1
