"""End to end over real loopback UDP: `sitl-plant run --lockstep-offboard` + `autopilot fly`.

The bundled SITL (plant + virtual Pixhawk) runs as a subprocess with ideal sensors and
ground truth; `autopilot fly config/missions/step.yaml` flies it as a user would (CLI,
--json, --log). The flight's step metrics are compared with the in-process simulation
of the same scenario (`sitl-plant sim step --json`): reaching time within 15 %,
steady-state error within 0.01 m.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO

pytestmark = [pytest.mark.e2e, pytest.mark.slow]


def _ports(n):
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(n)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    """One step-mission flight through the SITL, and the in-process reference run."""
    log = tmp_path_factory.mktemp("e2e")
    p_daemon, p_hil, p_off = _ports(3)
    sitl_cmd = [
        sys.executable, "-m", "sitl_plant.cli", "run", "--lockstep-offboard", "--speed", "0",
        "--no-gcs", "--sensors", "ideal", "--ground-truth",
        "--hil-udp", f"127.0.0.1:{p_hil}", "--offboard-bind", f"127.0.0.1:{p_off}",
        "--offboard-remote", f"127.0.0.1:{p_daemon}",
    ]  # fmt: skip
    fly_cmd = [
        sys.executable, "-m", "autopilot.cli", "fly", "config/missions/step.yaml",
        "--connect", f"udpin:127.0.0.1:{p_daemon}", "--controller", "smc-nn",
        "--log", str(log), "--json",
    ]  # fmt: skip
    sim_cmd = [
        sys.executable,
        "-m",
        "sitl_plant.cli",
        "sim",
        "step",
        "--json",
        "--controller",
        "smc-nn",
    ]
    with open(log / "sitl.log", "w") as sl:
        sitl = subprocess.Popen(sitl_cmd, cwd=REPO, stdout=sl, stderr=subprocess.STDOUT)
        sim = subprocess.Popen(
            sim_cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        try:
            fly = subprocess.run(fly_cmd, cwd=REPO, capture_output=True, text=True, timeout=180)
            sim_out, _ = sim.communicate(timeout=120)
        finally:
            for p in (sitl, sim):
                if p.poll() is None:
                    p.terminate()
                    try:
                        p.wait(5)
                    except subprocess.TimeoutExpired:
                        p.kill()
    return {"log": log, "fly": fly, "sim": json.loads(sim_out)}


def _flight_metrics(log: Path, summary: dict):
    from autopilot.metrics import flight_metrics

    with np.load(log / "flight.npz") as z:
        a = {k: z[k] for k in z.files}
    t = a["t_mission_s"]
    m = (t >= 0.0) & (t <= summary["onset_s"] + 25.0)
    pos = np.stack([a[f"pos_enu_m_{c}"][m] for c in "xyz"], 1)
    ref = np.stack([a[f"ref_pos_enu_m_{c}"][m] for c in "xyz"], 1)
    eul = np.stack([a[f"euler_rad_{c}"][m] for c in ("phi", "theta", "psi")], 1)
    return flight_metrics(
        t[m], pos, ref, eul, np.zeros_like(pos), summary["onset_s"], tuple(summary["hold_enu_m"])
    )


def test_step_mission_flies_lands_and_logs(flight):
    fly = flight["fly"]
    assert fly.returncode == 0, fly.stderr[-3000:]
    summary = json.loads(fly.stdout)  # --json: the summary object and nothing else on stdout
    assert summary["status"] == "ok" and summary["message"] == "landed and disarmed"
    assert summary == json.loads((flight["log"] / "summary.json").read_text())
    assert summary["link"]["frame_synced"] is True
    assert summary["link"]["interventions"] == 0
    # the tlog holds both directions and is readable by pymavlink
    from pymavlink import mavutil

    m = mavutil.mavlink_connection(str(flight["log"] / "flight.tlog"))
    seen = set()
    while (msg := m.recv_match()) is not None:
        seen.add((msg.get_srcSystem(), msg.get_type()))
    assert {
        (245, "SET_ATTITUDE_TARGET"),
        (245, "HEARTBEAT"),
        (1, "HEARTBEAT"),
        (1, "COMMAND_ACK"),
    } <= seen


def test_step_metrics_match_in_process_simulation(flight):
    """Reaching time within 15 % and steady-state error within 0.01 m of `sitl-plant sim step`,
    on every axis, for the same controller and gains (ideal sensors, ground truth)."""
    summary = json.loads(flight["fly"].stdout)
    fm = _flight_metrics(flight["log"], summary)
    sim = flight["sim"]["metrics"]
    for axis in "xyz":
        a, s = fm.axes[axis], sim[axis]
        assert a.reach_s is not None, f"{axis} never settles in the 0.02 m band"
        assert abs(a.reach_s - s["reach_s"]) <= 0.15 * s["reach_s"], (axis, a.reach_s, s["reach_s"])
        assert abs(a.sse_m - s["sse_m"]) <= 0.01, (axis, a.sse_m, s["sse_m"])
    assert summary["metrics"] is not None, summary.get("metrics_note")
    for axis in "xyz":
        assert summary["metrics"][axis]["reach_s"] == pytest.approx(fm.axes[axis].reach_s)


class _Proxy:
    """SITL offboard link <-> proxy <-> daemon, parsing what the SITL says; can cut the downlink."""

    def __init__(self, front_port: int, daemon_port: int, sitl_port: int):
        import threading

        from pymavlink.dialects.v20 import common as mavlink2

        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(("127.0.0.1", front_port))
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind(("127.0.0.1", 0))
        self.daemon, self.sitl = ("127.0.0.1", daemon_port), ("127.0.0.1", sitl_port)
        self.parser = mavlink2.MAVLink(None)
        self.parser.robust_parsing = True
        self.cut = False
        self.cut_at_alt_m = 1.0
        self.alt_m, self.armed, self.mode = 0.0, False, 0
        self.modes_after_cut: list[int] = []
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self):
        import select

        from autopilot.link.codec import px4_custom_mode

        offboard = px4_custom_mode("OFFBOARD")
        while not self._stop.is_set():
            r, _, _ = select.select([self.front, self.back], [], [], 0.05)
            for s in r:
                try:
                    data, _ = s.recvfrom(65535)
                except OSError:
                    continue
                if s is self.back:
                    self.front.sendto(data, self.sitl)
                    continue
                for m in self.parser.parse_buffer(data) or []:
                    t = m.get_type()
                    if t == "LOCAL_POSITION_NED":
                        self.alt_m = -m.z
                    elif t == "HEARTBEAT" and m.get_srcComponent() == 1:
                        self.armed, self.mode = bool(m.base_mode & 128), m.custom_mode
                        if self.cut:
                            self.modes_after_cut.append(m.custom_mode)
                if (
                    not self.cut
                    and self.armed
                    and self.mode == offboard
                    and self.alt_m > self.cut_at_alt_m
                ):
                    self.cut = True
                if not self.cut:
                    self.back.sendto(data, self.daemon)

    def close(self):
        self._stop.set()
        self._t.join(2)
        self.front.close()
        self.back.close()


@pytest.mark.timeout(120)
def test_link_loss_through_a_proxy_hands_the_sitl_to_loiter_or_land():
    """GIVEN the SITL's telemetry cut by a proxy in flight THEN the daemon's failsafe hands
    the vehicle to LOITER/LAND (it ends there) and `autopilot fly` exits 7."""
    from autopilot.link.codec import px4_custom_mode

    p_daemon, p_hil, p_off, p_front = _ports(4)
    proxy = _Proxy(p_front, p_daemon, p_off)
    sitl_cmd = [
        sys.executable, "-m", "sitl_plant.cli", "run", "--lockstep-offboard", "--speed", "1",
        "--no-gcs", "--sensors", "ideal", "--ground-truth",
        "--hil-udp", f"127.0.0.1:{p_hil}", "--offboard-bind", f"127.0.0.1:{p_off}",
        "--offboard-remote", f"127.0.0.1:{p_front}",
    ]  # fmt: skip
    fly_cmd = [
        sys.executable, "-m", "autopilot.cli", "fly", "config/missions/step.yaml",
        "--connect", f"udpin:127.0.0.1:{p_daemon}", "--json",
    ]  # fmt: skip
    sitl = subprocess.Popen(
        sitl_cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    try:
        fly = subprocess.run(fly_cmd, cwd=REPO, capture_output=True, text=True, timeout=90)
        import time

        time.sleep(2.5)  # let the SITL settle into the requested mode
    finally:
        sitl.terminate()
        try:
            sitl.wait(5)
        except subprocess.TimeoutExpired:
            sitl.kill()
        proxy.close()
    assert proxy.cut, "the flight never reached the cut altitude"
    assert fly.returncode == 7, fly.stderr[-2000:]
    assert "telemetry lost" in json.loads(fly.stdout)["message"]
    assert proxy.modes_after_cut, "no heartbeat observed after the cut"
    assert proxy.modes_after_cut[-1] in (
        px4_custom_mode("AUTO.LOITER"),
        px4_custom_mode("AUTO.LAND"),
    )
