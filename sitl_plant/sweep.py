"""Robustness sweep and ablation: many in-process closed loops, on every core or on Ray.

A sweep flies one scenario (default ``step``) for every controller over a grid of plant
variations the controller does not know about: mass scale, inertia scale, a constant
wind force along +x (east) and the rotor time constant. For each run it records whether
the loop stayed stable (:func:`sitl_plant.simulate.simulate` status ``"ok"``) and whether
every axis ended inside the +-``band_m`` band (reach time not None), with the reach times.

Parallelism: :func:`run_sweep` uses a :class:`concurrent.futures.ProcessPoolExecutor`
(every core by default) or, with ``ray_address``, Ray tasks (``pip install .[cluster]``;
Ray is imported only then). Both run the same top-level :func:`run_point`. Progress is
reported through a callback ``progress(done, total, result)``; the runner (CLI/benchmark)
decides how to print it. Writers produce a markdown table, a CSV and a heat-map PNG
(matplotlib, Agg backend).

The ablation (:func:`ablation`) flies ``smc-nn-plus`` with each feature flag of
``extra_gains.smc_nn_plus`` switched off on its own, and on its own on top of the bare
base, so that each addition's effect is measured alone.
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import itertools
import math
import os
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

from autopilot.config import QuadConfig, load_quad_config
from autopilot.control.registry import controller_names

DEFAULT_MASS = (0.8, 0.9, 1.0, 1.1, 1.2, 1.3)
DEFAULT_INERTIA = (0.8, 1.0, 1.25)
DEFAULT_WIND_N = (0.0, 1.0, 2.0, 3.0)
DEFAULT_MOTOR_TC_S = (0.05, 0.076, 0.1)


@dataclass(frozen=True, slots=True)
class SweepPoint:
    """One run of the sweep.

    Attributes
    ----------
    controller : str
        Registered controller name.
    mass_scale, inertia_scale : float
        True mass / inertia as multiples of the nominal.
    wind_n : float
        Constant external force [N] along +x (ENU east), from t = 0.
    motor_tc_s : float
        Rotor time constant T_m [s].
    """

    controller: str
    mass_scale: float
    inertia_scale: float
    wind_n: float
    motor_tc_s: float


@dataclass(frozen=True, slots=True)
class SweepResult:
    """Outcome of one :class:`SweepPoint`.

    Attributes
    ----------
    point : SweepPoint
        What was flown.
    status : str
        ``simulate`` status ("ok", "diverged", "invalid_command") or "error: ...".
    stable : bool
        status == "ok".
    in_band : bool
        Stable and every axis inside the band at the end (reach time not None).
    reach_s : tuple[float | None, float | None, float | None]
        Reach time per axis x, y, z [s] (None: outside the band at the end).
    sse_m : float
        Largest steady-state error over the axes [m] (nan if unstable).
    """

    point: SweepPoint
    status: str
    stable: bool
    in_band: bool
    reach_s: tuple[float | None, float | None, float | None]
    sse_m: float


def grid(
    controllers: Sequence[str] | None = None,
    mass: Sequence[float] = DEFAULT_MASS,
    inertia: Sequence[float] = DEFAULT_INERTIA,
    wind_n: Sequence[float] = DEFAULT_WIND_N,
    motor_tc_s: Sequence[float] = DEFAULT_MOTOR_TC_S,
) -> list[SweepPoint]:
    """Cartesian product of the axes (controllers default to every registered one)."""
    names = list(controllers) if controllers else controller_names()
    for name in names:
        if name not in controller_names():
            raise ValueError(f"unknown controller {name!r}; choose from {controller_names()}")
    for label, values, lo in (
        ("mass", mass, 0.0),
        ("inertia", inertia, 0.0),
        ("motor_tc_s", motor_tc_s, 0.0),
    ):
        if not values or any(not (math.isfinite(v) and v > lo) for v in values):
            raise ValueError(f"{label}: need positive finite values, got {list(values)}")
    if not wind_n or any(not math.isfinite(v) for v in wind_n):
        raise ValueError(f"wind_n: need finite values, got {list(wind_n)}")
    return [
        SweepPoint(c, float(m), float(i), float(w), float(t))
        for c, m, i, w, t in itertools.product(names, mass, inertia, wind_n, motor_tc_s)
    ]


@functools.lru_cache(maxsize=8)
def _scenario(name: str, duration_s: float | None):
    from sitl_plant.scenario import load_scenario

    sc = load_scenario(name)
    if duration_s is not None:
        sc = dataclasses.replace(sc, duration_s=float(duration_s))
    return sc


@functools.lru_cache(maxsize=4)
def _config(path: str | None) -> QuadConfig:
    return load_quad_config(path)


def run_point(
    point: SweepPoint,
    scenario: str = "step",
    duration_s: float | None = None,
    config_path: str | None = None,
) -> SweepResult:
    """Fly one point (top-level, picklable: the worker of both back-ends)."""
    from sitl_plant.scenario import with_world
    from sitl_plant.simulate import simulate

    try:
        sc = _scenario(scenario, duration_s)
        sc = with_world(
            sc,
            mass_scale=point.mass_scale,
            inertia_scale=point.inertia_scale,
            motor_time_constant_s=point.motor_tc_s,
            wind_force_enu_n=(point.wind_n, 0.0, 0.0),
        )
        res = simulate(sc, _config(config_path), point.controller)
    except Exception as exc:  # a broken run is a data point, not the end of the sweep
        return SweepResult(point, f"error: {exc}", False, False, (None, None, None), math.nan)
    stable = res.status == "ok"
    m = res.metrics
    if not stable or m is None:
        return SweepResult(point, res.status, stable, False, (None, None, None), math.nan)
    reach = tuple(m.axes[a].reach_s for a in ("x", "y", "z"))
    sse = max(m.axes[a].sse_m for a in ("x", "y", "z"))
    in_band = all(r is not None for r in reach)
    return SweepResult(point, res.status, True, in_band, reach, sse)  # type: ignore[arg-type]


ProgressFn = Callable[[int, int, SweepResult], None]


def run_sweep(
    points: Sequence[SweepPoint],
    *,
    scenario: str = "step",
    duration_s: float | None = None,
    config_path: str | None = None,
    workers: int | None = None,
    ray_address: str | None = None,
    progress: ProgressFn | None = None,
) -> list[SweepResult]:
    """Fly every point; results come back in the order of ``points``.

    Parameters
    ----------
    points : sequence of SweepPoint
        From :func:`grid`.
    scenario, duration_s, config_path :
        Scenario name, optional shortened duration [s], airframe/gains YAML.
    workers : int | None
        Processes (default ``os.cpu_count()``); 1 runs in this process.
    ray_address : str | None
        Run as Ray tasks: ``"auto"``, ``"ray://host:10001"``, ``"local"`` (start a local
        Ray), or any address ``ray.init`` accepts. If Ray is already initialised (e.g. a
        test's ``ray.init(num_cpus=2)``) it is used as is.
    progress : callable | None
        ``progress(done, total, result)`` after every finished run.
    """
    total = len(points)
    results: list[SweepResult | None] = [None] * total
    args = (scenario, duration_s, config_path)
    done = 0
    if ray_address is not None:
        for idx, res in _ray_runs(points, args, ray_address):
            results[idx] = res
            done += 1
            if progress:
                progress(done, total, res)
    elif (workers or os.cpu_count() or 1) <= 1:
        for idx, p in enumerate(points):
            res = run_point(p, *args)
            results[idx] = res
            done += 1
            if progress:
                progress(done, total, res)
    else:
        n = workers or os.cpu_count() or 1
        with ProcessPoolExecutor(max_workers=n) as pool:
            futs = {pool.submit(run_point, p, *args): i for i, p in enumerate(points)}
            for fut in as_completed(futs):
                res = fut.result()
                results[futs[fut]] = res
                done += 1
                if progress:
                    progress(done, total, res)
    return [r for r in results if r is not None]


def _ray_runs(
    points: Sequence[SweepPoint], args: tuple, address: str
) -> Iterable[tuple[int, SweepResult]]:
    try:
        import ray
    except ImportError as exc:
        raise RuntimeError("--ray needs Ray: pip install '.[cluster]'") from exc
    if not ray.is_initialized():
        if address == "local":
            ray.init()
        else:
            ray.init(address=address)
    remote = ray.remote(run_point)
    refs = {remote.remote(p, *args): i for i, p in enumerate(points)}
    pending = list(refs)
    while pending:
        ready, pending = ray.wait(pending, num_returns=1)
        for ref in ready:
            yield refs[ref], ray.get(ref)


# --------------------------------------------------------------------------- writers
def _fmt_reach(r: float | None) -> str:
    return "-" if r is None else f"{r:.2f}"


def write_csv(results: Sequence[SweepResult], path: str | Path) -> Path:
    """One row per run."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    with p.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(
            ["controller", "mass_scale", "inertia_scale", "wind_n", "motor_tc_s", "status",
             "stable", "in_band", "reach_x_s", "reach_y_s", "reach_z_s", "sse_max_m"]
        )  # fmt: skip
        for r in results:
            q = r.point
            w.writerow(
                [q.controller, q.mass_scale, q.inertia_scale, q.wind_n, q.motor_tc_s, r.status,
                 int(r.stable), int(r.in_band), *(_fmt_reach(x) for x in r.reach_s),
                 f"{r.sse_m:.4f}"]
            )  # fmt: skip
    return p


