"""Codec: SET_ATTITUDE_TARGET against pymavlink, frame round trips, limits, PX4 conventions."""

from __future__ import annotations

import math

import pytest
from conftest import CONFIG, REFERENCE_TLOG
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink2

from autopilot import frames
from autopilot.config import load_quad_config
from autopilot.link import codec as C
from autopilot.link.telemetry import TelemetryState
from autopilot.thrust import make_thrust_map
from autopilot.types import AttitudeCommand

QUAD = load_quad_config(CONFIG / "quad_thesis.yaml")
REF_TLOG = REFERENCE_TLOG
TILT = math.radians(12.0)
LIMITS = C.SetpointLimits(tilt_max_rad=TILT, thrust_min_n=0.0, thrust_max_n=48.5)

angles = st.floats(-TILT, TILT, allow_nan=False)
yaws = st.floats(-math.pi, math.pi, allow_nan=False)
thrusts = st.floats(0.0, 48.0, allow_nan=False)


def _parse_one(buf: bytes):
    """Parse with an independent pymavlink parser."""
    rx = mavlink2.MAVLink(None)
    msgs = rx.parse_buffer(buf)
    assert msgs and len(msgs) == 1
    return msgs[0]


@settings(max_examples=300, deadline=None)
@given(phi=angles, theta=angles, psi=yaws, thrust=thrusts, t_ms=st.integers(0, 2**32 - 1))
def test_set_attitude_target_matches_pymavlink(phi, theta, psi, thrust, t_ms):
    """GIVEN a thesis attitude command WHEN encoded THEN pymavlink decodes exactly our fields,
    the bytes equal pymavlink's own encoding, and the thrust axis points where eq. 2.9 says."""
    tm = make_thrust_map(QUAD.airframe)
    cmd = AttitudeCommand(thrust, (phi, theta, psi))
    sp, events = C.setpoint_from_command(
        cmd, tm.thrust_norm, LIMITS, t_ms, 0.0, tm.hover_thrust_norm
    )
    assert events == []
    codec = C.Codec(245, 191, 1, 1)
    buf = codec.encode(codec.set_attitude_target(sp))
    m = _parse_one(buf)
    assert m.get_type() == "SET_ATTITUDE_TARGET"
    assert (m.get_srcSystem(), m.get_srcComponent(), m.target_system, m.target_component) == (
        245,
        191,
        1,
        1,
    )
    assert m.time_boot_ms == t_ms
    assert m.type_mask == 0x07 and m.type_mask != 0 and not m.type_mask & 64
    assert m.thrust == pytest.approx(tm.thrust_norm(thrust), abs=1e-6)
    assert 0.0 <= m.thrust <= 1.0
    # same bytes as pymavlink building the message itself
    ref_mav = mavlink2.MAVLink(None, srcSystem=245, srcComponent=191)
    ref = mavlink2.MAVLink_set_attitude_target_message(
        t_ms, 1, 1, 7, list(sp.q_frd_to_ned), 0, 0, 0, sp.thrust_norm
    )
    assert bytes(ref.pack(ref_mav)) == buf
    # physics: body -z (FRD) thrust axis in NED == thesis R(phi,theta,psi) e3 mapped to NED
    q = tuple(m.q)
    axis_ned = frames.quat_rotate(q, (0.0, 0.0, -1.0))
    r = frames.euler_zyx_to_rotation(phi, theta, psi)
    axis_enu = (r[0][2], r[1][2], r[2][2])
    for a, b in zip(axis_ned, frames.enu_to_ned(axis_enu), strict=True):
        assert a == pytest.approx(b, abs=1e-6)
    # heading: NED yaw = pi/2 - psi
    _, _, yaw_ned = frames.euler_zyx_from_quat(q)
    assert math.cos(yaw_ned - (math.pi / 2 - psi)) == pytest.approx(1.0, abs=1e-6)


@settings(max_examples=200, deadline=None)
@given(phi=angles, theta=angles, psi=yaws)
def test_body_rate_feedforward_mask_and_frame(phi, theta, psi):
    """Feed-forward uses mask 0x04 (yaw rate ignored) and FRD rates = flu_to_frd(T^-1 eulerdot)."""
    cmd = AttitudeCommand(10.0, (phi, theta, psi), (0.3, -0.2, 0.1))
    sp, _ = C.setpoint_from_command(
        cmd, lambda n: 0.4, LIMITS, 0, 0.0, 0.4, body_rate_feedforward=True
    )
    assert sp.type_mask == C.TYPE_MASK_ATTITUDE_RATES_THRUST == 0x04
    flu = frames.body_rates_from_euler_rates((phi, theta, psi), (0.3, -0.2, 0.1))
    frd = frames.flu_to_frd(flu)
    assert sp.body_rate_frd_rad_s[0] == pytest.approx(frd[0])
    assert sp.body_rate_frd_rad_s[1] == pytest.approx(frd[1])
    assert sp.body_rate_frd_rad_s[2] == 0.0


