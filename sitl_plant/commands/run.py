"""``sitl-plant run``: the plant as a PX4-compatible HIL simulator (+ the virtual Pixhawk).

``--autopilot virtual`` (default) starts our virtual Pixhawk
(:mod:`sitl_plant.vehicle.runner`) in a thread and links it to the plant by the HIL
wire contract over loopback (UDP, or TCP with ``--hil-tcp``); with ``--hil-link memory``
both run in one thread and exchange the same encoded HIL bytes in memory. ``--autopilot external``
runs the plant alone, for a real PX4 SITL / HITL or any autopilot that speaks PX4's
simulator protocol. ``--autopilot px4`` runs the plant with the bundled real PX4 v1.14.3
SITL as its autopilot: it opens the plant's HIL server for a free PX4 instance N (TCP
4560+N, or UDP to 14560+N with ``--hil-udp``), starts ``px4-sitl external -i N`` and stops
it on exit. The contract and the PX4 command lines are in ``docs/hil.md``.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import logging
import math
import sys
import threading
from pathlib import Path

import numpy as np

from autopilot.config import load_quad_config
from autopilot.control.allocation import MOTOR_ORDERS, motor_order
from autopilot.frames import yaw_ned_to_enu
from autopilot.yamlio import ConfigError
from sitl_plant.dynamics import PlantParams, initial_state
from sitl_plant.hil.runner import HilPlant, RunnerConfig
from sitl_plant.hil.transport import TcpServer, UdpClient, parse_host_port
from sitl_plant.sensors import PROFILES, SensorConfig, SensorSuite

LOG = logging.getLogger("sitl_plant.run")

VEHICLE_MODULE = "sitl_plant.vehicle.runner"
DEFAULT_UDP = "127.0.0.1:14560"
DEFAULT_TCP_PORT = 4560
_SC = SensorConfig()  # defaults of the sensor configuration


class _GivenAction(argparse.Action):
    """Store the value and note that the option was given (``args.<dest>_given``)."""

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        setattr(namespace, self.dest, values)
        setattr(namespace, f"{self.dest}_given", True)


def _floats(n: int):
    def parse(text: str) -> tuple[float, ...]:
        try:
            vals = tuple(float(v) for v in text.split(","))
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {n} comma-separated numbers") from None
        if len(vals) != n or not all(math.isfinite(v) for v in vals):
            raise argparse.ArgumentTypeError(f"expected {n} finite comma-separated numbers")
        return vals

    return parse


def add_plant_arguments(p: argparse.ArgumentParser) -> None:
    """The plant's options (shared by ``run`` and anything embedding the plant)."""
    link = p.add_argument_group("HIL link (see docs/hil.md)")
    link.add_argument(
        "--hil-udp",
        metavar="HOST:PORT",
        nargs="?",
        const=DEFAULT_UDP,
        default=DEFAULT_UDP,
        action=_GivenAction,
        help="UDP: send to the autopilot here, take answers on the sending socket "
        f"(default {DEFAULT_UDP}, PX4's 'simulator_mavlink start -u 14560'; with "
        "--autopilot px4: 127.0.0.1:14560+N, UDP instead of TCP)",
    )
    link.add_argument(
        "--hil-udp-bind", metavar="HOST:PORT", default="127.0.0.1:0", help="our UDP address"
    )
    link.add_argument(
        "--hil-tcp",
        metavar="[HOST:]PORT",
        nargs="?",
        const=str(DEFAULT_TCP_PORT),
        default=None,
        help=f"be a TCP server instead (default 127.0.0.1:{DEFAULT_TCP_PORT}; PX4 connects)",
    )
    link.add_argument(
        "--autopilot-sysid",
        type=int,
        default=0,
        help="accept only this MAVLink system id; 0 (default) = learn it from the "
        "autopilot's first HEARTBEAT / HIL_ACTUATOR_CONTROLS and lock to it",
    )
    loop = p.add_argument_group("loop")
    loop.add_argument(
        "--lockstep",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="PX4 lockstep (default) or free-running real time",
    )
    loop.add_argument(
        "--speed", type=float, default=1.0, help="x real time; 0 = as fast as possible (lockstep)"
    )
    loop.add_argument("--sensor-rate-hz", type=float, default=250.0, help="HIL_SENSOR rate")
    loop.add_argument("--physics-dt-ms", type=float, default=1.0, help="physics substep")
    loop.add_argument(
        "--state-rate-hz", type=float, default=50.0, help="HIL_STATE_QUATERNION (0 = off)"
    )
    loop.add_argument("--duration", type=float, default=0.0, help="sim seconds (0 = forever)")
    loop.add_argument(
        "--lockstep-timeout", type=float, default=1.0, help="wall s before re-sending a frame"
    )
    world = p.add_argument_group("vehicle and world")
    world.add_argument("--config", default=None, help="airframe YAML (default quad_thesis.yaml)")
    world.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="override a config key"
    )
    world.add_argument(
        "--motor-order",
        choices=sorted(MOTOR_ORDERS),
        default=None,
        help="output -> rotor mapping (default: thesis_plus for '+', px4_quad_x for 'x')",
    )
    world.add_argument("--mass-scale", type=float, default=1.0, help="true mass / nominal")
    world.add_argument(
        "--initial-pos", type=_floats(3), default=(0.0, 0.0, 0.0), metavar="E,N,U",
        help="initial position [m] ENU around home",
    )  # fmt: skip
    world.add_argument(
        "--initial-heading-deg", type=float, default=0.0, help="initial heading (0 = north, CW)"
    )
    world.add_argument(
        "--hover-start", action="store_true", help="start airborne with rotors at hover speed"
    )
    world.add_argument("--home-lat", type=float, default=_SC.home_lat_deg)
    world.add_argument("--home-lon", type=float, default=_SC.home_lon_deg)
    world.add_argument("--home-alt", type=float, default=_SC.home_alt_m, help="m AMSL")
    world.add_argument("--mag-intensity-gauss", type=float, default=_SC.mag_intensity_gauss)
    world.add_argument("--mag-inclination-deg", type=float, default=_SC.mag_inclination_deg)
    world.add_argument("--mag-declination-deg", type=float, default=_SC.mag_declination_deg)
    sens = p.add_argument_group("sensors")
    sens.add_argument(
        "--sensors", choices=sorted(PROFILES), default="default", help="noise profile"
    )
    sens.add_argument("--seed", type=int, default=0, help="noise seed")
    sens.add_argument("--gps-rate-hz", type=float, default=10.0)
    sens.add_argument("--gps-delay-ms", type=float, default=0.0)


