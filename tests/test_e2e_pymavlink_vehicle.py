"""End to end with plain pymavlink against the whole virtual vehicle over loopback UDP
(run_vehicle + D's HIL plant in threads): the same flows as the MAVSDK test, with the
exact PX4 sequence of the reference log (stream, DO_SET_MODE 1/6, ARM, climb, stop,
failsafe), the parameter and mission protocols by hand.
"""

from __future__ import annotations

import math
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as M

from tests.test_vehicle_helpers import Stack

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(120)]


class Client:
    """One mavutil connection; a single loop receives and streams setpoints."""

    def __init__(self, port: int):
        self.c = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{port}", source_system=245, source_component=190, dialect="common"
        )
        self.sim_ms = 0
        self.hb = None
        self.pos = None
        self.texts: list[tuple[int, str]] = []
        self.thrust: float | None = None
        self._next_sp = 0.0
        self._next_hb = 0.0
        self.last_sp_sim_ms = 0

    def _service(self) -> None:
        now = time.monotonic()
        if now >= self._next_hb:
            self._next_hb = now + 0.5
            self.c.mav.heartbeat_send(
                M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, 0
            )
        if self.thrust is not None and now >= self._next_sp:
            self._next_sp = now + 0.02  # 50 Hz, as in the reference log
            self.c.mav.set_attitude_target_send(
                self.sim_ms, 1, 1, 0x07, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, self.thrust
            )
            self.last_sp_sim_ms = self.sim_ms

    def _take(self, m) -> None:
        t = m.get_type()
        if t == "ATTITUDE":
            self.sim_ms = m.time_boot_ms
        elif t == "HEARTBEAT" and m.get_srcComponent() == 1:
            self.hb = m
        elif t == "LOCAL_POSITION_NED":
            self.pos = m
        elif t == "STATUSTEXT":
            self.texts.append((self.sim_ms, m.text))

    def wait(self, pred, timeout_s: float):
        """Pump until ``pred(msg)`` is true for a received message; returns it (or None)."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self._service()
            m = self.c.recv_match(blocking=True, timeout=0.01)
            if m is None:
                continue
            self._take(m)
            if pred(m):
                return m
        return None

    def command(self, cmd: int, *p: float) -> int | None:
        p = tuple(p) + (0.0,) * (7 - len(p))
        self.c.mav.command_long_send(1, 1, cmd, 0, *p)
        ack = self.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd, 5.0)
        return None if ack is None else ack.result

    def param(self, name: str, value: float | None = None):
        if value is None:
            self.c.mav.param_request_read_send(1, 1, name.encode(), -1)
        else:
            self.c.mav.param_set_send(1, 1, name.encode(), value, M.MAV_PARAM_TYPE_REAL32)
        return self.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name, 5.0)


def _is(name):
    return lambda m: m.get_type() == name


def test_pymavlink_end_to_end():
    stack = Stack(speed=2.0)
    cl = Client(stack.offboard_remote)
    try:
        assert cl.wait(lambda m: m.get_type() == "HEARTBEAT" and m.autopilot == 12, 15.0)
        assert cl.hb.type == 2 and cl.hb.base_mode & 1
        assert cl.wait(lambda m: _is("SYS_STATUS")(m) and m.onboard_control_sensors_health
                       & M.MAV_SYS_STATUS_PREARM_CHECK, 15.0)  # fmt: skip

        # capabilities
        cl.c.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)
        ver = cl.wait(_is("AUTOPILOT_VERSION"), 5.0)
        assert cl.wait(_is("COMMAND_ACK"), 5.0).result == 0
        assert ver.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        assert ver.flight_sw_version == 0x010E0300

        # params: get/set MPC_THR_HOVER
        hover = cl.param("MPC_THR_HOVER").param_value
        assert hover == pytest.approx(0.389, abs=0.01)
        assert cl.param("MPC_THR_HOVER", 0.41).param_value == pytest.approx(0.41)
        assert cl.param("MPC_THR_HOVER").param_value == pytest.approx(0.41)
        assert cl.param("MPC_THR_HOVER", hover).param_value == pytest.approx(hover)
        loss_t = cl.param("COM_OF_LOSS_T").param_value
        assert loss_t == 1.0

        # mission upload, then download: identical
        items = [
            (
                k,
                6,
                16,
                int(k == 0),
                1,
                0.0,
                1.0,
                0.0,
                math.nan,
                473977420 + 90 * k,
                85455940,
                4.0 + k,
            )  # fmt: skip
            for k in range(3)
        ]
        cl.c.mav.mission_count_send(1, 1, len(items), 0)
        for it in items:
            req = cl.wait(_is("MISSION_REQUEST_INT"), 5.0)
            assert req is not None and req.seq == it[0]
            cl.c.mav.mission_item_int_send(1, 1, *it, 0)
        assert cl.wait(_is("MISSION_ACK"), 5.0).type == M.MAV_MISSION_ACCEPTED
        cl.c.mav.mission_request_list_send(1, 1, 0)
        assert cl.wait(_is("MISSION_COUNT"), 5.0).count == len(items)
        for it in items:
            cl.c.mav.mission_request_int_send(1, 1, it[0], 0)
            got = cl.wait(_is("MISSION_ITEM_INT"), 5.0)
            assert (got.seq, got.frame, got.command, got.current, got.autocontinue) == it[:5]
            assert (got.x, got.y, got.z) == (it[9], it[10], pytest.approx(it[11]))
            assert math.isnan(got.param4)
        cl.c.mav.mission_ack_send(1, 1, 0, 0)

        # PX4 v1.14.3 as observed: OFFBOARD accepted disarmed with no stream, ARM refused
        assert cl.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0) == 0
        assert cl.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 1
        # stream at 50 Hz, then the same switch and ARM are accepted; it climbs
        cl.thrust = hover + 0.08
        cl.wait(lambda m: False, 0.3)
        assert cl.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0) == 0
        assert cl.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
        assert cl.wait(lambda m: _is("HEARTBEAT")(m) and m.base_mode == 145
                       and m.custom_mode == 393216 and m.system_status == 4, 5.0)  # fmt: skip
        assert cl.wait(lambda m: _is("LOCAL_POSITION_NED")(m) and m.z < -2.0, 10.0)

        # stop streaming: failsafe after COM_OF_LOSS_T (+ at most 0.2 s) of sim time
        cl.thrust = None
        t_last = cl.last_sp_sim_ms
        fs = cl.wait(lambda m: _is("STATUSTEXT")(m) and m.text == "Failsafe activated", 10.0)
        assert fs is not None
        dt = (cl.texts[-1][0] - t_last) * 1e-3
        assert loss_t - 0.05 <= dt <= loss_t + 0.2, dt
        hb = cl.wait(lambda m: _is("HEARTBEAT")(m) and m.custom_mode == 196608, 3.0)
        assert (hb.base_mode, hb.system_status) == (209, 5)

        # land: touches down and disarms
        assert cl.param("MPC_LAND_SPEED", 1.5).param_value == pytest.approx(1.5)
        assert cl.command(M.MAV_CMD_NAV_LAND) == 0
        assert cl.wait(lambda m: _is("HEARTBEAT")(m) and not m.base_mode & 128, 30.0)
        assert cl.pos.z > -0.3
        es = cl.wait(_is("EXTENDED_SYS_STATE"), 2.0)
        assert es.landed_state == M.MAV_LANDED_STATE_ON_GROUND
        assert any(t == "Disarmed by landing" for _, t in cl.texts)
    finally:
        cl.c.close()
        stack.close()
    assert stack.status.get("vehicle") == 0
