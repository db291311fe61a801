"""The virtual Pixhawk's options: one frozen :class:`VehicleOptions`, its command-line
form (:func:`add_arguments`, defaults taken from the dataclass) and building a vehicle
from it (:func:`build_vehicle`). ``sitl-plant run`` builds the options from its own
parsed arguments (:meth:`VehicleOptions.from_namespace` and ``dataclasses.replace``);
nothing re-parses a command line."""

from __future__ import annotations

import argparse
import dataclasses
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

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


HostPort = tuple[str, int]


@dataclass(frozen=True, slots=True)
class VehicleOptions:
    """Everything the virtual Pixhawk is started with (one field per option of
    :func:`add_arguments`, same name and default).

    Attributes
    ----------
    airframe : airframe YAML (None: the thesis quad).
    hil_udp, hil_tcp : HIL link: the UDP address the vehicle binds, or the TCP simulator it
        connects to (as PX4's 14560 / 4560).
    offboard_bind, offboard_remote : the offboard UDP link (local, telemetry target).
    offboard_serial : (device, baud) of a serial offboard link instead of UDP, or None.
    gcs_bind, gcs_remote, no_gcs : the GCS UDP link, or none.
    system_id : our MAVLink system id; offboard_sysid: the only id whose setpoints are
        flown (0: any).
    motor_order : motor output order preset; attitude_loop: "px4" or "smc".
    ground_truth : HIL_STATE_QUATERNION instead of the estimator.
    lockstep_offboard, lockstep_deadline_ms, lockstep_wall_timeout : hold sim time for the
        offboard answer (latency [ms] of sim time; wall-clock give-up [s]).
    params_file : JSON file the parameters persist in, or None.
    home_lat, home_lon, home_alt : local origin [deg, deg, m AMSL].
    signing_key : MAVLink 2 signing key file, or None.
    set : airframe overrides ``KEY=VALUE`` (the plant's ``--set``).
    """

    airframe: Path | None = None
    hil_udp: HostPort = ("127.0.0.1", 14560)
    hil_tcp: HostPort | None = None
    offboard_bind: HostPort = ("127.0.0.1", 14580)
    offboard_remote: HostPort = ("127.0.0.1", 14540)
    offboard_serial: tuple[str, int] | None = None
    gcs_bind: HostPort = ("127.0.0.1", 18570)
    gcs_remote: HostPort = ("127.0.0.1", 14550)
    no_gcs: bool = False
    system_id: int = 1
    offboard_sysid: int = 245
    motor_order: str = "thesis_plus"
    attitude_loop: str = "px4"
    ground_truth: bool = False
    lockstep_offboard: bool = False
    lockstep_deadline_ms: float = 10.0
    lockstep_wall_timeout: float = 0.5
    params_file: Path | None = None
    home_lat: float = DEFAULT_HOME[0]
    home_lon: float = DEFAULT_HOME[1]
    home_alt: float = DEFAULT_HOME[2]
    signing_key: Path | None = None
    set: tuple[str, ...] = ()

    @classmethod
    def from_namespace(cls, ns: Any, names: tuple[str, ...] | None = None) -> VehicleOptions:
        """The options in parsed arguments ``ns`` (only ``names`` if given; the rest keep
        their defaults)."""
        fields = {f.name for f in dataclasses.fields(cls)}
        take = fields if names is None else fields & set(names)
        kw = {n: getattr(ns, n) for n in take if hasattr(ns, n)}
        if "set" in kw:
            kw["set"] = tuple(kw["set"] or ())
        return cls(**kw)