def add_parser(subparsers) -> None:
    """Register ``sitl-plant run``."""
    p = subparsers.add_parser(
        "run",
        help="the plant as a PX4 HIL simulator (with the virtual Pixhawk by default)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--autopilot",
        choices=("virtual", "external", "px4"),
        default="virtual",
        help="virtual: also run our virtual Pixhawk; external: the plant alone; px4: the "
        "plant flown by the bundled real PX4 SITL (started and stopped here)",
    )
    p.add_argument(
        "--hil-link",
        choices=("udp", "memory"),
        default="udp",
        help="virtual Pixhawk only: HIL over loopback UDP/TCP (default, PX4-style, two "
        "threads) or in memory (the same encoded MAVLink bytes, one thread, faster); the "
        "offboard/GCS links are UDP either way (or --offboard-serial)",
    )
    p.add_argument("--log-level", default="INFO", help="DEBUG, INFO, WARNING, ...")
    add_plant_arguments(p)
    _add_px4_arguments(p)
    _add_vehicle_arguments(p)
    p.set_defaults(func=main)


# ----------------------------------------------------------------------------- vehicle glue
def _vehicle_module():
    """The virtual Pixhawk runner, or None if it is not installed."""
    try:
        return importlib.import_module(VEHICLE_MODULE)
    except ModuleNotFoundError as exc:
        if exc.name not in (VEHICLE_MODULE, "sitl_plant.vehicle"):
            raise
        return None


def _vehicle_parser(mod) -> argparse.ArgumentParser:
    vp = argparse.ArgumentParser(prog="virtual Pixhawk", add_help=False)
    mod.add_arguments(vp)
    return vp


