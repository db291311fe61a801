"""Each daemon failsafe, against the scripted vehicle over real loopback UDP.

link loss through a UDP proxy (LAND and stop commanding), invalid setpoints never sent,
geofence exit (LAND), SIGINT/SIGTERM (LOITER, or LAND below 0.5 m), a second controller
(refuse / stop). The 0.3 s level-hover hold and the 1 s hand-back, at their default
thresholds, are in tests/test_daemon_clocked.py.
"""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest
from conftest import REPO, free_udp_port
from test_daemon import PdPosition, fly
from test_daemon_fakevehicle import FakeVehicle

from autopilot.link.offboard import ExitCode
from autopilot.types import AttitudeCommand

pytestmark = pytest.mark.e2e

HOVER_MISSION = """
version: 1
name: hover_long
frame: local_enu
defaults: {climb_speed_m_s: 1.0, land_speed_m_s: 0.5}
geofence: {max_altitude_m: 10.0, radius_m: 20.0}
items:
  - takeoff: {altitude_m: 1.5}
  - hover: {duration_s: 4.0}
  - land
"""


def wait_until(cond, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.01)
    return False


def in_mission(d) -> bool:
    return d.mission_t0 is not None


class UdpProxy:
    """vehicle <-> proxy <-> daemon; ``cut_downlink`` drops vehicle -> daemon traffic."""

    def __init__(self, daemon_port: int):
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(("127.0.0.1", 0))
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind(("127.0.0.1", 0))
        self.port = self.front.getsockname()[1]
        self.daemon = ("127.0.0.1", daemon_port)
        self.vehicle_addr = None
        self.cut_downlink = False
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self):
        import select

        while not self._stop.is_set():
            r, _, _ = select.select([self.front, self.back], [], [], 0.05)
            for s in r:
                try:
                    data, addr = s.recvfrom(65535)
                except OSError:
                    continue
                if s is self.front:
                    self.vehicle_addr = addr
                    if not self.cut_downlink:
                        self.back.sendto(data, self.daemon)
                elif self.vehicle_addr is not None:
                    self.front.sendto(data, self.vehicle_addr)

    def close(self):
        self._stop.set()
        self._t.join(2.0)
        self.front.close()
        self.back.close()


@pytest.mark.timeout(60)
def test_link_loss_mid_flight_via_udp_proxy():
    """GIVEN telemetry cut by a proxy mid-flight and ``--link-loss land`` THEN within ~1 s the
    daemon asks for AUTO.LAND, stops commanding, and the vehicle ends in AUTO.LAND.
    (The default, AUTO.LOITER, is flown through the SITL in tests/test_e2e_fly.py.)"""
    mode = "AUTO.LAND"
    from dataclasses import replace

    from conftest import CONFIG

    from autopilot.config import load_quad_config
    from autopilot.daemon import Daemon, DaemonConfig
    from autopilot.link.offboard import HandoverConfig
    from autopilot.link.transport import Transport
    from autopilot.mission import load_mission_text

    quad = load_quad_config(CONFIG / "quad_thesis.yaml")
    mission = load_mission_text(HOVER_MISSION, "t.yaml")
    port = free_udp_port()
    proxy = UdpProxy(port)
    cfg = DaemonConfig(url=f"udpin:127.0.0.1:{port}", link_loss_mode=mode, status_interval_s=5.0)
    cfg = replace(
        cfg,
        handover=replace(
            HandoverConfig(), heartbeat_timeout_s=3.0, ack_timeout_s=0.5, max_attempts=2
        ),
    )
    link = Transport(cfg.url, 245, 191)
    v = FakeVehicle(proxy.port, speed=2.0)
    d = Daemon(cfg, quad, mission, PdPosition(quad), link, "pd")
    marks = {}

    def during():
        assert wait_until(lambda: in_mission(d) and v.altitude_m > 1.2, 15.0)
        marks["cut"] = time.monotonic()
        proxy.cut_downlink = True

    v.start()
    th = threading.Thread(target=during, daemon=True)
    th.start()
    try:
        res = d.run()
    finally:
        link.close()
        vlog = v.stop()
        proxy.close()
    assert res.code == ExitCode.LINK_LOST, res.message
    cut = marks["cut"]
    # the hand-back request reached the vehicle, and the daemon stopped commanding with it
    # (the exact 1 s threshold is checked in simulated time in tests/test_daemon_clocked.py;
    # here the wall clock is only a generous cap, so a loaded machine is not a failure)
    req = [(t, m) for t, m in vlog.mode_requests if m in ("AUTO.LOITER", "AUTO.LAND")]
    assert req and req[0][1] == mode
    last_sp = max(t for t, _ in vlog.setpoints)
    assert last_sp - cut < cfg.stale_abort_s + 3.0
    t_req = min(t for t, c, _ in vlog.commands if c == 176 and t > cut)
    n_after = sum(1 for t, _ in vlog.setpoints if t > t_req + 0.1)
    assert n_after == 0, f"{n_after} setpoints after the hand-back request"
    assert v.mode in ("AUTO.LOITER", "AUTO.LAND")
    # PX4's own offboard-loss failsafe (POSCTL) never had to act
    assert "POSCTL" not in [m for _, m in vlog.modes]