@settings(max_examples=200, deadline=None)
@given(
    phi=st.floats(-1.4, 1.4),
    theta=st.floats(-1.4, 1.4),
    psi=yaws,
    x=st.floats(-100, 100),
    y=st.floats(-100, 100),
    z=st.floats(-100, 100),
    vx=st.floats(-10, 10),
    vy=st.floats(-10, 10),
    vz=st.floats(-10, 10),
    p=st.floats(-5, 5),
    q=st.floats(-5, 5),
    r=st.floats(-5, 5),
)
def test_telemetry_roundtrip_to_thesis_frames(phi, theta, psi, x, y, z, vx, vy, vz, p, q, r):
    """GIVEN a thesis state sent as PX4 telemetry (NED/FRD) THEN the daemon reconstructs it."""
    q_enu = frames.quat_from_euler_zyx(phi, theta, psi)
    q_ned = frames.q_flu_enu_to_frd_ned(q_enu)
    pos_ned = frames.enu_to_ned((x, y, z))
    vel_ned = frames.enu_to_ned((vx, vy, vz))
    rate_frd = frames.flu_to_frd((p, q, r))
    tx = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    b1 = mavlink2.MAVLink_attitude_quaternion_message(1000, *q_ned, *rate_frd, [0.0] * 4).pack(tx)
    b2 = mavlink2.MAVLink_local_position_ned_message(1000, *pos_ned, *vel_ned).pack(tx)
    codec = C.Codec()
    tel = TelemetryState()
    for m in codec.parse(bytes(b1) + bytes(b2)):
        rec = C.decode(m)
        if isinstance(rec, C.AttitudeFrd):
            assert tel.on_attitude(rec, 0.0)
        elif isinstance(rec, C.PositionNed):
            assert tel.on_position(rec, 0.0)
    s = tel.vehicle_state()
    assert s is not None and s.t_s == pytest.approx(1.0)
    for a, b in zip(s.pos_enu_m, (x, y, z), strict=True):
        assert a == pytest.approx(b, abs=1e-4 * max(1.0, abs(b)))
    for a, b in zip(s.vel_enu_m_s, (vx, vy, vz), strict=True):
        assert a == pytest.approx(b, abs=1e-5 * max(1.0, abs(b)))
    for a, b in zip(s.rate_flu_rad_s, (p, q, r), strict=True):
        assert a == pytest.approx(b, abs=1e-5)
    # same rotation (q and -q are the same attitude)
    dot = abs(sum(a * b for a, b in zip(s.q_flu_to_enu, q_enu, strict=True)))
    assert dot == pytest.approx(1.0, abs=1e-6)


