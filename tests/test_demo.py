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
    cmp = json.loads((out / "comparison.json").read_text())
    assert cmp["flight_exit_code"] == 0
    assert cmp["in_process"]["z"]["reach_s"] > 0
    assert cmp["wall_time_s"] < 120
    for name in ("position.png", "attitude.png", "thrust.png", "alpha.png"):
        assert (out / "plots" / name).stat().st_size > 10_000
    assert (out / "flight.tlog").stat().st_size > 0 and (out / "summary.json").exists()


def test_demo_table_formats_missing_values():
    from autopilot.commands.demo import comparison_table

    t = comparison_table(None, {"x": {"reach_s": 4.47}}, "smc-nn")
    assert "4.470" in t and "4.750" in t and "-" in t
