"""The offboard daemon: one composition loop, top to bottom.

    telemetry -> state -> reference -> controller -> setpoint -> link

:class:`Daemon` owns the clocks, the failsafes and the logs; everything it composes is
pure: the codec and hand-over state machine (:mod:`autopilot.link`), the telemetry
gates, the mission reference, the controller's position loop and the thrust map. The
only socket code is :class:`autopilot.link.transport.Transport`.

Two clocks
    * the vehicle's telemetry clock (``time_boot_ms``): the controller and the mission
      run in it, and each setpoint echoes the time of the telemetry it answers, so a
      lockstep SITL runs the loop as fast as both sides compute;
    * the local monotonic clock: link timeouts, staleness and the heartbeat.

Failsafes (each tested in ``tests/test_daemon*.py``)
    * telemetry older than ``stale_hold_s`` (0.3 s): level attitude at hover thrust;
      older than ``stale_abort_s`` (1 s): request ``link_loss_mode`` and stop commanding;
    * a setpoint is never sent unless finite and within limits (clamped / replaced; logged);
    * leaving the mission's geofence: AUTO.LAND;
    * SIGINT / SIGTERM: AUTO.LOITER (AUTO.LAND below 0.5 m), then exit;
    * another component sending setpoints to our vehicle: refuse to start / stop.
"""

from __future__ import annotations

import math
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, TextIO

from autopilot.config import QuadConfig
from autopilot.control.base import PositionController
from autopilot.flightlog import FlightLog, step_metrics, write_summary
from autopilot.link import codec as C
from autopilot.link import offboard as O
from autopilot.link.telemetry import FrameTrigger, TelemetryGates, TelemetryState
from autopilot.mission import Mission, MissionReference
from autopilot.mission.schema import Land, Rtl
from autopilot.thrust import AdaptiveThrustMap, make_adaptive_thrust_map
from autopilot.types import AttitudeCommand, Reference, VehicleState

LAND_BELOW_M = 0.5


@dataclass(frozen=True, slots=True)
class DaemonConfig:
    """Run-time settings of one flight (CLI flags map onto these).

    Attributes
    ----------
    url : str
        pymavlink URL of the vehicle link.
    sysid : int
        Vehicle system id to accept.
    own_sysid : int
        Our system id (component is always 191).
    rate_hz : float
        Setpoint rate [Hz], >= 20.
    hover_thrust_norm : float | None
        Configured hover throttle; None = MPC_THR_HOVER from the vehicle, else the model.
    use_vehicle_hover : bool
        Use MPC_THR_HOVER when the vehicle reports it (ignored if hover_thrust_norm set).
    idle_thrust_norm : float
        Thrust of the pre-stream setpoints (vehicle disarmed on the ground).
    stale_hold_s, stale_abort_s : float
        Telemetry-age failsafe thresholds [s] (monotonic).
    link_loss_mode : str
        "AUTO.LOITER" or "AUTO.LAND": what to request when telemetry is lost.
    body_rate_feedforward : bool
        Send roll/pitch body-rate feed-forward (type_mask 0x04) instead of 0x07.
    fence_radius_m, fence_max_alt_m : float
        Geofence used when the mission has none [m].
    fence_margin_m : float
        Tolerance [m] beyond the fence before it counts as an exit.
    status_interval_s : float
        Live status line period [s].
    handover : O.HandoverConfig
        Hand-over timeouts / retries.
    gates : TelemetryGates
        Telemetry plausibility gates.
    """

    url: str = "udpin:127.0.0.1:14540"
    sysid: int = 1
    own_sysid: int = 245
    rate_hz: float = 100.0
    hover_thrust_norm: float | None = None
    use_vehicle_hover: bool = True
    idle_thrust_norm: float = 0.0
    stale_hold_s: float = 0.3
    stale_abort_s: float = 1.0
    link_loss_mode: str = "AUTO.LOITER"
    body_rate_feedforward: bool = False
    fence_radius_m: float = 50.0
    fence_max_alt_m: float = 30.0
    fence_margin_m: float = 0.5
    status_interval_s: float = 0.5
    handover: O.HandoverConfig = field(default_factory=O.HandoverConfig)
    gates: TelemetryGates = field(default_factory=TelemetryGates)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and 20.0 <= self.rate_hz <= 1000.0):
            raise ValueError(f"rate {self.rate_hz} Hz: expected 20 to 1000 Hz")
        if self.link_loss_mode not in ("AUTO.LOITER", "AUTO.LAND"):
            raise ValueError("link_loss_mode must be AUTO.LOITER or AUTO.LAND")
        if not 0.0 < self.stale_hold_s < self.stale_abort_s:
            raise ValueError("expected 0 < stale_hold_s < stale_abort_s")


