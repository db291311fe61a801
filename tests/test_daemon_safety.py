"""Issue 11's daemon-side failures, each reproduced and checked (simulated time).

The daemon flies an in-memory PX4-like vehicle through a fake transport whose
``wait()`` advances the injected monotonic clock (as in tests/test_daemon_clocked.py),
so every assertion is on the simulated vehicle / monotonic clocks and the whole file
runs in seconds of wall time whatever the load. Over real UDP (address lock, stranger
on the port) see tests/test_daemon_link.py.

failure 1  an exception in the loop (controller, transport) -> hand-over, exit 17 / 7
failure 2  vehicle clock back mid-flight -> LOITER, exit 1; estimator reset vs fault
failure 3  impossible telemetry (1e30 m, |q| = 2) never believed -> LOITER / LAND, exit 14
failure 4  spoofed heartbeats (other address / ids) ignored and counted
failure 6  loop latency (TIMESYNC, vehicle clock) above the limit -> LOITER, exit 15
failure 8  bounded memory: no rows without a log dir; fixed-size latency statistics
failure 9  confirmations counted in vehicle time: a slow lockstep clock is no failure
failure 11 a vehicle that does not follow -> hand-over, exit 16
issue 13   STATUSTEXT reassembled; a refusal names the vehicle's reason
"""

from __future__ import annotations

import io
import json
import math
from collections import deque
from dataclasses import replace

import pytest
from conftest import CONFIG
from pymavlink.dialects.v20 import common as mavlink2
from test_daemon import PdPosition
from test_daemon_clocked import FRAME_S, SimVehicle

from autopilot import frames
from autopilot.config import load_quad_config
from autopilot.daemon import Daemon, DaemonConfig, latency_limit_for
from autopilot.link import codec as C
from autopilot.link.offboard import ExitCode
from autopilot.mission import load_mission_text

MISSION = """
version: 1
name: hover_safety
frame: local_enu
defaults: {climb_speed_m_s: 1.0, land_speed_m_s: 0.5}
items:
  - takeoff: {altitude_m: 1.5}
  - hover: {duration_s: 3.0}
  - land
"""

VEHICLE_ADDR = ("127.0.0.1", 14580)
STRANGER_ADDR = ("127.0.0.1", 40404)


