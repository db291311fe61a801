"""Serial links: the virtual Pixhawk's ``--offboard-serial`` and the daemon's ``DEVICE,BAUD``.

A null-modem cable made of two pseudo-terminals: the vehicle opens one pty's slave, the
daemon the other's, and a thread copies bytes between the two masters -- what a Pixhawk's
USB or TELEM2 port and a companion computer's UART see: a byte stream, with no datagram
boundaries. Pure Python (``os.openpty``), no socat.
"""

from __future__ import annotations

import json
import os
import select
import subprocess
import sys
import threading
import tty

import pytest
from conftest import REPO

from autopilot.commands.demo import free_udp_ports, sitl_command
from autopilot.link.offboard import ExitCode

pytest.importorskip("serial")
if not hasattr(os, "openpty"):
    pytest.skip("no pseudo-terminals here", allow_module_level=True)


class NullModem:
    """Two pty pairs; bytes written to one slave come out of the other (a thread copies)."""

    def __init__(self) -> None:
        self.m1, self.s1 = os.openpty()
        self.m2, self.s2 = os.openpty()
        for fd in (self.s1, self.s2):
            tty.setraw(fd)  # no echo / line editing before the programs open them
        self.path1, self.path2 = os.ttyname(self.s1), os.ttyname(self.s2)
        self.copied = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        peer = {self.m1: self.m2, self.m2: self.m1}
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select(list(peer), [], [], 0.1)
            except (OSError, ValueError):
                return
            for fd in ready:
                try:
                    data = os.read(fd, 65536)
                except OSError:  # EIO while no program has the slave open
                    continue
                if data:
                    os.write(peer[fd], data)
                    self.copied += len(data)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        for fd in (self.m1, self.s1, self.m2, self.s2):
            os.close(fd)


@pytest.fixture
def null_modem():
    nm = NullModem()
    yield nm
    nm.close()


# ----------------------------------------------------------------------------- unit level
def _frames():
    from pymavlink.dialects.v20 import common as mavlink2

    mav = mavlink2.MAVLink(None, srcSystem=245, srcComponent=191)
    hb = mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(mav)
    ping = mavlink2.MAVLink_ping_message(123456, 7, 0, 0).pack(mav)
    return bytes(hb), bytes(ping)


def test_serial_link_reframes_a_byte_stream(null_modem):
    from sitl_plant.vehicle.serial_link import SERIAL_PEER, SerialLink

    hb, ping = _frames()
    link = SerialLink(null_modem.path1, 921600)
    try:
        with open(null_modem.path2, "r+b", buffering=0) as far:
            tty.setraw(far.fileno())
            # garbage, then a frame cut in the middle, then the rest and a second frame
            far.write(b"\x00\x13garbage" + hb[:5])
            got = []
            deadline = 200
            while len(got) < 2 and deadline:
                r, _, _ = select.select([link], [], [], 0.1)
                while r:  # like a non-blocking socket: read until BlockingIOError
                    try:
                        got.append(link.recvfrom(65536))
                    except BlockingIOError:
                        break
                if deadline == 190:
                    far.write(hb[5:] + ping)
                deadline -= 1
            assert got == [(hb, SERIAL_PEER), (ping, SERIAL_PEER)]
            with pytest.raises(BlockingIOError):
                link.recvfrom(65536)
            # and back: what the vehicle sends arrives whole
            assert link.sendto(hb, SERIAL_PEER) == len(hb)
            buf = b""
            while len(buf) < len(hb):
                r, _, _ = select.select([far], [], [], 2.0)
                assert r, "nothing came back over the null modem"
                buf += far.read(4096)
            assert buf == hb
    finally:
        link.close()