@dataclass(frozen=True, slots=True)
class FlightResult:
    """How a flight ended: exit code, message and the summary written to summary.json."""

    code: O.ExitCode
    message: str
    summary: dict[str, Any]


def offboard_quad_config(quad: QuadConfig, attitude_reference: str = "filtered") -> QuadConfig:
    """The airframe/gains config for a controller that feeds PX4's attitude loop.

    The position loop's attitude-reference shaping exists for the in-process attitude SMC,
    which needs smooth phi_d, theta_d derivatives (eq. 3.10-3.11). Over MAVLink PX4 runs
    its own attitude loop, so by default the daemon sends eq. 3.19's angles as they are
    (``"filtered"``: angles unfiltered, limited to the tilt limit; only the feed-forward
    derivatives are filtered). The ``"second_order"`` reference filter would put about
    2/omega_n (~170 ms) of lag in front of PX4's loop; on the thesis step this lag drives
    x/y into a limit cycle (docs/daemon.md).
    """
    if attitude_reference not in ("filtered", "second_order"):
        raise ValueError("attitude_reference must be 'filtered' or 'second_order'")
    ar = replace(quad.attitude_reference, method=attitude_reference)
    return replace(quad, attitude_reference=ar)


def mission_end(ref: MissionReference, mission: Mission) -> tuple[float, str]:
    """(mission time [s] at which to hand back, PX4 mode to hand back to).

    A mission whose last item is ``land``/``rtl`` hands over to AUTO.LAND when that
    descent starts (PX4's land detector finishes the landing); any other mission ends
    at its last segment and hands over to AUTO.LOITER (hold where it is).
    """
    segs = ref.segments
    last = len(mission.items) - 1
    if isinstance(mission.items[-1], Land):
        t = min(s.t0_s for s in segs if s.item_index == last)
        return t, "AUTO.LAND"
    if isinstance(mission.items[-1], Rtl):
        descent = [s for s in segs if s.item_index == last]
        return (descent[-1].t0_s if descent else segs[-1].t1_s), "AUTO.LAND"
    return segs[-1].t1_s, "AUTO.LOITER"


