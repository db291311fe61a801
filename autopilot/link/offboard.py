"""The offboard hand-over state machine: events in, actions out (pure; no I/O, no clock).

Phases, in order (any phase may end in FAILED with an exit code)::

    CONNECT    wait for the vehicle heartbeat; check autopilot PX4 and the system id
    HANDSHAKE  AUTOPILOT_VERSION, MPC_THR_HOVER, COM_OF_LOSS_T, message intervals;
               wait for usable telemetry; refuse a vehicle that is already armed
    PRESTREAM  stream setpoints for >= prestream_s (monotonic and vehicle time)
    OFFBOARD   DO_SET_MODE OFFBOARD, check the ACK, wait for the heartbeat to confirm
    ARM        ARM, check the ACK, wait for the heartbeat to show armed
    MISSION    fly: stream controller setpoints until MissionDone
    LANDING    DO_SET_MODE AUTO.LAND (or AUTO.LOITER); wait for landed + disarmed
    ABORTING   a failsafe (geofence, signal, link loss, conflict) asked for LAND/LOITER
    DONE / FAILED

Every command is retried a bounded number of times: no ACK within ``ack_timeout_s``
re-sends it; TEMPORARILY_REJECTED re-sends it after ``retry_delay_s``; DENIED,
UNSUPPORTED, FAILED and CANCELLED end the hand-over with a message naming the result.
A refusal before the vehicle is armed ends cleanly (nothing armed); if the vehicle is
seen armed while we fail before the mission, the machine disarms it first.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

from autopilot.link.codec import (
    MAV_AUTOPILOT_PX4,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_SET_MODE,
    MAV_LANDED_STATE_ON_GROUND,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_IN_PROGRESS,
    MAV_RESULT_TEMPORARILY_REJECTED,
    AutopilotVersion,
    CommandAck,
    Heartbeat,
    ParamValue,
    result_name,
)


class ExitCode(enum.IntEnum):
    """Process exit status of ``autopilot fly`` (documented in docs/daemon.md)."""

    OK = 0
    FLIGHT_ABORTED = 1
    USAGE = 2
    NO_VEHICLE = 3
    WRONG_VEHICLE = 4
    OFFBOARD_REFUSED = 5
    ARM_REFUSED = 6
    LINK_LOST = 7
    GEOFENCE = 8
    CONFLICT = 9
    MODE_LOST = 10
    LAND_FAILED = 11
    CONTROLLER_FAULT = 12
    ALREADY_ARMED = 13
    TELEMETRY_IMPLAUSIBLE = 14
    LATENCY = 15
    NOT_FOLLOWING = 16
    INTERNAL_ERROR = 17
    ESTIMATOR_FAULT = 18
    SIGINT = 130
    SIGTERM = 143


class Phase(enum.Enum):
    """Hand-over phase."""

    CONNECT = "connect"
    HANDSHAKE = "handshake"
    PRESTREAM = "prestream"
    OFFBOARD = "offboard"
    ARM = "arm"
    MISSION = "mission"
    LANDING = "landing"
    ABORTING = "aborting"
    DONE = "done"
    FAILED = "failed"


class Stream(enum.Enum):
    """What the daemon streams as SET_ATTITUDE_TARGET."""

    OFF = "off"  # nothing
    IDLE = "idle"  # level attitude, idle thrust (pre-stream, disarmed)
    MISSION = "mission"  # controller output
    HOLD = "hold"  # level attitude at hover thrust (keep-alive / hand-back)


# --------------------------------------------------------------------------- events
@dataclass(frozen=True, slots=True)
class Tick:
    """Periodic poll. now_s: monotonic [s]; vehicle_t_s: telemetry time [s];
    telemetry_ok: a fresh, valid state exists; altitude_m: height above start [m]."""

    now_s: float
    vehicle_t_s: float = float("-inf")
    telemetry_ok: bool = False


@dataclass(frozen=True, slots=True)
class HeartbeatSeen:
    """A vehicle-type heartbeat (any system id) received at ``now_s``."""

    now_s: float
    hb: Heartbeat


@dataclass(frozen=True, slots=True)
class AckReceived:
    """COMMAND_ACK addressed to us."""

    now_s: float
    ack: CommandAck


@dataclass(frozen=True, slots=True)
class ParamReceived:
    """PARAM_VALUE."""

    now_s: float
    param: ParamValue


@dataclass(frozen=True, slots=True)
class VersionReceived:
    """AUTOPILOT_VERSION."""

    now_s: float
    version: AutopilotVersion


@dataclass(frozen=True, slots=True)
class LandedState:
    """EXTENDED_SYS_STATE.landed_state."""

    now_s: float
    landed_state: int


@dataclass(frozen=True, slots=True)
class SetpointSent:
    """A setpoint went out at monotonic ``now_s`` answering telemetry time ``vehicle_t_s``."""

    now_s: float
    vehicle_t_s: float


@dataclass(frozen=True, slots=True)
class LinkDead:
    """No telemetry for a long time while waiting for a hand-back to complete."""

    now_s: float
    age_s: float


@dataclass(frozen=True, slots=True)
class MissionDone:
    """The mission reference has ended."""

    now_s: float


@dataclass(frozen=True, slots=True)
class Abort:
    """A failsafe asks to hand the vehicle to ``mode`` and end with ``code``.

    ``stream`` is what to stream meanwhile (OFF when the link is lost: stop commanding),
    ``wait_landed`` whether to wait for landed + disarmed before finishing.
    """

    now_s: float
    reason: str
    mode: str
    code: ExitCode
    stream: Stream = Stream.HOLD
    wait_landed: bool = False


# --------------------------------------------------------------------------- actions
@dataclass(frozen=True, slots=True)
class SendCommand:
    """Send a command. kind: 'set_mode' (arg mode name), 'arm', 'disarm'."""

    kind: str
    arg: str = ""


@dataclass(frozen=True, slots=True)
class SendRequests:
    """Send the handshake requests (version, params, message intervals). names: params."""

    params: tuple[str, ...]
    version: bool
    intervals: bool


@dataclass(frozen=True, slots=True)
class SetStream:
    """Change what is streamed."""

    stream: Stream


@dataclass(frozen=True, slots=True)
class StartMission:
    """Start the mission clock now (vehicle is in OFFBOARD and armed)."""


@dataclass(frozen=True, slots=True)
class Status:
    """A human-readable status line."""

    text: str


@dataclass(frozen=True, slots=True)
class Finish:
    """The daemon should exit with ``code``; ``message`` says why."""

    code: ExitCode
    message: str


Event = (
    Tick
    | HeartbeatSeen
    | AckReceived
    | ParamReceived
    | VersionReceived
    | LandedState
    | SetpointSent
    | MissionDone
    | Abort
    | LinkDead
)
Action = SendCommand | SendRequests | SetStream | StartMission | Status | Finish


@dataclass(frozen=True, slots=True)
class HandoverConfig:
    """Timeouts and retry bounds of the hand-over (all seconds).

    Attributes
    ----------
    sysid : int
        The vehicle's system id we accept.
    heartbeat_timeout_s : float
        How long to wait for the vehicle's first heartbeat.
    handshake_timeout_s : float
        How long to wait for version / params before going on with defaults.
    telemetry_timeout_s : float
        How long to wait for usable LOCAL_POSITION_NED + ATTITUDE_QUATERNION.
    prestream_s : float
        Minimum setpoint pre-stream before asking for OFFBOARD (PX4 needs > 0.5 s at >= 2 Hz).
    prestream_min_count : int
        Minimum number of pre-streamed setpoints.
    ack_timeout_s, retry_delay_s : float
        COMMAND_ACK wait, and delay before re-sending after TEMPORARILY_REJECTED.
    max_attempts : int
        Attempts per command (first send included). 8: on a link losing 30 % of the
        datagrams each way an attempt (command there, ACK back) works about one time in
        two, and three attempts failed the OFFBOARD request in about one flight in ten of
        the fault campaign; every command we send is idempotent (mode, arm, disarm), and a
        dead link ends the wait sooner through the telemetry timeout.
    confirm_timeout_s : float
        Wait for the heartbeat to confirm a mode change / arming after ACCEPTED.
    land_timeout_s : float
        Wait for landed + disarmed after AUTO.LAND is confirmed (vehicle time).
    wall_cap_factor : float
        The ACK, confirmation and landing waits count **vehicle time** (so a lockstep
        SITL that runs slower than the wall clock is not a failure) but never last more
        than this many times their limit in wall time.
    params : tuple[str, ...]
        Parameters read during the handshake.
    """

    sysid: int = 1
    heartbeat_timeout_s: float = 10.0
    handshake_timeout_s: float = 3.0
    telemetry_timeout_s: float = 5.0
    prestream_s: float = 1.0
    prestream_min_count: int = 20
    ack_timeout_s: float = 1.0
    retry_delay_s: float = 0.5
    max_attempts: int = 8
    confirm_timeout_s: float = 3.0
    land_timeout_s: float = 60.0
    wall_cap_factor: float = 10.0
    params: tuple[str, ...] = ("MPC_THR_HOVER", "COM_OF_LOSS_T")


@dataclass(slots=True)
class _Pending:
    kind: str
    arg: str
    command_id: int
    sent_at: float
    sent_vt: float = float("-inf")  # vehicle time at sending [s]
    attempts: int = 1
    accepted: bool = False
    accepted_at: float = 0.0
    accepted_vt: float = float("-inf")
    retry_at: float | None = None


@dataclass(slots=True)
class Handover:
    """The state machine. Feed it events with :meth:`handle`; execute the actions."""

    cfg: HandoverConfig = field(default_factory=HandoverConfig)
    phase: Phase = Phase.CONNECT
    started_at: float | None = None
    phase_since: float = 0.0
    vehicle: Heartbeat | None = None
    other_sysids: set[int] = field(default_factory=set)
    params: dict[str, float] = field(default_factory=dict)
    version: AutopilotVersion | None = None
    landed_state: int = 0
    pending: _Pending | None = None
    prestream_first_mono: float | None = None
    prestream_first_vehicle: float | None = None
    prestream_count: int = 0
    end_mode: str = "AUTO.LAND"
    abort: Abort | None = None
    land_confirmed_vehicle_t: float | None = None
    last_vehicle_t: float = float("-inf")
    result: Finish | None = None
    _fallback_tried: bool = False

    # ------------------------------------------------------------------ public
    def handle(self, ev: Event) -> list[Action]:
        """Process one event; returns the actions to execute, in order."""
        if self.phase in (Phase.DONE, Phase.FAILED):
            return []
        now = ev.now_s
        if self.started_at is None:
            self.started_at = now
            self.phase_since = now
        out: list[Action] = []
        if isinstance(ev, Tick):
            self.last_vehicle_t = max(self.last_vehicle_t, ev.vehicle_t_s)
            self._on_tick(ev, out)
        elif isinstance(ev, HeartbeatSeen):
            self._on_heartbeat(ev, out)
        elif isinstance(ev, AckReceived):
            self._on_ack(ev, out)
        elif isinstance(ev, ParamReceived):
            self.params[ev.param.name] = ev.param.value
        elif isinstance(ev, VersionReceived):
            self.version = ev.version
        elif isinstance(ev, LandedState):
            self.landed_state = ev.landed_state
            self._check_landed(now, out)
        elif isinstance(ev, SetpointSent):
            self._on_setpoint(ev, out)
        elif isinstance(ev, MissionDone):
            if self.phase is Phase.MISSION:
                out.append(Status(f"mission complete: handing over to {self.end_mode}"))
                self._goto(Phase.LANDING, now)
                self._send(out, "set_mode", self.end_mode, now)
        elif isinstance(ev, Abort):
            self._on_abort(ev, out)
        elif isinstance(ev, LinkDead):
            if self.phase in (Phase.LANDING, Phase.ABORTING):
                code = self.abort.code if self.abort is not None else ExitCode.LINK_LOST
                self._finish(
                    out,
                    code,
                    (f"{self.abort.reason}: " if self.abort is not None else "")
                    + f"no telemetry for {ev.age_s:.1f} s while the vehicle was handed to "
                    f"{self.pending_mode_was()} (last seen mode {self.mode or '?'})",
                    now,
                )
        return out

    @property
    def armed(self) -> bool:
        """Whether the vehicle's last heartbeat showed it armed."""
        return self.vehicle is not None and self.vehicle.armed

    @property
    def mode(self) -> str:
        """The vehicle's PX4 mode from its last heartbeat ('' before any)."""
        return self.vehicle.mode if self.vehicle is not None else ""

    # ------------------------------------------------------------------ internals
    def _goto(self, phase: Phase, now: float) -> None:
        self.phase = phase
        self.phase_since = now

    def _finish(self, out: list[Action], code: ExitCode, msg: str, now: float) -> None:
        self.result = Finish(code, msg)
        self._goto(Phase.DONE if code == ExitCode.OK else Phase.FAILED, now)
        self.pending = None
        out.append(SetStream(Stream.OFF))
        out.append(self.result)

    def _fail_before_flight(self, out: list[Action], code: ExitCode, msg: str, now: float) -> None:
        """Refusal before the mission: make sure nothing is left armed, then finish."""
        if self.armed:
            out.append(Status(f"{msg}; disarming"))
            out.append(SendCommand("disarm"))
        self._finish(out, code, msg, now)

    def _send(self, out: list[Action], kind: str, arg: str, now: float) -> None:
        cid = MAV_CMD_DO_SET_MODE if kind == "set_mode" else MAV_CMD_COMPONENT_ARM_DISARM
        self.pending = _Pending(kind, arg, cid, now, self.last_vehicle_t)
        out.append(SendCommand(kind, arg))

    def _label(self, p: _Pending) -> str:
        return f"{p.kind} {p.arg}".strip()

    # ---- events
    def _on_heartbeat(self, ev: HeartbeatSeen, out: list[Action]) -> None:
        hb, now = ev.hb, ev.now_s
        if hb.sysid != self.cfg.sysid:
            if hb.sysid not in self.other_sysids:
                self.other_sysids.add(hb.sysid)
                out.append(
                    Status(
                        f"ignoring heartbeat from system {hb.sysid} (--sysid is {self.cfg.sysid})"
                    )
                )
            return
        if hb.autopilot != MAV_AUTOPILOT_PX4:
            if self.phase is Phase.CONNECT:
                self._finish(
                    out,
                    ExitCode.WRONG_VEHICLE,
                    f"system {hb.sysid} is not a PX4 autopilot (MAV_AUTOPILOT {hb.autopilot}); "
                    "this daemon only flies PX4",
                    now,
                )
            return
        first = self.vehicle is None
        self.vehicle = hb
        if first and self.phase is Phase.CONNECT:
            out.append(
                Status(f"vehicle {hb.sysid}/{hb.compid}: PX4, mode {hb.mode}, armed={hb.armed}")
            )
            self._goto(Phase.HANDSHAKE, now)
            out.append(SendRequests(self.cfg.params, version=True, intervals=True))
            if not hb.armed:
                # Answer telemetry from now on (a lockstep SITL waits for setpoints);
                # disarmed, PX4 ignores them.
                out.append(SetStream(Stream.IDLE))
            return
        self._check_confirmations(now, out)
        if self.phase is Phase.MISSION:
            if hb.mode != "OFFBOARD":
                self._finish(
                    out,
                    ExitCode.MODE_LOST,
                    f"vehicle left OFFBOARD (now {hb.mode}, armed={hb.armed}): stopped commanding; "
                    "the pilot or PX4's failsafe has the vehicle",
                    now,
                )
            elif not hb.armed:
                self._finish(out, ExitCode.MODE_LOST, "vehicle disarmed during the mission", now)
        self._check_landed(now, out)

    def _on_ack(self, ev: AckReceived, out: list[Action]) -> None:
        p, now, ack = self.pending, ev.now_s, ev.ack
        if p is None or ack.command != p.command_id or p.accepted:
            return
        if ack.result == MAV_RESULT_ACCEPTED:
            p.accepted, p.accepted_at, p.accepted_vt = True, now, self.last_vehicle_t
            out.append(Status(f"{self._label(p)}: ACCEPTED"))
            self._check_confirmations(now, out)
            return
        if ack.result == MAV_RESULT_IN_PROGRESS:
            p.sent_at, p.sent_vt = now, self.last_vehicle_t  # keep waiting
            return
        if ack.result == MAV_RESULT_TEMPORARILY_REJECTED and p.attempts < self.cfg.max_attempts:
            out.append(Status(f"{self._label(p)}: TEMPORARILY_REJECTED, retrying"))
            p.retry_at = now + self.cfg.retry_delay_s
            return
        self._command_failed(out, p, f"{result_name(ack.result)} ({ack.result})", now)

    def _command_failed(self, out: list[Action], p: _Pending, why: str, now: float) -> None:
        self.pending = None
        label = self._label(p)
        if self.phase is Phase.OFFBOARD:
            self._fail_before_flight(
                out, ExitCode.OFFBOARD_REFUSED, f"OFFBOARD refused: {label} -> {why}", now
            )
        elif self.phase is Phase.ARM:
            self._fail_before_flight(
                out, ExitCode.ARM_REFUSED, f"arming refused: ARM -> {why}", now
            )
        elif self.phase is Phase.LANDING:
            self._fallback_or_finish(out, f"{label} -> {why}", ExitCode.LAND_FAILED, now)
        elif self.phase is Phase.ABORTING:
            assert self.abort is not None
            self._fallback_or_finish(
                out, f"{self.abort.reason}: {label} -> {why}", self.abort.code, now
            )
        else:
            out.append(Status(f"{label} -> {why}"))

    def _fallback_or_finish(self, out: list[Action], why: str, code: ExitCode, now: float) -> None:
        """A hand-back mode was refused: try AUTO.LAND once, then give up with a message."""
        if not self._fallback_tried and self.armed:
            self._fallback_tried = True
            other = "AUTO.LAND" if (self.pending_mode_was() != "AUTO.LAND") else "AUTO.LOITER"
            out.append(Status(f"{why}; trying {other}"))
            self._send(out, "set_mode", other, now)
            return
        self._finish(
            out,
            code if code != ExitCode.OK else ExitCode.LAND_FAILED,
            f"{why}; the vehicle did not take a hand-back mode: it will apply PX4's offboard-loss "
            "failsafe (COM_OBL_RC_ACT) once setpoints stop",
            now,
        )

    def pending_mode_was(self) -> str:
        """The hand-back mode asked for last (for the fallback choice)."""
        if self.abort is not None and self.phase is Phase.ABORTING:
            return self.abort.mode
        return self.end_mode

    def _check_confirmations(self, now: float, out: list[Action]) -> None:
        p = self.pending
        if p is None or self.vehicle is None:
            return
        hb = self.vehicle
        if not p.accepted:
            # A lost COMMAND_ACK (UDP) must not abort a hand-over the vehicle has visibly
            # done: the heartbeat showing the requested state counts as acceptance.
            done = (p.kind == "set_mode" and hb.mode == p.arg) or (
                p.kind in ("arm", "disarm") and hb.armed == (p.kind == "arm")
            )
            if not done:
                return
            out.append(Status(f"{self._label(p)}: no COMMAND_ACK, but the heartbeat confirms it"))
            p.accepted, p.accepted_at, p.accepted_vt = True, now, self.last_vehicle_t
        if p.kind == "set_mode" and hb.mode == p.arg:
            self.pending = None
            self._mode_confirmed(p.arg, now, out)
        elif p.kind == "arm" and hb.armed:
            self.pending = None
            out.append(Status("armed in OFFBOARD: mission started"))
            self._goto(Phase.MISSION, now)
            out.append(StartMission())
            out.append(SetStream(Stream.MISSION))
        elif p.kind == "disarm" and not hb.armed:
            self.pending = None

    def _mode_confirmed(self, mode: str, now: float, out: list[Action]) -> None:
        if self.phase is Phase.OFFBOARD and mode == "OFFBOARD":
            self._goto(Phase.ARM, now)
            self._send(out, "arm", "", now)
            return
        if self.phase not in (Phase.LANDING, Phase.ABORTING):
            return
        out.append(Status(f"vehicle in {mode}"))
        if self.abort is None or self.abort.stream is not Stream.OFF:
            out.append(SetStream(Stream.HOLD))  # keep-alive only; PX4 ignores it in AUTO modes
        aborting = self.phase is Phase.ABORTING
        wait = mode == "AUTO.LAND" and (
            not aborting or (self.abort is not None and self.abort.wait_landed)
        )
        if wait:
            self.land_confirmed_vehicle_t = self.last_vehicle_t
            out.append(Status("waiting for landed and disarmed"))
            self._check_landed(now, out)
        else:
            self._finish_handback(out, f"vehicle handed to {mode}", now)

    def _finish_handback(self, out: list[Action], msg: str, now: float) -> None:
        if self.phase is Phase.ABORTING:
            assert self.abort is not None
            self._finish(out, self.abort.code, f"{self.abort.reason}: {msg}", now)
        else:
            self._finish(out, ExitCode.OK, msg, now)

    def _check_landed(self, now: float, out: list[Action]) -> None:
        if self.land_confirmed_vehicle_t is None or self.phase not in (
            Phase.LANDING,
            Phase.ABORTING,
        ):
            return
        if self.landed_state == MAV_LANDED_STATE_ON_GROUND and not self.armed:
            self.land_confirmed_vehicle_t = None
            self._finish_handback(out, "landed and disarmed", now)

    def _on_setpoint(self, ev: SetpointSent, out: list[Action]) -> None:
        if self.phase is not Phase.PRESTREAM:
            return
        if self.prestream_first_mono is None:
            self.prestream_first_mono = ev.now_s
            self.prestream_first_vehicle = ev.vehicle_t_s
        self.prestream_count += 1
        assert self.prestream_first_vehicle is not None
        mono_span = ev.now_s - self.prestream_first_mono
        veh_span = ev.vehicle_t_s - self.prestream_first_vehicle
        c = self.cfg
        if (
            mono_span >= c.prestream_s
            and veh_span >= c.prestream_s
            and self.prestream_count >= c.prestream_min_count
        ):
            out.append(
                Status(
                    f"pre-streamed {self.prestream_count} setpoints over {veh_span:.2f} s: "
                    "requesting OFFBOARD"
                )
            )
            self._goto(Phase.OFFBOARD, ev.now_s)
            self._send(out, "set_mode", "OFFBOARD", ev.now_s)

    def _on_abort(self, ev: Abort, out: list[Action]) -> None:
        now = ev.now_s
        if self.phase is Phase.ABORTING:
            return  # first failsafe wins
        in_flight = self.phase in (Phase.MISSION, Phase.LANDING) or (
            self.phase is Phase.ARM and self.armed
        )
        if not in_flight:
            self._fail_before_flight(out, ev.code, ev.reason, now)
            return
        self.abort = ev
        out.append(Status(f"FAILSAFE: {ev.reason}: requesting {ev.mode}"))
        self._goto(Phase.ABORTING, now)
        out.append(SetStream(ev.stream))
        self._send(out, "set_mode", ev.mode, now)

    def _on_tick(self, ev: Tick, out: list[Action]) -> None:
        now, c = ev.now_s, self.cfg
        assert self.started_at is not None
        in_phase = now - self.phase_since
        if self.phase is Phase.CONNECT:
            if in_phase > c.heartbeat_timeout_s:
                if self.other_sysids:
                    ids = ", ".join(str(i) for i in sorted(self.other_sysids))
                    self._finish(
                        out,
                        ExitCode.WRONG_VEHICLE,
                        f"no heartbeat from system {c.sysid} in {c.heartbeat_timeout_s:.0f} s, but "
                        f"heard system(s) {ids}: wrong --sysid?",
                        now,
                    )
                else:
                    self._finish(
                        out,
                        ExitCode.NO_VEHICLE,
                        f"no vehicle heartbeat in {c.heartbeat_timeout_s:.0f} s: check --connect",
                        now,
                    )
            return
        if self.phase is Phase.HANDSHAKE:
            have_all = all(p in self.params for p in c.params) and self.version is not None
            if (have_all or in_phase > c.handshake_timeout_s) and ev.telemetry_ok:
                missing = [p for p in c.params if p not in self.params]
                if missing or self.version is None:
                    out.append(
                        Status(
                            "handshake incomplete (missing: "
                            f"{', '.join(missing) or 'AUTOPILOT_VERSION'}): using configured values"
                        )
                    )
                if self.armed:
                    self._finish(
                        out,
                        ExitCode.ALREADY_ARMED,
                        "vehicle is already armed: refusing to take over (land and disarm first)",
                        now,
                    )
                    return
                self._goto(Phase.PRESTREAM, now)
                out.append(SetStream(Stream.IDLE))
            elif in_phase > c.handshake_timeout_s + c.telemetry_timeout_s:
                self._finish(
                    out,
                    ExitCode.NO_VEHICLE,
                    "no usable telemetry (LOCAL_POSITION_NED + ATTITUDE_QUATERNION) "
                    "from the vehicle",
                    now,
                )
            return
        if self.phase is Phase.PRESTREAM and in_phase > c.prestream_s + c.telemetry_timeout_s:
            self._fail_before_flight(
                out, ExitCode.NO_VEHICLE, "pre-stream did not complete (no telemetry)", now
            )
            return
        self._tick_pending(now, out)
        if self.land_confirmed_vehicle_t is not None:
            if (
                ev.vehicle_t_s - self.land_confirmed_vehicle_t > c.land_timeout_s
                and in_phase > c.land_timeout_s
            ) or in_phase > c.wall_cap_factor * c.land_timeout_s:
                self.land_confirmed_vehicle_t = None
                code = self.abort.code if self.abort is not None else ExitCode.LAND_FAILED
                self._finish(
                    out,
                    code,
                    f"vehicle not landed and disarmed {c.land_timeout_s:.0f} s after AUTO.LAND "
                    "(it remains in AUTO.LAND)",
                    now,
                )

    def _waited(self, now: float, since: float, since_vt: float, limit_s: float) -> bool:
        """True once ``limit_s`` has passed in vehicle time (and in wall time: a vehicle
        clock running fast cannot hurry us), or ``wall_cap_factor`` times it in wall time.
        Before any telemetry the vehicle clock is unknown and the wall clock counts."""
        wall = now - since
        if wall > self.cfg.wall_cap_factor * limit_s:
            return True
        if wall <= limit_s:
            return False
        if since_vt == float("-inf") or self.last_vehicle_t == float("-inf"):
            return True
        return self.last_vehicle_t - since_vt > limit_s

    def _vehicle_wait(self, since_vt: float) -> str:
        if since_vt == float("-inf") or self.last_vehicle_t == float("-inf"):
            return "vehicle time unknown"
        return f"{self.last_vehicle_t - since_vt:.1f} s vehicle time"

    def _tick_pending(self, now: float, out: list[Action]) -> None:
        p, c = self.pending, self.cfg
        if p is None:
            return
        if p.retry_at is not None:
            if now >= p.retry_at:
                p.retry_at, p.sent_at, p.sent_vt = None, now, self.last_vehicle_t
                p.attempts += 1
                out.append(SendCommand(p.kind, p.arg))
            return
        if p.accepted:
            if self._waited(now, p.accepted_at, p.accepted_vt, c.confirm_timeout_s):
                self._command_failed(
                    out,
                    p,
                    "ACCEPTED but the heartbeat never confirmed it "
                    f"({self._vehicle_wait(p.accepted_vt)}, {now - p.accepted_at:.1f} s wall)",
                    now,
                )
            return
        if self._waited(now, p.sent_at, p.sent_vt, c.ack_timeout_s):
            if p.attempts >= c.max_attempts:
                self._command_failed(out, p, f"no COMMAND_ACK after {p.attempts} attempts", now)
                return
            p.attempts += 1
            p.sent_at, p.sent_vt = now, self.last_vehicle_t
            out.append(
                Status(
                    f"{self._label(p)}: no COMMAND_ACK, retrying ({p.attempts}/{c.max_attempts})"
                )
            )
            out.append(SendCommand(p.kind, p.arg))
