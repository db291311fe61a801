"""The conformance suite's pymavlink client: one connection, a receive thread, the vehicle clock.

The same client talks to PX4 SIH and to the virtual Pixhawk. It sends first
(``udpout:``), as PX4 answers whoever sent to its listening port. Time is the vehicle's:
:attr:`Client.now_ms` is the newest ``time_boot_ms`` received, and every wait that depends on
the vehicle's progress counts vehicle time, with a wall-clock cap (PX4 may run faster than
real time, the loaded machine slower).
"""

from __future__ import annotations

import math
import socket
import struct
import threading
import time
from collections import deque
from collections.abc import Callable

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as M

#: messages whose time_boot_ms / time_usec advance the vehicle clock
_CLOCKED = {"ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "ATTITUDE_QUATERNION"}

MODES = {
    "MANUAL": (1, 0),
    "ALTCTL": (2, 0),
    "POSCTL": (3, 0),
    "OFFBOARD": (6, 0),
    "STABILIZED": (7, 0),
    "TAKEOFF": (4, 2),
    "LOITER": (4, 3),
    "MISSION": (4, 4),
    "RTL": (4, 5),
    "LAND": (4, 6),
}


def custom_mode(name: str) -> int:
    main, sub = MODES[name]
    return main << 16 | sub << 24


def mode_name(cm: int) -> str:
    for name in MODES:
        if custom_mode(name) == cm:
            return name
    return f"?{cm}"


class Client:
    """A MAVLink peer of the vehicle at ``url`` (pymavlink URL).

    Parameters
    ----------
    url : e.g. ``udpout:127.0.0.1:14580``.
    target : the vehicle's system id.
    source_system, source_component : our address (MAVSDK-like ground station 245/190).
    mav_type : our HEARTBEAT type. PX4 sends STATUSTEXT only on a link that hears a GCS
        (MAV_TYPE_GCS) heartbeat; SET_ATTITUDE_TARGET thrust needs a non-GENERIC sender.
    """

    def __init__(
        self,
        url: str,
        target: int,
        source_system: int = 245,
        source_component: int = 190,
        mav_type: int = M.MAV_TYPE_GCS,
    ):
        self.target = target
        self.mav_type = mav_type
        self.c = mavutil.mavlink_connection(
            url, source_system=source_system, source_component=source_component, dialect="common"
        )
        try:  # a loaded machine: let the kernel hold bursts while this thread waits
            self.c.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        except (AttributeError, OSError):
            pass
        self._lock = threading.Lock()
        self._cv = threading.Condition()
        self.now_ms = 0
        self.last: dict[str, object] = {}
        #: (wall s, sim ms, msg, number) of every message received
        self.log: deque[tuple[float, int, object, int]] = deque(maxlen=200_000)
        self._n = 0
        self.hb = None
        self.texts: list[tuple[int, object]] = []
        self._sp: Callable[[], None] | None = None
        self._sp_period = 0.02
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name="conf-client")
        self.heartbeat()
        self._thread.start()

    # ------------------------------------------------------------------ plumbing
    def send(self, fn: str, *args) -> None:
        with self._lock:
            getattr(self.c.mav, fn)(*args)

    def heartbeat(self) -> None:
        self.send("heartbeat_send", self.mav_type, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def _run(self) -> None:
        next_hb = 0.0
        next_sp = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_hb:
                next_hb = now + 0.2  # PX4 at speed S must hear one within 3 s sim
                self.heartbeat()
            sp = self._sp
            if sp is not None and now >= next_sp:
                next_sp = now + self._sp_period
                try:
                    sp()
                except Exception:  # noqa: BLE001 - a broken stream shows up in the tests
                    pass
            try:
                m = self.c.recv_match(blocking=True, timeout=0.005)
            except (OSError, ConnectionError):
                m = None
            while m is not None:
                self._take(m)
                try:
                    m = self.c.recv_match(blocking=False)
                except (OSError, ConnectionError):
                    m = None

    def _take(self, m) -> None:
        t = m.get_type()
        if t == "BAD_DATA":
            return
        if m.get_srcSystem() != self.target:
            return
        if t in _CLOCKED and hasattr(m, "time_boot_ms"):
            self.now_ms = max(self.now_ms, int(m.time_boot_ms))
        if t == "HEARTBEAT" and m.get_srcComponent() == 1:
            self.hb = m
        if t == "STATUSTEXT":
            self.texts.append((self.now_ms, m))
        with self._cv:
            self.last[t] = m
            self._n += 1
            self.log.append((time.monotonic(), self.now_ms, m, self._n))
            self._cv.notify_all()

    def _new(self, start: float, after: int) -> list[tuple[float, int, object, int]]:
        """Log entries numbered above ``after`` and received at/after wall time ``start``."""
        out = []
        with self._cv:
            for e in reversed(self.log):
                if e[3] <= after or e[0] < start:
                    break
                out.append(e)
        out.reverse()
        return out

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.c.close()

    # ------------------------------------------------------------------ waiting
    def wait_msg(
        self,
        pred: Callable[[object], bool] | str,
        timeout_s: float = 5.0,
        since: float | None = None,
    ):
        """First message (received after ``since`` wall time, default now) matching ``pred``
        (a callable or a message type); None after ``timeout_s`` wall."""
        if isinstance(pred, str):
            name = pred
            pred = lambda m: m.get_type() == name  # noqa: E731
        start = time.monotonic() if since is None else since
        end = time.monotonic() + timeout_s
        seen = 0
        while True:
            for _, _, m, n in self._new(start, seen):
                seen = n
                if pred(m):
                    return m
            left = end - time.monotonic()
            if left <= 0:
                return None
            with self._cv:
                self._cv.wait(min(left, 0.05))

    def collect(self, sim_s: float, wall_cap_s: float = 60.0) -> list[tuple[int, object]]:
        """Every message received during the next ``sim_s`` of vehicle time: (sim ms, msg)."""
        t0 = self.wait_clock()
        w0 = time.monotonic()
        self.sleep_sim(sim_s, wall_cap_s)
        return [(ms, m) for _, ms, m, _ in self._new(w0, 0) if t0 <= ms]

    def wait_clock(self, timeout_s: float = 20.0) -> int:
        """The vehicle clock [ms] once it is known."""
        end = time.monotonic() + timeout_s
        while self.now_ms == 0 and time.monotonic() < end:
            time.sleep(0.01)
        assert self.now_ms, "no time_boot_ms received from the vehicle"
        return self.now_ms

    def sleep_sim(self, sim_s: float, wall_cap_s: float = 60.0) -> None:
        """Wait ``sim_s`` seconds of vehicle time (wall-clock cap ``wall_cap_s``)."""
        t_end = self.wait_clock() + sim_s * 1000.0
        end = time.monotonic() + wall_cap_s
        while self.now_ms < t_end:
            assert time.monotonic() < end, f"vehicle clock stalled at {self.now_ms} ms"
            time.sleep(0.005)

    def wait_until(self, cond: Callable[[], bool], sim_s: float, wall_cap_s: float = 90.0) -> bool:
        """Poll ``cond`` until true or ``sim_s`` of vehicle time passed."""
        t_end = self.wait_clock() + sim_s * 1000.0
        end = time.monotonic() + wall_cap_s
        while True:
            if cond():
                return True
            if self.now_ms >= t_end or time.monotonic() > end:
                return cond()
            time.sleep(0.01)

    # ------------------------------------------------------------------ commands
    def command(self, cmd: int, *p: float, timeout_s: float = 3.0, tries: int = 3):
        """COMMAND_LONG ``cmd``; the COMMAND_ACK (None if none came), MAVSDK-like retries."""
        p = tuple(float(v) for v in p) + (0.0,) * (7 - len(p))
        for _ in range(tries):
            since = time.monotonic()
            self.send("command_long_send", self.target, 1, cmd, 0, *p)
            ack = self.wait_msg(
                lambda m: (
                    m.get_type() == "COMMAND_ACK"
                    and m.command == cmd
                    and m.result != M.MAV_RESULT_IN_PROGRESS
                ),
                timeout_s,
                since,
            )
            if ack is not None:
                return ack
        return None

    def result(self, cmd: int, *p: float, **kw) -> int | None:
        ack = self.command(cmd, *p, **kw)
        return None if ack is None else ack.result

    def command_int(self, cmd: int, frame: int, p1=0.0, p2=0.0, p3=0.0, p4=0.0, x=0, y=0, z=0.0):
        since = time.monotonic()
        self.send("command_int_send", self.target, 1, frame, cmd, 0, 0, p1, p2, p3, p4, x, y, z)
        ack = self.wait_msg(
            lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd, 3.0, since
        )
        return None if ack is None else ack.result

    def set_mode(self, name: str) -> int | None:
        main, sub = MODES[name]
        return self.result(M.MAV_CMD_DO_SET_MODE, 1, main, sub)

    def arm(self, force: bool = False) -> int | None:
        return self.result(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196 if force else 0)

    def disarm(self, force: bool = False) -> int | None:
        return self.result(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196 if force else 0)

    def wait_mode(self, name: str, sim_s: float = 5.0) -> bool:
        cm = custom_mode(name)
        return self.wait_until(lambda: self.hb is not None and self.hb.custom_mode == cm, sim_s)

    def armed(self) -> bool:
        return bool(self.hb is not None and self.hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)

    def wait_armed(self, armed: bool, sim_s: float = 5.0) -> bool:
        return self.wait_until(lambda: self.armed() == armed, sim_s)

    # ------------------------------------------------------------------ setpoint streams
    def stream(self, fn: Callable[[], None] | None, period_s: float = 0.02) -> None:
        """Send ``fn()`` every ``period_s`` wall seconds from the client thread (None: stop)."""
        self._sp_period = period_s
        self._sp = fn

    def attitude_stream(self, thrust: float, type_mask: int = 0x07, q=(1.0, 0.0, 0.0, 0.0)):
        def sp() -> None:
            self.send(
                "set_attitude_target_send",
                self.now_ms, self.target, 1, type_mask, list(q), 0.0, 0.0, 0.0, thrust,
            )  # fmt: skip

        self.stream(sp)

    def local_ned_stream(self, type_mask: int, pos=(0.0, 0.0, 0.0), vel=(0.0, 0.0, 0.0),
                         acc=(0.0, 0.0, 0.0), yaw=0.0, yaw_rate=0.0,
                         frame: int = M.MAV_FRAME_LOCAL_NED):  # fmt: skip
        def sp() -> None:
            self.send(
                "set_position_target_local_ned_send",
                self.now_ms, self.target, 1, frame, type_mask, *pos, *vel, *acc, yaw, yaw_rate,
            )  # fmt: skip

        self.stream(sp)

    def position(self):
        """The newest LOCAL_POSITION_NED (or None)."""
        return self.last.get("LOCAL_POSITION_NED")

    def params(self) -> dict[str, object]:
        """PARAM_REQUEST_LIST: every PARAM_VALUE, by name (waits until param_count is met)."""
        got: dict[str, object] = {}
        since = time.monotonic()
        self.send("param_request_list_send", self.target, 1)
        end = time.monotonic() + 60.0
        count = None
        seen = 0
        last_new = time.monotonic()
        while time.monotonic() < end:
            for _, _, m, n in self._new(since, seen):
                seen = n
                if m.get_type() == "PARAM_VALUE":
                    got[m.param_id] = m
                    count = m.param_count
                    last_new = time.monotonic()
            if count is not None and len(got) >= count:
                break
            if time.monotonic() - last_new > 1.5:  # the list is over: fetch what was lost
                break
            time.sleep(0.05)
        # as MAVSDK and QGC do: read the indices that were lost (a loaded machine drops)
        for _ in range(3):
            if count is None:
                break
            have = {pv.param_index for pv in got.values()}
            missing = [i for i in range(count) if i not in have]
            if not missing:
                break
            since = time.monotonic()
            for i in missing:
                self.send("param_request_read_send", self.target, 1, b"", i)
            end = time.monotonic() + 3.0
            seen = 0
            while time.monotonic() < end and len(have) < count:
                for _, _, m, n in self._new(since, seen):
                    seen = n
                    if m.get_type() == "PARAM_VALUE":
                        got[m.param_id] = m
                        have.add(m.param_index)
                time.sleep(0.05)
        return got

    def param(self, name: str, timeout_s: float = 3.0):
        since = time.monotonic()
        self.send("param_request_read_send", self.target, 1, name.encode(), -1)
        return self.wait_msg(
            lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name, timeout_s, since
        )

    def set_param(self, name: str, value: float, ptype: int, timeout_s: float = 3.0):
        """PARAM_SET (INT32 values bytewise, as PX4 and MAVSDK encode them); the echo."""
        wire = int_to_wire(int(value)) if ptype == M.MAV_PARAM_TYPE_INT32 else float(value)
        since = time.monotonic()
        self.send("param_set_send", self.target, 1, name.encode(), wire, ptype)
        return self.wait_msg(
            lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name, timeout_s, since
        )


def int_to_wire(v: int) -> float:
    """An INT32 parameter value as PARAM_* carries it (bytewise in the float field)."""
    return struct.unpack("<f", struct.pack("<i", v))[0]


def wire_to_int(f: float) -> int:
    return struct.unpack("<i", struct.pack("<f", f))[0]


def param_number(pv) -> float:
    """The value of a PARAM_VALUE (INT32 decoded bytewise)."""
    if pv.param_type == M.MAV_PARAM_TYPE_INT32:
        return float(wire_to_int(pv.param_value))
    return float(pv.param_value)


def finite(*v: float) -> bool:
    return all(math.isfinite(x) for x in v)
