"""The daemon's telemetry-loss failsafe at its DEFAULT thresholds, in simulated time.

The daemon runs against an in-memory PX4-like vehicle through a fake transport whose
``wait()`` advances an injected monotonic clock, so the 0.3 s (level hover) and 1 s
(LOITER/LAND, stop commanding) thresholds of ``DaemonConfig`` are checked to within one
setpoint period, deterministically and in well under a second of wall time. The same
failsafes over real UDP (with wider margins) are in tests/test_daemon_failsafe.py and
tests/test_e2e_fly.py.
"""

from __future__ import annotations

import io
import math
from dataclasses import replace

import pytest
from conftest import CONFIG
from pymavlink.dialects.v20 import common as mavlink2
from test_daemon import PdPosition

from autopilot import frames
from autopilot.config import load_quad_config
from autopilot.daemon import Daemon, DaemonConfig
from autopilot.link import codec as C
from autopilot.link.offboard import ExitCode
from autopilot.mission import load_mission_text

MISSION = """
version: 1
name: hover_clocked
frame: local_enu
defaults: {climb_speed_m_s: 1.0, land_speed_m_s: 0.5}
items:
  - takeoff: {altitude_m: 1.5}
  - hover: {duration_s: 3.0}
  - land
"""

FRAME_S = 0.01  # 100 Hz telemetry


class SimVehicle:
    """In-memory PX4-like vehicle + transport, driven by the daemon's ``wait()`` calls."""

    def __init__(self, hover: float):
        self.t = 0.0  # the shared monotonic clock [s] (= vehicle clock here)
        self.hover = hover
        self.mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        self.rx = mavlink2.MAVLink(None)  # the daemon side's parser
        self.inbox: list = []
        self.next_frame = FRAME_S
        self.next_hb = 0.0
        self.mode, self.armed, self.alt_m = "AUTO.LOITER", False, 0.0
        self.cut = False
        self.setpoints: list[tuple[float, object]] = []
        self.mode_requests: list[tuple[float, str]] = []

    # ---- the transport interface the daemon uses
    def clock(self) -> float:
        return self.t

    def send(self, msg) -> None:
        t = msg.get_type()
        if t == "SET_ATTITUDE_TARGET":
            self.setpoints.append((self.t, msg))
        elif t == "COMMAND_LONG":
            self._command(msg)
        elif t == "PARAM_REQUEST_READ":
            name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
            vals = {"MPC_THR_HOVER": self.hover, "COM_OF_LOSS_T": 1.0}
            if name in vals:
                self._out(mavlink2.MAVLink_param_value_message(name.encode(), vals[name], 9, 2, 0))

    def wait(self, timeout_s: float) -> bool:
        target = self.t + max(timeout_s, 1e-6)
        while self.next_frame <= target:
            self.t = self.next_frame
            self._frame()
            self.next_frame += FRAME_S
            if self.inbox:
                return True
        self.t = target
        return bool(self.inbox)

    def drain(self) -> list:
        out, self.inbox = self.inbox, []
        return out

    def close(self) -> None:
        pass

    # ---- the vehicle
    def _out(self, msg) -> None:
        if not self.cut:
            self.inbox.extend(self.rx.parse_buffer(msg.pack(self.mav)) or [])

    def _command(self, msg) -> None:
        if msg.command == C.MAV_CMD_DO_SET_MODE:
            main, sub = int(msg.param2), int(msg.param3)
            self.mode = next(n for n, ms in C.PX4_MODES.items() if ms == (main, sub))
            self.mode_requests.append((self.t, self.mode))
        elif msg.command == C.MAV_CMD_COMPONENT_ARM_DISARM:
            self.armed = msg.param1 > 0.5
        elif msg.command == C.MAV_CMD_REQUEST_MESSAGE and int(msg.param1) == 148:
            v = mavlink2.MAVLink_autopilot_version_message(
                0xECFF, 0x010E0300, 0, 0, 0, bytes(8), bytes(8), bytes(8), 0, 0, 0
            )
            self._out(v)
        self._out(mavlink2.MAVLink_command_ack_message(msg.command, 0, 0, 0, 245, 191))

    def _frame(self) -> None:
        if self.armed and self.mode == "OFFBOARD" and self.setpoints:
            # kinematic stand-in: climbs at 1 m/s while the thrust sent is above hover
            if self.setpoints[-1][1].thrust > self.hover + 1e-3:
                self.alt_m = min(1.5, self.alt_m + 1.0 * FRAME_S)
        if self.mode == "AUTO.LAND" and self.armed:
            self.alt_m = max(0.0, self.alt_m - 0.5 * FRAME_S)
            if self.alt_m == 0.0:
                self.armed = False
        ms = int(round(self.t * 1000))
        q = frames.q_flu_enu_to_frd_ned(frames.quat_from_euler_zyx(0.0, 0.0, 0.0))
        self._out(mavlink2.MAVLink_local_position_ned_message(ms, 0, 0, -self.alt_m, 0, 0, 0))
        self._out(mavlink2.MAVLink_attitude_quaternion_message(ms, *q, 0, 0, 0, [0.0] * 4))
        if self.t >= self.next_hb:
            self.next_hb += 1.0
            main, sub = C.PX4_MODES[self.mode]
            base = 1 | (128 if self.armed else 0)
            hb = mavlink2.MAVLink_heartbeat_message(2, 12, base, (main << 16) | (sub << 24), 3, 3)
            self._out(hb)
            landed = 1 if self.alt_m <= 0.0 and not self.armed else 2
            self._out(mavlink2.MAVLink_extended_sys_state_message(0, landed))


