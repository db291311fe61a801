"""Pure MAVLink codec for the offboard link: our dataclasses <-> pymavlink messages <-> bytes.

No sockets, no clock. pymavlink's ``MAVLink(None)`` object is used only as an encoder /
parser; the transport (``autopilot.link.transport``) owns the wire.

SET_ATTITUDE_TARGET (#82) as we send it
---------------------------------------
* ``q`` = (w, x, y, z), rotating body FRD into NED (converted from the thesis's
  FLU->ENU attitude by :func:`autopilot.frames.q_flu_enu_to_frd_ned` only).
* ``thrust`` = normalised collective thrust 0..1 (see :mod:`autopilot.thrust`).
* ``type_mask`` (bits = fields to *ignore*), never 0 and never with bit 64 (throttle):

  =========  =====================================  ===========================
  mask       meaning                                used when
  =========  =====================================  ===========================
  ``0x07``   attitude + thrust, all rates ignored   default (as MAVSDK; PX4 1.14)
  ``0x04``   attitude + roll/pitch-rate FF + thrust ``body_rate_feedforward``
  =========  =====================================  ===========================

  ``0x00`` made PX4 v1.14 publish conflicting attitude and rate setpoints, and some
  versions reject a quaternion with a yaw rate, so yaw rate is always ignored.
"""

from __future__ import annotations

import math
import os
import struct
from dataclasses import dataclass

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

from autopilot import frames  # noqa: E402
from autopilot.types import AttitudeCommand, Quat, Vec3  # noqa: E402

# --------------------------------------------------------------------------- constants
MAV_TYPE_ONBOARD_CONTROLLER = mavlink2.MAV_TYPE_ONBOARD_CONTROLLER  # 18
MAV_AUTOPILOT_PX4 = mavlink2.MAV_AUTOPILOT_PX4  # 12
MAV_AUTOPILOT_INVALID = mavlink2.MAV_AUTOPILOT_INVALID  # 8
#: Our component id (MAV_COMP_ID_ONBOARD_COMPUTER, as PX4 expects for offboard control).
OFFBOARD_COMPONENT_ID = 191
AUTOPILOT_COMPONENT_ID = 1

#: type_mask bits (ATTITUDE_TARGET_TYPEMASK): a set bit means "ignore this field".
TM_IGNORE_ROLL_RATE = 1
TM_IGNORE_PITCH_RATE = 2
TM_IGNORE_YAW_RATE = 4
TM_IGNORE_THROTTLE = 64
TM_IGNORE_ATTITUDE = 128
#: attitude + thrust (rates ignored); the default.
TYPE_MASK_ATTITUDE_THRUST = TM_IGNORE_ROLL_RATE | TM_IGNORE_PITCH_RATE | TM_IGNORE_YAW_RATE
#: attitude + roll/pitch body-rate feed-forward + thrust (yaw rate ignored).
TYPE_MASK_ATTITUDE_RATES_THRUST = TM_IGNORE_YAW_RATE
ALLOWED_TYPE_MASKS = (TYPE_MASK_ATTITUDE_THRUST, TYPE_MASK_ATTITUDE_RATES_THRUST)

MAV_CMD_DO_SET_MODE = mavlink2.MAV_CMD_DO_SET_MODE  # 176
MAV_CMD_COMPONENT_ARM_DISARM = mavlink2.MAV_CMD_COMPONENT_ARM_DISARM  # 400
MAV_CMD_SET_MESSAGE_INTERVAL = mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL  # 511
MAV_CMD_REQUEST_MESSAGE = mavlink2.MAV_CMD_REQUEST_MESSAGE  # 512
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128

MAV_RESULT_ACCEPTED = 0
MAV_RESULT_TEMPORARILY_REJECTED = 1
MAV_RESULT_DENIED = 2
MAV_RESULT_UNSUPPORTED = 3
MAV_RESULT_FAILED = 4
MAV_RESULT_IN_PROGRESS = 5
MAV_RESULT_CANCELLED = 6
MAV_RESULT_NAMES = {
    0: "ACCEPTED",
    1: "TEMPORARILY_REJECTED",
    2: "DENIED",
    3: "UNSUPPORTED",
    4: "FAILED",
    5: "IN_PROGRESS",
    6: "CANCELLED",
}

MAV_LANDED_STATE_UNDEFINED = 0
MAV_LANDED_STATE_ON_GROUND = 1
MAV_LANDED_STATE_IN_AIR = 2

