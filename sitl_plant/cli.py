"""sitl-plant: the bundled simulated world (sim, compare, run, sweep)."""

from __future__ import annotations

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


if __name__ == "__main__":
    sys.exit(main())
