"""Flight behaviour: take-off (NAV_TAKEOFF clamp), land descent speeds, RTL, hold, POSCTL
with MANUAL_CONTROL. Heights come from GLOBAL_POSITION_INT.relative_alt (above home)."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as M

from tests.conformance.client import Client, mode_name
from tests.conformance.conftest import differs

pytestmark = [pytest.mark.conformance, pytest.mark.timeout(300)]

NAN = math.nan


def rel_alt(c: Client) -> float:
    return c.last["GLOBAL_POSITION_INT"].relative_alt * 1e-3


def home_amsl(c: Client) -> float:
    return c.last["HOME_POSITION"].altitude * 1e-3


def takeoff(c: Client, alt_amsl: float = NAN) -> int | None:
    assert c.set_mode("LOITER") == 0
    assert c.arm() == 0
    return c.result(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, alt_amsl)


def wait_takeoff_done(c: Client, sim_s: float = 30.0) -> None:
    """AUTO.TAKEOFF entered, then left for AUTO.LOITER (PX4: target reached within
    NAV_MC_ALT_RAD, 0.8 m; LOITER then holds where it is), then steady."""
    assert c.wait_mode("TAKEOFF", 3.0), mode_name(c.hb.custom_mode)
    assert c.wait_mode("LOITER", sim_s), (mode_name(c.hb.custom_mode), rel_alt(c))
    wait_steady(c, 6.0)


def wait_steady(c: Client, sim_s: float) -> None:
    """Until the vertical speed stays below 0.1 m/s for 1 s (at most ``sim_s``)."""
    since = [c.now_ms]

    def steady() -> bool:
        if abs(c.position().vz) > 0.1:
            since[0] = c.now_ms
        return c.now_ms - since[0] > 1000

    c.wait_until(steady, sim_s)


def test_takeoff_below_home_is_clamped_to_mis_takeoff_alt(off, gcs):
    """NAV_TAKEOFF param7 below home: PX4 climbs to MIS_TAKEOFF_ALT (2.5 m) and warns."""
    assert takeoff(off, home_amsl(off) - 10.0) == 0
    wait_takeoff_done(off)
    # done within NAV_MC_ALT_RAD (0.8 m) + the deceleration (PX4 SIH: 1.85 m)
    assert 2.5 - 1.3 <= rel_alt(off) <= 2.5 + 0.2, rel_alt(off)
    texts = [m.text for _, m in gcs.texts]
    assert any("minimum takeoff altitude" in t and "2.5" in t for t in texts), texts


def test_takeoff_to_param7_then_land_speeds(off):
    """Take off to 13 m (param7 AMSL), then AUTO.LAND: about MPC_Z_V_AUTO_DN (1.5 m/s)
    above MPC_LAND_ALT1 (10 m), MPC_LAND_SPEED (0.7 m/s) below MPC_LAND_ALT2 (5 m)."""
    assert takeoff(off, home_amsl(off) + 13.0) == 0
    wait_takeoff_done(off)
    assert 13.0 - 1.3 <= rel_alt(off) <= 13.0 + 0.2, rel_alt(off)  # PX4 SIH: 11.9-12.3 m
    h0 = rel_alt(off)
    assert off.result(M.MAV_CMD_NAV_LAND) == 0
    samples: list[tuple[float, float]] = []

    def record() -> bool:
        p = off.position()
        samples.append((rel_alt(off), p.vz))
        return not off.armed()

    assert off.wait_until(record, 45.0), "not disarmed after landing"
    high = [vz for h, vz in samples if 10.5 < h < h0 - 0.8]  # after the initial ramp
    low = [vz for h, vz in samples if 1.5 < h < 3.5]  # above the crawl zone (ALT3 1 m)
    assert high and low
    assert abs(sum(high) / len(high) - 1.5) < 0.25, high
    # PX4 SIH below MPC_LAND_ALT2: 0.48-0.87 m/s over our runs (its smoothed descent)
    assert abs(sum(low) / len(low) - 0.7) < 0.3, low
    assert mode_name(off.hb.custom_mode) == "LOITER"  # back to the mode before take-off


def test_hold_keeps_position_and_rtl_lands_at_home(off):
    assert takeoff(off) == 0
    wait_takeoff_done(off)
    p0 = off.position()
    off.sleep_sim(4.0)
    p1 = off.position()
    # PX4 SIH wanders by about +-0.5 m while holding (issue 12)
    assert math.dist((p0.x, p0.y, p0.z), (p1.x, p1.y, p1.z)) < 1.0
    assert off.result(M.MAV_CMD_NAV_RETURN_TO_LAUNCH) == 0
    assert off.wait_mode("RTL", 3.0)
    assert off.wait_armed(False, 40.0), "RTL did not land and disarm"
    hp = off.last["HOME_POSITION"]
    p = off.position()
    assert math.hypot(p.x - hp.x, p.y - hp.y) < 1.0
    assert mode_name(off.hb.custom_mode) == "LOITER"


def test_posctl_flies_manual_control(off):
    """POSCTL with MANUAL_CONTROL (x = pitch stick, z = throttle 0..1000): centred sticks
    hold, x = 500 moves forward (north: heading ~0 at boot on both vehicles)."""
    assert takeoff(off) == 0
    wait_takeoff_done(off)
    sticks = {"x": 0}

    def send() -> None:
        off.send("manual_control_send", off.target, sticks["x"], 0, 500, 0, 0)

    off.stream(send)
    off.sleep_sim(0.5)
    assert off.set_mode("POSCTL") == 0
    assert off.wait_mode("POSCTL", 3.0)
    off.sleep_sim(2.0)
    a = off.position()
    off.sleep_sim(2.0)
    b = off.position()
    assert math.hypot(b.x - a.x, b.y - a.y) < 0.5, "centred sticks must hold"
    yaw = off.last["ATTITUDE"].yaw
    sticks["x"] = 500
    off.sleep_sim(4.0)
    c = off.position()
    fwd = (c.x - b.x) * math.cos(yaw) + (c.y - b.y) * math.sin(yaw)
    assert fwd > 1.5, f"moved {fwd:.2f} m forward"  # PX4 SIH: 2.6 m (acceleration-based)
    assert abs(c.z - b.z) < 1.0
    sticks["x"] = 0
    off.stream(None)


@differs(
    virtual="POSCTL maps the sticks to a velocity (5 m/s at half stick); PX4's "
    "MPC_POS_MODE 4 to an acceleration with expo and jerk limits (2.6 m in 4 s)"
)
def test_posctl_half_stick_distance_like_px4(off):
    assert takeoff(off) == 0
    wait_takeoff_done(off)
    sticks = {"x": 0}
    off.stream(lambda: off.send("manual_control_send", off.target, sticks["x"], 0, 500, 0, 0))
    off.sleep_sim(0.5)
    assert off.set_mode("POSCTL") == 0
    off.sleep_sim(1.0)
    a = off.position()
    sticks["x"] = 500
    off.sleep_sim(4.0)
    b = off.position()
    off.stream(None)
    assert 1.5 < math.hypot(b.x - a.x, b.y - a.y) < 5.0  # PX4 SIH: 2.6 m
