"""End to end over real loopback UDP: `sitl-plant run --lockstep-offboard` + `autopilot fly`.

The bundled SITL (plant + virtual Pixhawk) runs as a subprocess with ideal sensors and
ground truth; `autopilot fly config/missions/step.yaml` flies it as a user would (CLI,
--json, --log). The flight's step metrics are compared with the in-process simulation
of the same scenario (`sitl-plant sim step --json`): reaching time within 15 %,
steady-state error within 0.01 m.
"""

from __future__ import annotations

import json
import math
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO

from autopilot.commands.demo import free_udp_ports, sitl_command

pytestmark = [pytest.mark.e2e, pytest.mark.slow]


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    """One step-mission flight through the SITL, and the in-process reference run."""
    log = tmp_path_factory.mktemp("e2e")
    p_daemon, p_hil, p_off = free_udp_ports(3)
    # sitl-plant run --lockstep-offboard --speed 0 --sensors ideal --ground-truth (as the demo)
    sitl_cmd = sitl_command(p_daemon, p_hil, p_off, realistic=False)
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
    # the metrics schema of `sitl-plant sim --json`: its every key, and the same per-axis keys
    sim = flight["sim"]
    assert set(sim) <= set(summary), set(sim) - set(summary)
    for axis in "xyz":
        assert set(summary["metrics"][axis]) == set(sim["metrics"][axis])
    # the daemon recognised the lockstep frames (whether it is still synced at the end
    # depends on the machine's speed: 3 late halves in a row on a loaded machine end it)
    assert summary["link"]["frames_synced"] > 100, summary["link"]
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
    # ... and by pymavlink's own mavlogdump.py, as a user would read it
    dump = subprocess.run(
        [sys.executable, str(Path(sys.executable).parent / "mavlogdump.py"), "--format", "csv"]
        + ["--types", "SET_ATTITUDE_TARGET", str(flight["log"] / "flight.tlog")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert dump.returncode == 0, dump.stderr[-2000:]
    rows = dump.stdout.splitlines()
    head = rows[0].split(",")
    assert head[0] == "timestamp" and "SET_ATTITUDE_TARGET.thrust" in head
    i_mask = head.index("SET_ATTITUDE_TARGET.type_mask")
    assert len(rows) > 1000 and {r.split(",")[i_mask] for r in rows[1:]} == {"7"}
    # controller internals: flight.npz and flight.csv hold the same columns and rows
    import csv

    with np.load(flight["log"] / "flight.npz") as z, open(flight["log"] / "flight.csv") as fh:
        table = list(csv.reader(fh))
        assert table[0] == list(z.files)
        assert len(table) - 1 == z["t_s"].size > 1000
        for col in ("t_mission_s", "ref_pos_enu_m_x", "pos_enu_m_z", "thrust_n", "alpha_x"):
            assert col in z.files
        for col in ("s_x", "att_ref_rad_phi", "q_sp_w"):
            assert col in z.files and np.all(np.isfinite(z[col]))
        k = z.files.index("thrust_n")
        assert float(table[-1][k]) == pytest.approx(z["thrust_n"][-1], rel=1e-8)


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
        self.up_parser = mavlink2.MAVLink(None)  # daemon -> SITL
        self.up_parser.robust_parsing = True
        self.cut = False
        self.cut_mono = math.inf
        self.last_sp_mono = -math.inf  # last SET_ATTITUDE_TARGET from the daemon
        self.mode_request_mono = math.inf  # first DO_SET_MODE after the cut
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
                    now = time.monotonic()
                    for m in self.up_parser.parse_buffer(data) or []:
                        if m.get_type() == "SET_ATTITUDE_TARGET":
                            self.last_sp_mono = now
                        elif m.get_type() == "COMMAND_LONG" and m.command == 176 and self.cut:
                            self.mode_request_mono = min(self.mode_request_mono, now)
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
                    self.cut, self.cut_mono = True, time.monotonic()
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

    p_daemon, p_hil, p_off, p_front = free_udp_ports(4)
    proxy = _Proxy(p_front, p_daemon, p_off)
    # real time (speed 1), so PX4-style offboard-loss timing (sim time) is comparable
    sitl_cmd = sitl_command(p_front, p_hil, p_off, realistic=False, speed=1.0)
    fly_cmd = [
        sys.executable, "-m", "autopilot.cli", "fly", "config/missions/step.yaml",
        "--connect", f"udpin:127.0.0.1:{p_daemon}", "--json",
    ]  # fmt: skip
    sitl = subprocess.Popen(
        sitl_cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    try:
        fly = subprocess.run(fly_cmd, cwd=REPO, capture_output=True, text=True, timeout=90)
        handed_back = (px4_custom_mode("AUTO.LOITER"), px4_custom_mode("AUTO.LAND"))
        end = time.monotonic() + 5.0  # let the SITL's heartbeat show the requested mode
        while time.monotonic() < end and not (
            proxy.modes_after_cut and proxy.modes_after_cut[-1] in handed_back
        ):
            time.sleep(0.05)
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
    # within the failsafe's bounds: the hand-back request > 1 s and the stream stops
    # (stale_abort_s = 1 s after the last telemetry; 0.5 s margin for a loaded machine)
    assert 0.9 <= proxy.mode_request_mono - proxy.cut_mono < 1.5
    assert proxy.last_sp_mono - proxy.cut_mono < 1.5
    assert proxy.modes_after_cut, "no heartbeat observed after the cut"
    assert proxy.modes_after_cut[-1] in (
        px4_custom_mode("AUTO.LOITER"),
        px4_custom_mode("AUTO.LAND"),
    )


def test_autopilot_plot_makes_the_thesis_figures_from_the_flight_log(flight, tmp_path):
    """`autopilot plot LOG_DIR` on the e2e flight's log; a directory without a log: exit 2."""
    out = tmp_path / "figs"
    r = subprocess.run(
        [sys.executable, "-m", "autopilot.cli", "plot", str(flight["log"]), "--out", str(out)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    names = {Path(line).name for line in r.stdout.split()}
    assert {"position.png", "attitude.png", "thrust.png", "alpha.png", "surfaces.png"} <= names
    assert all((out / n).stat().st_size > 10_000 for n in names)
    r = subprocess.run(
        [sys.executable, "-m", "autopilot.cli", "plot", str(tmp_path / "empty")],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2 and "flight.npz not found" in r.stderr and r.stdout == ""
