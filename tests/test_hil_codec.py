"""HIL codec: every message round-trips through pymavlink with exact units (pure)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink2

from autopilot.config import MotorModel
from autopilot.control.allocation import MOTOR_ORDERS
from autopilot.frames import q_flu_enu_to_frd_ned, quat_from_euler_zyx
from autopilot.types import ActuatorControls, GpsSample, SensorSample
from sitl_plant.hil import codec

F32 = np.float32


def parse_one(data: bytes):
    """Decode with an independent pymavlink parser (not our HilDecoder)."""
    mav = mavlink2.MAVLink(None)
    msgs = mav.parse_buffer(data)
    assert msgs is not None and len(msgs) == 1
    return msgs[0]


def sample() -> SensorSample:
    return SensorSample(
        t_s=0.5,
        accel_frd_m_s2=(0.1, -0.2, -9.81),
        gyro_frd_rad_s=(0.01, 0.02, -0.03),
        mag_frd_gauss=(0.21, 0.01, 0.43),
        abs_pressure_hpa=955.25,
        pressure_alt_m=488.0,
        temperature_c=11.8,
        fields_updated=0x1BFF,
    )


def test_hil_sensor_round_trip_exact_units():
    enc = codec.HilEncoder(system_id=1, component_id=200)
    msg = parse_one(enc.hil_sensor(4000, sample()))
    assert msg.get_msgId() == 107
    assert (msg.get_srcSystem(), msg.get_srcComponent()) == (1, 200)
    assert msg.time_usec == 4000 and msg.id == 0 and msg.fields_updated == 0x1BFF
    s = sample()
    assert (msg.xacc, msg.yacc, msg.zacc) == tuple(F32(v) for v in s.accel_frd_m_s2)
    assert (msg.xgyro, msg.ygyro, msg.zgyro) == tuple(F32(v) for v in s.gyro_frd_rad_s)
    assert (msg.xmag, msg.ymag, msg.zmag) == tuple(F32(v) for v in s.mag_frd_gauss)
    assert msg.abs_pressure == F32(955.25)  # hPa
    assert msg.diff_pressure == 0.0
    assert msg.pressure_alt == F32(488.0)
    assert msg.temperature == F32(11.8)
    # and back into our dataclass
    t_us, sid, back = codec.decode_hil_sensor(msg)
    assert (t_us, sid) == (4000, 0)
    assert back.accel_frd_m_s2 == pytest.approx(s.accel_frd_m_s2, rel=1e-7)


finite32 = st.floats(allow_nan=False, allow_infinity=False, width=32)


@given(
    st.integers(0, 2**64 - 1),
    st.lists(finite32, min_size=12, max_size=12),
    st.integers(0, 2**32 - 1),
    st.integers(0, 255),
)
def test_hil_sensor_bytes_equal_pymavlinks_pack(t_us, v, fields, sensor_id):
    # The fast HIL_SENSOR encoder is byte-identical to pymavlink's own packing
    # (payload, trailing-zero trimming, header, sequence number, CRC with CRC_EXTRA).
    s = SensorSample(0.0, tuple(v[0:3]), tuple(v[3:6]), tuple(v[6:9]), v[9], v[10], v[11], fields)
    enc = codec.HilEncoder(system_id=3, component_id=200)
    ref = mavlink2.MAVLink(None, srcSystem=3, srcComponent=200)
    for seq in range(2):
        ref.seq = seq
        want = ref.hil_sensor_encode(
            t_us, *v[0:9], v[9], 0.0, v[10], v[11], fields, sensor_id
        ).pack(ref)
        assert enc.hil_sensor(t_us, s, sensor_id) == want


@given(
    st.integers(0, 2**64 - 1),
    st.lists(finite32, min_size=0, max_size=16),
    st.booleans(),
    st.booleans(),
)
def test_hil_actuator_controls_bytes_equal_pymavlinks_pack(t_us, c, armed, lockstep):
    enc = codec.HilEncoder(system_id=1, component_id=1)
    ref = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    padded = c + [0.0] * (16 - len(c))
    for seq in range(2):
        ref.seq = seq
        want = ref.hil_actuator_controls_encode(
            t_us, padded, 129 if armed else 1, 1 if lockstep else 0
        ).pack(ref)
        assert enc.hil_actuator_controls(t_us, c, armed, lockstep) == want


def test_sequence_number_advances_per_message():
    enc = codec.HilEncoder()
    seqs = [parse_one(enc.hil_sensor(4000 * k, sample())).get_seq() for k in range(3)]
    seqs.append(parse_one(enc.heartbeat()).get_seq())
    assert seqs == [0, 1, 2, 3]


def test_hil_gps_units_degE7_mm_cm_cdeg():
    fix = GpsSample(
        t_s=1.0,
        lat_deg=47.3977421,
        lon_deg=8.5455938,
        alt_msl_m=488.123,
        vel_ned_m_s=(1.0, -2.0, 0.5),
        eph_m=0.3,
        epv_m=0.4,
        fix_type=3,
        satellites=10,
    )
    msg = parse_one(codec.HilEncoder().hil_gps(1_000_000, fix))
    assert msg.get_msgId() == 113
    assert msg.time_usec == 1_000_000
    assert (msg.lat, msg.lon) == (473977421, 85455938)
    assert msg.alt == 488123  # mm AMSL
    assert (msg.vn, msg.ve, msg.vd) == (100, -200, 50)  # cm/s NED
    assert msg.vel == round(100 * math.hypot(1.0, 2.0))  # ground speed, cm/s
    assert msg.cog == round((math.degrees(math.atan2(-2.0, 1.0)) + 360.0) * 100)  # 29657 cdeg
    assert (msg.eph, msg.epv) == (30, 40)  # accuracy in cm (PX4), not DOP
    assert (msg.fix_type, msg.satellites_visible) == (3, 10)
    _, back = codec.decode_hil_gps(msg)
    assert back.lat_deg == pytest.approx(fix.lat_deg, abs=1e-7)
    assert back.vel_ned_m_s == pytest.approx(fix.vel_ned_m_s)


def test_hil_gps_cog_unknown_when_not_moving():
    fix = GpsSample(0.0, 47.0, 8.0, 400.0, (0.01, 0.0, 0.0))
    assert parse_one(codec.HilEncoder().hil_gps(1, fix)).cog == 65535


def test_hil_state_quaternion_units_and_frames():
    q_enu = quat_from_euler_zyx(0.1, -0.2, 0.7)
    truth = codec.GroundTruth(
        pos_enu_m=(0.0, 0.0, 12.5),
        vel_enu_m_s=(1.0, 2.0, 3.0),
        q_flu_to_enu=q_enu,
        rate_flu_rad_s=(0.1, 0.2, 0.3),
        specific_force_flu_m_s2=(0.0, 0.0, codec.G0_M_S2),
    )
    msg = parse_one(codec.HilEncoder().hil_state_quaternion(8000, truth, 47.0, 8.0, 400.0))
    assert msg.get_msgId() == 115 and msg.time_usec == 8000
    np.testing.assert_allclose(msg.attitude_quaternion, q_flu_enu_to_frd_ned(q_enu), atol=1e-7)
    assert (msg.rollspeed, msg.pitchspeed, msg.yawspeed) == (F32(0.1), F32(-0.2), F32(-0.3))
    assert (msg.lat, msg.lon, msg.alt) == (470000000, 80000000, 412500)  # degE7, mm
    assert (msg.vx, msg.vy, msg.vz) == (200, 100, -300)  # cm/s NED
    assert (msg.xacc, msg.yacc, msg.zacc) == (0, 0, -1000)  # mG, body FRD specific force
    assert msg.true_airspeed == round(100 * math.sqrt(14.0))


def test_state_quaternion_identity_when_body_x_points_north():
    truth = codec.GroundTruth(
        (0.0,) * 3, (0.0,) * 3, quat_from_euler_zyx(0.0, 0.0, math.pi / 2), (0.0,) * 3, (0.0,) * 3
    )
    msg = parse_one(codec.HilEncoder().hil_state_quaternion(1, truth, 0.0, 0.0, 0.0))
    np.testing.assert_allclose(msg.attitude_quaternion, (1.0, 0.0, 0.0, 0.0), atol=1e-7)


def test_heartbeat_and_ack():
    hb = parse_one(codec.HilEncoder().heartbeat())
    assert hb.get_msgId() == 0 and (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 200)
    assert (hb.type, hb.autopilot) == (mavlink2.MAV_TYPE_GENERIC, mavlink2.MAV_AUTOPILOT_INVALID)
    assert (hb.base_mode, hb.custom_mode) == (0, 0)
    assert hb.system_status == mavlink2.MAV_STATE_ACTIVE and hb.mavlink_version == 3
    ack = parse_one(codec.HilEncoder().command_ack(511, 4, 1, 190))
    assert ack.get_msgId() == 77
    assert (ack.command, ack.result, ack.target_system, ack.target_component) == (511, 4, 1, 190)
    assert (ack.progress, ack.result_param2) == (0, 0)
    px4 = parse_one(codec.HilEncoder(1, 1).autopilot_heartbeat())
    assert (px4.type, px4.autopilot, px4.system_status) == (0, 12, mavlink2.MAV_STATE_STANDBY)


# ----------------------------------------------------------------------------- actuators in
def actuator_msg(controls, mode=129, flags=1, t=12_000):
    enc = codec.HilEncoder(1, 1)
    c = list(controls) + [0.0] * (16 - len(controls))
    return parse_one(enc._mav.hil_actuator_controls_encode(t, c, mode, flags).pack(enc._mav))


def test_actuator_controls_decode_armed_lockstep():
    d = codec.decode_actuator_controls(actuator_msg([0.25, 0.5, 0.75, 1.0], mode=129, flags=1))
    assert d.time_usec == 12_000
    assert d.controls.armed and d.controls.lockstep
    assert d.controls.controls[:4] == (0.25, 0.5, 0.75, 1.0)
    assert len(d.controls.controls) == 16
    assert (d.n_nonfinite, d.n_out_of_range) == (0, 0)
    disarmed = codec.decode_actuator_controls(actuator_msg([0.0] * 4, mode=1, flags=0))
    assert not disarmed.controls.armed and not disarmed.controls.lockstep


def test_actuator_controls_nonfinite_and_out_of_range():
    nan, inf = float("nan"), float("inf")
    d = codec.decode_actuator_controls(actuator_msg([nan, 1.5, -0.2, inf, 0.0, -1.0, 2.0]))
    assert d.n_nonfinite == 2
    assert d.n_out_of_range == 3  # 1.5, motor -0.2, servo 2.0 (servo -1.0 is fine)
    c = d.controls.controls
    assert c[:7] == (0.0, 1.0, float(F32(-0.2)), 0.0, 0.0, -1.0, 1.0)  # float32 on the wire
    assert all(math.isfinite(v) for v in c)


def test_encoder_round_trip_of_the_autopilot_side():
    enc = codec.HilEncoder(1, 1)
    raw = parse_one(enc.hil_actuator_controls(44, [0.5, 0.25, 0.125, 1.0, -0.75], True))
    assert raw.get_msgId() == 93 and (raw.mode, raw.flags) == (129, 1)
    assert list(raw.controls) == [0.5, 0.25, 0.125, 1.0, -0.75] + [0.0] * 11  # exact in f32
    d = codec.decode_actuator_controls(raw)
    assert d.time_usec == 44 and d.controls.armed and d.controls.lockstep
    off = parse_one(enc.hil_actuator_controls(48, [0.3] * 4, False, lockstep=False))
    assert (off.mode, off.flags) == (1, 0)  # disarmed, not lockstep
    msg = parse_one(enc.set_message_interval(115, 5000))
    assert codec.decode_message_interval(msg) == codec.MessageIntervalRequest(115, 5000)
    other = parse_one(
        enc._mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(enc._mav)
    )
    assert codec.decode_message_interval(other) is None


MOTOR = MotorModel(c_r_rpm_per_pct=80.584, omega_b_rpm=976.2, time_constant_s=0.076)


def controls(vals, armed=True):
    return ActuatorControls(0.0, tuple(vals) + (0.0,) * (16 - len(vals)), armed)


def test_rotor_command_motor_model_and_orders():
    cmd = codec.rotor_command(controls([0.0, 0.5, 1.0, 0.25]), MOTOR_ORDERS["thesis_plus"], MOTOR)
    assert cmd.omega_rpm == pytest.approx(
        (976.2, 80.584 * 50 + 976.2, 80.584 * 100 + 976.2, 80.584 * 25 + 976.2)
    )
    # PX4 quad-X: output 0 FR -> rotor 1, output 1 RL -> rotor 3, 2 FL -> 2, 3 RR -> 4
    cmd = codec.rotor_command(controls([0.1, 0.2, 0.3, 0.4]), MOTOR_ORDERS["px4_quad_x"], MOTOR)
    expect = [MOTOR.omega_from_throttle(u) for u in (0.1, 0.3, 0.2, 0.4)]
    assert cmd.omega_rpm == pytest.approx(expect)
    assert codec.rotor_command(controls([1.0] * 4, armed=False), (0, 1, 2, 3), MOTOR).omega_rpm == (
        0.0,
        0.0,
        0.0,
        0.0,
    )
    with pytest.raises(ValueError, match="permutation"):
        codec.rotor_command(controls([0.0] * 4), (0, 0, 1, 2), MOTOR)


@given(
    st.lists(st.floats(allow_nan=True, allow_infinity=True, width=32), min_size=4, max_size=16),
    st.booleans(),
)
def test_rotor_command_never_leaves_the_motor_limits(vals, armed):
    cmd = codec.rotor_command(controls(vals, armed), (0, 1, 2, 3), MOTOR)
    for w in cmd.omega_rpm:
        assert math.isfinite(w)
        if armed:
            assert MOTOR.omega_min_rpm <= w <= MOTOR.omega_max_rpm
        else:
            assert w == 0.0


# ----------------------------------------------------------------------------- byte parsing
def test_datagram_garbage_is_counted_and_does_not_poison_the_next():
    dec = codec.HilDecoder()
    enc = codec.HilEncoder(1, 1)
    good = enc.hil_actuator_controls(8, [0.5] * 4, True)
    bad = dec.datagram(b"\x00garbage\xfd\x05")
    assert bad.messages == [] and bad.n_bad >= 1
    res = dec.datagram(good)
    assert [m.get_msgId() for m in res.messages] == [93] and res.n_bad == 0
    truncated = dec.datagram(good[:-3])
    assert truncated.messages == [] and truncated.n_bad == 1
    assert len(dec.datagram(good).messages) == 1
    corrupt = bytearray(good)
    corrupt[20] ^= 0xFF  # CRC mismatch
    res = dec.datagram(bytes(corrupt))
    assert res.messages == [] and res.n_bad == 1


def test_stream_keeps_partial_frames():
    dec = codec.HilDecoder()
    enc = codec.HilEncoder(1, 1)
    data = enc.autopilot_heartbeat() + enc.set_message_interval(115, 5000)
    first = dec.stream(data[:7])
    second = dec.stream(data[7:])
    ids = [m.get_msgId() for m in first.messages + second.messages]
    assert ids == [0, 76] and first.n_bad == second.n_bad == 0


def test_scripted_autopilot_behaves_like_px4():
    ap = codec.ScriptedAutopilot([0.3] * 4, armed=True, boot_us=8000)
    enc = codec.HilEncoder()
    replies = ap.feed(enc.hil_sensor(4000, sample()))
    # greeting first: SET_MESSAGE_INTERVAL(115, 5000) then HEARTBEAT (type 0, autopilot 12)
    first = [parse_one(r) for r in replies]
    assert [m.get_msgId() for m in first] == [76, 0]
    assert codec.decode_message_interval(first[0]) == codec.MessageIntervalRequest(115, 5000)
    assert (first[1].type, first[1].autopilot) == (0, 12)
    assert ap.feed(enc.hil_sensor(8000, sample())) == []  # still booting
    (ans,) = ap.feed(enc.hil_sensor(12000, sample()))
    d = codec.decode_actuator_controls(parse_one(ans))
    assert d.time_usec == 12000 and d.controls.armed
    assert parse_one(ans).mode == 129 and parse_one(ans).flags == 1


def test_unknown_message_id_counts_as_bad():
    # A well-formed MAVLink 2 frame with an id outside the dialect (no CRC_EXTRA known).
    enc = codec.HilEncoder(1, 1)
    frame = bytearray(enc.autopilot_heartbeat())
    frame[7:10] = (60000).to_bytes(3, "little")
    res = codec.HilDecoder().datagram(bytes(frame))
    assert res.messages == [] and res.n_bad == 1


def test_datagram_of_several_frames_with_a_corrupt_one():
    enc = codec.HilEncoder(1, 1)
    a = enc.hil_actuator_controls(8, [0.5] * 4, True)
    hb = enc.autopilot_heartbeat()
    corrupt = bytearray(enc.hil_actuator_controls(12, [0.25] * 4, True))
    corrupt[-1] ^= 0x55  # CRC
    res = codec.HilDecoder().datagram(a + bytes(corrupt) + hb)
    assert [m.get_msgId() for m in res.messages] == [93, 0] and res.n_bad == 1
    # the whole-frame path gives the same messages as pymavlink's byte-stream parser
    ref = codec.HilDecoder().stream(a + hb).messages
    assert [m.to_dict() for m in codec.HilDecoder().datagram(a + hb).messages] == [
        m.to_dict() for m in ref
    ]
    # a signed frame (incompat flag 1) is left to the parser; unsigned-only dialect: bad
    signed = bytearray(hb)
    signed[2] = 1
    assert codec.HilDecoder().datagram(bytes(signed)).messages == []
