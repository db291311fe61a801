"""Issue 13: a command that waits for its peer says so, again and again, instead of staying
silent (`sitl-plant run --autopilot external` waiting for PX4, `autopilot fly` waiting for
a heartbeat)."""

from __future__ import annotations

import subprocess
import sys
import time

from conftest import free_tcp_port, free_udp_port


def _until_line(cmd: list[str], text: str, cap_s: float = 60.0) -> list[str]:
    """Lines of ``cmd``'s stderr+stdout up to the first containing ``text`` (wall cap only)."""
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    deadline = time.monotonic() + cap_s
    try:
        assert p.stdout is not None
        for line in p.stdout:
            lines.append(line)
            if text in line or time.monotonic() > deadline:
                break
    finally:
        p.kill()
        p.wait(10)
    return lines


def test_plant_waiting_for_an_autopilot_says_so():
    port = free_tcp_port()
    cmd = [sys.executable, "-m", "sitl_plant.cli", "run", "--autopilot", "external",
           "--hil-tcp", f"127.0.0.1:{port}"]  # fmt: skip
    lines = _until_line(cmd, "still waiting for an autopilot")
    assert any(f"still waiting for an autopilot on TCP 127.0.0.1:{port}" in ln for ln in lines), (
        lines
    )


def test_daemon_waiting_for_a_heartbeat_says_so():
    port = free_udp_port()
    cmd = [sys.executable, "-m", "autopilot.cli", "fly", "step", "--connect",
           f"udpin:127.0.0.1:{port}", "--heartbeat-timeout", "40"]  # fmt: skip
    lines = _until_line(cmd, "still waiting for vehicle")
    assert any(f"still waiting for vehicle 1 on udpin:127.0.0.1:{port}" in ln for ln in lines), (
        lines
    )
