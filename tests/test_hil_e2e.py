"""End to end over real loopback sockets: plant <-> scripted stand-in autopilot.

The stand-in answers every HIL_SENSOR with one fixed HIL_ACTUATOR_CONTROLS (same
time_usec), as PX4 does; see sitl_plant.hil.codec.ScriptedAutopilot.
"""

from __future__ import annotations

import logging
import math
import socket
import threading
import time

import numpy as np
import pytest
from conftest import free_tcp_port, free_udp_port

from autopilot.types import RotorCommand
from sitl_plant.dynamics import PlantParams, initial_state, step
from sitl_plant.hil import codec
from sitl_plant.hil.runner import HilPlant, RunnerConfig, run_standin_autopilot
from sitl_plant.hil.transport import TcpClient, TcpServer, UdpClient, UdpServer
from sitl_plant.sensors import PROFILES, SensorConfig, SensorSuite

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(60)]


class Link:
    """A plant and a stand-in autopilot over UDP or TCP on loopback."""

    def __init__(self, quad_config, kind, controls, armed, *, z=0.0, hover=False, **cfg):
        self.ap = codec.ScriptedAutopilot(controls, armed=armed, stream=(kind == "tcp"))
        self.stop = threading.Event()
        if kind == "udp":
            self.ap_transport = UdpServer(("127.0.0.1", free_udp_port()))
            self.plant_transport = UdpClient(self.ap_transport.local_address)
            target = run_standin_autopilot
            args = (self.ap, self.ap_transport, self.stop)
        else:
            self.plant_transport = TcpServer(("127.0.0.1", free_tcp_port()))
            self.ap_transport = TcpClient(self.plant_transport.local_address)

            def target():
                assert self.ap_transport.connect(5.0)
                run_standin_autopilot(self.ap, self.ap_transport, self.stop)

            args = ()
        self.params = PlantParams(quad_config.airframe)
        state = initial_state((0.0, 0.0, z), hover=hover, params=self.params)
        sensors = SensorSuite(PROFILES["default"], SensorConfig(), np.random.default_rng(1))
        cfg.setdefault("speed", 0.0)
        self.plant = HilPlant(
            self.params, state, sensors, quad_config.airframe.motor, self.plant_transport,
            RunnerConfig(**cfg),
        )  # fmt: skip
        self.thread = threading.Thread(target=target, args=args, daemon=True)

    def run(self):
        self.thread.start()
        try:
            self.plant.run(self.stop)
        finally:
            self.stop.set()
            self.thread.join(5.0)
            self.plant_transport.close()
            self.ap_transport.close()
        return self.plant


@pytest.mark.parametrize("kind", ["udp", "tcp"])
def test_hover_throttle_holds_altitude(quad_config, kind):
    hover = quad_config.airframe.hover_throttle
    link = Link(quad_config, kind, [hover] * 4, True, z=5.0, hover=True, duration_s=3.0)
    plant = link.run()
    # The only error is the float32 throttle on the wire: |du| <= 2^-24 relative, i.e.
    # a thrust error of at most ~2 du C_R 100 / Omega_h of the weight.
    motor = quad_config.airframe.motor
    du = hover * 2.0**-24
    dacc = 9.81 * 2.0 * du * motor.c_r_rpm_per_pct * 100.0 / quad_config.airframe.hover_omega_rpm
    t = plant.stats.physics_periods * 0.004
    assert abs(plant.state.pos_enu_m[2] - 5.0) <= 0.5 * dacc * t**2 + 1e-9
    assert abs(plant.state.vel_enu_m_s[2]) <= dacc * t + 1e-9
    assert plant.stats.lockstep_answers == plant.stats.physics_periods > 600
    assert link.ap.non_increasing_time == 0