#: dests of vehicle options copied into ``run`` (filled by :func:`_add_vehicle_arguments`)
_VEHICLE_DESTS_KEY = "_vehicle_dests"


def _add_vehicle_arguments(p: argparse.ArgumentParser) -> None:
    """Expose the vehicle's own options in ``run`` (those whose names the plant does not
    use already; shared names, e.g. ``--config``, are given the plant's value)."""
    mod = _vehicle_module()
    if mod is None or not hasattr(mod, "add_arguments"):
        return
    vp = _vehicle_parser(mod)
    group = p.add_argument_group("virtual Pixhawk (--autopilot virtual)")
    taken = set(p._option_string_actions)  # noqa: SLF001 - argparse has no public view
    mine = {a.dest for a in p._actions}  # noqa: SLF001
    copied = []
    for action in vp._actions:  # noqa: SLF001
        if not action.option_strings or any(o in taken for o in action.option_strings):
            continue
        if action.dest in mine:
            continue
        group._add_action(action)  # noqa: SLF001
        copied.append(action.dest)
    p.set_defaults(**{_VEHICLE_DESTS_KEY: tuple(copied)})


def vehicle_options(args: argparse.Namespace, mod, motor_order_name: str):
    """The vehicle's options (``mod.VehicleOptions``): its defaults, then the HIL link the
    plant uses (the vehicle binds the UDP address the plant sends to, or connects to the
    plant's TCP server), the plant's motor order, home and airframe, and the vehicle
    options given to ``run``. Built from ``args`` as parsed: nothing is re-parsed."""
    opts = mod.VehicleOptions.from_namespace(args, getattr(args, _VEHICLE_DESTS_KEY, ()))
    if args.hil_tcp is not None:
        hil = {"hil_tcp": parse_host_port(args.hil_tcp)}
    else:
        hil = {"hil_udp": parse_host_port(args.hil_udp)}
    opts = dataclasses.replace(
        opts,
        **hil,
        motor_order=motor_order_name,
        # one home for both sides: the plant owns --home-* (not copied into the group)
        home_lat=args.home_lat,
        home_lon=args.home_lon,
        home_alt=args.home_alt,
        # the plant's --set overrides, which the vehicle applies to its airframe too
        set=tuple(args.set or ()),
    )
    # one airframe for both sides unless the vehicle's is given on its own
    if args.config is not None and opts.airframe is None:
        opts = dataclasses.replace(opts, airframe=Path(args.config))
    return opts


def fly_hint(vns) -> str:
    """The `autopilot fly` command line that flies this vehicle (for the log)."""
    serial = getattr(vns, "offboard_serial", None)
    if serial is not None:
        return (
            f"autopilot fly step --connect DEVICE,{serial[1]}  (DEVICE: the far end of {serial[0]})"
        )
    host, port = getattr(vns, "offboard_remote", ("127.0.0.1", 14540))
    return f"autopilot fly step --connect udpin:{host}:{port}"


def _airframe_and_order(args: argparse.Namespace):
    """(QuadConfig, motor-order name, motor order) from ``run``'s arguments."""
    quad = load_quad_config(args.config, overrides=args.set or None)
    geometry = quad.airframe.geometry
    name = args.motor_order or ("thesis_plus" if geometry == "plus" else "px4_quad_x")
    return quad, name, motor_order(name, geometry)


