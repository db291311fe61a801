"""``autopilot mission`` against real PX4 v1.14.3 SIH: a local mission lands at PX4's own home
(45.467, -73.758: not the Zurich home written in step.yaml), a QGC plan with fences and rally
points goes up as MISSION + FENCE + RALLY and comes back, clear per type, and a mission whose
first waypoint is beyond PX4's MIS_DIST_1WP is refused before anything is sent.

PX4 answers only the first address that sends to a UDP port, so the three ``autopilot
mission`` processes of a test reach PX4 through one relay socket (tests/udp_relay.py); an
independent pymavlink GCS on PX4's GCS port reads HOME_POSITION and the stored counts.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from autopilot import frames
from autopilot.cli import main as cli_main
from autopilot.mission import load_mission
from autopilot.mission.qgc import plan_file_to_yaml
from tests.udp_relay import UdpRelay

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(300)]

REPO = Path(__file__).resolve().parent.parent
MISSIONS = REPO / "config" / "missions"
PLANS = REPO / "tests" / "data" / "plans"


class Gcs:
    """pymavlink client on PX4's GCS port: HOME_POSITION and MISSION_COUNT per type."""

    def __init__(self, px4):
        self.m = mavutil.mavlink_connection(px4.gcs_url, source_system=250, source_component=190)
        self.sysid = px4.sysid
        deadline = time.monotonic() + 30.0  # wall-clock cap only
        hb = None
        while hb is None and time.monotonic() < deadline:
            self.m.mav.heartbeat_send(6, 8, 0, 0, 0)
            hb = self.m.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0)
        assert hb is not None, px4.console()[-2000:]

    def home(self):
        for _ in range(20):
            self.m.mav.command_long_send(self.sysid, 1, 512, 0, 242, 0, 0, 0, 0, 0, 0)
            h = self.m.recv_match(type="HOME_POSITION", blocking=True, timeout=1.0)
            if h is not None:
                return h.latitude / 1e7, h.longitude / 1e7, h.altitude / 1e3
        raise AssertionError("PX4 sent no HOME_POSITION")

    def count(self, mission_type: int) -> int:
        # a MISSION_COUNT answering an earlier, retried request may still sit in the socket
        # (a loaded machine delays answers past the 1 s retry): drop it before asking
        while self.m.recv_match(blocking=False) is not None:
            pass
        for _ in range(5):
            self.m.mav.mission_request_list_send(self.sysid, 1, mission_type)
            c = self.m.recv_match(type="MISSION_COUNT", blocking=True, timeout=1.0)
            if c is not None and c.mission_type == mission_type:
                self.m.mav.mission_ack_send(self.sysid, 1, 0, mission_type)
                return int(c.count)
        raise AssertionError(f"no MISSION_COUNT for mission type {mission_type}")


@pytest.fixture(scope="module")
def px4_link(px4_sih):
    # PX4 answers only the first socket that sends to a port; the harness's hub is that
    # socket, so the relay talks to the hub (px4_sih.offboard_url), never to PX4's port
    relay = UdpRelay(("127.0.0.1", int(px4_sih.offboard_url.rsplit(":", 1)[1])))
    _SYSID["id"] = px4_sih.sysid
    gcs = Gcs(px4_sih)
    try:
        yield px4_sih, f"udpout://127.0.0.1:{relay.port}", gcs
        # instance N is system id N+1: every call below passes --system-id
    finally:
        gcs.m.close()
        relay.close()


_SYSID = {"id": 1}


def _mission(*args: str) -> int:
    return cli_main(["mission", *args, "--system-id", str(_SYSID["id"])])


def test_local_step_mission_lands_at_px4_home(px4_link, tmp_path):
    px4, url, gcs = px4_link
    lat0, lon0, _alt0 = gcs.home()
    step = load_mission(MISSIONS / "step.yaml")
    assert abs(lat0 - step.home.lat_deg) > 1.0  # PX4's home is not the file's
    assert _mission("upload", str(MISSIONS / "step.yaml"), "--connect", url, "--timeout", "30") == 0
    out = tmp_path / "back.yaml"
    assert _mission("download", "--out", str(out), "--connect", url, "--type", "mission") == 0
    back = load_mission(out)
    # takeoff / hover at PX4's home; the step target 1 m east, 1 m north of it, 5 m up
    goto = [it for it in back.items if type(it).__name__ == "Goto"]
    assert back.home is not None
    assert abs(back.home.lat_deg - lat0) < 1e-6 and abs(back.home.lon_deg - lon0) < 1e-6

    def enu(p):
        n, e, _ = frames.geodetic_to_ned(p[0], p[1], 0.0, lat0, lon0, 0.0)
        return e, n, p[2]

    e, n, u = enu(goto[-1].position)
    assert (e, n, u) == pytest.approx((1.0, 1.0, 5.0), abs=0.05)
    e, n, _ = enu(goto[0].position)  # the hover point above home
    assert math.hypot(e, n) < 0.05
    assert gcs.count(0) == 5