@pytest.mark.parametrize("kind", ["udp", "tcp"])
def test_above_hover_climbs_at_the_predicted_rate(quad_config, kind):
    af = quad_config.airframe
    u = af.hover_throttle + 0.1
    link = Link(quad_config, kind, [u] * 4, True, z=0.0, duration_s=2.0)
    plant = link.run()
    # prediction 1 (analytic, after the rotor lag has settled): a = 4 C_T w^2 / m - g
    w = af.motor.omega_from_throttle(float(np.float32(u)))
    a_pred = 4.0 * af.c_t_n_per_rpm2 * w**2 / af.mass_kg - af.gravity_m_s2
    assert plant.state.acc_enu_m_s2[2] == pytest.approx(a_pred, rel=1e-3)
    # prediction 2 (the physics integrated offline with the same command)
    s = initial_state((0.0, 0.0, 0.0), params=link.params)
    for _ in range(4 * plant.stats.physics_periods):
        s = step(link.params, s, RotorCommand((w, w, w, w)), 0.001)
    assert plant.state.pos_enu_m[2] == pytest.approx(s.pos_enu_m[2], abs=1e-9)
    assert plant.state.vel_enu_m_s[2] == pytest.approx(s.vel_enu_m_s[2], abs=1e-9)
    assert plant.state.vel_enu_m_s[2] > 5.0
    # and the sensors the autopilot saw say the same in NED
    assert link.ap.last_gps.vel_ned_m_s[2] < -5.0
    assert link.ap.last_sensor.pressure_alt_m > 488.0 + 5.0


@pytest.mark.parametrize("kind", ["udp", "tcp"])
def test_disarmed_stays_on_the_ground(quad_config, kind):
    link = Link(quad_config, kind, [1.0] * 4, False, duration_s=1.0)
    plant = link.run()
    assert plant.state.on_ground and plant.state.pos_enu_m == (0.0, 0.0, 0.0)
    assert plant.stats.physics_periods > 200
    acc = link.ap.last_sensor.accel_frd_m_s2
    assert acc[2] == pytest.approx(-9.81, abs=3 * 0.05)  # specific force at rest, FRD
    assert link.ap.last_sensor.fields_updated == 0x1BFF  # everything fresh (default profile)
    assert link.ap.sensor_count == plant.stats.sensor_frames  # every frame arrived, id 0


def test_second_udp_peer_and_garbage_are_counted_not_obeyed(quad_config):
    link = Link(quad_config, "udp", [0.0] * 4, False, duration_s=1.5, speed=2.0)
    plant_addr = link.plant_transport.local_address
    intruder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    enc = codec.HilEncoder(1, 1)

    def intrude():
        while not link.stop.is_set():
            intruder.sendto(enc.hil_actuator_controls(0, [1.0] * 4, True), plant_addr)
            link.ap_transport.send(b"\x00not mavlink at all")  # garbage from the real peer
            time.sleep(0.05)

    th = threading.Thread(target=intrude, daemon=True)
    th.start()
    try:
        plant = link.run()
    finally:
        th.join(2.0)
        intruder.close()
    assert plant.stats.foreign_datagrams > 5
    assert plant.stats.bad_frames > 5
    assert plant.state.on_ground  # the intruder's full throttle was never applied
    assert plant.stats.lockstep_answers == plant.stats.physics_periods > 300


def test_second_tcp_client_is_refused(quad_config):
    link = Link(quad_config, "tcp", [0.0] * 4, False, duration_s=1.5, speed=2.0)
    addr = link.plant_transport.local_address

    def second():
        time.sleep(0.2)
        c = TcpClient(addr)
        if c.connect(2.0):
            c.send(codec.HilEncoder(1, 1).hil_actuator_controls(0, [1.0] * 4, True))
            time.sleep(0.3)
            c.close()

    th = threading.Thread(target=second, daemon=True)
    th.start()
    plant = link.run()
    th.join(3.0)
    assert plant.stats.refused_peers == 1
    assert plant.state.on_ground
    assert plant.stats.lockstep_answers == plant.stats.physics_periods > 300


