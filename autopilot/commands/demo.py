"""``autopilot demo``: fly the thesis step through the full MAVLink loop, needing nothing else.

1. starts the bundled SITL (plant + virtual Pixhawk) as a subprocess,
   ``sitl-plant run --lockstep-offboard`` on free loopback ports;
2. flies the packaged ``step`` mission (``config/missions/step.yaml``) with the offboard
   daemon (SMC-NN by default);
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

from autopilot.thesis import TABLE_4_3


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


def free_udp_ports(n: int) -> list[int]:
    """``n`` distinct loopback UDP ports that were free a moment ago."""
    socks, ports = [], []
    for _ in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        socks.append(s)
        ports.append(s.getsockname()[1])
    for s in socks:
        s.close()
    return ports


def sitl_command(
    daemon_port: int, hil_port: int, offboard_port: int, realistic: bool, speed: float = 0.0
) -> list[str]:
    """The ``sitl-plant run --lockstep-offboard`` command line the demo starts.

    ``speed`` 0 runs as fast as both sides compute; 1 is real time.
    """
    cmd = [
        sys.executable,
        "-m",
        "sitl_plant.cli",
        "run",
        "--lockstep-offboard",
        "--speed",
        f"{speed:g}",
        "--no-gcs",
        "--hil-udp",
        f"127.0.0.1:{hil_port}",
        "--offboard-bind",
        f"127.0.0.1:{offboard_port}",
        "--offboard-remote",
        f"127.0.0.1:{daemon_port}",
        # face east (NED heading 90 deg), the thesis's psi = 0, as in `sitl-plant sim step`
        "--initial-heading-deg",
        "90",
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


def _sitl_log_tail(path: Path, n: int = 12) -> str:
    try:
        lines = path.read_text(errors="replace").splitlines()
    except OSError:
        return ""
    return "\n".join("    " + ln for ln in lines[-n:])


def main(args: argparse.Namespace) -> int:
    """Run the demo; returns the flight's exit status (2 if the SITL cannot start)."""
    from autopilot.commands.plot import make_plots
    from autopilot.config import load_quad_config, packaged_path
    from autopilot.control.registry import make_controller
    from autopilot.daemon import Daemon, DaemonConfig, offboard_quad_config
    from autopilot.link.offboard import ExitCode
    from autopilot.link.transport import Transport
    from autopilot.link.urls import LinkUrl
    from autopilot.mission import load_mission
    from autopilot.yamlio import ConfigError

    err = sys.stderr
    out_dir = Path(args.log)
    out_dir.mkdir(parents=True, exist_ok=True)
    sensors = (
        "default sensor noise + the vehicle's estimator"
        if args.realistic
        else "ideal sensors, ground truth"
    )
    try:  # everything that can be wrong offline, before anything starts
        mission_path = packaged_path("mission", "step")
        quad = load_quad_config()
        mission = load_mission(mission_path)
        cascade = make_controller(args.controller, offboard_quad_config(quad))
    except (ConfigError, ValueError, OSError) as exc:
        print(f"autopilot demo: {exc}", file=err)
        return int(ExitCode.USAGE)
    daemon_port, hil_port, offboard_port = free_udp_ports(3)
    url = LinkUrl("udpin", host="127.0.0.1", port=daemon_port).to_pymavlink()
    cmd = sitl_command(daemon_port, hil_port, offboard_port, args.realistic)
    print(
        f"[demo] 1/3 starting the bundled SITL (6-DOF plant + virtual Pixhawk, {sensors}):\n"
        f"[demo]     sitl-plant {' '.join(cmd[3:])}",
        file=err,
    )
    sitl_log_path = out_dir / "sitl.log"
    sitl_log = open(sitl_log_path, "w")  # noqa: SIM115
    try:
        proc = subprocess.Popen(
            cmd, stdout=sitl_log, stderr=subprocess.STDOUT, env=dict(os.environ)
        )
    except OSError as exc:
        sitl_log.close()
        print(f"[demo] cannot start the SITL: {exc}", file=err)
        return int(ExitCode.USAGE)
    # the in-process simulation runs meanwhile (another core), as a subprocess
    print(
        f"[demo] 2/3 in-process simulation of the same scenario (sitl-plant sim step "
        f"--controller {args.controller}), in the background",
        file=err,
    )
    sim_result: dict = {}
    sim_thread = threading.Thread(
        target=lambda: sim_result.update(sim=in_process_metrics(args.controller, args.timeout)),
        daemon=True,
    )
    sim_thread.start()
    print(
        f"[demo] 3/3 flying it with the offboard daemon, as `autopilot fly "
        f"{mission_path.stem} --controller {args.controller} --connect {url}`",
        file=err,
    )
    t0 = time.monotonic()
    flying = threading.Event()
    flying.set()

    def watch_sitl() -> None:  # say at once if the SITL dies under the flight
        while flying.is_set():
            if proc.poll() is not None:
                print(
                    f"\n[demo] the SITL exited early (status {proc.returncode}); "
                    f"its log {sitl_log_path}:\n{_sitl_log_tail(sitl_log_path)}",
                    file=err,
                    flush=True,
                )
                return
            time.sleep(0.2)

    def out_of_time() -> None:
        print(f"\n[demo] wall-clock limit ({args.timeout:g} s) reached: stopping", file=err)
        daemon.request_stop()

    watcher = threading.Thread(target=watch_sitl, daemon=True)
    watcher.start()
    try:
        cfg = DaemonConfig(url=url, status_interval_s=1.0)
        link = Transport(cfg.url, cfg.own_sysid, 191, tlog_path=out_dir / "flight.tlog")
        daemon = Daemon(cfg, quad, mission, cascade.position, link, args.controller, out_dir, err)
        watchdog = threading.Timer(args.timeout, out_of_time)
        watchdog.daemon = True
        watchdog.start()
        try:
            result = daemon.run()
        finally:
            watchdog.cancel()
            link.close()
    finally:
        flying.clear()
        _stop(proc)
        sitl_log.close()
    wall = time.monotonic() - t0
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
        "sensors": "realistic" if args.realistic else "ideal",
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
        return int(result.code)
    out = sys.stdout
    print(
        f"\nThesis step: hover, then a (+1, +1, +3) m step; {args.controller}; "
        "reach = time after the step to stay within 0.02 m",
        file=out,
    )
    print(
        f"  MAVLink loop = this flight: SITL + `autopilot fly` over UDP ({sensors})\n"
        "  in-process   = `sitl-plant sim step`: the same controller and gains, no MAVLink\n"
        "  Table 4.3    = the thesis's figures\n",
        file=out,
    )
    print(table, file=out)
    if flight_m is None:
        print(f"(MAVLink loop: no metrics: {result.summary.get('metrics_note')})", file=out)
    if sim_m is None:
        print("(in-process: `sitl-plant sim step --json` failed or timed out)", file=out)
    ok = result.code == ExitCode.OK
    print(
        f"\nflight {'OK' if ok else 'FAILED'}: exit {int(result.code)} ({result.code.name}), "
        f"{result.message}; {wall:.1f} s wall",
        file=out,
    )
    if not ok:
        print(f"  see {out_dir / 'events.txt'} and {sitl_log_path}", file=out)
    print(f"logs in {out_dir}/: flight.tlog, flight.npz/.csv, summary.json, events.txt", file=out)
    if plots:
        print(f"plots in {plots[0].parent}/: {', '.join(p.name for p in plots)}", file=out)
    return int(result.code)
