"""Mission upload/download end to end over loopback UDP.

A small test-only vehicle (pymavlink, HEARTBEAT as a PX4 quadrotor, AUTOPILOT_VERSION
with MAVLINK2|MISSION_INT, HOME_POSITION, COMMAND_ACK for everything) runs the real
:class:`sitl_plant.vehicle.mission_server.MissionServer`. Clients: MAVSDK ``mission_raw``
(through :mod:`autopilot.mission.transfer` and the CLI) and plain pymavlink.
"""

from __future__ import annotations

import asyncio
import random
import select
import socket
import threading
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as m

from autopilot.cli import main as cli_main
from autopilot.mission import load_mission, load_mission_text
from autopilot.mission.mavlink_items import (
    MissionItemInt,
    items_equivalent,
    items_to_mission,
    mission_to_items,
    mission_to_yaml,
)
from autopilot.mission.schema import Home
from autopilot.mission.transfer import Link, TransferError, download_mission, upload_and_verify
from sitl_plant.vehicle.mission_server import MissionServer
from tests.conftest import free_udp_port

pytestmark = pytest.mark.e2e

MISSIONS = Path(__file__).resolve().parent.parent / "config" / "missions"
EXAMPLES = ("step", "track", "survey", "global_square")
HOME = Home(47.397742, 8.545594, 488.0)


class _Background:
    """A UDP helper whose ``_run`` loop runs in a daemon thread while in a ``with`` block."""

    _sockets: tuple[socket.socket, ...] = ()

    def _init_thread(self) -> None:
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        raise NotImplementedError

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(timeout=5.0)
        for sock in self._sockets:
            sock.close()


class MissionTestVehicle(_Background):
    """Test-only vehicle: heartbeat, version, home, command acks, and the mission server."""

    def __init__(
        self,
        gcs_port: int,
        home: Home | None = HOME,
        sysid: int = 1,
        compid: int = 1,
        mis_dist_1wp: float = 900.0,
    ):
        self.mis_dist_1wp = mis_dist_1wp
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.target = ("127.0.0.1", gcs_port)
        self.home = home
        self.mav = m.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        self.server = MissionServer(sysid, compid)
        self.lock = threading.Lock()
        self._sockets = (self.sock,)
        self._init_thread()

    def send(self, msg) -> None:
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        self.sock.sendto(buf, self.target)

    def _run(self) -> None:
        next_hb = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_hb:
                next_hb = now + 0.5
                self.send(m.MAVLink_heartbeat_message(2, 12, 1, 0, 3, 3))  # PX4 quadrotor
                if self.home is not None:
                    self.send(self._home_msg())
            r, _, _ = select.select([self.sock], [], [], 0.02)
            if r:
                try:
                    data, addr = self.sock.recvfrom(4096)
                except OSError:
                    continue
                for msg in self.mav.parse_buffer(data) or []:
                    self._on(msg, time.monotonic())
            with self.lock:
                out = self.server.tick(time.monotonic())
            for o in out:
                self.send(o)

    def _home_msg(self):
        h = self.home
        return m.MAVLink_home_position_message(
            int(round(h.lat_deg * 1e7)), int(round(h.lon_deg * 1e7)), int(h.alt_m * 1000),
            0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0,
        )  # fmt: skip

    def _on(self, msg, now: float) -> None:
        t = msg.get_type()
        if t == "COMMAND_LONG":
            if msg.target_system not in (0, self.mav.srcSystem):
                return
            self.send(m.MAVLink_command_ack_message(msg.command, 0, 0, 0, msg.get_srcSystem(),
                                                   msg.get_srcComponent()))  # fmt: skip
            wants = {m.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: 148}.get(msg.command)
            if msg.command == m.MAV_CMD_REQUEST_MESSAGE:
                wants = int(msg.param1)
            if wants == 148:
                caps = (
                    m.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                    | m.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                    | m.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                )
                self.send(m.MAVLink_autopilot_version_message(
                    caps, 0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 1, [0] * 18))  # fmt: skip
            elif wants == 242 and self.home is not None:
                self.send(self._home_msg())
            return
        if t == "PARAM_REQUEST_READ" and msg.param_id == "MIS_DIST_1WP":
            self.send(m.MAVLink_param_value_message(b"MIS_DIST_1WP", self.mis_dist_1wp,
                                                    m.MAV_PARAM_TYPE_REAL32, 1, 0))  # fmt: skip
            return
        with self.lock:
            out = self.server.handle(msg, now)
        for o in out:
            self.send(o)


