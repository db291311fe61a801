"""``autopilot plot LOG_DIR``: the thesis figures from a flight log (flight.npz).

Figures (PNG, into ``LOG_DIR/plots`` unless ``--out``):
    position.png   x, y, z against the reference (Fig. 4.4-4.6)
    attitude.png   phi, theta, psi and their references (Fig. 4.7)
    thrust.png     U1 [N] and the normalised thrust sent (Fig. 4.10, U1 only: PX4 owns U2-U4)
    alpha.png      NN-adapted sliding-surface slopes alpha_x,y,z (Fig. 4.11)
    surfaces.png   sliding variables s_x,y,z
    px4_attitude.png  with ``--ulog FILE.ulg``: PX4's own view from its ULog (attitude
                   setpoint vs attitude, roll/pitch/yaw NED) beside ours (the setpoint we sent
                   and the attitude PX4 reported to us), on PX4's boot clock
Mission time is on every x axis of the thesis figures; the dashed line marks the step onset
if summary.json has it. With ``--ulog`` and no flight.npz only px4_attitude.png is drawn.
A progress line is shown on stderr when it is a terminal.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``plot``."""
    p = sub.add_parser("plot", help="thesis figures from an `autopilot fly --log` directory")
    p.add_argument("log_dir", help="directory with flight.npz (and summary.json)")
    p.add_argument("--out", default=None, help="output directory (default LOG_DIR/plots)")
    p.add_argument(
        "--ulog",
        default=None,
        metavar="FILE.ulg",
        help="PX4's ULog of the same flight: also draw PX4's attitude setpoint vs attitude",
    )
    p.set_defaults(func=main)


#: figures of :func:`make_plots` (for the progress count)
N_FIGURES = 5


def make_plots(
    log_dir: Path, out_dir: Path | None = None, ulog: Path | None = None, show: bool = False
) -> list[Path]:
    """Write the figures; returns their paths.

    Raises FileNotFoundError without flight.npz (unless ``ulog`` is given), and
    :class:`autopilot.px4log.UlogError` for an unreadable ULog. ``show``: progress line.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from autopilot import progress
    from autopilot.flightlog import load_flight

    has_flight = (log_dir / "flight.npz").exists() or ulog is None
    total = (N_FIGURES if has_flight else 0) + (1 if ulog is not None else 0)
    with progress.bar(total, f"plot {log_dir}", show=show, unit="fig") as pbar:
        arr = load_flight(log_dir) if has_flight else None
        out = out_dir or (log_dir / "plots")
        out.mkdir(parents=True, exist_ok=True)
        paths: list[Path] = []
        if arr is not None:
            _thesis_figures(arr, log_dir, out, paths, plt, np, pbar)
        if ulog is not None:
            pbar.set_postfix_str(f"reading {ulog.name}")
            paths.append(_px4_figure(ulog, arr, out, plt, np))
            pbar.update(1)
    return paths


def _px4_figure(ulog: Path, arr, out: Path, plt, np) -> Path:
    """px4_attitude.png: PX4's setpoint vs attitude (its ULog) and ours (flight.npz)."""
    from autopilot.frames import euler_enu_to_ned, euler_zyx_from_quat
    from autopilot.px4log import read_px4_attitude

    px4 = read_px4_attitude(ulog)
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    ours_att = ours_sp = None
    if arr is not None and "t_s" in arr:
        eu = np.column_stack([arr[f"euler_rad_{a}"] for a in ("phi", "theta", "psi")])
        ours_att = np.array([euler_enu_to_ned(tuple(r)) for r in eu]).reshape(-1, 3)
        if all(f"q_sp_{c}" in arr for c in "wxyz"):
            q = np.column_stack([arr[f"q_sp_{c}"] for c in "wxyz"])
            ours_sp = np.array([euler_zyx_from_quat(tuple(r)) for r in q]).reshape(-1, 3)
    for i, (ax, name) in enumerate(zip(axes, ("roll", "pitch", "yaw"), strict=True)):
        ax.plot(px4.t_sp_s, np.degrees(px4.euler_sp_ned_rad[:, i]), "k--", lw=1,
                label="PX4 setpoint (ULog)")  # fmt: skip
        ax.plot(px4.t_s, np.degrees(px4.euler_ned_rad[:, i]), lw=1.3, label="PX4 attitude (ULog)")
        if ours_sp is not None:
            ax.plot(arr["t_s"], np.degrees(ours_sp[:, i]), ":", lw=1.3, label="setpoint we sent")
        if ours_att is not None:
            ax.plot(arr["t_s"], np.degrees(ours_att[:, i]), lw=0.9, alpha=0.7,
                    label="attitude PX4 sent us")  # fmt: skip
        ax.set_ylabel(f"{name} [deg] (NED)")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="lower right", fontsize=7)
    axes[-1].set_xlabel("PX4 boot time [s]")
    fig.suptitle(f"PX4's view: attitude setpoint vs attitude ({ulog.name})")
    fig.tight_layout()
    p = out / "px4_attitude.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p


