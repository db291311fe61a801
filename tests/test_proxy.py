"""The UDP fault proxy: the pure fault model (seeded, deterministic), the setpoint check,
the socket runner over loopback, and the `sitl-plant proxy` command."""

from __future__ import annotations

import json
import math
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import REPO
from pymavlink.dialects.v20 import common as mavlink2

from sitl_plant.faults import FaultModel, LinkFaults, ProxyFaults
from sitl_plant.proxy import UdpFaultProxy, check_attitude_target


def _model(seed: int = 1, **kw) -> FaultModel:
    return FaultModel(LinkFaults(**kw), np.random.default_rng(seed))


def _feed(model: FaultModel, n: int, period_s: float = 0.01):
    """Feed n numbered datagrams; returns (deliveries, arrival times)."""
    out = []
    for i in range(n):
        out += model.schedule(i * period_s, i.to_bytes(4, "big"))
    return out


def _ids(deliveries):
    return [int.from_bytes(d, "big") for _, d in sorted(deliveries, key=lambda x: x[0])]


# ------------------------------------------------------------------------ pure model
def test_clean_link_delivers_everything_at_once_in_order():
    out = _feed(_model(), 100)
    assert [at for at, _ in out] == pytest.approx([i * 0.01 for i in range(100)])
    assert _ids(out) == list(range(100))
    assert LinkFaults().clean and not LinkFaults(loss=0.1).clean


def test_same_seed_same_faults_other_seed_other_faults():
    kw = dict(loss=0.2, jitter_s=0.03, duplicate=0.1, reorder=0.1)
    a, b, c = (_feed(_model(s, **kw), 500) for s in (7, 7, 8))
    assert a == b
    assert a != c


def test_loss_rate_and_counts():
    m = _model(loss=0.3)
    out = _feed(m, 10_000)
    assert m.stats.received == 10_000 and m.stats.dropped == 10_000 - len(out)
    assert abs(m.stats.dropped / 10_000 - 0.3) < 0.02
    assert _ids(out) == sorted(_ids(out))  # loss alone never reorders


def test_the_same_datagram_sees_the_same_random_numbers_under_any_configuration():
    """Four uniforms per datagram whatever is enabled: 10 % loss drops a subset of 30 %."""
    lost10 = set(range(2000)) - set(_ids(_feed(_model(3, loss=0.1), 2000)))
    lost30 = set(range(2000)) - set(_ids(_feed(_model(3, loss=0.3, delay_s=0.05), 2000)))
    assert lost10 and lost10 < lost30


def test_delay_is_exact_and_never_reorders():
    out = _feed(_model(delay_s=0.05), 200)
    assert [at for at, _ in out] == pytest.approx([i * 0.01 + 0.05 for i in range(200)])


def test_jitter_spreads_delays_within_bounds_and_keeps_order():
    m = _model(delay_s=0.02, jitter_s=0.04)
    out = m_out = _feed(m, 2000)
    delays = np.array([at for at, _ in m_out]) - 0.01 * np.arange(2000)
    assert delays.min() >= 0.02 - 1e-12
    # order is kept, so a datagram may wait for the slower one before it: bounded by
    # delay + jitter (the previous one's deadline is at most that)
    assert delays.max() <= 0.02 + 0.04 + 1e-9
    assert delays.std() > 0.005  # it does jitter
    ats = [at for at, _ in out]
    assert ats == sorted(ats) and _ids(out) == list(range(2000))


def test_reordering_holds_some_back_so_later_ones_overtake():
    m = _model(reorder=0.3, reorder_hold_s=0.025)
    out = _feed(m, 2000)
    ids = _ids(out)
    assert sorted(ids) == list(range(2000))  # nothing lost or made up
    overtaken = sum(1 for k in range(1, len(ids)) if ids[k] < ids[k - 1])
    assert abs(m.stats.reordered / 2000 - 0.3) < 0.04
    assert overtaken > 0.2 * 2000
    held = [at - i * 0.01 for at, d in out for i in [int.from_bytes(d, "big")]]
    assert max(held) == pytest.approx(0.025)


