"""sitl-plant: the bundled simulated world (sim, compare, run, sweep)."""

from __future__ import annotations

import logging
import os
import sys

from autopilot.cli_dispatch import build_parser, run

SUBCOMMANDS = (
    "sitl_plant.commands.sim",
    "sitl_plant.commands.compare",
    "sitl_plant.commands.run",
    "sitl_plant.commands.sweep",
    "sitl_plant.commands.proxy",
)


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the process exit status."""
    return run(build_parser("sitl-plant", __doc__.splitlines()[0], SUBCOMMANDS), argv)


def console(argv: list[str] | None = None) -> None:
    """Console-script entry point: :func:`main`, then a prompt process exit.

    ``sitl-plant run`` has stopped its threads, closed its sockets and flushed its logs by
    the time :func:`main` returns; what remains is the interpreter's teardown of the
    compiled plant kernel and of the imported libraries, which took 0.3-5.5 s on a loaded
    machine after a SIGINT. So the process ends right here with ``os._exit`` once the
    standard streams and logging are flushed (issue 11: SIGINT stops it within 2 s).
    """
    rc = main(argv)
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(rc)


if __name__ == "__main__":
    console()
