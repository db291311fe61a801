"""The safety supervisor (autopilot/supervisor.py): every branch, with NaN / inf inputs.

Pure: no clock, no socket; the tests call ``update(t_s, Observation)`` and the
plausibility functions directly.
"""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from autopilot.link.offboard import ExitCode, Phase, Stream
from autopilot.supervisor import (
    LinkIdentity,
    LinkVerdict,
    Observation,
    PlausibilityLimits,
    Supervisor,
    SupervisorConfig,
    Verdict,
    attitude_problem,
    clock_problem,
    default_latency_limit_s,
    delay_margin_s,
    position_problem,
)

NAN, INF = math.nan, math.inf
LIM = PlausibilityLimits()
Q0 = (1.0, 0.0, 0.0, 0.0)
Z3 = (0.0, 0.0, 0.0)


def ob(**kw) -> Observation:
    """A healthy in-mission observation, with overrides."""
    base = dict(
        phase=Phase.MISSION,
        armed=True,
        telemetry_ready=True,
        telemetry_age_s=0.01,
        vehicle_t_s=10.0,
        altitude_m=2.0,
        pos_rel_enu_m=(0.0, 0.0, 2.0),
        ref_rel_enu_m=(0.0, 0.0, 2.0),
        output_valid=True,
    )
    base.update(kw)
    return Observation(**base)


# ============================================================================ plausibility
@pytest.mark.parametrize(
    ("pos", "vel", "why"),
    [
        ((NAN, 0, 0), Z3, "non-finite"),
        ((INF, 0, 0), Z3, "non-finite"),
        (Z3, (0, -INF, 0), "non-finite"),
        (Z3, (21.0, 0, 0), "speed"),
        ((1001.0, 0, 0), Z3, "from home"),
        ((1e30, 0, 0), Z3, "from home"),
    ],
)
def test_position_absolute_limits(pos, vel, why):
    assert why in position_problem(LIM, pos, vel, Z3, None, 1.0)


def test_position_jump_velocity_jump_and_time():
    prev = (1.0, Z3, Z3)
    assert position_problem(LIM, (0.5, 0, 0), Z3, Z3, prev, 1.01) == ""  # 0.7 m allowed
    assert "position jump" in position_problem(LIM, (0.8, 0, 0), Z3, Z3, prev, 1.01)
    assert position_problem(LIM, (0.8, 0, 0), Z3, Z3, prev, 1.02) == ""  # 0.9 m allowed
    assert "velocity jump" in position_problem(LIM, Z3, (1.5, 0, 0), Z3, prev, 1.01)
    assert "not increasing" in position_problem(LIM, Z3, Z3, Z3, prev, 1.0)
    assert "non-finite" in position_problem(LIM, Z3, Z3, Z3, prev, NAN)
    assert position_problem(LIM, (999.0, 0, 0), Z3, None, None, 1.0) == ""  # no home yet


@pytest.mark.parametrize(
    ("q", "rate", "why"),
    [
        ((NAN, 0, 0, 0), Z3, "non-finite"),
        ((1, 0, 0, 0), (INF, 0, 0), "non-finite"),
        ((2.0, 0, 0, 0), Z3, "quaternion norm"),
        ((1.0011, 0, 0, 0), Z3, "quaternion norm"),
        ((0.9989, 0, 0, 0), Z3, "quaternion norm"),
        ((0.0, 0, 0, 0), Z3, "quaternion norm"),
        ((1.0, 0, 0, 0), (0, 0, 25.0), "body rate"),
    ],
)
def test_attitude_absolute_limits(q, rate, why):
    assert why in attitude_problem(LIM, q, rate, None, 1.0)


def test_attitude_within_tolerance_jump_and_time():
    assert attitude_problem(LIM, (1.0009, 0, 0, 0), Z3, None, 1.0) == ""
    yaw = 1.0  # rad: 20 rad/s * 0.01 s + 0.3 = 0.5 allowed
    q = (math.cos(yaw / 2), 0, 0, math.sin(yaw / 2))
    assert "attitude jump" in attitude_problem(LIM, q, Z3, (1.0, Q0), 1.01)
    assert attitude_problem(LIM, q, Z3, (1.0, Q0), 1.04) == ""
    assert "not increasing" in attitude_problem(LIM, Q0, Z3, (1.0, Q0), 0.99)


