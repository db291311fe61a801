"""Every registered controller stays stable on every scenario file in config/scenarios/.

In-process closed loop (:func:`sitl_plant.simulate.simulate`, ideal sensors), one run per
(controller, scenario) pair with the scenario's own duration. Stable means:

* the run ends ``"ok"`` (no divergence: position error < 50 m, tilt < 90 deg, no invalid
  command);
* the attitude the position loop *commands* keeps |phi_d|, |theta_d| within the
  controller's own tilt limit (the 12 deg of the thesis for smc / smc-nn / pid, the
  ``tilt_max_deg`` of its gains for se3 and smc-nn-plus);
* the *flown* |phi|, |theta| stay within ``ATTITUDE_OVERSHOOT`` x that limit (the attitude
  loop may overshoot its command in a transient; the worst measured is pid and se3 on
  ``track``, 1.25 x);
* the error never exceeds the largest excursion of the reference from the hold point
  plus 1 m (a step of (1, 1, 3) m starts with a 3.3 m error; nothing may run away);
* the vehicle has settled when the run ends (every scenario ends on a hold of >= 5 s):
  speed below 0.1 m/s over the last second (a bounded steady offset, such as the thesis
  SMC's under wind, is allowed; a drift or a limit cycle is not).

The whole file runs 25 simulations, about 15-25 s on 2 cores.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from autopilot.config import load_quad_config
from autopilot.control.registry import controller_names, make_controller
from sitl_plant.scenario import load_scenario
from sitl_plant.simulate import simulate

SCENARIO_DIR = Path(__file__).resolve().parents[1] / "config" / "scenarios"
SCENARIOS = sorted(SCENARIO_DIR.glob("*.yaml"))

#: Allowed ratio of the flown |phi|, |theta| to the controller's tilt limit.
ATTITUDE_OVERSHOOT = 1.3
#: Largest speed [m/s] in the last second of a run (the vehicle holds a point there).
SETTLED_SPEED_M_S = 0.1


def _tilt_limit_rad(ctrl) -> float:
    """The tilt limit [rad] the controller's position loop applies to phi_d, theta_d."""
    pos = ctrl.position
    for name in ("tilt_max_rad", "_tilt"):
        value = getattr(pos, name, None)
        if value is not None:
            return float(value)
    raise AssertionError(f"{ctrl.name}: no tilt limit found on its position loop")


@pytest.fixture(scope="module")
def quad():
    return load_quad_config()


def test_every_scenario_file_is_covered():
    assert SCENARIOS, f"no scenario files in {SCENARIO_DIR}"
    assert "track" in {p.stem for p in SCENARIOS}


@pytest.mark.slow
@pytest.mark.timeout(120)
@pytest.mark.parametrize("scenario_path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
@pytest.mark.parametrize("name", controller_names())
def test_controller_is_stable_on_scenario(quad, name, scenario_path):
    scenario = load_scenario(str(scenario_path))
    ctrl = make_controller(name, quad)
    limit = _tilt_limit_rad(ctrl)
    res = simulate(scenario, quad, ctrl)
    log = res.log
    assert res.status == "ok", f"{name} on {scenario.name}: {res.message}"
    assert log.t_s[-1] >= scenario.duration_s - 0.01

    cmd = np.abs(log.att_ref_rad[:, :2]).max()
    assert cmd <= limit + 1e-9, f"commanded {math.degrees(cmd):.2f} deg"
    flown = np.abs(log.euler_rad[:, :2]).max()
    assert flown <= ATTITUDE_OVERSHOOT * limit, (
        f"flown {math.degrees(flown):.2f} deg > {ATTITUDE_OVERSHOOT} x "
        f"{math.degrees(limit):.1f} deg"
    )

    err = np.linalg.norm(log.ref_pos_enu_m - log.pos_enu_m, axis=1)
    excursion = np.linalg.norm(log.ref_pos_enu_m - np.asarray(res.hold_enu_m), axis=1).max()
    assert err.max() <= excursion + 1.0, f"error {err.max():.2f} m"

    last = log.t_s >= log.t_s[-1] - 1.0
    speed = np.linalg.norm(log.vel_enu_m_s[last], axis=1).max()
    assert speed < SETTLED_SPEED_M_S, f"still moving at {speed:.3f} m/s at the end"
    assert np.all(np.isfinite(log.thrust_n)) and np.all(np.isfinite(log.torque_flu_n_m))