class HostileSim(SimVehicle):
    """SimVehicle with knobs for faults. ``speed`` < 1: the vehicle clock runs slower than
    the monotonic clock (a lockstep SITL on a loaded machine)."""

    def __init__(self, hover: float, speed: float = 1.0):
        super().__init__(hover)
        self.speed = speed
        self.vt = 10.0  # vehicle clock [s] (booted 10 s ago)
        self.addr = VEHICLE_ADDR
        self.delay_s = 0.0  # downlink delay (monotonic) [s]
        self.pending: deque = deque()
        self.clock_offset_s = 0.0
        self.stuck = False  # ignores thrust (held on the ground)
        self.pos_override = None  # callable(vehicle) -> NED position or None
        self.q_scale = 1.0
        self.odometry_reset = None  # (reset_counter, NED offset) once set
        self.timesync = True
        self.refuse = {}  # mode name or "ARM" -> (MAV_RESULT, STATUSTEXT or None)
        self.send_error = None  # exception instance raised by send() while set
        self.on_frame = None  # callable(vehicle) each frame
        self.timesyncs = 0
        self.next_frame = FRAME_S / speed

    # ---- transport
    def send(self, msg) -> None:
        if self.send_error is not None:
            raise self.send_error
        t = msg.get_type()
        if t == "TIMESYNC":
            self.timesyncs += 1
            if self.timesync and msg.tc1 == 0:
                now_ns = int(round((self.vt + self.clock_offset_s) * 1e9))
                self._out(mavlink2.MAVLink_timesync_message(now_ns, msg.ts1))
            return
        super().send(msg)

    def wait(self, timeout_s: float) -> bool:
        target = self.t + max(timeout_s, 1e-6)
        while self.next_frame <= target:
            self.t = self.next_frame
            self.vt += FRAME_S
            self._frame()
            self._deliver()
            self.next_frame += FRAME_S / self.speed
            if self.inbox:
                return True
        self.t = target
        self._deliver()
        return bool(self.inbox)

    def _deliver(self) -> None:
        while self.pending and self.pending[0][0] <= self.t:
            self.inbox.extend(self.pending.popleft()[1])

    def _out(self, msg, addr=None, mav=None) -> None:
        if self.cut:
            return
        ms = self.rx.parse_buffer(msg.pack(mav or self.mav)) or []
        for m in ms:
            m._src_addr = addr or self.addr
        if self.delay_s > 0.0:
            self.pending.append((self.t + self.delay_s, ms))
        else:
            self.inbox.extend(ms)

    def statustext(self, severity: int, text: str, text_id: int = 0) -> None:
        chunks = [text[i : i + 50] for i in range(0, len(text), 50)] or [""]
        for seq, chunk in enumerate(chunks):
            self._out(
                mavlink2.MAVLink_statustext_message(
                    severity, chunk.encode(), text_id if len(chunks) > 1 else 0, seq
                )
            )

    def _command(self, msg) -> None:
        if msg.command == C.MAV_CMD_DO_SET_MODE:
            main, sub = int(msg.param2), int(msg.param3)
            mode = next(n for n, ms in C.PX4_MODES.items() if ms == (main, sub))
            if mode in self.refuse:
                self.mode_requests.append((self.t, mode + " (refused)"))
                result, text = self.refuse[mode]
                if text:
                    self.statustext(4, text, 7)
                self._out(mavlink2.MAVLink_command_ack_message(msg.command, result, 0, 0, 245, 191))
                return
        if msg.command == C.MAV_CMD_COMPONENT_ARM_DISARM and msg.param1 > 0.5:
            if "ARM" in self.refuse:
                result, text = self.refuse["ARM"]
                if text:
                    self.statustext(4, text, 9)
                self._out(mavlink2.MAVLink_command_ack_message(msg.command, result, 0, 0, 245, 191))
                return
        super()._command(msg)

    # ---- the vehicle
    def _frame(self) -> None:
        if self.on_frame is not None:
            self.on_frame(self)
        if self.armed and self.mode == "OFFBOARD" and self.setpoints and not self.stuck:
            thrust = self.setpoints[-1][1].thrust
            if thrust > self.hover + 1e-3:
                self.alt_m = min(1.5, self.alt_m + 1.0 * FRAME_S)
            elif thrust < self.hover - 1e-3:
                self.alt_m = max(0.0, self.alt_m - 1.0 * FRAME_S)
        if self.mode == "AUTO.LAND" and self.armed:
            self.alt_m = max(0.0, self.alt_m - 0.5 * FRAME_S)
            if self.alt_m == 0.0:
                self.armed = False
        ms = int(round((self.vt + self.clock_offset_s) * 1000))
        q = frames.q_flu_enu_to_frd_ned(frames.quat_from_euler_zyx(0.0, 0.0, 0.0))
        q = tuple(c * self.q_scale for c in q)
        pos = (0.0, 0.0, -self.alt_m)
        if self.pos_override is not None:
            pos = self.pos_override(self) or pos
        if self.odometry_reset is not None:
            counter, off = self.odometry_reset
            p = tuple(pos[i] + off[i] for i in range(3))
            self._out(
                mavlink2.MAVLink_odometry_message(
                    ms * 1000, 1, 12, *p, list(q), 0, 0, 0, 0, 0, 0, [math.nan] * 21,
                    [math.nan] * 21, counter, 0, 100,
                )
            )  # fmt: skip
        else:
            self._out(mavlink2.MAVLink_local_position_ned_message(ms, *pos, 0, 0, 0))
            self._out(mavlink2.MAVLink_attitude_quaternion_message(ms, *q, 0, 0, 0, [0.0] * 4))
        if self.vt >= self.next_hb:
            self.next_hb += 1.0
            main, sub = C.PX4_MODES[self.mode]
            base = 1 | (128 if self.armed else 0)
            hb = mavlink2.MAVLink_heartbeat_message(2, 12, base, (main << 16) | (sub << 24), 3, 3)
            self._out(hb)
            landed = 1 if self.alt_m <= 0.0 and not self.armed else 2
            self._out(mavlink2.MAVLink_extended_sys_state_message(0, landed))


