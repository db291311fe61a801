"""``sitl-plant sweep``: robustness sweep over mass, inertia, wind and motor lag.

    sitl-plant sweep                                   # every controller, default grid
    sitl-plant sweep --controllers se3,smc-nn-plus --mass 0.8,1.3 --wind 0,3
    sitl-plant sweep --ray auto                        # on a running Ray cluster

Writes ``OUT/sweep.md`` (summary + in-band counts by mass and wind), ``OUT/sweep.csv``
(one row per run) and ``OUT/sweep.png`` (heat-map), prints progress on stderr and the
throughput (runs/s) at the end. Exit status: 0 done, 2 bad arguments or Ray missing.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from autopilot.progress import bar as progress_bar
from autopilot.progress import enabled as progress_enabled
from autopilot.progress import write as progress_write
from sitl_plant import sweep as sw


def _floats(text: str) -> list[float]:
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        msg = f"expected comma-separated numbers, got {text!r}"
        raise argparse.ArgumentTypeError(msg) from None


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``sweep``."""
    p = subparsers.add_parser(
        "sweep",
        help="robustness sweep (mass, inertia, wind, motor lag) for every controller",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("--controllers", default=None, help="comma list (default: all registered)")
    p.add_argument("--scenario", default="step", help="scenario flown at every point")
    p.add_argument("--duration", type=float, default=None, help="override its duration [s]")
    p.add_argument("--mass", type=_floats, default=list(sw.DEFAULT_MASS), help="mass scales")
    p.add_argument("--inertia", type=_floats, default=list(sw.DEFAULT_INERTIA))
    p.add_argument("--wind", type=_floats, default=list(sw.DEFAULT_WIND_N), help="+x force [N]")
    p.add_argument("--motor-tc", type=_floats, default=list(sw.DEFAULT_MOTOR_TC_S), help="T_m [s]")
    p.add_argument("--config", default=None, help="airframe/gains YAML")
    p.add_argument("--workers", type=int, default=None, help="processes (default: every core)")
    p.add_argument("--ray", metavar="ADDRESS", default=None, help="run on Ray ('auto', 'local')")
    p.add_argument("--out", default="docs/figures", help="output directory")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    """Run ``sweep``."""
    try:
        names = args.controllers.split(",") if args.controllers else None
        points = sw.grid(names, args.mass, args.inertia, args.wind, args.motor_tc)
    except ValueError as exc:
        print(f"sitl-plant sweep: {exc}", file=sys.stderr)
        return 2
    n = len(points)
    where = f"Ray ({args.ray})" if args.ray else f"{args.workers or os.cpu_count()} processes"
    print(f"sitl-plant sweep: {n} runs of {args.scenario!r} on {where}", file=sys.stderr)
    t0 = time.perf_counter()
    # on a terminal: a progress bar, each run's line above it; otherwise the lines alone
    pbar = progress_bar(n, "sweep", show=progress_enabled(), unit="run")

    def progress(done: int, total: int, res: sw.SweepResult) -> None:
        q = res.point
        rate = done / max(time.perf_counter() - t0, 1e-9)
        pbar.update(1)
        progress_write(
            f"[{done}/{total}] {q.controller} m={q.mass_scale:g} J={q.inertia_scale:g} "
            f"w={q.wind_n:g}N Tm={q.motor_tc_s:g}s: {res.status}"
            f"{' in band' if res.in_band else ''}  ({rate:.2f} runs/s)",
            pbar,
        )

    try:
        with pbar:
            results = sw.run_sweep(
                points,
                scenario=args.scenario,
                duration_s=args.duration,
                config_path=args.config,
                workers=args.workers,
                ray_address=args.ray,
                progress=progress,
            )
    except RuntimeError as exc:  # Ray missing
        print(f"sitl-plant sweep: {exc}", file=sys.stderr)
        return 2
    wall = time.perf_counter() - t0
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    table = sw.markdown_table(results)
    (out / "sweep.md").write_text(table)
    sw.write_csv(results, out / "sweep.csv")
    sw.write_heatmap(results, out / "sweep.png")
    print(table)
    print(f"{n} runs in {wall:.1f} s: {n / wall:.2f} runs/s ({where})")
    print(f"wrote {out / 'sweep.md'}, {out / 'sweep.csv'}, {out / 'sweep.png'}")
    return 0
