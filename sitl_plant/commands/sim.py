"""``sitl-plant sim SCENARIO``: fly one scenario in process and print its metrics.

    sitl-plant sim step                       # SMC-NN on the thesis step, beside Table 4.3
    sitl-plant sim step --loop px4            # the product loop: PX4 v1.14 inner loop
    sitl-plant sim step --controller smc --set smc.x.alpha=0.3
    sitl-plant sim step-wind --json           # exactly one JSON object on stdout
    sitl-plant sim track --plot out/          # PNGs of Figs 4.2-4.16

``--json`` prints exactly one object on stdout::

    {"scenario", "controller", "status", "sim_time_s", "wall_time_s",
     "metrics": {"x"|"y"|"z": {"reach_s", "overshoot_pct", "sse_m", "rms_m"}},
     "max_tilt_deg", "chattering": {"U2", "U3", "U4"}}

plus ``"loop": "px4"`` with ``--loop px4`` (absent: the own loop; the keys stay a subset of
``autopilot fly --json``'s summary) and, with ``--timing``, ``"startup_s"`` and
``"loop_cpu_s"``.

``wall_time_s`` is the closed loop's wall time (its real-time factor is
``sim_time_s / wall_time_s``); ``startup_s`` is the one-off wall time before it, from the
import of this module (imports, loading the numba kernel from its cache); ``loop_cpu_s``
the loop's CPU time (robust to other processes on the cores). Python's own start-up
comes on top; ``benchmarks/bench_sim.py --cli`` times the whole command.

(``null`` for a reach never held, an axis without a step, or a non-finite number;
``status`` is ``ok``, ``diverged`` or ``invalid_command``; definitions in
:mod:`autopilot.metrics`).

``--loop own`` (default, the thesis reproduction) flies the controller's own attitude loop
and allocation; ``--loop px4`` the product loop: the position loop's SET_ATTITUDE_TARGET
(the daemon's conversion) into the PX4 v1.14 inner-loop model the virtual Pixhawk runs
(see :mod:`sitl_plant.simulate`).

``--set key.path=value`` overrides the quad config (``config/quad_thesis.yaml``); a key
starting with ``scenario.`` overrides the scenario file instead
(``--set scenario.world.mass_scale=1.3``). Exit status: 0 ran to the end, 1 diverged or
invalid command, 2 bad arguments or configuration.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from typing import Any

from autopilot import progress
from autopilot.config import QuadConfig, load_quad_config
from autopilot.control.base import Cascade
from autopilot.control.registry import controller_names, make_controller
from autopilot.metrics import AXES, TORQUES
from autopilot.mission.schema import gain_overrides
from autopilot.thesis import TABLE_4_3
from autopilot.yamlio import ConfigError
from sitl_plant.scenario import Scenario, load_scenario
from sitl_plant.simulate import LOOPS, SimResult, simulate, warm_up

#: When this module was imported (early in the ``sitl-plant`` process) [perf_counter s].
T_IMPORTED = time.perf_counter()

#: Scenarios for which Table 4.3 applies.
THESIS_SCENARIOS = ("step",)


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``sim``."""
    p = subparsers.add_parser(
        "sim",
        help="fly one scenario in process and print its metrics",
        description="Fly one scenario in process and print its metrics.",
    )
    add_common_arguments(p)
    p.add_argument(
        "--controller",
        choices=controller_names(),
        default=None,
        help="controller (default: the scenario's)",
    )
    p.set_defaults(func=main)


def add_common_arguments(p: argparse.ArgumentParser, loops: tuple[str, ...] = LOOPS) -> None:
    """SCENARIO, --set, --config, --plot, --json, --loop (shared with ``compare``)."""
    p.add_argument("scenario", help="a name in config/scenarios/ (e.g. step) or a YAML path")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a quad-config key (e.g. smc.x.alpha=0.3); 'scenario.KEY=VALUE' "
        "overrides the scenario file",
    )
    p.add_argument("--config", default=None, help="quad config YAML (default: quad_thesis)")
    p.add_argument("--plot", metavar="DIR", default=None, help="write PNG figures to DIR")
    p.add_argument("--json", action="store_true", help="print one JSON object only")
    p.add_argument(
        "--sensors",
        choices=("ideal", "default", "gazebo"),
        default=None,
        help="sensor profile (default: the scenario's, ideal); not ideal: the controller "
        "sees the virtual Pixhawk's estimator (same as scenario.world.sensors)",
    )
    p.add_argument("--seed", type=int, default=None, help="sensor noise seed")
    p.add_argument("--timing", action="store_true", help="--json: add startup_s and loop_cpu_s")
    p.add_argument(
        "--loop",
        choices=loops,
        default="own",
        help="own: the controller's attitude loop (thesis, default); px4: position loop -> "
        "SET_ATTITUDE_TARGET -> PX4 v1.14 inner-loop model (the product loop)",
    )


