"""The daemon against the scripted PX4-like vehicle over real loopback UDP.

Covers: a full flight (hand-over, mission, AUTO.LAND, landed + disarmed), lockstep and
PX4-like (unsynchronised) telemetry, the refusal paths (OFFBOARD refused, arm refused,
no heartbeat, wrong system id, not PX4, no ACKs), and the logs (tlog readable by
pymavlink, flight.npz, summary.json).
"""

from __future__ import annotations

import json
import math
import threading
from dataclasses import replace
from pathlib import Path

import pytest
from conftest import CONFIG, free_udp_port
from test_daemon_fakevehicle import FakeVehicle

from autopilot.config import load_quad_config
from autopilot.control.base import Cascade
from autopilot.daemon import Daemon, DaemonConfig
from autopilot.link.offboard import ExitCode, HandoverConfig
from autopilot.link.transport import Transport
from autopilot.mission import load_mission_text
from autopilot.types import AttitudeCommand, Reference, VehicleState

pytestmark = pytest.mark.e2e

SHORT_MISSION = """
version: 1
name: short_hop
frame: local_enu
defaults: {climb_speed_m_s: 1.0, land_speed_m_s: 0.5}
geofence: {max_altitude_m: 10.0, radius_m: 20.0}
items:
  - takeoff: {altitude_m: 1.0}
  - hover: {duration_s: 1.5}
  - land
"""


class PdPosition:
    """Tiny stand-in position loop (PD on position, exact inverse of eq. 3.16-3.19)."""

    def __init__(self, quad):
        self.m = quad.airframe.mass_kg
        self.g = quad.airframe.gravity_m_s2
        self.n = 0

    def update(self, t_s: float, state: VehicleState, ref: Reference) -> AttitudeCommand:
        self.n += 1
        a = [
            ref.acc_enu_m_s2[i]
            + 4.0 * (ref.pos_enu_m[i] - state.pos_enu_m[i])
            + 3.0 * (ref.vel_enu_m_s[i] - state.vel_enu_m_s[i])
            for i in range(3)
        ]
        ax, ay, az = a[0], a[1], a[2] + self.g
        u1 = self.m * math.sqrt(ax * ax + ay * ay + az * az)
        psi = ref.yaw_rad
        phi = math.asin(
            max(-1.0, min(1.0, self.m * (ax * math.sin(psi) - ay * math.cos(psi)) / u1))
        )
        theta = math.atan2(ax * math.cos(psi) + ay * math.sin(psi), az)
        return AttitudeCommand(u1, (phi, theta, psi))

    def reset(self) -> None:
        pass

    def internals(self) -> dict[str, float]:
        return {"alpha_x": 4.0, "alpha_y": 4.0, "alpha_z": 4.0, "n": float(self.n)}


def fly(
    tmp_path: Path | None = None,
    mission_text: str = SHORT_MISSION,
    vehicle: dict | None = None,
    cfg: dict | None = None,
    handover: dict | None = None,
    position=None,
    during=None,
    signing_key: bytes | None = None,
):
    """Run one daemon flight against a fresh FakeVehicle; returns (result, vehicle log, vehicle)."""
    quad = load_quad_config(CONFIG / "quad_thesis.yaml")
    mission = load_mission_text(mission_text, "test.yaml")
    port = free_udp_port()
    ho = replace(HandoverConfig(), **{"heartbeat_timeout_s": 2.0, **(handover or {})})
    dcfg = replace(
        DaemonConfig(url=f"udpin:127.0.0.1:{port}", status_interval_s=5.0),
        handover=ho,
        **(cfg or {}),
    )
    log_dir = tmp_path / "log" if tmp_path is not None else None
    tlog = None
    if log_dir is not None:
        log_dir.mkdir(parents=True)
        tlog = log_dir / "flight.tlog"
    link = Transport(dcfg.url, dcfg.own_sysid, 191, tlog_path=tlog, signing_key=signing_key)
    # lockstep by default: the flight runs as fast as both sides compute
    v = FakeVehicle(port, **{"lockstep": True, **(vehicle or {})})
    pos = position or PdPosition(quad)
    d = Daemon(dcfg, quad, mission, pos, link, "test-pd", log_dir)
    v.start()
    th = None
    if during is not None:
        th = threading.Thread(target=during, args=(d, v), daemon=True)
        th.start()
    try:
        res = d.run()
    finally:
        link.close()
        vlog = v.stop()
    if th is not None:
        th.join(5.0)
    return res, vlog, v