def test_plan_with_fence_and_rally_round_trip_on_px4(px4_link, tmp_path):
    px4, url, gcs = px4_link
    src = tmp_path / "survey.yaml"
    src.write_text(plan_file_to_yaml(PLANS / "survey_fence_rally.plan"))
    assert _mission("upload", str(src), "--connect", url, "--timeout", "30") == 0
    assert (gcs.count(0), gcs.count(1), gcs.count(2)) == (17, 9, 2)
    out = tmp_path / "back.yaml"
    assert _mission("download", "--out", str(out), "--connect", url) == 0
    back, orig = load_mission(out), load_mission(src)
    assert [p.inclusion for p in back.geofence.polygons] == [True, False]
    assert [(c.inclusion, c.radius_m) for c in back.geofence.circles] == [
        (True, 400.0),
        (False, 25.0),
    ]

    def flat(points):
        return [v for p in points for v in p[:2]]

    for a, b in zip(back.geofence.polygons, orig.geofence.polygons, strict=True):
        assert flat(a.points) == pytest.approx(flat(b.points), abs=1.5e-7)
    assert flat(back.rally) == pytest.approx(flat(orig.rally), abs=1.5e-7)
    assert [p[2] for p in back.rally] == [15.0, 20.0]
    assert _mission("clear", "--type", "rally", "--connect", url) == 0
    assert (gcs.count(0), gcs.count(1), gcs.count(2)) == (17, 9, 0)
    assert _mission("clear", "--type", "all", "--connect", url) == 0
    assert (gcs.count(0), gcs.count(1), gcs.count(2)) == (0, 0, 0)


def test_first_waypoint_beyond_px4_mis_dist_1wp_refused(px4_link, capsys):
    px4, url, gcs = px4_link
    before = gcs.count(0)
    rc = _mission("upload", str(MISSIONS / "global_square.yaml"), "--connect", url)
    err = capsys.readouterr().err
    assert rc == 1
    assert "error (refused): the first waypoint (item 2, at 47.3980000, 8.5456000)" in err
    assert "the vehicle's MIS_DIST_1WP is 900 m, so PX4 would refuse to fly it" in err
    assert gcs.count(0) == before  # nothing was sent


def test_local_mission_flown_in_auto_mission_at_px4_home(px4_link):
    """local_hop.yaml (no home of its own) uploaded, then flown by PX4 in AUTO.MISSION: the
    vehicle flies 4 m east of ITS home and lands; times on PX4's clock (time_boot_ms)."""
    px4, url, gcs = px4_link
    lat0, lon0, _ = gcs.home()
    hop = MISSIONS / "local_hop.yaml"
    assert _mission("upload", str(hop), "--connect", url, "--timeout", "30") == 0
    m = gcs.m
    sysid = gcs.sysid

    def command(cmd, *p):
        for _ in range(10):
            m.mav.command_long_send(sysid, 1, cmd, 0, *p, *[0.0] * (7 - len(p)))
            ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=1.0)
            if ack is not None and ack.command == cmd:
                return ack.result
        return None

    assert command(400, 1.0) == 0, px4.console()[-3000:]  # arm
    assert command(300, 0.0, 0.0) == 0  # MISSION_START (AUTO.MISSION)
    t_start = None
    east_max, up_max, landed_at, t_end, north_at_goal = 0.0, 0.0, None, None, None
    deadline = time.monotonic() + 150.0  # wall-clock cap only
    while time.monotonic() < deadline:
        msg = m.recv_match(type=["GLOBAL_POSITION_INT", "HEARTBEAT"], blocking=True, timeout=1.0)
        if msg is None:
            continue
        if msg.get_type() == "HEARTBEAT":
            if msg.get_srcSystem() == sysid and t_start is not None and up_max > 2.0:
                if not msg.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED:
                    break  # landed and disarmed
            continue
        if t_start is None:
            t_start = msg.time_boot_ms
        n, e, _ = frames.geodetic_to_ned(msg.lat / 1e7, msg.lon / 1e7, 0.0, lat0, lon0, 0.0)
        up = msg.relative_alt / 1e3
        east_max, up_max = max(east_max, e), max(up_max, up)
        if e > 3.5 and up > 2.5:
            north_at_goal = n
        landed_at = (e, n, up)
        t_end = msg.time_boot_ms
    assert t_start is not None and t_end is not None
    assert up_max == pytest.approx(3.0, abs=0.6)
    assert east_max == pytest.approx(4.0, abs=0.7)  # 4 m east of PX4's own home
    assert north_at_goal is not None and abs(north_at_goal) < 0.7
    e, n, up = landed_at
    assert math.hypot(e - 4.0, n) < 1.0 and up < 0.5  # landed at the hop's end
    assert (t_end - t_start) / 1e3 < 120.0  # on PX4's clock
