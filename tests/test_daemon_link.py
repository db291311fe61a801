"""The locked link over real loopback UDP (issue 11, failure 4) and the CLI's input
validation (failure 7, except the --connect URL which tests/test_urls* cover).

* a stranger that sends one datagram to the daemon's port mid-flight receives nothing
  (pymavlink's udpin would have sent it the setpoint stream), and its spoofed POSCTL
  heartbeat does not stop the daemon;
* every ``autopilot fly`` option out of range: one line on stderr, exit 2;
* a YAML nested 2,000 / 20,000 levels deep: a located error, no traceback.
"""

from __future__ import annotations

import socket
import subprocess
import sys
import time

import pytest
from conftest import REPO
from pymavlink.dialects.v20 import common as mavlink2
from test_daemon import fly

from autopilot.link import codec as C
from autopilot.link.offboard import ExitCode


@pytest.mark.e2e
@pytest.mark.timeout(90)
def test_stranger_on_the_port_hears_nothing_and_cannot_spoof_the_mode():
    got: dict[str, object] = {}

    def stranger(d, v):
        while d.mission_t0 is None and d.finish is None:
            time.sleep(0.01)
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.settimeout(0.05)
        port = int(d.cfg.url.rsplit(":", 1)[1])
        mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        main, sub = C.PX4_MODES["POSCTL"]
        hb = mavlink2.MAVLink_heartbeat_message(2, 12, 129, (main << 16) | (sub << 24), 4, 3)
        n = 0
        end = time.monotonic() + 1.5
        s.sendto(hb.pack(mav), ("127.0.0.1", port))
        while time.monotonic() < end:
            try:
                s.recvfrom(65535)
                n += 1
            except (TimeoutError, OSError):
                pass
        s.close()
        got["received"] = n

    res, vlog, v = fly(during=stranger, vehicle={"lockstep": True})
    assert res.code == ExitCode.OK, res.message
    assert got["received"] == 0, "the stranger received packets from the daemon"
    assert res.summary["link"]["dropped_foreign_address"] >= 1
    assert res.summary["link"]["locked_peer"][0] == "127.0.0.1"


BAD_OPTIONS = [
    (["--hover-thrust", "5"], "--hover-thrust"),
    (["--hover-thrust", "nan"], "--hover-thrust"),
    (["--hover-thrust", "0"], "--hover-thrust"),
    (["--heartbeat-timeout", "nan"], "--heartbeat-timeout"),
    (["--heartbeat-timeout", "-1"], "--heartbeat-timeout"),
    (["--heartbeat-timeout", "inf"], "--heartbeat-timeout"),
    (["--sysid", "300"], "--sysid"),
    (["--sysid", "0"], "--sysid"),
    (["--own-sysid", "0"], "--own-sysid"),
    (["--own-sysid", "x"], "--own-sysid"),
    (["--rate", "10"], "--rate"),
    (["--rate", "nan"], "--rate"),
    (["--realtime-priority", "100"], "--realtime-priority"),
    (["--latency-limit", "-5"], "--latency-limit"),
    (["--link-loss", "crash"], "--link-loss"),
]


