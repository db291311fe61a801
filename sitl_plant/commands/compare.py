"""``sitl-plant compare SCENARIO``: every registered controller on one scenario, one table.

    sitl-plant compare step          # thesis SMC, SMC-NN, PID (+ se3, smc-nn-plus) + Table 4.3
    sitl-plant compare step-gust --json
    sitl-plant compare step --loop both  # each controller in both loops, side by side

``--loop own`` (default) and ``--loop px4`` as for ``sim``; ``--loop both`` runs every
controller in the thesis loop and in the product loop (columns ``NAME`` and ``NAME/px4``).

Controllers whose module does not import (not written yet) are skipped with a note on
stderr. ``--set`` works as for ``sim``. Exit status: 0 all runs ok, 1 some run diverged,
2 bad arguments or configuration.
"""

from __future__ import annotations

import argparse
import json
import sys

from autopilot import progress
from autopilot.control.registry import controller_names
from autopilot.thesis import TABLE_4_3
from autopilot.yamlio import ConfigError
from sitl_plant.commands.sim import (
    THESIS_SCENARIOS,
    add_common_arguments,
    format_table,
    load_inputs,
    metric_rows,
    result_json,
    run_timed,
    summary_line,
    thesis_rows,
)


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``compare``."""
    p = subparsers.add_parser(
        "compare",
        help="run every registered controller on one scenario and print one table",
        description="Run every registered controller on one scenario and print one table.",
    )
    add_common_arguments(p, loops=("own", "px4", "both"))
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    """Run ``compare``."""
    try:
        config, scenario = load_inputs(args)
    except (ConfigError, FileNotFoundError, ValueError) as exc:
        print(f"sitl-plant compare: {exc}", file=sys.stderr)
        return 2
    results = {}
    loops = ("own", "px4") if args.loop == "both" else (args.loop,)
    runs = [(n, lp) for n in controller_names() for lp in loops]
    pbar = progress.bar(
        len(runs), f"compare {scenario.name}", show=progress.enabled(args.json), unit="run"
    )
    for name, loop in runs:
        key = name if loop == "own" else f"{name}/{loop}"
        pbar.set_postfix_str(key)
        try:
            results[key] = run_timed(scenario, config, name, loop)
        except ImportError as exc:
            progress.write(f"sitl-plant compare: skipping {name!r}: {exc}", pbar)
        except ValueError as exc:  # the scenario cannot be flown (no onset, no home, ...)
            pbar.close()
            print(
                f"sitl-plant compare: cannot fly scenario {scenario.name!r}: {exc}", file=sys.stderr
            )
            return 2
        pbar.update(1)
    pbar.close()
    if not results:
        print("sitl-plant compare: no controller could be built", file=sys.stderr)
        return 2
    if args.plot:
        from sitl_plant.plots import write_thesis_figures

        runs = {k: r for k, (r, _) in results.items()}
        paths = write_thesis_figures(runs, args.plot, main="smc-nn" if "smc-nn" in runs else None)
        print(f"wrote {len(paths)} figures to {args.plot}", file=sys.stderr)
    if args.json:
        print(
            json.dumps(
                {
                    "scenario": scenario.name,
                    "results": [result_json(r, w) for r, w in results.values()],
                }
            )
        )
    else:
        for r, w in results.values():
            print(summary_line(r, w))
        header = ["metric", *results]
        columns = [dict(metric_rows(r)) for r, _ in results.values()]
        thesis = {}
        if scenario.name in THESIS_SCENARIOS and args.loop != "px4":
            thesis = {f"thesis {k.upper()}": thesis_rows(k) for k in TABLE_4_3}
            header += list(thesis)
        labels = [label for label, _ in metric_rows(next(iter(results.values()))[0])]
        rows = []
        for label in labels:
            row = [label] + [c[label] for c in columns]
            row += [t.get(label, "") for t in thesis.values()]
            rows.append(row)
        print(format_table(header, rows))
    return 0 if all(r.status == "ok" for r, _ in results.values()) else 1