def test_duplication_delivers_copies_right_after_the_original():
    m = _model(duplicate=0.3)
    out = _feed(m, 5000)
    assert len(out) == 5000 + m.stats.duplicated
    assert abs(m.stats.duplicated / 5000 - 0.3) < 0.03
    ids = _ids(out)
    assert sorted(set(ids)) == list(range(5000)) and ids == sorted(ids)


def test_garbage_is_a_poisson_process_of_the_given_rate():
    m = _model(garbage_per_s=50.0)
    out = []
    for k in range(1000):  # 100 s in contiguous 0.1 s slices
        out += m.garbage(k * 0.1, (k + 1) * 0.1)
    assert abs(len(out) - 5000) < 4 * math.sqrt(5000)
    ts = [t for t, _ in out]
    assert ts == sorted(ts) and 0.0 < ts[0] and ts[-1] <= 100.0
    assert all(1 <= len(d) <= 300 for _, d in out)
    mav_like = sum(d[0] == 0xFD for _, d in out)
    assert 0.3 * len(out) < mav_like < 0.7 * len(out)
    assert m.stats.garbage == len(out)
    assert _model(garbage_per_s=0.0).garbage(0.0, 10.0) == []


def test_garbage_never_parses_as_a_message():
    """Random bytes: MAVLink's CRC (with the message's extra byte) rejects every known
    message; frames of ids the dialect does not know come out as UNKNOWN_n (no CRC extra
    to check), which a receiver ignores."""
    m = _model(5, garbage_per_s=200.0)
    parser = mavlink2.MAVLink(None)
    parser.robust_parsing = True
    good = 0
    for _, d in m.garbage(0.0, 50.0):
        for msg in parser.parse_buffer(d) or []:
            t = msg.get_type()
            good += t != "BAD_DATA" and not t.startswith("UNKNOWN_")
    assert good == 0


@pytest.mark.parametrize(
    "kw",
    [{"loss": 1.5}, {"loss": -0.1}, {"duplicate": math.nan}, {"delay_s": -1.0},
     {"jitter_s": math.inf}, {"garbage_per_s": -5.0}, {"reorder": 2.0}],
)  # fmt: skip
def test_bad_fault_parameters_are_refused_by_name(kw):
    with pytest.raises(ValueError, match=next(iter(kw))):
        LinkFaults(**kw)


def test_up_and_down_get_independent_streams():
    f = LinkFaults(loss=0.5)
    up, down = ProxyFaults(up=f, down=f).models(seed=1)
    a, b = _ids(_feed(up, 300)), _ids(_feed(down, 300))
    assert a != b
    assert ProxyFaults(down=f).describe() == "up: clean; down: loss 0.5"


# ------------------------------------------------------------------------ setpoint check
def _q(roll_deg: float, pitch_deg: float, yaw_deg: float = 0.0):
    from autopilot.frames import quat_from_euler_zyx

    return quat_from_euler_zyx(*(math.radians(v) for v in (roll_deg, pitch_deg, yaw_deg)))


def test_setpoint_check_accepts_a_good_setpoint_and_names_each_problem():
    assert check_attitude_target(_q(5, -11.9, 120), 0.4, (0, 0, 0), 12.0) == []
    assert "non-finite" in check_attitude_target((math.nan, 0, 0, 0), 0.4, (0, 0, 0), 12)[0]
    assert "non-finite" in check_attitude_target(_q(0, 0), 0.4, (0, math.inf, 0), 12)[0]
    assert "non-finite" in check_attitude_target(_q(0, 0), math.nan, (0, 0, 0), 12)[0]
    assert "|q|" in check_attitude_target((2.0, 0, 0, 0), 0.4, (0, 0, 0), 12)[0]
    assert "|q|" in check_attitude_target((0.0, 0, 0, 0), 0.4, (0, 0, 0), 12)[0]
    assert "thrust" in check_attitude_target(_q(0, 0), 1.01, (0, 0, 0), 12)[0]
    assert "thrust" in check_attitude_target(_q(0, 0), -0.01, (0, 0, 0), 12)[0]
    assert "tilt" in check_attitude_target(_q(12.5, 0, 40), 0.4, (0, 0, 0), 12)[0]
    assert "tilt" in check_attitude_target(_q(0, -13, 200), 0.4, (0, 0, 0), 12)[0]


