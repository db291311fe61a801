"""`autopilot demo` (the README's first command): SITL subprocess + flight + comparison + plots."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from conftest import REPO

pytestmark = [pytest.mark.e2e, pytest.mark.slow]


@pytest.mark.timeout(200)
def test_demo_flies_compares_and_plots(tmp_path):
    out = tmp_path / "demo"
    r = subprocess.run(
        [sys.executable, "-m", "autopilot.cli", "demo", "--log", str(out), "--timeout", "150"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=190,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    # the table: MAVLink loop, in-process and Table 4.3 side by side
    assert "MAVLink loop" in r.stdout and "in-process" in r.stdout and "Table 4.3" in r.stdout
    assert "4.750" in r.stdout and "4.328" in r.stdout and "3.240" in r.stdout
    # self-explanatory: a legend, the verdict, where the logs and plots are
    assert "MAVLink loop = this flight" in r.stdout and "ideal sensors, ground truth" in r.stdout
    assert "flight OK: exit 0 (OK), landed and disarmed" in r.stdout
    assert "plots in " in r.stdout and "position.png" in r.stdout
    assert "[demo] 1/3 starting the bundled SITL" in r.stderr
    cmp = json.loads((out / "comparison.json").read_text())
    assert cmp["flight_exit_code"] == 0
    assert cmp["in_process"]["z"]["reach_s"] > 0
    # the flight ran through the whole mission on the vehicle clock (no wall-clock
    # duration is asserted: a loaded machine makes the lockstep flight slower, not wrong)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["sim_time_s"] >= summary["onset_s"] + 20.0
    assert cmp["wall_time_s"] > 0
    for name in ("position.png", "attitude.png", "thrust.png", "alpha.png"):
        assert (out / "plots" / name).stat().st_size > 10_000
    assert (out / "flight.tlog").stat().st_size > 0 and (out / "summary.json").exists()


def test_demo_table_formats_missing_values():
    from autopilot.commands.demo import comparison_table

    t = comparison_table(None, {"x": {"reach_s": 4.47}}, "smc-nn")
    assert "4.470" in t and "4.750" in t and "-" in t


def test_demo_refuses_a_bad_controller_before_starting_anything(tmp_path, capsys):
    import argparse

    from autopilot.commands import demo

    args = argparse.Namespace(
        controller="nope", log=str(tmp_path), realistic=False, timeout=10.0, json=False
    )
    assert demo.main(args) == 2
    assert "unknown controller 'nope'" in capsys.readouterr().err
    assert not (tmp_path / "sitl.log").exists()


@pytest.mark.timeout(60)
def test_demo_exits_non_zero_and_says_why_when_the_sitl_dies(tmp_path, capsys, monkeypatch):
    """GIVEN a SITL that dies at once THEN the demo says so (with its log), the table shows
    no flight, and the exit status is the flight's failure (NO_VEHICLE), not 0."""
    import argparse
    from dataclasses import replace

    import autopilot.daemon
    from autopilot.commands import demo
    from autopilot.link.offboard import ExitCode, HandoverConfig

    dead = [sys.executable, "-c", "import sys; print('plant failed to start'); sys.exit(3)"]
    monkeypatch.setattr(demo, "sitl_command", lambda *a, **k: dead)
    monkeypatch.setattr(demo, "in_process_metrics", lambda *a, **k: None)
    real_cfg = autopilot.daemon.DaemonConfig

    def short_cfg(**kw):  # wait 1 s for a heartbeat instead of 10
        return replace(real_cfg(**kw), handover=replace(HandoverConfig(), heartbeat_timeout_s=1.0))

    monkeypatch.setattr(autopilot.daemon, "DaemonConfig", short_cfg)
    args = argparse.Namespace(
        controller="smc-nn", log=str(tmp_path), realistic=False, timeout=30.0, json=False
    )
    assert demo.main(args) == ExitCode.NO_VEHICLE
    out, err = capsys.readouterr()
    assert "the SITL exited early (status 3)" in err and "plant failed to start" in err
    assert "flight FAILED: exit 3 (NO_VEHICLE)" in out and "sitl.log" in out
    assert "MAVLink loop: no metrics" in out