# ----------------------------------------------------------------------------- main
def build_plant(args: argparse.Namespace, transport) -> HilPlant:
    """A :class:`HilPlant` from ``run``'s arguments (raises ConfigError / ValueError)."""
    quad, order_name, order = _airframe_and_order(args)
    af = quad.airframe
    params = PlantParams(af, mass_scale=args.mass_scale)
    state = initial_state(
        tuple(args.initial_pos),
        yaw_ned_to_enu(math.radians(args.initial_heading_deg)),
        hover=args.hover_start,
        params=params,
    )
    if not args.sensor_rate_hz > 0:
        raise ValueError("--sensor-rate-hz must be > 0")
    period_us = round(1e6 / args.sensor_rate_hz)
    sensor_cfg = SensorConfig(
        home_lat_deg=args.home_lat,
        home_lon_deg=args.home_lon,
        home_alt_m=args.home_alt,
        mag_intensity_gauss=args.mag_intensity_gauss,
        mag_inclination_deg=args.mag_inclination_deg,
        mag_declination_deg=args.mag_declination_deg,
        gps_rate_hz=args.gps_rate_hz,
        gps_delay_s=args.gps_delay_ms * 1e-3,
    )
    sensors = SensorSuite(
        PROFILES[args.sensors], sensor_cfg, np.random.default_rng(args.seed), period_us * 1e-6
    )
    cfg = RunnerConfig(
        sensor_period_us=period_us,
        physics_dt_s=args.physics_dt_ms * 1e-3,
        lockstep=args.lockstep,
        speed=args.speed,
        state_interval_us=round(1e6 / args.state_rate_hz) if args.state_rate_hz > 0 else -1,
        lockstep_timeout_s=args.lockstep_timeout,
        autopilot_system_id=args.autopilot_sysid,
        motor_order=order,
        duration_s=args.duration,
        home=(args.home_lat, args.home_lon, args.home_alt),
    )
    LOG.info(
        "airframe %s (%s), motor order %s, hover throttle %.3f (mass x%g), sensors %s (seed %d)",
        quad.name, af.geometry, order_name, _hover_throttle(params), args.mass_scale,
        args.sensors, args.seed,
    )  # fmt: skip
    return HilPlant(params, state, sensors, af.motor, transport, cfg)


def _hover_throttle(params: PlantParams) -> float:
    """Throttle [0..1] at which the true plant hovers (PX4's MPC_THR_HOVER)."""
    return params.airframe.motor.throttle_from_omega(params.hover_omega_rpm)


def make_transport(args: argparse.Namespace):
    """UdpClient (default) or TcpServer (``--hil-tcp``) from ``run``'s arguments."""
    if args.hil_tcp is not None:
        return TcpServer(parse_host_port(args.hil_tcp))
    return UdpClient(parse_host_port(args.hil_udp), parse_host_port(args.hil_udp_bind))


def main(args: argparse.Namespace) -> int:
    """Run the plant (and the virtual Pixhawk); returns the exit status."""
    logging.basicConfig(
        level=getattr(logging, str(args.log_level).upper(), logging.INFO),
        format="%(asctime)s %(name)s %(levelname)s %(message)s",
    )
    vehicle = None
    if args.autopilot == "virtual":
        vehicle = _vehicle_module()
        if vehicle is None or not hasattr(vehicle, "run_vehicle"):
            print(
                f"error: --autopilot virtual needs {VEHICLE_MODULE}.run_vehicle, which is not "
                "available in this installation; use --autopilot external with a PX4 SITL",
                file=sys.stderr,
            )
            return 2
    if args.autopilot == "px4":
        return _main_px4(args)
    memory = getattr(args, "hil_link", "udp") == "memory"
    if memory:
        if vehicle is None or not hasattr(vehicle, "open_memory_link"):
            print("error: --hil-link memory needs --autopilot virtual", file=sys.stderr)
            return 2
        if args.hil_tcp is not None:
            print("error: --hil-link memory and --hil-tcp exclude each other", file=sys.stderr)
            return 2
        return _main_memory(args, vehicle)
    try:
        transport = make_transport(args)
    except (OSError, ValueError) as exc:
        print(f"error: HIL link: {exc}", file=sys.stderr)
        return 2
    try:
        plant = build_plant(args, transport)
        vns = None
        if vehicle is not None:
            vns = vehicle_options(args, vehicle, _airframe_and_order(args)[1])
    except (ConfigError, ValueError) as exc:
        transport.close()
        print(f"error: {exc}", file=sys.stderr)
        return 2

    stop = threading.Event()
    status = {"vehicle": 0}
    thread = None
    if vehicle is not None:

        def run_vehicle() -> None:
            try:
                status["vehicle"] = int(vehicle.run_vehicle(vns, stop) or 0)
            except Exception:  # the plant must still stop cleanly
                LOG.exception("virtual Pixhawk crashed")
                status["vehicle"] = 1
            finally:
                stop.set()

        thread = threading.Thread(target=run_vehicle, name="virtual-pixhawk", daemon=True)
        thread.start()
        LOG.info("waiting for an offboard autopilot; in another terminal: %s", fly_hint(vns))
    try:
        rc = plant.run(stop)
    except KeyboardInterrupt:
        rc = 0
    finally:
        stop.set()
        transport.close()
        if thread is not None:
            thread.join(5.0)
    return rc or status["vehicle"]


