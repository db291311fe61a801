"""The PX4 inner-loop model against real PX4 v1.14.3, both flying our plant.

``benchmarks/attitude_steps.py --short``: PX4 ``external`` and our virtual Pixhawk fly the
same plant (thesis airframe as quad-X, default sensor noise) through the same
SET_ATTITUDE_TARGET sequence (a 15 deg roll doublet, a 5 deg pitch doublet, a 0.05 thrust
step), in parallel; the attitude responses are measured on each vehicle's clock
(ATTITUDE ``time_boot_ms``). Real PX4 is the judge: the model's 10-90 % rise time must be
within 15 % of PX4's, its overshoot within 15 % of PX4's or 1 percentage point (both
overshoot about 0 here), and the thrust step's climb-rate change within 15 %.
Figures and the full sequence: docs/virtual-pixhawk.md, "Inner loop vs PX4".
"""

from __future__ import annotations

import math
import sys

import pytest
from conftest import REPO
from px4_harness import PX4_DIR, PX4_MISSING

pytestmark = [
    pytest.mark.e2e,
    pytest.mark.skipif(PX4_DIR is None, reason=PX4_MISSING or "PX4 SITL unavailable"),
]

sys.path.insert(0, str(REPO / "benchmarks"))


@pytest.fixture(scope="module")
def px4_attitude_steps(tmp_path_factory):
    import attitude_steps

    rep = attitude_steps.run("both", True, 120.0, tmp_path_factory.mktemp("attitude-steps"))
    assert not rep["errors"], rep["errors"]
    return rep["results"]


@pytest.mark.timeout(200)
@pytest.mark.parametrize("step", ["roll 15", "pitch 5"])
def test_attitude_step_matches_px4(px4_attitude_steps, step):
    px4, ours = px4_attitude_steps["px4"][step], px4_attitude_steps["virtual"][step]
    # PX4's own response is a sane attitude step (the run itself worked)
    assert 0.1 < px4["rise_s"] < 0.5, px4
    assert math.isfinite(ours["rise_s"]), ours
    assert ours["rise_s"] == pytest.approx(px4["rise_s"], rel=0.15), (ours, px4)
    band = max(0.15 * px4["overshoot_pct"], 1.0)
    assert abs(ours["overshoot_pct"] - px4["overshoot_pct"]) <= band, (ours, px4)


@pytest.mark.timeout(200)
def test_thrust_step_matches_px4(px4_attitude_steps):
    px4 = px4_attitude_steps["px4"]["thrust +0.05"]["dvz_0.5s_m_s"]
    ours = px4_attitude_steps["virtual"]["thrust +0.05"]["dvz_0.5s_m_s"]
    assert px4 > 0.3, px4
    assert ours == pytest.approx(px4, rel=0.15)