@pytest.mark.timeout(60)
def test_full_flight_lands_and_disarms(tmp_path):
    """GIVEN a PX4-like vehicle WHEN the daemon flies a hop THEN it lands, disarms, exits 0."""
    res, vlog, v = fly(tmp_path)
    assert res.code == ExitCode.OK, res.message
    assert 0.8 < vlog.max_alt_m < 1.3
    assert not v.armed
    modes = [m for _, m in vlog.modes]
    assert modes[:1] == ["OFFBOARD"] and "AUTO.LAND" in modes
    # every setpoint was valid and came from us only
    assert vlog.bad_setpoints == 0
    assert vlog.setpoint_from == {(245, 191)}
    assert (245, 191, 18) in vlog.heartbeats_from
    # pre-stream >= 1 s before the OFFBOARD request
    t_off = next(t for t, c, p in vlog.commands if c == 176 and int(p[1]) == 6)
    first_sp = vlog.setpoints[0][0]
    assert t_off - first_sp >= 1.0
    # logs
    log = tmp_path / "log"
    summary = json.loads((log / "summary.json").read_text())
    assert summary["exit_code"] == 0 and summary["status"] == "ok"
    assert summary["link"]["params"]["MPC_THR_HOVER"] == pytest.approx(v.hover, abs=1e-6)
    import numpy as np

    with np.load(log / "flight.npz") as z:
        assert z["t_mission_s"].size > 100
        assert np.all(np.isfinite(z["thrust_norm"]))
        assert "alpha_x" in z.files
    from pymavlink import mavutil

    m = mavutil.mavlink_connection(str(log / "flight.tlog"))
    types = set()
    while True:
        msg = m.recv_match()
        if msg is None:
            break
        types.add((msg.get_srcSystem(), msg.get_type()))
    assert (245, "SET_ATTITUDE_TARGET") in types and (1, "LOCAL_POSITION_NED") in types
    assert (245, "COMMAND_LONG") in types and (1, "COMMAND_ACK") in types


@pytest.mark.timeout(60)
def test_lockstep_vehicle_answers_every_frame_with_its_time():
    """GIVEN a lockstep vehicle THEN every setpoint echoes a frame time and no armed frame
    ever waited for its answer until the vehicle's wall-clock release."""
    res, vlog, v = fly(vehicle={"lockstep": True})
    assert res.code == ExitCode.OK, res.message
    assert res.summary["link"]["frame_synced"] is True
    frames_ms = set(vlog.telemetry_ms)
    assert all(m.time_boot_ms in frames_ms for _, m in vlog.setpoints)
    assert vlog.lockstep_timeouts == 0


@pytest.mark.timeout(60)
def test_px4_like_unsynchronised_telemetry_flies():
    """GIVEN attitude and position at unrelated times (real PX4) THEN the daemon still flies."""
    res, vlog, v = fly(vehicle={"synced": False, "lockstep": False, "speed": 2.0})
    assert res.code == ExitCode.OK, res.message
    assert res.summary["link"]["frame_synced"] is False
    assert 0.8 < vlog.max_alt_m < 1.3


def _never_armed(vlog) -> bool:
    return not any(a for _, a in vlog.armed_changes)


@pytest.mark.timeout(30)
def test_offboard_refused_exits_cleanly_never_armed():
    res, vlog, v = fly(vehicle={"offboard_result": 2})
    assert res.code == ExitCode.OFFBOARD_REFUSED
    assert "DENIED" in res.message and "OFFBOARD" in res.message
    assert _never_armed(vlog) and not v.armed


