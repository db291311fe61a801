"""A UDP fault proxy for a MAVLink link, with a setpoint checker on the uplink.

::

    vehicle  --(sends first)-->  [listen]  proxy  [ephemeral] -->  [to] daemon (udpin)
    vehicle  <-------------------[listen]  proxy  [ephemeral] <---      daemon

The side that sends first talks to ``listen``; the proxy forwards to ``to`` from an
ephemeral socket and sends what comes back on it to the last address heard on
``listen``. With ``sitl-plant run --offboard-remote 127.0.0.1:LISTEN`` the vehicle is
that first sender (``vehicle_side="listen"``, the default); to put the proxy in front of
a vehicle that waits to be addressed (PX4's 14580+N), use ``vehicle_side="to"``.
Directions are named from the vehicle: **down** is vehicle -> daemon (telemetry), **up**
is daemon -> vehicle (commands, setpoints).

What happens to each datagram is :mod:`sitl_plant.faults` (pure, seeded). This module
owns the sockets, the clock and a parsing tap:

* every SET_ATTITUDE_TARGET on the uplink is checked as it arrives (before any fault):
  finite fields, |q| = 1 +- 1e-3, thrust in [0, 1], ZYX roll and pitch within the tilt
  limit (:func:`check_attitude_target`), and recorded (:class:`SetpointTap`);
* the vehicle clock is read from the downlink (the largest ``time_boot_ms`` sent by
  component 1), and listeners see every parsed message with both clocks.

**Clocks.** ``clock="wall"`` schedules delays on ``time.monotonic()``. ``clock="vehicle"``
schedules them on the vehicle clock read from the downlink: a datagram is delivered once
telemetry stamped ``delay`` later has arrived, so delays stay delays *of the vehicle's
time* however fast or slow a lockstep vehicle runs (resolution: the telemetry period).
Before the first time-stamped message, traffic passes unchanged. A vehicle whose clock
stands still (a lockstep vehicle waiting for an answer that the proxy holds) stands the
proxy's clock still too, so delays need a free-running vehicle; loss, duplication,
reordering with a zero hold, and garbage work with either.
"""

from __future__ import annotations

import heapq
import itertools
import json
import math
import os
import select
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink2

from autopilot.frames import euler_zyx_from_quat
from sitl_plant.faults import FaultModel, ProxyFaults

UP, DOWN = "up", "down"
#: |q| tolerance of a setpoint quaternion
Q_NORM_TOL = 1e-3
#: margin on the tilt limit [deg] (float32 quaternion round-off)
TILT_TOL_DEG = 0.05
#: violations kept in full (the count is always exact)
MAX_KEPT_VIOLATIONS = 100

Listener = Callable[[str, object, float | None, float], None]


def check_attitude_target(
    q_wxyz: tuple[float, float, float, float],
    thrust: float,
    body_rates_rad_s: tuple[float, float, float],
    tilt_max_deg: float,
) -> list[str]:
    """Problems of one SET_ATTITUDE_TARGET (empty if none).

    Parameters
    ----------
    q_wxyz : 4 floats
        Attitude body FRD -> NED (w, x, y, z).
    thrust : float
        Normalised collective thrust.
    body_rates_rad_s : 3 floats
        Body rates [rad/s] (checked finite only).
    tilt_max_deg : float
        Limit on |roll| and |pitch| [deg] (ZYX Euler angles of ``q``), as the daemon's
        ``limits.tilt_max_deg`` bounds each axis.
    """
    vals = (*q_wxyz, thrust, *body_rates_rad_s)
    if not all(math.isfinite(v) for v in vals):
        return [f"non-finite field in q={q_wxyz} thrust={thrust} rates={body_rates_rad_s}"]
    problems = []
    norm = math.sqrt(sum(v * v for v in q_wxyz))
    if abs(norm - 1.0) > Q_NORM_TOL:
        problems.append(f"|q| = {norm:.6g}, not 1 +- {Q_NORM_TOL:g}")
    if not 0.0 <= thrust <= 1.0:
        problems.append(f"thrust {thrust:.6g} outside [0, 1]")
    if norm > 0.0:
        roll, pitch, _ = euler_zyx_from_quat(tuple(v / norm for v in q_wxyz))
        worst = max(abs(math.degrees(roll)), abs(math.degrees(pitch)))
        if worst > tilt_max_deg + TILT_TOL_DEG:
            problems.append(f"tilt {worst:.3f} deg beyond the {tilt_max_deg:g} deg limit")
    return problems


