"""The plant process: physics + sensors on one side of PX4's simulator link.

One loop, read top to bottom (:meth:`HilPlant.run`)::

    until stopped:
        wait for a peer (TCP) ..................... sim time frozen
        SENSE   send HIL_SENSOR(t) (+ HIL_GPS, HIL_STATE_QUATERNION, HEARTBEAT when due)
        ACT     get the actuator command for t:
                  boot      (no actuator message yet): none, vehicle held at rest
                  lockstep  the HIL_ACTUATOR_CONTROLS with time_usec == t; while it
                            does not come, sim time stays at t (the frame is re-sent
                            every ``lockstep_timeout_s`` of wall time)
                  realtime  the latest one received; none for 0.2 s => motors stopped
        STEP    physics over one sensor period at ``physics_dt_s`` substeps; t += period
        PACE    sleep to the wall clock (x speed), servicing the link meanwhile

This runner owns the clock, the sockets (through a transport) and the logging; the
physics (:mod:`sitl_plant.dynamics`), the sensors (:mod:`sitl_plant.sensors`) and the
wire codec (:mod:`sitl_plant.hil.codec`) are pure. Bad input (undecodable bytes,
unexpected messages, non-finite or out-of-range controls, a silent peer, a second peer)
is counted in :class:`HilStats` and logged at most once per second per kind.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields, replace

from pymavlink.dialects.v20 import common as mavlink2

from autopilot.config import MotorModel
from autopilot.frames import quat_rotate_inverse
from autopilot.types import RotorCommand
from sitl_plant.dynamics import PlantParams, PlantState, specific_force_flu, step
from sitl_plant.hil import codec
from sitl_plant.sensors import SensorSuite, Truth

LOG = logging.getLogger("sitl_plant.hil")

STOPPED = RotorCommand((0.0, 0.0, 0.0, 0.0))


@dataclass(frozen=True, slots=True)
class RunnerConfig:
    """How the plant loop runs.

    Attributes
    ----------
    sensor_period_us : int
        HIL_SENSOR period [us] = one lockstep physics period (4000 = 250 Hz).
    physics_dt_s : float
        Physics substep [s]; must divide the sensor period.
    lockstep : bool
        PX4 lockstep (wait for the answer to each HIL_SENSOR) or free-running real time.
    speed : float
        Pace = ``speed`` x real time; 0 = as fast as possible (lockstep only).
    state_interval_us : int
        HIL_STATE_QUATERNION period [us] until the autopilot asks otherwise; -1 = off.
    heartbeat_period_s : float
        Our HEARTBEAT period [s] of sim time.
    actuator_timeout_s : float
        Sim time [s] without an actuator message after which the motors stop.
    lockstep_timeout_s : float
        Wall time [s] to wait for the answer to a HIL_SENSOR before re-sending it.
    autopilot_system_id : int
        Accept messages only from this MAVLink system. 0 (default) = learn it from the
        first HEARTBEAT or HIL_ACTUATOR_CONTROLS and then lock to it (a real PX4
        instance N is system N+1); relearned when a new TCP client connects.
    motor_order : tuple[int, ...]
        ``motor_order[i]`` = thesis rotor index (0-based) driven by output ``i``.
    duration_s : float
        Stop after this much sim time [s]; 0 = run until stopped.
    home : (lat_deg, lon_deg, alt_m)
        Home of the ENU origin (for HIL_STATE_QUATERNION).
    """

    sensor_period_us: int = 4000
    physics_dt_s: float = 0.001
    lockstep: bool = True
    speed: float = 1.0
    state_interval_us: int = 20_000
    heartbeat_period_s: float = 1.0
    actuator_timeout_s: float = 0.2
    lockstep_timeout_s: float = 1.0
    autopilot_system_id: int = 0
    motor_order: tuple[int, ...] = (0, 1, 2, 3)
    duration_s: float = 0.0
    home: tuple[float, float, float] = (47.397742, 8.545594, 488.0)

    def __post_init__(self) -> None:
        if not 1000 <= self.sensor_period_us <= 100_000:
            raise ValueError(
                f"sensor_period_us must be in [1000, 100000], got {self.sensor_period_us}"
            )
        n = self.sensor_period_us * 1e-6 / self.physics_dt_s
        if not (self.physics_dt_s > 0.0 and abs(n - round(n)) < 1e-9 and round(n) >= 1):
            raise ValueError(
                f"physics_dt_s {self.physics_dt_s} must divide the sensor period "
                f"{self.sensor_period_us} us"
            )
        if not (math.isfinite(self.speed) and self.speed >= 0.0):
            raise ValueError(f"speed must be >= 0, got {self.speed}")
        if self.speed == 0.0 and not self.lockstep:
            raise ValueError("speed 0 (as fast as possible) needs lockstep")
        if not self.lockstep_timeout_s > 0.0 or not self.actuator_timeout_s > 0.0:
            raise ValueError("timeouts must be > 0")
        if not 0 <= self.autopilot_system_id <= 255:
            raise ValueError(
                f"autopilot_system_id must be in 0..255 (0 = learn), got {self.autopilot_system_id}"
            )

    @property
    def substeps(self) -> int:
        """Physics substeps per sensor period."""
        return round(self.sensor_period_us * 1e-6 / self.physics_dt_s)


@dataclass(slots=True)
class HilStats:
    """Counters of one run (mutable; read them after or during :meth:`HilPlant.run`)."""

    sensor_frames: int = 0
    resent_frames: int = 0
    gps_frames: int = 0
    state_frames: int = 0
    physics_periods: int = 0
    actuator_messages: int = 0
    lockstep_answers: int = 0
    stale_answers: int = 0
    future_answers: int = 0
    lockstep_timeouts: int = 0
    actuator_timeouts: int = 0
    bad_frames: int = 0
    unexpected_messages: int = 0
    wrong_system: int = 0
    nonfinite_controls: int = 0
    out_of_range_controls: int = 0
    not_lockstep_answers: int = 0
    foreign_datagrams: int = 0
    refused_peers: int = 0
    disconnects: int = 0
    send_errors: int = 0

    def as_dict(self) -> dict[str, int]:
        """All counters by name."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


