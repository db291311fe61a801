"""``autopilot demo``: fly the thesis step through the full MAVLink loop, needing nothing else.

1. starts the bundled SITL (plant + virtual Pixhawk) as a subprocess,
   ``sitl-plant run --lockstep-offboard`` on free loopback ports;
2. flies ``config/missions/step.yaml`` with the offboard daemon (SMC-NN by default);
3. runs the in-process simulation of the same scenario (``sitl-plant sim step --json``,
   a subprocess: autopilot never imports sitl_plant);
4. prints the metrics of both beside the thesis's Table 4.3, writes the plots;
5. exits with the flight's exit status (non-zero if the flight failed).
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

#: Thesis Table 4.3 (step to (1, 1, 3) m, tolerance 0.02 m).
TABLE_4_3 = {
    "smc-nn": {
        "reach_s": (4.750, 4.328, 3.240),
        "overshoot_pct": (1.4, 2.1, 0.47),
        "sse_m": (0.002, 0.002, 0.014),
    },
    "smc": {
        "reach_s": (16.070, 23.367, 3.310),
        "overshoot_pct": (0.0, 0.0, 0.47),
        "sse_m": (0.002, 0.008, 0.014),
    },
}


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``demo``."""
    p = sub.add_parser("demo", help="fly the thesis step through the bundled SITL and compare")
    p.add_argument("--controller", default="smc-nn", help="controller (default smc-nn)")
    p.add_argument("--log", default="autopilot-demo", metavar="DIR", help="output directory")
    p.add_argument(
        "--realistic",
        action="store_true",
        help="default sensor noise + the estimator (default: ideal sensors, ground truth)",
    )
    p.add_argument("--timeout", type=float, default=150.0, help="wall-clock limit [s]")
    p.add_argument("--json", action="store_true", help="print only a JSON comparison on stdout")
    p.set_defaults(func=main)


def _free_udp_ports(n: int) -> list[int]:
    socks, ports = [], []
    for _ in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        socks.append(s)
        ports.append(s.getsockname()[1])
    for s in socks:
        s.close()
    return ports


def sitl_command(daemon_port: int, hil_port: int, offboard_port: int, realistic: bool) -> list[str]:
    """The ``sitl-plant run`` command line the demo starts."""
    cmd = [
        sys.executable,
        "-m",
        "sitl_plant.cli",
        "run",
        "--lockstep-offboard",
        "--speed",
        "0",
        "--no-gcs",
        "--hil-udp",
        f"127.0.0.1:{hil_port}",
        "--offboard-bind",
        f"127.0.0.1:{offboard_port}",
        "--offboard-remote",
        f"127.0.0.1:{daemon_port}",
    ]
    if not realistic:
        cmd += ["--sensors", "ideal", "--ground-truth"]
    return cmd


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(5.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5.0)


def in_process_metrics(controller: str, timeout_s: float) -> dict | None:
    """``sitl-plant sim step --json`` (subprocess) -> its JSON object, or None."""
    cmd = [
        sys.executable,
        "-m",
        "sitl_plant.cli",
        "sim",
        "step",
        "--json",
        "--controller",
        controller,
    ]
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, check=False)
    except (OSError, subprocess.TimeoutExpired):
        return None
    if r.returncode != 0:
        return None
    try:
        return json.loads(r.stdout)
    except ValueError:
        return None


def _fmt(v: object, digits: int) -> str:
    if v is None:
        return "   -   "
    if isinstance(v, (int, float)):
        return f"{v:.{digits}f}"
    return str(v)


def comparison_table(flight: dict | None, sim: dict | None, controller: str) -> str:
    """Plain-text table: MAVLink loop | in-process | Table 4.3, per metric and axis."""
    thesis = TABLE_4_3.get(controller)
    rows = [f"{'metric':<16}{'axis':<5}{'MAVLink loop':>14}{'in-process':>12}{'Table 4.3':>11}"]
    for key, label, digits in (
        ("reach_s", "reach [s]", 3),
        ("overshoot_pct", "overshoot [%]", 2),
        ("sse_m", "SSE [m]", 4),
        ("rms_m", "RMS [m]", 3),
    ):
        for i, axis in enumerate("xyz"):
            f = (flight or {}).get(axis, {}).get(key) if flight else None
            s = (sim or {}).get(axis, {}).get(key) if sim else None
            t = thesis[key][i] if thesis and key in thesis else None
            rows.append(
                f"{label:<16}{axis:<5}{_fmt(f, digits):>14}{_fmt(s, digits):>12}"
                f"{_fmt(t, digits):>11}"
            )
    return "\n".join(rows)


