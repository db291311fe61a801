"""``autopilot mission validate|upload|download|clear|import|export``.

* ``validate FILE``: exit 0 valid, 1 invalid (every error listed, ``file:line:col: key: msg``),
  2 unreadable.
* ``upload FILE [--connect URL]``: MISSION_ITEM_INT upload with MAVSDK ``mission_raw``
  (MAV_MISSION_TYPE MISSION, and FENCE / RALLY when the file has polygons / circles / rally
  points), each downloaded again and compared; exit 0 only if the vehicle holds exactly
  them. A local-frame mission is placed at the vehicle's HOME_POSITION; a first waypoint
  beyond the vehicle's MIS_DIST_1WP is refused before anything is sent.
* ``download --out FILE.yaml [--type mission|all]``, ``clear [--type mission|fence|rally|all]``:
  the same link.
* ``import PLAN [--out FILE.yaml]`` / ``export FILE --format qgc [--out FILE.plan]``:
  QGroundControl ``.plan`` JSON <-> our YAML.
"""

from __future__ import annotations

import argparse
import sys

from autopilot.yamlio import ConfigError

DEFAULT_URL = "udpin://127.0.0.1:14540"


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``mission`` and its sub-commands."""
    p = subparsers.add_parser("mission", help="validate, upload, download, convert missions")
    sub = p.add_subparsers(dest="mission_command", required=True)

    v = sub.add_parser("validate", help="validate a mission file (exit 0/1/2)")
    v.add_argument("file")
    v.add_argument("--max-speed", type=float, default=None, help="configured maximum [m/s]")
    v.set_defaults(func=cmd_validate)

    def link(sp: argparse.ArgumentParser) -> None:
        sp.add_argument(
            "--connect",
            default=DEFAULT_URL,
            help="udpin://H:P, tcpout://H:P, serial://DEV:BAUD or the pymavlink forms "
            "(docs/connections.md)",
        )
        sp.add_argument("--timeout", type=float, default=30.0, help="overall timeout [s]")
        sp.add_argument("--system-id", type=int, default=1, help="vehicle system id")

    u = sub.add_parser("upload", help="upload a mission and verify it by downloading")
    u.add_argument("file")
    link(u)
    u.set_defaults(func=cmd_upload)

    d = sub.add_parser("download", help="download the vehicle's mission to YAML")
    d.add_argument("--out", required=True)
    d.add_argument("--frame", choices=("global", "local_enu", "local_ned"), default="global")
    d.add_argument(
        "--type",
        choices=("mission", "all"),
        default="all",
        help="mission only, or all: mission + fence + rally points (frame global) (all)",
    )
    link(d)
    d.set_defaults(func=cmd_download)

    c = sub.add_parser("clear", help="clear the vehicle's mission, fence or rally points")
    c.add_argument(
        "--type",
        choices=("mission", "fence", "rally", "all"),
        default="mission",
        help="what to clear (mission)",
    )
    link(c)
    c.set_defaults(func=cmd_clear)

    i = sub.add_parser("import", help="QGroundControl .plan -> mission YAML")
    i.add_argument("plan")
    i.add_argument("--out", default=None, help="output YAML (default: stdout)")
    i.set_defaults(func=cmd_import)

    e = sub.add_parser("export", help="mission YAML -> QGroundControl .plan")
    e.add_argument("file")
    e.add_argument("--format", choices=("qgc",), default="qgc")
    e.add_argument("--out", default=None, help="output .plan (default: stdout)")
    e.set_defaults(func=cmd_export)


def _print_error(exc: ConfigError) -> int:
    for issue in exc.issues:
        print(issue, file=sys.stderr)
    return 2 if exc.unreadable else 1


def _load(path: str, max_speed: float | None = None):
    """A mission file, or a packaged mission by name (ConfigError if neither)."""
    from autopilot.config import resolve_config_path
    from autopilot.mission.schema import MAX_SPEED_M_S, load_mission

    p = resolve_config_path(path, "mission")
    return load_mission(p, max_speed if max_speed is not None else MAX_SPEED_M_S)


def cmd_validate(args: argparse.Namespace) -> int:
    """Exit 0 valid, 1 invalid, 2 unreadable."""
    try:
        m = _load(args.file, args.max_speed)
    except ConfigError as exc:
        n = len(exc.issues)
        rc = _print_error(exc)
        what = "unreadable" if rc == 2 else f"invalid ({n} error{'s' if n != 1 else ''})"
        print(f"{args.file}: {what}", file=sys.stderr)
        return rc
    print(f"{args.file}: valid ({m.name}: {len(m.items)} items, frame {m.frame})")
    return 0


def cmd_upload(args: argparse.Namespace) -> int:
    from autopilot.mission import transfer

    try:
        m = _load(args.file)
    except ConfigError as exc:
        return _print_error(exc)
    return transfer.run_cli(transfer.cli_upload, args, mission=m)


_TYPES = {"mission": (0,), "fence": (1,), "rally": (2,), "all": (0, 1, 2)}


def cmd_download(args: argparse.Namespace) -> int:
    from autopilot.mission import transfer

    types = _TYPES[args.type] if args.frame == "global" else (0,)
    return transfer.run_cli(
        transfer.download_to_yaml, args, out=args.out, frame=args.frame, types=types
    )


def cmd_clear(args: argparse.Namespace) -> int:
    from autopilot.mission import transfer

    return transfer.run_cli(transfer.clear, args, types=_TYPES[args.type])


def cmd_import(args: argparse.Namespace) -> int:
    from autopilot.mission import qgc

    try:
        text = qgc.plan_file_to_yaml(args.plan)
    except ConfigError as exc:
        return _print_error(exc)
    return _write(args.out, text)


def cmd_export(args: argparse.Namespace) -> int:
    from autopilot.mission import qgc

    try:
        m = _load(args.file)
        text = qgc.mission_to_plan_json(m)
    except ConfigError as exc:
        return _print_error(exc)
    except ValueError as exc:
        print(f"{args.file}: cannot export: {exc}", file=sys.stderr)
        return 1
    return _write(args.out, text)


def _write(out: str | None, text: str) -> int:
    if out is None:
        sys.stdout.write(text)
    else:
        with open(out, "w", encoding="utf-8") as f:
            f.write(text)
        print(f"wrote {out}", file=sys.stderr)
    return 0


def main(args: argparse.Namespace) -> int:
    """Run the selected ``mission`` sub-command."""
    return int(args.func(args))