QUAD = load_quad_config(CONFIG / "quad_thesis.yaml")


def fly(vehicle_setup=None, position=None, log_dir=None, speed: float = 1.0, **cfg):
    """One flight against a HostileSim; returns (result, vehicle, daemon)."""
    v = HostileSim(QUAD.airframe.hover_throttle, speed)
    if vehicle_setup is not None:
        vehicle_setup(v)
    dcfg = replace(DaemonConfig(url="mem:", status_interval_s=1e9), **cfg)
    d = Daemon(
        dcfg,
        QUAD,
        load_mission_text(MISSION, "m.yaml"),
        position or PdPosition(QUAD),
        v,
        "pd",
        log_dir=log_dir,
        status=io.StringIO(),
        monotonic=v.clock,
    )
    res = d.run()
    return res, v, d


def in_mission(v: HostileSim, d_holder: list) -> bool:
    return bool(d_holder) and d_holder[0].mission_t0 is not None


def requested(v: HostileSim) -> list[str]:
    return [m for _, m in v.mode_requests]


def level_hover(msg, hover: float) -> bool:
    axis = frames.quat_rotate(frames.quat_normalize(tuple(msg.q)), (0.0, 0.0, -1.0))
    return math.isclose(axis[2], -1.0, abs_tol=1e-6) and math.isclose(
        msg.thrust, hover, abs_tol=1e-6
    )


def when_flying(alt_m: float, action):
    """A frame hook that runs ``action(v)`` once, the first frame at ``alt_m`` armed."""
    done = []

    def hook(v):
        if not done and v.armed and v.alt_m >= alt_m:
            done.append(v.t)
            action(v)

    hook.done = done
    return hook


def after_arming(seconds: float, action):
    """A frame hook that runs ``action(v)`` once, ``seconds`` of vehicle time after arming."""
    done: list = []
    armed_at: list = []

    def hook(v):
        if v.armed and not armed_at:
            armed_at.append(v.vt)
        if armed_at and not done and v.vt - armed_at[0] >= seconds:
            done.append(v.t)
            action(v)

    hook.done = done
    return hook


# ============================================================================ baseline
def test_clean_flight_measures_latency_and_lands():
    res, v, d = fly()
    assert res.code == ExitCode.OK, res.message
    g = res.summary["latency_guard"]
    assert g["measured"] > 10 and g["p99_ms"] is not None
    # lockstep-like in-memory vehicle: the answer reaches it within one frame
    assert g["p99_ms"] <= FRAME_S * 1e3 + 1e-6
    assert g["limit_ms"] == pytest.approx(latency_limit_for(QUAD) * 1e3)
    assert res.summary["tracking"]["max_error_m"] < 1.0
    assert not v.armed and v.mode == "AUTO.LAND"


# ============================================================================ failure 1
class RaisingPosition(PdPosition):
    def __init__(self, quad, after: int, exc: Exception):
        super().__init__(quad)
        self.after, self.exc = after, exc

    def update(self, t_s, state, ref):
        if self.n >= self.after:
            raise self.exc
        return super().update(t_s, state, ref)


