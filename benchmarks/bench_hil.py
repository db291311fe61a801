"""Benchmark: the plant's lockstep loop against a stand-in autopilot.

Prints sim-seconds per wall-second at 250 Hz HIL_SENSOR / 1 kHz physics (4 substeps),
lockstep, no pacing (``--speed 0``), for:

* ``memory``: in process, the stand-in called synchronously (loop + stand-in cost);
* ``memory-peek``: in process with the header-peek stand-in below (the plant's own cost);
* ``udp``: over UDP loopback, the stand-in in a separate process (as with PX4);
* ``tcp``: over TCP loopback (plant = server on a free port), stand-in in a process;
* ``udp-peek``: UDP, but the stand-in only peeks at the HIL_SENSOR header (the link
  cost of a compiled autopilot such as PX4, instead of a full pymavlink decode of every
  message in Python).

The stand-in is :class:`sitl_plant.hil.codec.ScriptedAutopilot` (answers each
HIL_SENSOR with one HIL_ACTUATOR_CONTROLS, same time_usec, hover throttle, armed), so
the autopilot side costs one MAVLink decode + encode per frame.

    python benchmarks/bench_hil.py                 # all five, 20 sim-seconds each
    python benchmarks/bench_hil.py --transport udp --duration 60 --sensors gazebo
"""

from __future__ import annotations

import argparse
import os
import socket
import struct
import subprocess
import sys
import threading
import time

import numpy as np

from autopilot.config import load_quad_config
from sitl_plant.dynamics import PlantParams, initial_state
from sitl_plant.hil import codec
from sitl_plant.hil.runner import HilPlant, RunnerConfig, run_standin_autopilot
from sitl_plant.hil.transport import (
    CallbackTransport,
    TcpClient,
    TcpServer,
    UdpClient,
    UdpServer,
)
from sitl_plant.sensors import PROFILES, SensorConfig, SensorSuite

TARGET_X = 20.0


def _free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class HeaderPeekStandIn:
    """A stand-in with the cost of a compiled autopilot's link layer: it reads only the
    MAVLink 2 header and time_usec of HIL_SENSOR (no CRC check, no other decoding) and
    answers with one HIL_ACTUATOR_CONTROLS packed by pymavlink. UDP only (datagrams)."""

    def __init__(self, throttle: float, boot_us: int = 50_000) -> None:
        self._enc = codec.HilEncoder(1, 1)
        self._controls = [throttle] * 4
        self._first: int | None = None
        self._boot_us = boot_us

    def greeting(self) -> list[bytes]:
        return []

    def feed(self, data: bytes) -> list[bytes]:
        # walk the MAVLink 2 frames of the datagram (header 10 + payload + CRC 2)
        i, n = 0, len(data)
        while i + 12 <= n and data[i] == 0xFD:
            if (data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16) == 107:
                break
            i += 12 + data[i + 1] + (13 if data[i + 2] & 1 else 0)
        else:
            return []
        t_us = struct.unpack_from("<Q", data, i + 10)[0]
        self._first = t_us if self._first is None else self._first
        if t_us - self._first < self._boot_us:
            return []
        return [self._enc.hil_actuator_controls(t_us, self._controls, True)]


def serve_standin(kind: str, port: int, throttle: float) -> int:
    """Child process: the stand-in autopilot until its parent closes stdin."""
    stop = threading.Event()
    if kind == "udp-peek":
        ap = HeaderPeekStandIn(throttle)
        kind = "udp"
    else:
        ap = codec.ScriptedAutopilot([throttle] * 4, armed=True, stream=(kind == "tcp"))
    if kind == "udp":
        t = UdpServer(("127.0.0.1", port))
    else:
        t = TcpClient(("127.0.0.1", port))
        if not t.connect(10.0):
            return 1
    print("ready", flush=True)
    threading.Thread(target=lambda: (sys.stdin.read(), stop.set()), daemon=True).start()
    return run_standin_autopilot(ap, t, stop)