def _fly(cut_at_alt_m: float, cut_for_s: float, **cfg):
    quad = load_quad_config(CONFIG / "quad_thesis.yaml")
    v = SimVehicle(quad.airframe.hover_throttle)
    dcfg = replace(DaemonConfig(url="mem:", status_interval_s=1e9), **cfg)
    d = Daemon(
        dcfg,
        quad,
        load_mission_text(MISSION, "m.yaml"),
        PdPosition(quad),
        v,
        "pd",
        status=io.StringIO(),
        monotonic=v.clock,
    )
    marks: dict[str, float] = {}
    orig_wait = v.wait

    def wait(timeout_s: float) -> bool:  # cut the downlink at altitude, restore later
        if "cut" not in marks and d.mission_t0 is not None and v.alt_m >= cut_at_alt_m:
            v.cut, marks["cut"] = True, v.t
            # the hold's thrust: the daemon's hover thrust (MPC_THR_HOVER, then learned in
            # flight by autopilot/thrust.py; nothing updates it while telemetry is silent)
            marks["hover"] = d.thrust.hover_thrust_norm
        if "cut" in marks and v.cut and v.t - marks["cut"] >= cut_for_s:
            v.cut, marks["restore"] = False, v.t
        return orig_wait(timeout_s)

    v.wait = wait  # type: ignore[method-assign]
    res = d.run()
    return res, v, marks, dcfg


def _level_at_hover(msg, hover: float) -> bool:
    axis = frames.quat_rotate(frames.quat_normalize(tuple(msg.q)), (0.0, 0.0, -1.0))
    # float32 fields on the wire
    return math.isclose(axis[2], -1.0, abs_tol=1e-6) and math.isclose(
        msg.thrust, hover, abs_tol=1e-6
    )


@pytest.mark.timeout(30)
def test_stale_over_0p3_s_holds_level_hover_then_resumes():
    """GIVEN telemetry silent for 0.6 s (defaults: hold 0.3 s, abort 1 s) THEN after 0.3 s
    every setpoint is level at hover thrust, the mission resumes, and it lands (exit 0)."""
    res, v, marks, cfg = _fly(cut_at_alt_m=1.2, cut_for_s=0.6)
    assert (cfg.stale_hold_s, cfg.stale_abort_s) == (0.3, 1.0)  # the documented defaults
    assert res.code == ExitCode.OK, res.message
    cut, restore = marks["cut"], marks["restore"]
    period = 1.0 / cfg.rate_hz
    during = [(t, m) for t, m in v.setpoints if cut < t < restore]
    held = [(t, m) for t, m in during if _level_at_hover(m, marks["hover"])]
    assert held, "no level-hover setpoints while telemetry was stale"
    # the hold starts within 2 periods of the 0.3 s threshold, and nothing but the hold
    # is sent from then until telemetry returns
    first_hold = held[0][0]
    assert cut + 0.3 - 1e-9 <= first_hold <= cut + 0.3 + 2 * period
    assert all(_level_at_hover(m, marks["hover"]) for t, m in during if t > first_hold)
    # the stream never dropped while holding (keep-alive at >= 2/3 of the rate)
    gaps = [b[0] - a[0] for a, b in zip(during, during[1:], strict=False)]
    assert max(gaps) <= 1.5 * period + 1e-6
    assert "holding level at hover thrust" in " ".join(res.summary["events"])
    assert "resuming the mission" in " ".join(res.summary["events"])
    assert not v.armed and v.mode == "AUTO.LAND"


@pytest.mark.timeout(30)
@pytest.mark.parametrize("mode", ["AUTO.LOITER", "AUTO.LAND"])
def test_stale_over_1_s_requests_handback_and_stops_commanding(mode):
    """GIVEN telemetry lost for good THEN between 0.3 and 1 s the hold is streamed, and at
    1 s (within one period) the daemon requests ``link_loss_mode`` and sends nothing more."""
    res, v, marks, cfg = _fly(cut_at_alt_m=1.2, cut_for_s=math.inf, link_loss_mode=mode)
    assert res.code == ExitCode.LINK_LOST, res.message
    cut = marks["cut"]
    period = 1.0 / cfg.rate_hz
    req = [(t, m) for t, m in v.mode_requests if t > cut]
    assert req and req[0][1] == mode
    assert cut + 1.0 - 1e-9 <= req[0][0] <= cut + 1.0 + 2 * period
    after = [t for t, _ in v.setpoints if t > req[0][0]]
    assert after == [], "the daemon must stop commanding once it hands the vehicle back"
    held = [m for t, m in v.setpoints if cut + 0.3 + 2 * period < t < req[0][0]]
    assert held and all(_level_at_hover(m, marks["hover"]) for m in held)