def load_inputs(args: argparse.Namespace) -> tuple[QuadConfig, Scenario]:
    """Quad config and scenario with the ``--set`` overrides split between them."""
    quad_sets = [s for s in args.set if not s.startswith("scenario.")]
    scen_sets = [s[len("scenario.") :] for s in args.set if s.startswith("scenario.")]
    if getattr(args, "sensors", None):
        scen_sets.append(f"world.sensors={args.sensors}")
    if getattr(args, "seed", None) is not None:
        scen_sets.append(f"world.seed={args.seed}")
    scenario = load_scenario(args.scenario, scen_sets or None)
    # the mission's own gain overrides first, so that sim and `autopilot fly` agree
    config = load_quad_config(args.config, gain_overrides(scenario.mission) + quad_sets or None)
    return config, scenario


def run_timed(
    scenario: Scenario, config: QuadConfig, controller: str | Cascade, loop: str = "own"
) -> tuple[SimResult, float]:
    """:func:`simulate` plus its wall time [s] (the runner owns the clock).

    With ``loop="px4"`` a controller given by name is built as the daemon builds it.
    Neither the build nor the one-off start-up (:func:`sitl_plant.simulate.warm_up`: the
    numba kernel's load, imports) is timed: the wall time is the loop's.
    """
    warm_up(scenario, config, loop)
    if isinstance(controller, Cascade):
        ctrl: str | Cascade = controller
    elif loop == "own":
        ctrl = make_controller(controller, config)
    else:
        from autopilot.daemon import offboard_quad_config

        ctrl = make_controller(controller, offboard_quad_config(config))
    t0 = time.perf_counter()
    result = simulate(scenario, config, ctrl, loop=loop)
    return result, time.perf_counter() - t0


def _finite(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def result_json(result: SimResult, wall_time_s: float) -> dict[str, Any]:
    """The documented JSON object of one run (non-finite numbers become null)."""
    m = result.metrics
    metrics: dict[str, Any] = {}
    tilt = None
    chat: dict[str, Any] = {}
    if m is not None:
        metrics = {k: {kk: _finite(vv) for kk, vv in m.axes[k].as_dict().items()} for k in AXES}
        tilt = _finite(m.max_tilt_deg)
        chat = {k: _finite(m.chattering[k]) for k in TORQUES}
    return {
        "scenario": result.scenario,
        "controller": result.controller,
        **({"loop": result.loop} if result.loop != "own" else {}),
        "status": result.status,
        "sim_time_s": result.sim_time_s,
        "wall_time_s": wall_time_s,
        "metrics": metrics,
        "max_tilt_deg": tilt,
        "chattering": chat,
    }


def fmt(v: float | None, nd: int = 3) -> str:
    """A number for the table, '-' for None / non-finite."""
    if v is None or not math.isfinite(v):
        return "-"
    return f"{v:.{nd}f}"


def metric_rows(result: SimResult) -> list[tuple[str, str]]:
    """(label, formatted value) rows of one run, in table order."""
    m = result.metrics
    rows: list[tuple[str, str]] = []
    for key, label, nd in (
        ("reach_s", "reach {} [s]", 3),
        ("overshoot_pct", "overshoot {} [%]", 2),
        ("sse_m", "sse {} [m]", 4),
        ("rms_m", "rms {} [m]", 4),
    ):
        for ax in AXES:
            v = None if m is None else getattr(m.axes[ax], key)
            rows.append((label.format(ax), fmt(v, nd)))
    rows.append(("max tilt [deg]", fmt(None if m is None else m.max_tilt_deg, 2)))
    for k in TORQUES:
        rows.append((f"chattering {k} [N m/s]", fmt(None if m is None else m.chattering[k], 3)))
    return rows


def thesis_rows(controller: str) -> dict[str, str]:
    """Table 4.3 values by row label (empty if the thesis has no column for it)."""
    t = TABLE_4_3.get(controller)
    if t is None:
        return {}
    out = {}
    for i, ax in enumerate(AXES):
        out[f"reach {ax} [s]"] = fmt(t["reach_s"][i], 3)
        out[f"overshoot {ax} [%]"] = fmt(t["overshoot_pct"][i], 2)
        out[f"sse {ax} [m]"] = fmt(t["sse_m"][i], 4)
    return out


def format_table(header: list[str], rows: list[list[str]]) -> str:
    """A plain aligned text table (first column left-aligned, the others right-aligned)."""
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]

    def line(cells: list[str]) -> str:
        return "  ".join(
            c.ljust(w) if i == 0 else c.rjust(w)
            for i, (c, w) in enumerate(zip(cells, widths, strict=True))
        )

    return "\n".join([line(header), "  ".join("-" * w for w in widths), *map(line, rows)])


