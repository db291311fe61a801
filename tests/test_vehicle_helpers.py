"""Shared helpers for the virtual Pixhawk tests (no tests here).

* :class:`Gcs` -- a pymavlink client (system 245, component 190, like the reference
  log's offboard client) that talks to a :class:`VirtualPixhawk` in memory.
* :func:`rest_feed` -- synthetic HIL frames of a vehicle at rest (pure command tests).
* :class:`Flight` -- engineer D's :class:`HilPlant` (real physics and sensors) wired to
  the vehicle through :class:`CallbackTransport` (the same encoded HIL bytes), run in
  lockstep as fast as possible, stoppable on a predicate.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

import numpy as np
from pymavlink.dialects.v20 import common as M

from autopilot.config import load_quad_config
from autopilot.types import GpsSample, SensorSample
from sitl_plant import dynamics as dyn
from sitl_plant.hil import codec
from sitl_plant.hil.runner import HilPlant, RunnerConfig
from sitl_plant.hil.transport import CallbackTransport
from sitl_plant.sensors import SensorConfig, SensorSuite, profile_by_name
from sitl_plant.vehicle.runner import VehicleConfig, VirtualPixhawk

QUAD = load_quad_config()
HOME = (47.397742, 8.545594, 488.0)


def make_vehicle(**kw) -> VirtualPixhawk:
    """A vehicle with one "offboard" link; keyword arguments go to VehicleConfig."""
    links = kw.pop("links", ("offboard",))
    key = kw.pop("signing_key", None)
    params = kw.pop("params", None)
    return VirtualPixhawk(QUAD, VehicleConfig(**kw), params, links, key, 1000)


class Gcs:
    """In-memory MAVLink client of one vehicle link."""

    def __init__(self, vp: VirtualPixhawk, link: str = "offboard", sysid: int = 245,
                 compid: int = 190, key: bytes | None = None):  # fmt: skip
        self.vp = vp
        self.link = link
        self.mav = M.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.rx = M.MAVLink(None)
        self.rx.robust_parsing = True
        if key is not None:
            from sitl_plant.vehicle.signing import enable_signing

            enable_signing(self.mav, key, 2000, link_id=7)
            enable_signing(self.rx, key, 2000, link_id=8)
        self.received: list = []

    def parse(self, chunks: list[bytes]) -> list:
        out = []
        for b in chunks:
            out.extend(m for m in (self.rx.parse_buffer(b) or []) if not isinstance(
                m, M.MAVLink_bad_data))  # fmt: skip
        self.received.extend(out)
        return out

    def send(self, msg) -> list:
        """Send one message; returns the parsed immediate replies."""
        return self.parse(self.vp.handle_link(self.link, msg.pack(self.mav)))

    def send_raw(self, data: bytes) -> list:
        return self.parse(self.vp.handle_link(self.link, data))

    def poll(self) -> list:
        """Parse what the vehicle queued on this link (telemetry, broadcasts)."""
        return self.parse(self.vp.drain(self.link))

    def command(self, command: int, *params: float, target=(1, 1), as_int: bool = False):
        """COMMAND_LONG (or COMMAND_INT); returns the COMMAND_ACK or None."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        if as_int:
            x, y = int(p[4]), int(p[5])
            msg = self.mav.command_int_encode(
                target[0], target[1], 0, command, 0, 0, p[0], p[1], p[2], p[3], x, y, p[6]
            )
        else:
            msg = self.mav.command_long_encode(target[0], target[1], command, 0, *p)
        acks = [m for m in self.send(msg) if m.get_type() == "COMMAND_ACK"]
        return acks[-1] if acks else None

    def heartbeat(self, mav_type: int = M.MAV_TYPE_ONBOARD_CONTROLLER) -> None:
        self.send(self.mav.heartbeat_encode(mav_type, M.MAV_AUTOPILOT_INVALID, 0, 0, 0))

    def setpoint(self, thrust: float, q=(1.0, 0.0, 0.0, 0.0), type_mask: int = 0x07,
                 rates=(0.0, 0.0, 0.0), time_boot_ms: int = 0, target=(1, 1)) -> list:  # fmt: skip
        return self.send(self.mav.set_attitude_target_encode(
            time_boot_ms, target[0], target[1], type_mask, list(q), rates[0], rates[1], rates[2],
            thrust))  # fmt: skip

    def of_type(self, name: str) -> list:
        return [m for m in self.received if m.get_type() == name]


def rest_feed(vp: VirtualPixhawk, t0_us: int, n: int, period_us: int = 4000) -> list[bytes]:
    """Feed ``n`` HIL frames of a level vehicle at rest at the origin; returns replies."""
    enc = codec.HilEncoder()
    gt = codec.GroundTruth((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0),
                           (0.0, 0.0, 0.0), (0.0, 0.0, 9.81))  # fmt: skip
    sample = SensorSample(0.0, (0.0, 0.0, -9.81), (0.0, 0.0, 0.0), (0.21, 0.01, 0.43),
                          955.0, 488.0, 15.0)  # fmt: skip
    out = []
    for k in range(n):
        t = t0_us + k * period_us
        data = enc.hil_state_quaternion(t, gt, *HOME) + enc.hil_sensor(t, sample)
        if k % 25 == 0:
            data = enc.hil_gps(t, GpsSample(t * 1e-6, HOME[0], HOME[1], HOME[2],
                                            (0.0, 0.0, 0.0))) + data  # fmt: skip
        out.extend(vp.handle_hil(data))
    return out


