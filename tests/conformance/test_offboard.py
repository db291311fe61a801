"""OFFBOARD: which setpoints PX4 takes as keep-alives, who may send them, what it flies,
and the offboard-loss failsafe (COM_OF_LOSS_T, COM_OBL_RC_ACT)."""

from __future__ import annotations

import math
import time

import pytest
from pymavlink.dialects.v20 import common as M

from tests.conformance.client import Client, custom_mode, mode_name, param_number
from tests.conformance.conftest import differs

pytestmark = [pytest.mark.conformance, pytest.mark.timeout(300)]

ACCEPTED, TEMP_REJ = 0, 1
INT32, REAL32 = M.MAV_PARAM_TYPE_INT32, M.MAV_PARAM_TYPE_REAL32


def _quiet(c: Client) -> None:
    """No setpoint for longer than COM_OF_LOSS_T: the next test starts from no stream;
    and the preflight checks pass (PX4 SIH fails them for a while after a flight), so an
    arming refusal below is the offboard check's."""
    c.stream(None)
    c.sleep_sim(param_number(c.param("COM_OF_LOSS_T")) + 0.3)
    assert c.wait_until(
        lambda: c.last["SYS_STATUS"].onboard_control_sensors_health & 0x10000000, 30.0
    ), "preflight checks failing"


def _arm_in_offboard_after(c: Client, start_stream) -> int | None:
    """Stream, switch to OFFBOARD, arm: the ARM result says whether it was a keep-alive."""
    _quiet(c)
    assert c.set_mode("LOITER") == ACCEPTED
    start_stream()
    c.sleep_sim(1.0)
    c.set_mode("OFFBOARD")
    c.sleep_sim(0.2)
    r = c.arm()
    if r != ACCEPTED:  # once more, still streaming (PX4 SIH refuses now and then under load)
        c.sleep_sim(0.5)
        r = c.arm()
    c.stream(None)
    c.disarm(force=True)
    c.wait_armed(False, 2.0)
    return r


@pytest.mark.parametrize(
    "mask,keepalive",
    [(0x07, True), (0x80, True), (0x47, True), (0x03, True), (0x87, False), (0x82, False)],
    ids=["attitude+thrust", "rates+thrust", "attitude-no-thrust", "attitude+yawrate",
         "thrust-only", "partial-rates"],
)  # fmt: skip
def test_set_attitude_target_keepalive(off, mask, keepalive):
    r = _arm_in_offboard_after(off, lambda: off.attitude_stream(0.1, mask))
    assert r == (ACCEPTED if keepalive else TEMP_REJ)


@pytest.mark.parametrize(
    "mask,keepalive",
    [(0xDF8, True), (0x9F8, True), (0xDC7, True), (0x5C7, True), (0xC3F, True),
     (0xDFF & ~0x4, True), (0xFFF, False), (0xE3F, False)],
    ids=["position", "position+yaw", "velocity", "velocity+yawrate", "acceleration",
         "z-only", "nothing", "force"],
)  # fmt: skip
def test_set_position_target_local_ned_keepalive(off, mask, keepalive):
    r = _arm_in_offboard_after(off, lambda: off.local_ned_stream(mask, pos=(0.0, 0.0, -1.0)))
    assert r == (ACCEPTED if keepalive else TEMP_REJ)


def test_local_ned_body_frame_velocity_is_a_keepalive(off):
    r = _arm_in_offboard_after(off, lambda: off.local_ned_stream(0xDC7, frame=M.MAV_FRAME_BODY_NED))
    assert r == ACCEPTED


def test_local_ned_unsupported_frame_is_dropped_with_a_long_statustext(off, gcs):
    """Frame 2 (MISSION): dropped, STATUSTEXT longer than 50 characters in chunks."""
    r = _arm_in_offboard_after(off, lambda: off.local_ned_stream(0xDF8, frame=M.MAV_FRAME_MISSION))
    assert r == TEMP_REJ
    chunks = [m for _, m in gcs.texts if m.text.startswith("SET_POSITION_TARGET_LOCAL_NED")]
    assert chunks, [m.text for _, m in gcs.texts]
    first = chunks[-1]
    assert len(first.text) == 50 and first.chunk_seq == 0
    rest = [m for _, m in gcs.texts if m.id == first.id and m.chunk_seq == 1]
    assert rest, "no second chunk with the same id"
    full = (first.text + rest[-1].text).strip()
    assert full == "SET_POSITION_TARGET_LOCAL_NED coordinate frame 2 unsupported"


