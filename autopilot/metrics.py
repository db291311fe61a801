"""Step / tracking metrics of a logged flight (pure functions of numpy arrays).

All metrics are measured from the onset ``t_onset_s`` of the step (or path), so the same
mission flown through the MAVLink loop, starting anywhere, gives comparable numbers.
Per axis (x, y, z, ENU), with e(t) = x_ref(t) - x(t):

``reach_s`` [s]
    Time from the onset to the *last entry* into the band |e| <= ``band_m`` (0.02 m, the
    thesis's "error accuracy") after which the band holds until the end of the log.
    This is the thesis's reaching time, equal to its settling time (Table 4.3). 0.0 if
    the band holds from the onset on; ``None`` if the last sample is outside the band.
``overshoot_pct`` [%]
    Largest excursion past the final reference, in the direction of the commanded
    displacement d = x_ref(end) - x_hold (x_hold: the position held just before the
    onset), as a percentage of |d|. ``None`` if |d| < ``band_m`` (no step on that axis).
``sse_m`` [m]
    Steady-state error: mean |e| over the last ``sse_window_s`` (1 s) of the log.
``rms_m`` [m]
    RMS of e from the onset to the end (tracking error).

Also ``max_tilt_deg``: the largest |phi| or |theta| [deg] over the whole log, i.e. the
quantity the thesis limits to +-12 deg (section 5.2). (The angle between body z and
inertial z, :func:`tilt_deg`, is larger when both are tilted: 16.9 deg at 12/12 deg.)
And the chattering index of U2, U3, U4:

``chattering`` [N m/s]
    Total variation per second of each torque after the onset,
    sum |U(k+1) - U(k)| / (t_end - t_onset). A smooth step response gives a few
    hundredths of N m/s; a bang-bang chatter at the rotor limit gives orders more.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

AXES = ("x", "y", "z")
TORQUES = ("U2", "U3", "U4")


@dataclass(frozen=True, slots=True)
class AxisMetrics:
    """Metrics of one axis (see module docstring for definitions and units)."""

    reach_s: float | None
    overshoot_pct: float | None
    sse_m: float
    rms_m: float

    def as_dict(self) -> dict[str, float | None]:
        """JSON-ready mapping."""
        return {
            "reach_s": self.reach_s,
            "overshoot_pct": self.overshoot_pct,
            "sse_m": self.sse_m,
            "rms_m": self.rms_m,
        }


@dataclass(frozen=True, slots=True)
class FlightMetrics:
    """Metrics of a whole flight.

    Attributes
    ----------
    axes : dict[str, AxisMetrics]
        Keys "x", "y", "z".
    max_tilt_deg : float
        Largest |phi| or |theta| [deg].
    chattering : dict[str, float]
        Keys "U2", "U3", "U4": total variation per second [N m/s].
    """

    axes: dict[str, AxisMetrics]
    max_tilt_deg: float
    chattering: dict[str, float]


def reach_time(t_s: np.ndarray, err_m: np.ndarray, t_onset_s: float, band_m: float) -> float | None:
    """Last entry into |err| <= band that holds to the end, relative to ``t_onset_s`` [s].

    Parameters
    ----------
    t_s, err_m : ndarray, shape (N,)
        Sample times [s] and errors [m]; only samples with t >= t_onset_s count.
    """
    mask = t_s >= t_onset_s
    t = t_s[mask]
    e = np.abs(err_m[mask])
    if t.size == 0 or not np.all(np.isfinite(e)):
        return None
    outside = np.nonzero(e > band_m)[0]
    if outside.size == 0:
        return 0.0
    last = int(outside[-1])
    if last == t.size - 1:
        return None
    # rounded to 1 ns: the difference of two sample times, not 3.4859999999999998 s
    return round(float(t[last + 1] - t_onset_s), 9)


def axis_metrics(
    t_s: np.ndarray,
    pos_m: np.ndarray,
    ref_m: np.ndarray,
    t_onset_s: float,
    hold_m: float,
    band_m: float = 0.02,
    sse_window_s: float = 1.0,
) -> AxisMetrics:
    """Metrics of one axis.

    Parameters
    ----------
    t_s : ndarray, shape (N,)
        Times [s], increasing.
    pos_m, ref_m : ndarray, shape (N,)
        Position and reference [m] on this axis.
    t_onset_s : float
        Step / path onset [s].
    hold_m : float
        Position [m] held just before the onset (the reference there).
    """
    err = ref_m - pos_m
    after = t_s >= t_onset_s
    if not np.any(after):
        raise ValueError("the log ends before the onset")
    e_after = err[after]
    reach = reach_time(t_s, err, t_onset_s, band_m)
    target = float(ref_m[-1])
    d = target - hold_m
    if abs(d) < band_m:
        overshoot = None
    else:
        past = (pos_m[after] - target) * math.copysign(1.0, d)
        overshoot = max(0.0, float(np.max(past))) / abs(d) * 100.0
    last = t_s >= t_s[-1] - sse_window_s
    sse = float(np.mean(np.abs(err[last])))
    rms = float(np.sqrt(np.mean(e_after * e_after)))
    return AxisMetrics(reach, overshoot, sse, rms)


def tilt_deg(euler_rad: np.ndarray) -> np.ndarray:
    """Tilt [deg] = acos(cos phi cos theta) for rows (phi, theta, psi), shape (N, 3)."""
    c = np.cos(euler_rad[:, 0]) * np.cos(euler_rad[:, 1])
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def chattering_index(t_s: np.ndarray, u: np.ndarray, t_onset_s: float) -> float:
    """Total variation per second [unit/s] of ``u`` (shape (N,)) after the onset."""
    mask = t_s >= t_onset_s
    uu = u[mask]
    tt = t_s[mask]
    if uu.size < 2 or tt[-1] <= tt[0]:
        return 0.0
    return float(np.sum(np.abs(np.diff(uu))) / (tt[-1] - tt[0]))


def flight_metrics(
    t_s: np.ndarray,
    pos_enu_m: np.ndarray,
    ref_enu_m: np.ndarray,
    euler_rad: np.ndarray,
    torque_flu_n_m: np.ndarray,
    t_onset_s: float,
    hold_enu_m: tuple[float, float, float],
    band_m: float = 0.02,
    torque_t_s: np.ndarray | None = None,
) -> FlightMetrics:
    """All metrics of a flight.

    Parameters
    ----------
    t_s : ndarray, shape (N,)
        Times [s] of the state samples.
    pos_enu_m, ref_enu_m, euler_rad : ndarray, shape (N, 3)
        Position [m], reference [m], (phi, theta, psi) [rad].
    torque_flu_n_m : ndarray, shape (M, 3)
        Commanded (U2, U3, U4) [N m], sampled at ``torque_t_s`` (default ``t_s``).
    t_onset_s : float
        Onset [s].
    hold_enu_m : 3 floats
        Position held before the onset [m], ENU.
    """
    axes = {
        name: axis_metrics(t_s, pos_enu_m[:, i], ref_enu_m[:, i], t_onset_s, hold_enu_m[i], band_m)
        for i, name in enumerate(AXES)
    }
    tt = t_s if torque_t_s is None else torque_t_s
    chat = {
        name: chattering_index(tt, torque_flu_n_m[:, i], t_onset_s)
        for i, name in enumerate(TORQUES)
    }
    max_tilt = float(np.degrees(np.max(np.abs(euler_rad[:, :2])))) if len(euler_rad) else 0.0
    return FlightMetrics(axes, max_tilt, chat)


# ---------------------------------------------------------------------------- product loop
@dataclass(frozen=True, slots=True)
class StepAxis:
    """Step figures of one axis against fixed hold and target positions (product loop).

    Attributes
    ----------
    overshoot_pct : float | None
        Largest excursion past the target in the direction of the step d = target - hold,
        as a percentage of |d| [%]; None if |d| < ``band_m`` (no step on that axis).
    settle_s : float | None
        Time [s] from the onset to the last entry into |target - pos| <= ``band_m`` that
        holds to the end of the window; 0.0 if it holds from the onset; None if the last
        sample is outside the band.
    hold_rms_m : float | None
        RMS of (pos - hold) [m] over the ``hold_window_s`` before the onset; None if the
        log has no sample there.
    sse_m : float
        Mean |target - pos| [m] over the last ``sse_window_s`` of the window.
    """

    overshoot_pct: float | None
    settle_s: float | None
    hold_rms_m: float | None
    sse_m: float

    def as_dict(self) -> dict[str, float | None]:
        """JSON-ready mapping."""
        return {
            "overshoot_pct": self.overshoot_pct,
            "settle_s": self.settle_s,
            "hold_rms_m": self.hold_rms_m,
            "sse_m": self.sse_m,
        }


def step_hold_metrics(
    t_s: np.ndarray,
    pos_enu_m: np.ndarray,
    t_onset_s: float,
    hold_enu_m: tuple[float, float, float],
    target_enu_m: tuple[float, float, float],
    t_end_s: float | None = None,
    band_m: float = 0.10,
    hold_window_s: float = 8.0,
    sse_window_s: float = 1.0,
    euler_rad: np.ndarray | None = None,
) -> dict[str, object]:
    """The product-loop step figures of issue 10, one function for every flight log.

    Parameters
    ----------
    t_s : ndarray, shape (N,)
        Sample times [s], increasing, any clock (the onset and end are in the same one).
    pos_enu_m : ndarray, shape (N, 3)
        Position [m], ENU, in the frame of ``hold_enu_m`` and ``target_enu_m``.
    t_onset_s : float
        Step onset [s].
    hold_enu_m, target_enu_m : 3 floats
        Position held before the step and the step's target [m], ENU.
    t_end_s : float | None
        End of the evaluation window [s] (default: the last sample).
    band_m : float
        Settling band [m] (0.10 m in issue 10).
    hold_window_s : float
        Length [s] of the hold window just before the onset.
    euler_rad : ndarray, shape (N, 3) | None
        (phi, theta, psi) [rad] at ``t_s``; gives ``max_tilt_deg`` (the angle between body
        z and the vertical, :func:`tilt_deg`) over [onset - hold_window_s, t_end_s].

    Returns
    -------
    dict with ``axes`` ({"x", "y", "z"} -> :class:`StepAxis`) and ``max_tilt_deg``
    (None without ``euler_rad``).
    """
    t = np.asarray(t_s, dtype=float)
    p = np.asarray(pos_enu_m, dtype=float)
    if t.ndim != 1 or p.shape != (t.size, 3):
        raise ValueError(f"expected t (N,) and pos (N, 3), got {t.shape} and {p.shape}")
    t_end = float(t[-1]) if t_end_s is None else float(t_end_s)
    win = (t >= t_onset_s) & (t <= t_end)
    if not np.any(win):
        raise ValueError("the log holds nothing between the onset and the end")
    hold_win = (t >= t_onset_s - hold_window_s) & (t < t_onset_s)
    tw = t[win]
    axes: dict[str, StepAxis] = {}
    for i, name in enumerate(AXES):
        target = float(target_enu_m[i])
        hold = float(hold_enu_m[i])
        x = p[win, i]
        err = target - x
        settle = reach_time(tw, err, t_onset_s, band_m)
        d = target - hold
        if abs(d) < band_m:
            overshoot = None
        else:
            past = (x - target) * math.copysign(1.0, d)
            overshoot = max(0.0, float(np.max(past))) / abs(d) * 100.0
        if np.any(hold_win):
            h = p[hold_win, i] - hold
            hold_rms = float(np.sqrt(np.mean(h * h)))
        else:
            hold_rms = None
        last = tw >= tw[-1] - sse_window_s
        sse = float(np.mean(np.abs(err[last])))
        axes[name] = StepAxis(overshoot, settle, hold_rms, sse)
    max_tilt = None
    if euler_rad is not None:
        e = np.asarray(euler_rad, dtype=float)
        m = (t >= t_onset_s - hold_window_s) & (t <= t_end)
        if np.any(m):
            max_tilt = float(np.max(tilt_deg(e[m])))
    return {"axes": axes, "max_tilt_deg": max_tilt}