def _hp(hp: HostPort) -> str:
    return f"{hp[0]}:{hp[1]}"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the virtual Pixhawk's options on ``parser`` (``sitl-plant run``); the
    defaults are :class:`VehicleOptions`'."""
    d = VehicleOptions()
    g = parser.add_argument_group("virtual Pixhawk")
    g.add_argument("--airframe", type=Path, default=d.airframe, help="airframe YAML (thesis)")
    g.add_argument(
        "--hil-udp", type=_host_port, default=d.hil_udp, metavar="HOST:PORT",
        help=f"HIL UDP port the vehicle binds (PX4 -u 14560); default {_hp(d.hil_udp)}",
    )  # fmt: skip
    g.add_argument(
        "--hil-tcp", type=_host_port, default=d.hil_tcp, metavar="HOST:PORT",
        help="connect to a TCP simulator instead (as PX4 connects to 4560)",
    )  # fmt: skip
    g.add_argument(
        "--offboard-bind", type=_host_port, default=d.offboard_bind, metavar="HOST:PORT",
        help=f"local address of the offboard link (default {_hp(d.offboard_bind)})",
    )  # fmt: skip
    g.add_argument(
        "--offboard-remote", type=_host_port, default=d.offboard_remote, metavar="HOST:PORT",
        help=f"where offboard telemetry goes (default {_hp(d.offboard_remote)})",
    )  # fmt: skip
    serial_link.add_serial_argument(g)  # --offboard-serial PATH[,BAUD]
    g.add_argument(
        "--gcs-bind", type=_host_port, default=d.gcs_bind, metavar="HOST:PORT",
        help=f"local address of the GCS link (default {_hp(d.gcs_bind)})",
    )  # fmt: skip
    g.add_argument(
        "--gcs-remote", type=_host_port, default=d.gcs_remote, metavar="HOST:PORT",
        help=f"GCS telemetry target (default {_hp(d.gcs_remote)})",
    )  # fmt: skip
    g.add_argument("--no-gcs", action="store_true", help="do not open the GCS link")
    g.add_argument("--system-id", type=int, default=d.system_id, help="our MAVLink system id")
    g.add_argument(
        "--offboard-sysid", type=int, default=d.offboard_sysid,
        help="fly SET_ATTITUDE_TARGET only from this system id (0 = any; default "
        f"{d.offboard_sysid})",
    )  # fmt: skip
    g.add_argument(
        "--motor-order", default=d.motor_order,
        help=f"motor output order preset ({d.motor_order})",
    )  # fmt: skip
    g.add_argument("--attitude-loop", choices=("px4", "smc"), default=d.attitude_loop)
    g.add_argument(
        "--ground-truth", action="store_true",
        help="use HIL_STATE_QUATERNION instead of the estimator",
    )  # fmt: skip
    g.add_argument(
        "--lockstep-offboard", action="store_true",
        help="hold sim time until the offboard setpoint answering the telemetry arrives",
    )  # fmt: skip
    g.add_argument(
        "--lockstep-deadline-ms", type=float, default=d.lockstep_deadline_ms,
        help=f"sim-time latency of an echoed setpoint [ms] (default {d.lockstep_deadline_ms:g})",
    )  # fmt: skip
    g.add_argument(
        "--lockstep-wall-timeout", type=float, default=d.lockstep_wall_timeout,
        help="wall seconds to wait for an offboard answer before running on "
        f"(default {d.lockstep_wall_timeout:g})",
    )  # fmt: skip
    g.add_argument("--params-file", type=Path, default=None, help="persist parameters here")
    lat, lon, alt = d.home_lat, d.home_lon, d.home_alt
    g.add_argument("--home-lat", type=float, default=lat, help=f"local origin [deg] ({lat})")
    g.add_argument("--home-lon", type=float, default=lon, help=f"local origin [deg] ({lon})")
    g.add_argument("--home-alt", type=float, default=alt, help=f"local origin [m AMSL] ({alt})")
    g.add_argument("--signing-key", type=Path, default=None, help="MAVLink 2 signing key file")


def _options(args: Any) -> VehicleOptions:
    return args if isinstance(args, VehicleOptions) else VehicleOptions.from_namespace(args)


def _home(args: Any) -> tuple[float, float, float]:
    """(lat_deg, lon_deg, alt_m) of ``--home-*`` (the plant's home; checked finite)."""
    o = _options(args)
    lat, lon, alt = home = (float(o.home_lat), float(o.home_lon), float(o.home_alt))
    if not (math.isfinite(lat + lon + alt) and abs(lat) <= 90.0 and abs(lon) <= 180.0):
        raise ValueError(f"--home-lat/--home-lon/--home-alt out of range: {home}")
    return home


def build_vehicle(args: VehicleOptions | argparse.Namespace) -> VirtualPixhawk:
    """The :class:`VirtualPixhawk` of ``args`` (options, or parsed arguments; no sockets)."""
    from sitl_plant.vehicle.signing import load_key, signing_timestamp

    o = _options(args)
    # the plant's --set overrides (``sitl-plant run`` passes them as ``set``)
    quad = load_quad_config(o.airframe, list(o.set) or None)
    params = ParamStore(default_param_defs(quad.airframe.hover_throttle))
    if o.params_file is not None and Path(o.params_file).exists():
        params.load_json(Path(o.params_file).read_text(), str(o.params_file))
    cfg = VehicleConfig(
        system_id=o.system_id,
        offboard_system_id=o.offboard_sysid,
        motor_order=o.motor_order,
        attitude_loop=o.attitude_loop,
        ground_truth=o.ground_truth,
        lockstep_offboard=o.lockstep_offboard,
        lockstep_deadline_ms=o.lockstep_deadline_ms,
        home=_home(o),
    )
    key = load_key(o.signing_key) if o.signing_key else None
    links = ("offboard",) if o.no_gcs else ("offboard", "gcs")
    return VirtualPixhawk(quad, cfg, params, links, key, signing_timestamp(time.time()))