def _global_stream(c: Client, frame: int, alt: float) -> None:
    gp = c.last["GLOBAL_POSITION_INT"]

    def sp() -> None:
        c.send(
            "set_position_target_global_int_send",
            c.now_ms, c.target, 1, frame, 0xDF8, gp.lat, gp.lon, alt, 0, 0, 0, 0, 0, 0, 0, 0,
        )  # fmt: skip

    c.stream(sp)


def test_set_position_target_global_int_relative_alt_is_a_keepalive(off):
    r = _arm_in_offboard_after(
        off, lambda: _global_stream(off, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 2.0)
    )
    assert r == ACCEPTED


def test_set_position_target_global_int_bad_frame_is_dropped(off):
    r = _arm_in_offboard_after(off, lambda: _global_stream(off, M.MAV_FRAME_LOCAL_NED, 2.0))
    assert r == TEMP_REJ


def test_setpoints_addressed_to_system_zero_are_taken(off):
    def sp() -> None:
        off.send("set_attitude_target_send", off.now_ms, 0, 0, 0x07, [1, 0, 0, 0], 0, 0, 0, 0.1)

    assert _arm_in_offboard_after(off, lambda: off.stream(sp)) == ACCEPTED


def test_setpoints_for_another_system_are_ignored(off):
    def sp() -> None:
        off.send("set_attitude_target_send", off.now_ms, 77, 1, 0x07, [1, 0, 0, 0], 0, 0, 0, 0.1)

    assert _arm_in_offboard_after(off, lambda: off.stream(sp)) == TEMP_REJ


@differs(
    virtual="flies setpoints from --offboard-sysid only (245 by default); PX4 from any system id"
)
def test_setpoints_from_any_system_id(vehicle, off):
    other = vehicle.client(source_system=42, source_component=1)
    assert _arm_in_offboard_after(off, lambda: other.attitude_stream(0.1, 0x07)) == ACCEPTED


def _set(c: Client, name: str, value: float, ptype: int) -> None:
    pv = c.set_param(name, value, ptype)
    assert pv is not None, f"no PARAM_VALUE for {name}"


@pytest.mark.parametrize(
    "action,mode",
    [(None, "POSCTL"), (5, "LOITER"), (4, "LAND")],
    ids=["default-position", "hold", "land"],
)
def test_offboard_loss_failsafe(off, action, mode):
    """Armed in OFFBOARD; the stream stops: after COM_OF_LOSS_T the COM_OBL_RC_ACT mode
    shows in the heartbeat (which comes at 1 Hz), system_status CRITICAL. (PX4's SITL
    startup sets COM_OF_LOSS_T = 0.5 x speed factor: 2 s at speed 4; 1 s by default.)"""
    loss_t = param_number(off.param("COM_OF_LOSS_T"))
    if action is not None:
        _set(off, "COM_OBL_RC_ACT", action, INT32)
    try:
        _quiet(off)
        off.set_mode("LOITER")
        off.attitude_stream(0.1, 0x07)
        off.sleep_sim(1.0)
        assert off.set_mode("OFFBOARD") == ACCEPTED
        assert off.arm() == ACCEPTED
        off.sleep_sim(1.0)
        off.stream(None)
        t_stop = off.now_ms
        assert off.wait_until(lambda: off.hb.custom_mode != custom_mode("OFFBOARD"), 5.0)
        dt = (off.now_ms - t_stop) / 1000.0
        assert mode_name(off.hb.custom_mode) == mode
        # COM_OF_LOSS_T, + one heartbeat period, + slack for the loaded machine
        assert loss_t - 0.1 <= dt <= loss_t + 1.0 + 0.7, (dt, loss_t)
        assert off.hb.system_status == M.MAV_STATE_CRITICAL
    finally:
        off.disarm(force=True)
        if action is not None:
            _set(off, "COM_OBL_RC_ACT", 0, INT32)


def _climb_offboard(c: Client, height_m: float = 2.0) -> float:
    """Arm in OFFBOARD on a position setpoint ``height_m`` above; returns the start z."""
    _quiet(c)
    c.set_mode("LOITER")
    p0 = c.position()
    z0 = p0.z
    c.local_ned_stream(0xDF8, pos=(p0.x, p0.y, z0 - height_m))
    c.sleep_sim(1.0)
    assert c.set_mode("OFFBOARD") == ACCEPTED
    assert c.arm() == ACCEPTED
    return z0


