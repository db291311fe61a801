"""Telemetry: message set and default rates on the offboard ("onboard" mode) and GCS
("normal" mode) links, SET_MESSAGE_INTERVAL, REQUEST_MESSAGE (rates in vehicle time)."""

from __future__ import annotations

import time
from collections import Counter

import pytest
from pymavlink.dialects.v20 import common as M

from tests.conformance.conftest import differs

pytestmark = [pytest.mark.conformance, pytest.mark.timeout(300)]

#: PX4 v1.14.3 SIH, disarmed on the ground [Hz]
OFFBOARD_RATES = {
    "ATTITUDE": 100, "ATTITUDE_QUATERNION": 50, "HIGHRES_IMU": 50, "GLOBAL_POSITION_INT": 50,
    "LOCAL_POSITION_NED": 30, "ODOMETRY": 30, "ALTITUDE": 10, "ATTITUDE_TARGET": 10,
    "VFR_HUD": 10, "POSITION_TARGET_LOCAL_NED": 10, "SERVO_OUTPUT_RAW": 10, "SYS_STATUS": 5,
    "EXTENDED_SYS_STATE": 5, "HEARTBEAT": 1, "SYSTEM_TIME": 1, "ESTIMATOR_STATUS": 1,
}  # fmt: skip
GCS_RATES = {
    "ATTITUDE": 50, "ATTITUDE_QUATERNION": 50, "ATTITUDE_TARGET": 50, "LOCAL_POSITION_NED": 50,
    "GLOBAL_POSITION_INT": 50, "POSITION_TARGET_LOCAL_NED": 50, "SERVO_OUTPUT_RAW": 50,
    "VFR_HUD": 4, "SYS_STATUS": 1, "GPS_RAW_INT": 1, "EXTENDED_SYS_STATE": 1, "HEARTBEAT": 1,
}  # fmt: skip
#: sent by PX4 SIH, not by the virtual Pixhawk (no such sensor / service)
PX4_ONLY = ("DISTANCE_SENSOR", "SCALED_PRESSURE", "VIBRATION", "PING", "UTM_GLOBAL_POSITION",
            "OPEN_DRONE_ID_LOCATION", "OPEN_DRONE_ID_SYSTEM", "TIMESYNC")  # fmt: skip


def _rates(c, sim_s: float = 4.0) -> dict[str, float]:
    """Rates of what the vehicle sent [Hz, vehicle time]: counts received, corrected for
    the datagrams our side dropped (MAVLink sequence gaps) on a loaded machine."""
    msgs = c.collect(sim_s)
    cnt = Counter(m.get_type() for _, m in msgs)
    seqs = [m.get_seq() for _, m in msgs if m.get_srcComponent() == 1]
    sent = 1
    for a, b in zip(seqs, seqs[1:], strict=False):
        d = (b - a) % 256
        sent += d if 1 <= d <= 16 else 1  # a small gap: dropped here; else another stream
    kept = len(seqs) / sent if seqs else 1.0
    return {k: v / sim_s / kept for k, v in cnt.items()}


def _defaults(c, names) -> None:
    """Back to the default rates (MAVSDK and other tests set their own on the link)."""
    for name in names:
        c.result(M.MAV_CMD_SET_MESSAGE_INTERVAL, getattr(M, f"MAVLINK_MSG_ID_{name}"), 0)


def _check(rates: dict[str, float], expected: dict[str, float]) -> None:
    bad = {
        k: (round(rates.get(k, 0.0), 1), v)
        for k, v in expected.items()
        if not (0.75 * v - 0.3 <= rates.get(k, 0.0) <= 1.25 * v + 0.3)
    }
    assert not bad, f"(measured, PX4) Hz: {bad}"


def test_offboard_link_rates(off):
    _defaults(off, [k for k in OFFBOARD_RATES if k != "HEARTBEAT"])
    _check(_rates(off), OFFBOARD_RATES)


def test_gcs_link_rates(gcs):
    # no reset here: on PX4's "normal"-mode link SET_MESSAGE_INTERVAL(id, 0) does not
    # restore the link's start rates (ATTITUDE came back at ~16 Hz, not 50); nothing in
    # the suite changes the GCS link's rates before this test
    _check(_rates(gcs), GCS_RATES)


@differs(
    virtual="no DISTANCE_SENSOR, SCALED_PRESSURE, VIBRATION, PING, UTM_GLOBAL_POSITION, "
    "OPEN_DRONE_ID_*, TIMESYNC requests (the vehicle has no such sensors/services)"
)
def test_px4_only_messages(off):
    rates = _rates(off, 3.0)
    assert all(rates.get(k, 0.0) > 0 for k in PX4_ONLY), sorted(rates)


def test_set_message_interval_changes_one_link(off, gcs):
    try:
        assert off.result(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 200000) == 0
        since = time.monotonic()
        assert off.result(M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE) == 0
        mi = off.wait_msg("MESSAGE_INTERVAL", 3.0, since)
        assert mi is not None and (mi.message_id, mi.interval_us) == (30, 200000)
        r_off = _rates(off, 2.0)["ATTITUDE"]
        assert 4.0 <= r_off <= 6.0
        assert 40.0 <= _rates(gcs, 2.0)["ATTITUDE"] <= 60.0  # the GCS link is unchanged
        assert off.result(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, -1) == 0
        off.sleep_sim(0.3)
        assert _rates(off, 1.0).get("ATTITUDE", 0.0) == 0.0
    finally:
        assert off.result(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 0) == 0
    off.sleep_sim(0.3)
    assert 80.0 <= _rates(off, 1.0)["ATTITUDE"] <= 120.0


@pytest.mark.parametrize(
    "msg_id,name",
    [(M.MAVLINK_MSG_ID_HOME_POSITION, "HOME_POSITION"),
     (M.MAVLINK_MSG_ID_SYS_STATUS, "SYS_STATUS"),
     (M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, "AUTOPILOT_VERSION"),
     (M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, "EXTENDED_SYS_STATE")],
)  # fmt: skip
def test_request_message_sends_one(off, msg_id, name):
    since = time.monotonic()
    assert off.result(M.MAV_CMD_REQUEST_MESSAGE, msg_id) == 0
    assert off.wait_msg(name, 2.0, since) is not None


@differs(
    virtual="PX4 answers REQUEST_MESSAGE COMPONENT_INFORMATION / PROTOCOL_VERSION with "
    "ACCEPTED; the virtual Pixhawk has neither (DENIED)"
)
@pytest.mark.parametrize("msg_id", [395, 300], ids=["COMPONENT_INFORMATION", "PROTOCOL_VERSION"])
def test_request_message_px4_extras(off, msg_id):
    assert off.result(M.MAV_CMD_REQUEST_MESSAGE, msg_id) == 0


def test_timesync_is_answered(off):
    since = time.monotonic()
    off.send("timesync_send", 0, 123456789)
    ts = off.wait_msg(lambda m: m.get_type() == "TIMESYNC" and m.ts1 == 123456789, 3.0, since)
    assert ts is not None and ts.tc1 > 0
