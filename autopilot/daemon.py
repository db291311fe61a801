"""The offboard daemon: one composition loop, top to bottom.

    telemetry -> gates -> state -> reference -> controller -> setpoint -> link
                                  supervisor (every safety check) -> hand-over

:class:`Daemon` owns the clocks, the I/O and the logs; everything it composes is pure:
the codec and hand-over state machine (:mod:`autopilot.link`), the telemetry gates, the
safety supervisor (:mod:`autopilot.supervisor`: stale telemetry, vehicle clock,
plausibility, latency, invalid output, fence, tracking), the mission reference, the
controller's position loop and the thrust map. The only socket code is
:class:`autopilot.link.transport.Transport`.

Two clocks
    * the vehicle's telemetry clock (``time_boot_ms``): the controller, the mission,
      the latency guard and the hand-over confirmations run in it, and each setpoint
      echoes the time of the telemetry it answers, so a lockstep SITL runs the loop as
      fast as both sides compute;
    * the local monotonic clock: link timeouts, staleness, the heartbeat, and generous
      caps on the vehicle-clock waits.

Any exception in the loop (controller, transport, our own code) hands the vehicle back
(LOITER, then LAND if LOITER is refused) and ends with INTERNAL_ERROR (17); the logs
are closed in every case. See docs/daemon.md for the failsafes and exit codes.
"""

from __future__ import annotations

import math
import signal
import sys
import time
import traceback
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, TextIO

from autopilot.config import QuadConfig
from autopilot.control.base import PositionController
from autopilot.flightlog import FlightLog, StreamingHistogram, step_metrics, write_summary
from autopilot.link import codec as C
from autopilot.link import offboard as O
from autopilot.link.telemetry import FrameTrigger, TelemetryGates, TelemetryState
from autopilot.mission import Mission, MissionReference
from autopilot.mission.schema import Land, Rtl
from autopilot.setpoint import setpoint_step
from autopilot.supervisor import (
    Decision,
    LinkIdentity,
    LinkVerdict,
    Observation,
    Supervisor,
    SupervisorConfig,
    Verdict,
    default_latency_limit_s,
)
from autopilot.thrust import AdaptiveThrustMap, make_adaptive_thrust_map
from autopilot.types import AttitudeCommand, Reference, VehicleState

LAND_BELOW_M = 0.5
#: exit codes whose message names the vehicle's last warning (STATUSTEXT), if any
_REFUSALS = (
    O.ExitCode.OFFBOARD_REFUSED,
    O.ExitCode.ARM_REFUSED,
    O.ExitCode.LAND_FAILED,
    O.ExitCode.NO_VEHICLE,
    O.ExitCode.MODE_LOST,
)
_SAMPLE_CAP = 20_000  # raw latency / send-time samples kept for benchmarks (bounded)


