"""A CLI that talks: defaults in every --help (once), progress lines only on a terminal."""

from __future__ import annotations

import argparse
import io
import os
import select
import time

from autopilot import progress


def _all_parsers():
    from autopilot.cli import SUBCOMMANDS as AP
    from autopilot.cli_dispatch import build_parser
    from sitl_plant.cli import SUBCOMMANDS as SP

    todo = [build_parser("autopilot", "", AP), build_parser("sitl-plant", "", SP)]
    while todo:
        p = todo.pop()
        yield p
        for a in p._actions:  # noqa: SLF001
            if isinstance(a, argparse._SubParsersAction):  # noqa: SLF001
                todo.extend(a.choices.values())


def _meaningful(a: argparse.Action) -> bool:
    d = a.default
    return (
        bool(a.option_strings)
        and d not in (None, False, [], (), argparse.SUPPRESS)
        and not isinstance(a, (argparse._StoreTrueAction, argparse._HelpAction))  # noqa: SLF001
    )


def test_every_option_with_a_default_shows_it_once():
    seen = 0
    for p in _all_parsers():
        fmt = p._get_formatter()  # noqa: SLF001
        for a in p._actions:  # noqa: SLF001
            if not a.option_strings:
                continue
            text = " ".join(fmt._format_action(a).split()).lower()  # noqa: SLF001
            n = text.count("(default") + text.count(", default ") + text.count("; default ")
            if _meaningful(a):
                assert "default" in text, (p.prog, a.option_strings, text)
                seen += 1
            assert n <= 1, (p.prog, a.option_strings, text)
    assert seen > 50  # every sub-command was visited


def test_help_runs_for_every_sub_command():
    for p in _all_parsers():
        text = p.format_help()
        assert text.startswith("usage:")


# ----------------------------------------------------------------------------- progress
def test_progress_is_quiet_off_a_terminal():
    buf = io.StringIO()
    assert not progress.enabled(stream=buf)
    with progress.bar(3, "work", show=progress.enabled(stream=buf), stream=buf) as b:
        for _ in range(3):
            b.update(1)
    with progress.activity("long call", show=False, stream=buf):
        time.sleep(0.01)
    assert buf.getvalue() == ""


def test_progress_draws_on_a_terminal_and_not_with_json(monkeypatch):
    master, slave = os.openpty()
    try:
        tty = os.fdopen(slave, "w", buffering=1)
        assert progress.enabled(stream=tty)
        assert not progress.enabled(json_mode=True, stream=tty)
        monkeypatch.setenv("AUTOPILOT_NO_PROGRESS", "1")
        assert not progress.enabled(stream=tty)
        monkeypatch.delenv("AUTOPILOT_NO_PROGRESS")
        with progress.activity("simulating step", show=True, stream=tty):
            time.sleep(2.5 * progress.REFRESH_S)
        with progress.bar(2, "compare", show=True, stream=tty) as b:
            b.update(2)
        tty.flush()
        raw = b""
        while select.select([master], [], [], 0.3)[0]:
            raw += os.read(master, 65536)
        out = raw.decode(errors="replace")
        assert "simulating step: 00:0" in out and "compare" in out and "/2 [" in out
        assert "\r" in out  # one line redrawn in place
    finally:
        os.close(master)
        tty.close()


# `sitl-plant sim step --json` keeps stderr empty off a terminal: tests/test_wheel_install.py
