"""The I/O runner: defaults, bad configuration, HIL over TCP (client of the plant's TCP
server, as PX4 connects to 4560), parameter persistence, signing over real UDP."""

from __future__ import annotations

import argparse
import dataclasses
import json
import socket
import threading
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from sitl_plant import dynamics as dyn
from sitl_plant.hil.runner import HilPlant, RunnerConfig
from sitl_plant.hil.transport import TcpServer
from sitl_plant.sensors import SensorConfig, SensorSuite, profile_by_name
from sitl_plant.vehicle import runner
from tests.conftest import free_tcp_port, free_udp_port
from tests.test_vehicle_helpers import QUAD, Stack


def _parse(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    runner.add_arguments(p)
    return p.parse_args(argv)


def test_defaults_are_px4_sitl_ports_on_loopback():
    a = _parse([])
    assert a.hil_udp == ("127.0.0.1", 14560)
    assert a.hil_tcp is None
    assert a.offboard_bind == ("127.0.0.1", 14580)
    assert a.offboard_remote == ("127.0.0.1", 14540)
    assert a.gcs_remote == ("127.0.0.1", 14550)
    assert not a.lockstep_offboard and not a.ground_truth
    assert a.attitude_loop == "px4" and a.motor_order == "thesis_plus"
    with pytest.raises(SystemExit):
        _parse(["--hil-tcp", "localhost:notaport"])


@pytest.mark.parametrize(
    "argv",
    [["--motor-order", "px4_quad_x"], ["--motor-order", "nope"], ["--signing-key", "/no/key"]],
)
def test_bad_configuration_exits_2_without_binding(argv):
    args = _parse(argv + ["--hil-udp", f"127.0.0.1:{free_udp_port()}"])
    assert runner.run_vehicle(args, threading.Event()) == 2


class _Listener:
    def __init__(self, port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.1)
        self.mav = M.MAVLink(None, srcSystem=245, srcComponent=190)  # sender
        self.rx = M.MAVLink(None)  # parser
        self.rx.robust_parsing = True
        self.peer = None

    def wait(self, pred, timeout_s: float):
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            try:
                data, self.peer = self.sock.recvfrom(65536)
            except TimeoutError:
                continue
            for m in self.rx.parse_buffer(data) or []:
                if pred(m):
                    return m
        return None

    def send(self, msg) -> None:
        self.sock.sendto(msg.pack(self.mav), self.peer)


@pytest.mark.e2e
@pytest.mark.timeout(60)
def test_hil_tcp_client_mode_with_the_plants_tcp_server():
    tcp = free_tcp_port()
    off_remote = free_udp_port()
    listener = _Listener(off_remote)
    server = TcpServer(("127.0.0.1", tcp))
    params = dyn.PlantParams(QUAD.airframe)
    sens = SensorSuite(profile_by_name("ideal"), SensorConfig(), np.random.default_rng(0))
    plant = HilPlant(params, dyn.initial_state(params=params), sens, QUAD.airframe.motor,
                     server, RunnerConfig(speed=4.0))  # fmt: skip
    stop = threading.Event()
    args = _parse([
        "--hil-tcp", f"127.0.0.1:{tcp}", "--ground-truth", "--no-gcs",
        "--offboard-bind", f"127.0.0.1:{free_udp_port()}",
        "--offboard-remote", f"127.0.0.1:{off_remote}",
    ])  # fmt: skip
    threads = [
        threading.Thread(target=plant.run, args=(stop,), daemon=True),
        threading.Thread(target=runner.run_vehicle, args=(args, stop), daemon=True),
    ]
    for t in threads:
        t.start()
    try:
        hb = listener.wait(lambda m: m.get_type() == "HEARTBEAT", 15.0)
        assert hb is not None and hb.autopilot == M.MAV_AUTOPILOT_PX4
        att = listener.wait(lambda m: m.get_type() == "ATTITUDE" and m.time_boot_ms > 2000, 15.0)
        assert att is not None  # sim time advances: the TCP lockstep link works
        assert plant.stats.lockstep_answers > 400
        assert plant.stats.state_frames > 0  # our SET_MESSAGE_INTERVAL(115) was honoured
    finally:
        stop.set()
        for t in threads:
            t.join(5.0)
        server.close()
        listener.sock.close()


@pytest.mark.e2e
@pytest.mark.timeout(60)
def test_parameters_persist_to_a_file_only_when_asked(tmp_path):
    pfile = tmp_path / "params.json"
    stack = Stack(speed=4.0, extra=["--params-file", str(pfile)])
    lst = _Listener(stack.offboard_remote)
    try:
        assert lst.wait(lambda m: m.get_type() == "HEARTBEAT", 15.0)
        lst.send(lst.mav.param_set_encode(1, 1, b"MIS_TAKEOFF_ALT", 4.5, 9))
        pv = lst.wait(lambda m: m.get_type() == "PARAM_VALUE", 5.0)
        assert pv.param_id == "MIS_TAKEOFF_ALT" and pv.param_value == pytest.approx(4.5)
        end = time.monotonic() + 5.0
        while not pfile.exists() and time.monotonic() < end:
            time.sleep(0.05)
    finally:
        stack.close()
        lst.sock.close()
    assert json.loads(pfile.read_text()) == {"MIS_TAKEOFF_ALT": 4.5}
    # a restart reads it back
    vp = runner.build_vehicle(_parse(["--params-file", str(pfile)]))
    assert vp.params["MIS_TAKEOFF_ALT"] == 4.5
    assert runner.build_vehicle(_parse([])).params["MIS_TAKEOFF_ALT"] == 2.5
    # a broken file is a clear error naming it
    pfile.write_text('{"MIS_TAKEOFF_ALT": "high"}')
    with pytest.raises(ValueError, match="params.json: MIS_TAKEOFF_ALT"):
        runner.build_vehicle(_parse(["--params-file", str(pfile)]))


@pytest.mark.e2e
@pytest.mark.timeout(60)
def test_signing_over_udp(tmp_path):
    key = bytes(range(1, 33))
    kf = tmp_path / "key"
    kf.write_bytes(key)
    stack = Stack(speed=4.0, extra=["--signing-key", str(kf)])
    lst = _Listener(stack.offboard_remote)
    from sitl_plant.vehicle.signing import enable_signing, signing_timestamp

    enable_signing(lst.rx, key, 10**12, link_id=6)
    try:
        # the vehicle's own messages are signed (verified with the key)
        hb = lst.wait(lambda m: m.get_type() == "HEARTBEAT", 15.0)
        assert hb is not None and hb.get_signed()
        arm = lst.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        lst.send(arm)  # unsigned: rejected, no ACK
        assert lst.wait(lambda m: m.get_type() == "COMMAND_ACK", 1.0) is None
        enable_signing(lst.mav, key, signing_timestamp(time.time()), link_id=5)
        lst.send(lst.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
        ack = lst.wait(lambda m: m.get_type() == "COMMAND_ACK", 5.0)
        assert ack is not None and ack.result == 0
    finally:
        stack.close()
        lst.sock.close()


def test_vehicle_options_are_the_one_source_of_the_defaults():
    """`sitl-plant run` builds the vehicle from one frozen VehicleOptions: the parser's
    defaults are the dataclass's, and parsed options convert field for field."""
    from sitl_plant.vehicle.options import VehicleOptions

    assert VehicleOptions.from_namespace(_parse([])) == VehicleOptions()
    o = VehicleOptions.from_namespace(
        _parse(["--system-id", "3", "--hil-udp", "127.0.0.1:15000", "--ground-truth"])
    )
    assert (o.system_id, o.hil_udp, o.ground_truth) == (3, ("127.0.0.1", 15000), True)
    assert runner.build_vehicle(o).cfg.system_id == 3
    with pytest.raises(dataclasses.FrozenInstanceError):
        o.system_id = 4  # type: ignore[misc]


def test_run_builds_the_vehicle_options_without_re_parsing():
    from autopilot.cli_dispatch import build_parser
    from sitl_plant.cli import SUBCOMMANDS
    from sitl_plant.commands.run import vehicle_options

    args = build_parser("sitl-plant", "t", SUBCOMMANDS).parse_args(
        ["run", "--hil-udp", "127.0.0.1:15001", "--system-id", "2", "--set", "mass_kg=1.2",
         "--offboard-sysid", "0", "--lockstep-offboard"]
    )  # fmt: skip
    o = vehicle_options(args, runner, "thesis_plus")
    assert isinstance(o, runner.VehicleOptions)
    assert o.hil_udp == ("127.0.0.1", 15001) and o.system_id == 2 and o.offboard_sysid == 0
    assert o.lockstep_offboard and o.set == ("mass_kg=1.2",) and o.motor_order == "thesis_plus"