def bench(kind: str, duration_s: float, sensors: str, kernel: str) -> dict[str, float]:
    quad = load_quad_config()
    af = quad.airframe
    params = PlantParams(af, kernel=kernel)
    state = initial_state((0.0, 0.0, 5.0), hover=True, params=params)
    suite = SensorSuite(PROFILES[sensors], SensorConfig(), np.random.default_rng(0))
    child = None
    if kind == "memory":
        ap = codec.ScriptedAutopilot([af.hover_throttle] * 4, armed=True)
        transport = CallbackTransport(ap.feed)
    elif kind == "memory-peek":
        transport = CallbackTransport(HeaderPeekStandIn(af.hover_throttle).feed)
    elif kind in ("udp", "udp-peek"):
        port = _free_port(socket.SOCK_DGRAM)
        child = _spawn(kind, port, af.hover_throttle)
        transport = UdpClient(("127.0.0.1", port))
    else:
        transport = TcpServer(("127.0.0.1", 0))
        child = _spawn("tcp", transport.local_address[1], af.hover_throttle, wait=False)
    first_wall: list[float] = []

    def mark(t_us, s, cmd):
        if not first_wall and plant.phase == "lockstep":
            first_wall.append(time.perf_counter())

    plant = HilPlant(
        params, state, suite, af.motor, transport,
        RunnerConfig(speed=0.0, duration_s=duration_s), on_period=mark,
    )  # fmt: skip
    try:
        t0, c0 = time.perf_counter(), time.process_time()
        plant.run()
        t1, c1 = time.perf_counter(), time.process_time()
    finally:
        transport.close()
        if child is not None:
            child.stdin.close()
            child.wait(10)
    lock_sim = plant.stats.physics_periods * 0.004
    return {
        "sim_s": plant.time_usec * 1e-6,
        "wall_s": t1 - t0,
        "x_total": plant.time_usec * 1e-6 / (t1 - t0),
        "x_lockstep": lock_sim / (t1 - first_wall[0]) if first_wall else float("nan"),
        "x_cpu": plant.time_usec * 1e-6 / (c1 - c0),
        "frames": plant.stats.sensor_frames,
        "kernel": params.kernel_in_use,
        "drift_m": abs(plant.state.pos_enu_m[2] - 5.0),
    }


def _spawn(kind: str, port: int, throttle: float, wait: bool = True) -> subprocess.Popen:
    child = subprocess.Popen(
        [sys.executable, os.path.abspath(__file__), "--serve-standin", kind, str(port),
         str(throttle)],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    if wait:
        assert child.stdout.readline().strip() == "ready"
    return child


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--transport",
        choices=("memory", "memory-peek", "udp", "tcp", "udp-peek", "all"),
        default="all",
    )
    ap.add_argument("--duration", type=float, default=20.0, help="sim seconds per run")
    ap.add_argument("--sensors", choices=sorted(PROFILES), default="default")
    ap.add_argument("--kernel", choices=("auto", "python", "numba"), default="auto")
    ap.add_argument("--serve-standin", nargs=3, metavar=("KIND", "PORT", "THROTTLE"))
    args = ap.parse_args()
    if args.serve_standin:
        kind, port, thr = args.serve_standin
        return serve_standin(kind, int(port), float(thr))
    kinds = ("memory", "memory-peek", "udp", "tcp", "udp-peek")
    if args.transport != "all":
        kinds = (args.transport,)
    print(f"lockstep, 250 Hz HIL_SENSOR, 1 kHz physics, sensors={args.sensors}, "
          f"{args.duration:g} sim-s per run, {os.cpu_count()} CPUs")  # fmt: skip
    print(f"load average before: {os.getloadavg()[0]:.2f}")
    print(f"{'link':11} {'kernel':7} {'wall s':>8} {'x real time':>12} {'x lockstep':>11} "
          f"{'x plant CPU':>12} {'frames':>7}")  # fmt: skip
    worst = float("inf")
    for kind in kinds:
        r = bench(kind, args.duration, args.sensors, args.kernel)
        worst = min(worst, r["x_total"])
        print(f"{kind:11} {r['kernel']:7} {r['wall_s']:8.2f} {r['x_total']:12.1f} "
              f"{r['x_lockstep']:11.1f} {r['x_cpu']:12.1f} {r['frames']:7d}")  # fmt: skip
    print(f"target >= {TARGET_X:g}x: {'met' if worst >= TARGET_X else 'NOT met'} "
          f"(worst {worst:.1f}x); load average after: {os.getloadavg()[0]:.2f}")  # fmt: skip
    print("x plant CPU = sim seconds per CPU second of the plant process (in 'memory' it")
    print("includes the stand-in); it shows the loop's own cost, independent of other load.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