class _OncePerSecond:
    """Log a kind of event at most once per wall second, with the count since."""

    def __init__(self, log: logging.Logger, clock: Callable[[], float]) -> None:
        self._log = log
        self._clock = clock
        self._last: dict[str, float] = {}
        self._pending: dict[str, int] = {}

    def __call__(self, kind: str, detail: str, level: int = logging.WARNING) -> None:
        self._pending[kind] = self._pending.get(kind, 0) + 1
        now = self._clock()
        if now - self._last.get(kind, -math.inf) >= 1.0:
            n = self._pending.pop(kind)
            self._last[kind] = now
            self._log.log(level, "%s (x%d in the last second): %s", kind, n, detail)


class HilPlant:
    """The plant end of the HIL link.

    Parameters
    ----------
    params : PlantParams
        True plant.
    state : PlantState
        Initial state (its ``t_s`` is replaced by the sim clock).
    sensors : SensorSuite
        Sensor models (seeded).
    motor : MotorModel
        Throttle -> rotor-speed model used to read HIL_ACTUATOR_CONTROLS.
    transport : UdpClient | TcpServer | CallbackTransport
        The byte link (see :mod:`sitl_plant.hil.transport`).
    config : RunnerConfig
        Loop settings.
    on_period : callable, optional
        ``on_period(time_usec, state, rotor_cmd)`` after each physics period (tests,
        logging). Must be quick.
    clock, sleep : callables
        Wall clock [s] and sleep, injectable for tests.
    """

    def __init__(
        self,
        params: PlantParams,
        state: PlantState,
        sensors: SensorSuite,
        motor: MotorModel,
        transport,
        config: RunnerConfig = RunnerConfig(),
        on_period: Callable[[int, PlantState, RotorCommand], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
        log: logging.Logger = LOG,
    ) -> None:
        self.params = params
        self.sensors = sensors
        self.motor = motor
        self.transport = transport
        self.cfg = config
        self.on_period = on_period
        self._clock = clock
        self._sleep = sleep
        self._log = log
        self._warn = _OncePerSecond(log, clock)
        self._enc = codec.HilEncoder()
        self._dec = codec.HilDecoder()
        self.stats = HilStats()
        # sim clock: integer microseconds; the first HIL_SENSOR carries one period
        self.time_usec = config.sensor_period_us
        # wire time = time_usec - this: each new TCP client sees time_usec start at one
        # period, as a freshly booted PX4 expects (the plant's own clock runs on)
        self.wire_offset_usec = 0
        self._clients = 0
        self.state = replace(state, t_s=self.time_usec * 1e-6)
        self.phase = "boot"  # boot -> lockstep | realtime
        self.rotor_cmd = STOPPED
        self._last_act_usec: int | None = None  # sim time of the last actuator message
        self._latest: codec.DecodedActuators | None = None
        self._answer: codec.DecodedActuators | None = None
        self._state_interval_us = config.state_interval_us
        self._next_state_usec = self.time_usec
        self._next_heartbeat_usec = self.time_usec
        self._peer_seen = False
        # the autopilot's system id: configured, or learned from its first HEARTBEAT /
        # HIL_ACTUATOR_CONTROLS (None until then); other messages wait in _unverified
        self.autopilot_sysid: int | None = config.autopilot_system_id or None
        self._unverified: list[mavlink2.MAVLink_message] = []
        self._peer_generation = getattr(transport, "generation", 0)
        self._pace_wall0: float | None = None
        self._pace_sim0 = 0
        self._pace_speed = 0.0
        self._substeps = config.substeps

    # ================================================================= the loop
    def run(self, stop: threading.Event | None = None) -> int:
        """Run until ``stop`` is set or ``duration_s`` of sim time; returns 0."""
        stop = stop or threading.Event()
        end_usec = math.inf if self.cfg.duration_s <= 0 else self._usec(self.cfg.duration_s)
        self._log.info(
            "plant up: %s, sensors every %d us, physics %g s, %s, speed %s",
            type(self.transport).__name__,
            self.cfg.sensor_period_us,
            self.cfg.physics_dt_s,
            "lockstep" if self.cfg.lockstep else "real time",
            self.cfg.speed or "max",
        )
        while not stop.is_set() and self.time_usec < end_usec:
            if not self._wait_for_peer(stop):
                continue
            frame = self._sense()
            cmd = self._act(frame, stop)
            if cmd is None:  # stopped or peer gone while waiting: t is not advanced
                continue
            self._step(cmd)
            self._pace(stop)
        self._sync_link_counters()
        self._log.info("plant stopped at t=%.3f s: %s", self.time_usec * 1e-6, self.stats.as_dict())
        return 0

    # ----------------------------------------------------------------- wait for a peer
    def _wait_for_peer(self, stop: threading.Event) -> bool:
        """TCP: accept a client (sim time frozen meanwhile). UDP is always ready."""
        t = self.transport
        if t.ready and not self._new_peer():
            return True
        if not t.ready:
            self._service(t.recv(0.1))
            self._pace_wall0 = None
            if not t.ready:
                self._say_still_waiting(t)
                return False
        self._waiting_since = None
        # a new TCP client: it boots afresh, its clock starting at one sensor period
        self._peer_generation = getattr(t, "generation", 0)
        self._clients += 1
        if self._clients > 1:
            self.wire_offset_usec = self.time_usec - self.cfg.sensor_period_us
        self._log.info(
            "autopilot connected from %s (its time_usec starts at %d us)",
            getattr(t, "peer", "?"),
            self.time_usec - self.wire_offset_usec,
        )
        self._enter_boot()
        return not stop.is_set()

    def _say_still_waiting(self, t: object, every_s: float = 5.0) -> None:
        """A log line every ``every_s`` of wall time while no autopilot is connected."""
        now = time.monotonic()
        first = getattr(self, "_waiting_since", None)
        if first is None:
            self._waiting_since = self._waiting_said = now
            return
        if now - self._waiting_said >= every_s:
            self._waiting_said = now
            srv = getattr(t, "_srv", None)
            if srv is not None:
                host, port = srv.getsockname()[:2]
                where = f"TCP {host}:{port}"
            else:
                where = type(t).__name__
            self._log.info("still waiting for an autopilot on %s (%.0f s)", where, now - first)

    def _new_peer(self) -> bool:
        return getattr(self.transport, "generation", 0) != self._peer_generation

    def _enter_boot(self) -> None:
        self.phase = "boot"
        self._latest = None
        self._answer = None
        self._last_act_usec = None
        self._dec = codec.HilDecoder()
        self._peer_seen = False
        if not self.cfg.autopilot_system_id:  # a new client may be another PX4 instance
            self.autopilot_sysid = None
            self._unverified.clear()
        self._state_interval_us = self.cfg.state_interval_us
        self._pace_wall0 = None

    # ----------------------------------------------------------------- SENSE
    def _sense(self) -> bytes:
        """Sample the sensors at the current sim time and send the frame's messages.

        One datagram (or one TCP write) per frame: HIL_GPS and HIL_STATE_QUATERNION when
        due, HEARTBEAT when due, and HIL_SENSOR last, so that when the autopilot reacts
        to HIL_SENSOR the GPS fix and ground truth of the same instant are already in.
        Returns the HIL_SENSOR bytes (re-sent alone if its answer does not come).
        """
        t_us = self.time_usec - self.wire_offset_usec  # on the wire
        truth = self._truth()
        parts: list[bytes] = []
        fix = self.sensors.gps(truth)
        if fix is not None:
            parts.append(self._enc.hil_gps(t_us, fix))
            self.stats.gps_frames += 1
        if self._state_interval_us > 0 and self.time_usec >= self._next_state_usec:
            gt = codec.GroundTruth(
                truth.pos_enu_m,
                truth.vel_enu_m_s,
                truth.q_flu_to_enu,
                truth.rate_flu_rad_s,
                truth.specific_force_flu_m_s2,
            )
            parts.append(self._enc.hil_state_quaternion(t_us, gt, *self.cfg.home))
            self.stats.state_frames += 1
            self._next_state_usec = max(
                self._next_state_usec + self._state_interval_us, self.time_usec + 1
            )
        if self.time_usec >= self._next_heartbeat_usec:
            parts.append(self._enc.heartbeat())
            self._next_heartbeat_usec = self.time_usec + self._usec(self.cfg.heartbeat_period_s)
        frame = self._enc.hil_sensor(t_us, self.sensors.sample(truth))
        parts.append(frame)
        self._send(b"".join(parts))
        self.stats.sensor_frames += 1
        return frame

    def _truth(self) -> Truth:
        s = self.state
        if self.phase == "boot":  # held at rest: the "hand" carries the weight, so the
            # specific force is gravity's reaction (0, 0, +g) ENU, seen in the body
            f = quat_rotate_inverse(s.q_flu_to_enu, (0.0, 0.0, self.params.airframe.gravity_m_s2))
            return Truth(self.time_usec * 1e-6, s.pos_enu_m, (0.0, 0.0, 0.0), s.q_flu_to_enu,
                         (0.0, 0.0, 0.0), f)  # fmt: skip
        return Truth(
            self.time_usec * 1e-6,
            s.pos_enu_m,
            s.vel_enu_m_s,
            s.q_flu_to_enu,
            s.rate_flu_rad_s,
            specific_force_flu(self.params, s),
        )

    # ----------------------------------------------------------------- ACT
    def _act(self, frame: bytes, stop: threading.Event) -> RotorCommand | None:
        """The rotor command for the coming period, or None to not advance time."""
        if self.phase == "boot":
            self._service_until(self._pace_deadline(boot=True), stop)
            if self._latest is None:
                return STOPPED  # still booting: free-run, vehicle at rest
            self.phase = "lockstep" if self.cfg.lockstep else "realtime"
            self._log.info(
                "first actuator message (t=%.3f s): %s", self.time_usec * 1e-6, self.phase
            )
            if self.phase == "realtime":
                return self._command_from(self._latest)
            # fall through: the answer to the frame just sent must still come
        if self.phase == "lockstep":
            return self._await_answer(frame, stop)
        # real time: take whatever arrived before the period's deadline
        self._service_until(self._pace_deadline(), stop)
        return self._command_from(self._latest)

    def _await_answer(self, frame: bytes, stop: threading.Event) -> RotorCommand | None:
        """Lockstep: block (bounded, re-sending) until the answer to ``frame`` arrives."""
        t_us = self.time_usec
        sent_at = self._clock()
        while not stop.is_set():
            a = self._answer
            if a is not None and a.time_usec == t_us:
                self.stats.lockstep_answers += 1
                return self._command_from(a)
            if not self.transport.ready or self._new_peer():
                return None  # peer gone or replaced (TCP): re-boot with the next client
            now = self._clock()
            if now - sent_at >= self.cfg.lockstep_timeout_s:
                self.stats.lockstep_timeouts += 1
                self._warn(
                    "silent autopilot",
                    f"no HIL_ACTUATOR_CONTROLS for t={t_us} us after "
                    f"{self.cfg.lockstep_timeout_s:g} s; sim time held, frame re-sent",
                )
                self._send(frame)
                self.stats.resent_frames += 1
                sent_at = now
            self._service(self.transport.recv(min(0.05, self.cfg.lockstep_timeout_s)))
        return None

    def _command_from(self, a: codec.DecodedActuators | None) -> RotorCommand:
        """Rotor speeds from the latest actuator message; stopped if none is fresh."""
        if a is None or self._last_act_usec is None:
            return STOPPED
        age_s = (self.time_usec - self._last_act_usec) * 1e-6
        if age_s > self.cfg.actuator_timeout_s:
            if self.rotor_cmd != STOPPED:
                self.stats.actuator_timeouts += 1
                self._warn(
                    "actuator timeout", f"no actuator message for {age_s:.3f} s: motors stopped"
                )
            return STOPPED
        return codec.rotor_command(a.controls, self.cfg.motor_order, self.motor)

    # ----------------------------------------------------------------- STEP
    def _step(self, cmd: RotorCommand) -> None:
        """Advance physics by one sensor period (held at rest while booting)."""
        self.rotor_cmd = cmd
        self.time_usec += self.cfg.sensor_period_us
        if self.phase == "boot":
            self.state = replace(self.state, t_s=self.time_usec * 1e-6)
        else:  # state.t_s follows the substeps (equal to time_usec up to float rounding)
            s = self.state
            for _ in range(self._substeps):
                s = step(self.params, s, cmd, self.cfg.physics_dt_s)
            self.state = s
            self.stats.physics_periods += 1
        if self.on_period is not None:
            self.on_period(self.time_usec, self.state, cmd)

    # ----------------------------------------------------------------- PACE
    def _pace_deadline(self, boot: bool = False, ahead: bool = True) -> float:
        """Wall time at which the next frame is due (``ahead``: the one after the
        frame of the current sim time). Booting always runs at >= real time pace, so
        that a booting autopilot is not flooded."""
        speed = self.cfg.speed if self.cfg.speed > 0 else (1.0 if boot else 0.0)
        now = self._clock()
        if speed <= 0.0:
            return now
        if self._pace_wall0 is None or self._pace_speed != speed:
            self._pace_wall0, self._pace_sim0, self._pace_speed = now, self.time_usec, speed
        frame_usec = self.time_usec + (self.cfg.sensor_period_us if ahead else 0)
        due = self._pace_wall0 + (frame_usec - self._pace_sim0) * 1e-6 / speed
        if due < now - 0.5:  # far behind (debugger, overload): re-anchor, no burst
            self._pace_wall0, self._pace_sim0 = now, self.time_usec
            due = now
        return due

    def _pace(self, stop: threading.Event) -> None:
        """Lockstep only: keep to ``speed`` x real time (no-op at speed 0)."""
        if self.phase == "lockstep" and self.cfg.speed > 0.0:
            self._service_until(self._pace_deadline(ahead=False), stop)

    def _service_until(self, deadline: float, stop: threading.Event) -> None:
        """Handle incoming messages until the wall ``deadline`` (at least one poll)."""
        while True:
            self._service(self.transport.recv(max(0.0, deadline - self._clock())))
            if stop.is_set() or self._clock() >= deadline:
                return

    # ----------------------------------------------------------------- incoming
    def _service(self, chunks: Sequence[bytes]) -> None:
        """Decode and dispatch received bytes."""
        for data in chunks:
            res = self._dec.stream(data) if self.transport.stream else self._dec.datagram(data)
            if res.n_bad:
                self.stats.bad_frames += res.n_bad
                self._warn(
                    "undecodable input", f"{res.n_bad} bad MAVLink frame(s) in {len(data)} bytes"
                )
            for msg in res.messages:
                self._handle(msg)
        self._sync_link_counters()

    #: messages that teach the plant the autopilot's system id (cfg.autopilot_system_id 0)
    _IDENTIFYING = (codec.MSG_ID_HIL_ACTUATOR_CONTROLS, codec.MSG_ID_HEARTBEAT)
    #: messages from a not yet identified sender kept until the id is known
    _MAX_UNVERIFIED = 16

    def _handle(self, msg: mavlink2.MAVLink_message) -> None:
        src = msg.get_srcSystem()
        if self.autopilot_sysid is None:
            if msg.get_msgId() not in self._IDENTIFYING:
                # e.g. PX4's SET_MESSAGE_INTERVAL, sent before its first HEARTBEAT: not
                # acted on before the sender is known, replayed if it turns out to be it
                if len(self._unverified) < self._MAX_UNVERIFIED:
                    self._unverified.append(msg)
                else:
                    self.stats.unexpected_messages += 1
                    self._warn(
                        "unidentified sender",
                        f"{msg.get_type()} from system {src} before any HEARTBEAT or "
                        "HIL_ACTUATOR_CONTROLS: ignored",
                    )
                return
            self.autopilot_sysid = src
            self._log.info(
                "autopilot system id %d learned from its first %s; messages from other "
                "systems are ignored from now on",
                src,
                msg.get_type(),
            )
            held, self._unverified = self._unverified, []
            for m in held:
                self._handle(m)
        if src != self.autopilot_sysid:
            self.stats.wrong_system += 1
            self._warn(
                "wrong system id",
                f"{msg.get_type()} from system {src}, expected {self.autopilot_sysid}",
            )
            return
        if not self._peer_seen:
            self._peer_seen = True
            self._log.info("autopilot is talking (first message %s)", msg.get_type())
            self._send(self._enc.heartbeat())  # answer the autopilot's first message
        mid = msg.get_msgId()
        if mid == codec.MSG_ID_HIL_ACTUATOR_CONTROLS:
            self._on_actuators(codec.decode_actuator_controls(msg))
        elif mid == codec.MSG_ID_COMMAND_LONG:
            self._on_command(msg)
        elif mid == codec.MSG_ID_HEARTBEAT:
            pass
        else:
            self.stats.unexpected_messages += 1
            self._warn("unexpected message", f"{msg.get_type()} ignored", logging.INFO)

    def _on_actuators(self, a: codec.DecodedActuators) -> None:
        self.stats.actuator_messages += 1
        if self.wire_offset_usec:  # compare on the plant's clock from here on
            a = replace(a, time_usec=a.time_usec + self.wire_offset_usec)
        if a.n_nonfinite:
            self.stats.nonfinite_controls += a.n_nonfinite
            self._warn(
                "non-finite controls", f"{a.n_nonfinite} value(s) at t={a.time_usec} us read as 0"
            )
        if a.n_out_of_range:
            self.stats.out_of_range_controls += a.n_out_of_range
            self._warn(
                "controls out of range",
                f"{a.n_out_of_range} value(s) at t={a.time_usec} us clamped",
            )
        if self.cfg.lockstep and not a.controls.lockstep:
            self.stats.not_lockstep_answers += 1
            self._warn(
                "autopilot not in lockstep", "flags bit 0 clear; run the plant with --no-lockstep"
            )
        if a.time_usec > self.time_usec:
            self.stats.future_answers += 1
            self._warn(
                "answer from the future", f"time_usec {a.time_usec} > sim time {self.time_usec}"
            )
            return
        if self.phase == "lockstep" and a.time_usec < self.time_usec:
            self.stats.stale_answers += 1  # e.g. answers to frames sent while booting
        self._latest = a
        self._last_act_usec = self.time_usec
        if a.time_usec == self.time_usec:
            self._answer = a

    def _on_command(self, msg: mavlink2.MAVLink_message) -> None:
        req = codec.decode_message_interval(msg)
        if req is None:
            result = mavlink2.MAV_RESULT_UNSUPPORTED
        elif req.message_id == codec.MSG_ID_HIL_STATE_QUATERNION:
            if req.interval_us == 0:
                self._state_interval_us = self.cfg.state_interval_us
            elif req.interval_us < 0:
                self._state_interval_us = -1
            else:
                self._state_interval_us = max(self.cfg.sensor_period_us, req.interval_us)
            self._next_state_usec = self.time_usec
            self._log.info("HIL_STATE_QUATERNION interval set to %d us", self._state_interval_us)
            result = mavlink2.MAV_RESULT_ACCEPTED
        else:
            result = mavlink2.MAV_RESULT_UNSUPPORTED
        self._send(
            self._enc.command_ack(msg.command, result, msg.get_srcSystem(), msg.get_srcComponent())
        )

    # ----------------------------------------------------------------- helpers
    def _send(self, data: bytes) -> None:
        if not self.transport.send(data):
            self._sync_link_counters()

    def _sync_link_counters(self) -> None:
        c = self.transport.counters
        for name in ("foreign_datagrams", "refused_peers", "disconnects", "send_errors"):
            new = getattr(c, name)
            old = getattr(self.stats, name)
            if new != old:
                setattr(self.stats, name, new)
                if name != "send_errors":
                    self._warn(name.replace("_", " "), f"{new - old} more (total {new})")

    @staticmethod
    def _usec(t_s: float) -> int:
        return round(t_s * 1e6)


# ===================================================================== stand-in autopilot
def run_standin_autopilot(
    autopilot: codec.ScriptedAutopilot,
    transport,
    stop: threading.Event,
    poll_s: float = 0.05,
) -> int:
    """Serve a :class:`~sitl_plant.hil.codec.ScriptedAutopilot` over a transport until
    ``stop``: every received chunk is fed to it and its replies are sent back.

    ``transport`` is the autopilot's end of the link: ``UdpServer`` (bound where the
    plant sends) or a connected ``TcpClient`` (its greeting is sent on connect, as PX4
    does). Returns 0.
    """
    if transport.stream and transport.ready:
        for data in autopilot.greeting():
            transport.send(data)
    while not stop.is_set():
        for chunk in transport.recv(poll_s):
            for reply in autopilot.feed(chunk):
                transport.send(reply)
    return 0