@pytest.mark.timeout(30)
def test_offboard_temporarily_rejected_is_retried_then_fails():
    res, vlog, v = fly(vehicle={"offboard_result": 1}, handover={"retry_delay_s": 0.1})
    assert res.code == ExitCode.OFFBOARD_REFUSED
    assert "TEMPORARILY_REJECTED" in res.message
    n = sum(1 for _, c, p in vlog.commands if c == 176 and int(p[1]) == 6)
    assert n == HandoverConfig().max_attempts
    assert _never_armed(vlog)


@pytest.mark.timeout(30)
def test_arm_refused_exits_cleanly_never_armed():
    res, vlog, v = fly(vehicle={"arm_result": 1}, handover={"retry_delay_s": 0.1})
    assert res.code == ExitCode.ARM_REFUSED
    assert "arming refused" in res.message
    assert _never_armed(vlog) and not v.armed


@pytest.mark.timeout(30)
def test_no_heartbeat_exits_with_clear_message():
    res, vlog, v = fly(vehicle={"heartbeat": False}, handover={"heartbeat_timeout_s": 1.0})
    assert res.code == ExitCode.NO_VEHICLE
    assert "no vehicle heartbeat" in res.message
    assert not vlog.setpoints and _never_armed(vlog)


@pytest.mark.timeout(30)
def test_wrong_sysid_exits_with_clear_message():
    res, vlog, v = fly(vehicle={"sysid": 7}, handover={"heartbeat_timeout_s": 1.0})
    assert res.code == ExitCode.WRONG_VEHICLE
    assert "heard system(s) 7" in res.message
    assert not vlog.setpoints and _never_armed(vlog)


@pytest.mark.timeout(30)
def test_not_px4_is_refused():
    res, vlog, v = fly(vehicle={"autopilot": 3})
    assert res.code == ExitCode.WRONG_VEHICLE
    assert "not a PX4" in res.message
    assert _never_armed(vlog)


@pytest.mark.timeout(30)
def test_no_command_ack_is_bounded():
    res, vlog, v = fly(
        vehicle={"ack": False}, handover={"ack_timeout_s": 0.3, "handshake_timeout_s": 0.5}
    )
    assert res.code == ExitCode.OFFBOARD_REFUSED
    assert f"no COMMAND_ACK after {HandoverConfig().max_attempts} attempts" in res.message


@pytest.mark.timeout(60)
def test_lost_acks_do_not_abort_a_visible_handover():
    """GIVEN lost COMMAND_ACKs THEN heartbeats confirm OFFBOARD / arm and it flies."""
    res, vlog, v = fly(vehicle={"lose_acks": True})
    assert res.code == ExitCode.OK, res.message
    assert "heartbeat confirms" in " ".join(res.summary["events"])


@pytest.mark.timeout(30)
def test_already_armed_vehicle_is_refused():
    res, vlog, v = fly(vehicle={"start_armed": True})
    assert res.code == ExitCode.ALREADY_ARMED
    assert not vlog.setpoints


@pytest.mark.timeout(60)
def test_signed_link_flies_and_unsigned_peer_is_ignored():
    """GIVEN --signing-key on both sides THEN it flies; an unsigned vehicle is never heard."""
    key = bytes(range(32))
    res, vlog, v = fly(vehicle={"signing_key": key}, signing_key=key)
    assert res.code == ExitCode.OK, res.message
    res2, vlog2, _ = fly(signing_key=key)
    assert res2.code == ExitCode.NO_VEHICLE
    assert not vlog2.setpoints