def test_controller_exception_hands_over_to_loiter_and_closes_logs(tmp_path):
    """Failure 1: a controller that raises mid-flight: AUTO.LOITER requested at once,
    level hover meanwhile, exit 17 (INTERNAL_ERROR) naming the error, logs written."""
    pos = RaisingPosition(QUAD, after=150, exc=ZeroDivisionError("boom"))
    res, v, d = fly(position=pos, log_dir=tmp_path / "log")
    assert res.code == ExitCode.INTERNAL_ERROR, res.message
    assert "ZeroDivisionError: boom" in res.message and "handed to AUTO.LOITER" in res.message
    assert requested(v)[-1] == "AUTO.LOITER" and v.mode == "AUTO.LOITER" and v.armed
    t_req = [t for t, m in v.mode_requests if m == "AUTO.LOITER"][0]
    after = [m for t, m in v.setpoints if t >= t_req]
    # the hold's thrust is the daemon's hover thrust (MPC_THR_HOVER, learned in flight by
    # autopilot/thrust.py and frozen once the loop stops running the controller)
    assert after and all(level_hover(m, d.thrust.hover_thrust_norm) for m in after)
    summary = json.loads((tmp_path / "log" / "summary.json").read_text())
    assert summary["exit_code"] == 17 and summary["link"]["exceptions"] == 1
    assert "ZeroDivisionError" in (tmp_path / "log" / "events.txt").read_text()
    assert (tmp_path / "log" / "flight.npz").exists()


def test_controller_exception_loiter_refused_then_land():
    pos = RaisingPosition(QUAD, after=150, exc=RuntimeError("bad state"))
    res, v, d = fly(
        vehicle_setup=lambda v: v.refuse.update({"AUTO.LOITER": (2, None)}), position=pos
    )
    assert res.code == ExitCode.INTERNAL_ERROR, res.message
    assert requested(v)[-2:] == ["AUTO.LOITER (refused)", "AUTO.LAND"]
    assert v.mode == "AUTO.LAND"


def test_transport_send_failing_hands_over_and_returns():
    """Failure 1 (transport): sends raise (serial unplugged) -> the run still returns,
    exit 7 naming the error, no traceback escapes."""

    def setup(v):
        v.on_frame = when_flying(1.0, lambda v: setattr(v, "send_error", OSError(5, "EIO")))

    res, v, d = fly(vehicle_setup=setup)
    assert res.code == ExitCode.LINK_LOST, res.message
    assert "link send failing" in res.message and "EIO" in res.message
    assert res.summary["link"]["send_failures"] > 0


def test_exception_in_receive_path_hands_over():
    """Failure 1: an exception escaping our own code (here the transport's drain)."""

    def setup(v):
        orig = v.drain

        def drain():
            if v.armed and v.alt_m >= 1.0 and not getattr(v, "_raised", False):
                v._raised = True
                raise ValueError("corrupt buffer")
            return orig()

        v.drain = drain

    res, v, d = fly(vehicle_setup=setup)
    assert res.code == ExitCode.INTERNAL_ERROR, res.message
    assert "ValueError: corrupt buffer" in res.message
    assert v.mode == "AUTO.LOITER"


# ============================================================================ failure 2
def test_vehicle_clock_back_mid_flight_is_a_failsafe():
    """Failure 2: 2 s back, 3.5 s into the mission (hovering at 1.5 m; the jump stays after
    the mission start, so no 'before the start' check can catch it): LOITER, exit 1; the
    mission reference never restarts (every setpoint after the jump is the level hover)
    and the vehicle does not sink."""

    def jump(v):
        v.clock_offset_s, v.alt_at_jump = -2.0, v.alt_m

    hook = after_arming(3.5, jump)
    res, v, d = fly(vehicle_setup=lambda v: setattr(v, "on_frame", hook))
    assert res.code == ExitCode.FLIGHT_ABORTED, res.message
    assert "clock went back 1.99 s" in res.message
    assert requested(v)[-1] == "AUTO.LOITER" and v.mode == "AUTO.LOITER"
    t_jump = hook.done[0]
    after = [m for t, m in v.setpoints if t > t_jump + 2 * FRAME_S]
    # the hold's thrust is the daemon's hover thrust (MPC_THR_HOVER, learned in flight by
    # autopilot/thrust.py and frozen once the loop stops running the controller)
    assert after and all(level_hover(m, d.thrust.hover_thrust_norm) for m in after)
    assert v.alt_at_jump > 1.0 and v.alt_m >= v.alt_at_jump - 0.05  # no sinking


