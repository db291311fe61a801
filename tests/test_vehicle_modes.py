"""Pure tests of the commander: PX4 mode encoding, arming, mode gating, failsafe, land detector."""

from __future__ import annotations

import pytest

from sitl_plant.vehicle import modes as md
from sitl_plant.vehicle.modes import Commander, FlightMode, LandDetector, Readiness

READY = Readiness(offboard_stream_ok=True, offboard_fresh=True, mission_valid=True)
NO_STREAM = Readiness()


@pytest.mark.parametrize(
    ("mode", "custom"),
    [
        (FlightMode.MANUAL, 65536),
        (FlightMode.ALTCTL, 131072),
        (FlightMode.POSCTL, 196608),
        (FlightMode.OFFBOARD, 393216),
        (FlightMode.STABILIZED, 458752),
        (FlightMode.AUTO_TAKEOFF, 33816576),
        (FlightMode.AUTO_LOITER, 50593792),
        (FlightMode.AUTO_MISSION, 67371008),
        (FlightMode.AUTO_RTL, 84148224),
        (FlightMode.AUTO_LAND, 100925440),
    ],
)
def test_custom_mode_encoding_matches_px4_table(mode, custom):
    assert mode.custom_mode == custom
    assert md.mode_from_custom(custom) is mode
    assert md.mode_from_px4(mode.main, mode.sub) is mode


def test_unknown_px4_modes_decode_to_none_and_auto_without_sub_is_mission():
    assert md.mode_from_px4(9, 0) is None
    assert md.mode_from_px4(4, 99) is None
    assert md.mode_from_px4(4, 0) is FlightMode.AUTO_MISSION


def test_base_mode_matches_the_reference_log():
    # Values PX4 v1.14.3 sent in /work/shared/reference/px4-v1.14.3-sih-offboard.tlog
    assert md.base_mode(FlightMode.AUTO_LOITER, False, False) == 29
    assert md.base_mode(FlightMode.OFFBOARD, False, True) == 17
    assert md.base_mode(FlightMode.OFFBOARD, True, True) == 145
    assert md.base_mode(FlightMode.POSCTL, True, False) == 209
    # notes part B: OFFBOARD with no setpoint yet -> base_mode 1
    assert md.base_mode(FlightMode.OFFBOARD, False, False) == 1
    assert md.system_status(False, False) == 3
    assert md.system_status(True, False) == 4
    assert md.system_status(True, True) == 5


def test_offboard_accepted_disarmed_without_stream_but_arming_refused():
    c = Commander()
    assert c.request_mode(FlightMode.OFFBOARD, NO_STREAM, 0.0) == md.ACCEPTED
    assert c.mode is FlightMode.OFFBOARD
    assert c.arm(NO_STREAM, 0.1) == md.TEMPORARILY_REJECTED
    assert not c.armed
    assert c.counts["arm"] == 1
    assert any("Arming denied" in e.text for e in c.events)
    assert c.arm(READY, 0.2) == md.ACCEPTED
    assert c.armed


def test_switch_into_offboard_while_flying_needs_a_fresh_stream():
    c = Commander()
    assert c.arm(READY, 0.0) == md.ACCEPTED  # AUTO.LOITER
    assert c.request_mode(FlightMode.OFFBOARD, NO_STREAM, 1.0) == md.TEMPORARILY_REJECTED
    assert c.mode is FlightMode.AUTO_LOITER
    assert c.request_mode(FlightMode.OFFBOARD, READY, 1.1) == md.ACCEPTED


def test_arm_checks_estimator_landed_and_mode_requirements():
    c = Commander()
    assert c.arm(Readiness(attitude_valid=False), 0.0) == md.TEMPORARILY_REJECTED
    assert c.arm(Readiness(landed=False), 0.0) == md.TEMPORARILY_REJECTED
    # AUTO.LOITER needs a global position and home
    assert c.arm(Readiness(global_position_valid=False), 0.0) == md.TEMPORARILY_REJECTED
    assert c.arm(Readiness(home_valid=False), 0.0) == md.TEMPORARILY_REJECTED
    assert c.arm(Readiness(), 0.0) == md.ACCEPTED
    assert c.arm(Readiness(), 0.1) == md.ACCEPTED  # already armed: no change


def test_force_arm_still_runs_preflight_checks():
    c = Commander()
    assert c.arm(Readiness(attitude_valid=False), 0.0, force=True) == md.TEMPORARILY_REJECTED


def test_disarm_in_air_refused_unless_forced():
    c = Commander()
    c.arm(READY, 0.0)
    flying = Readiness(landed=False)
    assert c.disarm(flying, 1.0) == md.TEMPORARILY_REJECTED
    assert c.armed
    assert c.disarm(flying, 1.0, force=True) == md.ACCEPTED
    assert not c.armed
    assert c.disarm(flying, 1.1) == md.ACCEPTED  # already disarmed


