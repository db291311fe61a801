"""The ``autopilot`` console script (offboard side). Sub-commands live in their modules.

Each sub-command module exposes ``add_parser(subparsers)`` that registers itself and
sets ``func`` to a ``main(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib
import sys

#: sub-command modules, in help order
SUBCOMMANDS = (
    "autopilot.commands.fly",
    "autopilot.commands.demo",
    "autopilot.commands.mission",
    "autopilot.commands.plot",
)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every sub-command that imports cleanly."""
    parser = argparse.ArgumentParser(prog="autopilot", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for mod in SUBCOMMANDS:
        try:
            importlib.import_module(mod).add_parser(sub)
        except ModuleNotFoundError as exc:
            if exc.name != mod:
                raise
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the process exit status."""
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