class LossyProxy(_Background):
    """UDP proxy between a client port and the vehicle, dropping datagrams at random."""

    def __init__(self, gcs_port: int, loss: float, seed: int):
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # vehicle side
        self.front.bind(("127.0.0.1", 0))
        self.port = self.front.getsockname()[1]
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # client side
        self.back.bind(("127.0.0.1", 0))
        self.gcs = ("127.0.0.1", gcs_port)
        self.vehicle_addr = None
        self.loss = loss
        self.rng = random.Random(seed)
        self.dropped = 0
        self.passed = 0
        self._sockets = (self.front, self.back)
        self._init_thread()

    def _run(self):
        while not self._stop.is_set():
            r, _, _ = select.select([self.front, self.back], [], [], 0.05)
            for s in r:
                try:
                    data, addr = s.recvfrom(4096)
                except OSError:
                    continue
                if s is self.front:
                    self.vehicle_addr = addr
                    dst, out = self.gcs, self.back
                else:
                    if self.vehicle_addr is None:
                        continue
                    dst, out = self.vehicle_addr, self.front
                if self.rng.random() < self.loss:
                    self.dropped += 1
                    continue
                self.passed += 1
                out.sendto(data, dst)


def _load(name):
    return load_mission(MISSIONS / f"{name}.yaml")


def _expected_items(mission):
    return mission_to_items(mission, home=mission.home or HOME)


async def _mavsdk_round_trips(port: int, vehicle: MissionTestVehicle):
    async with Link(f"udpin://127.0.0.1:{port}", timeout_s=15.0, system_id=1) as link:
        for name in EXAMPLES:
            mission = _load(name)
            progress = []
            res = await upload_and_verify(link, mission, progress.append)
            assert progress and progress[-1] == pytest.approx(1.0)
            assert res.items == _expected_items(mission)
            with vehicle.lock:
                assert vehicle.server.items == res.items  # the vehicle holds exactly it
            for frame in ("global", mission.frame):
                down = await download_mission(link, frame=frame, name=name)
                text = mission_to_yaml(down)
                again = load_mission_text(text, f"{name}-down.yaml")  # validates
                diffs = items_equivalent(res.items, mission_to_items(again, home=res.home))
                assert diffs == [], (name, frame, diffs)
        await link.clear()
        with vehicle.lock:
            assert vehicle.server.items == ()
        with pytest.raises(TransferError) as info:
            await download_mission(link)
        assert info.value.kind == "nack"


@pytest.mark.timeout(120)
def test_mavsdk_round_trip_every_example():
    port = free_udp_port()
    with MissionTestVehicle(port) as vehicle:
        asyncio.run(asyncio.wait_for(_mavsdk_round_trips(port, vehicle), 90.0))


@pytest.mark.timeout(120)
def test_cli_upload_download_clear(tmp_path, capsys):
    port = free_udp_port()
    url = f"udpin://127.0.0.1:{port}"
    with MissionTestVehicle(port) as vehicle:
        rc = cli_main(["mission", "upload", str(MISSIONS / "track.yaml"), "--connect", url,
                       "--timeout", "15"])  # fmt: skip
        err = capsys.readouterr().err
        assert rc == 0, err
        assert "upload: 100 %" in err and "uploaded and verified 11 items" in err
        out = tmp_path / "down.yaml"
        rc = cli_main(["mission", "download", "--out", str(out), "--frame", "local_enu",
                       "--connect", url, "--timeout", "15"])  # fmt: skip
        assert rc == 0, capsys.readouterr().err
        assert cli_main(["mission", "validate", str(out)]) == 0
        down = load_mission(out)
        assert items_equivalent(_expected_items(_load("track")), mission_to_items(down)) == []
        rc = cli_main(["mission", "clear", "--connect", url, "--timeout", "15"])
        assert rc == 0 and vehicle.server.items == ()
    # an invalid file is refused before any connection
    bad = Path(__file__).parent / "data" / "bad_missions" / "speed_above_max.yaml"
    assert cli_main(["mission", "upload", str(bad), "--connect", url]) == 1


@pytest.mark.timeout(60)
def test_cli_upload_no_vehicle_is_clear_error(capsys):
    port = free_udp_port()
    rc = cli_main(["mission", "upload", str(MISSIONS / "step.yaml"),
                   "--connect", f"udpin://127.0.0.1:{port}", "--timeout", "2"])  # fmt: skip
    err = capsys.readouterr().err
    assert rc == 1
    assert "error (no_vehicle): no vehicle: no autopilot heartbeat at" in err


@pytest.mark.timeout(120)
def test_upload_rejected_item_is_nack_and_old_mission_kept():
    port = free_udp_port()
    mission = _load("step")
    good = _expected_items(mission)
    bad = list(good)
    bad[2] = MissionItemInt(**{**_fields(bad[2]), "frame": m.MAV_FRAME_LOCAL_NED})

    async def run(vehicle):
        async with Link(f"udpin://127.0.0.1:{port}", timeout_s=15.0) as link:
            await link.upload(good)
            with pytest.raises(TransferError) as info:
                await link.upload(tuple(bad))
            assert info.value.kind == "nack", info.value
            assert str(info.value) == (
                "mission upload failed: the vehicle rejected an item as unsupported (command or "
                "frame) [MAVSDK UNSUPPORTED]"
            )
            assert await link.download() == good

    with MissionTestVehicle(port) as vehicle:
        asyncio.run(asyncio.wait_for(run(vehicle), 90.0))
        assert vehicle.server.items == good