# ------------------------------------------------------------------------ socket runner
def _mav(src_sys: int, src_comp: int) -> mavlink2.MAVLink:
    class _Buf:
        def write(self, b):
            pass

    m = mavlink2.MAVLink(_Buf(), srcSystem=src_sys, srcComponent=src_comp)
    return m


def _sock() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(2.0)
    return s


def test_proxy_passes_both_ways_and_checks_every_setpoint():
    """vehicle -> listen -> daemon (udpin), daemon -> (the proxy's back socket) -> vehicle."""
    vehicle, daemon = _sock(), _sock()
    proxy = UdpFaultProxy(("127.0.0.1", 0), daemon.getsockname(), tilt_max_deg=12.0).start()
    try:
        veh, gcs = _mav(1, 1), _mav(245, 191)
        hb = veh.heartbeat_encode(2, 12, 0, 0, 0).pack(veh)
        vehicle.sendto(hb, proxy.listen)  # the vehicle sends first
        data, back_addr = daemon.recvfrom(65535)
        assert data == hb and back_addr != proxy.listen
        good = gcs.set_attitude_target_encode(10, 1, 1, 7, _q(3, 4), 0, 0, 0, 0.5).pack(gcs)
        bad = gcs.set_attitude_target_encode(20, 1, 1, 7, _q(30, 0), 0, 0, 0, 1.5).pack(gcs)
        nonunit = gcs.set_attitude_target_encode(30, 1, 1, 7, (2, 0, 0, 0), 0, 0, 0, 0.5)
        for d in (good, bad, nonunit.pack(gcs)):
            daemon.sendto(d, back_addr)  # udpin answers the address it heard
            assert vehicle.recvfrom(65535)[0] == d
        # a stranger writing to the proxy's back socket is not forwarded
        stranger = _sock()
        stranger.sendto(good, back_addr)
        time.sleep(0.2)
        assert proxy.strangers == 1
        rep = proxy.report()
    finally:
        proxy.close()
    sp = rep["setpoints"]
    assert sp["checked"] == 3 and sp["violations"] == 2
    assert "tilt" in sp["first_violations"][0] and "thrust" in sp["first_violations"][0]
    assert "|q|" in sp["first_violations"][1]
    assert rep["stats"]["down"]["received"] == 1 and rep["stats"]["up"]["received"] == 3


def test_vehicle_clock_delays_count_vehicle_time_not_wall_time():
    """On the vehicle clock, a 50 ms down delay releases a datagram only when telemetry
    stamped 50 ms later has arrived, however slowly the vehicle's clock runs in wall time."""
    vehicle, daemon = _sock(), _sock()
    faults = ProxyFaults(down=LinkFaults(delay_s=0.05))
    proxy = UdpFaultProxy(("127.0.0.1", 0), daemon.getsockname(), faults, clock="vehicle")
    proxy.start()
    veh = _mav(1, 1)
    try:

        def att(t_ms):
            return veh.attitude_encode(t_ms, 0, 0, 0, 0, 0, 0).pack(veh)

        vehicle.sendto(att(1000), proxy.listen)  # sets the clock: itself due at 1.050 s
        daemon.settimeout(0.3)
        with pytest.raises(TimeoutError):
            daemon.recvfrom(65535)  # 0.3 s of wall time is no vehicle time at all
        vehicle.sendto(att(1040), proxy.listen)
        with pytest.raises(TimeoutError):
            daemon.recvfrom(65535)
        vehicle.sendto(att(1050), proxy.listen)  # vehicle t = 1.050 s: the first is due
        daemon.settimeout(2.0)
        first = mavlink2.MAVLink(None).parse_buffer(daemon.recvfrom(65535)[0])[0]
        assert first.time_boot_ms == 1000
        assert proxy.vehicle_time_s == pytest.approx(1.05)
    finally:
        proxy.close()


