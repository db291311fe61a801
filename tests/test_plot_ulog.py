"""``autopilot plot LOG --ulog FILE.ulg``: PX4's own view of a flight beside ours.

The daemon flies a short hop against real PX4 SIH (takeoff 1.5 m, hover 2 s, land), PX4
writes its ULog while armed (SDLOG_MODE 0), and the ULog's attitude setpoint must be the
setpoint we sent, its attitude the attitude PX4 reported to us -- on one time axis (PX4's
boot clock). Then the figure is drawn from the files a user would have.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from conftest import REPO

HOP = """\
version: 1
name: hop
frame: local_enu
defaults:
  climb_speed_m_s: 1.0
  land_speed_m_s: 0.7
  controller: {name: smc-nn}
items:
  - takeoff: {altitude_m: 1.5}
  - hover: {duration_s: 2.0}
  - land
"""


def _wrap_deg(a: np.ndarray) -> np.ndarray:
    return (a + 180.0) % 360.0 - 180.0


@pytest.mark.e2e
@pytest.mark.slow
def test_px4_ulog_matches_what_the_daemon_sent_and_is_plotted(px4_sih, tmp_path):
    from autopilot.frames import euler_enu_to_ned, euler_zyx_from_quat
    from autopilot.px4log import read_px4_attitude

    mission = tmp_path / "hop.yaml"
    mission.write_text(HOP)
    log = tmp_path / "log"
    fly = subprocess.run(
        [sys.executable, "-m", "autopilot.cli", "fly", str(mission), "--connect",
         px4_sih.offboard_url, "--sysid", str(px4_sih.sysid), "--log", str(log), "--json"],
        cwd=REPO, capture_output=True, text=True, timeout=240,
    )  # fmt: skip
    assert fly.returncode == 0, fly.stderr[-3000:] + px4_sih.console()[-2000:]
    assert json.loads(fly.stdout)["message"] == "landed and disarmed"
    px4_sih.stop()  # the ULog is closed at disarm; stopping PX4 makes sure of it
    ulogs = px4_sih.ulogs()
    assert ulogs, "PX4 wrote no ULog"
    ulg = ulogs[-1]

    px4 = read_px4_attitude(ulg)
    with np.load(log / "flight.npz") as z:
        ours = {k: z[k] for k in z.files}
    t = ours["t_s"]  # vehicle clock: PX4's time_boot_ms
    q = np.column_stack([ours[f"q_sp_{c}"] for c in "wxyz"])
    sp_ours = np.degrees([euler_zyx_from_quat(tuple(r)) for r in q])
    # 1. PX4's attitude setpoint is the one we sent: each logged sample within the flight
    #    equals one of our setpoints of the 60 ms before it (the one PX4 had received)
    inside = (px4.t_sp_s > t[0] + 0.1) & (px4.t_sp_s < t[-1] - 0.1)
    assert inside.sum() > 40, (px4.t_sp_s[[0, -1]], t[[0, -1]])
    errs = []
    for ts, e in zip(px4.t_sp_s[inside], np.degrees(px4.euler_sp_ned_rad[inside]), strict=True):
        w = (t >= ts - 0.06) & (t <= ts + 0.005)
        if not w.any():
            errs.append(math.inf)
            continue
        errs.append(float(np.min(np.max(np.abs(_wrap_deg(sp_ours[w] - e)), axis=1))))
    errs = np.asarray(errs)
    assert np.median(errs) < 0.05 and np.quantile(errs, 0.9) < 0.5, np.quantile(errs, [0.5, 0.9])
    # 2. PX4's attitude is what it told us (ATTITUDE telemetry), on the same clock
    eu = np.column_stack([ours[f"euler_rad_{a}"] for a in ("phi", "theta", "psi")])
    att_ours = np.degrees([euler_enu_to_ned(tuple(r)) for r in eu])
    att_px4 = np.degrees(px4.euler_ned_rad)
    diffs = [
        _wrap_deg(np.interp(t, px4.t_s, np.unwrap(att_px4[:, i], period=360.0)) - att_ours[:, i])
        for i in range(3)
    ]
    assert max(float(np.median(np.abs(d))) for d in diffs) < 0.5

    # 3. the figure, from the files a user has
    r = subprocess.run(
        [sys.executable, "-m", "autopilot.cli", "plot", str(log), "--ulog", str(ulg)],
        cwd=tmp_path, capture_output=True, text=True, timeout=180,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    png = log / "plots" / "px4_attitude.png"
    assert str(png) in r.stdout.split() and png.stat().st_size > 20_000
    assert r.stderr == ""  # not a terminal: no progress line


def test_plot_ulog_errors_are_one_line(tmp_path):
    bad = tmp_path / "bad.ulg"
    bad.write_bytes(b"not a ulog at all" * 10)
    for arg, what in ((str(bad), "not a readable ULog"), (str(tmp_path / "no.ulg"), "no such")):
        r = subprocess.run(
            [sys.executable, "-m", "autopilot.cli", "plot", str(tmp_path), "--ulog", arg],
            cwd=tmp_path, capture_output=True, text=True, timeout=120,
        )  # fmt: skip
        assert r.returncode == 2, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1 and what in r.stderr, r.stderr
