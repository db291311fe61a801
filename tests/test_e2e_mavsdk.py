"""End to end with MAVSDK (the real C++ core) against the whole virtual vehicle over
loopback UDP: run_vehicle + D's HIL plant in threads, MAVSDK as the offboard client.

A plain UDP socket on the GCS link observes HEARTBEAT / STATUSTEXT / ATTITUDE (sim time)
independently of MAVSDK, e.g. while MAVSDK's connection is removed to stop the stream.
"""

from __future__ import annotations

import asyncio
import math
import socket
import struct
import threading
import time

import pytest
from pymavlink.dialects.v20 import common as M

from tests.conftest import free_udp_port
from tests.test_vehicle_helpers import Stack

mavsdk = pytest.importorskip("mavsdk.asyncio")

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(120)]

SPEED = 2.0  # plant pace: 2x real time (all vehicle timeouts run in sim time)


class Observer:
    """Reads the GCS link: the newest heartbeat, STATUSTEXTs, sim time (time_boot_ms)."""

    def __init__(self, port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.setblocking(False)
        self.mav = M.MAVLink(None)
        self.mav.robust_parsing = True
        self.sim_ms = 0
        self.heartbeat = None
        self.texts: list[tuple[int, str]] = []

    def pump(self) -> None:
        while True:
            try:
                data = self.sock.recv(65536)
            except BlockingIOError:
                return
            for m in self.mav.parse_buffer(data) or []:
                t = m.get_type()
                if t == "ATTITUDE":
                    self.sim_ms = m.time_boot_ms
                elif t == "HEARTBEAT":
                    self.heartbeat = m
                elif t == "STATUSTEXT":
                    self.texts.append((self.sim_ms, m.text))

    async def wait(self, pred, timeout_s: float) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self.pump()
            if pred(self):
                return True
            await asyncio.sleep(0.01)
        return False


class Proxy:
    """UDP relay between MAVSDK and the vehicle's offboard link that can drop the
    SET_ATTITUDE_TARGET stream (everything else still flows, so MAVSDK stays connected).

    Tracks sim time from the ATTITUDE messages it relays, and the sim time of the last
    setpoint it let through.
    """

    def __init__(self, vehicle_remote: int, vehicle_bind: int, client_port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", vehicle_remote))
        self.sock.settimeout(0.05)
        self.vehicle = ("127.0.0.1", vehicle_bind)
        self.client = ("127.0.0.1", client_port)
        self.drop_setpoints = False
        self.sim_ms = 0
        self.last_sp_ms = 0
        self.dropped = 0
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    @staticmethod
    def _msgid(data: bytes) -> int:
        return data[7] | data[8] << 8 | data[9] << 16 if len(data) > 10 and data[0] == 0xFD else -1

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data, src = self.sock.recvfrom(65536)
            except (TimeoutError, OSError):
                continue
            mid = self._msgid(data)
            if src == self.vehicle:
                if mid == M.MAVLINK_MSG_ID_ATTITUDE:
                    self.sim_ms = struct.unpack_from("<I", data, 10)[0]
                dst = self.client
            else:
                if mid == M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET:
                    if self.drop_setpoints:
                        self.dropped += 1
                        continue
                    self.last_sp_ms = self.sim_ms
                dst = self.vehicle
            try:
                self.sock.sendto(data, dst)
            except OSError:
                pass

    def close(self) -> None:
        self._stop.set()
        self._t.join(2.0)
        self.sock.close()


async def _until(coro_fn, pred, timeout_s: float, period_s: float = 0.05):
    end = time.monotonic() + timeout_s
    last = None
    while time.monotonic() < end:
        last = await asyncio.wait_for(coro_fn(), 5.0)
        if pred(last):
            return last
        await asyncio.sleep(period_s)
    raise AssertionError(f"condition not met within {timeout_s} s (last value {last})")


async def _flow(stack: Stack, obs: Observer, proxy: Proxy, client_port: int) -> None:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.mission_raw import MissionItem, MissionRawAsync
    from mavsdk.asyncio.plugins.offboard import Attitude, OffboardAsync
    from mavsdk.asyncio.plugins.param import ParamAsync
    from mavsdk.asyncio.plugins.telemetry import FlightMode, LandedState, TelemetryAsync

    url = f"udpin://127.0.0.1:{client_port}"
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as m:
        await asyncio.wait_for(m.add_any_connection(url), 10.0)
        system = await asyncio.wait_for(m.first_autopilot(timeout_s=15.0), 20.0)
        assert system is not None, "no autopilot discovered"
        tel, act = TelemetryAsync(system), ActionAsync(system)
        off, par, mis = OffboardAsync(system), ParamAsync(system), MissionRawAsync(system)

        # -- telemetry: health, position, attitude, armed, flight mode, landed state
        await _until(tel.health, lambda h: h.is_armable and h.is_global_position_ok, 20.0)
        pos = await _until(tel.position, lambda p: math.isfinite(p.latitude_deg), 5.0)
        assert pos.latitude_deg == pytest.approx(47.397742, abs=1e-4)
        assert pos.relative_altitude_m == pytest.approx(0.0, abs=0.3)
        att = await asyncio.wait_for(tel.attitude_euler(), 5.0)
        assert abs(att.roll_deg) < 1.0 and abs(att.pitch_deg) < 1.0
        assert att.yaw_deg == pytest.approx(90.0, abs=2.0)  # plant starts facing east
        assert not await asyncio.wait_for(tel.armed(), 5.0)
        assert await asyncio.wait_for(tel.flight_mode(), 5.0) == FlightMode.HOLD
        assert await asyncio.wait_for(tel.landed_state(), 5.0) == LandedState.ON_GROUND

        # -- params: get/set MPC_THR_HOVER
        hover = await asyncio.wait_for(par.get_param_float("MPC_THR_HOVER"), 10.0)
        assert hover == pytest.approx(0.389, abs=0.01)
        await asyncio.wait_for(par.set_param_float("MPC_THR_HOVER", 0.4), 10.0)
        assert await asyncio.wait_for(par.get_param_float("MPC_THR_HOVER"), 10.0) == pytest.approx(
            0.4
        )
        await asyncio.wait_for(par.set_param_float("MPC_THR_HOVER", hover), 10.0)
        assert await asyncio.wait_for(par.get_param_int("COM_OBL_RC_ACT"), 10.0) == 0
        await asyncio.wait_for(par.set_param_float("MPC_LAND_SPEED", 1.5), 10.0)

        # -- mission_raw upload then download: identical
        items = [
            MissionItem(
                k,
                6,
                16,
                int(k == 0),
                1,
                0.0,
                1.0,
                0.0,
                float("nan"),
                473977420 + 100 * k,
                85455940 - 50 * k,
                5.0 + k,
                0,
            )  # fmt: skip
            for k in range(4)
        ]
        await asyncio.wait_for(mis.upload_mission(items), 20.0)
        back = await asyncio.wait_for(mis.download_mission(), 20.0)
        assert len(back) == len(items)
        for a, b in zip(items, back, strict=True):
            for f in ("seq", "frame", "command", "current", "autocontinue", "x", "y",
                      "mission_type"):  # fmt: skip
                assert getattr(a, f) == getattr(b, f), f
            for f in ("param1", "param2", "param3", "z"):
                assert getattr(a, f) == pytest.approx(getattr(b, f)), f
            assert math.isnan(b.param4)

        # -- arm, offboard attitude above hover, start: climbs
        await asyncio.wait_for(act.arm(), 10.0)
        await _until(tel.armed, lambda a: a, 5.0)  # HEARTBEAT at 1 Hz
        await asyncio.wait_for(off.set_attitude(Attitude(0.0, 0.0, 90.0, hover + 0.08)), 5.0)
        await asyncio.sleep(0.3)  # stream before switching (PX4's rule)
        await asyncio.wait_for(off.start(), 10.0)
        await _until(tel.flight_mode, lambda fm: fm == FlightMode.OFFBOARD, 5.0)
        p = await _until(tel.position, lambda p: p.relative_altitude_m > 2.0, 10.0)
        assert p.relative_altitude_m > 2.0
        await _until(tel.landed_state, lambda s: s == LandedState.IN_AIR, 2.0)

        # -- stop streaming (the relay drops MAVSDK's setpoints): failsafe within
        #    COM_OF_LOSS_T + 0.2 s of sim time after the last setpoint
        proxy.drop_setpoints = True
        assert await obs.wait(lambda o: any(t == "Failsafe activated" for _, t in o.texts), 10.0)
        t_fs_ms = next(t for t, s in obs.texts if s == "Failsafe activated")
        dt = (t_fs_ms - proxy.last_sp_ms) * 1e-3
        assert 1.0 - 0.02 <= dt <= 1.0 + 0.2, dt
        assert proxy.dropped > 0
        assert await obs.wait(lambda o: o.heartbeat.custom_mode == 196608, 3.0)
        hb = obs.heartbeat
        assert (hb.base_mode, hb.system_status) == (209, 5)
        await _until(tel.flight_mode, lambda fm: fm == FlightMode.POSCTL, 10.0)

        # -- land: lands and disarms
        await asyncio.wait_for(act.land(), 10.0)
        await _until(tel.flight_mode, lambda fm: fm == FlightMode.LAND, 5.0)
        await _until(tel.armed, lambda a: not a, 30.0, period_s=0.2)
        p = await asyncio.wait_for(tel.position(), 5.0)
        assert p.relative_altitude_m < 0.3
        assert await asyncio.wait_for(tel.landed_state(), 5.0) == LandedState.ON_GROUND


def test_mavsdk_end_to_end():
    stack = Stack(speed=SPEED)
    obs = Observer(stack.gcs_remote)
    client_port = free_udp_port()
    proxy = Proxy(stack.offboard_remote, stack.offboard_bind, client_port)
    try:
        asyncio.run(asyncio.wait_for(_flow(stack, obs, proxy, client_port), 100.0))
    finally:
        stack.close()
        proxy.close()
        obs.sock.close()
    assert stack.status.get("vehicle") == 0