def test_position_setpoint_is_flown(off):
    z0 = _climb_offboard(off, 2.0)
    off.sleep_sim(8.0)
    p = off.position()
    assert abs((z0 - p.z) - 2.0) < 0.4, f"climbed {z0 - p.z:.2f} m of 2"
    assert abs(p.vz) < 0.3


def test_velocity_setpoint_is_flown(off):
    _quiet(off)
    off.set_mode("LOITER")
    off.local_ned_stream(0xDC7, vel=(0.0, 0.0, -1.0))
    off.sleep_sim(1.0)
    assert off.set_mode("OFFBOARD") == ACCEPTED
    assert off.arm() == ACCEPTED
    off.sleep_sim(6.0)  # past PX4's takeoff ramp (MPC_TKO_RAMP_T 3 s)
    vz = [m.vz for _, m in off.collect(1.0) if m.get_type() == "LOCAL_POSITION_NED"]
    print(
        "VZ",
        [round(m.vz, 2) for _, m in off.collect(4.0) if m.get_type() == "LOCAL_POSITION_NED"][::10],
    )
    assert vz and abs(sum(vz) / len(vz) + 1.0) < 0.3, vz  # PX4 SIH: -0.8 .. -1.0


@differs(
    virtual="no take-off delay: from the ground an OFFBOARD velocity setpoint is flown at "
    "once (3.9 m up 2 s after arming at 2 m/s), where PX4 first spools up "
    "(COM_SPOOLUP_TIME 1 s) and ramps its take-off (MPC_TKO_RAMP_T 3 s): still on the "
    "ground after 2 s, lift-off near 3 s"
)
def test_velocity_takeoff_from_the_ground_is_delayed(off):
    """Armed on the ground in OFFBOARD with 2 m/s up (the MAVSDK offboard_velocity_ned
    example's first phase): PX4 SIH is still on the ground 2 s after arming (-0.14 m),
    lifts off near 3 s and is 4.1 m up at 6 s (about 1.9 m/s once climbing)."""
    _quiet(off)
    off.set_mode("LOITER")
    z0 = off.position().z
    off.local_ned_stream(0xDC7, vel=(0.0, 0.0, -2.0))
    off.sleep_sim(1.0)
    assert off.set_mode("OFFBOARD") == ACCEPTED
    assert off.arm() == ACCEPTED
    trace = []

    def heights(n: int) -> list[float]:
        for _ in range(n):
            off.sleep_sim(0.5)
            trace.append(round(z0 - off.position().z, 2))
        return trace

    # 2 s after arming: still on the ground (checked at once: a vehicle that is not
    # climbs on, and the next test should not start from a long descent)
    if heights(4)[3] >= 0.3:
        off.local_ned_stream(0xDC7, vel=(0.0, 0.0, 0.0))
        pytest.fail(f"{trace[3]:.2f} m up 2 s after arming at 2 m/s up: {trace}")
    assert heights(8)[11] > 2.5, trace  # 6 s: climbing
    off.local_ned_stream(0xDC7, vel=(0.0, 0.0, 0.0))
    off.sleep_sim(0.5)


def test_mode_after_landing_from_offboard_and_arming_without_a_stream(off):
    """After "Disarmed by landing" PX4 returns to the mode the flight started in
    (OFFBOARD); arming then without a stream is refused."""
    _climb_offboard(off, 1.5)
    off.sleep_sim(4.0)
    assert off.result(M.MAV_CMD_NAV_LAND) == ACCEPTED
    off.stream(None)
    assert off.wait_armed(False, 30.0), "not disarmed after landing"
    off.sleep_sim(1.5)
    assert mode_name(off.hb.custom_mode) == "OFFBOARD"
    assert off.arm() == TEMP_REJ
    since = time.monotonic()
    assert off.wait_msg(lambda m: m.get_type() == "HEARTBEAT", 3.0, since) is not None
    assert not off.armed()
    assert math.isfinite(off.position().z)


def test_one_fresh_setpoint_is_enough_to_arm_in_offboard(off):
    """PX4's check is freshness only (newest keep-alive younger than COM_OF_LOSS_T)."""
    _quiet(off)
    assert off.set_mode("OFFBOARD") == ACCEPTED
    off.send("set_attitude_target_send", off.now_ms, off.target, 1, 0x07, [1, 0, 0, 0], 0, 0, 0,
             0.1)  # fmt: skip
    off.sleep_sim(0.2)
    r = off.arm()
    off.disarm(force=True)
    assert r == ACCEPTED