MSG_ID_LOCAL_POSITION_NED = mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED  # 32
MSG_ID_ATTITUDE_QUATERNION = mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION  # 31
MSG_ID_ODOMETRY = mavlink2.MAVLINK_MSG_ID_ODOMETRY  # 331
MSG_ID_EXTENDED_SYS_STATE = mavlink2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE  # 245
MSG_ID_AUTOPILOT_VERSION = mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION  # 148

#: PX4 main / sub modes; custom_mode = main << 16 | sub << 24.
PX4_MODES: dict[str, tuple[int, int]] = {
    "MANUAL": (1, 0),
    "ALTCTL": (2, 0),
    "POSCTL": (3, 0),
    "AUTO.READY": (4, 1),
    "AUTO.TAKEOFF": (4, 2),
    "AUTO.LOITER": (4, 3),
    "AUTO.MISSION": (4, 4),
    "AUTO.RTL": (4, 5),
    "AUTO.LAND": (4, 6),
    "ACRO": (5, 0),
    "OFFBOARD": (6, 0),
    "STABILIZED": (7, 0),
}


def px4_custom_mode(name: str) -> int:
    """Heartbeat ``custom_mode`` of a PX4 mode name (KeyError for an unknown name)."""
    main, sub = PX4_MODES[name]
    return (main << 16) | (sub << 24)


def px4_mode_name(custom_mode: int) -> str:
    """PX4 mode name of a heartbeat ``custom_mode``; ``"UNKNOWN(n)"`` if not a PX4 mode."""
    main = (custom_mode >> 16) & 0xFF
    sub = (custom_mode >> 24) & 0xFF
    for name, (m, s) in PX4_MODES.items():
        if m == main and (s == sub or (s == 0 and m != 4)):
            return name
    return f"UNKNOWN({custom_mode})"


def result_name(result: int) -> str:
    """Readable MAV_RESULT."""
    return MAV_RESULT_NAMES.get(result, f"RESULT_{result}")