def test_clock_problem_branches():
    assert clock_problem(LIM, -INF, 5.0) == ("", False)  # first sample
    assert clock_problem(LIM, 5.0, 5.01) == ("", False)
    assert clock_problem(LIM, 5.0, 5.0) == ("duplicate or reordered sample", False)
    assert clock_problem(LIM, 5.0, 4.5)[1] is False  # reordered, < 1 s
    why, fault = clock_problem(LIM, 5.0, 3.9)
    assert fault and "went back 1.10 s" in why
    why, fault = clock_problem(LIM, 5.0, 7.5)
    assert fault and "leapt 2.50 s forward" in why
    assert clock_problem(LIM, 5.0, NAN) == ("non-finite time", True)
    assert clock_problem(LIM, 5.0, INF)[1] is True


def test_limits_refuse_nonsense_configuration():
    for bad in (0.0, -1.0, NAN, INF):
        with pytest.raises(ValueError):
            PlausibilityLimits(max_speed_m_s=bad)


# ============================================================================ latency limit
def test_delay_margin_matches_the_closed_form_and_simulation():
    tau = delay_margin_s(1.3, 14.8)
    assert tau == pytest.approx(0.0927, abs=2e-4)
    # check the margin on the loop itself: |L(j w_c)| = 1 and the phase condition
    p, k = 1.3 + 14.8, 1.3 * 14.8
    wc = math.sqrt(0.5 * (p * p + math.sqrt(p**4 + 4 * k * k)))
    assert abs(complex(k, p * wc) / (-(wc**2))) == pytest.approx(1.0)
    assert default_latency_limit_s([(0.2, 2.2), (0.22, 2.2), (1.3, 14.8)]) == pytest.approx(
        0.75 * tau
    )
    for bad in ((0, 1), (1, NAN), (-1, 2), (INF, 1)):
        with pytest.raises(ValueError):
            delay_margin_s(*bad)


def test_delay_margin_is_the_instability_point_of_the_delayed_loop():
    """Integrate e'' = -(a+b) e'(t-tau) - a b e(t-tau): stable just below tau_d, not above."""
    a, b = 1.3, 14.8
    tau_d = delay_margin_s(a, b)

    def peak_late(tau: float) -> float:
        dt = 1e-4
        n_delay = int(round(tau / dt))
        e, v = [1.0] * (n_delay + 1), [0.0] * (n_delay + 1)
        for _ in range(int(6.0 / dt)):
            acc = -(a + b) * v[-1 - n_delay] - a * b * e[-1 - n_delay]
            v.append(v[-1] + acc * dt)
            e.append(e[-1] + v[-1] * dt)
        tail = e[-int(1.0 / dt) :]
        return max(abs(x) for x in tail)

    assert peak_late(0.9 * tau_d) < peak_late(1.1 * tau_d)
    assert peak_late(1.1 * tau_d) > 1.0  # growing oscillation
    assert peak_late(0.75 * tau_d) < 1e-2  # the guard's limit: still decaying


# ============================================================================ link identity
def test_link_identity_lock_and_counts():
    li = LinkIdentity()
    assert li.classify(("1.2.3.4", 5), 9, 9) is LinkVerdict.ACCEPT  # before the lock
    li.lock(("127.0.0.1", 14580), 1, 1)
    assert li.locked
    assert li.classify(("127.0.0.1", 14580), 1, 1) is LinkVerdict.ACCEPT
    assert li.classify(("127.0.0.1", 40000), 1, 1) is LinkVerdict.FOREIGN
    assert li.classify(("127.0.0.1", 14580), 1, 2) is LinkVerdict.OTHER_IDS
    assert li.classify(("127.0.0.1", 14580), 77, 191) is LinkVerdict.OTHER_IDS
    assert (li.dropped_foreign_address, li.dropped_other_ids) == (1, 2)
    serial = LinkIdentity()
    serial.lock(None, 1, 1)  # no addresses: ids only
    assert serial.classify(None, 1, 1) is LinkVerdict.ACCEPT
    assert serial.classify(None, 2, 1) is LinkVerdict.OTHER_IDS


# ============================================================================ supervisor
def test_healthy_flight_flies():
    s = Supervisor()
    for k in range(100):
        assert s.update(k * 0.01, ob(vehicle_t_s=10 + k * 0.01)).verdict is Verdict.FLY


@pytest.mark.parametrize("phase", [Phase.CONNECT, Phase.HANDSHAKE, Phase.ABORTING, Phase.DONE])
def test_other_phases_are_not_supervised(phase):
    d = Supervisor().update(100.0, ob(phase=phase, telemetry_age_s=INF, clock_fault="x"))
    assert d.verdict is Verdict.FLY


