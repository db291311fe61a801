"""The daemon flies real PX4 SIH: the thesis step mission, and PX4's reaction when the
daemon dies mid-flight (measured on PX4's clock). One SIH instance at SIH_SPEED x real
time for the module: the daemon lives on PX4's clock (controller and mission on
``time_boot_ms``; its wall-clock link timeouts stay met at that pace)."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import time

import pytest
from px4_flight import STEP_MISSION, SetpointRelay, fly_command, run_daemon
from px4_harness import (
    SIH_SPEED,
    Px4Monitor,
    fixture_px4_sih_fast,  # noqa: F401
    mode_name,
)

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(400)]

#: PX4 v1.14 COM_OBL_RC_ACT -> the mode PX4 switches to (its parameter documentation)
OBL_ACTION_MODE = {
    0: "POSCTL",  # Position mode
    1: "ALTCTL",  # Altitude mode
    2: "STABILIZED",  # Manual / Stabilized
    3: "AUTO.RTL",  # Return
    4: "AUTO.LAND",  # Land
    5: "AUTO.LOITER",  # Hold
}


def test_px4_daemon_flies_the_step_mission_on_sih(px4_sih_fast, tmp_path):
    px4 = px4_sih_fast
    with Px4Monitor(px4) as mon:
        # GIVEN PX4 SIH, disarmed on the ground
        mon.wait(lambda m: m.armed is False and m.landed(), 30.0, what="disarmed on ground")
        # WHEN the daemon flies config/missions/step.yaml, sending first to 14580+N
        argv = fly_command(STEP_MISSION, px4.offboard_url, px4.sysid, tmp_path / "log")
        r = run_daemon(argv, wall_cap_s=300.0)
        out = r.stdout + r.stderr
        # THEN it exits 0: OFFBOARD hand-over, armed, mission, AUTO.LAND, landed, disarmed
        assert r.returncode == 0, out[-4000:]
        for line in ("vehicle mode", "OFFBOARD", "handing over to AUTO.LAND",
                     "vehicle in AUTO.LAND", "landed and disarmed"):  # fmt: skip
            assert line in out, (line, out[-3000:])
        summary = json.loads((tmp_path / "log" / "summary.json").read_text())
        assert summary["exit_code"] == 0 and summary["status"] == "ok"
        # PX4 heartbeats at 1 Hz: the daemon may have read the disarm (and exited) before
        # this monitor's next heartbeat; wait for it on PX4's clock before reading the log
        mon.wait(lambda m: m.armed is False, 5.0, what="disarmed heartbeat")
        modes = [mode_name(h[1]) for h in mon.heartbeats]
        armed = [bool(h[2] & 128) for h in mon.heartbeats]
        assert "OFFBOARD" in modes and "AUTO.LAND" in modes
        assert modes.index("OFFBOARD") < len(modes) - 1 - modes[::-1].index("AUTO.LAND")
        assert any(armed) and not armed[-1]
        # the step was flown: up to ~5 m on PX4's own estimate (take-off 2 m, step +3 m)
        assert 4.0 < mon.max_up_m < 7.0, mon.max_up_m


def test_px4_offboard_loss_when_the_daemon_is_killed(px4_sih_fast, tmp_path, capsys):
    px4 = px4_sih_fast
    with Px4Monitor(px4, heartbeat_hz=20.0) as mon:
        mon.wait(lambda m: m.armed is False and m.landed(), 60.0, what="disarmed on ground")
        loss_t = mon.param("COM_OF_LOSS_T")
        action = int(mon.param("COM_OBL_RC_ACT"))
        expected_mode = OBL_ACTION_MODE[action]
        relay = SetpointRelay(int(px4.offboard_url.rsplit(":", 1)[1]), px4.sysid)
        argv = fly_command(STEP_MISSION, f"udpout:127.0.0.1:{relay.port}", px4.sysid,
                           tmp_path / "log")  # fmt: skip
        out_path = tmp_path / "daemon.out"
        with open(out_path, "wb") as out:
            proc = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT)
        try:
            # GIVEN the daemon flying the mission in OFFBOARD, airborne above 1.5 m
            try:
                mon.wait(
                    lambda m: m.mode == "OFFBOARD" and m.armed and m.lpos is not None
                    and m.lpos.z < -1.5,
                    60.0, wall_cap_s=200.0, what="airborne in OFFBOARD",
                )  # fmt: skip
            except TimeoutError:
                pytest.fail(f"daemon never got airborne: {out_path.read_text()[-3000:]}")
            # WHEN the daemon is killed (no hand-back, no last message)
            proc.send_signal(signal.SIGKILL)
            proc.wait(10)
            time.sleep(0.2)  # let the relay drain what was in flight
            t_sp = relay.last_setpoint_px4_s
            n_sp = relay.setpoints
            # THEN PX4 leaves OFFBOARD by itself, on its own clock
            mon.wait(lambda m: m.mode != "OFFBOARD", loss_t + 10.0, what="offboard-loss failsafe")
        finally:
            if proc.poll() is None:
                proc.kill()
            relay.close()
        assert relay.setpoints == n_sp, "a setpoint went through after the kill"
        # PX4's own record, on its clock: when the last setpoint arrived (the mavlink
        # receiver publishes offboard_control_mode per setpoint) and when nav_state changed
        status = _listener(px4, "vehicle_status")
        t_sp_px4 = _listener(px4, "offboard_control_mode")["timestamp"] * 1e-6
        t_nav = status["nav_state_timestamp"] * 1e-6
        nav_mode = NAV_STATE_MODE.get(int(status["nav_state"]), f"nav_state {status['nav_state']}")
        exact = t_nav - t_sp_px4
        # ... and what a client sees: the first heartbeat in the new mode
        first = next(h for h in mon.heartbeats if h[0] >= t_sp and mode_name(h[1]) != "OFFBOARD")
        t_mode, mode = first[0], mode_name(first[1])
        seen = t_mode - t_sp
        hb_period = _median_period([h[0] for h in mon.heartbeats])
        texts = [(round(t - t_sp, 3), s) for t, s in mon.texts if t >= t_sp - 1.0]
        with capsys.disabled():
            print(
                f"\n[measured on PX4 v1.14.3 SIH x{SIH_SPEED:g}] COM_OF_LOSS_T={loss_t:g} s, "
                f"COM_OBL_RC_ACT={action}: last setpoint at PX4 t={t_sp_px4:.3f} s (relay: "
                f"{t_sp:.3f} s, {n_sp} setpoints); nav_state -> {nav_mode} {exact:.3f} s after "
                f"it (vehicle_status.nav_state_timestamp); first {mode} heartbeat "
                f"{seen:+.3f} s (heartbeat period {hb_period:.3f} s); texts {texts[:4]}"
            )
        # PX4's documentation: after COM_OF_LOSS_T without setpoints, the COM_OBL_RC_ACT mode
        assert mode == nav_mode == expected_mode, (mode, nav_mode, texts)
        assert n_sp > 100 and abs(t_sp_px4 - t_sp) < 0.5, (t_sp_px4, t_sp)
        # the switch comes COM_OF_LOSS_T after the last setpoint, never before, and within
        # 0.3 s of it (commander runs at 10 Hz here; a loaded machine adds nothing on
        # PX4's lockstep clock)
        assert loss_t - 0.02 <= exact <= loss_t + 0.3, (exact, loss_t)
        # a client sees it in the next heartbeat (1 Hz)
        assert exact - 0.05 <= seen <= exact + hb_period + 0.1, (seen, exact, hb_period)


#: vehicle_status.nav_state -> mode name (PX4 v1.14 msg/VehicleStatus.msg)
NAV_STATE_MODE = {
    0: "MANUAL", 1: "ALTCTL", 2: "POSCTL", 3: "AUTO.MISSION", 4: "AUTO.LOITER",
    5: "AUTO.RTL", 14: "OFFBOARD", 15: "STABILIZED", 17: "AUTO.TAKEOFF", 18: "AUTO.LAND",
}  # fmt: skip


def _listener(px4, topic: str) -> dict[str, float]:
    """The first instance of a uORB topic as printed by ``listener`` (numbers only)."""
    out = px4.command("listener", topic).stdout
    fields: dict[str, float] = {}
    for line in out.splitlines():
        key, sep, val = line.strip().partition(": ")
        if sep and key not in fields:
            try:
                fields[key] = float(val.split()[0])
            except (ValueError, IndexError):
                continue
    assert "timestamp" in fields, out
    return fields


def _median_period(ts: list[float]) -> float:
    d = sorted(b - a for a, b in zip(ts, ts[1:], strict=False) if b > a)
    return d[len(d) // 2] if d else math.nan
