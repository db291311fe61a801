"""PX4's own log of a flight (ULog, ``.ulg``): its attitude setpoint and attitude.

PX4's logger writes ``vehicle_attitude`` (the estimate, ``q`` FRD->NED, w,x,y,z) and
``vehicle_attitude_setpoint`` (``q_d``, what the attitude controller was asked to hold:
our SET_ATTITUDE_TARGET in OFFBOARD, or PX4's position controller otherwise), both stamped
in microseconds of PX4's boot clock -- the clock of ``time_boot_ms`` in its MAVLink
telemetry, which is the ``t_s`` column of our ``flight.npz``. So the two logs share a time
axis. PX4 SITL writes a ULog only while armed by default (``SDLOG_MODE`` 0).

Read with ``pyulog`` (the PX4 project's parser).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from autopilot.frames import euler_zyx_from_quat

ATTITUDE = "vehicle_attitude"
SETPOINT = "vehicle_attitude_setpoint"


class UlogError(ValueError):
    """A ULog that cannot be read or lacks the attitude topics; one-line message."""


@dataclass(frozen=True, slots=True)
class Px4Attitude:
    """PX4's attitude view of a flight.

    Attributes
    ----------
    t_s : ndarray, shape (N,)
        ``vehicle_attitude`` time [s], PX4 boot clock.
    euler_ned_rad : ndarray, shape (N, 3)
        Roll, pitch, yaw [rad] of the estimate (FRD->NED, ZYX).
    t_sp_s : ndarray, shape (M,)
        ``vehicle_attitude_setpoint`` time [s], PX4 boot clock.
    euler_sp_ned_rad : ndarray, shape (M, 3)
        Roll, pitch, yaw [rad] of the setpoint ``q_d``.
    source : str
        The ULog file.
    """

    t_s: np.ndarray
    euler_ned_rad: np.ndarray
    t_sp_s: np.ndarray
    euler_sp_ned_rad: np.ndarray
    source: str


def _euler_rows(q: np.ndarray) -> np.ndarray:
    return np.array([euler_zyx_from_quat(tuple(map(float, row))) for row in q]).reshape(-1, 3)


def _topic(ulog, name: str, field: str, path: Path) -> tuple[np.ndarray, np.ndarray]:
    try:
        ds = next(d for d in ulog.data_list if d.name == name and d.multi_id == 0)
    except StopIteration:
        raise UlogError(f"{path}: no {name} topic in the log") from None
    try:
        q = np.column_stack([ds.data[f"{field}[{i}]"] for i in range(4)]).astype(float)
    except KeyError:
        raise UlogError(f"{path}: {name} has no {field}[0..3] fields") from None
    t = np.asarray(ds.data["timestamp"], dtype=float) * 1e-6
    ok = np.all(np.isfinite(q), axis=1) & (np.linalg.norm(q, axis=1) > 0.5)
    return t[ok], _euler_rows(q[ok])


def read_px4_attitude(path: str | Path) -> Px4Attitude:
    """PX4's attitude and attitude setpoint from a ULog file (raises :class:`UlogError`)."""
    from pyulog import ULog

    p = Path(path)
    if not p.is_file():
        raise UlogError(f"{p}: no such ULog file")
    try:
        ulog = ULog(str(p), [ATTITUDE, SETPOINT])
    except Exception as exc:  # pyulog raises plain Exceptions on bad files
        raise UlogError(f"{p}: not a readable ULog ({exc})") from None
    t, e = _topic(ulog, ATTITUDE, "q", p)
    t_sp, e_sp = _topic(ulog, SETPOINT, "q_d", p)
    return Px4Attitude(t, e, t_sp, e_sp, str(p))


__all__ = ["Px4Attitude", "UlogError", "read_px4_attitude"]
