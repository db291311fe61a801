"""COMMAND_ACK results for the commands the daemon, ``autopilot mission`` and MAVSDK send,
refusals included (measured on PX4 v1.14.3 SIH, disarmed on the ground)."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as M

pytestmark = [pytest.mark.conformance, pytest.mark.timeout(300)]

ACCEPTED, TEMP_REJ, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4
NAN = math.nan


@pytest.mark.parametrize(
    "cmd,params,result",
    [
        (M.MAV_CMD_REQUEST_MESSAGE, (M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,), ACCEPTED),
        (M.MAV_CMD_REQUEST_MESSAGE, (M.MAVLINK_MSG_ID_HOME_POSITION,), ACCEPTED),
        (M.MAV_CMD_REQUEST_MESSAGE, (M.MAVLINK_MSG_ID_SYS_STATUS,), ACCEPTED),
        (M.MAV_CMD_REQUEST_MESSAGE, (9999,), DENIED),
        (M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, (1,), ACCEPTED),
        (M.MAV_CMD_SET_MESSAGE_INTERVAL, (M.MAVLINK_MSG_ID_HEARTBEAT, 100000), FAILED),
        (M.MAV_CMD_SET_MESSAGE_INTERVAL, (12345, 100000), FAILED),
        (M.MAV_CMD_SET_MESSAGE_INTERVAL, (M.MAVLINK_MSG_ID_ATTITUDE, 0), ACCEPTED),
        (M.MAV_CMD_GET_MESSAGE_INTERVAL, (M.MAVLINK_MSG_ID_ATTITUDE,), ACCEPTED),
        (M.MAV_CMD_DO_SET_HOME, (1,), ACCEPTED),
        (M.MAV_CMD_DO_CHANGE_SPEED, (1, 5, -1), ACCEPTED),
        (M.MAV_CMD_COMPONENT_ARM_DISARM, (0,), ACCEPTED),  # disarm while disarmed
        (31999, (), UNSUPPORTED),  # unknown command
        (M.MAV_CMD_DO_SET_SERVO, (1, 1500), UNSUPPORTED),
    ],
    ids=lambda v: str(v),
)
def test_command_ack(off, cmd, params, result):
    assert off.result(cmd, *params) == result


def test_mission_start_without_a_mission_is_denied(off):
    assert off.result(M.MAV_CMD_MISSION_START, 0, 0) == DENIED


def test_set_mission_current_is_unsupported(off):
    assert off.result(M.MAV_CMD_DO_SET_MISSION_CURRENT, 5) == UNSUPPORTED


def test_arm_with_a_bad_param1_gets_no_answer(off):
    assert off.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 2, tries=1, timeout_s=1.0) is None


def test_offboard_without_setpoints_is_accepted_but_arming_is_refused(off):
    assert off.set_mode("OFFBOARD") == ACCEPTED
    assert off.wait_mode("OFFBOARD", 3.0)
    off.sleep_sim(1.0)
    assert off.hb.base_mode == 1  # no STABILIZE flag without a stream
    assert off.arm() == TEMP_REJ
    assert off.arm(force=True) == TEMP_REJ  # 21196 does not skip the checks
    assert not off.armed()


def test_arm_in_loiter_is_accepted_then_disarm(off):
    assert off.arm() == ACCEPTED
    assert off.wait_armed(True, 2.0)
    assert off.disarm() == ACCEPTED
    assert off.wait_armed(False, 2.0)


@pytest.mark.parametrize("mode", ["MANUAL", "STABILIZED", "ALTCTL"])
def test_manual_modes_accepted_disarmed_but_not_armed(off, mode):
    """Without RC, PX4 accepts the manual modes while disarmed; arming there is refused."""
    assert off.set_mode(mode) == ACCEPTED
    assert off.wait_mode(mode, 3.0)
    assert off.arm() == TEMP_REJ


def test_takeoff_without_arming_is_accepted(off):
    """NAV_TAKEOFF on the ground (disarmed): PX4 accepts and switches to AUTO.TAKEOFF."""
    r = off.result(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, NAN)
    assert r == ACCEPTED
    assert off.wait_mode("TAKEOFF", 3.0)
