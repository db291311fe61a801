"""Soak: one hour of simulated flight through the MAVLink loop; RSS growth of both sides.

    nice -n 5 python benchmarks/soak.py                    # 3600 s of vehicle time
    python benchmarks/soak.py --sim-s 300 --json out.json  # a short check

The bundled SITL (``sitl-plant run --lockstep-offboard --speed 0``: plant + virtual
Pixhawk, one process) and the daemon (``autopilot fly``, another process) fly a generated
mission over loopback UDP: take off to 2 m, then steps of (+1, 0, +1) m and back, each held
``--hold-s`` seconds, until ``--sim-s`` seconds of mission time, then land. Lockstep makes
it run as fast as both sides compute (a few times real time).

The resident set size (VmRSS, /proc/PID/status) of the daemon and of the vehicle process
is sampled every ``--every-s`` wall seconds, with the vehicle clock (``time_boot_ms`` read
from the vehicle's GCS link). Printed: RSS at the warm-up mark (``--warmup-s`` of vehicle
time), at the end and at its highest, and the growth end - warm-up for each process;
the target is <= 10 MB each. Exit 0 if both are within ``--limit-mb``, 1 otherwise, 2 if
the flight failed.
"""

from __future__ import annotations

import argparse
import json
import select
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def rss_mb(pid: int) -> float | None:
    """Resident set size [MB] of ``pid`` (None once it has gone)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def soak_mission(sim_s: float, hold_s: float) -> str:
    """A mission YAML of about ``sim_s`` seconds: take off, steps up/across and back, land."""
    n = max(2, int((sim_s - 5.0) // hold_s))
    n += n % 2  # end where it started
    lines = [
        "version: 1",
        "name: soak",
        "frame: local_enu",
        "home: {lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 488.0}",
        "defaults: {climb_speed_m_s: 1.0, land_speed_m_s: 0.7, controller: {name: smc-nn}}",
        "geofence: {max_altitude_m: 10.0, radius_m: 20.0}",
        "items:",
        "  - takeoff: {altitude_m: 2.0}",
    ]
    for i in range(n):
        s = 1.0 if i % 2 == 0 else -1.0
        lines.append(f"  - step: {{by: [{s:g}, 0.0, {s:g}], yaw_deg: 0.0, hold_s: {hold_s:g}}}")
    lines.append("  - land")
    return "\n".join(lines) + "\n"


def free_ports(n: int) -> list[int]:
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(n)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


class VehicleClock:
    """The vehicle's time_boot_ms [s], read from its GCS link (parsed every 0.5 s only)."""

    def __init__(self, sock: socket.socket):
        from pymavlink.dialects.v20 import common as mavlink2

        self.sock, self.t_s = sock, 0.0
        self.parser = mavlink2.MAVLink(None)
        self.parser.robust_parsing = True
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self.stop.is_set():
            last = None
            while select.select([self.sock], [], [], 0)[0]:
                try:
                    last, _ = self.sock.recvfrom(65535)
                except OSError:
                    break
            if last is not None:
                for m in self.parser.parse_buffer(last) or []:
                    tb = getattr(m, "time_boot_ms", None)
                    if tb is not None and m.get_srcComponent() == 1:
                        self.t_s = max(self.t_s, tb * 1e-3)
            self.stop.wait(0.5)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim-s", type=float, default=3600.0, help="mission time [s] (3600)")
    ap.add_argument("--hold-s", type=float, default=30.0, help="hold of each step [s]")
    ap.add_argument("--every-s", type=float, default=5.0, help="RSS sampling period, wall [s]")
    ap.add_argument("--warmup-s", type=float, default=120.0, help="vehicle s before the base")
    ap.add_argument("--limit-mb", type=float, default=10.0, help="growth target per process")
    ap.add_argument("--log", action="store_true", help="fly with --log (logs to a temp dir)")
    ap.add_argument("--json", type=Path, default=None, help="write the samples here")
    args = ap.parse_args(argv)

    work = Path(tempfile.mkdtemp(prefix="soak-"))
    mission = work / "soak.yaml"
    mission.write_text(soak_mission(args.sim_s, args.hold_s))
    p_daemon, p_hil, p_off, p_gcs_bind = free_ports(4)
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    sitl_cmd = [
        sys.executable, "-m", "sitl_plant.cli", "run", "--lockstep-offboard", "--speed", "0",
        "--hil-udp", f"127.0.0.1:{p_hil}", "--offboard-bind", f"127.0.0.1:{p_off}",
        "--offboard-remote", f"127.0.0.1:{p_daemon}",
        "--gcs-bind", f"127.0.0.1:{p_gcs_bind}",
        "--gcs-remote", f"127.0.0.1:{gcs.getsockname()[1]}",
        "--initial-heading-deg", "90", "--sensors", "ideal", "--ground-truth",
        "--log-level", "WARNING",
    ]  # fmt: skip
    fly_cmd = [
        sys.executable, "-m", "autopilot.cli", "fly", str(mission),
        "--connect", f"udpin:127.0.0.1:{p_daemon}", "--json",
    ]  # fmt: skip
    if args.log:
        fly_cmd += ["--log", str(work / "log")]
    print(f"soak: {args.sim_s:g} s of mission time; work dir {work}", file=sys.stderr)
    t0 = time.monotonic()
    sitl = subprocess.Popen(
        sitl_cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=open(work / "sitl.log", "w")
    )
    fly = subprocess.Popen(
        fly_cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=open(work / "fly.log", "w"), text=True
    )
    clock = VehicleClock(gcs)
    samples: list[tuple[float, float, float | None, float | None]] = []
    try:
        while fly.poll() is None:
            samples.append((time.monotonic() - t0, clock.t_s, rss_mb(fly.pid), rss_mb(sitl.pid)))
            w, tv, rd, rv = samples[-1]
            if len(samples) % 12 == 1:
                print(
                    f"  wall {w:7.0f} s  vehicle {tv:7.0f} s  daemon {rd or 0:7.1f} MB  "
                    f"vehicle {rv or 0:7.1f} MB",
                    file=sys.stderr,
                    flush=True,
                )
            time.sleep(args.every_s)
        out, _ = fly.communicate()
    finally:
        clock.stop.set()
        for p in (fly, sitl):
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(10)
                except subprocess.TimeoutExpired:
                    p.kill()
    wall = time.monotonic() - t0
    try:
        summary = json.loads(out)
    except json.JSONDecodeError:
        summary = {"status": "no summary", "message": (work / "fly.log").read_text()[-500:]}
    base = next((s for s in samples if s[1] >= args.warmup_s and s[2] and s[3]), None)
    alive = [s for s in samples if s[2] and s[3]]
    if base is None or not alive:
        print(f"soak: too short to measure (flight: {summary.get('message')})", file=sys.stderr)
        return 2
    end = alive[-1]
    growth_d, growth_v = end[2] - base[2], end[3] - base[3]
    peak_d = max(s[2] for s in alive)
    peak_v = max(s[3] for s in alive)
    result = {
        "sim_s": args.sim_s,
        "vehicle_time_end_s": end[1],
        "wall_s": wall,
        "flight": {k: summary.get(k) for k in ("status", "message", "exit_code")},
        "daemon_mb": {"warm": base[2], "end": end[2], "peak": peak_d, "growth": growth_d},
        "vehicle_mb": {"warm": base[3], "end": end[3], "peak": peak_v, "growth": growth_v},
        "warmup_vehicle_s": base[1],
        "samples": samples,
    }
    if args.json is not None:
        args.json.write_text(json.dumps(result, indent=1))
    print(f"flight: {summary.get('status')}: {summary.get('message')}")
    print(f"vehicle time {base[1]:.0f} -> {end[1]:.0f} s in {wall:.0f} s of wall time")
    for name, d in (("daemon", result["daemon_mb"]), ("vehicle", result["vehicle_mb"])):
        print(
            f"{name:8s} RSS {d['warm']:7.1f} MB at warm-up -> {d['end']:7.1f} MB at the end "
            f"(peak {d['peak']:.1f}): growth {d['growth']:+.1f} MB (target <= {args.limit_mb:g})"
        )
    if summary.get("status") != "ok":
        return 2
    return 0 if max(growth_d, growth_v) <= args.limit_mb else 1


if __name__ == "__main__":
    sys.exit(main())
