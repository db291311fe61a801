"""Wind, gusts and torque as functions of time; YAML loading through yamlio."""

from __future__ import annotations

import math

import pytest

from autopilot.yamlio import ConfigError, build_dataclass, compose_yaml
from sitl_plant.dynamics import Disturbance
from sitl_plant.environment import Environment, Gust, WindConfig


def _load(text: str) -> WindConfig:
    return build_dataclass(WindConfig, compose_yaml(text, "wind.yaml"), "wind.yaml")


def test_no_config_is_no_disturbance():
    env = Environment()
    for t in (0.0, 5.0, 1e6):
        assert env.disturbance_at(t) == Disturbance()


def test_constant_wind_and_torque_act_from_the_start():
    env = Environment(WindConfig(wind_force_enu_n=(1.0, -2.0, 0.5), torque_flu_n_m=(0, 0, 0.01)))
    for t in (0.0, 3.0, 100.0):
        d = env.disturbance_at(t)
        assert d.force_enu_n == (1.0, -2.0, 0.5) and d.torque_flu_n_m == (0, 0, 0.01)


def test_step_gusts_add_on_top_within_half_open_intervals():
    cfg = WindConfig(
        wind_force_enu_n=(1.0, 0.0, 0.0),
        gusts=(
            Gust(10.0, 1.0, (2.0, 0.0, 0.0)),
            Gust(10.5, 2.0, (0.0, -1.0, 0.0), torque_flu_n_m=(0.0, 0.0, 0.1)),
        ),
    )
    env = Environment(cfg)
    f = lambda t: env.disturbance_at(t).force_enu_n  # noqa: E731
    assert f(9.999) == (1.0, 0.0, 0.0)
    assert f(10.0) == (3.0, 0.0, 0.0)
    assert f(10.7) == (3.0, -1.0, 0.0)
    assert env.disturbance_at(10.7).torque_flu_n_m == (0.0, 0.0, 0.1)
    assert f(11.0) == (1.0, -1.0, 0.0)  # first gust ended (exclusive end)
    assert f(12.5) == (1.0, 0.0, 0.0)
    assert env.disturbance_at(12.5).torque_flu_n_m == (0.0, 0.0, 0.0)
    assert f(math.nan) == (1.0, 0.0, 0.0)


def test_one_minus_cosine_gust_is_smooth_and_peaks_mid_way():
    env = Environment(WindConfig(gusts=(Gust(2.0, 1.0, (0.0, 4.0, 0.0), shape="1-cos"),)))
    fy = lambda t: env.disturbance_at(t).force_enu_n[1]  # noqa: E731
    assert fy(1.99) == 0.0 and fy(2.0) == 0.0
    assert fy(2.25) == pytest.approx(2.0)
    assert fy(2.5) == pytest.approx(4.0)
    assert fy(2.999) == pytest.approx(0.0, abs=1e-3)
    assert fy(3.0) == 0.0


def test_yaml_loading_with_the_scenario_keys():
    cfg = _load(
        "wind_force_enu_n: [1, 0, 0]\n"
        "torque_flu_n_m: [0, 0, 0.02]\n"
        "gusts:\n"
        "  - {start_s: 10, duration_s: 1, force_enu_n: [2, 0, 0]}\n"
        "  - {start_s: 20, duration_s: 2, force_enu_n: [0, 1, 0], shape: 1-cos}\n"
    )
    assert cfg.wind_force_enu_n == (1.0, 0.0, 0.0)
    assert cfg.gusts[0] == Gust(10.0, 1.0, (2.0, 0.0, 0.0))
    assert cfg.gusts[1].shape == "1-cos"
    assert Environment(cfg).disturbance_at(10.5).force_enu_n == (3.0, 0.0, 0.0)


@pytest.mark.parametrize(
    "text, where",
    [
        ("gusts:\n  - {start_s: 1, duration_s: 0, force_enu_n: [1, 0, 0]}\n", "duration_s"),
        ("gusts:\n  - {start_s: -1, duration_s: 1}\n", "start_s"),
        ("wind_force_enu_n: [1, 0]\n", "wind_force_enu_n"),
        ("gusts:\n  - {start_s: 1, duration_s: 1, shape: square}\n", "shape"),
        ("wind_force: [1, 0, 0]\n", "wind_force"),
    ],
)
def test_bad_yaml_names_the_key(text, where):
    with pytest.raises(ConfigError) as exc:
        _load(text)
    assert where in str(exc.value) and "wind.yaml:" in str(exc.value)


def test_direct_construction_is_validated():
    with pytest.raises(ValueError):
        Gust(0.0, 1.0, (math.nan, 0.0, 0.0))
    with pytest.raises(ValueError):
        WindConfig(wind_force_enu_n=(math.inf, 0.0, 0.0))