def _fields(it: MissionItemInt) -> dict:
    return {k: getattr(it, k) for k in it.__dataclass_fields__}


@pytest.mark.timeout(150)
def test_upload_under_20_percent_loss_succeeds_or_times_out_cleanly():
    gcs_port = free_udp_port()
    mission = _load("track")
    items = _expected_items(mission)
    log: list[str] = []
    outcome = []

    async def run(vehicle):
        async with Link(f"udpin://127.0.0.1:{gcs_port}", timeout_s=30.0) as link:
            try:
                res = await upload_and_verify(link, mission, log=log.append, attempts=5)
            except TransferError as exc:
                # a failure must be a clear timeout, never a reported success
                assert exc.kind == "timeout", exc
                assert " timed out" in str(exc)
                outcome.append("timeout")
            else:
                outcome.append("ok")
                assert res.items == items
                with vehicle.lock:
                    assert vehicle.server.items == items  # complete, not half-written
            with vehicle.lock:
                assert vehicle.server.items in ((), items)  # never a partial list

    with LossyProxy(gcs_port, loss=0.2, seed=7) as proxy:
        with MissionTestVehicle(proxy.port) as vehicle:
            asyncio.run(asyncio.wait_for(run(vehicle), 130.0))
        assert proxy.dropped > 0.1 * (proxy.dropped + proxy.passed)
    # with 5 attempts per transfer a timeout is very unlikely; the loss must be survived
    assert outcome == ["ok"], (outcome, log)


# --------------------------------------------------------------------------- pymavlink client
class PymavlinkClient:
    """A minimal mission client written directly on pymavlink (the second client)."""

    def __init__(self, vehicle_port_hint: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", vehicle_port_hint))
        self.mav = m.MAVLink(None, srcSystem=250, srcComponent=190)
        self.mav.robust_parsing = True
        self.vehicle = None

    def close(self):
        self.sock.close()

    def _send(self, msg):
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        self.sock.sendto(buf, self.vehicle)

    def _recv(self, types, timeout_s):
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            r, _, _ = select.select([self.sock], [], [], max(0.0, end - time.monotonic()))
            if not r:
                break
            data, addr = self.sock.recvfrom(4096)
            self.vehicle = addr
            for msg in self.mav.parse_buffer(data) or []:
                if msg.get_type() in types:
                    return msg
        return None

    def wait_heartbeat(self, timeout_s=5.0):
        assert self._recv({"HEARTBEAT"}, timeout_s) is not None

    def upload(self, items, timeout_s=10.0):
        self._send(m.MAVLink_mission_count_message(1, 1, len(items), 0))
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            msg = self._recv({"MISSION_REQUEST_INT", "MISSION_ACK"}, 1.0)
            if msg is None:
                self._send(m.MAVLink_mission_count_message(1, 1, len(items), 0))
                continue
            if msg.get_type() == "MISSION_ACK":
                return msg.type
            it = items[msg.seq]
            self._send(m.MAVLink_mission_item_int_message(
                1, 1, it.seq, it.frame, it.command, it.current, it.autocontinue, it.param1,
                it.param2, it.param3, it.param4, it.x, it.y, it.z, it.mission_type))  # fmt: skip
        raise TimeoutError("upload")

    def download(self, timeout_s=10.0):
        self._send(m.MAVLink_mission_request_list_message(1, 1, 0))
        cnt = self._recv({"MISSION_COUNT"}, timeout_s)
        assert cnt is not None
        out = []
        for seq in range(cnt.count):
            self._send(m.MAVLink_mission_request_int_message(1, 1, seq, 0))
            it = self._recv({"MISSION_ITEM_INT"}, timeout_s)
            assert it is not None and it.seq == seq
            out.append(MissionItemInt(it.seq, it.frame, it.command, it.current, it.autocontinue,
                                      it.param1, it.param2, it.param3, it.param4, it.x, it.y,
                                      it.z, it.mission_type))  # fmt: skip
        self._send(m.MAVLink_mission_ack_message(1, 1, 0, 0))
        return tuple(out)


@pytest.mark.timeout(60)
def test_pymavlink_client_round_trip_every_example():
    port = free_udp_port()
    client = PymavlinkClient(port)
    try:
        with MissionTestVehicle(port) as vehicle:
            client.wait_heartbeat()
            for name in EXAMPLES:
                mission = _load(name)
                items = _expected_items(mission)
                assert client.upload(items) == m.MAV_MISSION_ACCEPTED
                assert vehicle.server.items == items
                got = client.download()
                assert items_equivalent(items, got) == []
                for frame in ("global", "local_enu", "local_ned"):
                    back = items_to_mission(got, mission.home or HOME, frame=frame, name=name)
                    again = load_mission_text(mission_to_yaml(back), "x.yaml")
                    home = mission.home or HOME
                    assert items_equivalent(items, mission_to_items(again, home=home)) == []
    finally:
        client.close()
