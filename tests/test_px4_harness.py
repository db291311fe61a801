"""The PX4 harness itself: PX4 boots on a free instance and answers the client that sends first."""

from __future__ import annotations

import time

from pymavlink import mavutil


def test_px4_sih_answers_on_its_own_offboard_port(px4_sih):
    # GIVEN PX4 SIH started by the harness
    m = mavutil.mavlink_connection(px4_sih.offboard_url, source_system=245, source_component=191)
    try:
        # WHEN a client sends a heartbeat to PX4's offboard port
        hb = None
        deadline = time.monotonic() + 30.0  # wall-clock cap only; PX4 answers within ~1 s
        while hb is None and time.monotonic() < deadline:
            m.mav.heartbeat_send(18, 8, 0, 0, 0)
            hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0)
        # THEN PX4 answers that socket, as system N+1, autopilot PX4, quadrotor
        assert hb is not None, px4_sih.console()[-2000:]
        assert hb.get_srcSystem() == px4_sih.sysid
        assert hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4
        assert hb.type == mavutil.mavlink.MAV_TYPE_QUADROTOR
    finally:
        m.close()


def test_px4_console_commands_work(px4_sih):
    out = px4_sih.command("param", "show", "SIH_MASS")
    assert "SIH_MASS" in out.stdout, out.stdout + out.stderr