class BadPosition(PdPosition):
    """Returns NaN and over-tilted commands now and then."""

    def update(self, t_s, state, ref):
        cmd = super().update(t_s, state, ref)
        k = self.n % 50
        if k == 10:
            return AttitudeCommand(math.nan, cmd.euler_rad)
        if k == 20:
            return AttitudeCommand(cmd.thrust_n, (0.6, -0.7, cmd.euler_rad[2]))
        if k == 30:
            return AttitudeCommand(1e4, cmd.euler_rad)
        return cmd


@pytest.mark.timeout(60)
def test_invalid_setpoints_are_never_sent():
    res, vlog, v = fly(position=BadPosition(_quad()))
    assert res.code == ExitCode.OK, res.message
    assert vlog.bad_setpoints == 0
    assert vlog.max_sp_tilt_rad <= math.radians(12.0) * math.sqrt(2) + 1e-6
    assert all(
        0.0 <= m.thrust <= 1.0 and all(math.isfinite(x) for x in m.q) for _, m in vlog.setpoints
    )
    assert res.summary["link"]["interventions"] >= 3
    events = " ".join(res.summary["events"])
    assert "invalid_command_replaced_by_level_hover" in events and "tilt_clamped" in events


def _quad():
    from conftest import CONFIG

    from autopilot.config import load_quad_config

    return load_quad_config(CONFIG / "quad_thesis.yaml")


FENCE_MISSION = """
version: 1
name: fenced
frame: local_enu
defaults: {climb_speed_m_s: 1.0, land_speed_m_s: 0.5}
geofence: {max_altitude_m: 5.0, radius_m: 1.0}
items:
  - takeoff: {altitude_m: 1.5}
  - hover: {duration_s: 20.0}
  - land
"""


@pytest.mark.timeout(60)
def test_geofence_exit_lands():
    """GIVEN a wind too strong to hold THEN leaving the fence hands over to AUTO.LAND."""
    res, vlog, v = fly(mission_text=FENCE_MISSION, vehicle={"wind_acc_ned": (0.0, 4.0, 0.0)})
    assert res.code == ExitCode.GEOFENCE, res.message
    assert "geofence exit" in res.message
    assert [m for _, m in vlog.mode_requests][-1] == "AUTO.LAND"
    assert not v.armed and v.altitude_m < 0.05  # landed and disarmed before exit


@pytest.mark.timeout(60)
def test_sigint_in_the_air_loiters():
    def during(d, v):
        assert wait_until(lambda: in_mission(d) and v.altitude_m > 1.2, 15.0)
        d.request_stop(signal.SIGINT)

    res, vlog, v = fly(mission_text=HOVER_MISSION, during=during)
    assert res.code == ExitCode.SIGINT
    assert v.mode == "AUTO.LOITER" and v.armed  # handed to PX4's hold, not just abandoned


@pytest.mark.timeout(60)
def test_sigterm_below_half_a_metre_lands():
    def during(d, v):
        assert wait_until(lambda: in_mission(d), 15.0)
        d.request_stop(signal.SIGTERM)

    res, vlog, v = fly(mission_text=HOVER_MISSION, during=during)
    assert res.code == ExitCode.SIGTERM
    assert [m for _, m in vlog.mode_requests][-1] == "AUTO.LAND"