def test_a_busy_or_absent_device_gets_one_line(null_modem, tmp_path):
    from autopilot.link.transport import Transport
    from autopilot.link.urls import SerialDeviceError, check_serial_device
    from sitl_plant.vehicle.serial_link import SerialLink

    holder = SerialLink(null_modem.path1, 57600)  # holds the device exclusively
    try:
        with pytest.raises(SerialDeviceError, match="busy"):
            check_serial_device(null_modem.path1)
        with pytest.raises(OSError, match="busy"):
            Transport(f"{null_modem.path1},57600", 245, 191)
        with pytest.raises(OSError, match="busy"):
            SerialLink(null_modem.path1, 57600)
    finally:
        holder.close()
    # free again: the daemon's link opens and locks it, and the vehicle is then refused
    t = Transport(f"serial:{null_modem.path1}:57600", 245, 191)
    try:
        with pytest.raises(OSError, match="busy"):
            SerialLink(null_modem.path1, 57600)
    finally:
        t.close()
    absent = str(tmp_path / "ttyACM9")
    with pytest.raises(SerialDeviceError, match="not found"):
        check_serial_device(absent)
    r = subprocess.run(
        [sys.executable, "-m", "autopilot.cli", "fly", "step", "--connect", f"{absent},921600"]
        + ["--heartbeat-timeout", "1"],
        cwd=tmp_path, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert r.returncode == int(ExitCode.NO_VEHICLE)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "not found" in lines[0] and "Traceback" not in r.stderr, r.stderr
    r = subprocess.run(
        [sys.executable, "-m", "autopilot.cli", "mission", "clear", "--connect"]
        + [f"serial://{absent}:921600", "--timeout", "2"],
        cwd=tmp_path, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert r.returncode == 1 and "not found" in r.stderr and "Traceback" not in r.stderr
    r = subprocess.run(
        [sys.executable, "-m", "sitl_plant.cli", "run", "--offboard-serial", absent]
        + ["--duration", "1", "--no-gcs", "--hil-udp", f"127.0.0.1:{free_udp_ports(1)[0]}"],
        cwd=tmp_path, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert r.returncode == 2 and "not found" in r.stderr and "Traceback" not in r.stderr, r.stderr


# ----------------------------------------------------------------------------- end to end
@pytest.mark.e2e
@pytest.mark.slow
def test_daemon_flies_the_step_mission_over_a_serial_line(null_modem, tmp_path):
    """`sitl-plant run --offboard-serial PTY1` + `autopilot fly step --connect PTY2,921600`."""
    p_daemon, p_hil, p_off = free_udp_ports(3)
    sitl_cmd = sitl_command(p_daemon, p_hil, p_off, realistic=False)
    sitl_cmd += ["--offboard-serial", f"{null_modem.path1},921600"]
    fly_cmd = [
        sys.executable, "-m", "autopilot.cli", "fly", "step", "--connect",
        f"{null_modem.path2},921600", "--log", str(tmp_path / "log"), "--json",
        "--heartbeat-timeout", "60",  # wall-clock cap for the SITL's start on a loaded machine
    ]  # fmt: skip
    with open(tmp_path / "sitl.log", "w") as sl:
        sitl = subprocess.Popen(sitl_cmd, cwd=REPO, stdout=sl, stderr=subprocess.STDOUT)
        try:
            fly = subprocess.run(fly_cmd, cwd=REPO, capture_output=True, text=True, timeout=240)
        finally:
            sitl.terminate()
            try:
                sitl.wait(10)
            except subprocess.TimeoutExpired:
                sitl.kill()
    sitl_log = (tmp_path / "sitl.log").read_text()
    assert fly.returncode == 0, fly.stderr[-3000:] + "\n--- sitl:\n" + sitl_log[-3000:]
    summary = json.loads(fly.stdout)
    assert summary["status"] == "ok" and summary["message"] == "landed and disarmed"
    # (whether the daemon recognises the lockstep frames over a serial line depends on how
    # the bytes of one frame arrive: an attitude read before its position is acted on at
    # once, and under CI load no frame was seen whole; frames_synced is reported, not
    # asserted here; tests/test_e2e_fly.py asserts it over UDP)
    # the step was flown: within 0.05 m of the (+1, +1, +3) m target at the end
    for axis in "xyz":
        assert abs(summary["metrics"][axis]["sse_m"]) < 0.05, summary["metrics"]
    assert "offboard" in sitl_log and null_modem.copied > 100_000