def test_vehicle_clock_leap_forward_mid_flight_is_a_failsafe():
    hook = when_flying(1.2, lambda v: setattr(v, "clock_offset_s", 30.0))
    res, v, d = fly(vehicle_setup=lambda v: setattr(v, "on_frame", hook))
    assert res.code == ExitCode.FLIGHT_ABORTED, res.message
    assert "leapt" in res.message


def test_clock_back_before_the_flight_only_reanchors():
    def hook(v):
        if not v.armed and v.vt >= 10.5 and v.clock_offset_s == 0.0:
            v.clock_offset_s = -0.4 - 1.0  # 1.4 s back during the pre-stream

    res, v, d = fly(vehicle_setup=lambda v: setattr(v, "on_frame", hook))
    assert res.code == ExitCode.OK, res.message
    assert any("before the flight" in e for e in res.summary["events"])


def _odometry(v):
    v.odometry_reset = (0, (0.0, 0.0, 0.0))


def test_estimator_reset_counter_tells_a_reset_from_a_fault():
    """A 15 m jump that ODOMETRY's reset_counter announces is accepted at once (the flight
    goes on); the same jump unannounced is more than 20 m/s allows in the 0.5 s before
    the abort, so it is rejected every time and ends in exit 14."""

    def setup(counter):
        def s(v):
            _odometry(v)
            v.on_frame = when_flying(
                1.2, lambda v: setattr(v, "odometry_reset", (counter, (15.0, 0.0, 0.0)))
            )

        return s

    # the in-memory vehicle cannot fly back to x = 0: no tracking check in this test
    res, v, d = fly(vehicle_setup=setup(1), tracking_time_s=1e3)
    assert res.code == ExitCode.OK, res.message
    assert res.summary["link"]["estimator_resets"] == 1
    assert res.summary["link"]["telemetry_rejected"] == 0
    res, v, d = fly(vehicle_setup=setup(0), tracking_time_s=1e3)
    assert res.code == ExitCode.TELEMETRY_IMPLAUSIBLE, res.message
    assert "position jump" in " ".join(res.summary["events"])


# ============================================================================ failure 3
def test_1e30_positions_are_never_believed():
    """Failure 3: 1e30 m positions from 1.2 m on: rejected every time (no re-anchoring),
    LOITER after 0.5 s, exit 14; no fence message ever quotes 1e30."""

    def setup(v):
        v.on_frame = when_flying(1.2, lambda v: setattr(v, "pos_override", lambda v: (1e30, 0, 0)))

    res, v, d = fly(vehicle_setup=setup)
    assert res.code == ExitCode.TELEMETRY_IMPLAUSIBLE, res.message
    assert requested(v)[-1] == "AUTO.LOITER"
    assert "e+30" not in res.message and "geofence" not in " ".join(res.summary["events"])
    assert res.summary["link"]["telemetry_rejected"] >= 40
    t0 = v.on_frame.done[0]
    t_req = [t for t, m in v.mode_requests if m == "AUTO.LOITER"][0]
    assert 0.5 <= t_req - t0 <= 0.5 + 3 * FRAME_S


def test_short_burst_of_garbage_is_flown_through():
    def burst(v):
        if v.armed and v.alt_m >= 1.2 and v.t - getattr(v, "t_burst", v.t) < 0.2:
            v.t_burst = getattr(v, "t_burst", v.t)
            return (1e30, 0.0, 0.0)
        return None

    res, v, d = fly(vehicle_setup=lambda v: setattr(v, "pos_override", burst))
    assert res.code == ExitCode.OK, res.message
    assert res.summary["link"]["telemetry_rejected"] >= 15


@pytest.mark.parametrize("scale", [2.0, 1.002, 0.0])
def test_non_unit_quaternion_is_rejected_not_normalised(scale):
    """|q| = 2 (and 1.002, and 0) from 1.2 m on: never used, LOITER, exit 14."""
    hook = when_flying(1.2, lambda v: setattr(v, "q_scale", scale))
    res, v, d = fly(vehicle_setup=lambda v: setattr(v, "on_frame", hook))
    assert res.code == ExitCode.TELEMETRY_IMPLAUSIBLE, res.message
    ev = " ".join(res.summary["events"])
    assert ("quaternion norm" in ev) or ("zero quaternion" in ev)