def _fly_cli(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "autopilot.cli", "fly", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.mark.timeout(120)
def test_every_bad_fly_option_is_one_line_and_exit_2():
    mission = str(REPO / "config" / "missions" / "step.yaml")
    for opts, name in BAD_OPTIONS:
        r = _fly_cli(mission, *opts, "--dry-run")
        assert r.returncode == 2, (opts, r.stderr)
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and name in lines[0] and "Traceback" not in r.stderr, (opts, lines)


def test_unusable_log_dir_is_a_usage_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    r = _fly_cli(str(REPO / "config" / "missions" / "step.yaml"), "--log", str(blocker / "d"))
    assert r.returncode == 2 and "--log" in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_options_in_range_pass_validation():
    from autopilot.cli_dispatch import build_parser

    p = build_parser("autopilot", "", ["autopilot.commands.fly"])
    a = p.parse_args(
        ["fly", "m.yaml", "--hover-thrust", "0.45", "--sysid", "255", "--own-sysid", "1"]
        + ["--heartbeat-timeout", "0.5", "--rate", "50", "--latency-limit", "inf"]
    )
    assert (a.hover_thrust, a.sysid, a.own_sysid, a.rate) == (0.45, 255, 1, 50.0)
    assert a.latency_limit == float("inf")


@pytest.mark.timeout(60)
@pytest.mark.parametrize("levels", [2000, 20000])
@pytest.mark.parametrize("style", ["flow", "block", "dash"])
def test_deeply_nested_yaml_is_refused_fast_with_a_location(tmp_path, levels, style):
    from autopilot.mission import load_mission
    from autopilot.yamlio import ConfigError

    if style == "flow":
        text = "version: 1\nname: x\nitems: " + "[" * levels + "]" * levels + "\n"
    elif style == "block":
        text = "".join(" " * min(i, 400) + f"k{i}:\n" for i in range(min(levels, 400)))
        text += " " * 400 + "v: 1\n"
    else:
        text = "version: 1\nitems:\n" + "- " * levels + "x\n"
    f = tmp_path / "deep.yaml"
    f.write_text(text)
    t0 = time.process_time()
    with pytest.raises(ConfigError) as ei:
        load_mission(f)
    cpu_s = time.process_time() - t0
    assert "nesting deeper than 32 levels" in str(ei.value) or "limit is 1 MiB" in str(ei.value)
    assert str(f) in str(ei.value)
    assert cpu_s < 5.0  # generous cap (CPU time, not wall time); measured ~0.01-0.2 s


def test_cli_mission_validate_deep_yaml_exit_2(tmp_path):
    f = tmp_path / "deep.yaml"
    f.write_text("version: 1\nname: x\nitems: " + "[" * 20000 + "]" * 20000 + "\n")
    r = subprocess.run(
        [sys.executable, "-m", "autopilot.cli", "mission", "validate", str(f)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2 and "nesting deeper" in r.stderr and "Traceback" not in r.stderr


def _udp_sock():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.3)
    return s


def _recv_all(s) -> int:
    n = 0
    while True:
        try:
            s.recvfrom(65535)
            n += 1
        except (TimeoutError, OSError):
            return n


def test_transport_answers_one_peer_and_drops_strangers_after_the_lock():
    """pymavlink's udpin writes to every address it heard from; our Transport writes to
    one: the last valid MAVLink sender before the lock, the locked peer after it."""
    from conftest import free_udp_port

    from autopilot.link.transport import Transport

    port = free_udp_port()
    t = Transport(f"udpin:127.0.0.1:{port}", 245, 191)
    vehicle, stranger = _udp_sock(), _udp_sock()
    try:
        hb = mavlink2.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3)
        t.send(hb)  # nobody spoke yet: nothing to answer, no error
        vehicle.sendto(hb.pack(mavlink2.MAVLink(None, 1, 1)), ("127.0.0.1", port))
        time.sleep(0.05)
        msgs = t.drain()
        assert [m.get_type() for m in msgs] == ["HEARTBEAT"]
        addr = msgs[0]._src_addr
        assert addr == vehicle.getsockname()
        t.lock_peer(addr)
        stranger.sendto(b"\xfe garbage", ("127.0.0.1", port))
        stranger.sendto(hb.pack(mavlink2.MAVLink(None, 1, 1)), ("127.0.0.1", port))
        time.sleep(0.05)
        assert t.drain() == [] and t.dropped_foreign == 2
        for _ in range(5):
            t.send(hb)
        assert _recv_all(vehicle) == 5 and _recv_all(stranger) == 0
    finally:
        t.close()
        vehicle.close()
        stranger.close()


def test_heartbeat_ids_reads_mavlink1_and_2_headers_only():
    from pymavlink.dialects.v10 import common as v1
    from pymavlink.dialects.v20 import common as v2

    from autopilot.link.transport import heartbeat_ids

    hb2 = v2.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3).pack(v2.MAVLink(None, 7, 1))
    hb1 = v1.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3).pack(v1.MAVLink(None, 9, 2))
    att = v2.MAVLink_attitude_message(0, 0, 0, 0, 0, 0, 0).pack(v2.MAVLink(None, 7, 1))
    assert heartbeat_ids(hb2) == (7, 1)
    assert heartbeat_ids(hb1) == (9, 2)
    assert heartbeat_ids(att) is None
    assert heartbeat_ids(b"") is None and heartbeat_ids(b"\xfd\x09") is None
