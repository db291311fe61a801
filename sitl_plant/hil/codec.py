"""HIL wire codec: bytes <-> pymavlink messages <-> our dataclasses (pure).

The plant side of PX4's simulator interface (``docs/hil.md``):

* out: HIL_SENSOR (#107), HIL_GPS (#113), HIL_STATE_QUATERNION (#115), HEARTBEAT (#0),
  COMMAND_ACK (#77);
* in: HIL_ACTUATOR_CONTROLS (#93), HEARTBEAT, COMMAND_LONG SET_MESSAGE_INTERVAL (511).

No sockets, no clock, no logging: pymavlink's ``MAVLink(None)`` packs and parses bytes
only (HIL_SENSOR and HIL_ACTUATOR_CONTROLS are packed with ``struct`` into the same
bytes, and datagrams of whole MAVLink 2 frames go straight to pymavlink's ``decode``).
Counters of bad input are returned to the caller (the runner logs them).

Units on the wire (MAVLink common.xml): accel m/s^2 (specific force, body FRD), gyro
rad/s FRD, mag gauss FRD, pressure hPa, temperature degC; HIL_GPS lat/lon degE7, alt mm
AMSL, velocities cm/s NED, cog cdeg, eph/epv cm (PX4 reads them as accuracy, not DOP);
HIL_STATE_QUATERNION quaternion (w, x, y, z) FRD->NED, rates rad/s FRD, velocities cm/s
NED, accelerations mG (body FRD specific force, as Gazebo sends them).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2

from autopilot.config import MotorModel
from autopilot.frames import enu_to_ned, flu_to_frd, ned_to_geodetic, q_flu_enu_to_frd_ned
from autopilot.types import ActuatorControls, GpsSample, Quat, RotorCommand, SensorSample, Vec3

MSG_ID_HEARTBEAT = mavlink2.MAVLINK_MSG_ID_HEARTBEAT
MSG_ID_COMMAND_LONG = mavlink2.MAVLINK_MSG_ID_COMMAND_LONG
MSG_ID_HIL_ACTUATOR_CONTROLS = mavlink2.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS
MSG_ID_HIL_SENSOR = mavlink2.MAVLINK_MSG_ID_HIL_SENSOR
MSG_ID_HIL_GPS = mavlink2.MAVLINK_MSG_ID_HIL_GPS
MSG_ID_HIL_STATE_QUATERNION = mavlink2.MAVLINK_MSG_ID_HIL_STATE_QUATERNION
MAV_CMD_SET_MESSAGE_INTERVAL = mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL  # 511

#: HIL_ACTUATOR_CONTROLS.mode bit that means "armed" (MAV_MODE_FLAG_SAFETY_ARMED)
MODE_FLAG_ARMED = 128
#: HIL_ACTUATOR_CONTROLS.flags bit 0: the autopilot runs in lockstep
FLAG_LOCKSTEP = 1
#: number of motor outputs the plant reads from controls[]
N_MOTORS = 4
G0_M_S2 = 9.80665  # standard gravity, for mG

# The two messages of every lockstep cycle, HIL_SENSOR and HIL_ACTUATOR_CONTROLS, are
# packed directly (250 times a second each): the payload layout and CRC_EXTRA of
# pymavlink's dialect, framed as MAVLink 2 by :meth:`HilEncoder._frame` (byte-identical
# to pymavlink's ``pack``, which tests/test_hil_codec.py checks).
_HIL_SENSOR = mavlink2.MAVLink_hil_sensor_message  # payload "<QfffffffffffffIB"
_HIL_ACTUATOR_CONTROLS = mavlink2.MAVLink_hil_actuator_controls_message  # "<QQ16fB"
_V2_HEADER = struct.Struct("<BBBBBBBHB")  # magic, len, incompat, compat, seq, sys, comp, id
_CRC = struct.Struct("<H")


@dataclass(frozen=True, slots=True)
class GroundTruth:
    """What HIL_STATE_QUATERNION carries, in thesis frames / SI (converted on encode).

    Attributes
    ----------
    pos_enu_m : Vec3
        Position [m] relative to home, ENU.
    vel_enu_m_s : Vec3
        Velocity [m/s], ENU.
    q_flu_to_enu : Quat
        Attitude (w, x, y, z) FLU -> ENU.
    rate_flu_rad_s : Vec3
        Body rates [rad/s], FLU.
    specific_force_flu_m_s2 : Vec3
        Specific force [m/s^2], body FLU.
    """

    pos_enu_m: Vec3
    vel_enu_m_s: Vec3
    q_flu_to_enu: Quat
    rate_flu_rad_s: Vec3
    specific_force_flu_m_s2: Vec3


@dataclass(frozen=True, slots=True)
class DecodedActuators:
    """A HIL_ACTUATOR_CONTROLS after validation.

    Attributes
    ----------
    time_usec : int
        The time_usec it carries (the HIL_SENSOR it answers, in lockstep).
    controls : ActuatorControls
        Sanitised controls: non-finite values replaced by 0, all clamped to [-1, 1].
    n_nonfinite : int
        How many of the 16 values were NaN or infinite.
    n_out_of_range : int
        How many finite values lay outside [-1, 1], or motor values outside [0, 1].
    """

    time_usec: int
    controls: ActuatorControls
    n_nonfinite: int
    n_out_of_range: int


@dataclass(frozen=True, slots=True)
class MessageIntervalRequest:
    """COMMAND_LONG SET_MESSAGE_INTERVAL, decoded.

    Attributes
    ----------
    message_id : int
        Message the request is about.
    interval_us : int
        Requested interval [us]; -1 disables the stream, 0 restores the default.
    """

    message_id: int
    interval_us: int


@dataclass(frozen=True, slots=True)
class DecodeResult:
    """What one chunk of received bytes contained.

    Attributes
    ----------
    messages : list
        Good pymavlink messages, in order.
    n_bad : int
        Frames that failed to decode (bad CRC, bad prefix, truncated datagram, ...).
    """

    messages: list[mavlink2.MAVLink_message]
    n_bad: int


# --------------------------------------------------------------------------- encoding
class HilEncoder:
    """Packs the plant's messages into MAVLink 2 bytes.

    Parameters
    ----------
    system_id, component_id : int
        Our MAVLink address (default 1/200, as PX4's Gazebo-classic plugin sends).
    """

    def __init__(self, system_id: int = 1, component_id: int = 200) -> None:
        self._mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)

    def _pack(self, msg: mavlink2.MAVLink_message) -> bytes:
        """MAVLink 2 bytes of ``msg``; the sequence number advances per message."""
        data = msg.pack(self._mav)
        self._mav.seq = (self._mav.seq + 1) % 256
        return data

    def hil_sensor(self, time_usec: int, s: SensorSample, sensor_id: int = 0) -> bytes:
        """HIL_SENSOR: body FRD, m/s^2, rad/s, gauss, hPa, m, degC (id 0 = primary)."""
        a, g, m = s.accel_frd_m_s2, s.gyro_frd_rad_s, s.mag_frd_gauss
        payload = _HIL_SENSOR.unpacker.pack(
            time_usec, a[0], a[1], a[2], g[0], g[1], g[2], m[0], m[1], m[2],
            s.abs_pressure_hpa, 0.0, s.pressure_alt_m, s.temperature_c,
            s.fields_updated, sensor_id,
        )  # fmt: skip
        return self._frame(_HIL_SENSOR, payload)

    def _frame(self, cls: type[mavlink2.MAVLink_message], payload: bytes) -> bytes:
        """Unsigned MAVLink 2 frame of message class ``cls`` around its packed payload."""
        payload = payload.rstrip(b"\x00") or payload[:1]  # MAVLink 2 trims trailing zeros
        mav = self._mav
        frame = _V2_HEADER.pack(
            mavlink2.PROTOCOL_MARKER_V2, len(payload), 0, 0, mav.seq,
            mav.srcSystem, mav.srcComponent, cls.id & 0xFFFF, cls.id >> 16,
        ) + payload  # fmt: skip
        mav.seq = (mav.seq + 1) % 256
        crc = mavlink2.x25crc(frame[1:])
        crc.accumulate(bytes((cls.crc_extra,)))
        return frame + _CRC.pack(crc.crc)

    def hil_gps(self, time_usec: int, fix: GpsSample) -> bytes:
        """HIL_GPS: degE7, mm AMSL, cm/s NED, cdeg, eph/epv in cm."""
        vn, ve, vd = fix.vel_ned_m_s
        speed = math.hypot(vn, ve)
        # course over ground [cdeg] in [0, 36000); 65535 = unknown (too slow to tell)
        cog_cdeg = 65535
        if speed >= 0.1:
            cog_cdeg = round(math.degrees(math.atan2(ve, vn)) % 360.0 * 100.0) % 36000
        msg = self._mav.hil_gps_encode(
            time_usec,
            fix.fix_type,
            round(fix.lat_deg * 1e7),
            round(fix.lon_deg * 1e7),
            round(fix.alt_msl_m * 1000.0),
            _u16(fix.eph_m * 100.0),
            _u16(fix.epv_m * 100.0),
            _u16(speed * 100.0),
            _i16(vn * 100.0),
            _i16(ve * 100.0),
            _i16(vd * 100.0),
            cog_cdeg,
            fix.satellites,
        )
        return self._pack(msg)

    def hil_state_quaternion(
        self,
        time_usec: int,
        truth: GroundTruth,
        home_lat_deg: float,
        home_lon_deg: float,
        home_alt_m: float,
    ) -> bytes:
        """HIL_STATE_QUATERNION: q FRD->NED, rad/s FRD, degE7, mm, cm/s NED, mG FRD."""
        q = q_flu_enu_to_frd_ned(truth.q_flu_to_enu)
        p, qr, r = flu_to_frd(truth.rate_flu_rad_s)
        lat, lon, alt = ned_to_geodetic(
            enu_to_ned(truth.pos_enu_m), home_lat_deg, home_lon_deg, home_alt_m
        )
        vn, ve, vd = enu_to_ned(truth.vel_enu_m_s)
        ax, ay, az = flu_to_frd(truth.specific_force_flu_m_s2)
        airspeed = _u16(math.sqrt(vn * vn + ve * ve + vd * vd) * 100.0)
        msg = self._mav.hil_state_quaternion_encode(
            time_usec, list(q), p, qr, r,
            round(lat * 1e7), round(lon * 1e7), round(alt * 1000.0),
            _i16(vn * 100.0), _i16(ve * 100.0), _i16(vd * 100.0),
            airspeed, airspeed,
            _i16(ax / G0_M_S2 * 1000.0), _i16(ay / G0_M_S2 * 1000.0), _i16(az / G0_M_S2 * 1000.0),
        )  # fmt: skip
        return self._pack(msg)

    def heartbeat(self) -> bytes:
        """HEARTBEAT of a simulator: MAV_TYPE_GENERIC, MAV_AUTOPILOT_INVALID, active."""
        msg = self._mav.heartbeat_encode(
            mavlink2.MAV_TYPE_GENERIC,
            mavlink2.MAV_AUTOPILOT_INVALID,
            0,
            0,
            mavlink2.MAV_STATE_ACTIVE,
        )
        return self._pack(msg)

    def command_ack(
        self, command: int, result: int, target_system: int, target_component: int
    ) -> bytes:
        """COMMAND_ACK for ``command`` with MAV_RESULT ``result``."""
        msg = self._mav.command_ack_encode(command, result, 0, 0, target_system, target_component)
        return self._pack(msg)

    # Encoders the autopilot side uses: the stand-in autopilots of the tests and
    # benchmark, and anything else that wants to speak the same contract.
    def hil_actuator_controls(
        self, time_usec: int, controls: Sequence[float], armed: bool, lockstep: bool = True
    ) -> bytes:
        """HIL_ACTUATOR_CONTROLS with 16 controls (padded with 0)."""
        c = [float(v) for v in controls][:16]
        c += [0.0] * (16 - len(c))
        mode = (MODE_FLAG_ARMED | 1) if armed else 1
        payload = _HIL_ACTUATOR_CONTROLS.unpacker.pack(
            time_usec, FLAG_LOCKSTEP if lockstep else 0, *c, mode
        )
        return self._frame(_HIL_ACTUATOR_CONTROLS, payload)

    def set_message_interval(
        self, message_id: int, interval_us: int, target_system: int = 1, target_component: int = 0
    ) -> bytes:
        """COMMAND_LONG MAV_CMD_SET_MESSAGE_INTERVAL(message_id, interval_us)."""
        msg = self._mav.command_long_encode(
            target_system, target_component, MAV_CMD_SET_MESSAGE_INTERVAL, 0,
            float(message_id), float(interval_us), 0.0, 0.0, 0.0, 0.0, 0.0,
        )  # fmt: skip
        return self._pack(msg)

    def autopilot_heartbeat(self) -> bytes:
        """The HEARTBEAT PX4 sends on its simulator link (type 0, autopilot 12 = PX4)."""
        msg = self._mav.heartbeat_encode(
            mavlink2.MAV_TYPE_GENERIC, mavlink2.MAV_AUTOPILOT_PX4, 0, 0, mavlink2.MAV_STATE_STANDBY
        )
        return self._pack(msg)


def _i16(v: float) -> int:
    """Round to int16, saturating (and 0 for non-finite)."""
    if not math.isfinite(v):
        return 0
    return max(-32768, min(32767, round(v)))


def _u16(v: float) -> int:
    """Round to uint16 without reaching 65535 (MAVLink's "unknown"), 0 for non-finite."""
    if not math.isfinite(v):
        return 0
    return max(0, min(65534, round(v)))


# --------------------------------------------------------------------------- decoding
class HilDecoder:
    """Parses MAVLink bytes, keeping pymavlink's robust parser state between calls.

    Use :meth:`datagram` for UDP (each datagram must hold whole frames; any trailing
    partial frame is discarded and counted) and :meth:`stream` for TCP (partial frames
    are kept for the next chunk).
    """

    def __init__(self) -> None:
        self._mav = mavlink2.MAVLink(None)
        self._mav.robust_parsing = True

    def stream(self, data: bytes) -> DecodeResult:
        """Feed a chunk of a byte stream (TCP)."""
        msgs = self._mav.parse_buffer(data) or []
        # MAVLink_unknown (an id outside the dialect: no CRC check possible) counts as bad
        good = [
            m
            for m in msgs
            if not isinstance(m, mavlink2.MAVLink_bad_data | mavlink2.MAVLink_unknown)
        ]
        return DecodeResult(good, len(msgs) - len(good))

    def datagram(self, data: bytes) -> DecodeResult:
        """Feed one UDP datagram; a truncated trailing frame counts as one bad frame."""
        frames = _split_v2(data)
        if frames is not None:  # the usual case: pymavlink's decode per frame (CRC checked)
            good: list[mavlink2.MAVLink_message] = []
            for f in frames:
                try:
                    msg = self._mav.decode(f)
                except mavlink2.MAVError:
                    continue
                if not isinstance(msg, mavlink2.MAVLink_bad_data | mavlink2.MAVLink_unknown):
                    good.append(msg)
            return DecodeResult(good, len(frames) - len(good))
        res = self.stream(data)
        if self._mav.buf_len() > 0:
            self._reset()
            return DecodeResult(res.messages, res.n_bad + 1)
        return res

    def _reset(self) -> None:
        self._mav.buf = bytearray()
        self._mav.buf_index = 0
        self._mav.expected_length = mavlink2.HEADER_LEN_V1 + 2


def _split_v2(data: bytes) -> list[bytearray] | None:
    """The frames of a datagram made only of whole, unsigned MAVLink 2 frames; None for
    anything else (MAVLink 1, signed, garbage, truncated: left to pymavlink's parser)."""
    frames = []
    i, n = 0, len(data)
    while i < n:
        if n - i < 12 or data[i] != mavlink2.PROTOCOL_MARKER_V2 or data[i + 2] != 0:
            return None
        j = i + 12 + data[i + 1]
        if j > n:
            return None
        frames.append(bytearray(data[i:j]))
        i = j
    return frames or None


def decode_actuator_controls(msg: mavlink2.MAVLink_message) -> DecodedActuators:
    """HIL_ACTUATOR_CONTROLS -> :class:`DecodedActuators` (non-finite -> 0, clamp [-1, 1]).

    Motor outputs (indices 0..3) are also clamped to [0, 1] when converted to rotor
    speeds (:func:`rotor_command`); they count as out of range here already.
    """
    raw = msg.controls
    motors, others = raw[:N_MOTORS], raw[N_MOTORS:]
    if all(0.0 <= v <= 1.0 for v in motors) and all(-1.0 <= v <= 1.0 for v in others):
        out = raw  # the usual case: every value finite and in range (NaN fails both tests)
        n_nan = n_oor = 0
    else:
        n_nan = n_oor = 0
        out = []
        for i, v in enumerate(raw):
            if not math.isfinite(v):
                n_nan += 1
                out.append(0.0)
                continue
            lo = 0.0 if i < N_MOTORS else -1.0
            if v < lo or v > 1.0:
                n_oor += 1
            out.append(min(1.0, max(-1.0, v)))
    time_usec = int(msg.time_usec)
    controls = ActuatorControls(
        t_s=time_usec * 1e-6,
        controls=tuple(float(v) for v in out),
        armed=bool(msg.mode & MODE_FLAG_ARMED),
        lockstep=bool(msg.flags & FLAG_LOCKSTEP),
    )
    return DecodedActuators(time_usec, controls, n_nan, n_oor)


def rotor_command(
    controls: ActuatorControls, motor_order: Sequence[int], motor: MotorModel
) -> RotorCommand:
    """Motor outputs -> commanded steady-state rotor speeds, thesis rotor order.

    ``motor_order[i]`` is the thesis rotor index (0-based) driven by output ``i``.
    Disarmed means all rotors stopped (0 rpm). Armed, output u in [0, 1] is throttle
    100 u % and Omega = C_R * throttle% + omega_b (Quad-Sim motor model), so every
    command lies in [omega_b, omega_max]. Non-finite values become 0 throttle.
    """
    if len(motor_order) != N_MOTORS or sorted(motor_order) != list(range(N_MOTORS)):
        raise ValueError(f"motor_order must be a permutation of 0..3, got {motor_order!r}")
    if not controls.armed:
        return RotorCommand((0.0, 0.0, 0.0, 0.0))
    omega = [0.0] * N_MOTORS
    saturated = False
    for out_idx, rotor_idx in enumerate(motor_order):
        u = controls.controls[out_idx] if out_idx < len(controls.controls) else 0.0
        if not math.isfinite(u):
            u = 0.0
        if u < 0.0 or u > 1.0:
            saturated = True
            u = min(1.0, max(0.0, u))
        omega[rotor_idx] = motor.omega_from_throttle(u)
    return RotorCommand((omega[0], omega[1], omega[2], omega[3]), saturated=saturated)


def decode_message_interval(msg: mavlink2.MAVLink_message) -> MessageIntervalRequest | None:
    """COMMAND_LONG SET_MESSAGE_INTERVAL -> request; None for any other command or a
    non-finite / non-integral message id."""
    if msg.get_msgId() != MSG_ID_COMMAND_LONG or msg.command != MAV_CMD_SET_MESSAGE_INTERVAL:
        return None
    mid, interval = msg.param1, msg.param2
    if not (math.isfinite(mid) and math.isfinite(interval)) or mid != int(mid) or mid < 0:
        return None
    return MessageIntervalRequest(int(mid), int(interval))


def decode_hil_sensor(msg: mavlink2.MAVLink_message) -> tuple[int, int, SensorSample]:
    """HIL_SENSOR -> (time_usec, id, SensorSample) (for stand-ins and tests)."""
    t = int(msg.time_usec)
    return (
        t,
        int(msg.id),
        SensorSample(
            t_s=t * 1e-6,
            accel_frd_m_s2=(msg.xacc, msg.yacc, msg.zacc),
            gyro_frd_rad_s=(msg.xgyro, msg.ygyro, msg.zgyro),
            mag_frd_gauss=(msg.xmag, msg.ymag, msg.zmag),
            abs_pressure_hpa=msg.abs_pressure,
            pressure_alt_m=msg.pressure_alt,
            temperature_c=msg.temperature,
            fields_updated=int(msg.fields_updated),
        ),
    )


def decode_hil_gps(msg: mavlink2.MAVLink_message) -> tuple[int, GpsSample]:
    """HIL_GPS -> (time_usec, GpsSample) in SI (for stand-ins and tests)."""
    t = int(msg.time_usec)
    return t, GpsSample(
        t_s=t * 1e-6,
        lat_deg=msg.lat * 1e-7,
        lon_deg=msg.lon * 1e-7,
        alt_msl_m=msg.alt * 1e-3,
        vel_ned_m_s=(msg.vn * 0.01, msg.ve * 0.01, msg.vd * 0.01),
        eph_m=msg.eph * 0.01,
        epv_m=msg.epv * 0.01,
        fix_type=int(msg.fix_type),
        satellites=int(msg.satellites_visible),
    )


# --------------------------------------------------------------------------- stand-in autopilot
class ScriptedAutopilot:
    """A pure stand-in for PX4 on the simulator link (tests, benchmarks, demos).

    It behaves as observed on PX4 v1.14.3 (``docs/hil.md``): on the first bytes it
    receives it answers SET_MESSAGE_INTERVAL(HIL_STATE_QUATERNION, 5000 us) and a
    HEARTBEAT; it ignores HIL_SENSOR frames during the first ``boot_us`` of sim time,
    then answers every HIL_SENSOR with id 0 by exactly one HIL_ACTUATOR_CONTROLS with
    the same ``time_usec`` (mode 129 armed / 1 disarmed, flags 1). ``controls``,
    ``armed`` and ``silent`` may be changed between calls.

    Parameters
    ----------
    controls : sequence of float
        Outputs sent in every answer (motors 0..1 in the plant's motor order).
    armed : bool
        Mode bit 128.
    boot_us : int
        Sim time [us] after the first HIL_SENSOR before the first answer.
    stream : bool
        Parse input as a TCP byte stream instead of datagrams.
    """

    def __init__(
        self,
        controls: Sequence[float] = (0.0, 0.0, 0.0, 0.0),
        armed: bool = False,
        boot_us: int = 50_000,
        stream: bool = False,
        system_id: int = 1,
        component_id: int = 1,
    ) -> None:
        self.controls = list(controls)
        self.armed = armed
        self.silent = False
        self.boot_us = boot_us
        self._stream = stream
        self._enc = HilEncoder(system_id, component_id)
        self._dec = HilDecoder()
        self._greeted = False
        self.first_sensor_usec: int | None = None
        self.last_sensor_usec: int | None = None
        self.sensor_count = 0
        self.answered = 0
        self.non_increasing_time = 0
        self.bad_frames = 0
        self.last_sensor: SensorSample | None = None
        self.last_gps: GpsSample | None = None
        self.gps_count = 0
        self.state_count = 0
        self.heartbeats = 0
        self.last_state: mavlink2.MAVLink_message | None = None
        self.command_acks: list[tuple[int, int]] = []

    def greeting(self) -> list[bytes]:
        """What PX4 sends right after connecting (TCP: before any HIL_SENSOR)."""
        self._greeted = True
        return [
            self._enc.set_message_interval(MSG_ID_HIL_STATE_QUATERNION, 5000),
            self._enc.autopilot_heartbeat(),
        ]

    def feed(self, data: bytes) -> list[bytes]:
        """Bytes from the plant -> bytes to send back."""
        res = self._dec.stream(data) if self._stream else self._dec.datagram(data)
        self.bad_frames += res.n_bad
        out = [] if self._greeted else self.greeting()
        for msg in res.messages:
            mid = msg.get_msgId()
            if mid == MSG_ID_HIL_SENSOR:
                t_us, sid, sample = decode_hil_sensor(msg)
                if sid != 0:
                    continue
                if self.last_sensor_usec is not None and t_us <= self.last_sensor_usec:
                    self.non_increasing_time += 1
                if self.first_sensor_usec is None:
                    self.first_sensor_usec = t_us
                self.last_sensor_usec = t_us
                self.last_sensor = sample
                self.sensor_count += 1
                if self.silent or t_us - self.first_sensor_usec < self.boot_us:
                    continue
                out.append(self._enc.hil_actuator_controls(t_us, self.controls, self.armed))
                self.answered += 1
            elif mid == MSG_ID_HIL_GPS:
                self.last_gps = decode_hil_gps(msg)[1]
                self.gps_count += 1
            elif mid == MSG_ID_HIL_STATE_QUATERNION:
                self.last_state = msg
                self.state_count += 1
            elif mid == MSG_ID_HEARTBEAT:
                self.heartbeats += 1
            elif mid == mavlink2.MAVLINK_MSG_ID_COMMAND_ACK:
                self.command_acks.append((int(msg.command), int(msg.result)))
        return out