def main(args: argparse.Namespace) -> int:
    """Run the demo; returns the flight's exit status (2 if the SITL cannot start)."""
    from autopilot.commands.plot import make_plots
    from autopilot.config import load_quad_config, repo_config_dir
    from autopilot.control.registry import make_controller
    from autopilot.daemon import Daemon, DaemonConfig, offboard_quad_config
    from autopilot.link.offboard import ExitCode
    from autopilot.link.transport import Transport
    from autopilot.mission import load_mission

    err = sys.stderr
    out_dir = Path(args.log)
    out_dir.mkdir(parents=True, exist_ok=True)
    daemon_port, hil_port, offboard_port = _free_udp_ports(3)
    cmd = sitl_command(daemon_port, hil_port, offboard_port, args.realistic)
    print(f"[demo] starting the SITL: {' '.join(cmd[2:])}", file=err)
    sitl_log = open(out_dir / "sitl.log", "w")  # noqa: SIM115
    env = dict(os.environ)
    try:
        proc = subprocess.Popen(cmd, stdout=sitl_log, stderr=subprocess.STDOUT, env=env)
    except OSError as exc:
        print(f"[demo] cannot start the SITL: {exc}", file=err)
        return int(ExitCode.USAGE)
    # the in-process simulation runs meanwhile (another core), as a subprocess
    sim_result: dict = {}
    sim_thread = threading.Thread(
        target=lambda: sim_result.update(sim=in_process_metrics(args.controller, args.timeout)),
        daemon=True,
    )
    sim_thread.start()
    t0 = time.monotonic()
    try:
        quad = load_quad_config()
        mission = load_mission(repo_config_dir() / "missions" / "step.yaml")
        cascade = make_controller(args.controller, offboard_quad_config(quad))
        cfg = DaemonConfig(url=f"udpin:127.0.0.1:{daemon_port}", status_interval_s=1.0)
        link = Transport(cfg.url, cfg.own_sysid, 191, tlog_path=out_dir / "flight.tlog")
        daemon = Daemon(cfg, quad, mission, cascade.position, link, args.controller, out_dir, err)
        watchdog = threading.Timer(args.timeout, daemon.request_stop)
        watchdog.daemon = True
        watchdog.start()
        try:
            result = daemon.run()
        finally:
            watchdog.cancel()
            link.close()
    finally:
        _stop(proc)
        sitl_log.close()
    wall = time.monotonic() - t0
    if proc.returncode not in (0, None, -15, 143) and result.code != ExitCode.OK:
        print(
            f"[demo] the SITL exited with {proc.returncode}; see {out_dir / 'sitl.log'}", file=err
        )
    sim_thread.join(max(1.0, args.timeout - wall))
    sim = sim_result.get("sim")
    flight_m = result.summary.get("metrics")
    sim_m = sim.get("metrics") if sim else None
    table = comparison_table(flight_m, sim_m, args.controller)
    try:
        plots = make_plots(out_dir)
    except (OSError, ValueError, KeyError) as exc:
        plots = []
        print(f"[demo] plots failed: {exc}", file=err)
    comparison = {
        "controller": args.controller,
        "flight_exit_code": int(result.code),
        "flight_message": result.message,
        "wall_time_s": wall,
        "mavlink_loop": flight_m,
        "in_process": sim_m,
        "table_4_3": TABLE_4_3.get(args.controller),
        "plots": [str(p) for p in plots],
        "log_dir": str(out_dir),
    }
    (out_dir / "comparison.json").write_text(json.dumps(comparison, indent=2) + "\n")
    if args.json:
        print(json.dumps(comparison))
    else:
        print(f"\nThesis step (1, 1, 3) m, {args.controller}, tolerance 0.02 m", file=sys.stdout)
        print(table, file=sys.stdout)
        if flight_m is None:
            print(f"(MAVLink-loop metrics: {result.summary.get('metrics_note')})", file=sys.stdout)
        print(
            f"\nflight: exit {int(result.code)} ({result.code.name}) {result.message}; "
            f"{wall:.1f} s wall"
        )
        print(f"logs and plots in {out_dir}/")
    return int(result.code)