class Flight:
    """D's HIL plant + the vehicle, lockstep as fast as possible, in memory.

    ``on_period(flight)`` hooks run after every physics period (4 ms of sim time).
    """

    def __init__(self, vp: VirtualPixhawk, sensors: str = "ideal", seed: int = 1,
                 max_s: float = 120.0):  # fmt: skip
        self.vp = vp
        self.params = dyn.PlantParams(QUAD.airframe)
        s0 = dyn.initial_state((0.0, 0.0, 0.0), 0.0, params=self.params)
        sens = SensorSuite(profile_by_name(sensors), SensorConfig(), np.random.default_rng(seed))
        self.stop = threading.Event()
        self.hooks: list[Callable[[Flight], None]] = []
        self.until: Callable[[Flight], bool] | None = None
        self.t_end = 0.0
        self.plant = HilPlant(
            self.params, s0, sens, QUAD.airframe.motor, CallbackTransport(vp.handle_hil),
            RunnerConfig(speed=0.0, duration_s=max_s), on_period=self._on_period,
        )  # fmt: skip

    @property
    def t(self) -> float:
        return self.plant.time_usec * 1e-6

    @property
    def truth(self) -> dyn.PlantState:
        return self.plant.state

    def _on_period(self, time_usec: int, state, cmd) -> None:
        for h in list(self.hooks):
            h(self)
        if (self.until is not None and self.until(self)) or self.t >= self.t_end:
            self.stop.set()

    def run_until(self, pred: Callable[[Flight], bool] | None, max_s: float) -> bool:
        """Run at most ``max_s`` more sim seconds or until ``pred``; returns pred's value."""
        self.until = pred
        self.t_end = self.t + max_s
        self.stop.clear()
        self.plant.run(self.stop)
        return bool(pred(self)) if pred is not None else True


def streamer(gcs: Gcs, thrust: Callable[[float], float | None], period_s: float = 0.02):
    """A hook that sends level SET_ATTITUDE_TARGET at 1/period_s while thrust(t) is not None."""
    state = {"next": 0.0}

    def hook(f: Flight) -> None:
        if f.t + 1e-9 >= state["next"]:
            state["next"] = f.t + period_s
            u = thrust(f.t)
            if u is not None:
                gcs.setpoint(u, time_boot_ms=int(f.t * 1000))

    return hook


class Stack:
    """The whole virtual vehicle over real loopback UDP, in threads:
    :func:`sitl_plant.vehicle.runner.run_vehicle` + D's :class:`HilPlant` (UdpClient).

    Ports are free ones; ``offboard_remote`` is where a client must listen
    (``udpin://127.0.0.1:PORT``); ``gcs_remote`` is a second listener for observers.
    """

    def __init__(self, speed: float = 1.0, extra: list[str] | None = None,
                 sensors: str = "ideal", ground_truth: bool = True):  # fmt: skip
        import argparse

        from sitl_plant.hil.transport import UdpClient
        from sitl_plant.vehicle import runner
        from tests.conftest import free_udp_port

        self.hil_port = free_udp_port()
        self.offboard_bind = free_udp_port()
        self.offboard_remote = free_udp_port()
        self.gcs_bind = free_udp_port()
        self.gcs_remote = free_udp_port()
        argv = [
            "--hil-udp", f"127.0.0.1:{self.hil_port}",
            "--offboard-bind", f"127.0.0.1:{self.offboard_bind}",
            "--offboard-remote", f"127.0.0.1:{self.offboard_remote}",
            "--gcs-bind", f"127.0.0.1:{self.gcs_bind}",
            "--gcs-remote", f"127.0.0.1:{self.gcs_remote}",
        ] + (["--ground-truth"] if ground_truth else []) + (extra or [])  # fmt: skip
        p = argparse.ArgumentParser()
        runner.add_arguments(p)
        self.args = p.parse_args(argv)
        self.stop = threading.Event()
        self.status: dict[str, int] = {}
        self._vt = threading.Thread(target=self._vehicle, daemon=True)
        self._vt.start()
        params = dyn.PlantParams(QUAD.airframe)
        s0 = dyn.initial_state((0.0, 0.0, 0.0), 0.0, params=params)
        sens = SensorSuite(profile_by_name(sensors), SensorConfig(), np.random.default_rng(3))
        self.transport = UdpClient(("127.0.0.1", self.hil_port))
        self.plant = HilPlant(params, s0, sens, QUAD.airframe.motor, self.transport,
                              RunnerConfig(speed=speed))  # fmt: skip
        self._pt = threading.Thread(target=self.plant.run, args=(self.stop,), daemon=True)
        self._pt.start()

    def _vehicle(self) -> None:
        from sitl_plant.vehicle import runner

        self.status["vehicle"] = runner.run_vehicle(self.args, self.stop)

    def close(self) -> None:
        self.stop.set()
        self._pt.join(5.0)
        self._vt.join(5.0)
        self.transport.close()
