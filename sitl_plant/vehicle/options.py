"""The virtual Pixhawk's command-line options (``sitl-plant run``) and building a vehicle
from them (:func:`build_vehicle`)."""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

from autopilot.config import load_quad_config
from sitl_plant.vehicle import serial_link
from sitl_plant.vehicle.core import DEFAULT_HOME, VehicleConfig, VirtualPixhawk
from sitl_plant.vehicle.params import ParamStore, default_param_defs


def _host_port(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    if not host:
        host = "127.0.0.1"
    try:
        p = int(port)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}") from None
    if not 0 <= p <= 65535:
        raise argparse.ArgumentTypeError(f"port out of range in {text!r}")
    return host, p


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the virtual Pixhawk's options on ``parser`` (``sitl-plant run``)."""
    g = parser.add_argument_group("virtual Pixhawk")
    g.add_argument("--airframe", type=Path, default=None, help="airframe YAML (default thesis)")
    g.add_argument(
        "--hil-udp", type=_host_port, default=("127.0.0.1", 14560), metavar="HOST:PORT",
        help="HIL UDP port the vehicle binds (PX4 -u 14560); default 127.0.0.1:14560",
    )  # fmt: skip
    g.add_argument(
        "--hil-tcp", type=_host_port, default=None, metavar="HOST:PORT",
        help="connect to a TCP simulator instead (as PX4 connects to 4560)",
    )  # fmt: skip
    g.add_argument(
        "--offboard-bind", type=_host_port, default=("127.0.0.1", 14580), metavar="HOST:PORT",
        help="local address of the offboard link (default 127.0.0.1:14580)",
    )  # fmt: skip
    g.add_argument(
        "--offboard-remote", type=_host_port, default=("127.0.0.1", 14540), metavar="HOST:PORT",
        help="where offboard telemetry goes (default 127.0.0.1:14540)",
    )  # fmt: skip
    serial_link.add_serial_argument(g)  # --offboard-serial PATH[,BAUD]
    g.add_argument(
        "--gcs-bind", type=_host_port, default=("127.0.0.1", 18570), metavar="HOST:PORT",
        help="local address of the GCS link (default 127.0.0.1:18570)",
    )  # fmt: skip
    g.add_argument(
        "--gcs-remote", type=_host_port, default=("127.0.0.1", 14550), metavar="HOST:PORT",
        help="GCS telemetry target (default 127.0.0.1:14550)",
    )  # fmt: skip
    g.add_argument("--no-gcs", action="store_true", help="do not open the GCS link")
    g.add_argument("--system-id", type=int, default=1, help="our MAVLink system id")
    g.add_argument(
        "--offboard-sysid", type=int, default=245,
        help="fly SET_ATTITUDE_TARGET only from this system id (0 = any; default 245)",
    )  # fmt: skip
    g.add_argument(
        "--motor-order", default="thesis_plus", help="motor output order preset (thesis_plus)"
    )
    g.add_argument("--attitude-loop", choices=("px4", "smc"), default="px4")
    g.add_argument(
        "--ground-truth", action="store_true",
        help="use HIL_STATE_QUATERNION instead of the estimator",
    )  # fmt: skip
    g.add_argument(
        "--lockstep-offboard", action="store_true",
        help="hold sim time until the offboard setpoint answering the telemetry arrives",
    )  # fmt: skip
    g.add_argument(
        "--lockstep-deadline-ms", type=float, default=10.0,
        help="sim-time latency of an echoed setpoint [ms] (default 10)",
    )  # fmt: skip
    g.add_argument(
        "--lockstep-wall-timeout", type=float, default=0.5,
        help="wall seconds to wait for an offboard answer before running on (default 0.5)",
    )  # fmt: skip
    g.add_argument("--params-file", type=Path, default=None, help="persist parameters here")
    lat, lon, alt = DEFAULT_HOME
    g.add_argument("--home-lat", type=float, default=lat, help=f"local origin [deg] ({lat})")
    g.add_argument("--home-lon", type=float, default=lon, help=f"local origin [deg] ({lon})")
    g.add_argument("--home-alt", type=float, default=alt, help=f"local origin [m AMSL] ({alt})")
    g.add_argument("--signing-key", type=Path, default=None, help="MAVLink 2 signing key file")


def _home(args: argparse.Namespace) -> tuple[float, float, float]:
    """(lat_deg, lon_deg, alt_m) of ``--home-*`` (the plant's home; checked finite)."""
    lat, lon, alt = home = (
        float(getattr(args, "home_lat", DEFAULT_HOME[0])),
        float(getattr(args, "home_lon", DEFAULT_HOME[1])),
        float(getattr(args, "home_alt", DEFAULT_HOME[2])),
    )
    if not (math.isfinite(lat + lon + alt) and abs(lat) <= 90.0 and abs(lon) <= 180.0):
        raise ValueError(f"--home-lat/--home-lon/--home-alt out of range: {home}")
    return home


def build_vehicle(args: argparse.Namespace) -> VirtualPixhawk:
    """The :class:`VirtualPixhawk` described by parsed ``args`` (no sockets)."""
    from sitl_plant.vehicle.signing import load_key, signing_timestamp

    # the plant's --set overrides (``sitl-plant run`` passes them as ``args.set``)
    quad = load_quad_config(getattr(args, "airframe", None), getattr(args, "set", None) or None)
    params = ParamStore(default_param_defs(quad.airframe.hover_throttle))
    pf = getattr(args, "params_file", None)
    if pf is not None and Path(pf).exists():
        params.load_json(Path(pf).read_text(), str(pf))
    cfg = VehicleConfig(
        system_id=args.system_id,
        offboard_system_id=args.offboard_sysid,
        motor_order=args.motor_order,
        attitude_loop=args.attitude_loop,
        ground_truth=args.ground_truth,
        lockstep_offboard=args.lockstep_offboard,
        lockstep_deadline_ms=args.lockstep_deadline_ms,
        home=_home(args),
    )
    key = load_key(args.signing_key) if getattr(args, "signing_key", None) else None
    links = ("offboard",) if getattr(args, "no_gcs", False) else ("offboard", "gcs")
    return VirtualPixhawk(quad, cfg, params, links, key, signing_timestamp(time.time()))