def test_wall_clock_delay_and_loss_over_sockets():
    vehicle, daemon = _sock(), _sock()
    faults = ProxyFaults(down=LinkFaults(delay_s=0.15, loss=0.5))
    with UdpFaultProxy(("127.0.0.1", 0), daemon.getsockname(), faults, seed=3) as proxy:
        t0 = time.monotonic()
        for i in range(40):
            vehicle.sendto(bytes([i]), proxy.listen)
        got = []
        daemon.settimeout(0.5)
        try:
            while True:
                got.append(daemon.recvfrom(65535)[0][0])
                if len(got) == 1:
                    first_s = time.monotonic() - t0
        except TimeoutError:
            pass
        stats = proxy.report()["stats"]["down"]
    assert first_s >= 0.15
    assert len(got) == 40 - stats["dropped"] and 5 < stats["dropped"] < 35
    assert got == sorted(got)


# ------------------------------------------------------------------------ command
def test_sitl_plant_proxy_command_runs_reports_and_refuses_bad_arguments(tmp_path):
    from conftest import free_udp_port

    cmd = [sys.executable, "-m", "sitl_plant.cli", "proxy"]
    listen, to = free_udp_port(), free_udp_port()
    report = tmp_path / "proxy.json"
    r = subprocess.run(
        cmd + ["--listen", f"127.0.0.1:{listen}", "--to", f"127.0.0.1:{to}", "--seed", "4",
               "--up-loss", "0.1", "--both-delay-ms", "20", "--down-garbage-per-s", "5",
               "--duration", "0.5", "--report", str(report)],
        cwd=REPO, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    rep = json.loads(report.read_text())
    assert rep == json.loads(r.stdout)
    assert rep["faults"]["up"]["loss"] == 0.1 and rep["faults"]["down"]["delay_s"] == 0.02
    assert rep["faults"]["up"]["delay_s"] == 0.02 and rep["seed"] == 4
    assert "loss 0.1" in r.stderr
    for bad, word in (
        (["--up-loss", "1.5"], "loss"),
        (["--down-delay-ms", "-3"], "delay"),
        (["--both-jitter-ms", "nan"], "finite"),
    ):
        r = subprocess.run(
            cmd + ["--listen", f"127.0.0.1:{listen}", "--to", f"127.0.0.1:{to}", *bad],
            cwd=REPO, capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        assert r.returncode == 2 and word in r.stderr, (bad, r.stderr)
        assert "Traceback" not in r.stderr
    r = subprocess.run(
        cmd + ["--listen", "127.0.0.1:99999", "--to", f"127.0.0.1:{to}"],
        cwd=REPO, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert r.returncode == 2 and "HOST:PORT" in r.stderr


def test_proxy_in_front_of_a_vehicle_that_waits_to_be_addressed():
    """vehicle_side="to" (PX4's 14580+N): the daemon sends first to `listen`; its
    setpoints are then the uplink, checked, and the faults can be switched on later."""
    vehicle, daemon = _sock(), _sock()
    faults = ProxyFaults(up=LinkFaults(loss=1.0))
    proxy = UdpFaultProxy(("127.0.0.1", 0), vehicle.getsockname(), faults, vehicle_side="to")
    proxy.faults_enabled = False
    proxy.start()
    try:
        gcs, veh = _mav(245, 191), _mav(1, 1)
        sp = gcs.set_attitude_target_encode(10, 1, 1, 7, _q(1, 2), 0, 0, 0, 0.5).pack(gcs)
        daemon.sendto(sp, proxy.listen)
        data, back = vehicle.recvfrom(65535)
        assert data == sp
        hb = veh.heartbeat_encode(2, 12, 0, 0, 0).pack(veh)
        vehicle.sendto(hb, back)
        assert daemon.recvfrom(65535)[0] == hb
        proxy.faults_enabled = True  # now every uplink datagram is lost
        daemon.sendto(sp, proxy.listen)
        vehicle.settimeout(0.3)
        with pytest.raises(TimeoutError):
            vehicle.recvfrom(65535)
        rep = proxy.report()
    finally:
        proxy.close()
    assert rep["setpoints"]["checked"] == 2 and rep["setpoints"]["violations"] == 0
    assert rep["stats"]["up"]["dropped"] == 1 and rep["stats"]["down"]["received"] == 0