def test_send_failure_aborts_after_its_limit_but_not_once_handed_back():
    s = Supervisor()
    assert s.update(1.2, ob(send_failing_since_s=1.0)).verdict is Verdict.FLY
    d = s.update(1.31, ob(phase=Phase.LANDING, send_failing_since_s=1.0))
    assert d.verdict is Verdict.FLY  # AUTO.LAND already has the vehicle
    d = s.update(1.31, ob(send_failing_since_s=1.0))
    assert d.verdict is Verdict.ABORT and d.code == ExitCode.LINK_LOST and d.stream is Stream.OFF


def test_landing_phase_only_checks_the_link():
    s = Supervisor()
    d = s.update(5.0, ob(phase=Phase.LANDING, telemetry_age_s=INF, clock_fault="back"))
    assert d.verdict is Verdict.FLY


def test_stale_hold_resume_and_abort():
    s = Supervisor()
    d = s.update(0.0, ob(telemetry_age_s=0.31))
    assert d.verdict is Verdict.HOLD and "holding level" in d.events[0]
    d = s.update(0.1, ob(telemetry_age_s=0.5))
    assert d.verdict is Verdict.HOLD and not d.events  # the event once
    d = s.update(0.2, ob(telemetry_age_s=0.01))
    assert d.verdict is Verdict.FLY and "resuming" in d.events[0]
    d = s.update(0.3, ob(telemetry_age_s=1.01, altitude_m=2.0))
    assert d.verdict is Verdict.ABORT and d.code == ExitCode.LINK_LOST
    assert d.mode == "AUTO.LOITER" and d.stream is Stream.OFF
    assert s.update(0.4, ob(phase=Phase.ABORTING)).verdict is Verdict.FLY  # once


def test_stale_abort_lands_when_low_and_uses_link_loss_mode():
    s = Supervisor(SupervisorConfig(link_loss_mode="AUTO.LAND"))
    assert s.update(0.0, ob(telemetry_age_s=INF)).mode == "AUTO.LAND"
    s = Supervisor()
    assert s.update(0.0, ob(telemetry_age_s=2.0, altitude_m=0.3)).mode == "AUTO.LAND"
    assert Supervisor().update(0, ob(telemetry_age_s=2.0, altitude_m=NAN)).mode == "AUTO.LOITER"


def test_not_ready_telemetry_is_not_stale():
    d = Supervisor().update(0.0, ob(phase=Phase.PRESTREAM, telemetry_ready=False))
    assert d.verdict is Verdict.FLY


def test_clock_fault_in_flight_aborts_before_flight_reanchors():
    d = Supervisor().update(0.0, ob(clock_fault="vehicle clock went back 5.00 s"))
    assert d.verdict is Verdict.ABORT and d.code == ExitCode.FLIGHT_ABORTED
    assert d.mode == "AUTO.LOITER" and "went back" in d.reason
    d = Supervisor().update(0.0, ob(phase=Phase.PRESTREAM, armed=False, clock_fault="back"))
    assert d.verdict is Verdict.REANCHOR and "before the flight" in d.events[0]
    d = Supervisor().update(0.0, ob(phase=Phase.ARM, armed=True, clock_fault="back"))
    assert d.verdict is Verdict.ABORT  # armed in the ARM phase counts as flying


def test_implausible_streak():
    s = Supervisor()
    assert s.update(1.5, ob(rejecting_since_s=1.0)).verdict is Verdict.FLY
    d = s.update(1.51, ob(rejecting_since_s=1.0))
    assert d.verdict is Verdict.ABORT and d.code == ExitCode.TELEMETRY_IMPLAUSIBLE
    assert d.stream is Stream.HOLD


def test_latency_guard_window_min_and_disable():
    s = Supervisor(SupervisorConfig(latency_limit_s=0.05, latency_window=3))
    for lat in (0.2, 0.2, 0.01, 0.2, 0.2):  # one good measurement resets the window
        assert s.update(0, ob(latency_s=lat)).verdict is Verdict.FLY
    d = s.update(0, ob(latency_s=0.06))
    assert d.verdict is Verdict.ABORT and d.code == ExitCode.LATENCY and "limit 50 ms" in d.reason
    s = Supervisor(SupervisorConfig(latency_limit_s=INF, latency_window=1))
    assert s.update(0, ob(latency_s=1e9)).verdict is Verdict.FLY
    s = Supervisor(SupervisorConfig(latency_window=1))
    assert s.update(0, ob(latency_s=None)).verdict is Verdict.FLY
    assert s.update(0, ob(latency_s=INF)).verdict is Verdict.ABORT


