"""Who the vehicle says it is: HEARTBEAT, mode encoding, AUTOPILOT_VERSION, SYS_STATUS."""

from __future__ import annotations

import time

import pytest
from pymavlink.dialects.v20 import common as M

from tests.conformance.client import custom_mode

pytestmark = [pytest.mark.conformance, pytest.mark.timeout(300)]

PREARM = 0x10000000
GYRO, ACCEL, MAG, GPS = 1, 2, 4, 32


def test_heartbeat_fields_at_rest(off):
    hb = off.hb
    assert (hb.type, hb.autopilot, hb.mavlink_version) == (2, 12, 3)
    assert hb.get_srcComponent() == 1
    # disarmed on the ground in AUTO.LOITER: CUSTOM | AUTO | GUIDED | STABILIZE = 29, STANDBY
    assert (hb.base_mode, hb.custom_mode, hb.system_status) == (29, custom_mode("LOITER"), 3)


def test_heartbeat_is_one_hertz_on_the_vehicle_clock(off):
    msgs = off.collect(4.0)
    n = sum(m.get_type() == "HEARTBEAT" for _, m in msgs)
    assert 3 <= n <= 5


@pytest.mark.parametrize(
    "mode,base",
    [("POSCTL", 81), ("LOITER", 29), ("OFFBOARD", 1)],
)
def test_mode_encoding_in_the_heartbeat(off, mode, base):
    """DO_SET_MODE (custom, main, sub) -> heartbeat custom_mode = main<<16 | sub<<24."""
    assert off.set_mode(mode) == M.MAV_RESULT_ACCEPTED
    assert off.wait_mode(mode, 3.0)
    assert off.hb.base_mode == base


def test_autopilot_version(off):
    since = time.monotonic()
    assert off.result(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == 0
    av = off.wait_msg("AUTOPILOT_VERSION", 3.0, since)
    assert av is not None
    assert av.flight_sw_version == 0x010E0300  # v1.14.3 release
    caps = av.capabilities
    for bit in (
        M.MAV_PROTOCOL_CAPABILITY_MAVLINK2,
        M.MAV_PROTOCOL_CAPABILITY_MISSION_INT,
        M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
        M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE,
        M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET,
        M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED,
    ):
        assert caps & bit, f"capability {bit:#x} missing from {caps:#x}"
    # and the legacy request answers the same
    since = time.monotonic()
    assert off.result(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1) == 0
    assert off.wait_msg("AUTOPILOT_VERSION", 3.0, since) is not None


def test_sys_status_bits_mavsdk_reads(off):
    # PX4 SIH drops PREARM_CHECK for a while after a flight ("horizontal velocity
    # unstable"): wait as a MAVSDK user waits for health
    assert off.wait_until(
        lambda: off.last["SYS_STATUS"].onboard_control_sensors_health & PREARM, 30.0
    )
    ss = off.last["SYS_STATUS"]
    for bit in (GYRO, MAG, GPS):
        assert ss.onboard_control_sensors_enabled & bit
    for bit in (GYRO, ACCEL, MAG, GPS):
        assert ss.onboard_control_sensors_health & bit
    for bit in (GYRO, MAG, GPS):
        assert ss.onboard_control_sensors_present & bit
    assert ss.onboard_control_sensors_health & PREARM  # MAVSDK: is_armable


def test_extended_sys_state_on_ground(off):
    e = off.wait_msg("EXTENDED_SYS_STATE", 3.0)
    assert e.landed_state == M.MAV_LANDED_STATE_ON_GROUND
