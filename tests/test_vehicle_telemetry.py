"""Pure tests of telemetry scheduling, message contents, battery model and signing helpers."""

from __future__ import annotations

import math
from collections import Counter

import pytest
from pymavlink.dialects.v20 import common as M

from autopilot.frames import quat_from_euler_zyx
from autopilot.types import SensorSample, VehicleState
from sitl_plant.vehicle import signing
from sitl_plant.vehicle.telemetry import (
    CAPABILITIES,
    DEFAULT_RATES_HZ,
    PREARM_CHECK,
    BatteryModel,
    Snapshot,
    StreamScheduler,
    TelemetryBuilder,
)


def test_scheduler_rates_in_sim_time():
    s = StreamScheduler()
    n = Counter()
    t = 0.0
    for _ in range(2500):  # 10 s at 250 Hz
        for mid in s.due(t):
            n[mid] += 1
        t += 0.004
    assert n[M.MAVLINK_MSG_ID_ATTITUDE] == pytest.approx(1000, abs=2)  # 100 Hz
    assert n[M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION] == pytest.approx(500, abs=2)
    assert n[M.MAVLINK_MSG_ID_LOCAL_POSITION_NED] == pytest.approx(300, abs=2)
    assert n[M.MAVLINK_MSG_ID_VFR_HUD] == pytest.approx(100, abs=1)
    assert n[M.MAVLINK_MSG_ID_SYS_STATUS] == pytest.approx(50, abs=1)
    assert n[M.MAVLINK_MSG_ID_HEARTBEAT] == pytest.approx(10, abs=1)
    assert n[M.MAVLINK_MSG_ID_HOME_POSITION] == pytest.approx(5, abs=1)


def test_set_message_interval_semantics():
    s = StreamScheduler()
    assert not s.set_interval(M.MAVLINK_MSG_ID_HEARTBEAT, 100000)  # PX4: FAILED
    assert not s.set_interval(12345, 1000)
    assert not s.set_interval(M.MAVLINK_MSG_ID_ATTITUDE, math.nan)
    assert s.set_interval(M.MAVLINK_MSG_ID_ATTITUDE, 50000)
    assert s.interval_us(M.MAVLINK_MSG_ID_ATTITUDE) == 50000
    assert s.set_interval(M.MAVLINK_MSG_ID_ATTITUDE, -1)
    assert s.interval_us(M.MAVLINK_MSG_ID_ATTITUDE) == -1
    assert all(M.MAVLINK_MSG_ID_ATTITUDE not in s.due(k * 0.01) for k in range(100))
    assert s.set_interval(M.MAVLINK_MSG_ID_ATTITUDE, 0)
    assert s.interval_us(M.MAVLINK_MSG_ID_ATTITUDE) == 10000
    assert s.interval_us(999) == 0


def _snap(**kw) -> Snapshot:
    q = quat_from_euler_zyx(0.1, -0.05, 0.3)
    st = VehicleState(
        1.0, (3.0, 4.0, 5.0), (0.5, -0.25, 1.0), q, (0.1, 0.2, 0.3), (0.1, -0.05, 0.3)
    )
    base = dict(
        time_usec=12_345_678, state=st, origin_lat_deg=47.397742, origin_lon_deg=8.545594,
        origin_alt_m=488.0, home_enu_m=(0.0, 0.0, 1.0),
        imu=SensorSample(1.0, (0.1, 0.2, -9.8), (0.01, 0.02, 0.03), (0.2, 0.0, 0.4), 950.0,
                         493.0, 15.0),
        armed=True, custom_mode=393216, base_mode=145, system_status=4, landed_state=2,
        att_sp_q_frd_ned=(1.0, 0.0, 0.0, 0.0), att_sp_rates_frd=(0.0, 0.0, 0.0), thrust_norm=0.4,
        mean_throttle=0.39, battery_v=16.0, battery_a=10.0, battery_remaining=0.9,
        battery_mah=100.0, prearm_ok=True, attitude_valid=True, position_valid=True,
        gps_valid=True,
    )  # fmt: skip
    base.update(kw)
    return Snapshot(**base)


