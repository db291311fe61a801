"""``autopilot fly MISSION.yaml``: fly a mission through PX4's offboard interface.

Exit status: see :class:`autopilot.link.offboard.ExitCode` and docs/daemon.md.
With ``--json`` the summary object (as summary.json) is the only thing on stdout.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from autopilot.link.offboard import ExitCode
from autopilot.mission.schema import Mission, gain_overrides


def _number(
    lo: float,
    hi: float,
    what: str,
    lo_open: bool = False,
    hi_open: bool = False,
    allow_inf: bool = False,
):
    """argparse type: a finite float in [lo, hi] (or open ends); one-line error otherwise."""

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number ({what})") from None
        if allow_inf and v == math.inf:
            return v
        ok = (
            math.isfinite(v)
            and (v > lo if lo_open else v >= lo)
            and (v < hi if hi_open else v <= hi)
        )
        if not ok:
            left, right = "(" if lo_open else "[", ")" if hi_open else "]"
            raise argparse.ArgumentTypeError(
                f"{text} is outside {left}{lo:g}, {hi:g}{right} ({what})"
            )
        return v

    return parse


def _integer(lo: int, hi: int, what: str):
    """argparse type: an integer in [lo, hi]; one-line error otherwise."""

    def parse(text: str) -> int:
        try:
            v = int(text, 10)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer ({what})") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"{v} is outside {lo}..{hi} ({what})")
        return v

    return parse


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``fly``."""
    p = sub.add_parser("fly", help="fly a mission offboard (SET_ATTITUDE_TARGET to PX4)")
    p.add_argument("mission", help="mission YAML path, or a packaged mission by name (e.g. step)")
    p.add_argument(
        "--connect",
        default="udpin:127.0.0.1:14540",
        help="udpin:H:P, udpout:H:P, tcp:H:P, DEVICE,BAUD or the MAVSDK forms "
        "(docs/connections.md)",
    )
    p.add_argument(
        "--controller", default=None, help="controller name (default: the mission's, else smc-nn)"
    )
    p.add_argument(
        "--config",
        default=None,
        help="airframe/gains YAML path or packaged name (default quad_thesis)",
    )
    p.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="config override"
    )
    p.add_argument(
        "--rate",
        type=_number(20.0, 1000.0, "setpoint rate in Hz"),
        default=100.0,
        help="setpoint rate [Hz], 20 to 1000 (default 100)",
    )
    p.add_argument(
        "--log", default=None, metavar="DIR", help="write tlog, flight.npz/csv, summary.json"
    )
    p.add_argument(
        "--dry-run", action="store_true", help="validate everything offline, connect to nothing"
    )
    p.add_argument("--json", action="store_true", help="print only the summary JSON on stdout")
    p.add_argument("--signing-key", default=None, metavar="FILE", help="MAVLink 2 signing key file")
    p.add_argument(
        "--sysid",
        type=_integer(1, 255, "MAVLink system id"),
        default=1,
        help="vehicle system id to accept, 1..255 (default 1)",
    )
    p.add_argument(
        "--own-sysid",
        type=_integer(1, 255, "MAVLink system id"),
        default=245,
        help="our system id, 1..255 (default 245)",
    )
    p.add_argument(
        "--hover-thrust",
        type=_number(0.0, 1.0, "hover throttle", lo_open=True, hi_open=True),
        default=None,
        help="hover throttle in (0, 1) (overrides MPC_THR_HOVER)",
    )
    p.add_argument(
        "--ignore-vehicle-hover", action="store_true", help="do not calibrate from MPC_THR_HOVER"
    )
    p.add_argument(
        "--link-loss", choices=("loiter", "land"), default="loiter", help="telemetry-loss action"
    )
    p.add_argument(
        "--body-rates",
        action="store_true",
        help="send roll/pitch body-rate feed-forward (mask 0x04)",
    )
    p.add_argument(
        "--attitude-reference",
        choices=("filtered", "second_order"),
        default="filtered",
        help="attitude-reference shaping in front of PX4 (default filtered: eq. 3.19 angles as is)",
    )
    p.add_argument(
        "--realtime-priority",
        type=_integer(0, 99, "SCHED_FIFO priority"),
        default=0,
        metavar="N",
        help="run under SCHED_FIFO priority N (1-99; needs CAP_SYS_NICE); 0 = normal",
    )
    p.add_argument(
        "--heartbeat-timeout",
        type=_number(0.0, 3600.0, "seconds", lo_open=True),
        default=10.0,
        help="wait for the vehicle's heartbeat [s], (0, 3600] (default 10)",
    )
    p.add_argument(
        "--latency-limit",
        type=_number(0.0, 1e6, "loop latency limit in ms", lo_open=True, allow_inf=True),
        default=None,
        metavar="MS",
        help="loop-latency limit on the vehicle clock [ms] (default: 3/4 of the position "
        "loop's delay margin, 69.5 ms for Table 4.2); 'inf' disables the guard",
    )
    p.set_defaults(func=main)

    def one_line_error(message: str) -> None:  # no usage block: one line, exit 2 (USAGE)
        print(f"autopilot fly: error: {message}", file=sys.stderr)
        raise SystemExit(int(ExitCode.USAGE))

    p.error = one_line_error  # type: ignore[method-assign]


def _controller_name(args: argparse.Namespace, mission: Mission) -> str:
    if args.controller:
        return args.controller
    spec = mission.defaults.controller
    return spec.name if spec is not None else "smc-nn"