def test_quaternion_within_tolerance_is_accepted():
    res, v, d = fly(vehicle_setup=lambda v: setattr(v, "q_scale", 1.0005))
    assert res.code == ExitCode.OK, res.message


def test_impossible_values_loiter_refused_then_land():
    def setup(v):
        v.refuse["AUTO.LOITER"] = (4, None)  # FAILED
        v.on_frame = when_flying(1.2, lambda v: setattr(v, "q_scale", 2.0))

    res, v, d = fly(vehicle_setup=setup)
    assert res.code == ExitCode.TELEMETRY_IMPLAUSIBLE, res.message
    assert requested(v)[-2:] == ["AUTO.LOITER (refused)", "AUTO.LAND"]


# ============================================================================ failure 4
def test_spoofed_heartbeats_are_ignored_and_counted():
    """Failure 4: a POSCTL heartbeat from another address, and one from the vehicle's
    address with another component id, mid-flight: both ignored, the flight completes."""

    def spoof(v):
        main, sub = C.PX4_MODES["POSCTL"]
        hb = mavlink2.MAVLink_heartbeat_message(2, 12, 129, (main << 16) | (sub << 24), 4, 3)
        v._out(hb, addr=STRANGER_ADDR)
        other = mavlink2.MAVLink(None, srcSystem=1, srcComponent=2)
        v._out(hb, mav=other)
        v._out(mavlink2.MAVLink_local_position_ned_message(0, 1e3, 0, 0, 0, 0, 0), STRANGER_ADDR)

    res, v, d = fly(vehicle_setup=lambda v: setattr(v, "on_frame", when_flying(1.2, spoof)))
    assert res.code == ExitCode.OK, res.message
    link = res.summary["link"]
    assert link["dropped_foreign_address"] == 2 and link["dropped_other_ids"] == 1
    assert any("link locked to system 1 component 1" in e for e in res.summary["events"])


def test_foreign_setpoint_through_the_vehicle_is_still_a_conflict():
    """The lock must not hide a second controller talking to our vehicle through it."""

    def other_ctrl(v):
        other = mavlink2.MAVLink(None, srcSystem=77, srcComponent=191)
        m = mavlink2.MAVLink_set_attitude_target_message(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.5)
        v._out(m, mav=other)

    res, v, d = fly(vehicle_setup=lambda v: setattr(v, "on_frame", when_flying(1.2, other_ctrl)))
    assert res.code == ExitCode.CONFLICT, res.message


# ============================================================================ failure 6
def test_latency_guard_hands_over_when_the_downlink_is_delayed():
    """Failure 6: 200 ms downlink delay from 1.2 m: the TIMESYNC loop latency (vehicle
    clock) exceeds the 69.5 ms limit for a whole window: LOITER, exit 15."""
    hook = when_flying(1.2, lambda v: setattr(v, "delay_s", 0.2))
    res, v, d = fly(vehicle_setup=lambda v: setattr(v, "on_frame", hook))
    assert res.code == ExitCode.LATENCY, res.message
    assert "loop latency" in res.message and "limit 70 ms" in res.message
    g = res.summary["latency_guard"]
    assert g["max_ms"] >= 200.0
    t_req = [t for t, m in v.mode_requests if m == "AUTO.LOITER"][0]
    assert t_req - hook.done[0] < 1.5  # window of 5 probes at 10 Hz after the delay shows


def test_latency_guard_before_arming_refuses_to_fly():
    res, v, d = fly(vehicle_setup=lambda v: setattr(v, "delay_s", 0.2))
    assert res.code == ExitCode.LATENCY, res.message
    assert not v.armed and requested(v) in ([], ["OFFBOARD"])


def test_latency_limit_derivation():
    """3/4 of the smallest delay margin of the Table 4.2 position axes (z: 92.7 ms)."""
    from autopilot.supervisor import delay_margin_s

    assert delay_margin_s(1.3, 14.8) == pytest.approx(0.0927, abs=5e-4)
    assert latency_limit_for(QUAD) == pytest.approx(0.75 * delay_margin_s(1.3, 14.8))