class Daemon:
    """One flight of one mission. Build it, then call :meth:`run` (returns FlightResult).

    Parameters
    ----------
    cfg : DaemonConfig
    quad : QuadConfig
        Airframe, limits (tilt, thrust), motor model.
    mission : Mission
    position : PositionController
        The position loop (``make_controller(name, quad).position``).
    transport : object
        :class:`autopilot.link.transport.Transport` or anything with ``send(msg)``,
        ``wait(timeout_s)``, ``drain()`` and ``close()``.
    controller_name : str
        For the logs.
    log_dir : Path | None
        Where flight.npz / flight.csv / summary.json go (the tlog is the transport's).
    status : TextIO
        Where the live status line goes (stderr).
    monotonic, wall : callables
        Clocks (injected for tests).
    """

    def __init__(
        self,
        cfg: DaemonConfig,
        quad: QuadConfig,
        mission: Mission,
        position: PositionController,
        transport: Any,
        controller_name: str = "?",
        log_dir: Path | None = None,
        status: TextIO | None = None,
        monotonic: Callable[[], float] = time.monotonic,
    ):
        self.cfg = cfg
        self.quad = quad
        self.mission = mission
        self.position = position
        self.link = transport
        self.controller_name = controller_name
        self.log_dir = log_dir
        self.status_out = status if status is not None else sys.stderr
        self.mono = monotonic
        self.codec = C.Codec(cfg.own_sysid, C.OFFBOARD_COMPONENT_ID, cfg.sysid, 1)
        self.sm = O.Handover(replace(cfg.handover, sysid=cfg.sysid))
        self.ref = MissionReference(mission)
        self.t_end_s, self.sm.end_mode = mission_end(self.ref, mission)
        self.tel = TelemetryState(cfg.gates)
        self.trigger = FrameTrigger()
        self.thrust: AdaptiveThrustMap = make_adaptive_thrust_map(
            quad.airframe, cfg.hover_thrust_norm
        )
        af = quad.airframe
        self.limits = C.SetpointLimits(
            tilt_max_rad=math.radians(quad.limits.tilt_max_deg),
            thrust_min_n=quad.limits.thrust_min_frac * af.max_thrust_n,
            thrust_max_n=quad.limits.thrust_max_frac * af.max_thrust_n,
        )
        self.period_s = 1.0 / cfg.rate_hz
        self.link_dead_s = 5.0
        self.invalid_streak = 0
        self.max_invalid_s = 0.5  # invalid controller output for longer: CONTROLLER_FAULT
        # Telemetry paces the stream; this timer only fills in when frames are late or slower
        # than the rate (1.5 periods, so a slightly late frame does not cause a double send).
        self.fallback_s = 1.5 * self.period_s
        self.stream = O.Stream.OFF
        self.flog = FlightLog()
        self.mission_t0: float | None = None
        self.anchor_enu: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.last_sp: C.AttitudeSetpoint | None = None
        self.last_send_mono = -math.inf
        self.last_hb_mono = -math.inf
        self.last_status_mono = -math.inf
        self.stale_holding = False
        self.signal_received: int | None = None
        self.conflict: str | None = None
        self.finish: O.Finish | None = None
        self.interventions = 0
        self.latencies_s: list[float] = []
        self.send_times_s: list[float] = []
        self._arrival_mono = 0.0
        self._last_cmd: AttitudeCommand | None = None
        self._last_ref: Reference | None = None
        self._last_internals: dict[str, float] = {}
        self._fence = mission.geofence
        self._status_tty = bool(getattr(self.status_out, "isatty", lambda: False)())
        self._status_len = 0
        self._run_start_mono: float | None = None

    # ================================================================== main loop
    def run(self) -> FlightResult:
        """Fly the mission; always returns (never raises for link or vehicle problems)."""
        self._say(f"waiting for vehicle {self.cfg.sysid} on {self.cfg.url}")
        self._run_start_mono = self.mono()
        old = self._install_signals()
        try:
            while self.finish is None:
                self._step()
        except KeyboardInterrupt:
            # a second signal (or Ctrl-C outside our handler): ask for the hand-back once
            # more if it was not sent yet, then exit without waiting for its confirmation
            if self.signal_received is None:
                self.signal_received = signal.SIGINT
            self._handle_signal(self.mono())
            if self.finish is None:
                code = (
                    O.ExitCode.SIGTERM
                    if self.signal_received == signal.SIGTERM
                    else O.ExitCode.SIGINT
                )
                self.stream = O.Stream.OFF
                self.finish = O.Finish(
                    code,
                    f"second signal: exiting now (phase {self.sm.phase.value}, "
                    f"mode {self.sm.mode})",
                )
        finally:
            self._restore_signals(old)
        return self._wrap_up()

    def _step(self) -> None:
        """One iteration: wait for data, ingest, act, stream, supervise."""
        now = self.mono()
        timeout = self._next_deadline(now) - now
        self.link.wait(max(0.0, min(timeout, 0.05)))
        now = self.mono()
        new_att = False
        for msg in self.link.drain():
            new_att |= self._ingest(msg, now)
        now = self.mono()
        acted = False
        if self.stream is not O.Stream.OFF and self.trigger.should_act(self.tel, now, new_att):
            acted = self._control_step(now)
        if (
            not acted
            and self.stream is not O.Stream.OFF
            and now - self.last_send_mono >= self.fallback_s
        ):
            self._resend(now)
        if now - self.last_hb_mono >= 1.0:
            self.link.send(self.codec.heartbeat())
            self.last_hb_mono = now
        self._supervise(now)
        self._do(self.sm.handle(O.Tick(now, self.tel.t_boot_s, self._telemetry_ok(now))))
        self._status(now)

    def _next_deadline(self, now: float) -> float:
        d = self.last_hb_mono + 1.0
        if self.stream is not O.Stream.OFF:
            d = min(d, self.last_send_mono + self.fallback_s)
        p = self.trigger.pending_deadline()
        if p is not None:
            d = min(d, p)
        return d

    # ================================================================== telemetry in
    def _ingest(self, msg: Any, now: float) -> bool:
        """Route one received message; True if it was an accepted attitude sample."""
        src = msg.get_srcSystem()
        rec = C.decode(msg)
        if rec is None:
            return False
        if isinstance(rec, C.ForeignSetpoint):
            if (rec.sysid, rec.compid) != (self.cfg.own_sysid, C.OFFBOARD_COMPONENT_ID) and (
                rec.target_system in (0, self.cfg.sysid)
            ):
                self._conflict(
                    now, f"{rec.msg_type} from system {rec.sysid} component {rec.compid}"
                )
            return False
        if isinstance(rec, C.Heartbeat):
            if (
                rec.mav_type == C.MAV_TYPE_ONBOARD_CONTROLLER
                and rec.sysid == self.cfg.own_sysid
                and (rec.compid == C.OFFBOARD_COMPONENT_ID)
            ):
                self._conflict(
                    now, f"another onboard controller uses our ids {rec.sysid}/{rec.compid}"
                )
                return False
            if rec.compid == 1 or rec.autopilot != C.MAV_AUTOPILOT_INVALID:
                prev_mode = self.sm.mode
                if src == self.cfg.sysid and prev_mode and rec.mode != prev_mode:
                    self._event(f"vehicle mode {prev_mode} -> {rec.mode}")
                self._do(self.sm.handle(O.HeartbeatSeen(now, rec)))
            return False
        if src != self.cfg.sysid:
            return False
        if isinstance(rec, C.AttitudeFrd):
            ok = self.tel.on_attitude(rec, now)
            self._arrival_mono = now
            self._flush_tel_events()
            return ok
        if isinstance(rec, C.PositionNed):
            self.tel.on_position(rec, now)
            self._arrival_mono = now
            self._flush_tel_events()
            return False
        if isinstance(rec, C.Odometry):
            ok = self.tel.on_odometry(rec, now)
            self._arrival_mono = now
            self._flush_tel_events()
            return ok
        if isinstance(rec, C.CommandAck):
            if rec.target_system in (0, self.cfg.own_sysid):
                self._do(self.sm.handle(O.AckReceived(now, rec)))
                if rec.command == C.MAV_CMD_SET_MESSAGE_INTERVAL and rec.result != 0:
                    self._event(f"SET_MESSAGE_INTERVAL: {C.result_name(rec.result)}")
        elif isinstance(rec, C.ParamValue):
            self._do(self.sm.handle(O.ParamReceived(now, rec)))
            self._on_param(rec)
        elif isinstance(rec, C.AutopilotVersion):
            self._do(self.sm.handle(O.VersionReceived(now, rec)))
        elif isinstance(rec, C.ExtendedSysState):
            self._do(self.sm.handle(O.LandedState(now, rec.landed_state)))
        return False

    def _on_param(self, p: C.ParamValue) -> None:
        if p.name == "COM_OF_LOSS_T" and p.value < self.cfg.stale_abort_s:
            self._event(
                f"COM_OF_LOSS_T is {p.value:.2f} s, shorter than our "
                f"{self.cfg.stale_abort_s:.2f} s "
                "telemetry-loss failsafe: PX4's offboard-loss action (COM_OBL_RC_ACT) may act first"
            )
        if (
            p.name == "MPC_THR_HOVER"
            and self.cfg.hover_thrust_norm is None
            and self.cfg.use_vehicle_hover
        ):
            if self.sm.phase in (O.Phase.CONNECT, O.Phase.HANDSHAKE):
                try:
                    self.thrust = make_adaptive_thrust_map(
                        self.quad.airframe, p.value, "MPC_THR_HOVER"
                    )
                except ValueError as exc:
                    self._event(f"ignoring MPC_THR_HOVER: {exc}")
                    return
                model = self.quad.airframe.hover_throttle
                if abs(p.value - model) > 0.05 * model:
                    self._event(
                        f"MPC_THR_HOVER {p.value:.3f} differs from the motor model's hover "
                        f"{model:.3f}: calibrating the thrust map to the vehicle"
                    )

    def _telemetry_ok(self, now: float) -> bool:
        return self.tel.ready and self.tel.age_s(now) <= self.cfg.stale_hold_s

    def _flush_tel_events(self) -> None:
        for e in self.tel.take_events():
            self._event(e)

    # ================================================================== control out
    def _control_step(self, now: float) -> bool:
        """Compute and send the setpoint answering the newest telemetry frame."""
        state = self.tel.vehicle_state()
        if state is None:
            return False
        t_ms = int(round(state.t_s * 1000.0))
        if (
            self.stream is O.Stream.MISSION
            and self.mission_t0 is not None
            and not self.stale_holding
        ):
            sp = self._mission_setpoint(state, t_ms)
        elif self.stream is O.Stream.IDLE:
            sp = C.level_setpoint(t_ms, state.euler_rad[2], self.cfg.idle_thrust_norm)
        else:  # HOLD, or MISSION while telemetry is stale
            sp = C.level_setpoint(t_ms, state.euler_rad[2], self.thrust.hover_thrust_norm)
        self._send_setpoint(sp, now)
        self.latencies_s.append(self.mono() - self._arrival_mono)
        return True

    def _mission_setpoint(self, state: VehicleState, t_ms: int) -> C.AttitudeSetpoint:
        assert self.mission_t0 is not None
        t_m = state.t_s - self.mission_t0
        if t_m < -0.5:  # the vehicle clock went backwards (reboot / estimator restart)
            self._abort_in_flight(
                f"vehicle clock went back {-t_m:.2f} s before the mission start (reboot?)",
                O.ExitCode.FLIGHT_ABORTED,
            )
            return C.level_setpoint(t_ms, state.euler_rad[2], self.thrust.hover_thrust_norm)
        r = self.ref.sample(max(0.0, t_m))
        ax, ay, az = self.anchor_enu
        ref = Reference(
            state.t_s,
            (r.pos_enu_m[0] + ax, r.pos_enu_m[1] + ay, r.pos_enu_m[2] + az),
            r.vel_enu_m_s,
            r.acc_enu_m_s2,
            r.yaw_rad,
            r.yaw_rate_rad_s,
            r.yaw_acc_rad_s2,
        )
        cmd = self.position.update(state.t_s, state, ref)
        sp, events = C.setpoint_from_command(
            cmd,
            self.thrust.thrust_norm,
            self.limits,
            t_ms,
            state.euler_rad[2],
            self.thrust.hover_thrust_norm,
            self.cfg.body_rate_feedforward,
        )
        phi, theta = state.euler_rad[0], state.euler_rad[1]
        self.thrust.observe(  # in-flight hover-thrust estimate (autopilot/control/hover_thrust.py)
            state.t_s,
            state.vel_enu_m_s[2],
            math.cos(phi) * math.cos(theta),
            sp.thrust_norm,
            state.pos_enu_m[2] - self.anchor_enu[2] > 0.3,
        )
        if events:
            self.interventions += 1
            for e in events:
                self._event(e)
        if not cmd.valid or "invalid_command_replaced_by_level_hover" in events:
            self.invalid_streak += 1
            if self.invalid_streak * self.period_s > self.max_invalid_s:
                self._abort_in_flight(
                    f"controller output invalid for {self.invalid_streak} steps",
                    O.ExitCode.CONTROLLER_FAULT,
                )
        else:
            self.invalid_streak = 0
        self._last_cmd, self._last_ref = cmd, r
        self._last_internals = dict(self.position.internals())
        self._log_row(state, t_m, r, cmd, sp, bool(events))
        if t_m >= self.t_end_s:
            self._do(self.sm.handle(O.MissionDone(self.mono())))
        self._check_fence(state)
        return sp

    def _send_setpoint(self, sp: C.AttitudeSetpoint, now: float) -> None:
        self.link.send(self.codec.set_attitude_target(sp))
        self.last_sp = sp
        self.last_send_mono = now
        self.send_times_s.append(self.mono())
        self._do(self.sm.handle(O.SetpointSent(now, self.tel.t_boot_s)))

    def _resend(self, now: float) -> None:
        """Keep the stream at the set rate when telemetry is slower (or stale)."""
        state = self.tel.vehicle_state()
        if state is None:
            return
        if self.stale_holding or self.stream is O.Stream.HOLD:
            yaw = state.euler_rad[2]
            u = self.thrust.hover_thrust_norm
            sp = C.level_setpoint(int(round(self.tel.t_boot_s * 1000.0)), yaw, u)
        elif self.stream is O.Stream.IDLE or self.last_sp is None:
            sp = C.level_setpoint(
                int(round(self.tel.t_boot_s * 1000.0)),
                state.euler_rad[2],
                self.cfg.idle_thrust_norm,
            )
        else:
            sp = self.last_sp
        self._send_setpoint(sp, now)

    def _log_row(
        self,
        s: VehicleState,
        t_m: float,
        r: Reference,
        cmd: AttitudeCommand,
        sp: C.AttitudeSetpoint,
        intervened: bool,
    ) -> None:
        ax, ay, az = self.anchor_enu
        p = s.pos_enu_m
        row = {
            "t_s": s.t_s,
            "t_mission_s": t_m,
            "pos_enu_m_x": p[0] - ax,
            "pos_enu_m_y": p[1] - ay,
            "pos_enu_m_z": p[2] - az,
            "vel_enu_m_s_x": s.vel_enu_m_s[0],
            "vel_enu_m_s_y": s.vel_enu_m_s[1],
            "vel_enu_m_s_z": s.vel_enu_m_s[2],
            "euler_rad_phi": s.euler_rad[0],
            "euler_rad_theta": s.euler_rad[1],
            "euler_rad_psi": s.euler_rad[2],
            "ref_pos_enu_m_x": r.pos_enu_m[0],
            "ref_pos_enu_m_y": r.pos_enu_m[1],
            "ref_pos_enu_m_z": r.pos_enu_m[2],
            "ref_vel_enu_m_s_x": r.vel_enu_m_s[0],
            "ref_vel_enu_m_s_y": r.vel_enu_m_s[1],
            "ref_vel_enu_m_s_z": r.vel_enu_m_s[2],
            "ref_yaw_rad": r.yaw_rad,
            "thrust_n": self.thrust.thrust_n(sp.thrust_norm),
            "thrust_norm": sp.thrust_norm,
            "att_ref_rad_phi": cmd.euler_rad[0],
            "att_ref_rad_theta": cmd.euler_rad[1],
            "att_ref_rad_psi": cmd.euler_rad[2],
            "q_sp_w": sp.q_frd_to_ned[0],
            "q_sp_x": sp.q_frd_to_ned[1],
            "q_sp_y": sp.q_frd_to_ned[2],
            "q_sp_z": sp.q_frd_to_ned[3],
            "stale_hold": 0.0,
            "intervened": 1.0 if intervened else 0.0,
        }
        for k, v in self._last_internals.items():
            if isinstance(v, (int, float)):
                row[k] = float(v)
        self.flog.append(row)

    # ================================================================== supervision
    def _supervise(self, now: float) -> None:
        if self.signal_received is not None:
            self._handle_signal(now)
        if self.conflict is not None:
            return
        phase = self.sm.phase
        if phase in (O.Phase.LANDING, O.Phase.ABORTING) and self.tel.age_s(now) > self.link_dead_s:
            self._do(self.sm.handle(O.LinkDead(now, self.tel.age_s(now))))
            return
        flying_phases = (O.Phase.PRESTREAM, O.Phase.OFFBOARD, O.Phase.ARM, O.Phase.MISSION)
        if phase not in flying_phases or not self.tel.ready:
            return
        age = self.tel.age_s(now)
        if age > self.cfg.stale_abort_s:
            mode = self._safe_mode(self.cfg.link_loss_mode)
            self._do(
                self.sm.handle(
                    O.Abort(
                        now,
                        f"telemetry lost for {age:.2f} s",
                        mode,
                        O.ExitCode.LINK_LOST,
                        O.Stream.OFF,
                        wait_landed=False,
                    )
                )
            )
        elif age > self.cfg.stale_hold_s:
            if not self.stale_holding:
                self.stale_holding = True
                self._event(f"telemetry stale ({age:.2f} s): holding level at hover thrust")
        elif self.stale_holding:
            self.stale_holding = False
            self._event("telemetry fresh again: resuming the mission")

    def _check_fence(self, s: VehicleState) -> None:
        if self.sm.phase is not O.Phase.MISSION:
            return
        e, n, u = (s.pos_enu_m[i] - self.anchor_enu[i] for i in range(3))
        m = self.cfg.fence_margin_m
        why: str | None = None
        if self._fence is not None:
            if u > self._fence.max_altitude_m + m:
                why = f"altitude {u:.2f} m above the fence's {self._fence.max_altitude_m:g} m"
            else:
                r_e = e - math.copysign(min(abs(e), m), e)
                r_n = n - math.copysign(min(abs(n), m), n)
                why = self._fence.horizontal_violation(r_e, r_n)
        else:
            if u > self.cfg.fence_max_alt_m + m:
                why = f"altitude {u:.2f} m above {self.cfg.fence_max_alt_m:g} m"
            elif math.hypot(e, n) > self.cfg.fence_radius_m + m:
                why = (
                    f"{math.hypot(e, n):.2f} m from the start, "
                    f"fence radius {self.cfg.fence_radius_m:g} m"
                )
        if why is not None:
            self._do(
                self.sm.handle(
                    O.Abort(
                        self.mono(),
                        f"geofence exit: {why}",
                        "AUTO.LAND",
                        O.ExitCode.GEOFENCE,
                        O.Stream.HOLD,
                        True,
                    )
                )
            )

    def _abort_in_flight(self, reason: str, code: O.ExitCode) -> None:
        """Hand the vehicle to LOITER (LAND below 0.5 m) and end with ``code``."""
        mode = self._safe_mode("AUTO.LOITER")
        self._do(self.sm.handle(O.Abort(self.mono(), reason, mode, code, O.Stream.HOLD)))

    def _altitude_m(self) -> float:
        st = self.tel.vehicle_state()
        if st is None:
            return 0.0
        return st.pos_enu_m[2] - self.anchor_enu[2]

    def _safe_mode(self, preferred: str) -> str:
        return "AUTO.LAND" if self._altitude_m() < LAND_BELOW_M else preferred

    def _handle_signal(self, now: float) -> None:
        sig = self.signal_received
        if sig is None or self.sm.phase is O.Phase.ABORTING:
            return
        name = "SIGINT" if sig == signal.SIGINT else "SIGTERM"
        code = O.ExitCode.SIGINT if sig == signal.SIGINT else O.ExitCode.SIGTERM
        mode = self._safe_mode("AUTO.LOITER")
        self._do(self.sm.handle(O.Abort(now, f"{name} received", mode, code, O.Stream.HOLD, False)))

    def _conflict(self, now: float, what: str) -> None:
        if self.conflict is not None:
            return
        self.conflict = what
        self._event(f"second controller detected: {what}")
        self._do(
            self.sm.handle(
                O.Abort(
                    now,
                    f"another controller is commanding the vehicle ({what})",
                    self._safe_mode("AUTO.LOITER"),
                    O.ExitCode.CONFLICT,
                    O.Stream.OFF,
                )
            )
        )

    # ================================================================== actions
    def _do(self, actions: list[O.Action]) -> None:
        for a in actions:
            if isinstance(a, O.SendCommand):
                self._send_command(a)
            elif isinstance(a, O.SendRequests):
                self._send_requests(a)
            elif isinstance(a, O.SetStream):
                if a.stream is not self.stream:
                    self.stream = a.stream
            elif isinstance(a, O.StartMission):
                self._start_mission()
            elif isinstance(a, O.Status):
                self._event(a.text)
            elif isinstance(a, O.Finish):
                self.finish = a

    def _send_command(self, a: O.SendCommand) -> None:
        if a.kind == "set_mode":
            msg = self.codec.set_mode(a.arg)
        elif a.kind == "arm":
            msg = self.codec.arm_disarm(True)
        elif a.kind == "disarm":
            msg = self.codec.arm_disarm(False)
        else:
            raise ValueError(f"unknown command kind {a.kind!r}")
        self.link.send(msg)

    def _send_requests(self, a: O.SendRequests) -> None:
        if a.version:
            self.link.send(self.codec.request_message(C.MSG_ID_AUTOPILOT_VERSION))
        for name in a.params:
            self.link.send(self.codec.param_request_read(name))
        if a.intervals:
            rate = self.cfg.rate_hz
            for mid, hz in (
                (C.MSG_ID_ATTITUDE_QUATERNION, rate),
                (C.MSG_ID_LOCAL_POSITION_NED, rate),
                (C.MSG_ID_EXTENDED_SYS_STATE, 5.0),
            ):
                self.link.send(self.codec.set_message_interval(mid, hz))

    def _start_mission(self) -> None:
        st = self.tel.vehicle_state()
        assert st is not None
        self.mission_t0 = st.t_s
        self.anchor_enu = st.pos_enu_m
        self.position.reset()
        self._event(
            f"mission clock started at vehicle t={st.t_s:.3f} s; origin (ENU) "
            f"{st.pos_enu_m[0]:.2f}, {st.pos_enu_m[1]:.2f}, {st.pos_enu_m[2]:.2f} m; "
            f"hands over to {self.sm.end_mode} at t={self.t_end_s:.2f} s"
        )

    # ================================================================== output
    def _event(self, text: str) -> None:
        t = self.tel.t_boot_s if math.isfinite(self.tel.t_boot_s) else 0.0
        self.flog.event(t, text)
        self._clear_status()
        print(f"[{self.sm.phase.value}] {text}", file=self.status_out, flush=True)

    def _clear_status(self) -> None:
        if self._status_tty and self._status_len:
            print("\r" + " " * self._status_len + "\r", end="", file=self.status_out)
            self._status_len = 0

    def _say(self, text: str) -> None:
        print(text, file=self.status_out, flush=True)

    def _status(self, now: float) -> None:
        if (
            now - self.last_status_mono < self.cfg.status_interval_s
            or self.sm.phase is not O.Phase.MISSION
        ):
            return
        self.last_status_mono = now
        st, r = self.tel.vehicle_state(), self._last_ref
        if st is None or r is None or self.mission_t0 is None:
            return
        p = [st.pos_enu_m[i] - self.anchor_enu[i] for i in range(3)]
        err = math.sqrt(sum((r.pos_enu_m[i] - p[i]) ** 2 for i in range(3)))
        a = self._last_internals
        alpha = "/".join(f"{a.get(k, math.nan):.2f}" for k in ("alpha_x", "alpha_y", "alpha_z"))
        u = self.last_sp.thrust_norm if self.last_sp else math.nan
        line = (
            f"{self.sm.mode:<9} {self.sm.phase.value:<8} t={st.t_s - self.mission_t0:6.2f}s "
            f"pos=({p[0]:+.2f},{p[1]:+.2f},{p[2]:+.2f}) |err|={err:.3f}m "
            f"thrust={u:.3f} alpha={alpha}" + (" STALE-HOLD" if self.stale_holding else "")
        )
        if self._status_tty:
            print("\r" + line, end="", file=self.status_out, flush=True)
            self._status_len = len(line)
        else:
            print(line, file=self.status_out, flush=True)

    def _install_signals(self) -> dict[int, Any]:
        old: dict[int, Any] = {}
        try:
            for s in (signal.SIGINT, signal.SIGTERM):
                old[s] = signal.signal(s, self._on_signal)
        except ValueError:  # not the main thread (tests): signals stay as they are
            pass
        return old

    def _restore_signals(self, old: dict[int, Any]) -> None:
        for s, h in old.items():
            signal.signal(s, h)

    def _on_signal(self, signum: int, frame: object) -> None:
        if self.signal_received is not None:
            raise KeyboardInterrupt  # second signal: stop now
        self.signal_received = signum

    def request_stop(self, signum: int = signal.SIGINT) -> None:
        """Ask the loop to behave as on a signal (thread-safe flag; used by tests)."""
        self.signal_received = signum

    def _ensure_disarmed(self) -> None:
        """After a refusal: if the vehicle shows armed and never flew, disarm (bounded)."""
        if not self.sm.armed or self.mission_t0 is not None:
            return
        deadline = self.mono() + 2.0
        next_send = 0.0
        while self.sm.armed and self.mono() < deadline:
            now = self.mono()
            if now >= next_send:
                self.link.send(self.codec.arm_disarm(False))
                next_send = now + 0.5
            self.link.wait(0.05)
            for msg in self.link.drain():
                rec = C.decode(msg)
                if isinstance(rec, C.Heartbeat) and rec.sysid == self.cfg.sysid and rec.compid == 1:
                    self.sm.vehicle = rec
        if self.sm.armed:
            self._event(
                "WARNING: vehicle still armed after refusal; it will auto-disarm (COM_DISARM_PRFLT)"
            )

    def _wrap_up(self) -> FlightResult:
        assert self.finish is not None
        self._clear_status()
        if self.finish.code != O.ExitCode.OK:
            self._ensure_disarmed()
        code, message = self.finish.code, self.finish.message
        self._event(f"exit {int(code)} ({code.name}): {message}")
        summary = self.summary(code, message)
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            self.flog.save(self.log_dir)
            write_summary(self.log_dir / "summary.json", summary)
        return FlightResult(code, message, summary)

    def summary(self, code: O.ExitCode, message: str) -> dict[str, Any]:
        """The summary.json object (metrics schema of ``sitl-plant sim --json``)."""
        arr = self.flog.arrays()
        onset = self.ref.step_onset_s
        hold = self.ref.pre_step_hold
        m = None
        if onset is not None and hold is not None and arr["t_s"].size:
            m = step_metrics(arr, onset, hold.pos_enu_m, t_end_s=self.t_end_s)
        lat = sorted(self.latencies_s)

        def pct(v: list[float], q: float) -> float | None:
            return v[min(len(v) - 1, int(q * len(v)))] if v else None

        return {
            "scenario": self.mission.name,
            "controller": self.controller_name,
            "status": "ok" if code == O.ExitCode.OK else "failed",
            "exit_code": int(code),
            "exit_name": code.name,
            "message": message,
            "sim_time_s": float(arr["t_mission_s"][-1]) if arr["t_mission_s"].size else 0.0,
            "wall_time_s": (
                self.mono() - self._run_start_mono if self._run_start_mono is not None else 0.0
            ),
            "onset_s": onset,
            "hold_enu_m": list(hold.pos_enu_m) if hold is not None else None,
            "metrics": m["metrics"] if m else None,
            "max_tilt_deg": m["max_tilt_deg"] if m else None,
            "chattering": None,
            "metrics_note": None if m else "no telemetry after the step onset",
            "link": {
                "url": self.cfg.url,
                "vehicle_sysid": self.cfg.sysid,
                "autopilot_version": self.sm.version.version_string if self.sm.version else None,
                "params": dict(self.sm.params),
                "thrust_map": {
                    "hover_thrust_norm": self.thrust.hover_thrust_norm,
                    "source": self.thrust.source,
                },
                "setpoints_sent": len(self.send_times_s),
                "interventions": self.interventions,
                "telemetry_rejected": self.tel.rejected,
                "latency_p50_ms": (pct(lat, 0.5) or 0.0) * 1e3 if lat else None,
                "latency_p99_ms": (pct(lat, 0.99) or 0.0) * 1e3 if lat else None,
                "frame_synced": self.trigger.synced,
            },
            "events": [f"{t:.3f} {e}" for t, e in self.flog.events[-200:]],
        }


__all__ = ["Daemon", "DaemonConfig", "FlightResult", "mission_end", "offboard_quad_config"]
