"""Flight log of the offboard daemon: controller internals per control step, and summary.json.

``FlightLog`` takes one row per computed setpoint (mission time, reference, state,
attitude/thrust command, alpha, s, ...) and, only with a log directory, streams it to
``flight.csv`` / ``flight.npz``; memory stays bounded however long the flight.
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
import os
from collections import deque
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


class StreamingHistogram:
    """Quantiles of a positive quantity in fixed memory (log-spaced bins).

    Bins are ``rel`` wide in relative terms from ``lo`` to ``hi`` (values outside are
    clamped into the end bins, and the exact min / max are kept), so a quantile is
    honest to within ``rel`` (1 % by default) whatever the number of samples.
    """

    def __init__(self, lo: float = 1e-6, hi: float = 1e3, rel: float = 0.01):
        self.lo, self.rel = lo, rel
        self._log_step = math.log1p(rel)
        self.n_bins = int(math.ceil(math.log(hi / lo) / self._log_step)) + 1
        self.bins = np.zeros(self.n_bins, dtype=np.int64)
        self.count = 0
        self.min = math.inf
        self.max = -math.inf

    def add(self, v: float) -> None:
        """Add one sample (non-finite samples are ignored)."""
        if not math.isfinite(v):
            return
        self.count += 1
        self.min = min(self.min, v)
        self.max = max(self.max, v)
        k = 0 if v <= self.lo else int(math.log(v / self.lo) / self._log_step)
        self.bins[min(self.n_bins - 1, max(0, k))] += 1

    def quantile(self, q: float) -> float | None:
        """The ``q`` quantile (0..1), None without samples; within ``rel`` of the exact one."""
        if self.count == 0:
            return None
        target = q * (self.count - 1)
        cum = np.cumsum(self.bins)
        k = int(np.searchsorted(cum, target + 1, side="left"))
        mid = self.lo * math.exp((k + 0.5) * self._log_step)  # geometric bin centre
        return min(self.max, max(self.min, mid))


#: columns kept (in memory, decimated when long) for the summary's metrics
_METRIC_COLUMNS = (
    "t_s",
    "t_mission_s",
    "pos_enu_m_x",
    "pos_enu_m_y",
    "pos_enu_m_z",
    "ref_pos_enu_m_x",
    "ref_pos_enu_m_y",
    "ref_pos_enu_m_z",
    "euler_rad_phi",
    "euler_rad_theta",
    "euler_rad_psi",
)


class FlightLog:
    """Rows of the flight, in bounded memory.

    With ``log_dir`` every row is streamed to disk as it comes (``flight.csv`` and a
    raw float64 ``flight.rows`` file that :meth:`close` turns into ``flight.npz``), and
    events to ``events.txt``. Without it, no row is stored at all except the few metric
    columns in a fixed-size buffer (``max_rows``; when it fills, every other row is
    dropped and only every 2nd, 4th, ... row is kept: ``decimation``). The in-memory
    event list keeps the last ``max_events`` (``events_dropped`` counts the rest).
    Columns are fixed by the first row (controller internals included); later unknown
    keys are ignored.
    """

    def __init__(self, log_dir: Path | None = None, max_rows: int = 65536, max_events: int = 2000):
        self.log_dir = Path(log_dir) if log_dir is not None else None
        self.extra: list[str] = []
        self.events: deque[tuple[float, str]] = deque(maxlen=max_events)
        self.events_dropped = 0
        self.n_rows = 0
        self.max_rows = max_rows
        self.decimation = 1
        self._buf = np.full((max_rows, len(_METRIC_COLUMNS)), np.nan)
        self._n_buf = 0
        self._cols: list[str] | None = None
        self._csv = self._rows = self._events = None
        self._writer = None
        self.write_error: str | None = None
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            self._events = open(self.log_dir / "events.txt", "w")  # noqa: SIM115

    def append(self, row: dict[str, float]) -> None:
        """Add one row (missing columns become NaN)."""
        if self._cols is None:
            self.extra = [k for k in row if k not in BASE_COLUMNS]
            self._cols = list(BASE_COLUMNS) + self.extra
            if self.log_dir is not None:
                self._csv = open(self.log_dir / "flight.csv", "w", newline="")  # noqa: SIM115
                self._writer = csv.writer(self._csv)
                self._writer.writerow(self._cols)
                self._rows = open(self.log_dir / "flight.rows", "wb")  # noqa: SIM115
        vals = [float(row.get(c, math.nan)) for c in self._cols]
        if self._writer is not None:
            try:
                self._writer.writerow([f"{v:.9g}" for v in vals])
                self._rows.write(np.asarray(vals, dtype="<f8").tobytes())
            except OSError as exc:  # disk full: keep flying, stop logging rows, say so
                self._disk_failed(exc)
        if self.n_rows % self.decimation == 0:
            if self._n_buf == self.max_rows:
                self._buf[: self.max_rows // 2] = self._buf[::2]
                self._n_buf = self.max_rows // 2
                self.decimation *= 2
            if self.n_rows % self.decimation == 0:
                self._buf[self._n_buf] = [row.get(c, math.nan) for c in _METRIC_COLUMNS]
                self._n_buf += 1
        self.n_rows += 1

    def event(self, t_s: float, text: str) -> None:
        """Record a discrete event (failsafe, clamp, mode change) at time ``t_s``."""
        if len(self.events) == self.events.maxlen:
            self.events_dropped += 1
        self.events.append((t_s, text))
        if self._events is not None:
            try:
                self._events.write(f"{t_s:.3f}\t{text}\n")
                self._events.flush()
            except OSError as exc:
                self._disk_failed(exc)

    def _disk_failed(self, exc: OSError) -> None:
        """A write failed: never raise into the flight loop; record why and stop writing."""
        if self.write_error is None:
            self.write_error = f"{type(exc).__name__}: {exc}"
        for fh in (self._csv, self._rows, self._events):
            try:
                if fh is not None:
                    fh.close()
            except OSError:
                pass
        self._csv = self._rows = self._events = self._writer = None

    @property
    def columns(self) -> list[str]:
        """All column names."""
        return list(BASE_COLUMNS) + self.extra

    def arrays(self) -> dict[str, np.ndarray]:
        """The metric columns kept in memory: name -> ndarray (N,) (decimated if long)."""
        b = self._buf[: self._n_buf]
        return {c: b[:, i].copy() for i, c in enumerate(_METRIC_COLUMNS)}

    def close(self) -> dict[str, Path]:
        """Finish the files: flight.csv, flight.npz (from the streamed rows), events.txt."""
        out: dict[str, Path] = {}
        if self.log_dir is None:
            return out
        if self._events is not None:
            self._events.close()
            self._events = None
            out["events"] = self.log_dir / "events.txt"
        cols = self._cols or self.columns
        if self._csv is not None:
            self._csv.close()
            self._rows.close()
            self._csv = self._rows = self._writer = None
        elif not (self.log_dir / "flight.csv").exists():
            with open(self.log_dir / "flight.csv", "w", newline="") as fh:
                csv.writer(fh).writerow(cols)
        raw = self.log_dir / "flight.rows"
        npz = self.log_dir / "flight.npz"
        n = raw.stat().st_size // (8 * len(cols)) if raw.exists() else 0  # whole rows only
        if n:
            data = np.memmap(raw, dtype="<f8", mode="r", shape=(n, len(cols)))
            np.savez_compressed(npz, **{c: np.array(data[:, i]) for i, c in enumerate(cols)})
            del data
        else:
            np.savez_compressed(npz, **{c: np.zeros(0) for c in cols})
        raw.unlink(missing_ok=True)
        out.update({"npz": npz, "csv": self.log_dir / "flight.csv"})
        return out

    def save(self, log_dir: Path) -> dict[str, Path]:
        """Compatibility: close the streamed files (``log_dir`` must be the one given)."""
        if self.log_dir is None or Path(log_dir) != self.log_dir:
            raise ValueError("FlightLog.save: rows are only kept when log_dir is given")
        return self.close()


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
    """Write ``summary.json`` atomically (temp file + rename; NaN / inf become null)."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(json_clean(summary), indent=2, sort_keys=False) + "\n")
    os.replace(tmp, path)
