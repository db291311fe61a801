"""autopilot: the offboard SMC-NN flight controller for PX4 (fly, demo, mission, plot)."""

from __future__ import annotations

import sys

from autopilot.cli_dispatch import build_parser, run

SUBCOMMANDS = (
    "autopilot.commands.fly",
    "autopilot.commands.demo",
    "autopilot.commands.mission",
    "autopilot.commands.plot",
)


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the process exit status."""
    return run(build_parser("autopilot", __doc__.splitlines()[0], SUBCOMMANDS), argv)


if __name__ == "__main__":
    sys.exit(main())
