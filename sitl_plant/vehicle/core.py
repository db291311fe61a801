"""The virtual Pixhawk's core: a PX4-compatible vehicle on MAVLink, flying the plant through HIL.

One composition loop, read top to bottom (:meth:`VirtualPixhawk._control_step`), run
once per HIL_SENSOR (id 0), whose ``time_usec`` is the only clock::

    HIL_SENSOR -> estimator (or HIL_STATE_QUATERNION with --ground-truth)
               -> land detector -> commander (arming, modes, offboard-loss failsafe)
               -> setpoint: OFFBOARD stream | navigator + position control | idle
               -> inner loop (PX4 v1.14 model, or thesis SMC) -> motor commands
               -> HIL_ACTUATOR_CONTROLS (same time_usec)   + telemetry due in sim time

Offboard/GCS links (:meth:`VirtualPixhawk.handle_link`) carry commands
(:mod:`sitl_plant.vehicle.commands`), setpoints, the parameter protocol
(:mod:`sitl_plant.vehicle.param_handler`) and the mission protocol
(:mod:`sitl_plant.vehicle.mission_server`), and receive telemetry.

:class:`VirtualPixhawk` holds no sockets and reads no clock: bytes in, bytes out. The
I/O lives in :mod:`sitl_plant.vehicle.loop`; the command-line options in
:mod:`sitl_plant.vehicle.options`.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import dataclass, field, replace
from struct import error as struct_error

from pymavlink.dialects.v20 import common as mavlink2

from autopilot.config import QuadConfig
from autopilot.control.allocation import motor_order
from autopilot.frames import (
    enu_to_ned,
    euler_zyx_from_quat,
    flu_to_frd,
    frd_to_flu,
    geodetic_to_ned,
    ned_to_enu,
    ned_to_geodetic,
    q_flu_enu_to_frd_ned,
    q_frd_ned_to_flu_enu,
    quat_from_euler_zyx,
    quat_rotate,
)
from autopilot.types import QUAT_IDENTITY, ZERO3, SensorSample, Vec3, VehicleState
from sitl_plant.hil import codec as hil_codec
from sitl_plant.vehicle import commands, param_handler
from sitl_plant.vehicle import modes as md
from sitl_plant.vehicle.attitude import make_attitude_loop
from sitl_plant.vehicle.manual import PosctlSticks, Sticks, parse_manual_control
from sitl_plant.vehicle.mission_server import MissionServer
from sitl_plant.vehicle.modes import Commander, FlightMode, LandDetector, Readiness
from sitl_plant.vehicle.offboard import (
    MAV_TYPE_GENERIC,
    AttitudeTarget,
    OffboardMonitor,
    OffboardSetpoint,
    parse_set_attitude_target,
)
from sitl_plant.vehicle.params import ParamStore, ParamValue, default_param_defs
from sitl_plant.vehicle.position import GeoOrigin, Navigator, NavItem, PositionControl
from sitl_plant.vehicle.position_offboard import (
    TrajectoryControl,
    TrajectorySetpoint,
    parse_set_position_target_global_int,
    parse_set_position_target_local_ned,
)
from sitl_plant.vehicle.signing import enable_signing, signing_counts
from sitl_plant.vehicle.telemetry import (
    DEFAULT_RATES_HZ,
    LINK_RATES_HZ,
    BatteryModel,
    Snapshot,
    StreamScheduler,
    TelemetryBuilder,
)

LOG = logging.getLogger("sitl_plant.vehicle")
M = mavlink2

MISSION_MSG_IDS = frozenset(
    {
        M.MAVLINK_MSG_ID_MISSION_COUNT,
        M.MAVLINK_MSG_ID_MISSION_ITEM_INT,
        M.MAVLINK_MSG_ID_MISSION_ITEM,
        M.MAVLINK_MSG_ID_MISSION_REQUEST_LIST,
        M.MAVLINK_MSG_ID_MISSION_REQUEST_INT,
        M.MAVLINK_MSG_ID_MISSION_REQUEST,
        M.MAVLINK_MSG_ID_MISSION_ACK,
        M.MAVLINK_MSG_ID_MISSION_CLEAR_ALL,
        M.MAVLINK_MSG_ID_MISSION_SET_CURRENT,
    }
)
G0 = 9.80665
#: ``sitl-plant run`` passes its ``--set`` airframe overrides as ``args.set`` (see build_vehicle)
READS_CONFIG_OVERRIDES = True
#: Default local-frame origin (lat_deg, lon_deg, alt_m AMSL): the plant's default home
DEFAULT_HOME = (47.397742, 8.545594, 488.0)


@dataclass(frozen=True, slots=True)
class VehicleConfig:
    """Settings of the virtual Pixhawk (everything but the airframe).

    Attributes
    ----------
    system_id, component_id : int
        Our MAVLink address (PX4: 1/1).
    offboard_system_id : int
        Only SET_ATTITUDE_TARGET from this system is flown (0 = any; MAVSDK's default
        ground-station id is 245).
    motor_order : str
        Preset of :data:`autopilot.control.allocation.MOTOR_ORDERS`.
    attitude_loop : str
        "px4" (quaternion P + rate PID) or "smc" (thesis attitude SMC).
    ground_truth : bool
        Use HIL_STATE_QUATERNION instead of the estimator.
    lockstep_offboard : bool
        Hold the HIL reply until the offboard setpoint answering the telemetry arrives.
    lockstep_deadline_ms : float
        Sim-time deadline [ms]: a setpoint echoing telemetry frame t takes effect at
        t + deadline, and the HIL step at t + deadline waits for it.
    home : (lat_deg, lon_deg, alt_m)
        Local-frame origin (same default as the plant and the estimator).
    max_datagram_bytes : int
        Larger link datagrams are dropped and counted.
    max_commands_per_s : int
        Commands accepted per second of sim time (a flood beyond is dropped and counted).
    """

    system_id: int = 1
    component_id: int = 1
    offboard_system_id: int = 245
    motor_order: str = "thesis_plus"
    attitude_loop: str = "px4"
    ground_truth: bool = False
    lockstep_offboard: bool = False
    lockstep_deadline_ms: float = 10.0
    home: tuple[float, float, float] = DEFAULT_HOME
    max_datagram_bytes: int = 4096
    max_commands_per_s: int = 200


@dataclass(slots=True)
class Link:
    """One MAVLink link toward the offboard side: codec state, rates, signing, outbox."""

    name: str
    mav: mavlink2.MAVLink
    scheduler: StreamScheduler = field(default_factory=StreamScheduler)
    out: list[bytes] = field(default_factory=list)
    #: sim time [s] of the last full parameter list sent on this link
    param_list_t_s: float | None = None
    #: (sim second, commands in it): the command flood limit counts per link
    cmd_window: tuple[int, int] = (-1, 0)

    def pack(self, msg: mavlink2.MAVLink_message) -> None:
        """Encode ``msg`` with this link's sequence/signing and queue it."""
        self.out.append(msg.pack(self.mav))


