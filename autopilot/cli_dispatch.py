"""Shared sub-command dispatcher for the ``autopilot`` and ``sitl-plant`` scripts.

Each sub-command module exposes ``add_parser(subparsers)`` that registers a
sub-parser and sets ``func`` to a ``main(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib
from collections.abc import Sequence


def build_parser(prog: str, description: str, modules: Sequence[str]) -> argparse.ArgumentParser:
    """An argument parser with a sub-command for every module in ``modules``."""
    parser = argparse.ArgumentParser(prog=prog, description=description)
    sub = parser.add_subparsers(dest="command", required=True)
    for mod in modules:
        importlib.import_module(mod).add_parser(sub)
    return parser


def run(parser: argparse.ArgumentParser, argv: list[str] | None) -> int:
    """Parse ``argv`` and run the chosen sub-command; returns its exit status."""
    args = parser.parse_args(argv)
    return int(args.func(args) or 0)