def tilt_deg(q_wxyz: tuple[float, float, float, float]) -> float:
    """max(|roll|, |pitch|) [deg] of a quaternion (normalised first; nan if zero)."""
    norm = math.sqrt(sum(v * v for v in q_wxyz))
    if not (norm > 0.0 and math.isfinite(norm)):
        return math.nan
    roll, pitch, _ = euler_zyx_from_quat(tuple(v / norm for v in q_wxyz))
    return max(abs(math.degrees(roll)), abs(math.degrees(pitch)))


@dataclass
class SetpointTap:
    """Checks and records every SET_ATTITUDE_TARGET it is shown.

    ``records`` holds one ``(t_mono_s, t_vehicle_s, time_boot_ms, tilt_deg, thrust)`` per
    setpoint; ``violations`` the first :data:`MAX_KEPT_VIOLATIONS` problems found
    (``n_violations`` counts them all).
    """

    tilt_max_deg: float = 12.0
    checked: int = 0
    n_violations: int = 0
    violations: list[str] = field(default_factory=list)
    records: list[tuple[float, float | None, int, float, float]] = field(default_factory=list)

    def feed(self, msg, t_vehicle_s: float | None, t_mono_s: float) -> None:
        """Check one parsed SET_ATTITUDE_TARGET message."""
        q = tuple(float(v) for v in msg.q)
        thrust = float(msg.thrust)
        rates = (float(msg.body_roll_rate), float(msg.body_pitch_rate), float(msg.body_yaw_rate))
        self.checked += 1
        problems = check_attitude_target(q, thrust, rates, self.tilt_max_deg)
        if problems:
            self.n_violations += 1
            if len(self.violations) < MAX_KEPT_VIOLATIONS:
                self.violations.append(f"setpoint #{self.checked}: " + "; ".join(problems))
        self.records.append((t_mono_s, t_vehicle_s, int(msg.time_boot_ms), tilt_deg(q), thrust))

    def summary(self) -> dict:
        """Counts, worst tilt and thrust range, the kept violations."""
        tilts = [r[3] for r in self.records if math.isfinite(r[3])]
        thrusts = [r[4] for r in self.records if math.isfinite(r[4])]
        return {
            "checked": self.checked,
            "violations": self.n_violations,
            "first_violations": self.violations[:10],
            "max_tilt_deg": max(tilts) if tilts else None,
            "thrust_min": min(thrusts) if thrusts else None,
            "thrust_max": max(thrusts) if thrusts else None,
            "tilt_max_deg": self.tilt_max_deg,
        }


def _parser() -> mavlink2.MAVLink:
    p = mavlink2.MAVLink(None)
    p.robust_parsing = True
    return p