def test_tcp_autopilot_reconnect_reboots_the_link(quad_config):
    link = Link(quad_config, "tcp", [0.0] * 4, False, duration_s=0.0, speed=0.0)
    stop = link.stop
    th = threading.Thread(target=link.plant.run, args=(stop,), daemon=True)
    th.start()
    addr = link.plant_transport.local_address
    try:
        for _ in range(2):
            ap = codec.ScriptedAutopilot([0.0] * 4, stream=True, boot_us=0)
            c = TcpClient(addr)
            assert c.connect(5.0)
            ap_stop = threading.Event()
            t = threading.Thread(target=run_standin_autopilot, args=(ap, c, ap_stop), daemon=True)
            t.start()
            deadline = time.monotonic() + 5.0
            while ap.answered < 50 and time.monotonic() < deadline:
                time.sleep(0.01)
            ap_stop.set()
            t.join(2.0)
            c.close()
            assert ap.answered >= 50 and ap.non_increasing_time == 0
            # each client's clock starts afresh at one period, as a booting PX4 expects
            assert ap.first_sensor_usec == 4000
        deadline = time.monotonic() + 5.0
        while link.plant.stats.disconnects < 2 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert link.plant.stats.disconnects == 2
        # the plant's own clock ran on through both sessions
        assert link.plant.time_usec >= 2 * 50 * 4000
    finally:
        stop.set()
        th.join(5.0)
        link.plant_transport.close()
    assert not th.is_alive()


def test_tcp_reconnect_learns_the_new_autopilots_system_id(quad_config):
    # GIVEN the plant (system id learned, the default) as TCP server
    link = Link(quad_config, "tcp", [0.0] * 4, False, duration_s=0.0, speed=0.0)
    th = threading.Thread(target=link.plant.run, args=(link.stop,), daemon=True)
    th.start()
    addr = link.plant_transport.local_address
    learned = []
    try:
        # WHEN PX4 instance 1 (system 2) connects, goes, and instance 2 (system 3) connects
        for sysid in (2, 3):
            ap = codec.ScriptedAutopilot([0.0] * 4, stream=True, boot_us=0, system_id=sysid)
            c = TcpClient(addr)
            assert c.connect(5.0)
            ap_stop = threading.Event()
            t = threading.Thread(target=run_standin_autopilot, args=(ap, c, ap_stop), daemon=True)
            t.start()
            deadline = time.monotonic() + 5.0
            while ap.answered < 50 and time.monotonic() < deadline:
                time.sleep(0.01)
            learned.append(link.plant.autopilot_sysid)
            ap_stop.set()
            t.join(2.0)
            c.close()
            # THEN each is served in lockstep (its answers step the plant)
            assert ap.answered >= 50
    finally:
        link.stop.set()
        th.join(5.0)
        link.plant_transport.close()
    # ... as the system it is: the id is learned afresh for each client
    assert learned == [2, 3]
    assert link.plant.stats.wrong_system == 0


def test_cli_external_plant_over_udp(quad_config):
    from sitl_plant.cli import main

    ap_transport = UdpServer(("127.0.0.1", free_udp_port()))
    host, port = ap_transport.local_address
    hover = quad_config.airframe.hover_throttle
    ap = codec.ScriptedAutopilot([hover] * 4, armed=True)
    stop = threading.Event()
    th = threading.Thread(target=run_standin_autopilot, args=(ap, ap_transport, stop), daemon=True)
    th.start()
    try:
        rc = main([
            "run", "--autopilot", "external", "--hil-udp", f"{host}:{port}",
            "--speed", "0", "--duration", "1.0", "--sensors", "ideal", "--initial-pos", "0,0,3",
            "--hover-start", "--home-alt", "100", "--log-level", "WARNING",
        ])  # fmt: skip
    finally:
        stop.set()
        th.join(2.0)
        ap_transport.close()
    assert rc == 0
    assert ap.answered > 200 and ap.gps_count == 10
    assert ap.last_gps.alt_msl_m == pytest.approx(103.0, abs=1e-3)
    assert ap.last_sensor.pressure_alt_m == pytest.approx(103.0, abs=1e-3)
    assert math.isclose(ap.last_sensor.accel_frd_m_s2[2], -9.81, abs_tol=1e-3)