def read_csv(path: str | Path) -> list[SweepResult]:
    """Results back from :func:`write_csv` (to re-plot or re-tabulate without re-running)."""

    def reach(v: str) -> float | None:
        return None if v == "-" else float(v)

    out = []
    with Path(path).open(newline="") as fh:
        for row in csv.DictReader(fh):
            point = SweepPoint(
                row["controller"],
                float(row["mass_scale"]),
                float(row["inertia_scale"]),
                float(row["wind_n"]),
                float(row["motor_tc_s"]),
            )
            out.append(
                SweepResult(
                    point,
                    row["status"],
                    row["stable"] == "1",
                    row["in_band"] == "1",
                    (reach(row["reach_x_s"]), reach(row["reach_y_s"]), reach(row["reach_z_s"])),
                    float(row["sse_max_m"]),
                )
            )
    return out


def summary_rows(results: Sequence[SweepResult]) -> list[dict[str, object]]:
    """Per controller: runs, stable, in band, worst reach among in-band runs."""
    rows = []
    for name in dict.fromkeys(r.point.controller for r in results):
        rs = [r for r in results if r.point.controller == name]
        ok = [r for r in rs if r.in_band]
        worst = max((max(x for x in r.reach_s if x is not None) for r in ok), default=None)
        rows.append(
            {
                "controller": name,
                "runs": len(rs),
                "stable": sum(r.stable for r in rs),
                "in_band": len(ok),
                "worst_reach_s": worst,
            }
        )
    return rows


