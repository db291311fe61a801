"""Reference generation (pure): exact step, smooth goto/takeoff, piecewise-linear path."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from autopilot import frames
from autopilot.mission import MissionReference, load_mission, load_mission_text
from autopilot.mission.schema import Home

REPO = Path(__file__).resolve().parent.parent
MISSIONS = REPO / "config" / "missions"


def _norm(v):
    return math.sqrt(sum(x * x for x in v))


def _close(a, b, tol=1e-9):
    return all(abs(x - y) <= tol for x, y in zip(a, b, strict=True))


def test_step_is_exact_jump_from_pre_step_hold():
    ref = MissionReference(load_mission(MISSIONS / "step.yaml"))
    onset = ref.step_onset_s
    hold = ref.pre_step_hold
    assert onset is not None and hold is not None
    assert hold.t_onset_s == onset
    assert _close(hold.pos_enu_m, (0.0, 0.0, 2.0))
    assert hold.yaw_rad == 0.0
    # takeoff 2 m at 1 m/s peak (min-jerk, T = 1.875 * 2 / 1) then 10 s hover
    assert hold.t_start_s == pytest.approx(3.75)
    assert onset == pytest.approx(13.75)
    before = ref.sample(onset - 1e-9)
    after = ref.sample(onset)
    assert _close(before.pos_enu_m, (0.0, 0.0, 2.0))
    assert _close(after.pos_enu_m, (1.0, 1.0, 5.0))
    for r in (before, after, ref.sample(onset + 10.0)):
        assert r.vel_enu_m_s == (0.0, 0.0, 0.0)
        assert r.acc_enu_m_s2 == (0.0, 0.0, 0.0)
        assert r.yaw_rad == 0.0
    assert _close(ref.sample(onset + 24.999).pos_enu_m, (1.0, 1.0, 5.0))
    # then the landing descends from (1, 1, 5) to the ground
    end = ref.sample(ref.duration_s)
    assert _close(end.pos_enu_m, (1.0, 1.0, 0.0))
    assert ref.duration_s == pytest.approx(13.75 + 25.0 + 1.875 * 5.0 / 0.5)


def test_start_position_shifts_takeoff_and_relative_step():
    ref = MissionReference(load_mission(MISSIONS / "step.yaml"), start_pos_enu_m=(3.0, 4.0, 0.0))
    assert _close(ref.pre_step_hold.pos_enu_m, (3.0, 4.0, 2.0))
    assert _close(ref.sample(ref.step_onset_s).pos_enu_m, (4.0, 5.0, 5.0))


def _check_derivatives(ref, t0, t1, n=2000):
    """Velocity/acceleration must be the derivatives of position and yaw (central diff)."""
    h = 1e-6
    for k in range(1, n):
        t = t0 + (t1 - t0) * k / n
        a, b, c = ref.sample(t - h), ref.sample(t), ref.sample(t + h)
        for i in range(3):
            assert (c.pos_enu_m[i] - a.pos_enu_m[i]) / (2 * h) == pytest.approx(
                b.vel_enu_m_s[i], abs=1e-5
            )
            assert (c.vel_enu_m_s[i] - a.vel_enu_m_s[i]) / (2 * h) == pytest.approx(
                b.acc_enu_m_s2[i], abs=1e-4
            )
        assert (c.yaw_rad - a.yaw_rad) / (2 * h) == pytest.approx(b.yaw_rate_rad_s, abs=1e-5)


def test_takeoff_min_jerk_is_smooth_with_peak_speed():
    ref = MissionReference(load_mission(MISSIONS / "step.yaml"))
    _check_derivatives(ref, 0.0, 3.75, n=300)
    peak = max(ref.sample(3.75 * k / 1000).vel_enu_m_s[2] for k in range(1001))
    assert peak == pytest.approx(1.0, rel=1e-4)
    for t in (0.0, 3.75):  # zero velocity and acceleration at both ends
        r = ref.sample(t)
        assert _norm(r.vel_enu_m_s) < 1e-12 and _norm(r.acc_enu_m_s2) < 1e-12


GOTO = """
version: 1
name: g
frame: local_enu
defaults: {cruise_speed_m_s: 2.0, yaw_deg: 10.0}
items:
  - takeoff: {altitude_m: 1.0}
  - goto: {position: [4.0, 3.0, 1.0], yaw_deg: -20.0}
  - goto: {position: [4.0, 3.0, 1.0], yaw_deg: 170.0}
  - goto: {position: [4.0, 3.0, 1.0], yaw_deg: -170.0, speed_m_s: 1.0}