def summary_line(result: SimResult, wall_time_s: float, startup_s: float | None = None) -> str:
    """One line: status, simulated and wall time, real-time factor (and start-up time)."""
    rtf = result.sim_time_s / wall_time_s if wall_time_s > 0 else math.inf
    loop = "" if result.loop == "own" else f" [loop {result.loop}]"
    start = "" if startup_s is None else f"; start-up {startup_s:.2f} s (imports, kernel load)"
    return (
        f"{result.scenario} / {result.controller}{loop}: {result.status} ({result.message}); "
        f"{result.sim_time_s:g} s simulated in {wall_time_s:.2f} s ({rtf:.0f}x real time)"
        f"{start}"
    )


def write_plots(
    scenario: Scenario, config: QuadConfig, main_result: SimResult, out_dir: str
) -> list[str]:
    """Run the companions the figures need (SMC, SMC-NN, PID; SMC-NN with the other
    activation and the other attitude-reference method) and write the PNGs."""
    from sitl_plant.plots import write_thesis_figures

    runs = {main_result.controller: main_result}
    for name in ("smc", "smc-nn", "pid"):
        if name not in runs:
            runs[name] = simulate(scenario, config, name)
    act = {}
    for activation in ("tanh", "sigmoid"):
        if config.nn.activation == activation:
            act[activation] = runs["smc-nn"]
        else:
            nn = dataclasses.replace(config.nn, activation=activation)
            act[activation] = simulate(scenario, dataclasses.replace(config, nn=nn), "smc-nn")
    refs = {}
    for method in ("filtered", "second_order"):
        if config.attitude_reference.method == method:
            refs[method] = runs["smc-nn"]
        else:
            ar = dataclasses.replace(config.attitude_reference, method=method)
            cfg = dataclasses.replace(config, attitude_reference=ar)
            refs[method] = simulate(scenario, cfg, "smc-nn")
    paths = write_thesis_figures(
        runs, out_dir, main=main_result.controller, activation_runs=act, reference_runs=refs
    )
    return [str(p) for p in paths]


def main(args: argparse.Namespace) -> int:
    """Run ``sim``; see the module docstring for the exit status."""
    try:
        config, scenario = load_inputs(args)
    except (ConfigError, FileNotFoundError, ValueError) as exc:
        print(f"sitl-plant sim: {exc}", file=sys.stderr)
        return 2
    controller = args.controller or scenario.controller
    loop = getattr(args, "loop", "own")
    try:
        if loop == "own":
            ctrl = make_controller(controller, config)
        else:
            from autopilot.daemon import offboard_quad_config

            ctrl = make_controller(controller, offboard_quad_config(config))
    except (ImportError, ValueError) as exc:
        print(f"sitl-plant sim: cannot run controller {controller!r}: {exc}", file=sys.stderr)
        return 2
    show = progress.enabled(args.json)
    what = f"sitl-plant sim {scenario.name}: {controller}, {scenario.duration_s:g} s of flight"
    try:
        warm_up(scenario, config, loop)
        startup = time.perf_counter() - T_IMPORTED
        cpu0 = time.process_time()
        with progress.activity(what, show=show):
            result, wall = run_timed(scenario, config, ctrl, loop)
        loop_cpu = time.process_time() - cpu0
    except ValueError as exc:  # e.g. a mission without a step/path onset, or without home
        print(f"sitl-plant sim: cannot fly scenario {scenario.name!r}: {exc}", file=sys.stderr)
        return 2
    if args.plot:
        with progress.activity(f"sitl-plant sim: companion runs and figures -> {args.plot}",
                               show=show):  # fmt: skip
            paths = write_plots(scenario, config, result, args.plot)
        print(f"wrote {len(paths)} figures to {args.plot}", file=sys.stderr)
    if args.json:
        extra = {"startup_s": startup, "loop_cpu_s": loop_cpu} if args.timing else {}
        print(json.dumps({**result_json(result, wall), **extra}))
    else:
        print(summary_line(result, wall, startup))
        thesis = (
            thesis_rows(controller) if scenario.name in THESIS_SCENARIOS and loop == "own" else {}
        )
        header = ["metric", "ours"]
        if thesis:
            header.append(f"Table 4.3 ({controller.upper()})")
        rows = []
        for label, value in metric_rows(result):
            row = [label, value]
            if thesis:
                row.append(thesis.get(label, ""))
            rows.append(row)
        print(format_table(header, rows))
    return 0 if result.status == "ok" else 1