def _roundtrip(msg):
    mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
    data = msg.pack(mav)
    (out,) = M.MAVLink(None).parse_buffer(data)
    return out


def test_every_default_stream_builds_and_round_trips():
    b = TelemetryBuilder(M.MAVLink(None, srcSystem=1, srcComponent=1))
    for mid in DEFAULT_RATES_HZ:
        msg = b.build(mid, _snap())
        if mid == M.MAVLINK_MSG_ID_MISSION_CURRENT:
            continue
        assert msg is not None, mid
        assert _roundtrip(msg).get_msgId() == mid


def test_frames_units_in_position_and_attitude_messages():
    b = TelemetryBuilder(M.MAVLink(None, srcSystem=1, srcComponent=1))
    s = _snap()
    lp = _roundtrip(b.build(M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, s))
    assert (lp.x, lp.y, lp.z) == pytest.approx((4.0, 3.0, -5.0))  # ENU -> NED
    assert (lp.vx, lp.vy, lp.vz) == pytest.approx((-0.25, 0.5, -1.0))
    assert lp.time_boot_ms == 12345
    gp = _roundtrip(b.build(M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, s))
    assert gp.alt == 493000 and gp.relative_alt == 4000
    assert (gp.vx, gp.vy, gp.vz) == (-25, 50, -100)
    assert gp.lat > 473977420  # north of the origin
    att = _roundtrip(b.build(M.MAVLINK_MSG_ID_ATTITUDE, s))
    assert att.roll == pytest.approx(0.1, abs=1e-6)
    assert att.pitch == pytest.approx(0.05, abs=1e-6)
    assert att.yaw == pytest.approx(math.pi / 2 - 0.3, abs=1e-6)
    assert (att.rollspeed, att.pitchspeed, att.yawspeed) == pytest.approx((0.1, -0.2, -0.3))
    hb = _roundtrip(b.heartbeat(s))
    assert (hb.type, hb.autopilot, hb.base_mode, hb.custom_mode) == (2, 12, 145, 393216)


def test_sys_status_bits_for_mavsdk_health():
    b = TelemetryBuilder(M.MAVLink(None, srcSystem=1, srcComponent=1))
    ok = _roundtrip(b.build(M.MAVLINK_MSG_ID_SYS_STATUS, _snap()))
    for bit in (1, 2, 4, 32):  # gyro, accel, mag, GPS present/enabled/healthy
        assert ok.onboard_control_sensors_present & bit
        assert ok.onboard_control_sensors_enabled & bit
        assert ok.onboard_control_sensors_health & bit
    assert ok.onboard_control_sensors_health & PREARM_CHECK
    bad = _roundtrip(b.build(M.MAVLINK_MSG_ID_SYS_STATUS, _snap(prearm_ok=False, gps_valid=False)))
    assert not bad.onboard_control_sensors_health & PREARM_CHECK
    assert not bad.onboard_control_sensors_health & 32


def test_autopilot_version_capabilities():
    b = TelemetryBuilder(M.MAVLink(None, srcSystem=1, srcComponent=1))
    v = _roundtrip(b.autopilot_version())
    for cap in ("MAVLINK2", "MISSION_INT", "COMMAND_INT", "PARAM_FLOAT", "SET_ATTITUDE_TARGET"):
        assert v.capabilities & getattr(M, f"MAV_PROTOCOL_CAPABILITY_{cap}"), cap
    assert not v.capabilities & M.MAV_PROTOCOL_CAPABILITY_FTP
    assert v.flight_sw_version == 0x010E0300
    assert CAPABILITIES & 0xECFF == CAPABILITIES


def test_battery_drains_with_throttle_only_when_armed():
    b = BatteryModel()
    v0 = b.voltage_v
    b.update(60.0, 0.5, armed=False)
    idle = b.consumed_mah
    b2 = BatteryModel()
    b2.update(60.0, 0.5, armed=True)
    assert b2.consumed_mah > 10 * idle
    assert b2.remaining < 1.0 and b2.voltage_v < v0
    assert 14.0 < b2.voltage_v < 16.8


