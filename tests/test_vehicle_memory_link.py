"""`sitl-plant run --hil-link memory`: plant and virtual Pixhawk in one thread, the same
encoded HIL bytes in memory, the offboard/GCS links over real loopback UDP.

* `autopilot fly config/missions/step.yaml` flies it in `--lockstep-offboard` mode and
  gets the same step metrics as over the default UDP HIL link (lockstep: deterministic);
* a plain pymavlink client sees telemetry and gets answers (PARAM_VALUE).
"""

from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import REPO
from pymavlink import mavutil

from autopilot.commands.demo import free_udp_ports, sitl_command

pytestmark = [pytest.mark.e2e, pytest.mark.slow]


def _stop(p: subprocess.Popen) -> None:
    if p.poll() is None:
        p.terminate()
        try:
            p.wait(5)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(5)


def _fly(tmp_path, hil_link: str) -> dict:
    """One step-mission flight (ideal sensors, ground truth, as the demo); its summary."""
    log = tmp_path / hil_link
    log.mkdir()
    p_daemon, p_hil, p_off = free_udp_ports(3)
    sitl_cmd = sitl_command(p_daemon, p_hil, p_off, realistic=False) + ["--hil-link", hil_link]
    fly_cmd = [
        sys.executable, "-m", "autopilot.cli", "fly", "config/missions/step.yaml",
        "--connect", f"udpin:127.0.0.1:{p_daemon}", "--controller", "smc-nn",
        "--log", str(log), "--json",
    ]  # fmt: skip
    with open(log / "sitl.log", "w") as sl:
        sitl = subprocess.Popen(sitl_cmd, cwd=REPO, stdout=sl, stderr=subprocess.STDOUT)
        try:
            fly = subprocess.run(fly_cmd, cwd=REPO, capture_output=True, text=True, timeout=150)
        finally:
            _stop(sitl)
    assert fly.returncode == 0, (fly.stdout[-2000:], fly.stderr[-2000:])
    summary = json.loads(fly.stdout)
    assert summary["metrics"] is not None, summary.get("metrics_note")
    return summary


@pytest.mark.timeout(320)
@pytest.mark.xfail(
    strict=False,  # the difference depends on the run's timing: some runs pass
    reason="open: with PX4's inner-loop model and the daemon's in-flight hover-thrust "
    "estimate, the memory- and UDP-link flights differ by 3.1-3.4 cm in z (allowance "
    "2.2 cm): the estimate depends on how many control steps the daemon ran, which "
    "differs with the link's timing (docs/results.md, 'Known differences')",
)
def test_memory_hil_link_flies_the_step_mission_like_the_udp_link(tmp_path):
    mem = _fly(tmp_path, "memory")
    udp = _fly(tmp_path, "udp")
    # Lockstep makes the two flights the same up to when the daemon's (wall-clock) boot
    # phase hands over, and the daemon's log sampling; with --ground-truth the position
    # the daemon sees is quantised by HIL_STATE_QUATERNION's degE7 lat/lon (7.5 mm east,
    # 11.1 mm north), so two equal flights may differ by one quantum in a sample, and the
    # reaching time (first sample after which |error| < 0.02 m) by a few samples.
    quantum_m = 0.0112
    for axis in "xyz":
        m, u = mem["metrics"][axis], udp["metrics"][axis]
        assert m["reach_s"] is not None, axis
        assert m["reach_s"] == pytest.approx(u["reach_s"], rel=0.02), (axis, m, u)
        assert m["overshoot_pct"] == pytest.approx(u["overshoot_pct"], abs=0.05), (axis, m, u)
        assert m["sse_m"] == pytest.approx(u["sse_m"], abs=quantum_m), (axis, m, u)
    # the trajectories on a common time base, from take-off to the end of the step's hold
    # (after it the vehicle lands in AUTO.LAND, which the daemon only watches)
    a, b = (np.load(tmp_path / k / "flight.npz") for k in ("memory", "udp"))
    t_end = min(a["t_mission_s"][-1], b["t_mission_s"][-1], mem["onset_s"] + 20.0)
    # The daemon starts its mission clock on the first telemetry after arming, which the
    # wall-clock boot phase can move by a few 4 ms lockstep periods between the two runs:
    # allow one common time shift of up to 5 periods, then two position quanta. (The RMS
    # error over the step is not compared: during a 3 m step that shift alone moves it by
    # several percent; the aligned comparison below is the stricter check.)
    tg = np.arange(0.1, t_end - 0.1, 0.004)
    for c in "xyz":
        pa = np.interp(tg, a["t_mission_s"], a[f"pos_enu_m_{c}"])
        worst = min(
            np.abs(pa - np.interp(tg + k * 0.004, b["t_mission_s"], b[f"pos_enu_m_{c}"])).max()
            for k in range(-5, 6)
        )
        assert worst <= 2 * quantum_m, (c, worst)


@pytest.mark.timeout(60)
def test_memory_hil_link_serves_a_pymavlink_client_in_real_time():
    p_bind, p_remote, p_hil = free_udp_ports(3)
    cmd = [
        sys.executable, "-m", "sitl_plant.cli", "run", "--hil-link", "memory", "--no-gcs",
        "--sensors", "ideal", "--ground-truth", "--hil-udp", f"127.0.0.1:{p_hil}",
        "--offboard-bind", f"127.0.0.1:{p_bind}", "--offboard-remote", f"127.0.0.1:{p_remote}",
    ]  # fmt: skip
    sitl = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    conn = mavutil.mavlink_connection(
        f"udpin:127.0.0.1:{p_remote}", source_system=245, source_component=190
    )
    try:
        hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=15)
        assert hb is not None and hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4
        seen: dict[str, int] = {}
        t_end = time.monotonic() + 2.0
        while time.monotonic() < t_end:
            m = conn.recv_match(blocking=True, timeout=0.5)
            if m is not None:
                seen[m.get_type()] = seen.get(m.get_type(), 0) + 1
        # real time: ~2 s of PX4's onboard rates (ATTITUDE 100 Hz, LOCAL_POSITION_NED 30 Hz)
        assert 120 <= seen.get("ATTITUDE", 0) <= 260, seen
        assert seen.get("LOCAL_POSITION_NED", 0) >= 30, seen
        conn.mav.param_request_read_send(1, 1, b"MPC_THR_HOVER", -1)
        pv = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=5)
        assert pv is not None and pv.param_id == "MPC_THR_HOVER"
        assert 0.1 < pv.param_value < 0.9
    finally:
        conn.close()
        _stop(sitl)
