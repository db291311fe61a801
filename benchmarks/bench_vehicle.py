"""Benchmark: the whole virtual vehicle in lockstep with a scripted 100 Hz offboard sender.

Prints sim-seconds per wall-second (target >= 10x real time) for:

* ``memory``: one process. Engineer D's HIL plant (physics 1 kHz, sensors 250 Hz) and the
  virtual Pixhawk exchange the encoded HIL bytes through ``CallbackTransport``; the
  sender decodes every telemetry message of its link (PX4's default onboard rates) and,
  every 10 ms of sim time, answers with SET_ATTITUDE_TARGET echoing the newest
  ``time_boot_ms`` (``--lockstep-offboard``: sim time never runs more than 10 ms ahead of
  the sender's answer).
* ``udp``: ``sitl-plant run --speed 0 --lockstep-offboard`` in its own process and the
  sender in this process on the offboard UDP port, as a real deployment runs. With
  ``--hil-link udp`` (default, PX4-style) plant and vehicle are two threads exchanging
  HIL over loopback UDP; with ``--hil-link memory`` they run in one thread and exchange
  the same encoded HIL bytes in memory (the offboard link is UDP either way).

The sender flies a fixed script: stream, OFFBOARD, ARM, climb to 3 m with an altitude
P-D law on LOCAL_POSITION_NED, hover.

    python benchmarks/bench_vehicle.py                     # both, 30 sim-seconds
    python benchmarks/bench_vehicle.py --mode memory --estimator --duration 60
    python benchmarks/bench_vehicle.py --mode udp --hil-link memory
"""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import threading
import time

import numpy as np
from pymavlink.dialects.v20 import common as M

from autopilot.config import load_quad_config
from sitl_plant import dynamics as dyn
from sitl_plant.hil.runner import HilPlant, RunnerConfig
from sitl_plant.hil.transport import CallbackTransport
from sitl_plant.sensors import SensorConfig, SensorSuite, profile_by_name
from sitl_plant.vehicle.runner import VehicleConfig, VirtualPixhawk

TARGET_X = 10.0


class Sender:
    """Scripted offboard client: decodes telemetry, answers at 100 Hz of sim time."""

    def __init__(self, hover: float):
        self.tx = M.MAVLink(None, srcSystem=245, srcComponent=190)
        self.rx = M.MAVLink(None)
        self.rx.robust_parsing = True
        self.hover = hover
        self.sim_ms = 0
        self.z_ned = 0.0
        self.vz_ned = 0.0
        self.last_answer_ms = -10
        self.armable = False
        self.armed = False
        self.n_rx = 0
        self.n_sp = 0

    def feed(self, data: bytes) -> None:
        for m in self.rx.parse_buffer(data) or []:
            self.n_rx += 1
            t = m.get_type()
            if t == "ATTITUDE":
                self.sim_ms = m.time_boot_ms
            elif t == "LOCAL_POSITION_NED":
                self.z_ned, self.vz_ned = m.z, m.vz
            elif t == "SYS_STATUS":
                self.armable = bool(m.onboard_control_sensors_health & 0x10000000)
            elif t == "HEARTBEAT":
                self.armed = bool(m.base_mode & 128)

    def answers(self) -> list[bytes]:
        """Messages due now: one setpoint per new ATTITUDE frame (100 Hz of sim time)."""
        if self.sim_ms <= self.last_answer_ms:
            return []
        self.last_answer_ms = self.sim_ms
        out = []
        # altitude P-D to 3 m (z, vz NED; thrust around hover)
        u = self.hover + 0.05 * (self.z_ned + 3.0) + 0.08 * self.vz_ned
        u = min(0.9, max(0.1, u))
        sp = self.tx.set_attitude_target_encode(self.sim_ms, 1, 1, 0x07, [1, 0, 0, 0], 0, 0, 0, u)
        out.append(sp.pack(self.tx))
        self.n_sp += 1
        # once streaming and armable: OFFBOARD + ARM (re-tried every 0.5 s until armed)
        if self.n_sp >= 30 and self.armable and not self.armed and self.n_sp % 50 == 0:
            out.append(self.tx.command_long_encode(1, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0).pack(self.tx))
            out.append(self.tx.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(self.tx))
        if self.n_sp % 100 == 0:
            hb = self.tx.heartbeat_encode(18, 8, 0, 0, 0)
            out.append(hb.pack(self.tx))
        return out