def _thesis_figures(arr, log_dir: Path, out: Path, paths: list[Path], plt, np, pbar) -> None:
    """The thesis figures from flight.npz, appended to ``paths``."""
    onset = None
    sp = log_dir / "summary.json"
    if sp.exists():
        try:
            onset = json.loads(sp.read_text()).get("onset_s")
        except (ValueError, OSError):
            onset = None
    t = arr["t_mission_s"]

    def finish(fig, axes, name: str, title: str) -> None:
        for ax in axes:
            ax.grid(True, alpha=0.3)
            if onset is not None:
                ax.axvline(onset, color="k", ls="--", lw=0.7)
        axes[-1].set_xlabel("mission time [s]")
        fig.suptitle(title)
        fig.tight_layout()
        p = out / name
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
        pbar.update(1)

    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    for ax, a in zip(axes, "xyz", strict=True):
        ax.plot(t, arr[f"ref_pos_enu_m_{a}"], "k--", lw=1, label=f"{a}_d")
        ax.plot(t, arr[f"pos_enu_m_{a}"], lw=1.3, label=a)
        ax.set_ylabel(f"{a} [m] (ENU)")
        ax.legend(loc="lower right")
    finish(fig, axes, "position.png", "Position vs reference (Fig. 4.4-4.6)")

    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    for ax, a, lab in zip(axes, ("phi", "theta", "psi"), ("φ", "θ", "ψ"), strict=True):
        ax.plot(t, np.degrees(arr[f"att_ref_rad_{a}"]), "k--", lw=1, label=f"{lab}_d")
        ax.plot(t, np.degrees(arr[f"euler_rad_{a}"]), lw=1.2, label=lab)
        ax.set_ylabel(f"{lab} [deg]")
        ax.legend(loc="lower right")
    finish(fig, axes, "attitude.png", "Attitude vs reference (Fig. 4.7)")

    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    axes[0].plot(t, arr["thrust_n"], lw=1.2)
    axes[0].set_ylabel("U1 [N]")
    axes[1].plot(t, arr["thrust_norm"], lw=1.2)
    axes[1].set_ylabel("thrust sent [0..1]")
    finish(fig, axes, "thrust.png", "Collective thrust (Fig. 4.10, U1)")

    for name, keys, title, unit in (
        ("alpha.png", ("alpha_x", "alpha_y", "alpha_z"), "NN-adapted α (Fig. 4.11)", "α [1/s]"),
        ("surfaces.png", ("s_x", "s_y", "s_z"), "Sliding variables s (eq. 3.3)", "s [m/s]"),
    ):
        if not all(k in arr for k in keys):
            continue
        fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
        for ax, k in zip(axes, keys, strict=True):
            ax.plot(t, arr[k], lw=1.2)
            ax.set_ylabel(f"{k} {unit}")
        finish(fig, axes, name, title)


def main(args: argparse.Namespace) -> int:
    """Run ``autopilot plot``."""
    from autopilot import progress
    from autopilot.px4log import UlogError

    log_dir = Path(args.log_dir)
    ulog = Path(args.ulog) if args.ulog else None
    try:
        paths = make_plots(
            log_dir, Path(args.out) if args.out else None, ulog, show=progress.enabled()
        )
    except UlogError as exc:
        print(f"autopilot plot: {exc}", file=sys.stderr)
        return 2
    except FileNotFoundError:
        print(
            f"autopilot plot: {log_dir / 'flight.npz'} not found (fly with --log DIR)",
            file=sys.stderr,
        )
        return 2
    except (KeyError, ValueError) as exc:
        print(f"autopilot plot: {log_dir}: unreadable flight log ({exc})", file=sys.stderr)
        return 2
    for p in paths:
        print(p)
    return 0
