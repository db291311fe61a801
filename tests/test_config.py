"""The airframe/gains loader: valid file loads; every bad input names file, line and key."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from conftest import CONFIG

from autopilot.config import load_quad_config
from autopilot.yamlio import ConfigError

GOOD = (CONFIG / "quad_thesis.yaml").read_text()


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "quad.yaml"
    p.write_text(text)
    return p


def _error(tmp_path: Path, text: str) -> ConfigError:
    with pytest.raises(ConfigError) as exc:
        load_quad_config(_write(tmp_path, text))
    return exc.value


def _line_of(text: str, needle: str) -> int:
    for i, line in enumerate(text.splitlines(), start=1):
        if needle in line:
            return i
    raise AssertionError(needle)


def test_shipped_config_is_the_thesis_airframe(quad_config):
    af = quad_config.airframe
    assert af.mass_kg == 1.023 and af.inertia_kg_m2 == (0.0095, 0.0095, 0.0186)
    assert af.c_t_n_per_rpm2 == 1.4865e-07 and af.arm_length_m == 0.2223
    # Hover is about 4108 rpm per rotor because C_T is per rpm^2 (errata).
    assert af.hover_omega_rpm == pytest.approx(4108.3, abs=0.5)
    assert af.motor.omega_max_rpm == pytest.approx(9034.6, abs=0.1)
    assert af.max_thrust_n / af.weight_n == pytest.approx(4.84, abs=0.01)
    assert quad_config.smc.z.beta == 14.8 and quad_config.smc.x.alpha == 0.2
    assert quad_config.limits.tilt_max_deg == 12.0


def test_unknown_key_named_with_line_and_suggestion(tmp_path):
    text = GOOD.replace("  mass_kg: 1.023", "  mass_kgg: 1.023")
    err = _error(tmp_path, text)
    msgs = [str(i) for i in err.issues]
    line = _line_of(text, "mass_kgg")
    assert any(
        f"quad.yaml:{line}:3: airframe.mass_kgg: unknown key; did you mean 'mass_kg'?" in m
        for m in msgs
    ), msgs
    # the missing key is reported too
    assert any("airframe.mass_kg: missing required key" in m for m in msgs)


def test_non_physical_mass(tmp_path):
    text = GOOD.replace("mass_kg: 1.023", "mass_kg: -1.0")
    err = _error(tmp_path, text)
    line = _line_of(text, "mass_kg: -1.0")
    assert f":{line}:12: airframe.mass_kg: expected a value greater than 0.0, got -1.0" in str(err)


def test_non_physical_time_constant(tmp_path):
    text = GOOD.replace("time_constant_s: 0.076", "time_constant_s: 0")
    err = _error(tmp_path, text)
    assert "airframe.motor.time_constant_s: expected a value greater than 0.0" in str(err)


def test_wrong_type_and_wrong_length(tmp_path):
    text = GOOD.replace("arm_length_m: 0.2223", "arm_length_m: long").replace(
        "[0.0095, 0.0095, 0.0186]", "[0.0095, 0.0095]"
    )
    err = str(_error(tmp_path, text))
    assert "airframe.arm_length_m: expected a number, got str 'long'" in err
    assert "airframe.inertia_kg_m2: expected a list of 3, got 2" in err


def test_nan_and_bad_choice(tmp_path):
    text = GOOD.replace("c_h_nm_per_rpm2: 2.9250e-09", "c_h_nm_per_rpm2: .nan").replace(
        "activation: tanh", "activation: relu"
    )
    err = str(_error(tmp_path, text))
    assert "airframe.c_h_nm_per_rpm2: expected a finite number, got nan" in err
    assert "nn.activation: expected one of 'tanh', 'sigmoid', got 'relu'" in err


def test_cannot_lift_itself(tmp_path):
    err = str(_error(tmp_path, GOOD.replace("mass_kg: 1.023", "mass_kg: 10.0")))
    assert "cannot lift" in err


@pytest.mark.parametrize(
    ("mutate", "expect"),
    [
        (lambda t: t + "\nname: again\n", "duplicate key (first at line"),
        (lambda t: t.replace("  mass_kg", "\tmass_kg", 1), "tab character in indentation"),
        (lambda t: "a: &x [1]\nb: *x\n", "aliases"),
        (lambda t: t.replace("smc:", "smc: [", 1), "YAML syntax error"),
    ],
)
def test_unreadable_yaml(tmp_path, mutate, expect):
    err = _error(tmp_path, mutate(GOOD))
    assert expect in str(err)
    assert str(err).startswith(str(tmp_path / "quad.yaml") + ":")


def test_non_utf8_and_oversized(tmp_path):
    p = tmp_path / "quad.yaml"
    p.write_bytes(b"name: x\nairframe: \xff\n")
    with pytest.raises(ConfigError, match=r"quad.yaml:2:1: <root>: not valid UTF-8"):
        load_quad_config(p)
    p.write_bytes(b"#" * (1 << 20) + b"\n")
    with pytest.raises(ConfigError, match="limit is 1 MiB"):
        load_quad_config(p)


def test_missing_file():
    with pytest.raises(ConfigError, match="cannot read file") as exc:
        load_quad_config("/nonexistent/quad.yaml")
    assert exc.value.unreadable


def test_overrides_are_validated(quad_config):
    cfg = load_quad_config(CONFIG / "quad_thesis.yaml", ["smc.x.alpha=0.5", "nn.a=2"])
    assert cfg.smc.x.alpha == 0.5 and cfg.nn.a == 2.0
    with pytest.raises(ConfigError, match="smc.x.alpah: unknown key; did you mean 'alpha'"):
        load_quad_config(CONFIG / "quad_thesis.yaml", ["smc.x.alpah=0.5"])
    with pytest.raises(ConfigError, match="expected a value greater than 0.0"):
        load_quad_config(CONFIG / "quad_thesis.yaml", ["airframe.mass_kg=0"])
    # a bad value given on the command line is located there, not in the file
    with pytest.raises(ConfigError) as exc:
        load_quad_config(CONFIG / "quad_thesis.yaml", ["smc.x.beta=fast"])
    assert str(exc.value) == (
        "--set smc.x.beta=fast:1:1: smc.x.beta: expected a number, got str 'fast'"
    )


def test_motor_model_inverse(quad_config):
    m = quad_config.airframe.motor
    for u in (0.0, 0.25, 0.5, 1.0):
        assert m.throttle_from_omega(m.omega_from_throttle(u)) == pytest.approx(u)
    assert m.omega_from_throttle(math.nan) == m.omega_b_rpm
    assert m.omega_from_throttle(2.0) == m.omega_max_rpm