def run_memory(duration_s: float, estimator: bool, sensors: str) -> dict:
    quad = load_quad_config()
    vp = VirtualPixhawk(
        quad,
        VehicleConfig(ground_truth=not estimator, lockstep_offboard=True),
        links=("offboard",),
    )
    params = dyn.PlantParams(quad.airframe)
    s0 = dyn.initial_state((0.0, 0.0, 0.0), 0.0, params=params)
    sens = SensorSuite(profile_by_name(sensors), SensorConfig(), np.random.default_rng(0))
    sender = Sender(quad.airframe.hover_throttle)

    def peer(data: bytes) -> list[bytes]:
        """The vehicle's HIL end, with the sender served in between (single thread)."""
        out = vp.handle_hil(data)
        sender.feed(b"".join(vp.drain("offboard")))
        for b in sender.answers():
            sender.feed(b"".join(vp.handle_link("offboard", b)))
        return out + vp.drain("hil")  # replies released by the sender's answer

    plant = HilPlant(params, s0, sens, quad.airframe.motor, CallbackTransport(peer),
                     RunnerConfig(speed=0.0, duration_s=duration_s))  # fmt: skip
    t0 = time.perf_counter()
    plant.run()
    wall = time.perf_counter() - t0
    return {
        "sim_s": duration_s,
        "wall_s": wall,
        "x_realtime": duration_s / wall,
        "alt_m": plant.state.pos_enu_m[2],
        "telemetry_rx": sender.n_rx,
        "setpoints": sender.n_sp,
        "holds": vp.counters().get("lockstep_holds", 0),
        "armed": vp.commander.armed,
        "mode": vp.commander.mode.label,
    }


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run_udp(duration_s: float, estimator: bool, sensors: str, hil_link: str = "udp") -> dict:
    quad = load_quad_config()
    hil, off_bind, off_remote = _free_port(), _free_port(), _free_port()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", off_remote))
    sock.settimeout(0.5)
    cmd = [
        sys.executable, "-m", "sitl_plant.cli", "run", "--speed", "0", "--lockstep-offboard",
        "--hil-udp", f"127.0.0.1:{hil}", "--offboard-bind", f"127.0.0.1:{off_bind}",
        "--offboard-remote", f"127.0.0.1:{off_remote}", "--no-gcs", "--sensors", sensors,
        "--log-level", "WARNING", "--hil-link", hil_link,
    ] + ([] if estimator else ["--ground-truth"])  # fmt: skip
    proc = subprocess.Popen(cmd, env=dict(os.environ, PYTHONUNBUFFERED="1"))
    sender = Sender(quad.airframe.hover_throttle)
    peer = ("127.0.0.1", off_bind)
    try:
        t_first = None
        sim0 = 0
        while True:
            try:
                data = sock.recv(65536)
            except TimeoutError:
                if proc.poll() is not None:
                    raise RuntimeError("sitl-plant run exited") from None
                continue
            sender.feed(data)
            if t_first is None and sender.sim_ms > 0:
                t_first, sim0 = time.perf_counter(), sender.sim_ms
            for b in sender.answers():
                sock.sendto(b, peer)
            if t_first is not None and sender.sim_ms - sim0 >= duration_s * 1000:
                break
        wall = time.perf_counter() - t_first
        sim = (sender.sim_ms - sim0) * 1e-3
    finally:
        proc.terminate()
        proc.wait(10)
        sock.close()
    return {
        "sim_s": sim,
        "wall_s": wall,
        "x_realtime": sim / wall,
        "alt_m": -sender.z_ned,
        "telemetry_rx": sender.n_rx,
        "setpoints": sender.n_sp,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mode", choices=("memory", "udp", "all"), default="all")
    ap.add_argument("--duration", type=float, default=30.0, help="sim seconds")
    ap.add_argument("--estimator", action="store_true", help="honest estimator, not truth")
    ap.add_argument("--sensors", default="default", help="sensor noise profile")
    ap.add_argument(
        "--hil-link",
        choices=("udp", "memory"),
        default="udp",
        help="udp mode: sitl-plant run's HIL link (default udp, PX4-style)",
    )
    args = ap.parse_args()
    modes = ("memory", "udp") if args.mode == "all" else (args.mode,)
    est = "estimator" if args.estimator else "ground truth"
    worst = None
    for mode in modes:
        if mode == "memory":
            r = run_memory(args.duration, args.estimator, args.sensors)
            label = "memory"
        else:
            r = run_udp(args.duration, args.estimator, args.sensors, args.hil_link)
            label = f"udp (--hil-link {args.hil_link})"
        x = r["x_realtime"]
        worst = x if worst is None else min(worst, x)
        print(
            f"{label} {est}: {r['sim_s']:.1f} sim-s in {r['wall_s']:.2f} wall-s = "
            f"{x:.1f}x real time (target >= {TARGET_X:g}x); "
            + ", ".join(
                f"{k}={v if not isinstance(v, float) else round(v, 2)}"
                for k, v in r.items()
                if k not in ("sim_s", "wall_s", "x_realtime")
            )  # fmt: skip
        )
    return 0 if worst is not None and worst >= TARGET_X else 1


if __name__ == "__main__":
    threading.current_thread().name = "bench"
    sys.exit(main())
