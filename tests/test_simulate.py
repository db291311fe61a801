"""In-process closed loop: status, log, rates, determinism, failure detection."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from autopilot.control.base import Cascade
from autopilot.control.smc import SmcAttitudeController
from autopilot.frames import quat_to_rotation
from autopilot.types import AttitudeCommand
from autopilot.yamlio import ConfigError
from sitl_plant.scenario import build_environment, load_scenario, scenario_names, with_world
from sitl_plant.simulate import simulate


@pytest.fixture(scope="module")
def short_step():
    return load_scenario("step", ["duration_s=4.0"])


def test_shipped_scenarios_load():
    names = scenario_names()
    for n in ("step", "track", "step-mass120", "step-wind", "step-gust"):
        assert n in names
        s = load_scenario(n)
        assert s.mission.items and s.duration_s > s.lead_s


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (  # unknown key in the world, with a did-you-mean
            "name: x\nmission: step\nduration_s: 5\nworld:\n  mass_scael: 1.2\n",
            r"bad.yaml:5:3: world.mass_scael: unknown key; did you mean 'mass_scale'",
        ),
        (  # unknown top-level key
            "name: x\nmission: step\nduration_s: 5\ncontroler: pid\n",
            r"bad.yaml:4:1: controler: unknown key.*controller",
        ),
        ("name: x\nmission: step\n", r"bad.yaml:1:1: duration_s: .*missing"),
        (
            "name: x\nduration_s: 5\nmission: nosuch\n",
            r"bad.yaml:3:10: mission: no mission 'nosuch'",
        ),
        (
            "name: x\nmission: step\nduration_s: 5\ncontroller: lqr\n",
            r"bad.yaml:4:13: controller: expected one of",
        ),
        (
            "name: x\nmission: step\nduration_s: -5\n",
            r"bad.yaml:3:13: duration_s: expected a value greater than 0",
        ),
    ],
)
def test_scenario_errors_name_file_line_and_key(tmp_path, text, expected):
    bad = tmp_path / "bad.yaml"
    bad.write_text(text)
    with pytest.raises(ConfigError, match=expected):
        load_scenario(str(bad))


def test_unknown_scenario_name():
    with pytest.raises(FileNotFoundError, match="known names: .*step"):
        load_scenario("no-such-scenario")


def test_run_ok_log_and_metrics(quad_config, short_step):
    r = simulate(short_step, quad_config, "smc-nn")
    assert r.status == "ok" and r.sim_time_s == pytest.approx(4.0)
    lg = r.log
    n = len(lg.t_s)
    assert n == 4000
    for arr in (lg.pos_enu_m, lg.euler_rad, lg.vel_flu_m_s, lg.torque_flu_n_m, lg.ref_pos_enu_m):
        assert arr.shape == (n, 3) and np.all(np.isfinite(arr))
    assert lg.omega_cmd_rpm.shape == (n, 4)
    assert "alpha_x" in lg.internals and lg.internals["alpha_x"].shape == (n,)
    # the first lead_s is the pre-step hover; the step to (1, 1, 5) comes at the onset
    assert r.onset_s == pytest.approx(1.0)
    assert lg.pos_enu_m[0] == pytest.approx((0.0, 0.0, 2.0))
    assert lg.ref_pos_enu_m[-1] == pytest.approx((1.0, 1.0, 5.0))
    assert r.metrics is not None and r.metrics.max_tilt_deg <= 12.5
    # body velocity is R^T v (Fig. 4.8), row by row
    assert np.linalg.norm(lg.vel_flu_m_s, axis=1) == pytest.approx(
        np.linalg.norm(lg.vel_enu_m_s, axis=1), rel=1e-9, abs=1e-12
    )
    for k in (0, n // 4, n // 2, n - 1):
        rot = np.array(quat_to_rotation(tuple(lg.q_flu_to_enu[k])))
        assert lg.vel_flu_m_s[k] == pytest.approx(rot.T @ lg.vel_enu_m_s[k], abs=1e-12)


@pytest.mark.parametrize("controller", ["smc", "smc-nn", "pid"])
def test_hover_holds_1_mm_for_9_s(quad_config, controller):
    # GIVEN 9 s of the mission's pre-step hover at (0, 0, 2) m
    s = load_scenario("step", ["lead_s=9.0", "duration_s=9.0"])
    r = simulate(s, quad_config, controller)
    # THEN every controller holds the point within 1 mm
    assert r.status == "ok" and r.log.t_s[-1] < r.onset_s
    assert np.max(np.abs(r.log.pos_enu_m - (0.0, 0.0, 2.0))) < 1e-3


def test_deterministic(quad_config, short_step):
    a = simulate(short_step, quad_config, "smc-nn")
    b = simulate(short_step, quad_config, "smc-nn")
    assert np.array_equal(a.log.pos_enu_m, b.log.pos_enu_m)


def test_lower_control_rate_zero_order_hold(quad_config):
    s = load_scenario("step", ["duration_s=6.0", "control_rate_hz=250.0"])
    r = simulate(s, quad_config, "smc-nn")
    assert r.status == "ok" and len(r.log.t_s) == 1500
    assert np.diff(r.log.t_s) == pytest.approx(0.004)
    assert r.log.pos_enu_m[-1, 2] == pytest.approx(5.0, abs=0.2)


class _InvalidPosition:
    def update(self, t_s, state, reference):
        return AttitudeCommand(0.0, (0.0, 0.0, 0.0), valid=False)

    def reset(self):
        pass

    def internals(self):
        return {}


class _FlipPosition:
    """Commands a huge roll: the vehicle must tip over and be declared diverged."""

    def update(self, t_s, state, reference):
        return AttitudeCommand(10.0, (3.0, 0.0, 0.0))

    def reset(self):
        pass

    def internals(self):
        return {}


def test_invalid_command_stops(quad_config, short_step):
    ctrl = Cascade("bad", _InvalidPosition(), SmcAttitudeController(quad_config))
    r = simulate(short_step, quad_config, ctrl)
    assert r.status == "invalid_command" and r.sim_time_s == 0.0


def test_divergence_detected(quad_config, short_step):
    ctrl = Cascade("flip", _FlipPosition(), SmcAttitudeController(quad_config))
    r = simulate(short_step, quad_config, ctrl)
    assert r.status == "diverged" and 0.0 < r.sim_time_s < 4.0
    assert "t=" in r.message


def test_environment_wind_and_gust():
    s = load_scenario("step-gust")
    env = build_environment(s)
    assert env.disturbance_at(9.99).force_enu_n == (0.0, 0.0, 0.0)
    assert env.disturbance_at(10.0).force_enu_n == (2.0, 0.0, 0.0)
    assert env.disturbance_at(11.0).force_enu_n == (0.0, 0.0, 0.0)
    w = build_environment(with_world(s, wind_force_enu_n=(1.0, 0.0, 0.0)))
    assert w.disturbance_at(10.5).force_enu_n == (3.0, 0.0, 0.0)
    assert w.disturbance_at(0.0).force_enu_n == (1.0, 0.0, 0.0)
    wind = build_environment(load_scenario("step-wind"))
    assert wind.disturbance_at(0.0).force_enu_n == (1.0, 0.0, 0.0)


def test_mass_scaling_unknown_to_controller(quad_config):
    s = load_scenario("step-mass120", ["duration_s=3.0"])
    r = simulate(s, quad_config, "smc")
    heavier = dataclasses.replace(s, world=dataclasses.replace(s.world, mass_scale=1.0))
    r1 = simulate(heavier, quad_config, "smc")
    # before the step the heavier vehicle sags: the controller does not know the mass
    pre = r.log.t_s < r.onset_s
    assert r.log.pos_enu_m[pre, 2][-1] < r1.log.pos_enu_m[pre, 2][-1] - 0.01