def test_smc_nn_position_loop_plugs_in(quad_config):
    """The registry's smc-nn Cascade exposes the position loop the daemon uses."""
    from autopilot.control.registry import make_controller

    c = make_controller("smc-nn", quad_config)
    assert isinstance(c, Cascade)
    st = VehicleState(
        0.0,
        (0.0, 0.0, 2.0),
        (0.0, 0.0, 0.0),
        (1.0, 0.0, 0.0, 0.0),
        (0.0, 0.0, 0.0),
        (0.0, 0.0, 0.0),
    )
    cmd = c.position.update(0.0, st, Reference(0.0, (0.0, 0.0, 2.0)))
    assert cmd.valid and cmd.thrust_n == pytest.approx(quad_config.airframe.weight_n, rel=1e-6)
    assert "alpha_x" in c.position.internals()


LOITER_MISSION = """
version: 1
name: no_land
frame: local_enu
defaults: {climb_speed_m_s: 1.0}
geofence: {max_altitude_m: 10.0, radius_m: 20.0}
items:
  - takeoff: {altitude_m: 1.0}
  - hover: {duration_s: 1.0}
"""


@pytest.mark.timeout(60)
def test_mission_without_land_ends_in_loiter():
    res, vlog, v = fly(mission_text=LOITER_MISSION)
    assert res.code == ExitCode.OK, res.message
    assert "AUTO.LOITER" in res.message
    assert v.mode == "AUTO.LOITER" and v.armed and v.altitude_m > 0.8  # PX4 holds it


def _cli(*args, timeout=60):
    import subprocess
    import sys

    from conftest import REPO

    return subprocess.run(
        [sys.executable, "-m", "autopilot.cli", "fly", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def test_cli_rejects_a_rate_below_20_hz():
    r = _cli("config/missions/step.yaml", "--rate", "10", "--dry-run")
    assert r.returncode == ExitCode.USAGE and "20" in r.stderr and r.stdout == ""


def test_cli_bad_mission_names_the_file(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("version: 1\nname: x\nframe: local_enu\nitems:\n  - takeof: {altitude_m: 1}\n")
    r = _cli(str(bad), "--dry-run")
    assert r.returncode == ExitCode.USAGE and "bad.yaml:5" in r.stderr


def test_cli_dry_run_json_is_the_only_stdout():
    r = _cli("config/missions/step.yaml", "--dry-run", "--json")
    assert r.returncode == 0, r.stderr
    plan = json.loads(r.stdout)
    assert plan["hand_back_mode"] == "AUTO.LAND" and plan["step_onset_s"] == pytest.approx(13.75)
    assert plan["first_setpoint"]["type_mask"] == 7


@pytest.mark.timeout(30)
def test_cli_no_vehicle_exits_3_with_json_summary():
    port = free_udp_port()
    r = _cli(
        "config/missions/step.yaml",
        "--connect",
        f"udpin:127.0.0.1:{port}",
        "--heartbeat-timeout",
        "1",
        "--json",
    )
    assert r.returncode == ExitCode.NO_VEHICLE
    assert json.loads(r.stdout)["exit_name"] == "NO_VEHICLE"
    assert "no vehicle heartbeat" in r.stderr


def test_signing_key_file_formats(tmp_path):
    """--signing-key FILE: 32 raw bytes, 64 hex digits, or a passphrase (SHA-256, as MAVProxy)."""
    import hashlib

    from autopilot.link.transport import load_signing_key

    key = bytes(range(32))
    (tmp_path / "raw").write_bytes(key)
    (tmp_path / "hex").write_text(key.hex() + "\n")
    (tmp_path / "pass").write_text("correct horse\n")
    (tmp_path / "empty").write_text("  \n")
    assert load_signing_key(tmp_path / "raw") == key
    assert load_signing_key(tmp_path / "hex") == key
    assert load_signing_key(tmp_path / "pass") == hashlib.sha256(b"correct horse").digest()
    with pytest.raises(ValueError, match="empty"):
        load_signing_key(tmp_path / "empty")


def test_cli_unreadable_signing_key_is_a_usage_error(tmp_path):
    r = _cli("config/missions/step.yaml", "--signing-key", str(tmp_path / "missing.key"))
    assert r.returncode == ExitCode.USAGE and "signing key" in r.stderr and r.stdout == ""
