"""`autopilot fly` against a hostile vehicle (tests/hostile_vehicle.py) over real UDP.

The daemon is the CLI a user runs; the vehicle is a PX4-like fake that, once airborne,
sends impossible telemetry, jumps its clock, or lets strangers speak for it. Expected
(docs/daemon.md, issue 11): impossible values are never believed and a vehicle that keeps
sending them is handed to LOITER/LAND (exit 14); a clock that goes back or leaps is a
failsafe (exit 1); after the handshake the link hears only the vehicle's address and ids,
so foreign heartbeats, spoofed modes and floods from elsewhere change nothing and a
stranger never receives a setpoint. In every case every SET_ATTITUDE_TARGET the vehicle
received is finite, |q| = 1, thrust in [0, 1], tilt within 12 deg, and the vehicle is left
disarmed or in LOITER/LAND, never armed in OFFBOARD without a stream. Times are the
vehicle's (lockstep: a loaded machine only slows the flight down).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import dataclass

import pytest
from conftest import REPO, free_udp_port
from hostile_vehicle import HostileVehicle

from sitl_plant.proxy import check_attitude_target

pytestmark = [pytest.mark.e2e]

MISSION = REPO / "tests" / "data" / "hostile_hop.yaml"
TILT_MAX_DEG = 12.0


@dataclass
class Outcome:
    rc: int
    summary: dict
    stderr: str
    v: HostileVehicle

    def why(self) -> str:
        return f"rc={self.rc}: {self.summary.get('message')}\n{self.stderr[-2500:]}"


def fly_hostile(tmp_path, attack: str, **kw) -> Outcome:
    port = free_udp_port()
    v = HostileVehicle(port, attack=attack, **kw).start()
    cmd = [
        sys.executable, "-m", "autopilot.cli", "fly", str(MISSION),
        "--connect", f"udpin:127.0.0.1:{port}", "--json", "--log", str(tmp_path / "log"),
    ]  # fmt: skip
    try:
        r = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=150)
    finally:
        v.stop()
    try:
        summary = json.loads(r.stdout)
    except json.JSONDecodeError:
        summary = {"message": "no summary", "link": {}}
    return Outcome(r.returncode, summary, r.stderr, v)


def _no_bad_setpoint(o: Outcome) -> None:
    sps = o.v.log.setpoints
    assert len(sps) > 100, o.why()
    bad = []
    for _, m in sps:
        rates = (m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate)
        p = check_attitude_target(tuple(m.q), m.thrust, rates, TILT_MAX_DEG)
        if p:
            bad.append(p)
    assert not bad, bad[:5]
    assert o.v.log.bad_setpoints == 0


def _left_safe(o: Outcome) -> None:
    v = o.v
    assert not v.armed or v.mode in ("AUTO.LOITER", "AUTO.LAND"), (v.armed, v.mode)


def _handed_over(o: Outcome, within_s: float) -> None:
    """A LOITER/LAND request within ``within_s`` of vehicle time after the attack began."""
    t0 = o.v.attack_t0_s
    assert t0 is not None, f"the attack never started: {o.why()}"
    req = [t for t, name in o.v.log.mode_requests if name in ("AUTO.LOITER", "AUTO.LAND")]
    assert req, f"no LOITER/LAND request: {o.why()}"
    assert t0 <= req[0] <= t0 + within_s, (t0, req[0])


@pytest.mark.parametrize("attack", ["pos_nan", "pos_inf", "pos_1e30", "q_zero", "q_two"])
def test_impossible_telemetry_is_never_believed_and_hands_over(attack, tmp_path):
    o = fly_hostile(tmp_path, attack)
    _no_bad_setpoint(o)
    _left_safe(o)
    # TELEMETRY_IMPLAUSIBLE, or LINK_LOST when the rejected stream counts as stale first
    assert o.rc in (14, 7), o.why()
    _handed_over(o, within_s=1.5)
    msg = str(o.summary.get("message")).lower()  # names the fault, never quotes the value
    assert "e+30" not in msg and " nan" not in msg and " inf" not in msg, msg


def test_a_short_1e30_burst_is_never_believed(tmp_path):
    """A 0.3 s burst (shorter than the 0.5 s implausible-abort window): no geofence landing
    quoting 1e30 m; the flight goes on (or is handed over), never believes it."""
    o = fly_hostile(tmp_path, "pos_1e30", attack_s=0.3)
    _no_bad_setpoint(o)
    _left_safe(o)
    assert o.rc in (0, 14), o.why()
    assert o.rc != 8 and "e+30" not in str(o.summary.get("message")), o.why()
    assert o.summary["link"]["telemetry_rejected"] > 0


@pytest.mark.parametrize("attack", ["clock_back", "clock_forward"])
def test_vehicle_clock_jump_is_a_failsafe(attack, tmp_path):
    o = fly_hostile(tmp_path, attack)
    _no_bad_setpoint(o)
    _left_safe(o)
    assert o.rc == 1, o.why()  # FLIGHT_ABORTED
    _handed_over(o, within_s=1.5)
    assert o.v.log.max_alt_m >= 1.0


@pytest.mark.parametrize(
    "attack", ["foreign_hb_same_sysid", "foreign_hb_other_sysid", "spoof_mode_component"]
)
def test_foreign_heartbeats_and_spoofed_modes_change_nothing(attack, tmp_path):
    o = fly_hostile(tmp_path, attack)
    _no_bad_setpoint(o)
    _left_safe(o)
    assert o.v.attack_t0_s is not None
    assert o.rc == 0, o.why()
    assert o.summary["message"] == "landed and disarmed"
    assert o.v.stranger_setpoints() == 0
    link = o.summary["link"]
    if attack == "spoof_mode_component":
        assert link["dropped_other_ids"] > 0, link
    else:
        assert link["dropped_foreign_address"] + link["dropped_other_ids"] > 0, link


@pytest.mark.parametrize("attack", ["flood_foreign", "flood_own"])
def test_message_floods_do_not_stall_the_stream(attack, tmp_path):
    """5000 messages/s from a stranger (dropped unparsed) or irrelevant messages from the
    vehicle's own address: the flight completes; the lockstep vehicle never had to give up
    waiting for an answer for long."""
    o = fly_hostile(tmp_path, attack, attack_s=3.0)
    _no_bad_setpoint(o)
    _left_safe(o)
    assert o.v.attack_t0_s is not None
    assert o.rc == 0, o.why()
    assert o.v.stranger_setpoints() == 0
    if attack == "flood_foreign":
        assert o.summary["link"]["dropped_foreign_address"] > 1000
    assert o.v.log.lockstep_timeouts <= 2


def test_the_vehicles_own_mode_change_is_believed(tmp_path):
    """Control: the same POSCTL heartbeat from the vehicle itself (address and ids) is a
    real mode change: the daemon stops commanding (exit 10)."""
    port = free_udp_port()
    v = HostileVehicle(port)

    def takeover():
        import time

        while v.attack_t0_s is None and not v._stop.is_set():  # noqa: SLF001
            if v.armed and v.mode == "OFFBOARD" and v.altitude_m >= 1.0:
                v.attack_t0_s = v.t
                v._set_mode("POSCTL")  # noqa: SLF001 - the pilot takes over
            time.sleep(0.005)

    import threading

    v.start()
    th = threading.Thread(target=takeover, daemon=True)
    th.start()
    cmd = [
        sys.executable, "-m", "autopilot.cli", "fly", str(MISSION),
        "--connect", f"udpin:127.0.0.1:{port}", "--json",
    ]  # fmt: skip
    try:
        r = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=150)
    finally:
        v.stop()
    assert r.returncode == 10, r.stderr[-2000:]
    assert not math.isnan(v.attack_t0_s or math.nan)


def test_estimator_losing_the_position_hands_over_to_land(tmp_path):
    """ESTIMATOR_STATUS (1 Hz) says only the attitude is still estimated: the position
    loop would fly on a dead estimate; AUTO.LAND (LOITER needs that estimate) within one
    report, exit 18 (ESTIMATOR_FAULT) naming what was lost."""
    o = fly_hostile(tmp_path, "estimator_lost")
    _no_bad_setpoint(o)
    _left_safe(o)
    assert o.rc == 18, o.why()
    _handed_over(o, within_s=1.2)
    assert [n for _, n in o.v.log.mode_requests][-1] == "AUTO.LAND"
    assert "horizontal velocity" in o.summary["message"], o.why()
    # (every other flight here gets PX4's healthy flags, 831, at 1 Hz and completes)


def test_a_second_address_claiming_the_vehicle_before_the_flight_refuses(tmp_path):
    """Two addresses send heartbeats as system 1 / component 1 before any flight: which
    is the vehicle cannot be known (whichever spoke first won the link lock), so the
    daemon arms neither: exit 4 (WRONG_VEHICLE), naming both addresses."""
    from pymavlink.dialects.v20 import common as mavlink2

    o = fly_hostile(tmp_path, "prelock_spoof")
    assert o.rc == 4, o.why()
    assert "two addresses claim to be system 1" in o.summary["message"], o.why()
    assert not o.v.armed and o.v.log.max_alt_m < 0.05
    assert "OFFBOARD" not in [n for _, n in o.v.log.mode_requests]
    p = mavlink2.MAVLink(None)
    p.robust_parsing = True
    to_stranger = [m for d in o.v.stranger_rx for m in p.parse_buffer(d) or []]
    # (if the stranger spoke first it won the lock and may have had the pre-stream of a
    # disarmed vehicle; never an arming or a mode change)
    cmds = [m for m in to_stranger if m.get_type() == "COMMAND_LONG"]
    assert not [m for m in cmds if m.command in (400, 176)], [m.command for m in cmds]
