"""Daemon latency and setpoint jitter at 100 Hz in real time.

A PX4-like vehicle process (tests/test_daemon_fakevehicle.FakeVehicle, in a subprocess so
it does not share the daemon's interpreter) streams ATTITUDE_QUATERNION + LOCAL_POSITION_NED
at 100 Hz in real time; the daemon flies a hover mission with the SMC-NN position loop.

Printed figures:
* latency (daemon side): monotonic time from the drain of the telemetry frame (after
  select wakes) to the SET_ATTITUDE_TARGET leaving the socket, p50/p99;
* end to end (vehicle side): from the vehicle sending frame k to it receiving the
  setpoint that echoes k's time_boot_ms (both loopback hops, the daemon's wake-up,
  compute), timestamped by a receive thread the moment the datagram arrives;
* jitter: |setpoint interval - 10 ms| as the vehicle receives them, p50/p99 (mission phase).

Run: ``python benchmarks/bench_latency.py [--seconds 20]``.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import statistics
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tests"))

MISSION = """
version: 1
name: bench_hover
frame: local_enu
defaults: {climb_speed_m_s: 1.0, land_speed_m_s: 0.5}
geofence: {max_altitude_m: 10.0, radius_m: 20.0}
items:
  - takeoff: {altitude_m: 1.0}
  - hover: {duration_s: %(hover)f}
  - land
"""


def set_fifo(prio: int) -> bool:
    """SCHED_FIFO for this process (what a companion computer would use); False if denied."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
    except (AttributeError, OSError):
        return False
    return True


def vehicle_proc(port: int, seconds: float, q, fifo: int) -> None:
    from test_daemon_fakevehicle import FakeVehicle

    if fifo:
        set_fifo(fifo)
    v = FakeVehicle(port, rate_hz=100.0, synced=True, precise=True).start()
    time.sleep(seconds)
    log = v.stop()
    sent = dict(zip(log.telemetry_ms, log.telemetry_times, strict=True))
    rtt = [t - sent[m.time_boot_ms] for t, m in log.setpoints if m.time_boot_ms in sent]
    q.put(([t for t, _ in log.setpoints], log.telemetry_times, rtt))


def pct(v, p):
    v = sorted(v)
    return v[min(len(v) - 1, int(p * len(v)))]


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=20.0, help="hover duration")
    ap.add_argument(
        "--fifo", type=int, default=0, help="SCHED_FIFO priority for daemon and vehicle (0 = off)"
    )
    ap.add_argument("--no-gc", action="store_true", help="disable the cyclic GC during the flight")
    a = ap.parse_args()
    from conftest import free_udp_port

    from autopilot.config import load_quad_config
    from autopilot.control.registry import make_controller
    from autopilot.daemon import Daemon, DaemonConfig
    from autopilot.link.transport import Transport
    from autopilot.mission import load_mission_text

    quad = load_quad_config()
    mission = load_mission_text(MISSION % {"hover": a.seconds}, "bench.yaml")
    port = free_udp_port()
    q = mp.Queue()
    vp = mp.Process(target=vehicle_proc, args=(port, a.seconds + 12.0, q, a.fifo))
    vp.start()
    cfg = DaemonConfig(url=f"udpin:127.0.0.1:{port}", status_interval_s=1e9)
    link = Transport(cfg.url, 245, 191)
    import io

    d = Daemon(
        cfg,
        quad,
        mission,
        make_controller("smc-nn", quad).position,
        link,
        "smc-nn",
        None,
        io.StringIO(),
    )
    import gc

    if a.fifo:
        print(f"SCHED_FIFO {a.fifo}: {'on' if set_fifo(a.fifo) else 'denied'}")

    if a.no_gc:
        gc.disable()
    res = d.run()
    gc.enable()
    link.close()
    rx_times, tel_times, rtt = q.get(timeout=30)
    vp.join(10)
    lat = [x * 1e3 for x in d.latencies_s]

    def jitter(times):
        iv = [(b - a_) * 1e3 for a_, b in zip(times, times[1:], strict=False)]
        n = len(iv)
        iv = iv[n // 5 : -n // 10]  # mission phase only (skip pre-stream and hand-back)
        return statistics.mean(iv), [abs(x - 10.0) for x in iv]

    print(f"flight: exit {int(res.code)} {res.message}")
    print(f"setpoints computed: {len(lat)}, received by vehicle: {len(rx_times)}")
    print(
        f"latency telemetry->setpoint [ms]: p50 {pct(lat, 0.5):.3f}  "
        f"p99 {pct(lat, 0.99):.3f}  max {max(lat):.3f}"
    )
    n = len(rtt)
    e2e = [x * 1e3 for x in rtt[n // 5 : -n // 10]]
    print(
        f"end to end, frame sent -> its setpoint received, at the vehicle [ms]: "
        f"p50 {pct(e2e, 0.5):.3f}  p99 {pct(e2e, 0.99):.3f}  max {max(e2e):.3f}"
    )
    for name, times in (
        ("vehicle telemetry out (input)", tel_times),
        ("daemon setpoints sent", d.send_times_s),
        ("setpoints at the vehicle", rx_times),
    ):
        mean, jit = jitter(times)
        print(
            f"jitter |interval-10ms| [ms], {name:<30}: mean interval {mean:.3f}  "
            f"p50 {pct(jit, 0.5):.3f}  p99 {pct(jit, 0.99):.3f}  max {max(jit):.3f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
