"""Beyond-the-thesis benchmarks: robustness sweep, ablation, comparison, update timing.

    python benchmarks/sweep.py sweep [--ray ADDRESS] [--workers N] [--quick]
    python benchmarks/sweep.py ablation
    python benchmarks/sweep.py compare
    python benchmarks/sweep.py timing

``sweep`` flies every controller over the grid of docs/beyond-thesis.md (mass 0.8-1.3,
inertia 0.8-1.25, +x wind 0-3 N, motor T_m 0.05-0.1 s) on the full ``step`` scenario,
reports progress on stderr, writes docs/figures/sweep.{md,csv,png} and prints the
throughput in runs/s. ``ablation`` prints the smc-nn-plus ablation table, ``compare``
the five controllers on every robustness scenario (plus the gust-recovery table) and
``timing`` the median controller update time. Every figure in docs/beyond-thesis.md
comes from one of these.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from sitl_plant import sweep as sw  # noqa: E402

CONTROLLERS = ("smc", "smc-nn", "pid", "se3", "smc-nn-plus")
SCENARIOS = ("step", "step-mass120", "step-wind", "step-gust")
GRID = {
    "mass": (0.8, 1.0, 1.15, 1.3),
    "inertia": (0.8, 1.0, 1.25),
    "wind_n": (0.0, 1.0, 2.0, 3.0),
    "motor_tc_s": (0.05, 0.076, 0.1),
}
QUICK = {"mass": (0.8, 1.3), "inertia": (1.0,), "wind_n": (0.0, 3.0), "motor_tc_s": (0.1,)}


def _r(v, fmt="{:.2f}"):
    return "-" if v is None else fmt.format(v)


def cmd_sweep(args: argparse.Namespace) -> None:
    g = QUICK if args.quick else GRID
    points = sw.grid(CONTROLLERS, g["mass"], g["inertia"], g["wind_n"], g["motor_tc_s"])
    n = len(points)
    where = f"Ray {args.ray}" if args.ray else f"{args.workers or os.cpu_count()} processes"
    print(f"{n} runs of the full 'step' scenario on {where}", file=sys.stderr)
    t0 = time.perf_counter()

    def progress(done, total, res):
        if done % 10 == 0 or done == total:
            el = time.perf_counter() - t0
            print(f"  {done}/{total} ({done / el:.2f} runs/s, {el:.0f} s)", file=sys.stderr)

    res = sw.run_sweep(points, workers=args.workers, ray_address=args.ray, progress=progress)
    wall = time.perf_counter() - t0
    out = REPO / "docs" / "figures"
    name = "sweep_quick" if args.quick else "sweep"
    table = sw.markdown_table(res)
    (out / f"{name}.md").parent.mkdir(parents=True, exist_ok=True)
    (out / f"{name}.md").write_text(table)
    sw.write_csv(res, out / f"{name}.csv")
    sw.write_heatmap(res, out / f"{name}.png")
    print(table)
    print(f"throughput: {n} runs in {wall:.1f} s = {n / wall:.2f} runs/s ({where}, "
          f"{os.cpu_count()} cores)")  # fmt: skip


def cmd_ablation(args: argparse.Namespace) -> None:
    rows = sw.ablation(SCENARIOS, workers=args.workers)
    print("| variant | scenario | reach x / y / z [s] | overshoot x / y / z [%] | "
          "SSE max [m] | chattering U2 / U3 / U4 [N m/s] |")  # fmt: skip
    print("|---|---|---|---|---:|---|")
    for label, scenario, status, m in rows:
        if m is None or status != "ok":
            print(f"| {label} | {scenario} | {status} | | | |")
            continue
        ax = m.axes
        reach = " / ".join(_r(ax[a].reach_s) for a in "xyz")
        os_ = " / ".join(_r(ax[a].overshoot_pct) for a in "xyz")
        sse = max(ax[a].sse_m for a in "xyz")
        ch = " / ".join(f"{m.chattering[k]:.3f}" for k in ("U2", "U3", "U4"))
        print(f"| {label} | {scenario} | {reach} | {os_} | {sse:.4f} | {ch} |")


def cmd_compare(args: argparse.Namespace) -> None:
    from autopilot.config import load_quad_config
    from sitl_plant.scenario import load_scenario
    from sitl_plant.simulate import simulate

    cfg = load_quad_config()
    gust_rows = []
    for scenario in SCENARIOS:
        sc = load_scenario(scenario)
        print(f"\n**{scenario}** ({sc.description})\n")
        print("| controller | reach x / y / z [s] | overshoot x / y / z [%] | "
              "SSE x / y / z [m] | max tilt [deg] | chattering U2 / U3 / U4 [N m/s] |")  # fmt: skip
        print("|---|---|---|---|---:|---|")
        for name in CONTROLLERS:
            res = simulate(sc, cfg, name)
            m = res.metrics
            if m is None or res.status != "ok":
                print(f"| {name} | {res.status} | | | | |")
                continue
            ax = m.axes
            print(
                f"| {name} | {' / '.join(_r(ax[a].reach_s) for a in 'xyz')} | "
                f"{' / '.join(_r(ax[a].overshoot_pct) for a in 'xyz')} | "
                f"{' / '.join(f'{ax[a].sse_m:.4f}' for a in 'xyz')} | {m.max_tilt_deg:.1f} | "
                f"{' / '.join(f'{m.chattering[k]:.3f}' for k in ('U2', 'U3', 'U4'))} |"
            )
            if sc.world.gusts:
                gust = sc.world.gusts[0]
                rec = sw.gust_recovery(
                    res.log.t_s, res.log.pos_enu_m, res.log.ref_pos_enu_m, gust.start_s
                )
                gust_rows.append((name, rec))
    print("\n**step-gust recovery** (x axis, from the gust's start)\n")
    print("| controller | peak deviation [m] | back in +-0.02 m band after [s] | IAE [m s] |")
    print("|---|---:|---:|---:|")
    for name, rec in gust_rows:
        print(f"| {name} | {rec.peak_m:.3f} | {_r(rec.recover_s)} | {rec.iae_m_s:.4f} |")


def cmd_timing(args: argparse.Namespace) -> None:
    from autopilot.config import load_quad_config
    from autopilot.control.registry import make_controller
    from autopilot.frames import quat_from_euler_zyx
    from autopilot.types import Reference, VehicleState

    cfg = load_quad_config()
    e = (0.05, -0.04, 0.3)
    st = VehicleState(0.0, (0.1, 0.2, 2.0), (0.3, 0.1, 0.5), quat_from_euler_zyx(*e),
                      (0.1, 0.2, 0.05), e)  # fmt: skip
    for name in CONTROLLERS:
        ctrl = make_controller(name, cfg)
        ts = []
        for k in range(30000):
            # a new set-point every 2 s, so the reference plan is evaluated most of the time
            ref = Reference(k * 0.001, (float((k // 2000) % 2), 1.0, 3.0))
            t0 = time.perf_counter_ns()
            ctrl.update(k * 0.001, st, ref)
            ts.append(time.perf_counter_ns() - t0)
        ts.sort()
        print(f"{name:12s} update median {statistics.median(ts) / 1000:6.2f} us, "
              f"p99 {ts[int(0.99 * len(ts))] / 1000:6.2f} us")  # fmt: skip


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("what", choices=("sweep", "ablation", "compare", "timing"))
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--ray", metavar="ADDRESS", default=None)
    p.add_argument("--quick", action="store_true", help="16-point grid (sweep only)")
    args = p.parse_args()
    {"sweep": cmd_sweep, "ablation": cmd_ablation, "compare": cmd_compare,
     "timing": cmd_timing}[args.what](args)  # fmt: skip


if __name__ == "__main__":
    main()
