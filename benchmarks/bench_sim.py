"""Closed-loop real-time factor and controller cost, for every registered controller.

Run: ``python benchmarks/bench_sim.py [--duration 30] [--repeats 3] [--kernel auto]
[--loop own|px4]``, or ``python benchmarks/bench_sim.py --cli [--loop px4] [--repeats 3]``
for what users run; ``--startup`` prints the CPU time of each start-up stage.

``--cli`` times the command itself, ``sitl-plant sim SCENARIO --loop LOOP --json --timing`` in a
fresh process, end to end (wall and CPU time of the child, Python start-up included), and
splits it with the command's own JSON into start-up (``startup_s``: imports, loading the
numba kernel from its cache), the closed loop (``wall_time_s``) and the rest (Python's
start-up, metrics, output). The closed loop's real-time factor there is the one the
command prints.

For each controller that imports:

* **real-time factor**: simulated seconds per wall second of :func:`sitl_plant.simulate
  .simulate` on the ``step`` scenario lengthened to ``--duration`` s (default 30 s), plant
  at 1 kHz and control at 1 kHz, full logging and metrics included (best and median
  of ``--repeats``), and the same per CPU second of this process ("RTF cpu", robust
  to other processes competing for the cores);
* **us/update**: median and 90th percentile of one ``Cascade.update`` call (position
  and attitude loop, output records included), timed in batches of 100 calls over the
  states and references of that closed-loop run, so the inputs are realistic.

It also prints the cost of the other parts of one loop iteration (plant step,
allocation, reference sample, state conversion) so the budget can be read off:
50x real time at 1 kHz is 20 us per iteration for everything.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

from autopilot.config import load_quad_config
from autopilot.control.allocation import Allocator
from autopilot.control.registry import controller_names, make_controller
from autopilot.mission.reference import MissionReference
from autopilot.types import Reference, VehicleState
from sitl_plant import dynamics
from sitl_plant.scenario import load_scenario
from sitl_plant.simulate import simulate


def _inputs(result) -> list[tuple[float, VehicleState, Reference]]:
    lg = result.log
    out = []
    for i in range(len(lg.t_s)):
        t = float(lg.t_s[i])
        vs = VehicleState(
            t,
            tuple(lg.pos_enu_m[i].tolist()),
            tuple(lg.vel_enu_m_s[i].tolist()),
            tuple(lg.q_flu_to_enu[i].tolist()),
            tuple(lg.rate_flu_rad_s[i].tolist()),
            tuple(lg.euler_rad[i].tolist()),
            tuple(lg.acc_enu_m_s2[i].tolist()),
        )
        ref = Reference(
            t,
            tuple(lg.ref_pos_enu_m[i].tolist()),
            tuple(lg.ref_vel_enu_m_s[i].tolist()),
            (0.0, 0.0, 0.0),
            float(lg.ref_yaw_rad[i]),
        )
        out.append((t, vs, ref))
    return out


def _update_us(ctrl, inputs, batch: int = 100) -> tuple[float, float]:
    ctrl.reset()
    per_call = []
    update = ctrl.update
    clock = time.perf_counter
    for j in range(0, len(inputs) - batch, batch):
        chunk = inputs[j : j + batch]
        t0 = clock()
        for t, vs, ref in chunk:
            update(t, vs, ref)
        per_call.append((clock() - t0) / batch * 1e6)
    per_call.sort()
    return statistics.median(per_call), per_call[int(0.9 * (len(per_call) - 1))]


def _component_us(cfg, scenario, n: int = 20000) -> dict[str, float]:
    params = dynamics.PlantParams(cfg.airframe)
    st = dynamics.initial_state((0.0, 0.0, 2.0), 0.0, hover=True, params=params)
    alloc = Allocator(cfg.airframe)
    mref = MissionReference(scenario.mission)
    make = make_controller("smc-nn", cfg)
    out = make.update(0.0, dynamics.to_vehicle_state(st), mref.sample(12.0))
    rc = alloc.allocate(out.torque)
    clock = time.perf_counter
    res = {}
    t0 = clock()
    for _ in range(n):
        dynamics.step(params, st, rc, 0.001)
    res[f"plant step ({params.kernel_in_use})"] = (clock() - t0) / n * 1e6
    t0 = clock()
    for _ in range(n):
        alloc.allocate(out.torque)
    res["allocation"] = (clock() - t0) / n * 1e6
    t0 = clock()
    for k in range(n):
        mref.sample(12.0 + k * 1e-3)
    res["mission reference sample"] = (clock() - t0) / n * 1e6
    t0 = clock()
    for _ in range(n):
        dynamics.to_vehicle_state(st)
    res["to_vehicle_state"] = (clock() - t0) / n * 1e6
    return res


def _cli(args) -> None:
    """Time ``sitl-plant sim`` end to end in child processes (see the module docstring)."""
    import json
    import resource
    import subprocess
    import sys

    cmd = [sys.executable, "-m", "sitl_plant.cli", "sim", args.scenario, "--loop", args.loop]
    cmd += ["--json", "--timing"]
    if args.controller:
        cmd += ["--controller", args.controller]
    env = dict(os.environ)
    if args.kernel == "python":
        env[dynamics.NO_NUMBA_ENV] = "1"
    print(f"command: {' '.join(cmd[1:])}")
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print(
        f"{'run':>3s} {'e2e wall':>9s} {'e2e cpu':>8s} {'start-up':>9s} {'loop':>7s} "
        f"{'rest':>6s} {'RTF e2e':>8s} {'RTF e2e cpu':>12s} {'RTF loop':>9s} {'RTF loop cpu':>13s}"
    )
    rows = []
    for i in range(args.repeats):
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        out = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
        wall = time.perf_counter() - t0
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
        if out.returncode not in (0, 1):
            raise SystemExit(f"command failed ({out.returncode}): {out.stderr[-500:]}")
        js = json.loads(out.stdout)
        sim, loop, start = js["sim_time_s"], js["wall_time_s"], js["startup_s"]
        lcpu = js["loop_cpu_s"]
        rest = wall - loop - start
        rows.append((wall, cpu, start, loop, sim, lcpu))
        print(
            f"{i:3d} {wall:9.2f} {cpu:8.2f} {start:9.2f} {loop:7.2f} {rest:6.2f} "
            f"{sim / wall:8.1f} {sim / cpu:12.1f} {sim / loop:9.1f} {sim / lcpu:13.1f}"
        )
    best = min(rows, key=lambda r: r[1])
    print(
        f"best (by CPU): end to end {best[4] / best[0]:.1f}x real time, {best[4] / best[1]:.1f}x "
        f"per CPU second; closed loop {best[4] / best[3]:.1f}x wall, {best[4] / best[5]:.1f}x "
        f"per CPU second; start-up {best[2]:.2f} s wall"
    )


def _startup_breakdown() -> None:
    """CPU time of each start-up stage of ``sitl-plant sim step --loop px4`` (one process).

    Run it in a fresh interpreter (``--startup``): stages already imported cost nothing.
    """
    import resource

    def cpu() -> float:
        r = resource.getrusage(resource.RUSAGE_SELF)
        return r.ru_utime + r.ru_stime

    marks = [("interpreter and this script", cpu())]
    import numpy  # noqa: F401

    marks.append(("numpy", cpu()))
    import sitl_plant.cli  # noqa: F401
    import sitl_plant.commands.sim as sim_cmd

    marks.append(("CLI and simulation modules", cpu()))
    import numba  # noqa: F401

    marks.append(("numba", cpu()))
    import sitl_plant._kernel_numba  # noqa: F401

    marks.append(("compiled kernel from numba's cache", cpu()))
    cfg = load_quad_config()
    scen = load_scenario("step")
    marks.append(("config and scenario", cpu()))
    sim_cmd.warm_up(scen, cfg, "px4")
    marks.append(("PX4-loop imports (pymavlink dialect, daemon)", cpu()))
    simulate(scen, cfg, "smc-nn", loop="px4")
    marks.append(("closed loop (26 s, smc-nn, --loop px4)", cpu()))
    prev = 0.0
    print("CPU [s] per stage:")
    for name, c in marks:
        print(f"  {name:48s} {c - prev:6.3f}")
        prev = c
    print(f"  {'total':48s} {prev:6.3f}  (interpreter exit not included)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=30.0, help="simulated seconds per run")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--scenario", default="step")
    ap.add_argument("--kernel", choices=("auto", "python", "numba"), default="auto")
    ap.add_argument("--loop", choices=("own", "px4"), default="own", help="closed loop")
    ap.add_argument("--cli", action="store_true", help="time the sitl-plant sim command")
    ap.add_argument("--controller", default=None, help="--cli: controller (default scenario's)")
    ap.add_argument("--startup", action="store_true", help="CPU of each start-up stage")
    args = ap.parse_args()
    if args.startup:
        _startup_breakdown()
        return
    if args.cli:
        _cli(args)
        return
    if args.kernel == "python":
        os.environ[dynamics.NO_NUMBA_ENV] = "1"
    cfg = load_quad_config()
    scen = load_scenario(args.scenario, [f"duration_s={args.duration}"])
    rates = (
        "control 1 kHz"
        if args.loop == "own"
        else f"position loop {scen.offboard_rate_hz:g} Hz, PX4 inner loop {scen.inner_rate_hz:g} Hz"
    )
    print(f"scenario {scen.name}, {args.duration:g} s, loop {args.loop}, plant 1 kHz, {rates}")
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print(
        f"{'controller':14s} {'RTF best':>9s} {'RTF median':>11s} {'RTF cpu':>8s} "
        f"{'us/update p50':>14s} {'p90':>7s}  status"
    )
    for name in controller_names():
        try:
            make_controller(name, cfg)
        except ImportError as exc:
            print(f"{name:14s} skipped ({exc})")
            continue
        rtfs, cpu_rtfs = [], []
        result = None
        for _ in range(args.repeats):
            ctrl = make_controller(name, cfg) if args.loop == "own" else name
            t0, c0 = time.perf_counter(), time.process_time()
            result = simulate(scen, cfg, ctrl, loop=args.loop)
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            rtfs.append(result.sim_time_s / wall)
            cpu_rtfs.append(result.sim_time_s / cpu)
        p50, p90 = _update_us(make_controller(name, cfg), _inputs(result))
        print(
            f"{name:14s} {max(rtfs):9.1f} {statistics.median(rtfs):11.1f} {max(cpu_rtfs):8.1f} "
            f"{p50:14.2f} {p90:7.2f}  {result.status}"
        )
    print("per-iteration parts [us]:")
    for k, v in _component_us(cfg, scen).items():
        print(f"  {k:28s} {v:6.2f}")


if __name__ == "__main__":
    main()