def test_cli_external_plant_over_tcp(quad_config):
    """`sitl-plant run --autopilot external --hil-tcp PORT`: the stand-in connects as PX4."""
    from sitl_plant.cli import main

    port = free_tcp_port()
    ap = codec.ScriptedAutopilot([quad_config.airframe.hover_throttle] * 4, armed=True,
                                 stream=True)  # fmt: skip
    client = TcpClient(("127.0.0.1", port))
    stop = threading.Event()

    def autopilot():
        if client.connect(10.0):
            run_standin_autopilot(ap, client, stop)

    th = threading.Thread(target=autopilot, daemon=True)
    th.start()
    try:
        rc = main([
            "run", "--autopilot", "external", "--hil-tcp", str(port), "--speed", "0",
            "--duration", "1.0", "--sensors", "ideal", "--initial-pos", "0,0,2",
            "--hover-start", "--log-level", "WARNING",
        ])  # fmt: skip
    finally:
        stop.set()
        th.join(2.0)
        client.close()
    assert rc == 0
    assert ap.first_sensor_usec == 4000 and ap.non_increasing_time == 0
    assert ap.answered > 200 and (511, 0) in ap.command_acks  # 200 Hz ground truth asked
    assert ap.state_count > 150
    assert ap.last_sensor.pressure_alt_m == pytest.approx(488.0 + 2.0, abs=1e-3)


def test_cli_reports_bad_config(tmp_path, capsys):
    from sitl_plant.cli import main

    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nairframe:\n  mass_kg: -1\n")
    rc = main(["run", "--autopilot", "external", "--config", str(bad),
               "--hil-udp", f"127.0.0.1:{free_udp_port()}"])  # fmt: skip
    assert rc == 2
    assert "bad.yaml" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--hil-udp", "localhost:notaport"], "bad address 'localhost:notaport'"),
        (["--speed", "-1"], "speed must be >= 0"),
        (["--motor-order", "px4_quad_x"], "px4_quad_x"),  # an X order on the "+" airframe
        (["--sensor-rate-hz", "0"], "--sensor-rate-hz"),
    ],
)
def test_cli_rejects_bad_options(argv, message, capsys):
    from sitl_plant.cli import main

    safe = ["--hil-udp", f"127.0.0.1:{free_udp_port()}"]  # never a fixed port (argv wins)
    rc = main(["run", "--autopilot", "external", "--duration", "0.1", *safe, *argv])
    assert rc == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize("link", ["udp", "tcp"])
def test_cli_plant_with_the_virtual_pixhawk(link, caplog):
    """`sitl-plant run` (virtual): plant and vehicle reach lockstep over UDP and TCP."""
    pytest.importorskip("sitl_plant.vehicle.runner")
    from sitl_plant.cli import main

    hil = ["--hil-udp", f"127.0.0.1:{free_udp_port()}"]
    if link == "tcp":
        hil = ["--hil-tcp", str(free_tcp_port())]
    argv = ["run", *hil, "--speed", "0", "--duration", "1.0", "--log-level", "INFO",
            "--offboard-bind", f"127.0.0.1:{free_udp_port()}",
            "--offboard-remote", f"127.0.0.1:{free_udp_port()}", "--no-gcs"]  # fmt: skip
    with caplog.at_level(logging.INFO, "sitl_plant"):
        assert main(argv) == 0
    text = caplog.text
    assert "first actuator message" in text and ": lockstep" in text
    stopped = [r.getMessage() for r in caplog.records if "plant stopped" in r.getMessage()]
    assert stopped and "'lockstep_answers': 0," not in stopped[0]
