"""`sitl-plant sim` / `sitl-plant compare` (in process, through the real CLI dispatcher)."""

from __future__ import annotations

import json

import pytest

from sitl_plant.cli import main

SHORT = ["--set", "scenario.duration_s=3.0"]


def test_sim_json_is_one_object_with_the_schema(capsys):
    assert main(["sim", "step", "--controller", "smc", "--json", *SHORT]) == 0
    out = capsys.readouterr().out
    obj = json.loads(out)  # exactly one JSON document on stdout
    assert out.strip().count("\n") == 0
    for key in (
        "scenario",
        "controller",
        "sim_time_s",
        "wall_time_s",
        "metrics",
        "max_tilt_deg",
        "chattering",
    ):
        assert key in obj
    assert obj["scenario"] == "step" and obj["controller"] == "smc"
    assert obj["sim_time_s"] == pytest.approx(3.0) and obj["wall_time_s"] > 0.0
    assert set(obj["metrics"]) == {"x", "y", "z"}
    for axis in obj["metrics"].values():
        assert set(axis) == {"reach_s", "overshoot_pct", "sse_m", "rms_m"}
        assert all(v is None or isinstance(v, float) for v in axis.values())
        assert isinstance(axis["sse_m"], float) and isinstance(axis["rms_m"], float)
    assert isinstance(obj["max_tilt_deg"], float) and 0.0 < obj["max_tilt_deg"] < 12.0
    # 2 s after the step plain SMC has not reached x: reach_s is null
    assert obj["metrics"]["x"]["reach_s"] is None
    assert set(obj["chattering"]) == {"U2", "U3", "U4"}


def test_sim_table_shows_table_4_3_for_step(capsys):
    assert main(["sim", "step", *SHORT]) == 0
    out = capsys.readouterr().out
    assert "Table 4.3 (SMC-NN)" in out and "4.750" in out and "reach x [s]" in out


def test_sim_set_override_reaches_the_controller(capsys):
    assert main(["sim", "step", "--controller", "smc", "--json", *SHORT]) == 0
    base = json.loads(capsys.readouterr().out)
    assert (
        main(["sim", "step", "--controller", "smc", "--json", *SHORT, "--set", "smc.x.alpha=1.5"])
        == 0
    )
    faster = json.loads(capsys.readouterr().out)
    assert faster["metrics"]["x"]["rms_m"] < base["metrics"]["x"]["rms_m"]
    # y is only weakly coupled to x (through U1 and the attitude): nearly unchanged
    assert faster["metrics"]["y"]["rms_m"] == pytest.approx(base["metrics"]["y"]["rms_m"], rel=0.05)


def test_sim_bad_set_names_key(capsys):
    assert main(["sim", "step", "--set", "smc.x.alpah=0.3"]) == 2
    err = capsys.readouterr().err
    assert "smc.x.alpah" in err and "quad_thesis.yaml" in err