@pytest.mark.timeout(60)
def test_real_sigterm_to_the_cli_hands_back_before_exit(tmp_path):
    """GIVEN `autopilot fly` in flight WHEN SIGTERM THEN it requests LOITER/LAND, exits 143."""
    mission = tmp_path / "m.yaml"
    mission.write_text(HOVER_MISSION)
    port = free_udp_port()
    v = FakeVehicle(port, speed=2.0).start()
    env = dict(os.environ)
    cmd = [
        sys.executable,
        "-m",
        "autopilot.cli",
        "fly",
        str(mission),
        "--connect",
        f"udpin:127.0.0.1:{port}",
        "--controller",
        "pid",
    ]
    p = subprocess.Popen(
        cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        assert wait_until(lambda: v.armed and v.altitude_m > 0.7, 25.0)
        p.send_signal(signal.SIGTERM)
        out, err = p.communicate(timeout=20)
    finally:
        if p.poll() is None:
            p.kill()
        v.stop()
    assert p.returncode == 143, err
    assert v.mode in ("AUTO.LOITER", "AUTO.LAND")
    assert "SIGTERM" in err


@pytest.mark.timeout(30)
def test_second_controller_before_start_is_refused():
    res, vlog, v = fly(vehicle={"foreign_setpoints": True})
    assert res.code == ExitCode.CONFLICT
    assert "system 77" in res.message
    assert not any(a for _, a in vlog.armed_changes)


@pytest.mark.timeout(60)
def test_second_controller_in_flight_stops_commanding():
    def during(d, v):
        assert wait_until(lambda: in_mission(d) and v.altitude_m > 1.0, 15.0)
        v.foreign_setpoints = True

    res, vlog, v = fly(mission_text=HOVER_MISSION, during=during)
    assert res.code == ExitCode.CONFLICT
    assert v.mode in ("AUTO.LOITER", "AUTO.LAND")


@pytest.mark.timeout(60)
def test_second_sigint_exits_at_once_after_asking_for_the_hand_back(tmp_path):
    """GIVEN `autopilot fly` in flight and a vehicle that ignores commands after arming
    WHEN SIGINT twice THEN the LOITER request went out and the process exits 130 at once."""
    mission = tmp_path / "m.yaml"
    mission.write_text(HOVER_MISSION)
    port = free_udp_port()
    v = FakeVehicle(port, speed=2.0).start()
    cmd = [
        sys.executable,
        "-m",
        "autopilot.cli",
        "fly",
        str(mission),
        "--connect",
        f"udpin:127.0.0.1:{port}",
    ]
    p = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert wait_until(lambda: v.armed and v.altitude_m > 0.7, 25.0)
        v.ack = False  # from now on the vehicle ignores commands: no confirmation will come
        p.send_signal(signal.SIGINT)
        time.sleep(0.3)
        t0 = time.monotonic()
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=10)
        dt = time.monotonic() - t0
    finally:
        if p.poll() is None:
            p.kill()
        vlog = v.stop()
    assert p.returncode == 130, err
    # "at once": no wait for the confirmation, i.e. no command retry after the second
    # signal (a retry comes after the 1 s ACK timeout); the wall time is only a cap
    assert dt < 10.0
    assert "second signal" in err
    reqs = [t for t, c, prm in vlog.commands if c == 176 and int(prm[1]) == 4]
    assert reqs and all(t <= t0 + 0.05 for t in reqs[1:]), (t0, reqs)
    # the hand-back request (DO_SET_MODE main mode 4 = AUTO) went out before the exit
    assert any(c == 176 and int(prm[1]) == 4 for _, c, prm in vlog.commands)


class NanAfter(PdPosition):
    """A controller that breaks down (NaN forever) once airborne."""

    def update(self, t_s, state, ref):
        cmd = super().update(t_s, state, ref)
        if state.pos_enu_m[2] > 0.8:
            return AttitudeCommand(math.nan, cmd.euler_rad)
        return cmd


@pytest.mark.timeout(60)
def test_persistently_invalid_controller_hands_back():
    res, vlog, v = fly(mission_text=HOVER_MISSION, position=NanAfter(_quad()))
    assert res.code == ExitCode.CONTROLLER_FAULT, res.message
    assert vlog.bad_setpoints == 0
    assert [m for _, m in vlog.mode_requests][-1] == "AUTO.LOITER" and v.mode == "AUTO.LOITER"


@pytest.mark.timeout(60)
def test_vehicle_clock_going_back_aborts():
    def during(d, v):
        assert wait_until(lambda: in_mission(d) and v.altitude_m > 1.0, 15.0)
        v.t = 1.0  # the vehicle "reboots" its clock in flight (mission began near t = 4 s)

    res, vlog, v = fly(
        mission_text=HOVER_MISSION, during=during, vehicle={"lockstep": False, "speed": 2.0}
    )
    assert res.code == ExitCode.FLIGHT_ABORTED, res.message
    assert "clock went back" in res.message
    assert v.mode in ("AUTO.LOITER", "AUTO.LAND")