def test_latency_before_arming_is_an_abort_too():
    s = Supervisor(SupervisorConfig(latency_window=1))
    d = s.update(0, ob(phase=Phase.PRESTREAM, armed=False, altitude_m=0.0, latency_s=0.2))
    assert d.verdict is Verdict.ABORT and d.code == ExitCode.LATENCY
    assert d.mode == "AUTO.LAND"  # below 0.5 m (the hand-over refuses before flight anyway)


def test_invalid_output_streak_in_vehicle_time():
    s = Supervisor()
    assert s.update(0, ob(output_valid=False, vehicle_t_s=10.0)).verdict is Verdict.FLY
    assert s.update(0, ob(output_valid=None, vehicle_t_s=10.3)).verdict is Verdict.FLY
    assert s.update(0, ob(output_valid=False, vehicle_t_s=10.5)).verdict is Verdict.FLY
    d = s.update(0, ob(output_valid=False, vehicle_t_s=10.51))
    assert d.verdict is Verdict.ABORT and d.code == ExitCode.CONTROLLER_FAULT
    s = Supervisor()
    s.update(0, ob(output_valid=False, vehicle_t_s=10.0))
    s.update(0, ob(output_valid=True, vehicle_t_s=10.4))  # valid resets
    assert s.update(0, ob(output_valid=False, vehicle_t_s=10.6)).verdict is Verdict.FLY


def test_pre_mission_phases_skip_output_fence_and_tracking():
    s = Supervisor()
    far = (1e3, 0.0, 0.0)
    d = s.update(0, ob(phase=Phase.OFFBOARD, armed=False, pos_rel_enu_m=far, output_valid=False))
    assert d.verdict is Verdict.FLY


class Fence:
    max_altitude_m = 10.0

    def horizontal_violation(self, e, n):
        return f"outside at {e:.1f},{n:.1f}" if abs(e) > 5.0 or abs(n) > 5.0 else None


@pytest.mark.parametrize(
    ("fence", "pos", "why"),
    [
        (None, (0.0, 0.0, 30.6), "altitude 30.60 m above 30 m"),
        (None, (40.0, 31.0, 1.0), "fence radius 50 m"),
        (None, (NAN, 0.0, 1.0), "non-finite position"),
        (None, (INF, 0.0, 1.0), "non-finite position"),
        (Fence(), (0.0, 0.0, 10.6), "above the fence's 10 m"),
        (Fence(), (5.6, 0.0, 1.0), "outside at 5.1,0.0"),
    ],
)
def test_fence_violations(fence, pos, why):
    s = Supervisor(fence=fence)
    d = s.update(0, ob(pos_rel_enu_m=pos, ref_rel_enu_m=pos))
    assert d.verdict is Verdict.ABORT and d.code == ExitCode.GEOFENCE and why in d.reason
    assert d.mode == "AUTO.LAND" and d.wait_landed


@pytest.mark.parametrize(
    ("fence", "pos"), [(None, (0.0, 0.0, 30.4)), (None, (35.0, 35.0, 1.0)), (Fence(), (5.4, 0, 1))]
)
def test_fence_margin_is_tolerated(fence, pos):
    assert Supervisor(fence=fence).update(0, ob(pos_rel_enu_m=pos, ref_rel_enu_m=pos)).verdict is (
        Verdict.FLY
    )


def test_fence_not_checked_while_holding_on_stale_telemetry():
    s = Supervisor()
    s.update(0, ob(telemetry_age_s=0.5))
    assert s.update(0, ob(telemetry_age_s=0.5, pos_rel_enu_m=(0, 0, 99.0))).verdict is Verdict.HOLD


def test_tracking_window_progress_and_fault():
    s = Supervisor()
    ref = (0.0, 0.0, 3.0)
    stuck = (0.0, 0.0, 0.0)
    t = 10.0
    verdicts = []
    while t < 14.0:
        verdicts.append(s.update(0, ob(vehicle_t_s=t, pos_rel_enu_m=stuck, ref_rel_enu_m=ref)))
        t += 0.01
    aborts = [d for d in verdicts if d.verdict is Verdict.ABORT]
    assert aborts and aborts[0].code == ExitCode.NOT_FOLLOWING
    assert "tracking error 3.00 m" in aborts[0].reason
    assert s.max_track_error_m == pytest.approx(3.0)


