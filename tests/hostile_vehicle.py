"""A hostile PX4 over real loopback UDP: the scripted PX4-like vehicle of
``tests/test_daemon_fakevehicle.py`` with attacks switched on in flight.

The attack starts once the vehicle is armed in OFFBOARD at ``attack_alt_m`` (its own
clock: ``attack_t0_s``) and lasts ``attack_s`` seconds of vehicle time (``inf``: to the
end). Attacks (``attack=``):

* ``pos_nan`` / ``pos_inf`` / ``pos_1e30``: LOCAL_POSITION_NED x, y, z (and velocity)
  replaced by that value;
* ``q_zero`` / ``q_two``: ATTITUDE_QUATERNION q = (0, 0, 0, 0) or (2, 0, 0, 0);
* ``clock_back`` / ``clock_forward``: every ``time_boot_ms`` from then on shifted by
  -5 s / +5 s (the physics runs on);
* ``foreign_hb_same_sysid``: HEARTBEATs from *another address* with our system id,
  armed, POSCTL (a spoofed mode change), at 10 Hz;
* ``foreign_hb_other_sysid``: the same from another address with system id 7, plus a
  heartbeat from our own address with system id 7;
* ``spoof_mode_component``: our address, our system id, component 2, claiming POSCTL;
* ``flood_foreign``: ``flood_per_s`` valid messages per second from another address;
* ``flood_own``: ``flood_per_s`` valid, irrelevant messages (SYS_STATUS) from our address;
* ``estimator_lost``: ESTIMATOR_STATUS (sent at 1 Hz of vehicle time, flags 831 as PX4
  v1.14.3 sends them with GPS fused) reports the attitude only (flags 1): the position
  and velocity estimate is gone;
* ``prelock_spoof``: from the start (before any flight), HEARTBEATs with our system and
  component id from *another address* at 10 Hz: two addresses claim to be the vehicle.

Lockstep (the default) keeps a loaded machine from mattering: once the daemon answers
telemetry, while disarmed or in OFFBOARD, the vehicle waits (bounded: 0.5 s of wall
time) for the setpoint answering its latest frame. During an attack it runs free at
``attack_speed`` (1: real time, as a real PX4 would: a daemon that rejects a frame cannot
echo it, and the daemon's wall-clock and vehicle-clock timeouts then keep their real
order); outside OFFBOARD at ``speed`` x real time.

``log.setpoints`` holds every SET_ATTITUDE_TARGET received (wall time, message);
``stranger_rx`` counts what the foreign address received from the daemon.
"""

from __future__ import annotations

import math
import socket
import time

from pymavlink.dialects.v20 import common as mavlink2
from test_daemon_fakevehicle import FakeVehicle

from autopilot.link import codec as C

ATTACKS = (
    "none",
    "pos_nan",
    "pos_inf",
    "pos_1e30",
    "q_zero",
    "q_two",
    "clock_back",
    "clock_forward",
    "foreign_hb_same_sysid",
    "foreign_hb_other_sysid",
    "spoof_mode_component",
    "flood_foreign",
    "flood_own",
    "estimator_lost",
    "prelock_spoof",
)
_POS_VALUE = {"pos_nan": math.nan, "pos_inf": math.inf, "pos_1e30": 1e30}
POSCTL = (3 << 16) | (0 << 24)
OFFBOARD = 6 << 16