def _counter(d: dict[str, int], key: str, n: int = 1) -> None:
    d[key] = d.get(key, 0) + n


_MSG_HIL_STATE = M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION


def _drop_frames(data: bytes, msg_id: int) -> tuple[bytes, int]:
    """Remove whole MAVLink 2 frames of ``msg_id`` from a datagram (header peek only).

    Anything that does not parse as a sequence of complete MAVLink 2 frames is returned
    unchanged, for the real decoder to judge and count.
    """
    i, n, dropped = 0, len(data), 0
    keep: list[bytes] = []
    while i < n:
        if n - i < 12 or data[i] != 0xFD:
            return data, 0
        size = 12 + data[i + 1] + (13 if data[i + 2] & 1 else 0)
        if i + size > n:
            return data, 0
        if data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16 == msg_id:
            dropped += 1
        else:
            keep.append(data[i : i + size])
        i += size
    return (b"".join(keep), dropped) if dropped else (data, 0)


class VirtualPixhawk:
    """The vehicle's pure core: bytes in, bytes out, time from HIL_SENSOR.

    Parameters
    ----------
    quad : QuadConfig
        Airframe (allocation, thrust curve, hover throttle).
    config : VehicleConfig
        Addresses, loops, lockstep settings.
    params : ParamStore, optional
        Parameter store (default: :func:`default_param_defs` with the airframe's hover).
    links : tuple[str, ...]
        Names of the offboard-side links (each has its own rates and sequence numbers).
    signing_key : bytes, optional
        32-byte MAVLink 2 signing key for every link.
    signing_timestamp : int
        Initial signing timestamp (10 us units since 2015), supplied by the runner.
    """

    def __init__(
        self,
        quad: QuadConfig,
        config: VehicleConfig | None = None,
        params: ParamStore | None = None,
        links: tuple[str, ...] = ("offboard", "gcs"),
        signing_key: bytes | None = None,
        signing_timestamp: int = 0,
    ):
        self.quad = quad
        self.cfg = cfg = config or VehicleConfig()
        af = quad.airframe
        self.params = params or ParamStore(default_param_defs(af.hover_throttle))
        self._p = self.params.values()
        self.counts: dict[str, int] = {}
        # HIL side
        self._hil_dec = hil_codec.HilDecoder()
        self._hil_enc = hil_codec.HilEncoder(cfg.system_id, cfg.component_id)
        self._hil_greeted = False
        self._hil_out: list[bytes] = []
        # offboard side
        self.links: dict[str, Link] = {}
        for i, name in enumerate(links):
            mav = mavlink2.MAVLink(None, srcSystem=cfg.system_id, srcComponent=cfg.component_id)
            mav.robust_parsing = True
            if signing_key is not None:
                enable_signing(mav, signing_key, signing_timestamp, link_id=i)
            rates = LINK_RATES_HZ.get(name, DEFAULT_RATES_HZ)
            self.links[name] = Link(name, mav, StreamScheduler(defaults=rates))
        self._builder = TelemetryBuilder(
            mavlink2.MAVLink(None, srcSystem=cfg.system_id, srcComponent=cfg.component_id)
        )
        self.signing = signing_key is not None
        # cores
        self.commander = Commander()
        self.land = LandDetector()
        self.offboard = OffboardMonitor()
        self.navigator = Navigator()
        self.position = PositionControl()
        self.trajectory = TrajectoryControl()  # position/velocity OFFBOARD, POSCTL sticks
        self.posctl = PosctlSticks()
        self.sticks: Sticks | None = None  # newest MANUAL_CONTROL
        self._order = motor_order(cfg.motor_order, af.geometry)
        self.attitude = make_attitude_loop(cfg.attitude_loop, quad, self._order)
        self.mission = MissionServer(cfg.system_id, cfg.component_id)
        self._mission_gen = -1
        self.battery = BatteryModel()
        self.origin = GeoOrigin(*cfg.home)
        self.estimator = None
        if not cfg.ground_truth:
            from sitl_plant.vehicle.estimator import Estimator, EstimatorConfig

            lat, lon, alt = cfg.home
            self.estimator = Estimator(
                EstimatorConfig(home_lat_deg=lat, home_lon_deg=lon, home_alt_m=alt)
            )
        # state
        self.time_usec: int | None = None
        self.t_s = 0.0
        # a placeholder until the source produces its first value (state_known): never
        # published (PX4 streams no attitude before its estimator has one)
        self.state = VehicleState(0.0, ZERO3, ZERO3, QUAT_IDENTITY, ZERO3, ZERO3)
        self.state_known = False
        self.attitude_valid = False
        self.position_valid = False
        self.gps_valid = False
        self._truth_t: float | None = None
        self._gps_t: float | None = None
        self._imu: SensorSample | None = None
        self.home_enu: Vec3 | None = None
        self.home_geo: GeoOrigin | None = None
        self._mode_seen = self.commander.mode
        self._armed_seen = False
        self.target: AttitudeTarget | None = None
        self.controls: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self._last_reply: bytes | None = None
        # lockstep-offboard (see _on_hil_sensor): unanswered telemetry frames [ms], echo
        # setpoints waiting for their effective sim time, the HIL step waiting for them
        self._ls_attached = False
        self._ls_frames: deque[int] = deque(maxlen=4096)
        self._ls_queue: deque[tuple[float, OffboardSetpoint]] = deque()
        self._pending: tuple[int, SensorSample] | None = None
        self._sender_type: dict[tuple[int, int], int] = {}
        self._cmd_window = (-1, 0)
        self._mission_seq_sent = -1
        self._takeoff_alt_amsl: float | None = None
        self.params_dirty = False
        self._home_changed = False
        #: why link messages were rejected (newest last); the runner logs and clears it
        self.errors: deque[tuple[int, str]] = deque(maxlen=64)

    # ================================================================= HIL side
    def hil_greeting(self) -> list[bytes]:
        """What PX4 sends right after connecting: SET_MESSAGE_INTERVAL(115, 5 ms), HEARTBEAT."""
        self._hil_greeted = True
        return [
            self._hil_enc.set_message_interval(
                hil_codec.MSG_ID_HIL_STATE_QUATERNION, 5000, target_system=0, target_component=0
            ),
            self._hil_enc.autopilot_heartbeat(),
        ]

    def handle_hil(self, data: bytes, stream: bool = False) -> list[bytes]:
        """Feed bytes from the plant (a UDP datagram, or a TCP chunk if ``stream``).

        Returns the bytes to send back to the plant now (HIL_ACTUATOR_CONTROLS, one per
        HIL_SENSOR id 0, unless held by ``--lockstep-offboard``).
        """
        out = [] if self._hil_greeted else self.hil_greeting()
        if self.estimator is not None and not stream:
            # the honest estimator never reads the truth: skip decoding it (speed)
            data, n = _drop_frames(data, _MSG_HIL_STATE)
            if n:
                _counter(self.counts, "hil_state_skipped", n)
            if not data:
                out.extend(self._hil_out)
                self._hil_out.clear()
                return out
        res = self._hil_dec.stream(data) if stream else self._hil_dec.datagram(data)
        if res.n_bad:
            _counter(self.counts, "hil_bad_frames", res.n_bad)
        for msg in res.messages:
            mid = msg.get_msgId()
            try:
                if mid == M.MAVLINK_MSG_ID_HIL_SENSOR:
                    self._on_hil_sensor(msg)
                elif mid == M.MAVLINK_MSG_ID_HIL_GPS:
                    self._on_hil_gps(msg)
                elif mid == M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION:
                    self._on_hil_state(msg)
                elif mid in (M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_COMMAND_ACK):
                    pass
                else:
                    _counter(self.counts, "hil_unexpected")
            except (ValueError, TypeError, OverflowError, ZeroDivisionError):
                _counter(self.counts, "hil_bad_fields")
        out.extend(self._hil_out)
        self._hil_out.clear()
        return out

    def _on_hil_sensor(self, msg) -> None:
        time_usec, sensor_id, sample = hil_codec.decode_hil_sensor(msg)
        if sensor_id != 0:
            return  # only the primary sensor drives the clock (PX4)
        if self._pending is not None:  # the plant re-sent the frame we are holding
            _counter(self.counts, "hil_resent_frames")
            return
        if self.time_usec is not None and time_usec < self.time_usec - 1_000_000:
            # a simulator restarted from zero (PX4 would reboot): restart our clock
            _counter(self.counts, "hil_clock_restarts")
            self.time_usec = None
            self._ls_frames.clear()
            self._ls_queue.clear()
        if self.time_usec is not None and time_usec <= self.time_usec:
            if time_usec == self.time_usec:  # re-sent frame (the plant timed out)
                if self._last_reply is not None:
                    self._hil_out.append(self._last_reply)
                _counter(self.counts, "hil_resent_frames")
            else:
                _counter(self.counts, "hil_time_backwards")
            return
        if not all(math.isfinite(v) for v in (*sample.accel_frd_m_s2, *sample.gyro_frd_rad_s)):
            _counter(self.counts, "hil_nonfinite_imu")
        if self._must_wait(time_usec):
            # --lockstep-offboard: the answer to a telemetry frame older than the deadline
            # is missing; the plant waits for our reply, so sim time stands still.
            self._pending = (time_usec, sample)
            _counter(self.counts, "lockstep_holds")
            return
        self._step(time_usec, sample)

    def _step(self, time_usec: int, sample: SensorSample) -> None:
        self._imu = sample
        if self.estimator is not None:
            self.estimator.update_sensors(sample)
        # echo setpoints take effect exactly `deadline` after the frame they answer
        q = self._ls_queue
        while q and q[0][0] <= time_usec * 1e-6 + 1e-9:
            t_eff, sp = q.popleft()
            self.offboard.accept(replace(sp, t_s=t_eff))
        reply = self._control_step(time_usec)
        self._last_reply = reply
        self._hil_out.append(reply)

    def _on_hil_gps(self, msg) -> None:
        _, fix = hil_codec.decode_hil_gps(msg)
        ok = (
            fix.fix_type >= 3
            and fix.satellites >= 6
            and math.isfinite(fix.lat_deg + fix.lon_deg + fix.alt_msl_m)
        )
        if ok:
            self._gps_t = self.t_s
        if self.estimator is not None:
            self.estimator.update_gps(fix)

    def _on_hil_state(self, msg) -> None:
        """HIL_STATE_QUATERNION -> ground-truth state (used with ``ground_truth``)."""
        if self.estimator is not None:
            return  # the honest estimator never peeks at the truth
        q = tuple(float(v) for v in msg.attitude_quaternion)
        vals = (*q, msg.rollspeed, msg.pitchspeed, msg.yawspeed)
        if not all(math.isfinite(v) for v in vals):
            _counter(self.counts, "hil_nonfinite_state")
            return
        try:
            q_enu = q_frd_ned_to_flu_enu(q)  # type: ignore[arg-type]
        except ValueError:
            _counter(self.counts, "hil_nonfinite_state")
            return
        o = self.origin
        ned = geodetic_to_ned(
            msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3, o.lat_deg, o.lon_deg, o.alt_m
        )
        vel = ned_to_enu((msg.vx * 0.01, msg.vy * 0.01, msg.vz * 0.01))
        f_flu = frd_to_flu((msg.xacc * 1e-3 * G0, msg.yacc * 1e-3 * G0, msg.zacc * 1e-3 * G0))
        fx, fy, fz = quat_rotate(q_enu, f_flu)
        g = self.quad.airframe.gravity_m_s2
        self.state = VehicleState(
            self.t_s,
            ned_to_enu(ned),
            vel,
            q_enu,
            frd_to_flu((msg.rollspeed, msg.pitchspeed, msg.yawspeed)),
            euler_zyx_from_quat(q_enu),
            (fx, fy, fz - g),
        )
        self.state_known = True
        self._truth_t = self.t_s if self.time_usec is not None else 0.0

    def _estimate(self) -> None:
        """Refresh ``state`` and the validity flags from the estimator or the truth."""
        t = self.t_s
        self.gps_valid = self._gps_t is not None and t - self._gps_t < 1.0
        if self.estimator is not None:
            out = self.estimator.output()
            self.state = out.to_vehicle_state()
            self.state_known = True  # _step fed it a HIL_SENSOR sample first
            self.attitude_valid = bool(out.attitude_valid)
            self.position_valid = bool(out.position_valid and out.velocity_valid)
        else:
            fresh = self._truth_t is not None and t - self._truth_t < 0.5
            self.attitude_valid = fresh
            self.position_valid = fresh

    def _must_wait(self, time_usec: int) -> bool:
        """Lockstep-offboard: is an answer older than the deadline still missing?"""
        if not (self.cfg.lockstep_offboard and self._ls_attached) or not self._ls_frames:
            return False
        return self._ls_frames[0] + self.cfg.lockstep_deadline_ms <= time_usec * 1e-3 + 1e-6

    @property
    def held(self) -> bool:
        """True while a HIL step waits for the offboard answer (lockstep-offboard)."""
        return self._pending is not None

    def release_held(self, detach: bool = True) -> list[bytes]:
        """Give up waiting (the runner's wall-clock timeout): run the held step now.

        ``detach``: stop waiting until the offboard sender echoes telemetry again.
        Returns the HIL reply(s) to send.
        """
        if detach:
            self._ls_attached = False
            self._ls_frames.clear()
        if self._pending is None:
            return []
        time_usec, sample = self._pending
        self._pending = None
        _counter(self.counts, "lockstep_releases_timeout")
        self._step(time_usec, sample)
        return self.drain("hil")

    # ================================================================= the loop
    def _readiness(self) -> Readiness:
        loss_t = self._p["COM_OF_LOSS_T"]
        return Readiness(
            attitude_valid=self.attitude_valid,
            local_position_valid=self.position_valid,
            global_position_valid=self.position_valid,
            home_valid=self.home_enu is not None,
            # PX4 checks freshness only: one keep-alive younger than COM_OF_LOSS_T
            offboard_stream_ok=self.offboard.fresh(self.t_s, loss_t),
            offboard_fresh=self.offboard.fresh(self.t_s, loss_t),
            mission_valid=len(self.mission.items) > 0,
            landed=self.land.landed,
        )

    def _control_step(self, time_usec: int) -> bytes:
        """One autopilot iteration at sim time ``time_usec``; returns the actuator reply."""
        prev_t = self.t_s if self.time_usec is not None else time_usec * 1e-6
        self.time_usec = time_usec
        self.t_s = t = time_usec * 1e-6
        p = self._p
        self._estimate()
        st = self.state
        cmdr = self.commander
        # home: first valid position while disarmed (PX4 also resets it on arming)
        if self.home_enu is None and self.position_valid and not cmdr.armed:
            self._set_home()
        vx, vy, vz = st.vel_enu_m_s
        thrust_prev = self.target.thrust_norm if self.target is not None else 0.0
        self.land.update(
            t, cmdr.armed, st.pos_enu_m[2], vz, math.hypot(vx, vy), thrust_prev,
            p["MPC_THR_HOVER"],
        )  # fmt: skip
        r = self._readiness()
        cmdr.update(r, t, p)
        self._sync_mode()
        self.target = self._setpoint(t, st, r)
        # inner loop, allocation, motor outputs (nothing reaches the motors disarmed)
        controls = (0.0, 0.0, 0.0, 0.0)
        if cmdr.armed and self.target is not None:
            thr = self.attitude.motor_outputs(t, st, self.target, p, self.land.landed)
            if all(math.isfinite(u) and 0.0 <= u <= 1.0 for u in thr):
                controls = thr
            else:
                _counter(self.counts, "motor_output_rejected")
        self.controls = controls
        self.battery.update(t - prev_t, sum(controls) / 4.0, cmdr.armed)
        for out in self.mission.tick(t):
            self._send_mission(out)
        self._telemetry(t)
        return self._hil_enc.hil_actuator_controls(time_usec, controls, cmdr.armed, True)

    def _set_home(self) -> None:
        self.home_enu = self.state.pos_enu_m
        self.home_geo = GeoOrigin(*self._geo(self.home_enu))
        self._home_changed = True  # PX4 sends HOME_POSITION at once when home moves

    def _geo(self, pos_enu: Vec3) -> tuple[float, float, float]:
        o = self.origin
        return ned_to_geodetic(enu_to_ned(pos_enu), o.lat_deg, o.lon_deg, o.alt_m)

    def _sync_mode(self) -> None:
        """React to arming/mode changes made by commands or the commander."""
        cmdr = self.commander
        if cmdr.armed and not self._armed_seen and self.position_valid:
            self._set_home()
        if cmdr.armed != self._armed_seen or cmdr.mode is not self._mode_seen:
            if cmdr.armed != self._armed_seen:
                self.attitude.reset()
            self.position.reset()
            self.trajectory.reset()
            self.posctl.reset()
            home = self.home_enu if self.home_enu is not None else self.state.pos_enu_m
            self.navigator.enter(
                cmdr.mode, self.state, home, self._p, self._takeoff_alt_amsl, self.origin
            )
            self._takeoff_alt_amsl = None
            if (
                cmdr.mode is FlightMode.AUTO_MISSION
                and self._mission_gen != self.mission.generation
            ):
                self._load_mission()
            self._armed_seen = cmdr.armed
            self._mode_seen = cmdr.mode

    def _load_mission(self) -> None:
        items = [NavItem.from_any(i) for i in self.mission.items]
        self.navigator.set_mission(items, self.mission.current_seq)
        self._mission_gen = self.mission.generation

    def _setpoint(self, t: float, st: VehicleState, r: Readiness) -> AttitudeTarget | None:
        cmdr = self.commander
        if not cmdr.armed:
            return None
        if cmdr.mode is FlightMode.OFFBOARD:
            last = self.offboard.last
            if isinstance(last, TrajectorySetpoint):
                return self.trajectory.update(t, st, last, self._p["MPC_THR_HOVER"], self._p)
            return last.target if last is not None else self._idle(st)
        if r.landed and cmdr.mode in (FlightMode.POSCTL, FlightMode.ALTCTL, FlightMode.AUTO_LOITER):
            return self._idle(st)
        sticks = self.sticks
        if (
            cmdr.mode is FlightMode.POSCTL
            and sticks is not None
            and t - sticks.t_s <= self._p.get("COM_RC_LOSS_T", 0.5)
        ):
            yaw_ned = math.pi / 2.0 - st.euler_rad[2]
            sp = self.posctl.setpoint(t, sticks, enu_to_ned(st.pos_enu_m), yaw_ned, self._p)
            return self.trajectory.update(t, st, sp, self._p["MPC_THR_HOVER"], self._p)
        home = self.home_enu if self.home_enu is not None else st.pos_enu_m
        nav = self.navigator.update(t, st, home, self._p, r.landed, self.origin, self.home_geo)
        for seq in nav.reached:
            self._broadcast(self.mission.item_reached_message(seq))
        if cmdr.mode is FlightMode.AUTO_MISSION and nav.current_seq != self.mission.current_seq:
            self.mission.set_current(nav.current_seq)
        if self.mission.current_seq != self._mission_seq_sent:
            self._mission_seq_sent = self.mission.current_seq
            self._broadcast(self.mission.mission_current_message())
        if nav.next_mode is not None:
            cmdr.set_mode_internal(nav.next_mode)
            self._sync_mode()
        if nav.setpoint is None:
            return self._idle(st)
        return self.position.update(t, st, nav.setpoint, self._p["MPC_THR_HOVER"])

    @staticmethod
    def _idle(st: VehicleState) -> AttitudeTarget:
        return AttitudeTarget(quat_from_euler_zyx(0.0, 0.0, st.euler_rad[2]), ZERO3, 0.0)

    # ================================================================= telemetry
    def _snapshot(self) -> Snapshot:
        cmdr = self.commander
        tgt = self.target
        q_sp = (
            q_flu_enu_to_frd_ned(tgt.q_flu_to_enu) if tgt and tgt.q_flu_to_enu else (1.0, 0, 0, 0)
        )
        rates = flu_to_frd(getattr(self.attitude, "rate_sp", ZERO3))
        off_active = self.offboard.fresh(self.t_s, self._p["COM_OF_LOSS_T"])
        landed_state = md.LANDED_ON_GROUND if self.land.landed else md.LANDED_IN_AIR
        if cmdr.armed and not self.land.landed and cmdr.mode is FlightMode.AUTO_LAND:
            landed_state = md.LANDED_LANDING
        if cmdr.armed and cmdr.mode is FlightMode.AUTO_TAKEOFF:
            landed_state = md.LANDED_TAKEOFF
        prearm = self.attitude_valid and self.position_valid and not cmdr.terminated
        acc_h, acc_v = self.estimator.accuracy() if self.estimator is not None else (0.0, 0.0)
        return Snapshot(
            time_usec=self.time_usec or 0,
            state=self.state,
            origin_lat_deg=self.origin.lat_deg,
            origin_lon_deg=self.origin.lon_deg,
            origin_alt_m=self.origin.alt_m,
            home_enu_m=self.home_enu,
            imu=self._imu,
            armed=cmdr.armed,
            custom_mode=cmdr.mode.custom_mode,
            base_mode=md.base_mode(cmdr.mode, cmdr.armed, off_active),
            system_status=md.system_status(cmdr.armed, cmdr.failsafe),
            landed_state=landed_state,
            att_sp_q_frd_ned=q_sp,  # type: ignore[arg-type]
            att_sp_rates_frd=rates,
            thrust_norm=tgt.thrust_norm if tgt else 0.0,
            mean_throttle=sum(self.controls) / 4.0,
            battery_v=self.battery.voltage_v,
            battery_a=self.battery.current_a,
            battery_remaining=self.battery.remaining,
            battery_mah=self.battery.consumed_mah,
            prearm_ok=prearm,
            attitude_valid=self.attitude_valid,
            position_valid=self.position_valid,
            gps_valid=self.gps_valid,
            mission_seq=self.mission.current_seq,
            mission_total=len(self.mission.items),
            pos_horiz_accuracy_m=acc_h,
            pos_vert_accuracy_m=acc_v,
            state_known=self.state_known,
            controls=self.controls,
            pos_sp_ned_m=self._pos_sp_ned(),
        )

    def _pos_sp_ned(self) -> Vec3:
        """Position setpoint NED [m] of the position controller now (NaN: none)."""
        mode = self.commander.mode
        last = self.offboard.last
        if not self.commander.armed:
            return (math.nan, math.nan, math.nan)
        if mode is FlightMode.OFFBOARD:
            return last.pos_ned_m if isinstance(last, TrajectorySetpoint) else (math.nan,) * 3
        return enu_to_ned(self.navigator.hold_enu_m)

    def _telemetry(self, t: float) -> None:
        self._flush_events()
        due_any = {name: ln.scheduler.due(t) for name, ln in self.links.items()}
        if self._home_changed:
            self._home_changed = False
            for ids in due_any.values():
                if M.MAVLINK_MSG_ID_HOME_POSITION not in ids:
                    ids.append(M.MAVLINK_MSG_ID_HOME_POSITION)
        if not any(due_any.values()):
            return
        snap = self._snapshot()
        if self.cfg.lockstep_offboard and self._ls_attached and snap.state_known:
            if any(M.MAVLINK_MSG_ID_ATTITUDE in ids for ids in due_any.values()):
                self._ls_frames.append(int(self.time_usec or 0) // 1000)
        built: dict[int, mavlink2.MAVLink_message | None] = {}
        for name, ids in due_any.items():
            ln = self.links[name]
            for mid in ids:
                if mid not in built:
                    if mid == M.MAVLINK_MSG_ID_MISSION_CURRENT:
                        built[mid] = self.mission.mission_current_message()
                    else:
                        built[mid] = self._builder.build(mid, snap)
                msg = built[mid]
                if msg is not None:
                    ln.pack(msg)

    def _flush_events(self) -> None:
        ev = self.commander.events
        if ev:
            for e in ev:
                for msg in self._builder.statustext_chunks(e.severity, e.text):
                    self._broadcast(msg)
            ev.clear()

    def _broadcast(self, msg: mavlink2.MAVLink_message) -> None:
        for ln in self.links.values():
            ln.pack(msg)

    # ================================================================= offboard links
    def drain(self, name: str) -> list[bytes]:
        """Take everything queued for link ``name`` ("hil" for released HIL replies)."""
        if name == "hil":
            out, self._hil_out = self._hil_out, []
            return out
        ln = self.links[name]
        out, ln.out = ln.out, []
        return out

    def handle_link(self, name: str, data: bytes) -> list[bytes]:
        """Feed one datagram received on link ``name``; returns what to send back now."""
        ln = self.links[name]
        if len(data) > self.cfg.max_datagram_bytes:
            _counter(self.counts, "oversized_datagrams")
            return self.drain(name)
        try:
            msgs = ln.mav.parse_buffer(data) or []
        except Exception:  # pymavlink raises on some malformed input even when robust
            msgs = []
            _counter(self.counts, "bad_frames")
        if ln.mav.buf_len() > 0:  # truncated trailing frame
            _counter(self.counts, "truncated_frames")
            ln.mav.buf = bytearray()
            ln.mav.buf_index = 0
            ln.mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
        for msg in msgs:
            if isinstance(msg, mavlink2.MAVLink_bad_data):
                reason = getattr(msg, "reason", "")
                _counter(self.counts, "bad_signature" if "signature" in reason else "bad_frames")
                continue
            try:
                self._on_link_message(ln, msg)
            except (ValueError, TypeError, OverflowError, struct_error) as exc:
                _counter(self.counts, "bad_fields")
                self.errors.append((logging.DEBUG, f"{msg.get_type()} rejected: {exc!r}"))
            except Exception as exc:  # untrusted input must never stop the vehicle
                _counter(self.counts, "message_errors")
                self.errors.append((logging.ERROR, f"error handling {msg.get_type()}: {exc!r}"))
        self._flush_events()
        return self.drain(name)

    def _addressed_to_us(self, msg, need_exact_system: bool = False) -> bool:
        ts = getattr(msg, "target_system", None)
        if ts is None:
            return True
        tc = getattr(msg, "target_component", 0)
        ok_sys = ts == self.cfg.system_id or (ts == 0 and not need_exact_system)
        if ok_sys and tc in (0, self.cfg.component_id):
            return True
        _counter(self.counts, "wrong_target")
        return False

    def _on_link_message(self, ln: Link, msg) -> None:
        mid = msg.get_msgId()
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if mid == M.MAVLINK_MSG_ID_HEARTBEAT:
            self._sender_type[src] = msg.type
        elif mid in (M.MAVLINK_MSG_ID_COMMAND_LONG, M.MAVLINK_MSG_ID_COMMAND_INT):
            if self._addressed_to_us(msg):
                self._on_command(ln, msg, src)
        elif mid == M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET:
            self._on_setpoint(msg, src)
        elif mid in (
            M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED,
            M.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT,
        ):
            self._on_position_target(msg, src)
        elif mid == M.MAVLINK_MSG_ID_MANUAL_CONTROL:
            if msg.target in (0, self.cfg.system_id):
                sticks = parse_manual_control(self.t_s, msg.x, msg.y, msg.z, msg.r)
                if sticks is None:
                    _counter(self.counts, "manual_control_rejected")
                else:
                    self.sticks = sticks
            else:
                _counter(self.counts, "wrong_target")
        elif mid in param_handler.PARAM_MSG_IDS:
            if self._addressed_to_us(msg):
                param_handler.handle(self, ln, msg)
        elif mid in MISSION_MSG_IDS:
            for out in self.mission.handle(msg, self.t_s, src):
                ln.pack(out)
            if mid == M.MAVLINK_MSG_ID_MISSION_SET_CURRENT:
                self.navigator.set_current(self.mission.current_seq)
            if self.mission.generation != self._mission_gen and not self.mission.busy:
                if self.commander.mode is not FlightMode.AUTO_MISSION:
                    self._load_mission()
        elif mid == M.MAVLINK_MSG_ID_TIMESYNC:
            if msg.tc1 == 0:
                now_ns = (self.time_usec or 0) * 1000
                ln.pack(self._builder.mav.timesync_encode(now_ns, msg.ts1))
        elif mid == -1 or msg.get_type().startswith("UNKNOWN"):
            _counter(self.counts, "unknown_messages")
        else:
            _counter(self.counts, "unhandled_messages")

    def _send_mission(self, msg) -> None:
        self._broadcast(msg)

    def _param_msg(self, pv: ParamValue):
        return param_handler.param_value(self._builder.mav, pv)

    # ----------------------------------------------------------------- setpoints
    def _on_setpoint(self, msg, src: tuple[int, int]) -> None:
        off = self.offboard
        # PX4: target_system ours or 0 (broadcast), target_component ours or 0
        if not self._addressed_to_us(msg):
            off.count("wrong_target")
            return
        want = self.cfg.offboard_system_id
        if want and src[0] != want:
            off.count("wrong_system")
            return
        generic = self._sender_type.get(src) == MAV_TYPE_GENERIC
        sp, reason = parse_set_attitude_target(
            self.t_s,
            msg.time_boot_ms,
            msg.type_mask,
            msg.q,
            (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate),
            msg.thrust,
            off.thrust_norm,
            generic,
        )
        if generic:
            off.count("thrust_from_generic_sender")
        if sp is None:
            off.count(reason)
            return
        if not self._lockstep_answer(sp):
            off.accept(sp)

    def _on_position_target(self, msg, src: tuple[int, int]) -> None:
        """SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT (:mod:`position_offboard`)."""
        off = self.offboard
        if not self._addressed_to_us(msg):
            off.count("wrong_target")
            return
        want = self.cfg.offboard_system_id
        if want and src[0] != want:
            off.count("wrong_system")
            return
        vel = (msg.vx, msg.vy, msg.vz)
        acc = (msg.afx, msg.afy, msg.afz)
        if msg.get_msgId() == M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED:
            yaw_ned = math.pi / 2.0 - self.state.euler_rad[2]
            sp, reason, text = parse_set_position_target_local_ned(
                self.t_s, msg.time_boot_ms, msg.coordinate_frame, msg.type_mask,
                (msg.x, msg.y, msg.z), vel, acc, msg.yaw, msg.yaw_rate, yaw_ned,
                off.thrust_norm,
            )  # fmt: skip
        else:
            home_alt = self.home_geo.alt_m if self.home_geo is not None else None
            sp, reason, text = parse_set_position_target_global_int(
                self.t_s, msg.time_boot_ms, msg.coordinate_frame, msg.type_mask,
                msg.lat_int, msg.lon_int, msg.alt, vel, acc, msg.yaw, msg.yaw_rate,
                self.origin, home_alt, off.thrust_norm,
            )  # fmt: skip
        if text is not None:
            self.commander.events.append(md.StatusText(md.SEV_CRITICAL, text))
        if sp is None:
            off.count(f"position_{reason}")
            return
        if not self._lockstep_answer(sp):  # type: ignore[arg-type]
            off.accept(sp)  # type: ignore[arg-type]

    def _lockstep_answer(self, sp: OffboardSetpoint) -> bool:
        """Lockstep-offboard: queue an echo setpoint for its effective time; True if queued.

        A setpoint whose ``time_boot_ms`` echoes one of our telemetry frames (within the
        last 5 s of sim time) answers every frame up to it and takes effect exactly
        ``lockstep_deadline_ms`` after that frame, whatever the wall-clock timing, which
        makes runs deterministic. Other setpoints (e.g. MAVSDK's own clock) apply at once.
        """
        if not self.cfg.lockstep_offboard or self.time_usec is None:
            return False
        now_ms = self.time_usec * 1e-3
        tb = sp.time_boot_ms
        if not now_ms - 5000.0 <= tb <= now_ms + 1.0:
            return False
        if not self._ls_attached:
            self._ls_attached = True
            _counter(self.counts, "lockstep_attached")
        frames = self._ls_frames
        while frames and frames[0] <= tb:
            frames.popleft()
        t_eff = (tb + self.cfg.lockstep_deadline_ms) * 1e-3
        if t_eff <= self.t_s:  # late (after a timeout release): apply now
            self.offboard.accept(sp)
        else:
            self._ls_queue.append((t_eff, sp))
        if self._pending is not None and not self._must_wait(self._pending[0]):
            time_usec, sample = self._pending
            self._pending = None
            self._step(time_usec, sample)
        return True

    # ----------------------------------------------------------------- commands
    def _on_command(self, ln: Link, msg, src: tuple[int, int]) -> None:
        w0, n = ln.cmd_window
        window = int(self.t_s)
        n = n + 1 if window == w0 else 1
        ln.cmd_window = (window, n)  # per link: a flood on one link never blocks another
        _counter(self.counts, "commands")
        if n > self.cfg.max_commands_per_s:
            _counter(self.counts, "command_flood_dropped")
            return
        is_int = msg.get_msgId() == M.MAVLINK_MSG_ID_COMMAND_INT
        p = [msg.param1, msg.param2, msg.param3, msg.param4]
        if is_int:
            p += [msg.x, msg.y, msg.z]
        else:
            p += [msg.param5, msg.param6, msg.param7]
        result = self._command(ln, int(msg.command), p)
        if result is None:  # PX4 sends no COMMAND_ACK for this one
            return
        ack = self._builder.mav.command_ack_encode(msg.command, result, 0, 0, src[0], src[1])
        ln.pack(ack)

    def _command(self, ln: Link, cmd: int, p: list[float]) -> int | None:
        """Execute one command (:func:`sitl_plant.vehicle.commands.execute`); MAV_RESULT."""
        return commands.execute(self, ln, cmd, p)

    def count(self, key: str, n: int = 1) -> None:
        """Increment event counter ``key`` (see :meth:`counters`)."""
        _counter(self.counts, key, n)

    def set_takeoff_altitude(self, alt_amsl_m: float) -> None:
        """NAV_TAKEOFF's altitude [m AMSL] for the AUTO.TAKEOFF being entered."""
        self._takeoff_alt_amsl = alt_amsl_m
        self._mode_seen = None  # type: ignore[assignment]  # re-enter with the altitude

    # ================================================================= counters
    def counters(self) -> dict[str, int]:
        """All bad-input and event counters, flat."""
        out = dict(self.counts)
        for k, v in self.offboard.counts.items():
            out[f"setpoint_{k}"] = v
        for k, v in self.commander.counts.items():
            out[f"refused_{k}"] = v
        out["param_rejected_sets"] = self.params.rejected_sets
        if self.signing:
            for name, ln in self.links.items():
                for k, v in signing_counts(ln.mav).items():
                    out[f"{name}_{k}"] = v
        return out
