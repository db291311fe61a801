"""Flight log of the offboard daemon: controller internals per control step, and summary.json.

``FlightLog`` collects one row per computed setpoint (mission time, reference, state,
attitude/thrust command, alpha, s, ...) and writes ``flight.npz`` and ``flight.csv``.
:func:`flight_summary` builds ``summary.json`` with the metrics schema of
``sitl-plant sim --json`` (per axis reach_s / overshoot_pct / sse_m / rms_m, max_tilt_deg).

Columns (units and frames in the names; positions ENU relative to the mission origin,
which the daemon anchors at the vehicle's start position):

    t_s                 telemetry time [s] (vehicle clock)
    t_mission_s         mission time [s] (0 = armed in OFFBOARD)
    pos_enu_m_{x,y,z}   vel_enu_m_s_{x,y,z}   euler_rad_{phi,theta,psi}
    ref_pos_enu_m_{x,y,z}   ref_vel_enu_m_s_{x,y,z}   ref_yaw_rad
    thrust_n            U1 [N] (eq. 3.16), after limits
    thrust_norm         normalised thrust sent [0..1]
    att_ref_rad_{phi,theta,psi}   attitude reference sent (thesis frames)
    q_sp_{w,x,y,z}      SET_ATTITUDE_TARGET quaternion (FRD->NED)
    stale_hold          1 while holding level because telemetry is stale
    intervened          1 if the setpoint was clamped / replaced
    <internals>         alpha_x, s_x, ... as the controller reports them
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from autopilot.metrics import flight_metrics

BASE_COLUMNS = (
    "t_s",
    "t_mission_s",
    "pos_enu_m_x",
    "pos_enu_m_y",
    "pos_enu_m_z",
    "vel_enu_m_s_x",
    "vel_enu_m_s_y",
    "vel_enu_m_s_z",
    "euler_rad_phi",
    "euler_rad_theta",
    "euler_rad_psi",
    "ref_pos_enu_m_x",
    "ref_pos_enu_m_y",
    "ref_pos_enu_m_z",
    "ref_vel_enu_m_s_x",
    "ref_vel_enu_m_s_y",
    "ref_vel_enu_m_s_z",
    "ref_yaw_rad",
    "thrust_n",
    "thrust_norm",
    "att_ref_rad_phi",
    "att_ref_rad_theta",
    "att_ref_rad_psi",
    "q_sp_w",
    "q_sp_x",
    "q_sp_y",
    "q_sp_z",
    "stale_hold",
    "intervened",
)


class FlightLog:
    """Row store; internals keys are added as columns the first time they appear."""

    def __init__(self) -> None:
        self.rows: list[dict[str, float]] = []
        self.extra: list[str] = []
        self.events: list[tuple[float, str]] = []

    def append(self, row: dict[str, float]) -> None:
        """Add one row (missing columns become NaN)."""
        for k in row:
            if k not in BASE_COLUMNS and k not in self.extra:
                self.extra.append(k)
        self.rows.append(row)

    def event(self, t_s: float, text: str) -> None:
        """Record a discrete event (failsafe, clamp, mode change) at time ``t_s``."""
        self.events.append((t_s, text))

    @property
    def columns(self) -> list[str]:
        """All column names."""
        return list(BASE_COLUMNS) + self.extra

    def arrays(self) -> dict[str, np.ndarray]:
        """Column name -> ndarray (N,)."""
        cols = self.columns
        return {c: np.array([r.get(c, math.nan) for r in self.rows], dtype=float) for c in cols}

    def save(self, log_dir: Path) -> dict[str, Path]:
        """Write flight.npz and flight.csv (and events.txt) into ``log_dir``."""
        log_dir.mkdir(parents=True, exist_ok=True)
        arr = self.arrays()
        npz = log_dir / "flight.npz"
        np.savez_compressed(npz, **arr)
        csv_path = log_dir / "flight.csv"
        cols = self.columns
        with open(csv_path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(cols)
            for r in self.rows:
                w.writerow([f"{r.get(c, math.nan):.9g}" for c in cols])
        ev = log_dir / "events.txt"
        with open(ev, "w") as fh:
            for t, text in self.events:
                fh.write(f"{t:.3f}\t{text}\n")
        return {"npz": npz, "csv": csv_path, "events": ev}


def load_flight(log_dir: str | Path) -> dict[str, np.ndarray]:
    """Read ``flight.npz`` of a log directory as column name -> ndarray."""
    with np.load(Path(log_dir) / "flight.npz") as data:
        return {k: data[k] for k in data.files}


def step_metrics(
    arr: dict[str, np.ndarray],
    t_onset_s: float,
    hold_enu_m: tuple[float, float, float],
    t_end_s: float | None = None,
    band_m: float = 0.02,
) -> dict[str, Any] | None:
    """``{"metrics": {x, y, z}, "max_tilt_deg", "chattering"}`` as ``sitl-plant sim --json``.

    Uses the mission-time window [0, t_end_s]; the onset is in mission time.
    Returns None if the log holds nothing after the onset.
    """
    if "t_mission_s" not in arr or arr["t_mission_s"].size == 0:
        return None
    t = arr["t_mission_s"]
    mask = np.isfinite(t) & (t >= 0.0)
    if t_end_s is not None:
        mask &= t <= t_end_s
    if not np.any(t[mask] >= t_onset_s):
        return None
    pos = np.stack([arr[f"pos_enu_m_{a}"][mask] for a in "xyz"], axis=1)
    ref = np.stack([arr[f"ref_pos_enu_m_{a}"][mask] for a in "xyz"], axis=1)
    eul = np.stack([arr[f"euler_rad_{a}"][mask] for a in ("phi", "theta", "psi")], axis=1)
    torque = np.zeros_like(pos)  # PX4 owns U2..U4 in offboard attitude mode
    fm = flight_metrics(t[mask], pos, ref, eul, torque, t_onset_s, hold_enu_m, band_m)
    return {
        "metrics": {k: v.as_dict() for k, v in fm.axes.items()},
        "max_tilt_deg": fm.max_tilt_deg,
        "chattering": None,  # U2..U4 are PX4's in offboard attitude mode: not observable
    }


def json_clean(o: Any) -> Any:
    """``o`` with every non-finite float (NaN, inf) replaced by None, for strict JSON."""
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if isinstance(o, dict):
        return {k: json_clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [json_clean(v) for v in o]
    return o


def write_summary(path: Path, summary: dict[str, Any]) -> None:
    """Write ``summary.json`` (NaN / inf become null)."""
    path.write_text(json.dumps(json_clean(summary), indent=2, sort_keys=False) + "\n")
