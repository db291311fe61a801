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
    from sitl_plant.metrics import flight_metrics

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


def test_vertical_step_matches_in_process_simulation(flight):
    summary = json.loads(flight["fly"].stdout)
    fm = _flight_metrics(flight["log"], summary)
    sim = flight["sim"]["metrics"]
    z = fm.axes["z"]
    assert z.reach_s is not None
    assert abs(z.reach_s - sim["z"]["reach_s"]) <= 0.15 * sim["z"]["reach_s"]
    assert abs(z.sse_m - sim["z"]["sse_m"]) <= 0.01


@pytest.mark.xfail(
    strict=True,
    reason="virtual Pixhawk attitude tracking lags the setpoint by ~250 ms (measured from the "
    "flight log); x/y settle into a limit cycle instead of reaching the 0.02 m band",
)
def test_horizontal_step_matches_in_process_simulation(flight):
    summary = json.loads(flight["fly"].stdout)
    fm = _flight_metrics(flight["log"], summary)
    sim = flight["sim"]["metrics"]
    for axis in "xy":
        a = fm.axes[axis]
        assert a.reach_s is not None, f"{axis} never settles in the 0.02 m band"
        assert abs(a.reach_s - sim[axis]["reach_s"]) <= 0.15 * sim[axis]["reach_s"]
        assert abs(a.sse_m - sim[axis]["sse_m"]) <= 0.01
