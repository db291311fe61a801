"""Helpers for flights against real PX4: the daemon as a subprocess and a relay that sees
its setpoints."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
from pathlib import Path

from pymavlink.dialects.v20 import common as M

REPO = Path(__file__).resolve().parent.parent
STEP_MISSION = REPO / "config" / "missions" / "step.yaml"


def fly_command(mission: Path, url: str, sysid: int, log_dir: Path, *extra: str) -> list[str]:
    """``autopilot fly MISSION --connect URL --sysid N --log DIR`` as an argv."""
    return [
        sys.executable, "-m", "autopilot.cli", "fly", str(mission), "--connect", url,
        "--sysid", str(sysid), "--log", str(log_dir),
        # a generous wall cap for the first heartbeat: PX4 and the hub share a loaded machine
        "--heartbeat-timeout", "60", *extra,
    ]  # fmt: skip


def run_daemon(argv: list[str], wall_cap_s: float) -> subprocess.CompletedProcess:
    """Run the daemon to its end (wall cap only against a hang)."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.run(
        argv, capture_output=True, text=True, timeout=wall_cap_s, cwd=REPO, env=env
    )


class SetpointRelay:
    """UDP relay daemon <-> PX4's offboard port that records, on PX4's clock, when the
    last SET_ATTITUDE_TARGET went through.

    The daemon connects ``udpout:127.0.0.1:<relay.port>``; the relay sends to
    ``px4_port``: PX4's offboard port (14580+N) if nobody talked to it before, else the
    port of its hub (``Px4Sitl.offboard_url``).
    ``px4_time_s`` is the newest ``time_boot_ms`` seen from PX4; ``last_setpoint_px4_s`` is
    that clock when the newest setpoint passed (the setpoint's own ``time_boot_ms`` echoes
    the telemetry it answers, never later).
    """

    def __init__(self, px4_port: int, sysid: int):
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(("127.0.0.1", 0))
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind(("127.0.0.1", 0))
        self.px4 = ("127.0.0.1", px4_port)
        self.port = self.front.getsockname()[1]
        self.sysid = sysid
        self.client: tuple[str, int] | None = None
        self.px4_time_s = float("nan")
        self.last_setpoint_px4_s = float("nan")
        self.setpoints = 0
        self._up = M.MAVLink(None)
        self._up.robust_parsing = True
        self._down = M.MAVLink(None)
        self._down.robust_parsing = True
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, name="setpoint-relay", daemon=True)
        self._t.start()

    def _run(self) -> None:
        import select

        while not self._stop.is_set():
            r, _, _ = select.select([self.front, self.back], [], [], 0.1)
            for sock in r:
                try:
                    data, src = sock.recvfrom(65536)
                except OSError:
                    continue
                if sock is self.front:
                    self.client = src
                    for m in self._up.parse_buffer(data) or []:
                        if m.get_type() == "SET_ATTITUDE_TARGET":
                            self.setpoints += 1
                            self.last_setpoint_px4_s = self.px4_time_s
                    self._send(self.back, data, self.px4)
                else:
                    for m in self._down.parse_buffer(data) or []:
                        t_ms = getattr(m, "time_boot_ms", None)
                        if t_ms is not None and m.get_srcSystem() == self.sysid:
                            self.px4_time_s = max(t_ms * 1e-3, self.px4_time_s)
                    if self.client is not None:
                        self._send(self.front, data, self.client)

    @staticmethod
    def _send(sock: socket.socket, data: bytes, dst) -> None:
        try:
            sock.sendto(data, dst)
        except OSError:
            pass

    def close(self) -> None:
        self._stop.set()
        self._t.join(2.0)
        self.front.close()
        self.back.close()
