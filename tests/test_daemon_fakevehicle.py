"""A scripted PX4-like vehicle on a real loopback UDP socket, for the daemon tests.

It behaves as PX4 v1.14 does on its offboard port (see the reference tlog):
HEARTBEAT (autopilot 12, custom_mode main<<16|sub<<24), COMMAND_ACK for every command,
PARAM_VALUE, AUTOPILOT_VERSION on MAV_CMD_REQUEST_MESSAGE, OFFBOARD only while a
setpoint stream is alive, offboard loss -> POSCTL after COM_OF_LOSS_T, AUTO.LAND lands
and disarms. Its physics is a point mass whose attitude follows the setpoint with a
first-order lag and whose thrust is the setpoint through the same motor model.

Knobs (constructor): refusal results, lockstep (wait for the answer to each frame),
frame-synchronous telemetry or PX4-like unrelated rates, a foreign controller, ...
This module also holds a few tests of the fake itself.
"""

from __future__ import annotations

import math
import socket
import threading
import time
from dataclasses import dataclass, field

import pytest
from conftest import CONFIG, free_udp_port
from pymavlink.dialects.v20 import common as mavlink2

from autopilot import frames
from autopilot.config import load_quad_config
from autopilot.link import codec as C
from autopilot.thrust import make_thrust_map

ONBOARD_MODES = {"OFFBOARD"}


@dataclass
class VehicleLog:
    """What the fake saw and did (read by tests after stop())."""

    setpoints: list = field(default_factory=list)  # (wall_s, msg)
    commands: list = field(default_factory=list)  # (wall_s, command, params)
    modes: list = field(default_factory=list)  # (sim_t, mode)
    armed_changes: list = field(default_factory=list)  # (sim_t, armed)
    max_alt_m: float = 0.0
    setpoint_from: set = field(default_factory=set)
    heartbeats_from: set = field(default_factory=set)
    bad_setpoints: int = 0
    max_sp_tilt_rad: float = 0.0
    mode_requests: list = field(default_factory=list)  # (sim_t, mode name)
    telemetry_times: list = field(default_factory=list)  # wall time of each frame sent
    telemetry_ms: list = field(default_factory=list)  # its time_boot_ms
    lockstep_timeouts: int = 0  # armed frames released without their answer


