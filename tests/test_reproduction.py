"""Reproduction of Table 4.3 with bands, and PID stability on every scenario.

Bands come from the task (issue "Thesis core"), not from our numbers: SMC-NN reaching
times within +-35 % of Table 4.3, overshoot <= 3 %, SSE <= 0.02 m, tilt <= 12 deg; plain SMC
at least 2.5x slower on x and y. docs/results.md lists the measured values.
"""

from __future__ import annotations

import pytest

from sitl_plant.scenario import load_scenario, scenario_names
from sitl_plant.simulate import simulate

TABLE_4_3_SMC_NN_REACH_S = {"x": 4.750, "y": 4.328, "z": 3.240}


@pytest.fixture(scope="module")
def step_runs():
    from autopilot.config import load_quad_config

    cfg = load_quad_config()
    s = load_scenario("step")
    return {c: simulate(s, cfg, c) for c in ("smc", "smc-nn")}


@pytest.mark.parametrize("axis", ["x", "y", "z"])
def test_smc_nn_step_matches_table_4_3(step_runs, axis):
    r = step_runs["smc-nn"]
    assert r.status == "ok"
    m = r.metrics.axes[axis]
    thesis = TABLE_4_3_SMC_NN_REACH_S[axis]
    assert m.reach_s is not None
    assert 0.65 * thesis <= m.reach_s <= 1.35 * thesis
    assert m.overshoot_pct <= 3.0
    assert m.sse_m <= 0.02


def test_smc_nn_step_tilt(step_runs):
    assert step_runs["smc-nn"].metrics.max_tilt_deg <= 12.0


@pytest.mark.parametrize("axis", ["x", "y"])
def test_plain_smc_is_much_slower(step_runs, axis):
    smc = step_runs["smc"].metrics.axes[axis].reach_s
    nn = step_runs["smc-nn"].metrics.axes[axis].reach_s
    assert step_runs["smc"].status == "ok"
    assert smc is not None and smc >= 2.5 * nn


THESIS_SCENARIOS = ("step", "track", "step-mass120", "step-wind", "step-gust")


def test_every_issue_scenario_is_shipped():
    assert set(THESIS_SCENARIOS) <= set(scenario_names())


@pytest.mark.parametrize("scenario", scenario_names())
def test_pid_is_stable_on_every_scenario(quad_config, scenario):
    r = simulate(load_scenario(scenario), quad_config, "pid")
    assert r.status == "ok"
    m = r.metrics
    # stable: bounded attitude, and back in the band by the end of the step/path item
    assert m.max_tilt_deg < 20.0
    for axis in ("x", "y", "z"):
        assert m.axes[axis].sse_m < 0.02, axis


def test_tanh_reaches_faster_than_sigmoid(quad_config, step_runs):
    # thesis Figs 4.2-4.3: tanh has the faster reaching time
    import dataclasses

    nn = dataclasses.replace(quad_config.nn, activation="sigmoid")
    sig = simulate(load_scenario("step"), dataclasses.replace(quad_config, nn=nn), "smc-nn")
    tanh = step_runs["smc-nn"]
    assert sig.status == "ok"
    for axis in ("x", "y"):
        assert tanh.metrics.axes[axis].reach_s < sig.metrics.axes[axis].reach_s


def test_adaptation_does_not_depend_on_control_rate(quad_config, step_runs):
    # per-second NN form: 250 Hz control gives the 1 kHz reaching times
    slow = simulate(load_scenario("step", ["control_rate_hz=250.0"]), quad_config, "smc-nn")
    fast = step_runs["smc-nn"]
    for axis in ("x", "y", "z"):
        assert slow.metrics.axes[axis].reach_s == pytest.approx(
            fast.metrics.axes[axis].reach_s, abs=0.02
        )


def test_printed_nn_update_shrinks_alpha_and_never_reaches(quad_config, step_runs):
    # docs/results.md: eq. 3.25 as printed drives alpha_x, alpha_y down to their lower
    # bound, so x and y are still far off after the 25 s hold; the corrected rule raises
    # alpha and reaches (the reason the corrected rule is the default).
    import dataclasses

    nn = dataclasses.replace(quad_config.nn, update="printed")
    printed = simulate(load_scenario("step"), dataclasses.replace(quad_config, nn=nn), "smc-nn")
    assert printed.status == "ok"
    internals = printed.log.internals
    corrected = step_runs["smc-nn"].log.internals
    for i, axis in enumerate(("x", "y")):
        alpha = internals[f"alpha_{axis}"]
        assert alpha[-1] == pytest.approx(quad_config.nn.alpha_min[i])
        assert alpha[-1] < alpha[0] and corrected[f"alpha_{axis}"][-1] > alpha[0]
        assert printed.metrics.axes[axis].reach_s is None
        assert printed.metrics.axes[axis].sse_m > 0.1