def test_no_timesync_answer_is_reported_not_guessed():
    res, v, d = fly(vehicle_setup=lambda v: setattr(v, "timesync", False))
    assert res.code == ExitCode.OK, res.message
    g = res.summary["latency_guard"]
    assert g["measured"] == 0 and "not measured" in g["note"]


# ============================================================================ failure 8
def test_no_rows_are_kept_without_a_log_dir_and_statistics_are_fixed_size():
    res, v, d = fly()
    assert res.code == ExitCode.OK
    assert d.flog.log_dir is None and d.flog.n_rows > 300
    assert d.flog._buf.shape[0] == d.flog.max_rows  # preallocated, fixed
    assert d.compute_hist.bins.size == d.loop_hist.bins.size  # fixed-size histograms
    assert d.latencies_s.maxlen is not None and d.send_times_s.maxlen is not None


def test_flight_log_streams_rows_and_decimates_in_memory(tmp_path):
    from autopilot.flightlog import FlightLog

    log = FlightLog(tmp_path, max_rows=64)
    for i in range(1000):
        log.append({"t_s": i * 0.01, "t_mission_s": i * 0.01, "alpha_x": float(i)})
    assert log._n_buf <= 64 and log.decimation == 16
    assert log.arrays()["t_s"].size <= 64
    log.close()
    import numpy as np

    data = np.load(tmp_path / "flight.npz")
    assert data["t_s"].size == 1000 and data["alpha_x"][-1] == 999.0
    assert (tmp_path / "flight.csv").read_text().count("\n") == 1001
    assert not (tmp_path / "flight.rows").exists()


def test_streaming_histogram_quantiles_are_honest():
    import random

    from autopilot.flightlog import StreamingHistogram

    rng = random.Random(1)
    xs = [rng.lognormvariate(-7.0, 1.0) for _ in range(20000)]
    h = StreamingHistogram()
    for x in xs:
        h.add(x)
    h.add(math.nan)
    s = sorted(xs)
    for q in (0.5, 0.99):
        exact = s[int(q * (len(s) - 1))]
        assert h.quantile(q) == pytest.approx(exact, rel=0.011)
    assert h.count == 20000 and h.max == max(xs) and StreamingHistogram().quantile(0.5) is None


# ============================================================================ failure 9
def test_slow_vehicle_clock_is_not_a_confirmation_failure():
    """Failure 9: the vehicle clock runs at 0.2x the wall clock (a loaded lockstep SITL):
    its 1 Hz heartbeat comes every 5 s of wall time, longer than the 3 s confirmation
    limit; counted on the vehicle clock the hand-over and the flight succeed."""
    res, v, d = fly(speed=0.2, stale_hold_s=0.5, stale_abort_s=2.0)
    assert res.code == ExitCode.OK, res.message
    assert "never confirmed" not in " ".join(res.summary["events"])
    assert res.summary["wall_time_s"] > 5 * res.summary["sim_time_s"] * 0.9


def test_wall_clock_cap_still_ends_a_wait_for_a_frozen_vehicle():
    """A vehicle whose heartbeat never confirms OFFBOARD: refused after the cap."""

    def setup(v):
        orig = v._command

        def command(msg):  # ACK OFFBOARD but never switch
            if msg.command == C.MAV_CMD_DO_SET_MODE and int(msg.param2) == 6:
                v._out(mavlink2.MAVLink_command_ack_message(msg.command, 0, 0, 0, 245, 191))
                return
            orig(msg)

        v._command = command

    res, v, d = fly(vehicle_setup=setup)
    assert res.code == ExitCode.OFFBOARD_REFUSED, res.message
    assert "never confirmed" in res.message and "vehicle time" in res.message