def test_sim_unknown_scenario_and_path(capsys, tmp_path):
    assert main(["sim", "nope"]) == 2
    assert "nope" in capsys.readouterr().err
    p = tmp_path / "mine.yaml"
    p.write_text("name: mine\nmission: step\nduration_s: 2.0\ncontroller: pid\n")
    assert main(["sim", str(p), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["scenario"] == "mine"


def test_sim_unknown_controller_rejected():
    with pytest.raises(SystemExit) as ei:
        main(["sim", "step", "--controller", "lqr"])
    assert ei.value.code == 2


def test_compare_prints_one_table(capsys):
    # exit 1 would mean some controller diverged; later controllers (se3, smc-nn-plus) are
    # other engineers', so check ours by their summary lines
    assert main(["compare", "step", *SHORT]) in (0, 1)
    out = capsys.readouterr().out
    for name in ("smc", "smc-nn", "pid"):
        assert any(line.startswith(f"step / {name}: ok") for line in out.splitlines())
    header = next(line for line in out.splitlines() if line.startswith("metric"))
    for name in ("smc", "smc-nn", "pid", "thesis SMC-NN", "thesis SMC"):
        assert name in header


#: Every figure ``--plot`` promises (docs/results.md): Figs 4.2-4.11, 4.15-4.16 (4.12-4.14
#: are 4.4-4.6 on ``track``) and the attitude-reference comparison.
FIGURES = (
    "fig4_02_x_tanh_sigmoid.png",
    "fig4_03_y_tanh_sigmoid.png",
    "fig4_04_x.png",
    "fig4_05_y.png",
    "fig4_06_z.png",
    "fig4_07_euler.png",
    "fig4_08_body_velocity.png",
    "fig4_09_body_rates.png",
    "fig4_10_controls.png",
    "fig4_11_alpha.png",
    "fig4_15_path_3d.png",
    "fig4_16_path_lateral.png",
    "attitude_reference.png",
)


def test_sim_plot_writes_figures(tmp_path, capsys):
    import matplotlib.image as mpimg
    import numpy as np

    assert main(["sim", "step", "--plot", str(tmp_path), "--json", *SHORT]) == 0
    out, err = capsys.readouterr()
    json.loads(out)  # --plot keeps stdout one JSON object
    assert {p.name for p in tmp_path.glob("*.png")} == set(FIGURES)
    for name in FIGURES:
        img = mpimg.imread(tmp_path / name)  # a decodable PNG ...
        assert img.shape[0] > 300 and img.shape[1] > 500, name
        assert float(np.std(img[..., :3])) > 0.01, name  # ... that is not blank
    assert f"wrote {len(FIGURES)} figures" in err


def test_compare_json_has_one_result_per_controller(capsys):
    assert main(["compare", "step", "--json", *SHORT]) in (0, 1)
    out = capsys.readouterr().out
    obj = json.loads(out)
    assert out.strip().count("\n") == 0 and obj["scenario"] == "step"
    by_name = {r["controller"]: r for r in obj["results"]}
    for name in ("smc", "smc-nn", "pid"):
        r = by_name[name]
        assert r["status"] == "ok" and set(r["metrics"]) == {"x", "y", "z"}
        assert isinstance(r["max_tilt_deg"], float) and set(r["chattering"]) == {"U2", "U3", "U4"}


def test_unflyable_scenario_is_a_clear_error_not_a_traceback(capsys, tmp_path):
    # a global mission without home (and without a step/path onset) cannot be simulated
    p = tmp_path / "gs.yaml"
    p.write_text("name: gs\nmission: global_square\nduration_s: 2.0\n")
    for cmd in ("sim", "compare"):
        assert main([cmd, str(p)]) == 2
        err = capsys.readouterr().err
        assert f"sitl-plant {cmd}: cannot fly scenario 'gs': " in err and "home" in err


def test_sim_loop_px4_json(capsys):
    # GIVEN the product loop WHEN sim --loop px4 --json THEN one object, loop "px4", with
    # the closed loop's timing apart from the start-up
    args = ["sim", "step", "--controller", "smc-nn", "--loop", "px4", "--json", "--timing"]
    assert main([*args, *SHORT]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["loop"] == "px4" and out["status"] == "ok"
    assert out["startup_s"] >= 0.0 and out["loop_cpu_s"] > 0.0 and out["wall_time_s"] > 0.0
    assert out["metrics"]["z"]["overshoot_pct"] is not None


def test_sim_loop_px4_table_has_no_thesis_column(capsys):
    assert main(["sim", "step", "--loop", "px4", *SHORT]) == 0
    out = capsys.readouterr().out
    assert "[loop px4]" in out and "Table 4.3" not in out and "start-up" in out


def test_compare_loop_both_has_both_columns(capsys):
    assert main(["compare", "step", "--loop", "both", "--json", *SHORT]) in (0, 1)
    res = json.loads(capsys.readouterr().out)["results"]
    loops = {(r["controller"], r.get("loop", "own")) for r in res}
    assert ("smc-nn", "own") in loops and ("smc-nn", "px4") in loops


def test_sim_unknown_loop_rejected():
    with pytest.raises(SystemExit):
        main(["sim", "step", "--loop", "ardupilot"])
