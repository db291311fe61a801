"""Telemetry toward the offboard/GCS links: stream scheduling and message building (pure).

Rates are PX4's onboard-link defaults (``/work/shared/reference`` log, notes part B),
counted in sim time. ``SET_MESSAGE_INTERVAL`` changes them (PX4 refuses HEARTBEAT with
FAILED, as the reference log shows); ``REQUEST_MESSAGE`` sends one copy.

Field conventions follow MAVLink/PX4: NED/FRD, quaternions (w, x, y, z) FRD->NED,
degE7, mm, cm/s, cdeg. Every conversion from the thesis frames goes through
:mod:`autopilot.frames`. No sockets and no clock: messages are pymavlink objects built
from a :class:`Snapshot`; the runner packs and sends them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink2

from autopilot.frames import (
    enu_to_ned,
    euler_enu_to_ned,
    flu_to_frd,
    ned_to_geodetic,
    q_flu_enu_to_frd_ned,
)
from autopilot.types import SensorSample, Vec3, VehicleState

M = mavlink2

#: Default onboard stream rates [Hz] (PX4 v1.14.3 "onboard" mavlink mode).
DEFAULT_RATES_HZ: dict[int, float] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 100.0,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
    M.MAVLINK_MSG_ID_HIGHRES_IMU: 50.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 50.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
    M.MAVLINK_MSG_ID_ODOMETRY: 30.0,
    M.MAVLINK_MSG_ID_ALTITUDE: 10.0,
    M.MAVLINK_MSG_ID_ATTITUDE_TARGET: 10.0,
    M.MAVLINK_MSG_ID_VFR_HUD: 10.0,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 5.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 5.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    M.MAVLINK_MSG_ID_ESTIMATOR_STATUS: 1.0,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
    M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 10.0,
    M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 10.0,
}

#: Default GCS stream rates [Hz] (PX4 v1.14.3 "normal" mavlink mode, measured on the
#: bundled SIH's 18570+N link: the attitude/position/target/output streams at 50 Hz,
#: VFR_HUD 4 Hz, status 1 Hz; no HIGHRES_IMU, ODOMETRY or SYSTEM_TIME).
GCS_RATES_HZ: dict[int, float] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 50.0,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
    M.MAVLINK_MSG_ID_ATTITUDE_TARGET: 50.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 50.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 50.0,
    M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 50.0,
    M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 50.0,
    M.MAVLINK_MSG_ID_VFR_HUD: 4.0,
    M.MAVLINK_MSG_ID_ALTITUDE: 1.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    M.MAVLINK_MSG_ID_ESTIMATOR_STATUS: 0.5,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
}
#: rate profile per link name (others: the onboard profile)
LINK_RATES_HZ: dict[str, dict[int, float]] = {"offboard": DEFAULT_RATES_HZ, "gcs": GCS_RATES_HZ}

#: Messages built from the attitude/position estimate: never sent before it exists.
STATE_MSGS = frozenset(
    {
        M.MAVLINK_MSG_ID_ATTITUDE,
        M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
        M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
        M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
        M.MAVLINK_MSG_ID_ODOMETRY,
        M.MAVLINK_MSG_ID_ALTITUDE,
        M.MAVLINK_MSG_ID_VFR_HUD,
    }
)

#: Messages REQUEST_MESSAGE / SET_MESSAGE_INTERVAL know about (plus AUTOPILOT_VERSION).
KNOWN_STREAMS = (
    frozenset(DEFAULT_RATES_HZ) | frozenset(GCS_RATES_HZ) | {M.MAVLINK_MSG_ID_AUTOPILOT_VERSION}
)

#: AUTOPILOT_VERSION.capabilities: PX4's 0xECFF minus what we do not implement (FTP,
#: RESERVED3, FLIGHT_TERMINATION, fence, rally), = 0x20DF: MISSION_FLOAT | PARAM_FLOAT |
#: MISSION_INT | COMMAND_INT | PARAM_ENCODE_BYTEWISE | SET_ATTITUDE_TARGET |
#: SET_POSITION_TARGET_LOCAL_NED | MAVLINK2.
CAPABILITIES = 0xECFF & ~(0x20 | 0x400 | 0x800 | 0x4000 | 0x8000)
#: longest STATUSTEXT text sent (PX4's mavlink_log text buffer: 127 characters)
MAX_STATUSTEXT_BYTES = 127
#: AUTOPILOT_VERSION.flight_sw_version of PX4 v1.14.3 (as in the reference log).
FLIGHT_SW_VERSION = 0x010E0300

# SYS_STATUS sensor bits
SENSORS_PRESENT = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | M.MAV_SYS_STATUS_SENSOR_3D_MAG
    | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | M.MAV_SYS_STATUS_SENSOR_GPS
    | M.MAV_SYS_STATUS_AHRS
    | M.MAV_SYS_STATUS_SENSOR_BATTERY
)
PREARM_CHECK = M.MAV_SYS_STATUS_PREARM_CHECK  # 0x10000000


@dataclass(slots=True)
class StreamScheduler:
    """Per-message intervals in sim time. Interval <= 0 disables a stream.

    Attributes
    ----------
    interval_s : dict[int, float]
        Current interval [s] per message id.
    """

    interval_s: dict[int, float] = field(default_factory=dict)
    _next: dict[int, float] = field(default_factory=dict)
    #: default rates [Hz] of this link (:data:`DEFAULT_RATES_HZ` or :data:`GCS_RATES_HZ`)
    defaults: dict[int, float] = field(default_factory=lambda: DEFAULT_RATES_HZ)

    def __post_init__(self) -> None:
        if not self.interval_s:
            self.interval_s = {k: 1.0 / v for k, v in self.defaults.items()}

    def set_interval(self, msg_id: int, interval_us: float) -> bool:
        """SET_MESSAGE_INTERVAL semantics: -1 off, 0 default, >0 interval [us].

        Returns False (PX4: FAILED) for HEARTBEAT and for unknown streams.
        """
        if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT or msg_id not in KNOWN_STREAMS:
            return False
        if msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION or not math.isfinite(interval_us):
            return False
        if interval_us == 0:
            if msg_id not in self.defaults:
                self.interval_s.pop(msg_id, None)
                self._next.pop(msg_id, None)
                return True
            self.interval_s[msg_id] = 1.0 / self.defaults[msg_id]
        elif interval_us < 0:
            self.interval_s[msg_id] = -1.0
        else:
            self.interval_s[msg_id] = max(interval_us * 1e-6, 0.001)
        self._next.pop(msg_id, None)
        return True

    def interval_us(self, msg_id: int) -> int:
        """Current interval [us] (-1 off, 0 unknown stream)."""
        iv = self.interval_s.get(msg_id)
        if iv is None:
            return 0
        return -1 if iv <= 0 else round(iv * 1e6)

    def due(self, t_s: float) -> list[int]:
        """Message ids due at sim time ``t_s`` [s], advancing their schedule."""
        out = []
        nxt = self._next
        for mid, iv in self.interval_s.items():
            if iv <= 0.0:
                continue
            n = nxt.get(mid)
            if n is None or t_s + 1e-9 >= n:
                out.append(mid)
                # keep the phase, but never fall more than one interval behind
                base = t_s if n is None or t_s - n > iv else n
                nxt[mid] = base + iv
        return out


@dataclass(slots=True)
class BatteryModel:
    """A simple 4S LiPo: current from the mean motor throttle, voltage from charge.

    Attributes
    ----------
    capacity_mah : float
    consumed_mah : float
    current_a : float
    """

    capacity_mah: float = 5000.0
    consumed_mah: float = 0.0
    current_a: float = 0.5
    cells: int = 4

    def update(self, dt_s: float, mean_throttle: float, armed: bool) -> None:
        """Integrate ``dt_s`` [s] of discharge at ``mean_throttle`` [0..1]."""
        u = min(1.0, max(0.0, mean_throttle)) if armed else 0.0
        self.current_a = 0.5 + 30.0 * u**1.5
        if dt_s > 0:
            self.consumed_mah += self.current_a * dt_s / 3.6

    @property
    def remaining(self) -> float:
        """State of charge [0..1]."""
        return max(0.0, 1.0 - self.consumed_mah / self.capacity_mah)

    @property
    def voltage_v(self) -> float:
        """Pack voltage [V] (3.5 V empty .. 4.2 V full per cell, minus sag)."""
        return self.cells * (3.5 + 0.7 * self.remaining) - 0.01 * self.current_a


@dataclass(frozen=True, slots=True)
class Snapshot:
    """Everything telemetry needs at one instant (sim time).

    Attributes
    ----------
    time_usec : int
        Sim time [us] (PX4 boot time in lockstep).
    state : VehicleState
        Estimate, thesis frames (ENU/FLU).
    origin_lat_deg, origin_lon_deg, origin_alt_m : float
        Geodetic position of the local origin.
    home_enu_m : Vec3 | None
        Home in the local frame (None until set).
    imu : SensorSample | None
        Last HIL_SENSOR.
    armed : bool
    custom_mode, base_mode, system_status : int
        HEARTBEAT fields.
    landed_state : int
        MAV_LANDED_STATE.
    att_sp_q_frd_ned : tuple[float, float, float, float]
        Attitude setpoint (ATTITUDE_TARGET).
    att_sp_rates_frd : Vec3
    thrust_norm : float
    mean_throttle : float
        Mean motor output [0..1] (VFR_HUD throttle).
    battery_v, battery_a, battery_remaining, battery_mah : float
    prearm_ok, attitude_valid, position_valid, gps_valid : bool
    mission_seq, mission_total : int
    pos_horiz_accuracy_m, pos_vert_accuracy_m : float
        1-sigma position uncertainty of the estimator [m] (0 with ground truth).
    state_known : bool
        False until the attitude/position source has produced its first value (the
        first HIL_STATE_QUATERNION with ``--ground-truth``, the first estimator output
        otherwise). Until then ``state`` is a placeholder and the messages that carry
        it (:data:`STATE_MSGS`) are not sent, as PX4 sends none before its estimator
        publishes.
    """

    time_usec: int
    state: VehicleState
    origin_lat_deg: float
    origin_lon_deg: float
    origin_alt_m: float
    home_enu_m: Vec3 | None
    imu: SensorSample | None
    armed: bool
    custom_mode: int
    base_mode: int
    system_status: int
    landed_state: int
    att_sp_q_frd_ned: tuple[float, float, float, float]
    att_sp_rates_frd: Vec3
    thrust_norm: float
    mean_throttle: float
    battery_v: float
    battery_a: float
    battery_remaining: float
    battery_mah: float
    prearm_ok: bool
    attitude_valid: bool
    position_valid: bool
    gps_valid: bool
    mission_seq: int = 0
    mission_total: int = 0
    pos_horiz_accuracy_m: float = 0.0
    pos_vert_accuracy_m: float = 0.0
    state_known: bool = True
    #: motor outputs [0..1] in output order (SERVO_OUTPUT_RAW)
    controls: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    #: position / velocity setpoint NED [m, m/s] of the position controller (NaN: none)
    pos_sp_ned_m: Vec3 = (math.nan, math.nan, math.nan)
    vel_sp_ned_m_s: Vec3 = (math.nan, math.nan, math.nan)


#: ESTIMATOR_STATUS.flags of a valid attitude / a valid velocity + position solution
#: (PX4 v1.14.3 sends 831 = 0x33F in the reference log once GPS is fused)
ESTIMATOR_FLAGS_ATTITUDE = M.ESTIMATOR_ATTITUDE
ESTIMATOR_FLAGS_POSITION = (
    M.ESTIMATOR_VELOCITY_HORIZ
    | M.ESTIMATOR_VELOCITY_VERT
    | M.ESTIMATOR_POS_HORIZ_REL
    | M.ESTIMATOR_POS_HORIZ_ABS
    | M.ESTIMATOR_POS_VERT_ABS
    | M.ESTIMATOR_PRED_POS_HORIZ_REL
    | M.ESTIMATOR_PRED_POS_HORIZ_ABS
)


def _i(v: float, lo: int, hi: int) -> int:
    if not math.isfinite(v):
        return 0
    return max(lo, min(hi, round(v)))


class TelemetryBuilder:
    """Builds pymavlink messages from a :class:`Snapshot` (uses ``mav`` only to encode)."""

    def __init__(self, mav: mavlink2.MAVLink):
        self.mav = mav
        self._text_id = -1  # STATUSTEXT.id of the last text sent

    def heartbeat(self, s: Snapshot) -> mavlink2.MAVLink_message:
        """HEARTBEAT: quadrotor, PX4, PX4 custom mode."""
        return self.mav.heartbeat_encode(
            M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, s.base_mode, s.custom_mode, s.system_status
        )

    def build(self, msg_id: int, s: Snapshot) -> mavlink2.MAVLink_message | None:
        """The message ``msg_id`` for snapshot ``s`` (None if it cannot be built now:
        unknown, or a :data:`STATE_MSGS` message while ``s.state_known`` is False)."""
        if not s.state_known and msg_id in STATE_MSGS:
            return None
        fn = self._table.get(msg_id)
        return fn(self, s) if fn is not None else None

    # ------------------------------------------------------------ geometry helpers
    @staticmethod
    def _ned(s: Snapshot) -> tuple[Vec3, Vec3]:
        return enu_to_ned(s.state.pos_enu_m), enu_to_ned(s.state.vel_enu_m_s)

    @staticmethod
    def _geo(s: Snapshot, pos_ned: Vec3) -> tuple[float, float, float]:
        return ned_to_geodetic(pos_ned, s.origin_lat_deg, s.origin_lon_deg, s.origin_alt_m)

    @staticmethod
    def _heading_deg(s: Snapshot) -> float:
        return math.degrees(euler_enu_to_ned(s.state.euler_rad)[2]) % 360.0

    # ------------------------------------------------------------ messages
    def _attitude(self, s: Snapshot):
        r, p, y = euler_enu_to_ned(s.state.euler_rad)
        wx, wy, wz = flu_to_frd(s.state.rate_flu_rad_s)
        return self.mav.attitude_encode(s.time_usec // 1000, r, p, y, wx, wy, wz)

    def _attitude_quaternion(self, s: Snapshot):
        q = q_flu_enu_to_frd_ned(s.state.q_flu_to_enu)
        wx, wy, wz = flu_to_frd(s.state.rate_flu_rad_s)
        return self.mav.attitude_quaternion_encode(
            s.time_usec // 1000, q[0], q[1], q[2], q[3], wx, wy, wz, [0.0, 0.0, 0.0, 0.0]
        )

    def _local_position(self, s: Snapshot):
        (x, y, z), (vx, vy, vz) = self._ned(s)
        return self.mav.local_position_ned_encode(s.time_usec // 1000, x, y, z, vx, vy, vz)

    def _global_position(self, s: Snapshot):
        pos, vel = self._ned(s)
        lat, lon, alt = self._geo(s, pos)
        home_up = s.home_enu_m[2] if s.home_enu_m is not None else 0.0
        rel = s.state.pos_enu_m[2] - home_up
        return self.mav.global_position_int_encode(
            s.time_usec // 1000,
            _i(lat * 1e7, -900000000, 900000000),
            _i(lon * 1e7, -1800000000, 1800000000),
            _i(alt * 1000.0, -(2**31), 2**31 - 1),
            _i(rel * 1000.0, -(2**31), 2**31 - 1),
            _i(vel[0] * 100.0, -32768, 32767),
            _i(vel[1] * 100.0, -32768, 32767),
            _i(vel[2] * 100.0, -32768, 32767),
            _i(self._heading_deg(s) * 100.0, 0, 35999),
        )

    def _odometry(self, s: Snapshot):
        (x, y, z), (vx, vy, vz) = self._ned(s)
        q = q_flu_enu_to_frd_ned(s.state.q_flu_to_enu)
        wx, wy, wz = flu_to_frd(s.state.rate_flu_rad_s)
        nan21 = [math.nan] * 21
        return self.mav.odometry_encode(
            s.time_usec, M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_NED,
            x, y, z, list(q), vx, vy, vz, wx, wy, wz, nan21, nan21, 0, M.MAV_ESTIMATOR_TYPE_NAIVE,
            100 if s.position_valid else 0,
        )  # fmt: skip

    def _highres_imu(self, s: Snapshot):
        imu = s.imu
        if imu is None:
            return None
        a, g, m = imu.accel_frd_m_s2, imu.gyro_frd_rad_s, imu.mag_frd_gauss
        return self.mav.highres_imu_encode(
            s.time_usec, a[0], a[1], a[2], g[0], g[1], g[2], m[0], m[1], m[2],
            imu.abs_pressure_hpa, 0.0, imu.pressure_alt_m, imu.temperature_c,
            imu.fields_updated & 0x1FFF, 0,
        )  # fmt: skip

    def _altitude(self, s: Snapshot):
        up = s.state.pos_enu_m[2]
        amsl = s.origin_alt_m + up
        home_up = s.home_enu_m[2] if s.home_enu_m is not None else 0.0
        mono = s.imu.pressure_alt_m if s.imu is not None else amsl
        return self.mav.altitude_encode(
            s.time_usec, mono, amsl, up, up - home_up, math.nan, math.nan
        )

    def _attitude_target(self, s: Snapshot):
        q = s.att_sp_q_frd_ned
        r = s.att_sp_rates_frd
        return self.mav.attitude_target_encode(
            s.time_usec // 1000, 0, list(q), r[0], r[1], r[2], s.thrust_norm
        )

    def _position_target_local(self, s: Snapshot):
        p, v = s.pos_sp_ned_m, s.vel_sp_ned_m_s
        nan = math.nan
        return self.mav.position_target_local_ned_encode(
            s.time_usec // 1000, M.MAV_FRAME_LOCAL_NED, 0, *p, *v, nan, nan, nan, nan, nan
        )

    def _servo_output_raw(self, s: Snapshot):
        """PWM [us] as PX4's SIH outputs: 1000 + 1000 u armed, 900 (PWM disarmed) else."""
        pwm = [round(1000 + 1000 * u) if s.armed else 900 for u in s.controls[:8]]
        pwm += [0] * (16 - len(pwm))
        return self.mav.servo_output_raw_encode((s.time_usec) & 0xFFFFFFFF, 0, *pwm)

    def _vfr_hud(self, s: Snapshot):
        (_, _, _), (vn, ve, vd) = self._ned(s)
        return self.mav.vfr_hud_encode(
            0.0,
            math.hypot(vn, ve),
            _i(self._heading_deg(s), 0, 359),
            _i(s.mean_throttle * 100.0, 0, 100),
            s.origin_alt_m + s.state.pos_enu_m[2],
            -vd,
        )

    def _gps_raw(self, s: Snapshot):
        pos, vel = self._ned(s)
        lat, lon, alt = self._geo(s, pos)
        fix = 3 if s.gps_valid else 0
        return self.mav.gps_raw_int_encode(
            s.time_usec, fix, _i(lat * 1e7, -900000000, 900000000),
            _i(lon * 1e7, -1800000000, 1800000000), _i(alt * 1000.0, -(2**31), 2**31 - 1),
            70, 110, _i(math.hypot(vel[0], vel[1]) * 100.0, 0, 65534), 65535,
            10 if s.gps_valid else 0, _i(alt * 1000.0, -(2**31), 2**31 - 1), 900, 1780, 500,
        )  # fmt: skip

    def _sys_status(self, s: Snapshot):
        present = SENSORS_PRESENT
        health = present
        if not s.attitude_valid:
            health &= ~M.MAV_SYS_STATUS_AHRS
        if not s.gps_valid:
            health &= ~M.MAV_SYS_STATUS_SENSOR_GPS
        health |= M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        if s.prearm_ok:
            health |= PREARM_CHECK
        enabled = present | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        return self.mav.sys_status_encode(
            present, enabled, health, 100,
            _i(s.battery_v * 1000.0, 0, 65534), _i(s.battery_a * 100.0, -1, 32767),
            _i(s.battery_remaining * 100.0, 0, 100), 0, 0, 0, 0, 0, 0,
        )  # fmt: skip

    def _extended_sys_state(self, s: Snapshot):
        return self.mav.extended_sys_state_encode(M.MAV_VTOL_STATE_UNDEFINED, s.landed_state)

    def _estimator_status(self, s: Snapshot):
        flags = ESTIMATOR_FLAGS_ATTITUDE if s.attitude_valid else 0
        if s.position_valid:
            flags |= ESTIMATOR_FLAGS_POSITION
        # innovation test ratios are not computed by our filter: 0 (= passing) is sent
        return self.mav.estimator_status_encode(
            s.time_usec, flags, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
            s.pos_horiz_accuracy_m, s.pos_vert_accuracy_m,
        )  # fmt: skip

    def _system_time(self, s: Snapshot):
        return self.mav.system_time_encode(0, s.time_usec // 1000)

    def _mission_current(self, s: Snapshot):
        return self.mav.mission_current_encode(s.mission_seq, s.mission_total)

    def _home_position(self, s: Snapshot):
        if s.home_enu_m is None:
            return None
        ned = enu_to_ned(s.home_enu_m)
        lat, lon, alt = self._geo(s, ned)
        return self.mav.home_position_encode(
            _i(lat * 1e7, -900000000, 900000000), _i(lon * 1e7, -1800000000, 1800000000),
            _i(alt * 1000.0, -(2**31), 2**31 - 1), ned[0], ned[1], ned[2],
            [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, s.time_usec,
        )  # fmt: skip

    def _battery_status(self, s: Snapshot):
        mv = _i(s.battery_v * 1000.0, 0, 65534)
        return self.mav.battery_status_encode(
            0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 32767,
            [mv] + [65535] * 9, _i(s.battery_a * 100.0, -1, 32767),
            _i(s.battery_mah, 0, 2**31 - 1), -1, _i(s.battery_remaining * 100.0, 0, 100),
            0, M.MAV_BATTERY_CHARGE_STATE_OK,
        )  # fmt: skip

    def autopilot_version(self, uid: int = 0x5649525450583400) -> mavlink2.MAVLink_message:
        """AUTOPILOT_VERSION (capabilities and versions as documented above)."""
        return self.mav.autopilot_version_encode(
            CAPABILITIES, FLIGHT_SW_VERSION, FLIGHT_SW_VERSION, 0, 0,
            [0] * 8, [0] * 8, [0] * 8, 0, 0, uid,
        )  # fmt: skip

    def statustext(self, severity: int, text: str) -> mavlink2.MAVLink_message:
        """STATUSTEXT, the first 50 characters only (see :meth:`statustext_chunks`)."""
        return self.statustext_chunks(severity, text)[0]

    def statustext_chunks(self, severity: int, text: str) -> list[mavlink2.MAVLink_message]:
        """STATUSTEXT as PX4 sends it: one message per 50-character chunk, all with the
        same ``id`` (one more per text), ``chunk_seq`` 0, 1, ...; a text of 50 characters
        or fewer is one message (chunk_seq 0)."""
        raw = text.encode("ascii", "replace")[:MAX_STATUSTEXT_BYTES] or b" "
        self._text_id = (self._text_id + 1) & 0xFFFF
        return [
            self.mav.statustext_encode(severity, raw[i : i + 50], self._text_id, k)
            for k, i in enumerate(range(0, len(raw), 50))
        ]

    _table = {
        M.MAVLINK_MSG_ID_ATTITUDE: _attitude,
        M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: _attitude_quaternion,
        M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: _local_position,
        M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: _global_position,
        M.MAVLINK_MSG_ID_ODOMETRY: _odometry,
        M.MAVLINK_MSG_ID_HIGHRES_IMU: _highres_imu,
        M.MAVLINK_MSG_ID_ALTITUDE: _altitude,
        M.MAVLINK_MSG_ID_ATTITUDE_TARGET: _attitude_target,
        M.MAVLINK_MSG_ID_VFR_HUD: _vfr_hud,
        M.MAVLINK_MSG_ID_GPS_RAW_INT: _gps_raw,
        M.MAVLINK_MSG_ID_SYS_STATUS: _sys_status,
        M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: _extended_sys_state,
        M.MAVLINK_MSG_ID_SYSTEM_TIME: _system_time,
        M.MAVLINK_MSG_ID_ESTIMATOR_STATUS: _estimator_status,
        M.MAVLINK_MSG_ID_MISSION_CURRENT: _mission_current,
        M.MAVLINK_MSG_ID_HOME_POSITION: _home_position,
        M.MAVLINK_MSG_ID_BATTERY_STATUS: _battery_status,
        M.MAVLINK_MSG_ID_HEARTBEAT: heartbeat,
        M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: _position_target_local,
        M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: _servo_output_raw,
        M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: lambda self, s: self.autopilot_version(),
    }