@dataclass(frozen=True, slots=True)
class DaemonConfig:
    """Run-time settings of one flight (CLI flags map onto these).

    Attributes
    ----------
    url : str
        pymavlink URL of the vehicle link.
    sysid : int
        Vehicle system id to accept (1..255).
    own_sysid : int
        Our system id (1..255; component is always 191).
    rate_hz : float
        Setpoint rate [Hz], 20..1000.
    hover_thrust_norm : float | None
        Configured hover throttle (0, 1); None = MPC_THR_HOVER from the vehicle, else the model.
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
    latency_limit_s : float | None
        Loop-latency limit [s] on the vehicle clock; None = three quarters of the position
        loop's delay margin (:func:`autopilot.supervisor.default_latency_limit_s`); inf = off.
    timesync_interval_s : float
        Period [s] of the TIMESYNC latency probes.
    implausible_abort_s : float
        Every telemetry sample rejected this long [s]: TELEMETRY_IMPLAUSIBLE.
    max_invalid_s : float
        Invalid controller output this long [s] (vehicle time): CONTROLLER_FAULT.
    tracking_error_m, tracking_time_s : float
        NOT_FOLLOWING bound: error [m] held for [s] without progress.
    handover : O.HandoverConfig
        Hand-over timeouts / retries.
    gates : TelemetryGates
        Telemetry plausibility limits.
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
    latency_limit_s: float | None = None
    timesync_interval_s: float = 0.1
    implausible_abort_s: float = 0.5
    max_invalid_s: float = 0.5
    tracking_error_m: float = 1.0
    tracking_time_s: float = 3.0
    handover: O.HandoverConfig = field(default_factory=O.HandoverConfig)
    gates: TelemetryGates = field(default_factory=TelemetryGates)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and 20.0 <= self.rate_hz <= 1000.0):
            raise ValueError(f"rate {self.rate_hz} Hz: expected 20 to 1000 Hz")
        if self.link_loss_mode not in ("AUTO.LOITER", "AUTO.LAND"):
            raise ValueError("link_loss_mode must be AUTO.LOITER or AUTO.LAND")
        if not 0.0 < self.stale_hold_s < self.stale_abort_s:
            raise ValueError("expected 0 < stale_hold_s < stale_abort_s")
        for name in ("sysid", "own_sysid"):
            v = getattr(self, name)
            if not (isinstance(v, int) and 1 <= v <= 255):
                raise ValueError(f"{name} {v!r}: expected a MAVLink system id 1 to 255")
        h = self.hover_thrust_norm
        if h is not None and not (math.isfinite(h) and 0.0 < h < 1.0):
            raise ValueError(f"hover thrust {h!r}: expected a number in (0, 1)")
        lat = self.latency_limit_s
        if lat is not None and not (lat > 0.0 and not math.isnan(lat)):
            raise ValueError(f"latency limit {lat!r}: expected > 0 s (inf disables the guard)")
        for name in ("timesync_interval_s", "implausible_abort_s", "max_invalid_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} {v!r}: expected a finite number > 0")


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


def latency_limit_for(quad: QuadConfig) -> float:
    """Default loop-latency limit [s]: 3/4 of the smallest delay margin of the Table 4.2
    position axes (eq. 3.3 / 3.13 in their linear region; docs/daemon.md)."""
    g = quad.smc
    return default_latency_limit_s([(a.alpha, a.beta) for a in (g.x, g.y, g.z)])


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
        Airframe, limits (tilt, thrust), motor model, gains (latency-limit default).
    mission : Mission
    position : PositionController
        The position loop (``make_controller(name, quad).position``).
    transport : object
        :class:`autopilot.link.transport.Transport` or anything with ``send(msg)``,
        ``wait(timeout_s)``, ``drain()`` and ``close()`` (``lock_peer(addr)`` optional).
    controller_name : str
        For the logs.
    log_dir : Path | None
        Where flight.npz / flight.csv / events.txt / summary.json go (the tlog is the
        transport's). Rows are streamed to disk only when it is set.
    status : TextIO
        Where the live status line goes (stderr).
    monotonic : callable
        Clock (injected for tests).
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
        lat_limit = (
            cfg.latency_limit_s if cfg.latency_limit_s is not None else latency_limit_for(quad)
        )
        self.sup = Supervisor(
            SupervisorConfig(
                stale_hold_s=cfg.stale_hold_s,
                stale_abort_s=cfg.stale_abort_s,
                link_loss_mode=cfg.link_loss_mode,
                land_below_m=LAND_BELOW_M,
                implausible_abort_s=cfg.implausible_abort_s,
                latency_limit_s=lat_limit,
                max_invalid_s=cfg.max_invalid_s,
                fence_radius_m=cfg.fence_radius_m,
                fence_max_alt_m=cfg.fence_max_alt_m,
                fence_margin_m=cfg.fence_margin_m,
                tracking_error_m=cfg.tracking_error_m,
                tracking_time_s=cfg.tracking_time_s,
            ),
            fence=mission.geofence,
        )
        self.ident = LinkIdentity()
        self.period_s = 1.0 / cfg.rate_hz
        self.link_dead_s = 5.0
        # Telemetry paces the stream; this timer only fills in when frames are late or slower
        # than the rate (1.5 periods, so a slightly late frame does not cause a double send).
        self.fallback_s = 1.5 * self.period_s
        self.stream = O.Stream.OFF
        self.flog = FlightLog(log_dir)
        self.mission_t0: float | None = None
        self.anchor_enu: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.last_sp: C.AttitudeSetpoint | None = None
        self.last_send_mono = -math.inf
        self.last_hb_mono = -math.inf
        self.last_status_mono = -math.inf
        self.last_timesync_mono = -math.inf
        self.stale_holding = False
        self.signal_received: int | None = None
        self.conflict: str | None = None
        self.finish: O.Finish | None = None
        self.interventions = 0
        self.setpoints_sent = 0
        self.latencies_s: deque[float] = deque(maxlen=_SAMPLE_CAP)  # raw, for benchmarks
        self.send_times_s: deque[float] = deque(maxlen=_SAMPLE_CAP)
        self.compute_hist = StreamingHistogram()  # telemetry drain -> setpoint sent [s]
        self.loop_hist = StreamingHistogram()  # loop latency on the vehicle clock [s]
        self.timesync_bad = 0
        self._timesync_pending: dict[int, float] = {}
        self._new_latency: float | None = None
        self._new_estimator: tuple[float, int] | None = None
        self._output_valid: bool | None = None
        self._send_fail_since: float | None = None
        self.send_failures = 0
        self._last_send_error = ""
        self.exceptions = 0
        self.first_exception: str | None = None
        self._statustext = C.StatusTextAssembler()
        self.vehicle_texts: deque[tuple[float, int, str]] = deque(maxlen=50)
        self._last_warning: tuple[float, str] | None = None
        self.estimator_flags: int | None = None
        self._arrival_mono = 0.0
        self._last_cmd: AttitudeCommand | None = None
        self._last_ref: Reference | None = None
        self._last_rel: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None
        self._last_internals: dict[str, float] = {}
        self._status_tty = bool(getattr(self.status_out, "isatty", lambda: False)())
        self._status_len = 0
        self._run_start_mono: float | None = None

    # ================================================================== main loop
    def run(self) -> FlightResult:
        """Fly the mission; always returns (never raises), and always closes the logs."""
        self._say(f"waiting for vehicle {self.cfg.sysid} on {self.cfg.url}")
        self._run_start_mono = self.mono()
        old = self._install_signals()
        try:
            while self.finish is None:
                try:
                    self._step()
                except KeyboardInterrupt:
                    raise
                except Exception as exc:  # noqa: BLE001 - any fault must hand the vehicle back
                    self._internal_error(exc)
        except KeyboardInterrupt:
            # a second signal (or Ctrl-C outside our handler): ask for the hand-back once
            # more if it was not sent yet, then exit without waiting for its confirmation
            if self.signal_received is None:
                self.signal_received = signal.SIGINT
            try:
                self._handle_signal(self.mono())
            except Exception as exc:  # noqa: BLE001
                self._note_exception(exc)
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

    def _note_exception(self, exc: BaseException) -> str:
        self.exceptions += 1
        where = traceback.extract_tb(exc.__traceback__)[-1] if exc.__traceback__ else None
        loc = f" at {Path(where.filename).name}:{where.lineno} in {where.name}" if where else ""
        text = f"{type(exc).__name__}: {exc}{loc}"
        if self.first_exception is None:
            self.first_exception = text
        return text

    def _internal_error(self, exc: Exception) -> None:
        """An exception escaped one loop iteration: hand the vehicle back and end with 17."""
        text = self._note_exception(exc)
        if self.exceptions <= 3:
            self._event(f"INTERNAL ERROR: {text}")
        if self.exceptions > 50:  # the hand-back itself keeps failing: stop now
            self.stream = O.Stream.OFF
            self.finish = O.Finish(
                O.ExitCode.INTERNAL_ERROR,
                f"internal error ({self.first_exception}); the hand-back kept failing "
                f"({self.exceptions} exceptions): PX4's offboard-loss failsafe has the vehicle",
            )
            return
        if self.sm.phase in (O.Phase.ABORTING, O.Phase.LANDING):
            return  # already handed back / handing back: the loop carries on
        reason = f"internal error ({text})"
        mode = self._safe_mode("AUTO.LOITER")
        self._do(
            self.sm.handle(
                O.Abort(self.mono(), reason, mode, O.ExitCode.INTERNAL_ERROR, O.Stream.HOLD)
            )
        )
        if self.finish is None and self.sm.phase not in (O.Phase.ABORTING, O.Phase.LANDING):
            self.stream = O.Stream.OFF
            self.finish = O.Finish(O.ExitCode.INTERNAL_ERROR, reason)

    def _step(self) -> None:
        """One iteration: wait for data, ingest, act, stream, supervise."""
        now = self.mono()
        timeout = self._next_deadline(now) - now
        self.link.wait(max(0.0, min(timeout, 0.05)))
        now = self.mono()
        new_att = False
        self._output_valid = None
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
            self._tx(self.codec.heartbeat())
            self.last_hb_mono = now
        self._probe_latency(now)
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

    def _tx(self, msg: Any) -> bool:
        """Send one message; a failing link is noted (the supervisor acts on it), not raised."""
        try:
            self.link.send(msg)
        except Exception as exc:  # noqa: BLE001 - serial unplugged, socket closed, ...
            self.send_failures += 1
            if self._send_fail_since is None:
                self._send_fail_since = self.mono()
                self._last_send_error = f"{type(exc).__name__}: {exc}"
                self._event(f"link send failed: {self._last_send_error}")
            return False
        self._send_fail_since = None
        return True

    # ================================================================== telemetry in
    def _ingest(self, msg: Any, now: float) -> bool:
        """Route one received message; True if it was an accepted attitude sample."""
        src, comp = msg.get_srcSystem(), msg.get_srcComponent()
        verdict = self.ident.classify(getattr(msg, "_src_addr", None), src, comp)
        if verdict is LinkVerdict.FOREIGN:
            # another address after the lock: never heard, never answered (a second
            # claimant's heartbeat is seen by the transport's header check, in _tick)
            return False
        rec = C.decode_checked(msg)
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
            if verdict is LinkVerdict.OTHER_IDS:
                return False
            if rec.compid == 1 or rec.autopilot != C.MAV_AUTOPILOT_INVALID:
                prev_mode = self.sm.mode
                if src == self.cfg.sysid and prev_mode and rec.mode != prev_mode:
                    self._event(f"vehicle mode {prev_mode} -> {rec.mode}")
                actions = self.sm.handle(O.HeartbeatSeen(now, rec))
                if not self.ident.locked and self.sm.vehicle is not None:
                    # lock first, so that the handshake's requests go to this address only
                    self._lock_link(getattr(msg, "_src_addr", None), rec)
                self._do(actions)
            return False
        if verdict is LinkVerdict.OTHER_IDS or src != self.cfg.sysid:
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
        if isinstance(rec, C.BadTelemetry):
            self.tel.on_bad(rec, now)
            self._flush_tel_events()
            return False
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
        elif isinstance(rec, C.StatusTextChunk):
            self._on_statustext(rec, now)
        elif isinstance(rec, C.Timesync):
            self._on_timesync(rec)
        elif isinstance(rec, C.EstimatorStatus):
            self._on_estimator_status(rec)
        return False

    def _in_flight(self) -> bool:
        """Armed, or past the arming (the hand-over phases count as flying)."""
        return self.sm.armed or self.sm.phase in (
            O.Phase.MISSION, O.Phase.LANDING, O.Phase.ABORTING, O.Phase.DONE,
        )  # fmt: skip

    def _second_claimant(self, now: float, addr: Any) -> None:
        """Before the flight, a second address sends heartbeats as our vehicle: which one
        is real cannot be known (the first to speak won the lock), so do not fly."""
        if self.conflict is not None:
            return
        self.conflict = f"second address {addr} claims system {self.ident.sysid}"

        def where(a: Any) -> str:
            return f"{a[0]}:{a[1]}" if isinstance(a, tuple) and len(a) >= 2 else str(a)

        reason = (
            f"two addresses claim to be system {self.ident.sysid} component "
            f"{self.ident.compid} ({where(self.ident.address)}, locked first, and "
            f"{where(addr)}): a spoofer or a second vehicle; refusing to fly"
        )
        self._event(reason)
        self._do(
            self.sm.handle(
                O.Abort(now, reason, "AUTO.LOITER", O.ExitCode.WRONG_VEHICLE, O.Stream.OFF)
            )
        )

    def _lock_link(self, addr: Any, hb: C.Heartbeat) -> None:
        """The vehicle is identified: from now on only its address and ids are heard."""
        self.ident.lock(addr, hb.sysid, hb.compid)
        lock = getattr(self.link, "lock_peer", None)
        if lock is not None:
            lock(addr)
        where = f" at {addr[0]}:{addr[1]}" if isinstance(addr, tuple) and len(addr) >= 2 else ""
        self._event(f"link locked to system {hb.sysid} component {hb.compid}{where}")

    def _on_statustext(self, c: C.StatusTextChunk, now: float) -> None:
        done = self._statustext.add(c)
        if done is None:
            return
        sev, text = done
        text = "".join(ch if ch.isprintable() else "?" for ch in text)[:400]
        name = C.SEVERITY_NAMES[sev] if 0 <= sev < len(C.SEVERITY_NAMES) else str(sev)
        self.vehicle_texts.append((self.tel.t_boot_s, sev, text))
        if sev <= 4:  # WARNING or worse: a refusal's likely reason
            self._last_warning = (now, text)
        self._event(f"vehicle [{name}]: {text}")

    def _on_timesync(self, ts: C.Timesync) -> None:
        if ts.tc1_ns == 0:
            return  # the vehicle's own request (PX4 estimates its offset): not ours
        sent = self._timesync_pending.pop(ts.ts1_ns, None)
        if sent is None:
            return  # an answer to someone else's request
        lat = (ts.tc1_ns - ts.ts1_ns) * 1e-9
        if not (0.0 <= lat < 3600.0):
            self.timesync_bad += 1  # a vehicle clock behind our newest telemetry: nonsense
            return
        self.loop_hist.add(lat)
        self._new_latency = lat

    def _probe_latency(self, now: float) -> None:
        """TIMESYNC probe carrying our newest telemetry time: the answer's tc1 - ts1 is the
        loop latency on the vehicle clock (telemetry stamped -> our answer at the vehicle)."""
        if (
            not self.tel.ready
            or now - self.last_timesync_mono < self.cfg.timesync_interval_s
            or self.sm.phase
            not in (O.Phase.PRESTREAM, O.Phase.OFFBOARD, O.Phase.ARM, O.Phase.MISSION)
        ):
            return
        self.last_timesync_mono = now
        ts1 = max(1, int(round(self.tel.t_boot_s * 1e9)))
        if len(self._timesync_pending) > 32:
            self._timesync_pending.pop(next(iter(self._timesync_pending)))
        self._timesync_pending[ts1] = now
        self._tx(self.codec.timesync_request(ts1))

    def _on_estimator_status(self, es: C.EstimatorStatus) -> None:
        self._new_estimator = (es.t_s, es.flags)  # the supervisor judges it (in flight)
        prev, self.estimator_flags = self.estimator_flags, es.flags
        if prev is None or prev == es.flags:
            return
        lost = prev & C.ESTIMATOR_NEEDED_FLAGS & ~es.flags
        bad = es.flags & (C.ESTIMATOR_GPS_GLITCH | C.ESTIMATOR_ACCEL_ERROR) & ~prev
        if lost or bad:
            self._event(
                f"estimator status flags 0x{prev:x} -> 0x{es.flags:x}"
                + (f" (lost 0x{lost:x})" if lost else "")
                + (f" (fault 0x{bad:x})" if bad else "")
            )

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
        lat = self.mono() - self._arrival_mono
        self.latencies_s.append(lat)
        self.compute_hist.add(lat)
        return True

    def _mission_setpoint(self, state: VehicleState, t_ms: int) -> C.AttitudeSetpoint:
        assert self.mission_t0 is not None
        # accepted telemetry times strictly increase (the gates), so mission time does too
        t_m = max(0.0, state.t_s - self.mission_t0)
        r = self.ref.sample(t_m)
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
        step = setpoint_step(
            state.t_s,
            self.position,
            self.thrust,
            self.limits,
            state,
            ref,
            t_ms,
            state.pos_enu_m[2] - self.anchor_enu[2],
            self.cfg.body_rate_feedforward,
        )
        cmd, sp, events = step.command, step.setpoint, step.events
        if events:
            self.interventions += 1
            if self.interventions <= 50 or self.interventions % 100 == 0:
                for e in events:
                    self._event(e)
        self._output_valid = cmd.valid and "invalid_command_replaced_by_level_hover" not in events
        self._last_cmd, self._last_ref = cmd, r
        self._last_internals = dict(self.position.internals())
        p = state.pos_enu_m
        self._last_rel = ((p[0] - ax, p[1] - ay, p[2] - az), r.pos_enu_m)
        self._log_row(state, t_m, r, cmd, sp, bool(events))
        if t_m >= self.t_end_s:
            self._do(self.sm.handle(O.MissionDone(self.mono())))
        return sp

    def _send_setpoint(self, sp: C.AttitudeSetpoint, now: float) -> None:
        self._tx(self.codec.set_attitude_target(sp))
        self.last_sp = sp
        self.last_send_mono = now
        self.setpoints_sent += 1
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
        if self.ident.locked and not self._in_flight():
            for addr, ids in getattr(self.link, "foreign_heartbeats", {}).items():
                if ids == (self.ident.sysid, self.ident.compid):
                    self._second_claimant(now, addr)
                    return
        phase = self.sm.phase
        if phase in (O.Phase.LANDING, O.Phase.ABORTING) and self.tel.age_s(now) > self.link_dead_s:
            self._do(self.sm.handle(O.LinkDead(now, self.tel.age_s(now))))
            return
        in_mission = phase is O.Phase.MISSION and self._last_rel is not None
        ob = Observation(
            phase=phase,
            armed=self.sm.armed,
            telemetry_ready=self.tel.ready,
            telemetry_age_s=self.tel.age_s(now),
            vehicle_t_s=self.tel.t_boot_s,
            altitude_m=self._altitude_m(),
            rejecting_since_s=self.tel.rejecting_since_s,
            clock_fault=self.tel.clock_fault,
            send_failing_since_s=self._send_fail_since,
            latency_s=self._new_latency,
            estimator=self._new_estimator,
            output_valid=self._output_valid,
            pos_rel_enu_m=self._last_rel[0] if in_mission else None,
            ref_rel_enu_m=self._last_rel[1] if in_mission else None,
        )
        self._new_latency = None
        self._new_estimator = None
        self._apply(self.sup.update(now, ob), now)

    def _apply(self, d: Decision, now: float) -> None:
        for e in d.events:
            self._event(e)
        self.stale_holding = d.verdict is Verdict.HOLD or (
            self.sup.holding and d.verdict is not Verdict.ABORT
        )
        if d.verdict is Verdict.REANCHOR:
            self.tel.reanchor()
        elif d.verdict is Verdict.ABORT:
            if d.code == O.ExitCode.LINK_LOST and self._send_fail_since is not None:
                reason = f"{d.reason} ({self._last_send_error})"
            else:
                reason = d.reason
            self._do(self.sm.handle(O.Abort(now, reason, d.mode, d.code, d.stream, d.wait_landed)))

    def _altitude_m(self) -> float:
        st = self.tel.vehicle_state()
        if st is None or self.mission_t0 is None:
            return 0.0
        return st.pos_enu_m[2] - self.anchor_enu[2]

    def _safe_mode(self, preferred: str) -> str:
        return self.sup.safe_mode(preferred, self._altitude_m())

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
                self.finish = self._with_vehicle_reason(a)

    def _with_vehicle_reason(self, f: O.Finish) -> O.Finish:
        """A refusal names the vehicle's last warning (STATUSTEXT) from the last 5 s."""
        w = self._last_warning
        if f.code in _REFUSALS and w is not None and self.mono() - w[0] <= 5.0:
            return O.Finish(f.code, f'{f.message}; vehicle said: "{w[1]}"')
        return f

    def _send_command(self, a: O.SendCommand) -> None:
        if a.kind == "set_mode":
            msg = self.codec.set_mode(a.arg)
        elif a.kind == "arm":
            msg = self.codec.arm_disarm(True)
        elif a.kind == "disarm":
            msg = self.codec.arm_disarm(False)
        else:
            raise ValueError(f"unknown command kind {a.kind!r}")
        self._tx(msg)

    def _send_requests(self, a: O.SendRequests) -> None:
        if a.version:
            self._tx(self.codec.request_message(C.MSG_ID_AUTOPILOT_VERSION))
        for name in a.params:
            self._tx(self.codec.param_request_read(name))
        if a.intervals:
            rate = self.cfg.rate_hz
            for mid, hz in (
                (C.MSG_ID_ATTITUDE_QUATERNION, rate),
                (C.MSG_ID_LOCAL_POSITION_NED, rate),
                (C.MSG_ID_EXTENDED_SYS_STATE, 5.0),
            ):
                self._tx(self.codec.set_message_interval(mid, hz))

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
        self._print(f"[{self.sm.phase.value}] {text}")

    def _clear_status(self) -> None:
        if self._status_tty and self._status_len:
            self._print("\r" + " " * self._status_len + "\r", end="")
            self._status_len = 0

    def _say(self, text: str) -> None:
        self._print(text)

    def _print(self, text: str, end: str = "\n") -> None:
        """Console output that can never stop the loop (a closed terminal or pipe)."""
        try:
            print(text, end=end, file=self.status_out, flush=True)
        except (OSError, ValueError):
            pass

    def _status(self, now: float) -> None:
        if self.sm.phase is O.Phase.CONNECT and self._run_start_mono is not None:
            if now - self.last_status_mono >= 5.0:  # a progress line while nothing answers
                if self.last_status_mono > self._run_start_mono:
                    self._say(
                        f"still waiting for vehicle {self.cfg.sysid} on {self.cfg.url} "
                        f"({now - self._run_start_mono:.0f} s)"
                    )
                self.last_status_mono = now
            return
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
            self._print("\r" + line, end="")
            self._status_len = len(line)
        else:
            self._print(line)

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
                self._tx(self.codec.arm_disarm(False))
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
        """Disarm after a refusal, write summary / logs (always closed), build the result."""
        assert self.finish is not None
        try:
            self._clear_status()
            if self.finish.code != O.ExitCode.OK:
                self._ensure_disarmed()
        except Exception as exc:  # noqa: BLE001
            self._note_exception(exc)
        code, message = self.finish.code, self.finish.message
        if code == O.ExitCode.OK and self.first_exception is not None:
            # handed back and landed, but our code raised on the way: not a clean flight
            code = O.ExitCode.INTERNAL_ERROR
            message = f"{message}, but an internal error occurred ({self.first_exception})"
        try:
            self._event(f"exit {int(code)} ({code.name}): {message}")
        except Exception as exc:  # noqa: BLE001
            self._note_exception(exc)
        summary: dict[str, Any] = {
            "exit_code": int(code),
            "exit_name": code.name,
            "message": message,
        }
        try:
            summary = self.summary(code, message)
        except Exception as exc:  # noqa: BLE001
            summary["summary_error"] = self._note_exception(exc)
        finally:
            try:
                self.flog.close()
            except Exception as exc:  # noqa: BLE001
                summary["log_error"] = f"{type(exc).__name__}: {exc}"
        if self.log_dir is not None:
            try:
                self.log_dir.mkdir(parents=True, exist_ok=True)
                write_summary(self.log_dir / "summary.json", summary)
            except OSError as exc:
                self._print(f"cannot write summary.json: {exc}")
        return FlightResult(code, message, summary)

    def summary(self, code: O.ExitCode, message: str) -> dict[str, Any]:
        """The summary.json object (metrics schema of ``sitl-plant sim --json``)."""
        arr = self.flog.arrays()
        onset = self.ref.step_onset_s
        hold = self.ref.pre_step_hold
        m = None
        if onset is not None and hold is not None and arr["t_s"].size:
            m = step_metrics(arr, onset, hold.pos_enu_m, t_end_s=self.t_end_s)
        ch, lh = self.compute_hist, self.loop_hist
        sup = self.sup.cfg

        def ms(v: float | None) -> float | None:
            return None if v is None else v * 1e3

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
            "metrics_note": (
                (None if m else "no telemetry after the step onset")
                if self.flog.decimation == 1
                else f"metrics from every {self.flog.decimation}th row (bounded memory)"
            ),
            "link": {
                "url": self.cfg.url,
                "vehicle_sysid": self.cfg.sysid,
                "autopilot_version": self.sm.version.version_string if self.sm.version else None,
                "params": dict(self.sm.params),
                "thrust_map": {
                    "hover_thrust_norm": self.thrust.hover_thrust_norm,
                    "source": self.thrust.source,
                },
                "setpoints_sent": self.setpoints_sent,
                "interventions": self.interventions,
                "telemetry_rejected": self.tel.rejected,
                "telemetry_duplicates": self.tel.duplicates,
                "estimator_resets": self.tel.estimator_resets,
                "latency_p50_ms": ms(ch.quantile(0.5)),
                "latency_p99_ms": ms(ch.quantile(0.99)),
                "frame_synced": self.trigger.synced,
                "frames_synced": self.trigger.frames_synced,
                "frames_late": self.trigger.frames_late,
                "locked_peer": (
                    list(self.ident.address) if isinstance(self.ident.address, tuple) else None
                ),
                "dropped_foreign_address": self.ident.dropped_foreign_address
                + int(getattr(self.link, "dropped_foreign", 0)),
                "dropped_other_ids": self.ident.dropped_other_ids,
                "rejected_unsigned": int(getattr(self.link, "rejected_unsigned", 0)),
                "send_failures": self.send_failures,
                "exceptions": self.exceptions,
                "first_exception": self.first_exception,
                "log_write_error": self.flog.write_error,
            },
            "latency_guard": {
                "limit_ms": ms(sup.latency_limit_s) if math.isfinite(sup.latency_limit_s) else None,
                "window": sup.latency_window,
                "measured": lh.count,
                "p50_ms": ms(lh.quantile(0.5)),
                "p99_ms": ms(lh.quantile(0.99)),
                "max_ms": ms(lh.max if lh.count else None),
                "invalid_answers": self.timesync_bad,
                "note": None
                if lh.count
                else "the vehicle answered no TIMESYNC: loop latency not measured",
            },
            "tracking": {
                "max_error_m": self.sup.max_track_error_m,
                "bound_m": sup.tracking_error_m,
                "time_s": sup.tracking_time_s,
            },
            "vehicle_messages": [
                {"t_s": t if math.isfinite(t) else None, "severity": sev, "text": text}
                for t, sev, text in self.vehicle_texts
            ],
            "events": [f"{t:.3f} {e}" for t, e in list(self.flog.events)[-200:]],
            "events_dropped": self.flog.events_dropped,
        }


__all__ = [
    "Daemon",
    "DaemonConfig",
    "FlightResult",
    "latency_limit_for",
    "mission_end",
    "offboard_quad_config",
]