@pytest.mark.parametrize(
    ("mode", "readiness", "ok"),
    [
        (FlightMode.POSCTL, Readiness(), True),
        (FlightMode.POSCTL, Readiness(local_position_valid=False), False),
        (FlightMode.AUTO_LOITER, Readiness(home_valid=False), False),
        (FlightMode.AUTO_TAKEOFF, Readiness(), True),
        (FlightMode.AUTO_RTL, Readiness(global_position_valid=False), False),
        (FlightMode.AUTO_LAND, Readiness(local_position_valid=False), True),
        (FlightMode.AUTO_LAND, Readiness(attitude_valid=False), False),
        (FlightMode.AUTO_MISSION, Readiness(mission_valid=False), False),
        (FlightMode.AUTO_MISSION, Readiness(mission_valid=True), True),
        # PX4 v1.14.3 SIH: accepted while disarmed without RC (arming is refused, below)
        (FlightMode.MANUAL, Readiness(), True),
        (FlightMode.STABILIZED, Readiness(), True),
        (FlightMode.ACRO, Readiness(), True),
    ],
)
def test_mode_requirements(mode, readiness, ok):
    c = Commander(
        mode=FlightMode.POSCTL if mode is not FlightMode.POSCTL else FlightMode.AUTO_LOITER
    )
    before = c.mode
    res = c.request_mode(mode, readiness, 0.0)
    assert (res == md.ACCEPTED) is ok
    assert c.mode is (mode if ok else before)


@pytest.mark.parametrize("mode", [FlightMode.MANUAL, FlightMode.STABILIZED, FlightMode.ALTCTL])
def test_manual_modes_cannot_be_armed_or_entered_armed_without_rc(mode):
    c = Commander(mode=mode)
    assert c.arm(Readiness(), 0.0) == md.TEMPORARILY_REJECTED
    armed = Commander(mode=FlightMode.POSCTL, armed=True)
    assert armed.request_mode(mode, Readiness(landed=False), 0.0) == md.TEMPORARILY_REJECTED


@pytest.mark.parametrize(
    ("action", "mode"),
    [
        (0, FlightMode.POSCTL),
        (1, FlightMode.ALTCTL),
        (2, FlightMode.AUTO_LAND),
        (3, FlightMode.AUTO_RTL),
        (4, FlightMode.AUTO_LAND),
        (5, FlightMode.AUTO_LOITER),
    ],
)
def test_offboard_loss_takes_com_obl_rc_act(action, mode):
    c = Commander()
    c.request_mode(FlightMode.OFFBOARD, READY, 0.0)
    c.arm(READY, 0.0)
    c.update(Readiness(landed=False, offboard_fresh=True), 0.5, {"COM_OBL_RC_ACT": action})
    assert c.mode is FlightMode.OFFBOARD and not c.failsafe
    c.update(Readiness(landed=False, offboard_fresh=False), 2.0, {"COM_OBL_RC_ACT": action})
    assert c.mode is mode
    assert c.failsafe and c.armed
    assert md.system_status(c.armed, c.failsafe) == md.STATE_CRITICAL
    assert [e.text for e in c.events if e.severity == md.SEV_CRITICAL][-1] == "Failsafe activated"
    # a deliberate mode change clears the failsafe
    assert c.request_mode(FlightMode.AUTO_LAND, Readiness(landed=False), 3.0) == md.ACCEPTED
    assert not c.failsafe


@pytest.mark.parametrize("action", [6, 7])
def test_offboard_loss_terminate_and_disarm(action):
    c = Commander()
    c.request_mode(FlightMode.OFFBOARD, READY, 0.0)
    c.arm(READY, 0.0)
    c.update(Readiness(landed=False, offboard_fresh=False), 2.0, {"COM_OBL_RC_ACT": action})
    assert not c.armed
    assert c.terminated is (action == 6)
    if action == 6:
        assert c.arm(READY, 3.0) == md.TEMPORARILY_REJECTED


def test_offboard_loss_without_position_falls_back_to_land():
    c = Commander()
    c.request_mode(FlightMode.OFFBOARD, READY, 0.0)
    c.arm(READY, 0.0)
    c.update(Readiness(landed=False, offboard_fresh=False, local_position_valid=False), 2.0, {})
    assert c.mode is FlightMode.AUTO_LAND


def test_auto_disarm_after_landing_and_preflight():
    c = Commander()
    c.arm(READY, 0.0)
    p = {"COM_DISARM_LAND": 2.0, "COM_DISARM_PRFLT": 10.0}
    c.update(Readiness(landed=True), 5.0, p)
    assert c.armed  # preflight timer: 10 s
    c.update(Readiness(landed=True), 10.5, p)
    assert not c.armed
    c.arm(READY, 20.0)
    c.update(Readiness(landed=False), 21.0, p)  # took off
    c.update(Readiness(landed=True), 30.0, p)  # touchdown
    c.update(Readiness(landed=True), 31.5, p)
    assert c.armed
    c.update(Readiness(landed=True), 32.1, p)
    assert not c.armed
    assert c.events[-1].text == "Disarmed by landing"


def test_land_detector_lands_after_hold_and_takes_off_on_climb():
    d = LandDetector()
    assert d.update(0.0, False, 0.0, 0.0, 0.0, 0.0, 0.4)
    assert d.update(0.1, True, 0.1, 0.1, 0.0, 0.3, 0.4)  # armed on ground
    assert not d.update(0.2, True, 0.5, 0.6, 0.0, 0.5, 0.4)  # climbed
    # hovering at hover thrust: never landed
    for k in range(100):
        assert not d.update(0.3 + 0.01 * k, True, 5.0, 0.0, 0.0, 0.4, 0.4)
    # still and low thrust for 0.5 s -> landed
    t = 2.0
    while t < 2.49:
        assert not d.update(t, True, 0.0, 0.0, 0.0, 0.1, 0.4)
        t += 0.01
    assert d.update(2.51, True, 0.0, 0.0, 0.0, 0.1, 0.4)
