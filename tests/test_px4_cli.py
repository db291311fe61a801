"""``sitl-plant run --autopilot px4``: our plant with real PX4 as its autopilot, one command."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time

import pytest
from px4_harness import PX4_DIR, PX4_MISSING

from sitl_plant.px4 import Px4Link, Px4Unavailable, reserve_instance

REPO = __import__("pathlib").Path(__file__).resolve().parent.parent


def _start(*argv: str, env=None) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "sitl_plant.cli", "run", "--autopilot", "px4",
         "--set", "airframe.geometry=x", *argv],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=REPO,
        env=dict(os.environ if env is None else env, PYTHONUNBUFFERED="1"),
    )  # fmt: skip


def _read_until(proc: subprocess.Popen, pattern: str, wall_cap_s: float) -> str:
    """stdout up to a line matching ``pattern`` (wall cap against a hang only)."""
    seen = []
    deadline = time.monotonic() + wall_cap_s
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        seen.append(line)
        if re.search(pattern, line):
            return "".join(seen)
    proc.kill()
    raise AssertionError(f"no {pattern!r} in:\n{''.join(seen)}")


@pytest.mark.px4
@pytest.mark.timeout(180)
@pytest.mark.parametrize(
    ("link", "sig"),
    [("tcp", signal.SIGTERM), ("udp", signal.SIGINT)],
    ids=["tcp-sigterm", "udp-sigint"],
)
def test_px4_sitl_plant_run_autopilot_px4(link, sig):
    if PX4_DIR is None:
        pytest.skip(PX4_MISSING)
    extra = ["--hil-udp"] if link == "udp" else []
    proc = _start("--speed", "2", *extra)
    try:
        # GIVEN one command: it prints where the links are ...
        head = _read_until(proc, r"PX4 ready for takeoff", 120.0)
        n = int(re.search(r"instance (\d+), MAVLink system id (\d+)", head).group(1))
        assert f"system id {n + 1}" in head
        assert f"udpout:127.0.0.1:{14580 + n}" in head and f"udpout:127.0.0.1:{18570 + n}" in head
        assert f"UDP {14540 + n if n <= 9 else 14549}" in head and "UDP 14550" in head
        hil = (
            f"TCP server 127.0.0.1:{4560 + n}" if link == "tcp" else f"UDP to 127.0.0.1:{14560 + n}"
        )
        assert hil in head
        # ... the plant learned PX4's system id, and PX4 answers on its offboard port
        assert f"autopilot system id {n + 1}" in head
        with Px4Link(f"udpout:127.0.0.1:{14580 + n}", n + 1) as link_:
            link_.wait_local_position(px4_s=30.0, wall_cap_s=60.0)
        # WHEN it is told to stop
        proc.send_signal(sig)
        rest, _ = proc.communicate(timeout=30)
        # THEN it exits 0 and PX4 is gone: its instance (lock and ports) is free again
        assert proc.returncode == 0, head + rest
        try:
            _, lock = reserve_instance(only=n)
        except Px4Unavailable as exc:
            pytest.fail(f"PX4 instance {n} still taken after exit: {exc}")
        lock.close()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)


def test_sitl_plant_run_autopilot_px4_without_px4_says_why(tmp_path):
    env = dict(os.environ, PX4_SITL_DIR=str(tmp_path / "nowhere"))
    proc = _start(env=env)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 2, out
    assert "PX4 SITL not found" in out and "PX4_SITL_DIR" in out, out
