"""Shared sub-command dispatcher for the ``autopilot`` and ``sitl-plant`` scripts.

Each sub-command module exposes ``add_parser(subparsers)`` that registers a
sub-parser and sets ``func`` to a ``main(args) -> int``.

Every parser (and sub-parser, at any depth) formats its help with
:class:`DefaultsHelpFormatter`: each option shows its default, once.
"""

from __future__ import annotations

import argparse
import copy
import importlib
from collections.abc import Sequence


class DefaultsHelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Descriptions as written (module docstrings keep their lines), and ``(default: X)``
    after every option that has a meaningful default and whose help does not already
    state one.

    Not shown: ``None`` (no value: the help says what happens), ``False`` of a flag and
    empty lists (``--set``): they would only add noise.
    """

    @staticmethod
    def _shows_default(action: argparse.Action) -> bool:
        text = action.help or ""
        if "%(default)" in text or "default" in text.lower():
            return False  # the help already says it
        d = action.default
        if d is None or d is argparse.SUPPRESS or d is False or d == [] or d == ():
            return False
        if isinstance(action, (argparse._StoreTrueAction, argparse._HelpAction)):  # noqa: SLF001
            return False
        return bool(action.option_strings) or action.nargs in (
            argparse.OPTIONAL,
            argparse.ZERO_OR_MORE,
        )

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        if not self._shows_default(action):
            return text
        return f"{text} (default: %(default)s)" if text else "(default: %(default)s)"

    def _format_action(self, action: argparse.Action) -> str:
        if not action.help and self._shows_default(action):  # argparse skips help-less ones
            action = copy.copy(action)
            action.help = "(default: %(default)s)"
        return super()._format_action(action)


def _formatter(given: type | None) -> type:
    """The formatter for a parser: ours, or a class that is both ours and ``given``."""
    base = DefaultsHelpFormatter
    if given is None or issubclass(base, given):
        return base
    if issubclass(given, base):
        return given
    return type(f"Defaults{given.__name__}", (base, given), {})


class ArgumentParser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` whose help shows defaults (sub-parsers inherit the class)."""

    def __init__(self, *args, formatter_class: type | None = None, **kwargs):
        super().__init__(*args, formatter_class=_formatter(formatter_class), **kwargs)


def build_parser(prog: str, description: str, modules: Sequence[str]) -> argparse.ArgumentParser:
    """An argument parser with a sub-command for every module in ``modules``."""
    parser = ArgumentParser(prog=prog, description=description)
    sub = parser.add_subparsers(dest="command", required=True)
    for mod in modules:
        importlib.import_module(mod).add_parser(sub)
    return parser


def run(parser: argparse.ArgumentParser, argv: list[str] | None) -> int:
    """Parse ``argv`` and run the chosen sub-command; returns its exit status."""
    args = parser.parse_args(argv)
    return int(args.func(args) or 0)
