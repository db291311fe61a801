"""Robustness sweep plumbing: grid, the concurrent.futures and Ray back-ends, writers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl_plant import sweep as sw


def test_grid_is_the_cartesian_product_and_validates():
    pts = sw.grid(["se3", "smc"], [0.8, 1.3], [1.0], [0.0, 3.0], [0.05, 0.1])
    assert len(pts) == 2 * 2 * 1 * 2 * 2
    assert pts[0] == sw.SweepPoint("se3", 0.8, 1.0, 0.0, 0.05)
    with pytest.raises(ValueError, match="unknown controller 'nope'"):
        sw.grid(["nope"])
    with pytest.raises(ValueError, match="mass"):
        sw.grid(["se3"], mass=[0.0])
    with pytest.raises(ValueError, match="wind_n"):
        sw.grid(["se3"], wind_n=[math.nan])


def _tiny_points():
    return [
        sw.SweepPoint("se3", 1.0, 1.0, 0.0, 0.076),
        sw.SweepPoint("smc-nn-plus", 1.2, 1.0, 1.0, 0.05),
    ]


def _check(results, points):
    assert [r.point for r in results] == points  # order of the input
    for r in results:
        assert r.stable and r.status == "ok"
        assert len(r.reach_s) == 3


@pytest.mark.timeout(120)
def test_concurrent_futures_path_runs_and_reports_progress():
    points = _tiny_points()
    seen = []
    results = sw.run_sweep(
        points, duration_s=4.0, workers=2, progress=lambda d, n, r: seen.append((d, n))
    )
    _check(results, points)
    assert seen == [(1, 2), (2, 2)]
    # the in-process path gives the very same (deterministic) answers
    serial = sw.run_sweep(points, duration_s=4.0, workers=1)
    assert [r.reach_s for r in serial] == [r.reach_s for r in results]


@pytest.mark.timeout(180)
def test_ray_path_on_a_local_instance():
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        points = _tiny_points()
        seen = []
        results = sw.run_sweep(
            points,
            duration_s=4.0,
            ray_address="auto",  # already initialised: used as is
            progress=lambda d, n, r: seen.append(d),
        )
        _check(results, points)
        assert seen == [1, 2]
    finally:
        ray.shutdown()


def test_run_point_reports_a_broken_point_as_data():
    res = sw.run_point(sw.SweepPoint("se3", 1.0, 1.0, 0.0, 0.076), scenario="no-such-scenario")
    assert not res.stable and res.status.startswith("error:")


def _fake_results():
    out = []
    for name in ("a", "b"):
        for m in (0.8, 1.3):
            for w in (0.0, 3.0):
                ok = not (name == "b" and w == 3.0)
                out.append(
                    sw.SweepResult(
                        sw.SweepPoint(name, m, 1.0, w, 0.076),
                        "ok" if ok else "diverged",
                        ok,
                        ok,
                        (1.0, 1.5, 2.0) if ok else (None, None, None),
                        0.001 if ok else math.nan,
                    )
                )
    return out


def test_writers(tmp_path):
    res = _fake_results()
    md = sw.markdown_table(res)
    assert "| a | 4 | 4 | 4 | 2.00 |" in md
    assert "| b | 4 | 2 | 2 | 2.00 |" in md
    assert "| 0.8 | 1/1 | 0/1 |" in md  # b at wind 3 N is out of band
    csv_path = sw.write_csv(res, tmp_path / "s.csv")
    rows = csv_path.read_text().splitlines()
    assert len(rows) == 1 + len(res) and rows[0].startswith("controller,mass_scale")
    back = sw.read_csv(csv_path)
    assert [r.point for r in back] == [r.point for r in res]
    assert [r.in_band for r in back] == [r.in_band for r in res]
    assert sw.markdown_table(back) == md
    png = sw.write_heatmap(res, tmp_path / "s.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_gust_recovery_metrics():
    t = np.arange(0.0, 10.0, 0.01)
    err = np.where((t >= 5.0) & (t < 6.0), 0.1, 0.0)
    pos = np.zeros((t.size, 3))
    ref = np.zeros((t.size, 3))
    ref[:, 0] = err
    rec = sw.gust_recovery(t, pos, ref, 5.0)
    assert rec.peak_m == pytest.approx(0.1)
    assert rec.recover_s == pytest.approx(1.0, abs=0.011)
    assert rec.iae_m_s == pytest.approx(0.1, abs=0.002)


def test_ablation_variants_switch_each_flag_alone():
    from autopilot.control.smc_nn_plus import FLAGS

    variants = dict(sw.ablation_variants())
    for f in FLAGS:
        assert variants[f"full - {f[4:]}"] == {f: 0.0}
        on_alone = variants[f"base + {f[4:]}"]
        assert on_alone[f] == 1.0 and sum(on_alone.values()) == 1.0
    assert variants["full - antiwindup, tilt 12 deg"]["use_antiwindup"] == 0.0