def markdown_table(results: Sequence[SweepResult]) -> str:
    """Summary table plus, per controller, in-band fraction by (mass, wind)."""
    lines = ["| controller | runs | stable | in band | worst reach of in-band runs [s] |",
             "|---|---:|---:|---:|---:|"]  # fmt: skip
    for row in summary_rows(results):
        lines.append(
            f"| {row['controller']} | {row['runs']} | {row['stable']} | {row['in_band']} | "
            f"{_fmt_reach(row['worst_reach_s'])} |"  # type: ignore[arg-type]
        )
    masses = sorted({r.point.mass_scale for r in results})
    winds = sorted({r.point.wind_n for r in results})
    for name in dict.fromkeys(r.point.controller for r in results):
        title = f"**{name}**: runs in band / runs, by mass scale (rows) and wind [N] (columns)"
        lines += ["", title,
                  "", "| mass \\ wind | " + " | ".join(f"{w:g}" for w in winds) + " |",
                  "|---|" + "---:|" * len(winds)]  # fmt: skip
        for m in masses:
            cells = []
            for w in winds:
                rs = [r for r in results if r.point.controller == name
                      and r.point.mass_scale == m and r.point.wind_n == w]  # fmt: skip
                cells.append(f"{sum(r.in_band for r in rs)}/{len(rs)}")
            lines.append(f"| {m:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_heatmap(results: Sequence[SweepResult], path: str | Path) -> Path:
    """One panel per controller: in-band fraction over (mass scale, wind)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(dict.fromkeys(r.point.controller for r in results))
    masses = sorted({r.point.mass_scale for r in results})
    winds = sorted({r.point.wind_n for r in results})
    fig, axes = plt.subplots(1, len(names), figsize=(3.2 * len(names), 3.4), squeeze=False)
    im = None
    for ax, name in zip(axes[0], names, strict=True):
        data = []
        for m in masses:
            row = []
            for w in winds:
                rs = [r for r in results if r.point.controller == name
                      and r.point.mass_scale == m and r.point.wind_n == w]  # fmt: skip
                row.append(sum(r.in_band for r in rs) / len(rs) if rs else float("nan"))
            data.append(row)
        im = ax.imshow(data, origin="lower", vmin=0.0, vmax=1.0, cmap="RdYlGn", aspect="auto")
        ax.set_xticks(range(len(winds)), [f"{w:g}" for w in winds])
        ax.set_yticks(range(len(masses)), [f"{m:g}" for m in masses])
        ax.set_xlabel("wind force +x [N]")
        ax.set_title(name)
        for i, row in enumerate(data):
            for j, v in enumerate(row):
                ax.text(j, i, f"{v:.2f}", ha="center", va="center", fontsize=7)
    axes[0][0].set_ylabel("mass scale")
    if im is not None:
        cax = fig.add_axes((0.89, 0.2, 0.015, 0.62))
        fig.colorbar(im, cax=cax, label="fraction in +-0.02 m band")
    fig.suptitle("Robustness sweep (inertia scale and motor T_m pooled)", fontsize=9)
    fig.subplots_adjust(bottom=0.2, top=0.82, left=0.08, right=0.86, wspace=0.35)
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p


# --------------------------------------------------------------------------- ablation
def ablation_variants() -> list[tuple[str, dict[str, float]]]:
    """(label, flag overrides): full, each flag off alone, bare base, each flag on alone."""
    from autopilot.control.smc_nn_plus import FLAGS

    out: list[tuple[str, dict[str, float]]] = [("full (all on)", {})]
    out += [(f"full - {f[4:]}", {f: 0.0}) for f in FLAGS]
    bare = {f: 0.0 for f in FLAGS}
    out.append(("base (all off)", bare))
    out += [(f"base + {f[4:]}", {**bare, f: 1.0}) for f in FLAGS]
    # the limits only bind when they are tight: anti-windup at the thesis's 12 deg tilt
    out += [
        ("full, tilt 12 deg", {"tilt_max_deg": 12.0}),
        ("full - antiwindup, tilt 12 deg", {"tilt_max_deg": 12.0, "use_antiwindup": 0.0}),
    ]
    # the round-2 additions (docs/beyond-thesis.md), each undone / varied alone
    out += [
        ("full - integral band", {"int_band_m": 0.0}),
        ("full, yaw gains 4/20/0.5", {"att_alpha_yaw": 4.0, "att_beta_yaw": 20.0,
                                      "att_phi_yaw": 0.5}),
        ("full, lead-lag T_f 10 ms", {"lag_filter_s": 0.01}),
        ("full, tilt 25 deg", {"tilt_max_deg": 25.0}),
        ("full, tilt 20 deg", {"tilt_max_deg": 20.0}),
    ]  # fmt: skip
    return out


def _ablation_run(args: tuple[str, dict[str, float], str, str | None, float | None]):
    label, flags, scenario, config_path, duration_s = args
    from autopilot.control.se3 import gains_from_extra
    from autopilot.control.smc_nn_plus import SmcNnPlusGains, build_smc_nn_plus
    from sitl_plant.simulate import simulate

    cfg = _config(config_path)
    gains = dataclasses.replace(gains_from_extra(cfg, "smc_nn_plus", SmcNnPlusGains), **flags)
    res = simulate(_scenario(scenario, duration_s), cfg, build_smc_nn_plus(cfg, gains))
    return label, scenario, res.status, res.metrics


def ablation(
    scenarios: Sequence[str] = ("step", "step-mass120", "step-wind", "step-gust"),
    *,
    config_path: str | None = None,
    duration_s: float | None = None,
    workers: int | None = None,
) -> list[tuple[str, str, str, object]]:
    """(label, scenario, status, FlightMetrics | None) for every variant and scenario."""
    jobs = [(lab, fl, sc, config_path, duration_s) for lab, fl in ablation_variants()
            for sc in scenarios]  # fmt: skip
    n = workers or os.cpu_count() or 1
    if n <= 1:
        return [_ablation_run(j) for j in jobs]
    with ProcessPoolExecutor(max_workers=n) as pool:
        return list(pool.map(_ablation_run, jobs))


# --------------------------------------------------------------------------- gust recovery
@dataclass(frozen=True, slots=True)
class GustRecovery:
    """How one axis rode out a gust (from the log after the gust's start).

    Attributes
    ----------
    peak_m : float
        Largest |x_ref - x| after the gust starts [m].
    recover_s : float | None
        Time from the gust start to the last entry into the band (None: outside at the end).
    iae_m_s : float
        Integral of |x_ref - x| from the gust start to the end of the log [m s].
    """

    peak_m: float
    recover_s: float | None
    iae_m_s: float


def gust_recovery(
    t_s, pos_enu_m, ref_pos_enu_m, t_gust_s: float, axis: int = 0, band_m: float = 0.02
) -> GustRecovery:
    """Gust metrics of ``axis`` (0 = x) from logged arrays (times [s], positions [m])."""
    import numpy as np

    t = np.asarray(t_s)
    e = np.abs(np.asarray(ref_pos_enu_m)[:, axis] - np.asarray(pos_enu_m)[:, axis])
    m = t >= t_gust_s
    tt, ee = t[m], e[m]
    if tt.size == 0:
        raise ValueError("the log ends before the gust")
    out = np.nonzero(ee > band_m)[0]
    if out.size == 0:
        recover = 0.0
    elif out[-1] == ee.size - 1:
        recover = None
    else:
        recover = float(tt[out[-1] + 1] - t_gust_s)
    iae = float(np.sum(0.5 * (ee[1:] + ee[:-1]) * np.diff(tt))) if tt.size > 1 else 0.0
    return GustRecovery(float(ee.max()), recover, iae)
