"""Killing `autopilot fly --log DIR` mid-flight against the virtual Pixhawk.

`sitl-plant run --lockstep-offboard --speed 0` (plant + virtual Pixhawk) flies
tests/data/fault_step.yaml with the daemon; the test watches the vehicle on its GCS link
(heartbeats, LOCAL_POSITION_NED, its clock) and, once the vehicle is armed in OFFBOARD
above 1.5 m, signals the daemon:

* SIGTERM / SIGINT: the daemon hands the vehicle to LOITER (LAND below 0.5 m), waits for
  the mode, writes its logs and exits 143 / 130; `summary.json` is complete JSON (it is
  written atomically) and the vehicle's heartbeat shows LOITER/LAND;
* two SIGINTs in a row: the second exits at once (130); the logs are still whole;
* SIGKILL: nothing runs in the daemon; `flight.tlog` parses to its end (pymavlink's
  mavlogfile), `summary.json` is absent or whole, and the vehicle's own offboard-loss
  failsafe takes it out of OFFBOARD within COM_OF_LOSS_T plus a heartbeat or two.

In every case the vehicle is never left armed in OFFBOARD without a stream: its heartbeat
is followed for a few seconds of its own clock after the daemon is gone.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field

import pytest
from conftest import REPO
from pymavlink.dialects.v20 import common as mavlink2

from autopilot.commands.demo import free_udp_ports, sitl_command
from autopilot.link.codec import px4_custom_mode

pytestmark = [pytest.mark.e2e, pytest.mark.slow]

MISSION = REPO / "tests" / "data" / "fault_step.yaml"
OFFBOARD = px4_custom_mode("OFFBOARD")
HANDED_BACK = (px4_custom_mode("AUTO.LOITER"), px4_custom_mode("AUTO.LAND"))


@dataclass
class GcsWatch:
    """The vehicle as its GCS link shows it (vehicle clock)."""

    sock: socket.socket
    t_s: float = 0.0
    alt_m: float = 0.0
    heartbeats: list[tuple[float, int, int]] = field(default_factory=list)  # t, base, mode
    stop: threading.Event = field(default_factory=threading.Event)

    def start(self) -> GcsWatch:
        threading.Thread(target=self._run, daemon=True).start()
        return self

    def _run(self) -> None:
        p = mavlink2.MAVLink(None)
        p.robust_parsing = True
        self.sock.settimeout(0.1)
        while not self.stop.is_set():
            try:
                data, _ = self.sock.recvfrom(65535)
            except (TimeoutError, OSError):
                continue
            for m in p.parse_buffer(data) or []:
                if m.get_srcComponent() != 1:
                    continue
                tb = getattr(m, "time_boot_ms", None)
                if tb is not None:
                    self.t_s = max(self.t_s, tb * 1e-3)
                t = m.get_type()
                if t == "LOCAL_POSITION_NED":
                    self.alt_m = -m.z
                elif t == "HEARTBEAT":
                    self.heartbeats.append((self.t_s, m.base_mode, m.custom_mode))

    @property
    def armed_offboard(self) -> bool:
        return bool(self.heartbeats) and (
            bool(self.heartbeats[-1][1] & 128) and self.heartbeats[-1][2] == OFFBOARD
        )

    def wait(self, cond, wall_cap_s: float) -> bool:
        end = time.monotonic() + wall_cap_s
        while time.monotonic() < end:
            if cond():
                return True
            time.sleep(0.01)
        return cond()


def _flight(tmp_path, signals: list[int]):
    """Fly, send ``signals`` (0.05 s apart) mid-flight, then follow the vehicle 5 s of its
    clock. Returns (daemon returncode, stderr, log dir, watch, t_signal)."""
    p_daemon, p_hil, p_off, p_gcs = free_udp_ports(4)
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    watch = GcsWatch(gcs).start()
    cmd = sitl_command(p_daemon, p_hil, p_off, realistic=False, speed=0.0)
    cmd.remove("--no-gcs")
    cmd += ["--gcs-bind", f"127.0.0.1:{p_gcs}", "--gcs-remote", f"127.0.0.1:{gcs.getsockname()[1]}"]
    log = tmp_path / "log"
    fly_cmd = [
        sys.executable, "-m", "autopilot.cli", "fly", str(MISSION),
        "--connect", f"udpin:127.0.0.1:{p_daemon}", "--log", str(log),
    ]  # fmt: skip
    sitl = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    fly = None
    try:
        # the vehicle first (as a powered-up Pixhawk): on a loaded machine its start-up
        # alone can outlast the daemon's 10 s wait for a heartbeat
        assert watch.wait(lambda: bool(watch.heartbeats), 120.0), "the SITL never came up"
        fly = subprocess.Popen(
            fly_cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        ok = watch.wait(lambda: watch.armed_offboard and watch.alt_m >= 1.5, 120.0)
        assert ok, f"never airborne in OFFBOARD (alt {watch.alt_m})"
        t_signal = watch.t_s
        for sig in signals:
            os.kill(fly.pid, sig)
            time.sleep(0.05)
        _, err = fly.communicate(timeout=90)
        t_gone = watch.t_s
        watch.wait(lambda: watch.t_s >= t_gone + 5.0, 60.0)
    finally:
        for p in (fly, sitl):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait(10)
        watch.stop.set()
        gcs.close()
    return fly.returncode, err, log, watch, t_signal


def _never_armed_offboard_unattended(watch: GcsWatch, t_from: float, grace_s: float) -> None:
    """From ``t_from + grace_s`` on (vehicle clock) no heartbeat shows armed OFFBOARD."""
    late = [(t, b, m) for t, b, m in watch.heartbeats if t >= t_from + grace_s]
    assert late, "no heartbeat after the daemon ended"
    assert not [h for h in late if h[1] & 128 and h[2] == OFFBOARD], late


def _whole_json(path) -> dict:
    return json.loads(path.read_text())


def _no_temp_files(log) -> None:
    assert not [p.name for p in log.iterdir() if "tmp" in p.name.lower()]


def _tlog_parses_to_the_end(path) -> int:
    from pymavlink import mavutil

    m = mavutil.mavlink_connection(str(path))
    n = 0
    while m.recv_match() is not None:
        n += 1
    size = path.stat().st_size
    # everything was consumed but, at most, the last record cut by the kill
    assert size - m.f.tell() < 300, (size, m.f.tell())
    return n


@pytest.mark.parametrize(
    ("signals", "code"),
    [([signal.SIGTERM], 143), ([signal.SIGINT], 130)],
    ids=["sigterm", "sigint"],
)
def test_signal_hands_over_and_writes_whole_logs(tmp_path, signals, code):
    rc, err, log, watch, t_sig = _flight(tmp_path, signals)
    assert rc == code, err[-2000:]
    s = _whole_json(log / "summary.json")
    assert s["exit_code"] == code
    _no_temp_files(log)
    assert _tlog_parses_to_the_end(log / "flight.tlog") > 1000
    # the daemon's hand-over, not PX4's failsafe: LOITER/LAND (or landed and disarmed)
    after = [(t, b, m) for t, b, m in watch.heartbeats if t > t_sig]
    assert after, "no heartbeat after the signal"
    t, base, mode = after[-1]
    assert mode in HANDED_BACK or not base & 128, (base, mode)
    _never_armed_offboard_unattended(watch, t_sig, grace_s=2.5)


def test_two_sigints_exit_at_once_with_whole_logs(tmp_path):
    rc, err, log, watch, t_sig = _flight(tmp_path, [signal.SIGINT, signal.SIGINT])
    assert rc == 130, err[-2000:]
    s = _whole_json(log / "summary.json")
    assert s["exit_code"] == 130
    _no_temp_files(log)
    assert _tlog_parses_to_the_end(log / "flight.tlog") > 1000
    # the first SIGINT's hand-over request, or PX4's offboard-loss failsafe (1 s)
    _never_armed_offboard_unattended(watch, t_sig, grace_s=3.5)


def test_sigkill_leaves_a_readable_tlog_and_the_vehicle_fails_safe(tmp_path):
    rc, err, log, watch, t_sig = _flight(tmp_path, [signal.SIGKILL])
    assert rc == -signal.SIGKILL
    assert _tlog_parses_to_the_end(log / "flight.tlog") > 1000
    if (log / "summary.json").exists():
        _whole_json(log / "summary.json")
    # nothing of the daemon runs: PX4's own offboard-loss (COM_OF_LOSS_T 1 s) takes over
    _never_armed_offboard_unattended(watch, t_sig, grace_s=3.5)