class FakeVehicle:
    """PX4-like vehicle that sends to 127.0.0.1:``daemon_port``.

    Parameters
    ----------
    daemon_port : int
        The daemon's udpin port.
    sysid : int
        Our system id.
    autopilot : int
        MAV_AUTOPILOT in the heartbeat (12 = PX4).
    offboard_result, arm_result : int or None
        Forced MAV_RESULT for DO_SET_MODE(OFFBOARD) / ARM (None = PX4-like behaviour).
    ack : bool
        Answer commands at all (False: commands are ignored entirely).
    lose_acks : bool
        Execute commands but never send the COMMAND_ACK (lost on the link).
    lockstep : bool
        Advance only when the setpoint answering the latest frame arrived.
    synced : bool
        Position and attitude share one timestamp per frame (else PX4-like rates).
    rate_hz : float
        Telemetry frame rate (attitude rate when not synced; position at 0.6x).
    speed : float
        Sim seconds per wall second (non-lockstep).
    """

    def __init__(
        self,
        daemon_port: int,
        sysid: int = 1,
        autopilot: int = 12,
        offboard_result: int | None = None,
        arm_result: int | None = None,
        ack: bool = True,
        lose_acks: bool = False,
        lockstep: bool = False,
        synced: bool = True,
        rate_hz: float = 100.0,
        speed: float = 1.0,
        hover: float | None = None,
        foreign_setpoints: bool = False,
        heartbeat: bool = True,
        signing_key: bytes | None = None,
        start_armed: bool = False,
        wind_acc_ned: tuple[float, float, float] = (0.0, 0.0, 0.0),
        precise: bool = False,
    ):
        self.quad = load_quad_config(CONFIG / "quad_thesis.yaml")
        af = self.quad.airframe
        self.hover = af.hover_throttle if hover is None else hover
        self.tmap = make_thrust_map(af, self.hover)
        self.mass = af.mass_kg
        self.g = af.gravity_m_s2
        self.dest = ("127.0.0.1", daemon_port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.0)
        self.mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)
        self.mav.robust_parsing = True
        if signing_key is not None:
            self.mav.signing.secret_key = signing_key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = 2
            self.mav.signing.timestamp = int((time.time() - 1420070400) * 1e5)
            self.mav.signing.allow_unsigned_callback = lambda m, i: False
        self.sysid, self.autopilot = sysid, autopilot
        self.offboard_result, self.arm_result, self.ack = offboard_result, arm_result, ack
        self.lose_acks = lose_acks
        self.lockstep, self.synced, self.rate_hz, self.speed = lockstep, synced, rate_hz, speed
        self.foreign_setpoints, self.send_heartbeat = foreign_setpoints, heartbeat
        self.log = VehicleLog()
        self.wind = wind_acc_ned
        self.precise = precise  # spin the last 1.5 ms of each frame (benchmarks)
        # vehicle state (NED)
        self.t = 0.0
        self.pos = [0.0, 0.0, 0.0]
        self.vel = [0.0, 0.0, 0.0]
        self.q = (1.0, 0.0, 0.0, 0.0)
        self.armed = start_armed
        self.mode = "AUTO.LOITER"
        self.sp_q = (1.0, 0.0, 0.0, 0.0)
        self.sp_thrust = 0.0
        self.last_sp_t = -math.inf
        self.landed_since = None
        self.cut_telemetry = False  # set by tests: stop sending anything
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._awaiting_ms: int | None = None
        self._answered = True
        self._rx_buf = b""

    # ------------------------------------------------------------------ control
    def start(self) -> FakeVehicle:
        if self.precise:
            import collections

            self._rx_queue: collections.deque = collections.deque()
            self._rx_thread = threading.Thread(target=self._rx_loop, daemon=True)
            self._rx_thread.start()
        self._thread.start()
        return self

    def stop(self) -> VehicleLog:
        self._stop.set()
        self._thread.join(5.0)
        if self.precise:
            self._rx_thread.join(2.0)
        self.sock.close()
        return self.log

    @property
    def altitude_m(self) -> float:
        return -self.pos[2]

    # ------------------------------------------------------------------ io
    def _send(self, msg) -> None:
        if self.cut_telemetry:
            return
        try:
            self.sock.sendto(msg.pack(self.mav), self.dest)
        except OSError:
            pass
        self.mav.seq = (self.mav.seq + 1) % 256

    def _set_mode(self, mode: str) -> None:
        if mode != self.mode:
            self.mode = mode
            self.log.modes.append((self.t, mode))

    def _set_armed(self, armed: bool) -> None:
        if armed != self.armed:
            self.armed = armed
            self.log.armed_changes.append((self.t, armed))

    def _heartbeat(self) -> None:
        if not self.send_heartbeat:
            return
        main, sub = C.PX4_MODES[self.mode]
        base = 1 | (128 if self.armed else 0) | (8 if self.mode != "MANUAL" else 0)
        self._send(
            mavlink2.MAVLink_heartbeat_message(
                2, self.autopilot, base, (main << 16) | (sub << 24), 4 if self.armed else 3, 3
            )
        )

    def _ack(self, cmd: int, result: int, msg) -> None:
        if self.ack and not self.lose_acks:
            self._send(
                mavlink2.MAVLink_command_ack_message(
                    cmd, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
                )
            )

    def _on_msg(self, msg, t_rx: float | None = None) -> None:
        t = msg.get_type()
        if t == "SET_ATTITUDE_TARGET":
            self.log.setpoints.append((time.monotonic() if t_rx is None else t_rx, msg))
            self.log.setpoint_from.add((msg.get_srcSystem(), msg.get_srcComponent()))
            vals = list(msg.q) + [msg.thrust]
            if (
                not all(math.isfinite(v) for v in vals)
                or not 0.0 <= msg.thrust <= 1.0
                or msg.type_mask in (0,)
                or msg.type_mask & 64
            ):
                self.log.bad_setpoints += 1
                return
            self.sp_q = frames.quat_normalize(tuple(msg.q))
            axis = frames.quat_rotate(self.sp_q, (0.0, 0.0, -1.0))
            self.log.max_sp_tilt_rad = max(
                self.log.max_sp_tilt_rad, math.acos(max(-1.0, min(1.0, -axis[2])))
            )
            self.sp_thrust = msg.thrust
            self.last_sp_t = self.t
            if self._awaiting_ms is not None and msg.time_boot_ms == self._awaiting_ms:
                self._answered = True
        elif t == "HEARTBEAT":
            self.log.heartbeats_from.add((msg.get_srcSystem(), msg.get_srcComponent(), msg.type))
        elif t == "TIMESYNC":
            if msg.tc1 == 0:  # PX4: tc1 = its clock [ns], ts1 echoed
                self._send(mavlink2.MAVLink_timesync_message(int(self.t * 1e9), msg.ts1))
        elif t == "COMMAND_LONG":
            self.log.commands.append(
                (time.monotonic(), msg.command, (msg.param1, msg.param2, msg.param3))
            )
            if self.ack:
                self._on_command(msg)
        elif t == "PARAM_REQUEST_READ":
            name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
            vals = {"MPC_THR_HOVER": self.hover, "COM_OF_LOSS_T": 1.0}
            if name in vals:
                self._send(
                    mavlink2.MAVLink_param_value_message(
                        name.encode(), vals[name], 9, 2, list(vals).index(name)
                    )
                )

    def _on_command(self, msg) -> None:
        cmd = msg.command
        if cmd == C.MAV_CMD_DO_SET_MODE:
            main, sub = int(msg.param2), int(msg.param3)
            name = next((n for n, (m, s) in C.PX4_MODES.items() if m == main and s == sub), None)
            if name is None:
                return self._ack(cmd, 2, msg)
            self.log.mode_requests.append((self.t, name))
            if name == "OFFBOARD":
                if self.offboard_result is not None:
                    r = self.offboard_result
                else:
                    r = 0 if self.t - self.last_sp_t < 0.5 else 1
                if r == 0:
                    self._set_mode("OFFBOARD")
                return self._ack(cmd, r, msg)
            self._set_mode(name)
            return self._ack(cmd, 0, msg)
        if cmd == C.MAV_CMD_COMPONENT_ARM_DISARM:
            if msg.param1 > 0.5:
                if self.arm_result is not None:
                    r = self.arm_result
                else:
                    r = 0 if (self.mode != "OFFBOARD" or self.t - self.last_sp_t < 0.5) else 1
                if r == 0:
                    self._set_armed(True)
                return self._ack(cmd, r, msg)
            self._set_armed(False)
            return self._ack(cmd, 0, msg)
        if cmd == C.MAV_CMD_REQUEST_MESSAGE:
            self._ack(cmd, 0, msg)
            if int(msg.param1) == 148:
                self._send(
                    mavlink2.MAVLink_autopilot_version_message(
                        0xECFF, 0x010E0300, 0, 0, 0, bytes(8), bytes(8), bytes(8), 0, 0, 0
                    )
                )
            return None
        if cmd == C.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._ack(cmd, 0, msg)
        return self._ack(cmd, 3, msg)

    def _recv_all(self) -> None:
        if self.precise:
            while self._rx_queue:
                t_rx, data = self._rx_queue.popleft()
                for m in self.mav.parse_buffer(data) or []:
                    if m.get_type() != "BAD_DATA":
                        self._on_msg(m, t_rx)
            return
        while True:
            try:
                data, _ = self.sock.recvfrom(65535)
            except (BlockingIOError, OSError):
                return
            for m in self.mav.parse_buffer(data) or []:
                if m.get_type() != "BAD_DATA":
                    self._on_msg(m)

    def _rx_loop(self) -> None:
        """precise mode: timestamp every datagram the moment it arrives."""
        import select

        while not self._stop.is_set():
            try:
                r, _, _ = select.select([self.sock], [], [], 0.05)
                if r:
                    data, _ = self.sock.recvfrom(65535)
                    self._rx_queue.append((time.monotonic(), data))
            except (BlockingIOError, OSError, ValueError):
                continue

    # ------------------------------------------------------------------ physics
    def _physics(self, dt: float) -> None:
        if self.mode == "OFFBOARD" and self.t - self.last_sp_t > 1.0:
            self._set_mode("POSCTL")  # PX4: offboard loss -> COM_OBL_RC_ACT position
        if not self.armed:
            self.vel = [0.0, 0.0, 0.0]
            return
        if self.mode == "OFFBOARD":
            q_sp, thrust = self.sp_q, self.tmap.thrust_n(self.sp_thrust)
        elif self.mode in ("AUTO.LAND",):
            q_sp = self._level_q()
            thrust = self.mass * (self.g + 3.0 * (self.vel[2] - 0.7))
        else:  # LOITER / POSCTL: hold altitude
            q_sp = self._level_q()
            thrust = self.mass * (self.g + 3.0 * self.vel[2])
        # attitude: first-order lag towards the setpoint (tau 0.05 s)
        k = min(1.0, dt / 0.05)
        same_side = sum(x * y for x, y in zip(self.q, q_sp, strict=True)) >= 0
        target = q_sp if same_side else tuple(-c for c in q_sp)
        q = tuple(a + k * (b - a) for a, b in zip(self.q, target, strict=True))
        self.q = frames.quat_normalize(q)
        f_ned = frames.quat_rotate(self.q, (0.0, 0.0, -max(0.0, thrust) / self.mass))
        acc = (f_ned[0] + self.wind[0], f_ned[1] + self.wind[1], f_ned[2] + self.g + self.wind[2])
        for i in range(3):
            self.vel[i] += acc[i] * dt
            self.pos[i] += self.vel[i] * dt
        if self.pos[2] >= 0.0:
            self.pos[2] = 0.0
            self.vel = [0.0, 0.0, min(0.0, self.vel[2])]
            if self.mode == "AUTO.LAND":
                self.landed_since = self.landed_since or self.t
                if self.t - self.landed_since > 0.5:
                    self._set_armed(False)
        else:
            self.landed_since = None
        self.log.max_alt_m = max(self.log.max_alt_m, -self.pos[2])

    def _level_q(self):
        _, _, yaw = frames.euler_zyx_from_quat(self.q)
        return frames.quat_from_euler_zyx(0.0, 0.0, yaw)

    def _telemetry(self, frame: int) -> None:
        ms = int(round(self.t * 1000))
        self.log.telemetry_times.append(time.monotonic())
        self.log.telemetry_ms.append(ms)
        att = mavlink2.MAVLink_attitude_quaternion_message(ms, *self.q, 0.0, 0.0, 0.0, [0.0] * 4)
        lpn = mavlink2.MAVLink_local_position_ned_message(ms, *self.pos, *self.vel)
        if self.synced:
            self._send(lpn)
            self._send(att)
        else:
            self._send(att)
            if frame % 3 != 2:  # position at 2/3 of the attitude rate, different times
                lpn = mavlink2.MAVLink_local_position_ned_message(ms - 3, *self.pos, *self.vel)
                self._send(lpn)
        self._awaiting_ms = ms

    def _run(self) -> None:
        dt = 1.0 / self.rate_hz
        frame = 0
        next_hb = 0.0
        next_ess = 0.0
        wall_next = time.monotonic()
        while not self._stop.is_set():
            self._recv_all()
            if self.lockstep and not self._answered and self.mode != "AUTO.LAND" and frame > 0:
                # lockstep: wait (bounded in wall time so tests never hang) for the answer
                if time.monotonic() - wall_next < 0.5:
                    time.sleep(0.0002)
                    continue
                if self.armed:
                    self.log.lockstep_timeouts += 1
            self._physics(dt)
            self.t += dt
            frame += 1
            self._telemetry(frame)
            self._answered = False
            if self.t >= next_hb:
                self._heartbeat()
                next_hb = self.t + 1.0
                if self.foreign_setpoints:
                    other = mavlink2.MAVLink(None, srcSystem=77, srcComponent=191)
                    m = mavlink2.MAVLink_set_attitude_target_message(
                        0, self.sysid, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.5
                    )
                    try:
                        self.sock.sendto(m.pack(other), self.dest)
                    except OSError:
                        pass
            if self.t >= next_ess:
                landed = (
                    1
                    if (
                        self.pos[2] >= -0.01
                        and not (
                            self.armed and self.sp_thrust > self.hover and self.mode == "OFFBOARD"
                        )
                    )
                    else 2
                )
                self._send(mavlink2.MAVLink_extended_sys_state_message(0, landed))
                next_ess = self.t + 0.2
            if self.lockstep:
                wall_next = time.monotonic()
            else:
                wall_next += dt / self.speed
                delay = wall_next - time.monotonic()
                spin = 0.0015 if self.precise else 0.0
                if delay > spin:
                    time.sleep(delay - spin)
                while self.precise and time.monotonic() < wall_next:  # precise frame times
                    self._recv_all()
                if delay < -0.05:
                    wall_next = time.monotonic()


# ============================================================================ self-tests
@pytest.mark.timeout(20)
def test_fake_vehicle_heartbeat_and_ack_roundtrip():
    """GIVEN the fake on a free port WHEN we ask for a mode THEN it acks and switches."""
    port = free_udp_port()
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", port))
    rx.settimeout(2.0)
    v = FakeVehicle(port).start()
    try:
        codec = C.Codec(245, 191, 1, 1)
        data, addr = rx.recvfrom(65535)
        hb = [m for m in codec.parse(data)]
        assert hb
        rx.sendto(codec.encode(codec.set_mode("AUTO.LAND")), addr)
        deadline = time.monotonic() + 3.0
        acks = []
        while time.monotonic() < deadline and not acks:
            data, _ = rx.recvfrom(65535)
            acks = [m for m in codec.parse(data) if m.get_type() == "COMMAND_ACK"]
        assert acks and acks[0].result == 0
        assert v.mode == "AUTO.LAND"
    finally:
        v.stop()
        rx.close()