def test_out_of_limit_and_non_finite_commands_are_never_sent(quad_config):
    tm = make_thrust_map(quad_config.airframe)
    # tilt beyond the limit is clamped
    sp, ev = C.setpoint_from_command(
        AttitudeCommand(10.0, (0.5, -0.6, 0.0)), tm.thrust_norm, LIMITS, 0, 0.0, 0.4
    )
    phi, theta, _ = frames.euler_zyx_from_quat(frames.q_frd_ned_to_flu_enu(sp.q_frd_to_ned))
    assert abs(phi) == pytest.approx(TILT) and abs(theta) == pytest.approx(TILT)
    assert any("tilt_clamped" in e for e in ev)
    # thrust above the window is clamped, below zero too
    sp, ev = C.setpoint_from_command(
        AttitudeCommand(500.0, (0.0, 0.0, 0.0)), tm.thrust_norm, LIMITS, 0, 0.0, 0.4
    )
    assert sp.thrust_norm <= 1.0 and any("thrust_clamped" in e for e in ev)
    sp, ev = C.setpoint_from_command(
        AttitudeCommand(-3.0, (0.0, 0.0, 0.0)), tm.thrust_norm, LIMITS, 0, 0.0, 0.4
    )
    assert sp.thrust_norm == 0.0 and ev
    # NaN anywhere, or valid=False: level at hover thrust, current yaw
    for cmd in (
        AttitudeCommand(math.nan, (0.0, 0.0, 0.0)),
        AttitudeCommand(10.0, (math.inf, 0.0, 0.0)),
        AttitudeCommand(10.0, (0.0, 0.0, math.nan)),
        AttitudeCommand(10.0, (0.0, 0.0, 0.0), valid=False),
    ):
        sp, ev = C.setpoint_from_command(cmd, tm.thrust_norm, LIMITS, 0, 1.0, 0.39)
        assert ev == ["invalid_command_replaced_by_level_hover"]
        assert sp.thrust_norm == pytest.approx(0.39)
        phi, theta, psi = frames.euler_zyx_from_quat(frames.q_frd_ned_to_flu_enu(sp.q_frd_to_ned))
        assert abs(phi) < 1e-9 and abs(theta) < 1e-9 and psi == pytest.approx(1.0)
    # the record itself refuses anything unsafe
    with pytest.raises(ValueError):
        C.AttitudeSetpoint(0, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), math.nan)
    with pytest.raises(ValueError):
        C.AttitudeSetpoint(0, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 1.2)
    with pytest.raises(ValueError):
        C.AttitudeSetpoint(0, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.5, type_mask=0)
    with pytest.raises(ValueError):
        C.AttitudeSetpoint(0, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.5, type_mask=0x47)
    with pytest.raises(ValueError):
        C.AttitudeSetpoint(0, (2.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.5)


def test_px4_custom_modes_match_the_notes():
    expected = {
        "MANUAL": 65536,
        "ALTCTL": 131072,
        "POSCTL": 196608,
        "OFFBOARD": 393216,
        "STABILIZED": 458752,
        "AUTO.TAKEOFF": 33816576,
        "AUTO.LOITER": 50593792,
        "AUTO.MISSION": 67371008,
        "AUTO.RTL": 84148224,
        "AUTO.LAND": 100925440,
    }
    for name, cm in expected.items():
        assert C.px4_custom_mode(name) == cm
        assert C.px4_mode_name(cm) == name
    m = C.Codec().set_mode("OFFBOARD")
    assert (m.command, m.param1, m.param2, m.param3) == (176, 1.0, 6.0, 0.0)
    m = C.Codec().set_mode("AUTO.LAND")
    assert (m.param1, m.param2, m.param3) == (1.0, 4.0, 6.0)


def test_heartbeat_is_onboard_controller_from_191():
    codec = C.Codec(245, 191)
    m = _parse_one(codec.encode(codec.heartbeat()))
    assert (m.type, m.get_srcComponent()) == (18, 191)


def test_param_value_bytewise_integers():
    raw = mavlink2.MAVLink_param_value_message(
        b"COM_RC_IN_MODE", 1.401298464324817e-45, 6, 875, 292
    )
    assert C.decode(raw).value == 1.0
    raw = mavlink2.MAVLink_param_value_message(b"MPC_THR_HOVER", 0.5, 9, 875, 580)
    p = C.decode(raw)
    assert p.name == "MPC_THR_HOVER" and p.value == pytest.approx(0.5)


def test_non_finite_telemetry_is_rejected_at_the_decoder():
    lpn = mavlink2.MAVLink_local_position_ned_message(1, math.nan, 0, 0, 0, 0, 0)
    att = mavlink2.MAVLink_attitude_quaternion_message(1, 1, 0, 0, math.inf, 0, 0, 0, [0.0] * 4)
    zero = mavlink2.MAVLink_attitude_quaternion_message(1, 0, 0, 0, 0, 0, 0, 0, [0.0] * 4)
    assert C.decode(lpn) is None and C.decode(att) is None and C.decode(zero) is None


def test_real_px4_log_decodes_consistently():
    """The real PX4 v1.14.3 log: modes, params, telemetry and the client's setpoints decode."""
    from pymavlink import mavutil

    m = mavutil.mavlink_connection(str(REF_TLOG))
    modes, params, n_state, n_odom = set(), {}, 0, 0
    client_sp = None
    while True:
        msg = m.recv_match()
        if msg is None:
            break
        rec = C.decode(msg)
        if isinstance(rec, C.Heartbeat) and rec.sysid == 1:
            assert rec.autopilot == C.MAV_AUTOPILOT_PX4
            modes.add(rec.mode)
        elif isinstance(rec, C.ParamValue):
            params[rec.name] = rec.value
        elif isinstance(rec, (C.PositionNed, C.AttitudeFrd)):
            n_state += 1
        elif isinstance(rec, C.Odometry):
            n_odom += 1
            assert all(math.isfinite(v) for v in rec.pos_ned_m + rec.vel_ned_m_s)
        elif msg.get_type() == "SET_ATTITUDE_TARGET" and client_sp is None:
            client_sp = msg
    assert {"AUTO.LOITER", "OFFBOARD", "POSCTL"} <= modes
    assert params["MPC_THR_HOVER"] == pytest.approx(0.5) and params["COM_OF_LOSS_T"] == 1.0
    assert params["COM_RC_IN_MODE"] == 1.0 and params["NAV_RCL_ACT"] == 2.0
    assert n_state > 3000 and n_odom > 1000
    # The client flew "level, yaw north, thrust 0.65, mask 0x07": our level setpoint with
    # thesis psi = pi/2 (north) is the same message.
    ours = C.level_setpoint(client_sp.time_boot_ms, math.pi / 2, 0.65)
    assert ours.type_mask == client_sp.type_mask == 7
    for a, b in zip(ours.q_frd_to_ned, client_sp.q, strict=True):
        assert a == pytest.approx(b, abs=1e-7)
    assert ours.thrust_norm == pytest.approx(client_sp.thrust, abs=1e-7)
