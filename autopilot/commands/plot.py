"""``autopilot plot LOG_DIR``: the thesis figures from a flight log (flight.npz).

Figures (PNG, into ``LOG_DIR/plots`` unless ``--out``):
    position.png   x, y, z against the reference (Fig. 4.4-4.6)
    attitude.png   phi, theta, psi and their references (Fig. 4.7)
    thrust.png     U1 [N] and the normalised thrust sent (Fig. 4.10, U1 only: PX4 owns U2-U4)
    alpha.png      NN-adapted sliding-surface slopes alpha_x,y,z (Fig. 4.11)
    surfaces.png   sliding variables s_x,y,z
Mission time is on every x axis; the dashed line marks the step onset if summary.json has it.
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
    p.set_defaults(func=main)


def make_plots(log_dir: Path, out_dir: Path | None = None) -> list[Path]:
    """Write the figures; returns their paths. Raises FileNotFoundError without flight.npz."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from autopilot.flightlog import load_flight

    arr = load_flight(log_dir)
    out = out_dir or (log_dir / "plots")
    out.mkdir(parents=True, exist_ok=True)
    onset = None
    sp = log_dir / "summary.json"
    if sp.exists():
        try:
            onset = json.loads(sp.read_text()).get("onset_s")
        except (ValueError, OSError):
            onset = None
    t = arr["t_mission_s"]
    paths: list[Path] = []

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
    return paths


def main(args: argparse.Namespace) -> int:
    """Run ``autopilot plot``."""
    log_dir = Path(args.log_dir)
    try:
        paths = make_plots(log_dir, Path(args.out) if args.out else None)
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