def _main_memory(args: argparse.Namespace, vehicle) -> int:
    """``--hil-link memory``: plant and vehicle in this thread, HIL bytes in memory
    (:class:`sitl_plant.vehicle.runner.MemoryHilLink`), offboard/GCS over UDP."""
    try:
        vns = vehicle_options(args, vehicle, _airframe_and_order(args)[1])
        transport = vehicle.open_memory_link(vns)
    except (ConfigError, ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        plant = build_plant(args, transport)
    except (ConfigError, ValueError) as exc:
        transport.close()
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        return plant.run(threading.Event())
    except KeyboardInterrupt:
        return 0
    finally:
        transport.close()


# ----------------------------------------------------------------------------- real PX4
def _add_px4_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("real PX4 (--autopilot px4; PX4 found via $PX4_SITL_DIR)")
    g.add_argument(
        "--px4-instance", type=int, default=None, metavar="N",
        help="PX4 instance (system id N+1; default: the first free one)",
    )  # fmt: skip
    g.add_argument(
        "--px4-workdir", default=None, metavar="DIR",
        help="PX4's working directory (console.txt, log/*.ulg; default: a temporary one)",
    )  # fmt: skip


class PlantWithPx4:
    """Our plant (in a thread) flown by a real PX4 SITL ``external`` instance.

    Made by :func:`start_plant_with_px4`; :meth:`stop` stops both (idempotent).

    Attributes
    ----------
    plant : HilPlant
    px4 : sitl_plant.px4.Px4Sitl
    transport : TcpServer | UdpClient
    """

    def __init__(self, plant: HilPlant, px4, transport, stop: threading.Event) -> None:
        self.plant = plant
        self.px4 = px4
        self.transport = transport
        self.stop_event = stop
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._run, name="hil-plant", daemon=True)

    def _run(self) -> None:
        try:
            self.plant.run(self.stop_event)
        except BaseException as exc:  # reported by stop(); PX4 must still be stopped
            LOG.exception("plant crashed")
            self.error = exc
        finally:
            self.stop_event.set()

    @property
    def alive(self) -> bool:
        """Both the plant and PX4 are running."""
        return self.thread.is_alive() and self.px4.process.poll() is None

    def links(self) -> str:
        """Where the offboard and GCS links are (human-readable, several lines)."""
        n, ports = self.px4.instance, self.px4.ports
        return (
            f"PX4 v1.14.3 SITL external, instance {n}, MAVLink system id {n + 1}\n"
            f"  offboard / MAVSDK: udpout:127.0.0.1:{ports['offboard_listen']} (send first; "
            f"PX4 also sends to UDP {ports['offboard_send']})\n"
            f"  GCS / QGC:         udpout:127.0.0.1:{ports['gcs_listen']} (send first; "
            f"PX4 also sends to UDP {ports['gcs_send']})\n"
            f"  HIL link:          {self.hil_link()}\n"
            f"  PX4 console:       {self.px4.console_path}\n"
            f"  fly it:            autopilot fly config/missions/step.yaml --connect "
            f"udpout:127.0.0.1:{ports['offboard_listen']} --sysid {n + 1}"
        )

    def hil_link(self) -> str:
        if isinstance(self.transport, TcpServer):
            host, port = self.transport.local_address
            return f"TCP server {host}:{port} (PX4 connects)"
        host, port = self.transport.target
        return f"UDP to {host}:{port} (PX4 binds it)"

    def stop(self, timeout_s: float = 10.0) -> int | None:
        """Stop PX4 first (it must not outlive us), then the plant; PX4's exit status."""
        rc = self.px4.stop(timeout_s)
        self.stop_event.set()
        if self.thread.is_alive() and self.thread is not threading.current_thread():
            self.thread.join(5.0)
        self.transport.close()
        return rc

    def __enter__(self) -> PlantWithPx4:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def start_plant_with_px4(args: argparse.Namespace, *, exclude_instances=()) -> PlantWithPx4:
    """Open the plant's HIL link for a free PX4 instance, start the plant, then PX4.

    The instance is reserved first (``--px4-instance`` or the first free one not in
    ``exclude_instances``) so that the plant's server is listening on 4560+N (or sends to
    14560+N with ``--hil-udp``) before PX4 starts; PX4 is started without waiting for
    "Ready for takeoff!" (``px4.wait_ready()``). ``args.speed`` paces the plant and is
    given to PX4 as ``--speed`` (its timeouts, e.g. COM_OF_LOSS_T, scale with it).

    Raises
    ------
    sitl_plant.px4.Px4Unavailable, OSError, ConfigError, ValueError
    """
    from sitl_plant import px4 as px4mod

    udp = bool(getattr(args, "hil_udp_given", False))
    if args.hil_tcp is not None:
        raise ValueError("--autopilot px4 picks the HIL port from the PX4 instance: drop --hil-tcp")
    if udp and args.hil_udp != DEFAULT_UDP:
        raise ValueError(
            "--autopilot px4 sends to PX4's UDP port 14560+N itself: give --hil-udp without "
            "an address"
        )
    if args.speed == 0:
        raise ValueError("--autopilot px4 needs a pace: --speed > 0 (PX4 runs in real time x F)")
    if args.px4_instance is not None:
        n, lock = px4mod.reserve_instance(only=args.px4_instance)
    else:
        n, lock = px4mod.reserve_instance(exclude=tuple(exclude_instances))
    ports = px4mod.instance_ports(n)
    transport = None
    try:
        if udp:
            bind = parse_host_port(args.hil_udp_bind)
            transport = UdpClient(("127.0.0.1", ports["sim_udp"]), bind)
        else:
            transport = TcpServer(("127.0.0.1", ports["sim_tcp"]))
        plant = build_plant(args, transport)
    except BaseException:
        lock.close()
        if transport is not None:
            transport.close()
        raise
    stop = threading.Event()
    try:
        px4 = px4mod.start_px4(
            "external",
            instance=n,
            lock=lock,
            udp=udp,
            speed=args.speed,
            workdir=Path(args.px4_workdir) if args.px4_workdir else None,
            wait=False,
        )
    except BaseException:  # start_px4 released the instance
        transport.close()
        raise
    both = PlantWithPx4(plant, px4, transport, stop)
    both.thread.start()
    return both


def _main_px4(args: argparse.Namespace) -> int:
    """``--autopilot px4``: plant + real PX4 until Ctrl-C / SIGTERM / --duration / PX4 exit."""
    import signal

    from sitl_plant.px4 import Px4Unavailable

    try:
        both = start_plant_with_px4(args)
    except (Px4Unavailable, ConfigError, ValueError, OSError) as exc:
        print(f"error: --autopilot px4: {exc}", file=sys.stderr)
        return 2

    def on_sigterm(signum, frame):
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, on_sigterm)
    rc = 0
    try:
        print(both.links(), flush=True)
        ready = False
        while both.thread.is_alive():
            if both.px4.process.poll() is not None:
                print(f"error: PX4 exited ({both.px4.process.returncode}); console "
                      f"{both.px4.console_path}", file=sys.stderr)  # fmt: skip
                rc = 1
                break
            if not ready and "Ready for takeoff!" in both.px4.console():
                ready = True
                print(f"PX4 ready for takeoff (plant t={both.plant.time_usec * 1e-6:.1f} s, "
                      f"autopilot system id {both.plant.autopilot_sysid})", flush=True)  # fmt: skip
            both.thread.join(0.2)
        if both.error is not None:
            rc = 1
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, old)
        both.stop()
    return rc