class UdpFaultProxy:
    """The socket runner (see the module docstring). Start with :meth:`start` (a thread)
    or call :meth:`run` in the foreground; :meth:`close` stops it.

    Parameters
    ----------
    listen, to : (host, port)
        Our listening address and where to forward.
    faults : ProxyFaults
        Up/down faults.
    seed : int
        Seed of the fault streams.
    clock : "wall" | "vehicle"
        What delays and garbage rates are counted in.
    vehicle_side : "listen" | "to"
        Which side is the vehicle (names the directions).
    tilt_max_deg : float
        Tilt limit of the setpoint check [deg].
    """

    def __init__(
        self,
        listen: tuple[str, int],
        to: tuple[str, int],
        faults: ProxyFaults | None = None,
        seed: int = 0,
        clock: str = "wall",
        vehicle_side: str = "listen",
        tilt_max_deg: float = 12.0,
    ):
        if clock not in ("wall", "vehicle"):
            raise ValueError(f"clock must be 'wall' or 'vehicle', got {clock!r}")
        if vehicle_side not in ("listen", "to"):
            raise ValueError(f"vehicle_side must be 'listen' or 'to', got {vehicle_side!r}")
        faults = ProxyFaults() if faults is None else faults
        self.faults, self.seed, self.clock = faults, seed, clock
        self.to = to
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(listen)
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind((to[0], 0))
        self.listen = self.front.getsockname()
        self.front.setblocking(False)
        self.back.setblocking(False)
        self.peer: tuple[str, int] | None = None  # last address heard on `listen`
        # front -> back is the vehicle's telemetry when the vehicle talks to `listen`
        self._dir_of_front = DOWN if vehicle_side == "listen" else UP
        up, down = faults.models(seed)
        self.models: dict[str, FaultModel] = {UP: up, DOWN: down}
        self._parsers = {UP: _parser(), DOWN: _parser()}
        self.tap = SetpointTap(tilt_max_deg)
        self.listeners: list[Listener] = []
        self.vehicle_time_s: float | None = None
        self.strangers = 0  # datagrams on the back socket from anyone but `to`
        self.passed_before_clock = 0
        #: False passes everything unchanged (a test may switch the faults on mid-flight)
        self.faults_enabled = True
        self._heap: list[tuple[float, int, str, bytes]] = []
        self._seq = itertools.count()
        self._garbage_t: dict[str, float | None] = {UP: None, DOWN: None}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None

    # ------------------------------------------------------------------ clocks
    def now(self) -> float | None:
        """The proxy's clock [s]: monotonic, or the vehicle's (None before telemetry)."""
        return time.monotonic() if self.clock == "wall" else self.vehicle_time_s

    # ------------------------------------------------------------------ I/O
    def _send(self, direction: str, data: bytes) -> None:
        to_front = direction != self._dir_of_front
        try:
            if to_front:
                if self.peer is not None:
                    self.front.sendto(data, self.peer)
            else:
                self.back.sendto(data, self.to)
        except OSError:
            pass  # a closed peer port: the datagram is lost, as on a network

    def _tap(self, direction: str, data: bytes, t_mono: float) -> None:
        try:
            msgs = self._parsers[direction].parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - a tap never breaks the link
            return
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                continue
            if direction == DOWN and m.get_srcComponent() == 1:
                tb = getattr(m, "time_boot_ms", None)
                if tb is not None:
                    t = tb * 1e-3
                    if self.vehicle_time_s is None or t > self.vehicle_time_s:
                        self.vehicle_time_s = t
            if direction == UP and m.get_type() == "SET_ATTITUDE_TARGET":
                self.tap.feed(m, self.vehicle_time_s, t_mono)
            for fn in self.listeners:
                fn(direction, m, self.vehicle_time_s, t_mono)

    def _receive(self, direction: str, data: bytes) -> None:
        t_mono = time.monotonic()
        self._tap(direction, data, t_mono)
        now = self.now()
        if now is None or not self.faults_enabled:
            self.passed_before_clock += now is None
            self._send(direction, data)
            return
        for at, d in self.models[direction].schedule(now, data):
            heapq.heappush(self._heap, (at, next(self._seq), direction, d))

    def _inject_garbage(self, now: float) -> None:
        for direction, model in self.models.items():
            t0 = self._garbage_t[direction]
            self._garbage_t[direction] = now
            if t0 is not None and self.faults_enabled:
                for at, d in model.garbage(t0, now):
                    heapq.heappush(self._heap, (at, next(self._seq), direction, d))

    def _deliver_due(self, now: float) -> None:
        h = self._heap
        while h and h[0][0] <= now:
            _, _, direction, d = heapq.heappop(h)
            self._send(direction, d)

    # ------------------------------------------------------------------ loop
    def run(self) -> None:
        """Forward until :meth:`close` (the foreground loop)."""
        socks = [self.front, self.back]
        try:
            while not self._stop.is_set():
                now = self.now()
                timeout = 0.05
                if self.clock == "wall" and self._heap:
                    timeout = min(timeout, max(0.0, self._heap[0][0] - now))
                r, _, _ = select.select(socks, [], [], timeout)
                for s in r:
                    for _ in range(256):  # drain, bounded
                        try:
                            data, addr = s.recvfrom(65535)
                        except (BlockingIOError, InterruptedError):
                            break
                        except OSError:
                            break
                        if s is self.front:
                            self.peer = addr
                            self._receive(self._dir_of_front, data)
                        elif addr == self.to:
                            self._receive(UP if self._dir_of_front == DOWN else DOWN, data)
                        else:
                            self.strangers += 1
                now = self.now()
                if now is not None:
                    self._inject_garbage(now)
                    self._deliver_due(now)
        except BaseException as exc:  # noqa: BLE001 - reported by close()/report()
            self.error = exc
            raise

    def start(self) -> UdpFaultProxy:
        """Run in a daemon thread; returns self."""
        self._thread = threading.Thread(target=self.run, name="udp-fault-proxy", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop the loop and close the sockets."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        self.front.close()
        self.back.close()

    def __enter__(self) -> UdpFaultProxy:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ report
    def report(self) -> dict:
        """What crossed the proxy: faults applied per direction and the setpoint check."""
        return {
            "listen": list(self.listen),
            "to": list(self.to),
            "seed": self.seed,
            "clock": self.clock,
            "faults": {UP: asdict(self.faults.up), DOWN: asdict(self.faults.down)},
            "stats": {d: asdict(m.stats) for d, m in self.models.items()},
            "setpoints": self.tap.summary(),
            "vehicle_time_s": self.vehicle_time_s,
            "strangers": self.strangers,
            "passed_before_clock": self.passed_before_clock,
            "error": None if self.error is None else repr(self.error),
        }


def write_report(path: Path, report: dict) -> None:
    """Write ``report`` as JSON atomically (temporary file + rename)."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(report, indent=2) + "\n")
    os.replace(tmp, path)
