"""PNG equivalents of the thesis's Figures 4.2-4.16 (matplotlib, Agg backend).

:func:`write_thesis_figures` takes the runs it needs (``{label: SimResult}``) and writes:

========================  ===================================================
file                      thesis figure
========================  ===================================================
fig4_02_x_tanh_sigmoid    4.2  x response, tanh vs sigmoid activation (SMC-NN)
fig4_03_y_tanh_sigmoid    4.3  y response, tanh vs sigmoid
fig4_04_x                 4.4 / 4.12  x: SMC, SMC-NN, PID (and any other run)
fig4_05_y                 4.5 / 4.13  y
fig4_06_z                 4.6 / 4.14  z
fig4_07_euler             4.7  Euler angles (main run) with their references
fig4_08_body_velocity     4.8  body linear velocities u, v, w
fig4_09_body_rates        4.9  body rates p, q, r
fig4_10_controls          4.10 U1..U4
fig4_11_alpha             4.11 adapted alpha_x, alpha_y, alpha_z
fig4_15_path_3d           4.15 3-D path (all runs) and the reference
fig4_16_path_lateral      4.16 lateral (x-y) view
attitude_reference        (ours) theta_d and its derivatives: filtered
                          derivative (thesis) vs 2nd-order reference filter
========================  ===================================================

Figures whose runs are missing are skipped. Times are shown from the step onset.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sitl_plant.simulate import SimResult  # noqa: E402

AXIS_NAMES = ("x", "y", "z")


def _t(r: SimResult) -> np.ndarray:
    return r.log.t_s - r.onset_s


def _save(fig, out_dir: Path, name: str, written: list[Path]) -> None:
    p = out_dir / f"{name}.png"
    fig.tight_layout()
    fig.savefig(p, dpi=110)
    plt.close(fig)
    written.append(p)


def _position_figure(runs: dict[str, SimResult], axis: int, title: str):
    fig, ax = plt.subplots(figsize=(7, 4))
    first = next(iter(runs.values()))
    ax.plot(_t(first), first.log.ref_pos_enu_m[:, axis], "k--", lw=1, label="reference")
    for label, r in runs.items():
        ax.plot(_t(r), r.log.pos_enu_m[:, axis], lw=1.3, label=label)
    ax.set_xlabel("time from onset [s]")
    ax.set_ylabel(f"{AXIS_NAMES[axis]} [m] (ENU)")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend()
    return fig


def _three_panel(t, data, ref, labels, unit, title):
    fig, axs = plt.subplots(3, 1, figsize=(7, 6.5), sharex=True)
    for i, ax in enumerate(axs):
        ax.plot(t, data[:, i], lw=1.2, label=labels[i])
        if ref is not None:
            ax.plot(t, ref[:, i], "k--", lw=0.9, label=f"{labels[i]} ref")
        ax.set_ylabel(unit)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right")
    axs[0].set_title(title)
    axs[-1].set_xlabel("time from onset [s]")
    return fig


def _reference_method_figure(runs: dict[str, SimResult]):
    fig, axs = plt.subplots(4, 1, figsize=(7, 8.5), sharex=True)
    for label, r in runs.items():
        t = _t(r)
        lg = r.log
        axs[0].plot(t, np.degrees(lg.att_ref_rad[:, 1]), lw=1.2, label=f"theta_d, {label}")
        axs[1].plot(t, lg.att_ref_rate_rad_s[:, 1], lw=1.0, label=label)
        axs[2].plot(t, lg.att_ref_acc_rad_s2[:, 1], lw=1.0, label=label)
        axs[3].plot(t, np.degrees(lg.euler_rad[:, 1]), lw=1.2, label=f"theta, {label}")
    for ax, unit in zip(
        axs, ("[deg]", "theta_d' [rad/s]", "theta_d'' [rad/s^2]", "[deg]"), strict=True
    ):
        ax.set_ylabel(unit)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right")
    axs[2].set_yscale("symlog", linthresh=1.0)
    axs[0].set_title(f"{next(iter(runs.values())).scenario}: attitude reference and derivatives")
    axs[-1].set_xlabel("time from onset [s]")
    axs[-1].set_xlim(-0.5, 6.0)
    return fig


def write_thesis_figures(
    runs: dict[str, SimResult],
    out_dir: str | Path,
    main: str | None = None,
    activation_runs: dict[str, SimResult] | None = None,
    reference_runs: dict[str, SimResult] | None = None,
) -> list[Path]:
    """Write the figures; return the PNG paths written.

    Parameters
    ----------
    runs : dict[str, SimResult]
        Runs of one scenario by label (e.g. "smc", "smc-nn", "pid"), all overlaid.
    out_dir : str | Path
        Directory (created if needed).
    main : str | None
        Label of the run whose states, controls and alpha are plotted (default: the
        first run).
    activation_runs : dict[str, SimResult] | None
        SMC-NN runs by activation ("tanh", "sigmoid") for Figs 4.2-4.3.
    reference_runs : dict[str, SimResult] | None
        SMC-NN runs by attitude-reference method ("filtered", "second_order").
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    if not runs:
        return written
    scen = next(iter(runs.values())).scenario
    if activation_runs:
        for axis, num in ((0, "02"), (1, "03")):
            fig = _position_figure(
                activation_runs, axis, f"{scen}: SMC-NN, tanh vs sigmoid (Fig. 4.{int(num)})"
            )
            _save(fig, out, f"fig4_{num}_{AXIS_NAMES[axis]}_tanh_sigmoid", written)
    for axis, num in ((0, "04"), (1, "05"), (2, "06")):
        fig = _position_figure(runs, axis, f"{scen}: {AXIS_NAMES[axis]} response")
        _save(fig, out, f"fig4_{num}_{AXIS_NAMES[axis]}", written)

    r = runs[main] if main in runs else next(iter(runs.values()))
    lab = main if main in runs else next(iter(runs))
    t = _t(r)
    lg = r.log
    fig = _three_panel(
        t,
        np.degrees(lg.euler_rad),
        np.degrees(lg.att_ref_rad),
        ("phi", "theta", "psi"),
        "[deg]",
        f"{scen} / {lab}: Euler angles (Fig. 4.7)",
    )
    _save(fig, out, "fig4_07_euler", written)
    fig = _three_panel(
        t, lg.vel_flu_m_s, None, ("u", "v", "w"), "[m/s]", f"{scen} / {lab}: body velocity"
    )
    _save(fig, out, "fig4_08_body_velocity", written)
    fig = _three_panel(
        t, lg.rate_flu_rad_s, None, ("p", "q", "r"), "[rad/s]", f"{scen} / {lab}: body rates"
    )
    _save(fig, out, "fig4_09_body_rates", written)

    fig, axs = plt.subplots(4, 1, figsize=(7, 8), sharex=True)
    axs[0].plot(t, lg.thrust_n, lw=1.2)
    axs[0].set_ylabel("U1 [N]")
    for i, name in enumerate(("U2", "U3", "U4")):
        axs[i + 1].plot(t, lg.torque_flu_n_m[:, i], lw=1.0)
        axs[i + 1].set_ylabel(f"{name} [N m]")
    for ax in axs:
        ax.grid(True, alpha=0.3)
    axs[0].set_title(f"{scen} / {lab}: control inputs (Fig. 4.10)")
    axs[-1].set_xlabel("time from onset [s]")
    _save(fig, out, "fig4_10_controls", written)

    alpha_runs = {k: v for k, v in runs.items() if "alpha_x" in v.log.internals}
    if alpha_runs:
        fig, axs = plt.subplots(3, 1, figsize=(7, 6.5), sharex=True)
        for k, v in alpha_runs.items():
            for i, ax_name in enumerate(AXIS_NAMES):
                axs[i].plot(_t(v), v.log.internals[f"alpha_{ax_name}"], lw=1.2, label=k)
                axs[i].set_ylabel(f"alpha_{ax_name} [1/s]")
        for ax in axs:
            ax.grid(True, alpha=0.3)
            ax.legend(loc="lower right")
        axs[0].set_title(f"{scen}: sliding-surface slope alpha (Fig. 4.11)")
        axs[-1].set_xlabel("time from onset [s]")
        _save(fig, out, "fig4_11_alpha", written)

    fig = plt.figure(figsize=(7, 6))
    ax3 = fig.add_subplot(projection="3d")
    first = next(iter(runs.values()))
    ref = first.log.ref_pos_enu_m
    ax3.plot(ref[:, 0], ref[:, 1], ref[:, 2], "k--", lw=1, label="reference")
    for k, v in runs.items():
        p = v.log.pos_enu_m
        ax3.plot(p[:, 0], p[:, 1], p[:, 2], lw=1.2, label=k)
    ax3.set_xlabel("x east [m]")
    ax3.set_ylabel("y north [m]")
    ax3.set_zlabel("z up [m]")
    ax3.set_title(f"{scen}: 3-D path (Fig. 4.15)")
    ax3.legend()
    _save(fig, out, "fig4_15_path_3d", written)

    fig, ax = plt.subplots(figsize=(7, 5))
    ax.plot(ref[:, 0], ref[:, 1], "k--", lw=1, label="reference")
    for k, v in runs.items():
        ax.plot(v.log.pos_enu_m[:, 0], v.log.pos_enu_m[:, 1], lw=1.2, label=k)
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend()
    ax.set_title(f"{scen}: lateral view (Fig. 4.16)")
    _save(fig, out, "fig4_16_path_lateral", written)
    if reference_runs:
        _save(_reference_method_figure(reference_runs), out, "attitude_reference", written)
    return written
