"""``sitl-plant proxy``: a seeded UDP fault proxy for a MAVLink link (see sitl_plant/proxy.py).

    # the virtual Pixhawk sends its offboard telemetry to 14541; the daemon listens on 14540
    sitl-plant run --offboard-remote 127.0.0.1:14541 ... &
    sitl-plant proxy --listen 127.0.0.1:14541 --to 127.0.0.1:14540 \\
        --up-loss 0.1 --down-delay-ms 50 --clock vehicle --seed 1 --report proxy.json &
    autopilot fly config/missions/step.yaml --connect udpin:127.0.0.1:14540

Directions are named from the vehicle: down = vehicle -> daemon, up = daemon -> vehicle.
``--both-*`` sets the same fault on both directions. Every SET_ATTITUDE_TARGET on the
uplink is checked (finite, |q| = 1 +- 1e-3, thrust in [0, 1], roll and pitch within
``--tilt-max-deg``). On SIGINT/SIGTERM (or after ``--duration``) it prints the report
(JSON) and writes it to ``--report``. Exit status: 0, 1 if a setpoint failed the check,
2 on bad arguments.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import threading
import time
from pathlib import Path

from sitl_plant.faults import LinkFaults, ProxyFaults

#: (option suffix, LinkFaults field, scale from the option's unit)
_FAULT_OPTIONS = (
    ("loss", "loss", 1.0, "probability a datagram is dropped"),
    ("delay-ms", "delay_s", 1e-3, "one-way delay [ms]"),
    ("jitter-ms", "jitter_s", 1e-3, "extra delay, uniform in [0, J] [ms]; order kept"),
    ("duplicate", "duplicate", 1.0, "probability a datagram is delivered twice"),
    ("reorder", "reorder", 1.0, "probability a datagram is held back (overtaken)"),
    ("reorder-hold-ms", "reorder_hold_s", 1e-3, "how long a reordered datagram is held [ms]"),
    ("garbage-per-s", "garbage_per_s", 1.0, "random datagrams injected per second"),
)


def _host_port(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    try:
        p = int(port)
    except ValueError:
        p = -1
    if not sep or not host or not 0 <= p <= 65535:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT with a port in 0..65535: {text!r}")
    return host, p


def _finite(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"not finite: {text!r}")
    return v


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``proxy``."""
    p = subparsers.add_parser(
        "proxy",
        help="a seeded UDP fault proxy (loss, delay, jitter, duplication, reordering, garbage)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--listen", type=_host_port, required=True, help="HOST:PORT we bind")
    p.add_argument("--to", type=_host_port, required=True, help="HOST:PORT we forward to")
    p.add_argument(
        "--vehicle-side",
        choices=("listen", "to"),
        default="listen",
        help="which side is the vehicle (listen: it sends first to --listen, as "
        "`sitl-plant run --offboard-remote` does; to: PX4's 14580+N waiting to be addressed)",
    )
    p.add_argument(
        "--clock",
        choices=("wall", "vehicle"),
        default="wall",
        help="count delays in wall time or in the vehicle's time_boot_ms (a lockstep "
        "vehicle faster or slower than real time)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the fault streams")
    p.add_argument("--tilt-max-deg", type=_finite, default=12.0, help="setpoint tilt limit")
    p.add_argument("--duration", type=_finite, default=0.0, help="wall s to run (0 = forever)")
    p.add_argument("--report", type=Path, default=None, help="write the JSON report here")
    for prefix in ("up", "down", "both"):
        g = p.add_argument_group(f"{prefix} faults")
        for opt, _, _, help_ in _FAULT_OPTIONS:
            g.add_argument(f"--{prefix}-{opt}", type=_finite, default=None, help=help_)
    p.set_defaults(func=main)


def faults_from_args(args: argparse.Namespace) -> ProxyFaults:
    """The :class:`ProxyFaults` of parsed options (``ValueError`` names a bad one)."""
    sides = {}
    for side in ("up", "down"):
        kw = {}
        for opt, name, scale, _ in _FAULT_OPTIONS:
            dest = opt.replace("-", "_")
            v = getattr(args, f"{side}_{dest}")
            if v is None:
                v = getattr(args, f"both_{dest}")
            if v is not None:
                kw[name] = v * scale
        try:
            sides[side] = LinkFaults(**kw)
        except ValueError as exc:
            raise ValueError(f"--{side}-*: {exc}") from None
    return ProxyFaults(up=sides["up"], down=sides["down"])


def main(args: argparse.Namespace) -> int:
    """Run the proxy until a signal or ``--duration``; returns the exit status."""
    from sitl_plant.proxy import UdpFaultProxy, write_report

    try:
        faults = faults_from_args(args)
    except ValueError as exc:
        print(f"sitl-plant proxy: error: {exc}", file=sys.stderr)
        return 2
    if args.tilt_max_deg <= 0 or args.duration < 0:
        print("sitl-plant proxy: error: --tilt-max-deg must be > 0, --duration >= 0",
              file=sys.stderr)  # fmt: skip
        return 2
    try:
        proxy = UdpFaultProxy(
            args.listen, args.to, faults, args.seed, args.clock, args.vehicle_side,
            args.tilt_max_deg,
        )  # fmt: skip
    except OSError as exc:
        print(f"sitl-plant proxy: error: cannot bind {args.listen}: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    print(
        f"sitl-plant proxy: {proxy.listen[0]}:{proxy.listen[1]} <-> {args.to[0]}:{args.to[1]} "
        f"({faults.describe()}; clock {args.clock}; seed {args.seed})",
        file=sys.stderr,
    )
    proxy.start()
    end = time.monotonic() + args.duration if args.duration > 0 else math.inf
    while not stop.is_set() and time.monotonic() < end:
        if proxy.error is not None:
            break
        stop.wait(0.1)
    proxy.close()
    report = proxy.report()
    if args.report is not None:
        write_report(args.report, report)
    print(json.dumps(report, indent=2))
    if proxy.error is not None:
        return 1
    return 1 if report["setpoints"]["violations"] else 0