# ============================================================================ failure 11
def test_vehicle_that_does_not_follow_is_handed_back():
    """Failure 11: the vehicle stays on the ground while the reference climbs: after
    3 s (vehicle time) of error above 1 m without progress: LAND (below 0.5 m), exit 16."""
    res, v, d = fly(vehicle_setup=lambda v: setattr(v, "stuck", True))
    assert res.code == ExitCode.NOT_FOLLOWING, res.message
    assert "not following" in res.message
    assert requested(v)[-1] == "AUTO.LAND" and not v.armed
    assert res.summary["tracking"]["max_error_m"] > 1.0


# ============================================================================ issue 13
def test_arm_refusal_names_the_vehicles_reason():
    text = "Arming denied: Preflight Fail: Accel #0 uncalibrated, please calibrate first"
    assert len(text) > 50  # sent in two chunks
    res, v, d = fly(vehicle_setup=lambda v: v.refuse.update({"ARM": (2, text)}))
    assert res.code == ExitCode.ARM_REFUSED, res.message
    assert f'vehicle said: "{text}"' in res.message
    assert res.summary["vehicle_messages"][-1]["text"] == text
    assert res.summary["vehicle_messages"][-1]["severity"] == 4
    assert any(f"vehicle [WARNING]: {text}" in e for e in res.summary["events"])


def test_statustext_assembler_bounds_and_order():
    A = C.StatusTextAssembler(max_pending=2)

    def ch(text, tid, seq, last):
        return C.StatusTextChunk(1, 1, 6, text, tid, seq, last)

    assert A.add(ch("hello", 0, 0, True)) == (6, "hello")
    assert A.add(ch("a" * 50, 3, 0, False)) is None
    assert A.add(ch("b", 3, 1, True)) == (6, "a" * 50 + "b")
    assert A.add(ch("x" * 50, 4, 1, False)) is None  # start lost: dropped
    assert A.add(ch("c" * 50, 5, 0, False)) is None
    assert A.add(ch("d", 5, 2, True)) is None  # chunk 1 lost: dropped
    for tid in range(10, 20):
        A.add(ch("e" * 50, tid, 0, False))
    assert len(A._pending) <= 2


def test_a_full_disk_or_closed_console_never_stops_the_hand_over(tmp_path):
    """Writes that fail (disk full) and a console that is gone: the flight still lands and
    the failure is reported, never raised into the loop."""

    class DeadConsole(io.StringIO):
        def write(self, s):
            raise BrokenPipeError(32, "Broken pipe")

    v = HostileSim(QUAD.airframe.hover_throttle)
    d = Daemon(
        replace(DaemonConfig(url="mem:", status_interval_s=0.1)),
        QUAD,
        load_mission_text(MISSION, "m.yaml"),
        PdPosition(QUAD),
        v,
        "pd",
        log_dir=tmp_path / "log",
        status=DeadConsole(),
        monotonic=v.clock,
    )
    orig = d.flog.append

    def append(row):
        if d.flog.n_rows == 100 and d.flog._rows is not None:
            d.flog._rows.close()  # the next write fails with ValueError / OSError
            d.flog._rows = _Failing()
        orig(row)

    class _Failing:
        def write(self, b):
            raise OSError(28, "No space left on device")

        def close(self):
            pass

    d.flog.append = append
    res = d.run()
    assert res.code == ExitCode.OK, res.message
    assert "No space left" in res.summary["link"]["log_write_error"]
    assert (tmp_path / "log" / "summary.json").exists()


def test_exception_while_landing_keeps_the_landing():
    """An exception after the hand-over to AUTO.LAND does not turn it into a LOITER; the
    flight lands, and the exit code still says that our code failed (17)."""

    def setup(v):
        orig = v.drain

        def drain():
            if v.mode == "AUTO.LAND" and v.armed and not getattr(v, "_raised", False):
                v._raised = True
                raise RuntimeError("late fault")
            return orig()

        v.drain = drain

    res, v, d = fly(vehicle_setup=setup)
    assert res.code == ExitCode.INTERNAL_ERROR, res.message
    assert res.message.startswith("landed and disarmed, but an internal error occurred")
    assert "AUTO.LOITER" not in requested(v) and not v.armed
    assert res.summary["link"]["exceptions"] == 1