# --------------------------------------------------------------------------- typed records
@dataclass(frozen=True, slots=True)
class Heartbeat:
    """A HEARTBEAT, decoded.

    Attributes
    ----------
    sysid, compid : int
        Sender.
    mav_type, autopilot : int
        MAV_TYPE / MAV_AUTOPILOT.
    base_mode, custom_mode, system_status : int
        Raw fields.
    """

    sysid: int
    compid: int
    mav_type: int
    autopilot: int
    base_mode: int
    custom_mode: int
    system_status: int

    @property
    def armed(self) -> bool:
        """base_mode bit MAV_MODE_FLAG_SAFETY_ARMED."""
        return bool(self.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def mode(self) -> str:
        """PX4 mode name."""
        return px4_mode_name(self.custom_mode)


@dataclass(frozen=True, slots=True)
class PositionNed:
    """LOCAL_POSITION_NED: t_boot_s [s], pos_ned_m [m], vel_ned_m_s [m/s], NED."""

    t_boot_s: float
    pos_ned_m: Vec3
    vel_ned_m_s: Vec3


@dataclass(frozen=True, slots=True)
class AttitudeFrd:
    """ATTITUDE_QUATERNION: t_boot_s [s], q_frd_to_ned (w,x,y,z) as received (normalised
    by the telemetry gates once its norm is checked), rate_frd_rad_s [rad/s]."""

    t_boot_s: float
    q_frd_to_ned: Quat
    rate_frd_rad_s: Vec3


@dataclass(frozen=True, slots=True)
class Odometry:
    """ODOMETRY (pose in LOCAL_NED, velocity in NED), converted to SI.

    Attributes
    ----------
    t_boot_s : float
        time_usec / 1e6 [s].
    pos_ned_m, vel_ned_m_s : Vec3
        [m], [m/s], NED (velocity rotated from FRD when ``child_frame_id`` is body FRD).
    q_frd_to_ned : Quat
        (w, x, y, z).
    rate_frd_rad_s : Vec3
        [rad/s], body FRD.
    reset_counter : int
        Estimator reset counter (a change allows a position jump).
    """

    t_boot_s: float
    pos_ned_m: Vec3
    vel_ned_m_s: Vec3
    q_frd_to_ned: Quat
    rate_frd_rad_s: Vec3
    reset_counter: int = 0


@dataclass(frozen=True, slots=True)
class CommandAck:
    """COMMAND_ACK: command id, MAV_RESULT, and the addressee."""

    command: int
    result: int
    target_system: int = 0
    target_component: int = 0


@dataclass(frozen=True, slots=True)
class ParamValue:
    """PARAM_VALUE with PX4's byte-wise integer encoding already undone."""

    name: str
    value: float
    param_type: int


@dataclass(frozen=True, slots=True)
class ExtendedSysState:
    """EXTENDED_SYS_STATE: MAV_LANDED_STATE."""

    landed_state: int


@dataclass(frozen=True, slots=True)
class AutopilotVersion:
    """AUTOPILOT_VERSION: capabilities bit field and flight_sw_version."""

    capabilities: int
    flight_sw_version: int

    @property
    def version_string(self) -> str:
        """'major.minor.patch' of a PX4-style flight_sw_version."""
        v = self.flight_sw_version
        return f"{(v >> 24) & 0xFF}.{(v >> 16) & 0xFF}.{(v >> 8) & 0xFF}"


@dataclass(frozen=True, slots=True)
class BadTelemetry:
    """Telemetry that cannot be used at all (non-finite, zero quaternion): counted."""

    msg_type: str
    t_boot_s: float
    reason: str


@dataclass(frozen=True, slots=True)
class StatusTextChunk:
    """One STATUSTEXT datagram: severity (MAV_SEVERITY), text, multi-chunk id / seq.

    ``last`` is True when the chunk ends the text (NUL inside, or shorter than 50).
    """

    sysid: int
    compid: int
    severity: int
    text: str
    text_id: int = 0
    chunk_seq: int = 0
    last: bool = True


@dataclass(frozen=True, slots=True)
class Timesync:
    """TIMESYNC: tc1 = 0 is a request, else an answer echoing our ``ts1`` [ns]."""

    tc1_ns: int
    ts1_ns: int
    target_system: int = 0


@dataclass(frozen=True, slots=True)
class EstimatorStatus:
    """ESTIMATOR_STATUS: time [s] and ESTIMATOR_STATUS_FLAGS."""

    t_s: float
    flags: int


#: MAV_SEVERITY names (0 = EMERGENCY ... 7 = DEBUG)
SEVERITY_NAMES = ("EMERGENCY", "ALERT", "CRITICAL", "ERROR", "WARNING", "NOTICE", "INFO", "DEBUG")
#: ESTIMATOR_STATUS flags that must stay set while the daemon flies on the estimate
ESTIMATOR_NEEDED_FLAGS = 1 | 2 | 4 | 8 | 32  # attitude, vel horiz/vert, pos horiz rel, vert abs
ESTIMATOR_GPS_GLITCH = 1024
ESTIMATOR_ACCEL_ERROR = 2048


class StatusTextAssembler:
    """Reassembles STATUSTEXT chunks (pure): PX4 splits texts > 50 chars into chunks
    sharing one non-zero ``id`` with ``chunk_seq`` 0, 1, ...; id 0 is a single chunk.

    :meth:`add` returns (severity, full text) when a text is complete, else None. At
    most ``max_pending`` texts are kept incomplete (oldest dropped), each at most
    ``max_chunks`` long, so a hostile sender cannot grow memory.
    """

    def __init__(self, max_pending: int = 8, max_chunks: int = 20):
        self.max_pending, self.max_chunks = max_pending, max_chunks
        self._pending: dict[tuple[int, int, int], list[str]] = {}

    def add(self, c: StatusTextChunk) -> tuple[int, str] | None:
        """Feed one chunk; the complete (severity, text) or None."""
        if c.text_id == 0:
            return c.severity, c.text
        key = (c.sysid, c.compid, c.text_id)
        parts = self._pending.get(key)
        if c.chunk_seq == 0 or parts is None:
            if c.chunk_seq != 0:
                return None  # the start was lost: drop the fragment
            parts = []
            self._pending.pop(key, None)
            self._pending[key] = parts
            while len(self._pending) > self.max_pending:
                self._pending.pop(next(iter(self._pending)))
        if c.chunk_seq != len(parts):
            self._pending.pop(key, None)  # a chunk was lost: drop the text
            return None
        parts.append(c.text)
        if c.last or len(parts) >= self.max_chunks:
            self._pending.pop(key, None)
            return c.severity, "".join(parts)
        return None


@dataclass(frozen=True, slots=True)
class ForeignSetpoint:
    """A setpoint message seen from another (sysid, compid): a second controller."""

    sysid: int
    compid: int
    msg_type: str
    target_system: int


@dataclass(frozen=True, slots=True)
class AttitudeSetpoint:
    """Everything one SET_ATTITUDE_TARGET carries, MAVLink frames.

    Attributes
    ----------
    time_boot_ms : int
        Echo of the telemetry time it answers (lockstep SITL uses it; PX4 ignores it).
    q_frd_to_ned : Quat
        Desired attitude (w, x, y, z), unit, finite.
    body_rate_frd_rad_s : Vec3
        Body-rate feed-forward [rad/s], FRD (ignored per ``type_mask``).
    thrust_norm : float
        Normalised collective thrust in [0, 1].
    type_mask : int
        One of :data:`ALLOWED_TYPE_MASKS`.
    """

    time_boot_ms: int
    q_frd_to_ned: Quat
    body_rate_frd_rad_s: Vec3
    thrust_norm: float
    type_mask: int = TYPE_MASK_ATTITUDE_THRUST

    def __post_init__(self) -> None:
        vals = (*self.q_frd_to_ned, *self.body_rate_frd_rad_s, self.thrust_norm)
        if not all(math.isfinite(v) for v in vals):
            raise ValueError(f"non-finite setpoint {self!r}")
        if not 0.0 <= self.thrust_norm <= 1.0:
            raise ValueError(f"thrust_norm {self.thrust_norm} outside [0, 1]")
        if self.type_mask not in ALLOWED_TYPE_MASKS:
            raise ValueError(f"type_mask {self.type_mask:#x} is not an allowed mask")
        n = math.sqrt(sum(c * c for c in self.q_frd_to_ned))
        if abs(n - 1.0) > 1e-6:
            raise ValueError(f"quaternion {self.q_frd_to_ned} is not unit (|q| = {n})")


# --------------------------------------------------------------------------- setpoint building
@dataclass(frozen=True, slots=True)
class SetpointLimits:
    """Limits every outgoing setpoint is held to.

    Attributes
    ----------
    tilt_max_rad : float
        |phi_d|, |theta_d| limit [rad] (thesis frames).
    thrust_min_n, thrust_max_n : float
        Collective-thrust window [N] before normalisation.
    body_rate_max_rad_s : float
        Feed-forward body-rate magnitude limit [rad/s] per axis.
    """

    tilt_max_rad: float
    thrust_min_n: float
    thrust_max_n: float
    body_rate_max_rad_s: float = 3.0


def _clamp(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else (hi if v > hi else v)


def setpoint_from_command(
    cmd: AttitudeCommand,
    thrust_norm_of: object,
    limits: SetpointLimits,
    time_boot_ms: int,
    fallback_yaw_enu_rad: float,
    hover_thrust_norm: float,
    body_rate_feedforward: bool = False,
) -> tuple[AttitudeSetpoint, list[str]]:
    """Thesis :class:`AttitudeCommand` -> a safe MAVLink :class:`AttitudeSetpoint`.

    ``thrust_norm_of`` is a callable newtons -> [0, 1] (``ThrustMap.thrust_norm``).
    Out-of-limit values are clamped; a non-finite or invalid command is replaced by a
    level attitude at ``fallback_yaw_enu_rad`` and ``hover_thrust_norm``. Every
    intervention is returned as a short event string (empty list: sent as computed).
    """
    events: list[str] = []
    phi, theta, psi = cmd.euler_rad
    thrust_n = cmd.thrust_n
    finite = all(math.isfinite(v) for v in (phi, theta, psi, thrust_n))
    if not cmd.valid or not finite:
        events.append("invalid_command_replaced_by_level_hover")
        return level_setpoint(time_boot_ms, fallback_yaw_enu_rad, hover_thrust_norm), events
    tilt = limits.tilt_max_rad
    if abs(phi) > tilt or abs(theta) > tilt:
        events.append(f"tilt_clamped({math.degrees(phi):.1f},{math.degrees(theta):.1f})deg")
        phi, theta = _clamp(phi, -tilt, tilt), _clamp(theta, -tilt, tilt)
    if not limits.thrust_min_n <= thrust_n <= limits.thrust_max_n:
        events.append(f"thrust_clamped({thrust_n:.2f}N)")
        thrust_n = _clamp(thrust_n, limits.thrust_min_n, limits.thrust_max_n)
    u = float(thrust_norm_of(thrust_n))  # type: ignore[operator]
    if not math.isfinite(u):
        events.append("thrust_norm_non_finite")
        u = hover_thrust_norm
    u = _clamp(u, 0.0, 1.0)
    q_enu = frames.quat_from_euler_zyx(phi, theta, psi)  # eq. 2.9
    q_ned = frames.q_flu_enu_to_frd_ned(q_enu)
    rates_frd: Vec3 = (0.0, 0.0, 0.0)
    mask = TYPE_MASK_ATTITUDE_THRUST
    if body_rate_feedforward:
        rates_flu = frames.body_rates_from_euler_rates((phi, theta, psi), cmd.euler_rate_rad_s)
        if all(math.isfinite(r) for r in rates_flu):
            lim = limits.body_rate_max_rad_s
            rates_frd_c = frames.flu_to_frd(rates_flu)
            rates_frd = (_clamp(rates_frd_c[0], -lim, lim), _clamp(rates_frd_c[1], -lim, lim), 0.0)
            mask = TYPE_MASK_ATTITUDE_RATES_THRUST
        else:
            events.append("rate_feedforward_non_finite_dropped")
    return AttitudeSetpoint(time_boot_ms, q_ned, rates_frd, u, mask), events


def level_setpoint(time_boot_ms: int, yaw_enu_rad: float, thrust_norm: float) -> AttitudeSetpoint:
    """Level attitude at heading ``yaw_enu_rad`` (thesis psi) and ``thrust_norm``."""
    yaw = yaw_enu_rad if math.isfinite(yaw_enu_rad) else 0.0
    u = _clamp(thrust_norm, 0.0, 1.0) if math.isfinite(thrust_norm) else 0.0
    q_ned = frames.q_flu_enu_to_frd_ned(frames.quat_from_euler_zyx(0.0, 0.0, yaw))
    return AttitudeSetpoint(time_boot_ms, q_ned, (0.0, 0.0, 0.0), u, TYPE_MASK_ATTITUDE_THRUST)


# --------------------------------------------------------------------------- encoder
class Codec:
    """Builds outgoing messages and encodes / parses bytes, without any I/O.

    Parameters
    ----------
    source_system, source_component : int
        Our ids (default component 191, the onboard computer).
    target_system, target_component : int
        The vehicle's autopilot.
    """

    def __init__(
        self,
        source_system: int = 245,
        source_component: int = OFFBOARD_COMPONENT_ID,
        target_system: int = 1,
        target_component: int = AUTOPILOT_COMPONENT_ID,
    ):
        self.mav = mavlink2.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
        self.mav.robust_parsing = True
        self.target_system = target_system
        self.target_component = target_component

    # ---- bytes
    def encode(self, msg: mavlink2.MAVLink_message) -> bytes:
        """Serialise one message (MAVLink 2, signed if signing is set up)."""
        buf = bytes(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256
        return buf

    def parse(self, data: bytes) -> list[mavlink2.MAVLink_message]:
        """Every complete message in ``data`` (plus bytes buffered from earlier calls)."""
        msgs = self.mav.parse_buffer(data) or []
        return [m for m in msgs if m.get_type() != "BAD_DATA"]

    # ---- messages
    def heartbeat(self) -> mavlink2.MAVLink_heartbeat_message:
        """Our 1 Hz HEARTBEAT: MAV_TYPE_ONBOARD_CONTROLLER, autopilot INVALID."""
        return mavlink2.MAVLink_heartbeat_message(
            MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, 0, 0, mavlink2.MAV_STATE_ACTIVE, 3
        )

    def set_attitude_target(
        self, sp: AttitudeSetpoint
    ) -> mavlink2.MAVLink_set_attitude_target_message:
        """SET_ATTITUDE_TARGET for a validated :class:`AttitudeSetpoint`."""
        return mavlink2.MAVLink_set_attitude_target_message(
            int(sp.time_boot_ms) & 0xFFFFFFFF,
            self.target_system,
            self.target_component,
            sp.type_mask,
            list(sp.q_frd_to_ned),
            sp.body_rate_frd_rad_s[0],
            sp.body_rate_frd_rad_s[1],
            sp.body_rate_frd_rad_s[2],
            sp.thrust_norm,
        )

    def command_long(
        self, command: int, params: tuple[float, ...] = (), confirmation: int = 0
    ) -> mavlink2.MAVLink_command_long_message:
        """COMMAND_LONG to the autopilot; ``params`` padded with zeros to seven."""
        p = (tuple(float(x) for x in params) + (0.0,) * 7)[:7]
        return mavlink2.MAVLink_command_long_message(
            self.target_system, self.target_component, command, confirmation, *p
        )

    def set_mode(self, mode_name: str) -> mavlink2.MAVLink_command_long_message:
        """MAV_CMD_DO_SET_MODE with the custom-mode bit and PX4 main/sub mode."""
        main, sub = PX4_MODES[mode_name]
        return self.command_long(
            MAV_CMD_DO_SET_MODE, (MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)
        )

    def arm_disarm(self, arm: bool) -> mavlink2.MAVLink_command_long_message:
        """MAV_CMD_COMPONENT_ARM_DISARM (never forced)."""
        return self.command_long(MAV_CMD_COMPONENT_ARM_DISARM, (1.0 if arm else 0.0,))

    def set_message_interval(
        self, msg_id: int, rate_hz: float
    ) -> mavlink2.MAVLink_command_long_message:
        """MAV_CMD_SET_MESSAGE_INTERVAL for ``msg_id`` at ``rate_hz``."""
        return self.command_long(MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, 1e6 / rate_hz))

    def request_message(self, msg_id: int) -> mavlink2.MAVLink_command_long_message:
        """MAV_CMD_REQUEST_MESSAGE (e.g. AUTOPILOT_VERSION)."""
        return self.command_long(MAV_CMD_REQUEST_MESSAGE, (msg_id,))

    def timesync_request(self, ts1_ns: int) -> mavlink2.MAVLink_timesync_message:
        """TIMESYNC request (tc1 = 0); the vehicle answers with its clock in tc1 and ts1 echoed.

        The daemon puts the vehicle time of its newest telemetry in ``ts1_ns``, so
        ``tc1 - ts1`` of the answer is the loop latency on the vehicle clock.
        """
        return mavlink2.MAVLink_timesync_message(0, int(ts1_ns))

    def param_request_read(self, name: str) -> mavlink2.MAVLink_param_request_read_message:
        """PARAM_REQUEST_READ by name."""
        return mavlink2.MAVLink_param_request_read_message(
            self.target_system, self.target_component, name.encode("ascii"), -1
        )


# --------------------------------------------------------------------------- decoder
_INT_PARAM_TYPES = {
    mavlink2.MAV_PARAM_TYPE_UINT8: "<B",
    mavlink2.MAV_PARAM_TYPE_INT8: "<b",
    mavlink2.MAV_PARAM_TYPE_UINT16: "<H",
    mavlink2.MAV_PARAM_TYPE_INT16: "<h",
    mavlink2.MAV_PARAM_TYPE_UINT32: "<I",
    mavlink2.MAV_PARAM_TYPE_INT32: "<i",
}


def param_float_to_value(raw: float, param_type: int) -> float:
    """Undo PX4's byte-wise integer encoding of PARAM_VALUE.param_value."""
    fmt = _INT_PARAM_TYPES.get(param_type)
    if fmt is None:
        return float(raw)
    b = struct.pack("<f", raw)
    return float(struct.unpack(fmt, b[: struct.calcsize(fmt)])[0])


_SETPOINT_TYPES = frozenset(
    {
        "SET_ATTITUDE_TARGET",
        "SET_POSITION_TARGET_LOCAL_NED",
        "SET_POSITION_TARGET_GLOBAL_INT",
        "SET_ACTUATOR_CONTROL_TARGET",
    }
)


def _finite(*vals: float) -> bool:
    return all(math.isfinite(v) for v in vals)


def decode(msg: mavlink2.MAVLink_message) -> object | None:
    """Typed record for the messages the daemon uses, else None.

    Non-finite telemetry (and a zero quaternion) decodes to None (rejected at the
    boundary); :func:`decode_checked` returns a :class:`BadTelemetry` for it instead.
    """
    rec = decode_checked(msg)
    return None if isinstance(rec, BadTelemetry) else rec


def _quat_ok(q: tuple[float, ...]) -> bool:
    return sum(c * c for c in q) > 1e-12


def decode_checked(msg: mavlink2.MAVLink_message) -> object | None:
    """As :func:`decode`, but unusable telemetry gives a :class:`BadTelemetry` record.

    Quaternions are passed on as received (w, x, y, z), *not* normalised: the
    telemetry gates reject a norm outside 1 +- 1e-3 (autopilot/supervisor.py).
    """
    t = msg.get_type()
    if t == "HEARTBEAT":
        return Heartbeat(
            msg.get_srcSystem(),
            msg.get_srcComponent(),
            msg.type,
            msg.autopilot,
            msg.base_mode,
            msg.custom_mode,
            msg.system_status,
        )
    if t == "LOCAL_POSITION_NED":
        if not _finite(msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz):
            return BadTelemetry(t, msg.time_boot_ms * 1e-3, "non-finite position/velocity")
        return PositionNed(msg.time_boot_ms * 1e-3, (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz))
    if t == "ATTITUDE_QUATERNION":
        q = (msg.q1, msg.q2, msg.q3, msg.q4)
        rates = (msg.rollspeed, msg.pitchspeed, msg.yawspeed)
        if not _finite(*q, *rates):
            return BadTelemetry(t, msg.time_boot_ms * 1e-3, "non-finite attitude")
        if not _quat_ok(q):
            return BadTelemetry(t, msg.time_boot_ms * 1e-3, "zero quaternion")
        return AttitudeFrd(msg.time_boot_ms * 1e-3, q, rates)
    if t == "ODOMETRY":
        return _decode_odometry(msg)
    if t == "COMMAND_ACK":
        return CommandAck(
            msg.command,
            msg.result,
            getattr(msg, "target_system", 0),
            getattr(msg, "target_component", 0),
        )
    if t == "PARAM_VALUE":
        name = msg.param_id
        if isinstance(name, bytes):
            name = name.decode("ascii", "replace")
        name = name.rstrip("\x00")
        return ParamValue(
            name, param_float_to_value(msg.param_value, msg.param_type), msg.param_type
        )
    if t == "EXTENDED_SYS_STATE":
        return ExtendedSysState(msg.landed_state)
    if t == "AUTOPILOT_VERSION":
        return AutopilotVersion(msg.capabilities, msg.flight_sw_version)
    if t == "STATUSTEXT":
        text = msg.text
        if isinstance(text, (bytes, bytearray)):
            text = bytes(text).decode("utf-8", "replace")
        return StatusTextChunk(
            msg.get_srcSystem(),
            msg.get_srcComponent(),
            int(msg.severity),
            text.split("\x00", 1)[0],
            int(getattr(msg, "id", 0) or 0),
            int(getattr(msg, "chunk_seq", 0) or 0),
            "\x00" in text or len(text) < 50,
        )
    if t == "TIMESYNC":
        return Timesync(int(msg.tc1), int(msg.ts1), int(getattr(msg, "target_system", 0) or 0))
    if t == "ESTIMATOR_STATUS":
        return EstimatorStatus(msg.time_usec * 1e-6, int(msg.flags))
    if t in _SETPOINT_TYPES:
        return ForeignSetpoint(
            msg.get_srcSystem(), msg.get_srcComponent(), t, getattr(msg, "target_system", 0)
        )
    return None


_MAV_FRAME_BODY_FRD = 12
_MAV_FRAME_LOCAL_FRD = 20
_MAV_FRAME_BODY_NED = 8


def _decode_odometry(msg: mavlink2.MAVLink_message) -> Odometry | None:
    q = tuple(msg.q)
    vals = (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz, *q)
    rates = (msg.rollspeed, msg.pitchspeed, msg.yawspeed)
    if not _finite(*vals, *rates):
        return BadTelemetry("ODOMETRY", msg.time_usec * 1e-6, "non-finite odometry")
    if msg.frame_id not in (mavlink2.MAV_FRAME_LOCAL_NED, 18):  # LOCAL_NED or ESTIM_NED
        return None  # a pose we cannot place in our local NED frame
    q4 = (q[0], q[1], q[2], q[3])
    if not _quat_ok(q4):
        return BadTelemetry("ODOMETRY", msg.time_usec * 1e-6, "zero quaternion")
    vel: Vec3 = (msg.vx, msg.vy, msg.vz)
    if msg.child_frame_id in (_MAV_FRAME_BODY_FRD, _MAV_FRAME_BODY_NED):
        vel = frames.quat_rotate(frames.quat_normalize(q4), vel)  # body FRD velocity -> NED
    return Odometry(
        msg.time_usec * 1e-6,
        (msg.x, msg.y, msg.z),
        vel,
        q4,
        rates,
        getattr(msg, "reset_counter", 0),
    )