"""


def test_goto_min_jerk_and_shortest_yaw_turn():
    ref = MissionReference(load_mission_text(GOTO, "g.yaml"))
    segs = ref.segments
    g = segs[1]
    assert g.shape == "min_jerk"
    assert g.t1_s - g.t0_s == pytest.approx(1.875 * 5.0 / 2.0)
    _check_derivatives(ref, g.t0_s, g.t1_s, n=300)
    mid = ref.sample(0.5 * (g.t0_s + g.t1_s))
    assert _norm(mid.vel_enu_m_s) == pytest.approx(2.0, rel=1e-9)  # peak at half time
    assert ref.sample(g.t1_s).yaw_rad == pytest.approx(math.radians(-20.0))
    # pure turn -20 -> 170 deg is the shorter -170 deg turn (to -190 unwrapped)
    turn = segs[2]
    assert turn.yaw1_rad == pytest.approx(math.radians(-190.0))
    assert turn.t1_s - turn.t0_s == pytest.approx(1.875 * math.radians(170.0))
    # -190 (= 170) -> -170 is +20 deg, not -340: yaw stays continuous (unwrapped)
    last = segs[3]
    assert last.yaw1_rad - last.yaw0_rad == pytest.approx(math.radians(20.0))
    assert ref.final_yaw_rad == pytest.approx(math.radians(-170.0))


def test_track_path_is_continuous_piecewise_linear_at_speed():
    m = load_mission(MISSIONS / "track.yaml")
    ref = MissionReference(m)
    path = m.items[2]
    lin = [s for s in ref.segments if s.shape == "linear"]
    assert len(lin) == len(path.points)
    assert ref.step_onset_s == pytest.approx(lin[0].t0_s)
    for s, pt in zip(lin, path.points, strict=True):
        assert _close(s.p1_enu_m, pt)
        mid = ref.sample(0.5 * (s.t0_s + s.t1_s))
        assert _norm(mid.vel_enu_m_s) == pytest.approx(0.8, rel=1e-12)
        assert mid.acc_enu_m_s2 == (0.0, 0.0, 0.0)
    for a, b in zip(lin, lin[1:], strict=False):  # contiguous in time and space
        assert a.t1_s == b.t0_s and a.p1_enu_m == b.p0_enu_m
    # position never jumps: max displacement over dt is bounded by speed * dt
    dt = 0.01
    t = lin[0].t0_s
    prev = ref.sample(t).pos_enu_m
    while t < lin[-1].t1_s:
        t += dt
        cur = ref.sample(t).pos_enu_m
        assert _norm(tuple(c - p for c, p in zip(cur, prev, strict=True))) <= 0.8 * dt + 1e-9
        prev = cur
    # abrupt direction change at a corner
    v_before = ref.sample(lin[0].t1_s - 1e-6).vel_enu_m_s
    v_after = ref.sample(lin[0].t1_s + 1e-6).vel_enu_m_s
    assert _norm(tuple(a - b for a, b in zip(v_after, v_before, strict=True))) > 0.5


def test_local_ned_survey_converted_through_frames():
    m = load_mission(MISSIONS / "survey.yaml")
    ref = MissionReference(m)
    goto = ref.segments[1]
    assert _close(goto.p1_enu_m, frames.ned_to_enu((0.0, 0.0, -5.0)))
    lin = [s for s in ref.segments if s.shape == "linear"]
    assert _close(lin[0].p1_enu_m, (0.0, 10.0, 5.0))  # 10 m north = ENU y
    # compass heading 0 (north) is psi = +90 deg in ENU
    assert ref.sample(1.0).yaw_rad == pytest.approx(math.pi / 2)
    assert ref.final_yaw_rad == pytest.approx(0.0)  # heading 90 (east) = psi 0
    assert _close(ref.final_pos_enu_m, (0.0, 0.0, 0.0))  # rtl lands at home


def test_global_mission_needs_home_and_converts():
    m = load_mission(MISSIONS / "global_square.yaml")
    with pytest.raises(ValueError, match="home"):
        MissionReference(m)
    home = Home(47.3977, 8.5456, 500.0)
    ref = MissionReference(m, home=home)
    p = ref.segments[1].p1_enu_m
    ned = frames.geodetic_to_ned(47.3980, 8.5456, 510.0, 47.3977, 8.5456, 500.0)
    assert _close(p, frames.ned_to_enu(ned), 1e-9)
    assert p[1] == pytest.approx(33.36, abs=0.05) and abs(p[0]) < 1e-6


def test_airborne_needs_start_and_sample_rejects_nonfinite():
    text = (
        "version: 1\nname: a\nframe: local_enu\nstart: airborne\n"
        "items:\n  - hover: {duration_s: 1}\n"
    )
    m = load_mission_text(text, "a.yaml")
    with pytest.raises(ValueError, match="airborne"):
        MissionReference(m)
    ref = MissionReference(m, start_pos_enu_m=(1.0, 2.0, 3.0))
    assert ref.pre_step_hold is None and ref.step_onset_s is None
    assert ref.sample(-5.0).pos_enu_m == (1.0, 2.0, 3.0)
    assert ref.sample(99.0).pos_enu_m == (1.0, 2.0, 3.0)
    with pytest.raises(ValueError):
        ref.sample(float("nan"))
    with pytest.raises(ValueError):
        MissionReference(m, start_pos_enu_m=(0.0, float("inf"), 0.0))


def test_track_scenario_names_track_mission():
    """The `track` scenario and track.yaml give identical references (by construction)."""
    from sitl_plant.scenario import load_scenario

    sc = load_scenario(str(REPO / "config" / "scenarios" / "track.yaml"))
    path, mission = Path(sc.mission_path).resolve(), sc.mission
    assert path == (MISSIONS / "track.yaml").resolve()
    a = MissionReference(mission)
    b = MissionReference(load_mission(MISSIONS / "track.yaml"))
    assert a.step_onset_s == b.step_onset_s and a.duration_s == b.duration_s
    for k in range(0, 700):
        assert a.sample(0.1 * k) == b.sample(0.1 * k)