def build(args: argparse.Namespace):
    """Load and validate config, mission, controller: (cfg, quad, mission, cascade, name)."""
    from dataclasses import replace

    from autopilot.config import load_quad_config, resolve_config_path
    from autopilot.control.registry import make_controller
    from autopilot.daemon import DaemonConfig, offboard_quad_config
    from autopilot.link.offboard import HandoverConfig
    from autopilot.link.urls import parse_url
    from autopilot.mission import load_mission

    url = parse_url(args.connect).to_pymavlink()  # LinkUrlError (a ValueError): exit 2
    mission = load_mission(resolve_config_path(args.mission, "mission"))
    quad = load_quad_config(args.config, gain_overrides(mission) + list(args.set) or None)
    name = _controller_name(args, mission)
    cascade = make_controller(name, offboard_quad_config(quad, args.attitude_reference))
    cfg = DaemonConfig(
        url=url,
        sysid=args.sysid,
        own_sysid=args.own_sysid,
        rate_hz=args.rate,
        hover_thrust_norm=args.hover_thrust,
        use_vehicle_hover=not args.ignore_vehicle_hover,
        link_loss_mode="AUTO.LAND" if args.link_loss == "land" else "AUTO.LOITER",
        body_rate_feedforward=args.body_rates,
        latency_limit_s=None if args.latency_limit is None else args.latency_limit * 1e-3,
    )
    cfg = replace(
        cfg, handover=replace(HandoverConfig(), heartbeat_timeout_s=args.heartbeat_timeout)
    )
    return cfg, quad, mission, cascade, name


def main(args: argparse.Namespace) -> int:
    """Run ``autopilot fly``; returns the exit status."""
    from autopilot.yamlio import ConfigError

    err = sys.stderr
    try:
        cfg, quad, mission, cascade, name = build(args)
    except (ConfigError, ValueError, OSError) as exc:
        print(f"autopilot fly: {exc}", file=err)
        return int(ExitCode.USAGE)
    if args.dry_run:
        return _dry_run(args, cfg, quad, mission, cascade, name)

    from autopilot.daemon import Daemon
    from autopilot.link.transport import Transport, load_signing_key

    key = None
    if args.signing_key:
        try:
            key = load_signing_key(args.signing_key)
        except (OSError, ValueError) as exc:
            print(f"autopilot fly: signing key: {exc}", file=err)
            return int(ExitCode.USAGE)
    log_dir = Path(args.log) if args.log else None
    tlog = None
    if log_dir is not None:
        try:
            log_dir.mkdir(parents=True, exist_ok=True)
            tlog = log_dir / "flight.tlog"
            open(tlog, "ab").close()  # noqa: SIM115 - writable? (before connecting)
        except OSError as exc:
            print(f"autopilot fly: --log {args.log}: {exc.strerror or exc}", file=err)
            return int(ExitCode.USAGE)
    try:
        link = Transport(cfg.url, cfg.own_sysid, 191, tlog_path=tlog, signing_key=key)
    except (OSError, ValueError) as exc:
        print(f"autopilot fly: cannot open {cfg.url}: {exc}", file=err)
        return int(ExitCode.NO_VEHICLE)
    if args.realtime_priority:
        _set_realtime(args.realtime_priority, err)
    try:
        daemon = Daemon(cfg, quad, mission, cascade.position, link, name, log_dir, err)
        result = daemon.run()
    finally:
        link.close()
    if args.json:
        from autopilot.flightlog import json_clean

        print(json.dumps(json_clean(result.summary)))
    return int(result.code)


def _set_realtime(priority: int, err) -> bool:
    """Ask for SCHED_FIFO (the latency figures in docs/daemon.md); warn if refused."""
    import os

    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(max(1, min(99, priority))))
    except (AttributeError, OSError, ValueError) as exc:
        print(f"autopilot fly: SCHED_FIFO {priority} refused ({exc}); running normally", file=err)
        return False
    print(f"autopilot fly: running under SCHED_FIFO priority {priority}", file=err)
    return True


def _dry_run(args, cfg, quad, mission, cascade, name) -> int:
    """Validate offline: mission timeline, thrust map, one controller step, one setpoint."""
    from autopilot.daemon import mission_end
    from autopilot.link import codec as C
    from autopilot.mission import MissionReference
    from autopilot.thrust import make_thrust_map
    from autopilot.types import VehicleState

    ref = MissionReference(mission)
    t_end, end_mode = mission_end(ref, mission)
    tm = make_thrust_map(quad.airframe, cfg.hover_thrust_norm)
    r0 = ref.sample(0.0)
    st = VehicleState(
        0.0, r0.pos_enu_m, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    )
    cmd = cascade.position.update(0.0, st, r0)
    limits = C.SetpointLimits(
        math.radians(quad.limits.tilt_max_deg), 0.0, quad.airframe.max_thrust_n
    )
    sp, events = C.setpoint_from_command(cmd, tm.thrust_norm, limits, 0, 0.0, tm.hover_thrust_norm)
    plan = {
        "mission": mission.name,
        "controller": name,
        "connect": cfg.url,
        "rate_hz": cfg.rate_hz,
        "mission_duration_s": t_end,
        "hand_back_mode": end_mode,
        "step_onset_s": ref.step_onset_s,
        "hover_thrust_norm": tm.hover_thrust_norm,
        "hover_thrust_source": tm.source,
        "first_setpoint": {
            "q_frd_to_ned": list(sp.q_frd_to_ned),
            "thrust_norm": sp.thrust_norm,
            "type_mask": sp.type_mask,
        },
        "events": events,
    }
    if args.json:
        print(json.dumps(plan))
    else:
        for k, v in plan.items():
            print(f"{k:>20}: {v}", file=sys.stderr)
        print("dry run: OK (nothing was sent)", file=sys.stderr)
    return 0