def test_signing_key_file_forms(tmp_path):
    raw = bytes(range(32))
    (tmp_path / "raw").write_bytes(raw)
    (tmp_path / "hex").write_text(raw.hex() + "\n")
    (tmp_path / "pass").write_text("secret words\n")
    (tmp_path / "empty").write_text("  \n")
    assert signing.load_key(tmp_path / "raw") == raw
    assert signing.load_key(tmp_path / "hex") == raw
    assert len(signing.load_key(tmp_path / "pass")) == 32
    with pytest.raises(ValueError, match="empty"):
        signing.load_key(tmp_path / "empty")
    with pytest.raises(ValueError, match="cannot read"):
        signing.load_key(tmp_path / "missing")
    assert signing.signing_timestamp(signing.SIGNING_EPOCH_UNIX_S + 1.0) == 100_000


def test_signed_link_rejects_unsigned_except_heartbeat():
    key = bytes(range(32))
    vehicle = M.MAVLink(None, srcSystem=1, srcComponent=1)
    vehicle.robust_parsing = True
    signing.enable_signing(vehicle, key, 1000)
    good = M.MAVLink(None, srcSystem=245, srcComponent=190)
    signing.enable_signing(good, key, 5000, link_id=3)
    plain = M.MAVLink(None, srcSystem=245, srcComponent=190)
    wrong = M.MAVLink(None, srcSystem=245, srcComponent=190)
    signing.enable_signing(wrong, bytes(32), 5000)
    hb = plain.heartbeat_encode(18, 8, 0, 0, 0).pack(plain)
    cmd_plain = plain.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(plain)
    cmd_good = good.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(good)
    cmd_wrong = wrong.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(wrong)

    def parsed(data):
        return [m.get_type() for m in vehicle.parse_buffer(data) or []]

    assert parsed(hb) == ["HEARTBEAT"]
    assert parsed(cmd_plain) == ["BAD_DATA"]
    assert parsed(cmd_good) == ["COMMAND_LONG"]
    assert parsed(cmd_wrong) == ["BAD_DATA"]
    c = signing.signing_counts(vehicle)
    assert c["rejected"] == 2 and c["sig_good"] == 1 and c["unsigned_accepted"] == 1


#: Streams of the reference log the virtual Pixhawk does not send (docs, section 10)
NOT_SENT = {"DISTANCE_SENSOR", "OPEN_DRONE_ID_LOCATION", "OPEN_DRONE_ID_SYSTEM", "PING",
            "SCALED_PRESSURE", "TIMESYNC", "UTM_GLOBAL_POSITION", "VIBRATION"}  # fmt: skip


def test_stream_rates_match_the_real_px4_log():
    """Every periodic stream of PX4 v1.14.3's onboard link (reference tlog) is sent at
    PX4's rate (within 10 %; GPS_RAW_INT follows the GPS, 5 Hz here), or listed above."""
    from pymavlink import mavutil

    from tests.conftest import REFERENCE_TLOG
    from tests.test_vehicle_helpers import Gcs, make_vehicle, rest_feed

    log = mavutil.mavlink_connection(str(REFERENCE_TLOG))
    cnt: Counter[str] = Counter()
    t0 = t1 = None
    while (m := log.recv_match()) is not None:
        if m.get_srcSystem() != 1:
            continue
        t0 = m._timestamp if t0 is None else t0
        t1 = m._timestamp
        cnt[m.get_type()] += 1
    px4 = {k: v / (t1 - t0) for k, v in cnt.items() if v / (t1 - t0) >= 0.4}
    vp = make_vehicle(ground_truth=True)
    gcs = Gcs(vp)
    rest_feed(vp, 4000, 250 * 10)  # 10 s of sim time
    ours = Counter(m.get_type() for m in gcs.poll())
    for name, rate in px4.items():
        if name in NOT_SENT:
            assert ours[name] == 0, name
            continue
        # GPS_RAW_INT follows the GPS (5 Hz here); POSITION_TARGET_LOCAL_NED follows its
        # publication (8 Hz in this attitude-offboard log, 10 Hz on an idle PX4 SIH)
        expect = {"GPS_RAW_INT": 5.0, "POSITION_TARGET_LOCAL_NED": 10.0}.get(name, rate)
        assert ours[name] / 10.0 == pytest.approx(expect, rel=0.1), name