def test_tracking_progress_restarts_the_window_and_small_error_clears():
    s = Supervisor()
    # error shrinking 0.5 m/s from 3 m: progress of 0.3 m every 0.6 s: never a fault
    for k in range(500):
        t = 10.0 + k * 0.01
        err = max(0.0, 3.0 - 0.5 * (t - 10.0))
        d = s.update(0, ob(vehicle_t_s=t, pos_rel_enu_m=(0, 0, 3.0 - err), ref_rel_enu_m=(0, 0, 3)))
        assert d.verdict is Verdict.FLY
    assert s.track_anchor is None  # error fell below the bound
    s = Supervisor()
    d = s.update(0, ob(pos_rel_enu_m=(0, 0, NAN), ref_rel_enu_m=(0, 0, 3.0)))
    assert d.verdict is Verdict.ABORT and d.code == ExitCode.GEOFENCE  # non-finite: refused


def test_priority_link_before_stale_before_clock():
    s = Supervisor()
    d = s.update(
        5.0,
        ob(send_failing_since_s=0.0, telemetry_age_s=INF, clock_fault="back", rejecting_since_s=0),
    )
    assert d.code == ExitCode.LINK_LOST and "send failing" in d.reason
    d = Supervisor().update(5.0, ob(telemetry_age_s=INF, clock_fault="back"))
    assert d.code == ExitCode.LINK_LOST and "telemetry lost" in d.reason
    d = Supervisor().update(5.0, ob(clock_fault="back", rejecting_since_s=0.0))
    assert d.code == ExitCode.FLIGHT_ABORTED


@pytest.mark.parametrize(
    "bad",
    [
        {"link_loss_mode": "AUTO.RTL"},
        {"stale_hold_s": 1.0, "stale_abort_s": 0.5},
        {"stale_hold_s": NAN},
        {"latency_limit_s": 0.0},
        {"latency_limit_s": NAN},
        {"latency_window": 0},
        {"tracking_error_m": NAN},
        {"tracking_time_s": INF},
        {"fence_margin_m": -1.0},
    ],
)
def test_config_validation(bad):
    with pytest.raises(ValueError):
        replace(SupervisorConfig(), **bad)


def test_safe_mode():
    s = Supervisor()
    assert s.safe_mode("AUTO.LOITER", 0.49) == "AUTO.LAND"
    assert s.safe_mode("AUTO.LOITER", 0.5) == "AUTO.LOITER"
    assert s.safe_mode("AUTO.LOITER", -INF) == "AUTO.LAND"


# ------------------------------------------------------------------ estimator status
def _est_ob(phase, flags, armed=True, t=10.0):
    return Observation(
        phase=phase, armed=armed, telemetry_ready=True, telemetry_age_s=0.01,
        vehicle_t_s=t, altitude_m=2.0, estimator=(t, flags),
    )  # fmt: skip


def test_estimator_losing_position_in_flight_hands_over_to_land():
    sup = Supervisor()
    assert sup.update(0.0, _est_ob(Phase.MISSION, 831)).verdict is Verdict.FLY
    d = sup.update(0.1, _est_ob(Phase.MISSION, 1))  # attitude only (0x1)
    assert d.verdict is Verdict.ABORT and d.code is ExitCode.ESTIMATOR_FAULT
    assert d.mode == "AUTO.LAND"
    assert d.reason.startswith("vehicle estimator lost horizontal velocity, vertical"), d.reason


def test_estimator_flags_before_the_flight_and_healthy_flags_do_not_abort():
    sup = Supervisor()
    # PX4 before GPS fusion (attitude only) while still disarmed: PX4's own preflight
    # checks refuse the arming; not our fault to report
    assert sup.update(0.0, _est_ob(Phase.PRESTREAM, 1, armed=False)).verdict is Verdict.FLY
    for flags in (831, 895, 47):  # PX4 v1.14.3 SIH, with absolute horizontal, the minimum
        assert sup.update(0.1, _est_ob(Phase.MISSION, flags)).verdict is Verdict.FLY
    assert sup.update(0.2, _est_ob(Phase.MISSION, 47 & ~32)).verdict is Verdict.ABORT


def test_estimator_bad_reports_counts_consecutive_reports():
    sup = Supervisor(SupervisorConfig(estimator_bad_reports=2))
    assert sup.update(0.0, _est_ob(Phase.MISSION, 1)).verdict is Verdict.FLY
    assert sup.update(0.1, _est_ob(Phase.MISSION, 831)).verdict is Verdict.FLY  # recovered
    assert sup.update(0.2, _est_ob(Phase.MISSION, 1)).verdict is Verdict.FLY
    assert sup.update(0.3, _est_ob(Phase.MISSION, 1)).verdict is Verdict.ABORT
    with pytest.raises(ValueError):
        SupervisorConfig(estimator_bad_reports=0)
    off = Supervisor(SupervisorConfig(estimator_needed_flags=0))
    assert off.update(0.0, _est_ob(Phase.MISSION, 0)).verdict is Verdict.FLY
