"""The vehicle stays responsive (issue 11, item 10): a flood on the GCS link does not stall
the offboard link (per-link input budget, per-link command limit), and SIGINT stops
``sitl-plant run`` quickly, flood or not. End to end: ``sitl-plant run`` subprocess over
loopback UDP, pymavlink clients."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as M

from tests.conformance.client import Client

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(120)]
ROOT = Path(__file__).resolve().parents[1]


def _port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def vehicle_proc(request):
    hil_link = getattr(request, "param", "memory")
    p = [_port() for _ in range(5)]
    cmd = [
        sys.executable, "-m", "sitl_plant.cli", "run", "--hil-link", hil_link, "--speed", "1",
        "--offboard-bind", f"127.0.0.1:{p[0]}", "--offboard-remote", f"127.0.0.1:{p[1]}",
        "--gcs-bind", f"127.0.0.1:{p[2]}", "--gcs-remote", f"127.0.0.1:{p[3]}",
    ]  # fmt: skip
    if hil_link == "udp":
        cmd += ["--hil-udp", f"127.0.0.1:{p[4]}"]
    cmd += ["--log-level", "INFO"]
    proc = subprocess.Popen(
        cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    proc.lines = []  # type: ignore[attr-defined]  # (wall s, line) of the output

    def read() -> None:
        for line in proc.stdout:  # type: ignore[union-attr]
            proc.lines.append((time.monotonic(), line))  # type: ignore[attr-defined]

    threading.Thread(target=read, daemon=True).start()
    try:
        yield proc, p[0], p[2]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)


class Flood:
    """``rate`` messages/s (10 per datagram) of ``msg`` to ``port`` from another system."""

    def __init__(self, port: int, msg, rate: float = 8000.0):
        mav = M.MAVLink(None, srcSystem=200, srcComponent=1)
        self.dgram = msg.pack(mav) * 10
        self.port, self.period = port, 10.0 / rate
        self.sent = 0
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            nxt = time.monotonic()
            while not self._stop.is_set():
                s.sendto(self.dgram, ("127.0.0.1", self.port))
                self.sent += 10
                nxt += self.period
                d = nxt - time.monotonic()
                if d > 0:
                    time.sleep(d)

    def stop(self) -> None:
        self._stop.set()
        self._t.join(2.0)


FLOODS = {
    "param_read": M.MAVLink_param_request_read_message(1, 1, b"MPC_XY_P", -1),
    "param_list": M.MAVLink_param_request_list_message(1, 1),
    "command": M.MAVLink_command_long_message(1, 1, 512, 0, 1, 0, 0, 0, 0, 0, 0),
}


@pytest.mark.parametrize("kind", list(FLOODS))
def test_gcs_flood_does_not_stall_the_offboard_link(vehicle_proc, kind):
    proc, off_port, gcs_port = vehicle_proc
    c = Client(f"udpout:127.0.0.1:{off_port}", 1)
    try:
        c.wait_clock(30.0)
        flood = Flood(gcs_port, FLOODS[kind])
        t0 = time.monotonic()
        lat_ms = []
        while time.monotonic() - t0 < 4.0:
            sent_ms = c.now_ms
            ack = c.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_SYSTEM_TIME, tries=1,
                            timeout_s=5.0)  # fmt: skip
            assert ack is not None and ack.result == 0, "offboard command lost under the flood"
            lat_ms.append(c.now_ms - sent_ms)
            time.sleep(0.1)
        flood.stop()
        rate = flood.sent / (time.monotonic() - t0)
        att = [(w, ms) for w, ms, m, _ in list(c.log) if w > t0 and m.get_type() == "ATTITUDE"]
        gap_wall = max(b[0] - a[0] for a, b in zip(att, att[1:], strict=False))
        gap_sim = max(b[1] - a[1] for a, b in zip(att, att[1:], strict=False))
        sim_s = (att[-1][1] - att[0][1]) / 1000.0
        print(f"\n{kind}: flood {rate:.0f} msg/s; offboard ACK latency max {max(lat_ms)} ms "
              f"vehicle time; offboard ATTITUDE gap max {gap_sim} ms vehicle / "
              f"{gap_wall * 1000:.0f} ms wall; vehicle clock {sim_s:.1f} s in 4 s")  # fmt: skip
        assert rate > 5000
        assert max(lat_ms) <= 100  # vehicle clock
        assert gap_sim <= 100  # vehicle clock: no telemetry frame skipped
        # a generous wall cap only (it was 2.5-4.8 s before the input budget); the
        # assertion that counts is the one above, on the vehicle clock. 1.02 s was seen
        # once with the suite on 4 workers of a 2-core machine.
        assert gap_wall < 2.5
        assert proc.poll() is None
    finally:
        c.close()


@pytest.mark.parametrize("vehicle_proc", ["memory", "udp"], indirect=True)
@pytest.mark.parametrize("flooded", [False, True], ids=["idle", "flooded"])
def test_sigint_stops_the_vehicle_quickly(vehicle_proc, flooded):
    """The vehicle side stops (closes its links, logs "virtual Pixhawk stopped") within
    2 s of SIGINT, flood or not. The whole process takes longer: after the vehicle has
    stopped, the interpreter's teardown of the JIT-compiled plant (numba) takes 2-3 s on
    this machine; that is ``sitl_plant/commands/run.py``'s side (figure printed, cap 15 s)."""
    proc, off_port, gcs_port = vehicle_proc
    c = Client(f"udpout:127.0.0.1:{off_port}", 1)
    flood = Flood(gcs_port, FLOODS["param_read"]) if flooded else None
    try:
        c.wait_clock(30.0)
        c.sleep_sim(2.0)
        t = time.monotonic()
        proc.send_signal(signal.SIGINT)
        proc.wait(15.0)
        t_exit = time.monotonic() - t
        time.sleep(0.2)  # the reader thread takes the last lines
        stopped = [w - t for w, line in proc.lines if "virtual Pixhawk stopped" in line]
        print(f"\nSIGINT -> vehicle stopped {stopped[0] if stopped else None} s, "
              f"process exit {t_exit:.2f} s (rc {proc.returncode})")  # fmt: skip
        assert proc.returncode == 0
        assert stopped and stopped[0] < 2.0
    finally:
        if flood is not None:
            flood.stop()
        c.close()