class HostileVehicle(FakeVehicle):
    """A :class:`FakeVehicle` that attacks the daemon in flight (module docstring)."""

    def __init__(
        self,
        daemon_port: int,
        attack: str = "none",
        attack_alt_m: float = 1.0,
        attack_s: float = math.inf,
        flood_per_s: float = 5000.0,
        attack_speed: float = 1.0,
        **kw,
    ):
        if attack not in ATTACKS:
            raise ValueError(f"unknown attack {attack!r}; one of {ATTACKS}")
        kw.setdefault("lockstep", True)
        kw.setdefault("speed", 2.0)
        super().__init__(daemon_port, **kw)
        self.attack, self.attack_alt_m, self.attack_s = attack, attack_alt_m, attack_s
        self.flood_per_s = flood_per_s
        self.attack_speed = attack_speed
        self.attack_t0_s: float | None = None
        self.clock_offset_ms = 0
        self.stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.stranger.bind(("127.0.0.1", 0))
        self.stranger.setblocking(False)
        self.stranger_rx: list[bytes] = []
        self._foreign_mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        self._other_mav = mavlink2.MAVLink(None, srcSystem=7, srcComponent=1)
        self._comp2_mav = mavlink2.MAVLink(None, srcSystem=self.sysid, srcComponent=2)
        self._next_foreign_t = 0.0
        self._next_estimator_t = 0.0
        self._flood_wall = None

    # ------------------------------------------------------------------ state
    @property
    def attacking(self) -> bool:
        t0 = self.attack_t0_s
        return t0 is not None and self.t - t0 <= self.attack_s

    def _maybe_start(self) -> None:
        if (
            self.attack_t0_s is None
            and self.attack != "none"
            and self.armed
            and self.mode == "OFFBOARD"
            and self.altitude_m >= self.attack_alt_m
        ):
            self.attack_t0_s = self.t
            if self.attack == "clock_back":
                self.clock_offset_ms = -5000
            elif self.attack == "clock_forward":
                self.clock_offset_ms = 5000

    def stop(self):
        log = super().stop()
        self._drain_stranger()
        self.stranger.close()
        return log

    # ------------------------------------------------------------------ io
    def _sendto(self, mav: mavlink2.MAVLink, msg, sock: socket.socket) -> None:
        try:
            sock.sendto(msg.pack(mav), self.dest)
        except OSError:
            pass
        mav.seq = (mav.seq + 1) % 256

    def _drain_stranger(self) -> None:
        while True:
            try:
                data, _ = self.stranger.recvfrom(65535)
            except (BlockingIOError, OSError):
                return
            self.stranger_rx.append(data)

    def stranger_setpoints(self) -> int:
        """SET_ATTITUDE_TARGETs the foreign address received."""
        p = mavlink2.MAVLink(None)
        p.robust_parsing = True
        n = 0
        for d in self.stranger_rx:
            n += sum(m.get_type() == "SET_ATTITUDE_TARGET" for m in p.parse_buffer(d) or [])
        return n

    # ------------------------------------------------------------------ telemetry
    def _telemetry(self, frame: int) -> None:
        self._maybe_start()
        ms = int(round(self.t * 1000)) + self.clock_offset_ms
        self.log.telemetry_times.append(time.monotonic())
        self.log.telemetry_ms.append(ms)
        pos, vel, q = list(self.pos), list(self.vel), tuple(self.q)
        if self.attacking:
            a = self.attack
            if a in _POS_VALUE:
                pos = vel = [_POS_VALUE[a]] * 3
            elif a == "q_zero":
                q = (0.0, 0.0, 0.0, 0.0)
            elif a == "q_two":
                q = (2.0, 0.0, 0.0, 0.0)
        att = mavlink2.MAVLink_attitude_quaternion_message(ms, *q, 0.0, 0.0, 0.0, [0.0] * 4)
        lpn = mavlink2.MAVLink_local_position_ned_message(ms, *pos, *vel)
        self._send(lpn)
        self._send(att)
        self._awaiting_ms = ms
        if self.t >= self._next_estimator_t:
            self._next_estimator_t = self.t + 1.0
            flags = 1 if self.attacking and self.attack == "estimator_lost" else 831
            self._send(
                mavlink2.MAVLink_estimator_status_message(
                    ms * 1000, flags, 0, 0, 0, 0, 0, 0, 0.5, 0.5
                )
            )
        if self.attack == "prelock_spoof" and self.t >= self._next_foreign_t:
            self._next_foreign_t = self.t + 0.1
            hb = mavlink2.MAVLink_heartbeat_message(2, 12, 1 | 8, 4 << 16 | 3 << 24, 3, 3)
            self._sendto(self._foreign_mav, hb, self.stranger)
        if self.attacking:
            self._attack_extras()
        self._drain_stranger()

    def _attack_extras(self) -> None:
        a = self.attack
        hb = mavlink2.MAVLink_heartbeat_message(2, 12, 1 | 8 | 128, POSCTL, 4, 3)
        if a in ("foreign_hb_same_sysid", "foreign_hb_other_sysid", "spoof_mode_component"):
            if self.t < self._next_foreign_t:
                return
            self._next_foreign_t = self.t + 0.1
            if a == "foreign_hb_same_sysid":
                self._sendto(self._foreign_mav, hb, self.stranger)
            elif a == "foreign_hb_other_sysid":
                self._sendto(self._other_mav, hb, self.stranger)
                self._sendto(self._other_mav, hb, self.sock)
            else:
                self._sendto(self._comp2_mav, hb, self.sock)
        elif a in ("flood_foreign", "flood_own"):
            now = time.monotonic()
            if self._flood_wall is None:
                self._flood_wall = now
            n = int((now - self._flood_wall) * self.flood_per_s)
            if n <= 0:
                return
            self._flood_wall += n / self.flood_per_s
            n = min(n, 2000)
            if a == "flood_foreign":
                m = mavlink2.MAVLink_heartbeat_message(2, 12, 1 | 8 | 128, POSCTL, 4, 3)
                sock, mav = self.stranger, self._foreign_mav
            else:
                m = mavlink2.MAVLink_sys_status_message(
                    0, 0, 0, 500, 12000, -1, -1, 0, 0, 0, 0, 0, 0
                )
                sock, mav = self.sock, self.mav
            data = b"".join(self._pack_next(mav, m) for _ in range(min(n, 10)))
            for _ in range(max(1, n // 10)):
                try:
                    sock.sendto(data, self.dest)
                except OSError:
                    break

    @staticmethod
    def _pack_next(mav, msg) -> bytes:
        b = msg.pack(mav)
        mav.seq = (mav.seq + 1) % 256
        return b

    # ------------------------------------------------------------------ loop
    def _run(self) -> None:
        dt = 1.0 / self.rate_hz
        frame = 0
        next_hb = 0.0
        next_ess = 0.0
        wall_next = time.monotonic()
        while not self._stop.is_set():
            self._recv_all()
            waiting = (
                self.lockstep
                and not self._answered
                and frame > 0
                and bool(self.log.setpoints)  # the daemon is answering telemetry
                and not self.attacking
                and (self.mode == "OFFBOARD" or not self.armed)
            )
            if waiting and time.monotonic() - wall_next < 0.5:
                time.sleep(0.0002)
                continue
            if waiting and self.armed:
                self.log.lockstep_timeouts += 1
            self._physics(dt)
            self.t += dt
            frame += 1
            self._telemetry(frame)
            self._answered = False
            if self.t >= next_hb:
                self._heartbeat()
                next_hb = self.t + 1.0
            if self.t >= next_ess:
                on_ground = self.pos[2] >= -0.01 and not (
                    self.armed and self.sp_thrust > self.hover and self.mode == "OFFBOARD"
                )
                self._send(mavlink2.MAVLink_extended_sys_state_message(0, 1 if on_ground else 2))
                next_ess = self.t + 0.2
            in_lockstep = (
                self.lockstep
                and bool(self.log.setpoints)
                and not self.attacking
                and (self.mode == "OFFBOARD" or not self.armed)
            )
            if in_lockstep:
                wall_next = time.monotonic()
            else:
                wall_next += dt / (self.attack_speed if self.attacking else self.speed)
                delay = wall_next - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                elif delay < -0.05:
                    wall_next = time.monotonic()


def custom_mode(name: str) -> int:
    """PX4 custom_mode of a mode name."""
    main, sub = C.PX4_MODES[name]
    return (main << 16) | (sub << 24)
