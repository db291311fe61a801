"""The fault-injection campaign: the daemon flies the virtual Pixhawk through a faulty link.

`sitl-plant run` (plant + virtual Pixhawk, ideal sensors, ground truth) sends its offboard
telemetry to a :class:`sitl_plant.proxy.UdpFaultProxy`, which forwards it to
`autopilot fly tests/data/fault_step.yaml --connect udpin:...` and the daemon's answers
back. Each case applies one fault to both directions with a fixed seed:

| case | fault (each direction) | expected |
|---|---|---|
| clean | none | the baseline (landed and disarmed) |
| loss 10 / 30 % | datagrams dropped | completes; metrics within 15 % of the clean flight's |
| delay 50 ms | one-way delay | completes |
| delay 200 ms | one-way delay | the latency guard hands over before any fence breach |
| jitter 40 ms | extra delay U(0, 40 ms), order kept | completes |
| duplication 30 % | datagrams delivered twice | completes |
| reordering 30 % | datagrams held 20 ms (overtaken) | completes |
| garbage 50/s | random datagrams injected | completes |

Every SET_ATTITUDE_TARGET crossing the proxy is checked: finite, |q| = 1 +- 1e-3, thrust in
[0, 1], roll and pitch within the daemon's tilt limit (12 deg).

**Clocks.** The proxy counts its delays on the vehicle clock (the `time_boot_ms` of the
telemetry crossing it): a 50 ms delay is 50 ms of the vehicle's time whatever the machine's
load, as PX4's timeouts and the plant's physics count it (a wall-clock delay would be
100 ms of vehicle time at 2x, and less on a loaded machine that slows the vehicle down).
Every assertion is on the vehicle's clock; wall-clock limits are generous caps only.

Two ways to run the vehicle, one per kind of case:

* **Lockstep** (`--lockstep-offboard --lockstep-deadline-ms 40 --lockstep-wall-timeout
  0.1`) for the clean baseline and the loss cases, whose metrics are compared: each
  setpoint takes effect exactly 40 ms (vehicle time) after the telemetry it answers and the
  vehicle waits for it only then, so a loaded machine slows the flight down without
  changing it. A lost frame is covered by the answer to any of the next three (with the
  default 10 ms deadline every lost frame would stall the vehicle until the wall timeout);
  a run of lost frames longer than that leaves the vehicle on the setpoint it has after
  0.1 s of wall time, which is what a loss does.
* **Free-running** at `--speed 2` (PX4-like) for the delay, jitter, duplication,
  reordering and garbage cases: lockstep would hide a delay (the setpoint takes effect at
  the deadline whenever it arrives, and the proxy's vehicle clock would stand still with
  the vehicle's). At 2x, PX4's one second of COM_OF_LOSS_T would be half a second of wall
  time, so the vehicle's COM_OF_LOSS_T is scaled by the speed (2 s): the same wall-time
  tolerance as a real vehicle. These cases assert completion or the hand-over, not
  metrics: a daemon descheduled for h s of wall time leaves a free-running vehicle on its
  last setpoint for 2h s of its time, which moves metrics on a loaded machine.

A metrics flight during which the daemon logged "telemetry stale" (0.3 s of wall time
without a datagram, which not even 30 % loss produces) was stopped by the machine, not the
link, and is flown again once. The largest gap between setpoints (vehicle time) is
printed for every case (`pytest -s`).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from conftest import REPO

from autopilot.commands.demo import free_udp_ports, sitl_command
from autopilot.link.codec import px4_custom_mode
from sitl_plant.faults import LinkFaults, ProxyFaults
from sitl_plant.proxy import UdpFaultProxy

pytestmark = [pytest.mark.e2e, pytest.mark.slow]

MISSION = REPO / "tests" / "data" / "fault_step.yaml"
SPEED = 2.0  # vehicle time / wall time, at most (slower on a loaded machine)
FENCE_ALT_M, FENCE_RADIUS_M = 5.0, 5.0  # tests/data/fault_step.yaml's geofence
TILT_MAX_DEG = 12.0  # config/quad_thesis.yaml limits.tilt_max_deg
#: lockstep flights (clean baseline and loss): each setpoint takes effect exactly this long
#: after the telemetry it answers, and the vehicle waits for it only then; a lost frame is
#: covered by the answer to any of the next 3 (module docstring)
LOCKSTEP_DEADLINE_MS = 40.0
LOCKSTEP_WALL_TIMEOUT_S = 0.1  # then the vehicle runs on with the setpoint it has
LOITER, LAND = px4_custom_mode("AUTO.LOITER"), px4_custom_mode("AUTO.LAND")
OFFBOARD = px4_custom_mode("OFFBOARD")


@dataclass
class Flight:
    """One flight through the proxy, as the proxy saw it (vehicle clock) and the daemon
    reported it."""

    rc: int
    stdout: str
    stderr: str
    report: dict
    wall_s: float
    log_dir: Path
    #: (vehicle t [s], e, n, u [m]) of every LOCAL_POSITION_NED the vehicle sent
    positions: list[tuple[float, float, float, float]] = field(default_factory=list)
    #: (vehicle t [s], base_mode, custom_mode) of the vehicle's heartbeats
    heartbeats: list[tuple[float, int, int]] = field(default_factory=list)
    #: (vehicle t [s], custom_mode) of every DO_SET_MODE the daemon sent
    mode_requests: list[tuple[float, int]] = field(default_factory=list)
    #: vehicle time [s] the faults were switched on (None: from the start)
    onset_s: float | None = None

    @property
    def max_setpoint_gap_s(self) -> float:
        """Largest interval between setpoints [s of vehicle time] while armed in OFFBOARD."""
        on = [t for t, b, m in self.heartbeats if b & 128 and m == OFFBOARD]
        if not on:
            return math.nan
        ts = [
            r[1] for r in self.report["setpoints_t"] if r[1] is not None and on[0] <= r[1] <= on[-1]
        ]
        return max((b - a for a, b in zip(ts, ts[1:], strict=False)), default=math.nan)

    @property
    def summary(self) -> dict:
        try:
            return json.loads(self.stdout)
        except json.JSONDecodeError:
            return {"status": "no summary", "message": self.stderr[-1500:], "metrics": None}

    def why(self) -> str:
        return f"rc={self.rc}: {self.summary.get('message')}\n{self.stderr[-2500:]}"


def fly_through_proxy(
    log_dir: Path,
    faults: ProxyFaults,
    seed: int = 1,
    onset_alt_m: float | None = None,
    fly_args: tuple[str, ...] = (),
    lockstep_deadline_ms: float | None = None,
) -> Flight:
    """Start the vehicle, the proxy and `autopilot fly`; return what happened.

    ``onset_alt_m``: the faults start once the vehicle, armed in OFFBOARD, first reports
    this altitude [m] (None: from the start). ``fly_args``: more `autopilot fly` options.
    ``lockstep_deadline_ms``: fly the vehicle in lockstep (:data:`LOCKSTEP_DEADLINE_MS`)
    instead of free-running at :data:`SPEED`.
    """
    p_daemon, p_hil, p_off, p_front = free_udp_ports(4)
    proxy = UdpFaultProxy(
        ("127.0.0.1", p_front), ("127.0.0.1", p_daemon), faults, seed=seed, clock="vehicle",
        tilt_max_deg=TILT_MAX_DEG,
    )  # fmt: skip
    proxy.faults_enabled = onset_alt_m is None
    flight = Flight(0, "", "", {}, 0.0, log_dir)

    def listen(direction, msg, t_vehicle, _t_mono):
        t = msg.get_type()
        if direction == "down" and msg.get_srcComponent() == 1:
            if t == "LOCAL_POSITION_NED":
                flight.positions.append((msg.time_boot_ms * 1e-3, msg.y, msg.x, -msg.z))
                if (
                    not proxy.faults_enabled
                    and flight.heartbeats
                    and flight.heartbeats[-1][1] & 128
                    and flight.heartbeats[-1][2] == OFFBOARD
                    and -msg.z >= onset_alt_m
                ):
                    proxy.faults_enabled = True
                    flight.onset_s = msg.time_boot_ms * 1e-3
            elif t == "HEARTBEAT":
                flight.heartbeats.append((t_vehicle or 0.0, msg.base_mode, msg.custom_mode))
        elif direction == "up" and t == "COMMAND_LONG" and msg.command == 176:
            mode = (int(msg.param2) << 16) | (int(msg.param3) << 24)
            flight.mode_requests.append((t_vehicle or 0.0, mode))

    proxy.listeners.append(listen)
    proxy.start()
    if lockstep_deadline_ms is None:
        sitl_cmd = sitl_command(p_front, p_hil, p_off, realistic=False, speed=SPEED)
        sitl_cmd.remove("--lockstep-offboard")  # free-running, PX4-like (module docstring)
        params = log_dir.parent / f"{log_dir.name}-params.json"
        params.write_text(json.dumps({"COM_OF_LOSS_T": 1.0 * SPEED}))  # module docstring
        sitl_cmd += ["--params-file", str(params)]
    else:  # lockstep: the vehicle's clock waits for the daemon (module docstring)
        sitl_cmd = sitl_command(p_front, p_hil, p_off, realistic=False, speed=0.0)
        sitl_cmd += ["--lockstep-deadline-ms", f"{lockstep_deadline_ms:g}"]
        sitl_cmd += ["--lockstep-wall-timeout", f"{LOCKSTEP_WALL_TIMEOUT_S:g}"]
    fly_cmd = [
        sys.executable, "-m", "autopilot.cli", "fly", str(MISSION),
        "--connect", f"udpin:127.0.0.1:{p_daemon}", "--json", "--log", str(log_dir),
        *fly_args,
    ]  # fmt: skip
    t0 = time.monotonic()
    with open(log_dir.parent / f"{log_dir.name}-sitl.log", "w") as sl:
        sitl = subprocess.Popen(sitl_cmd, cwd=REPO, stdout=sl, stderr=subprocess.STDOUT)
        try:
            # the vehicle first (as a powered-up Pixhawk): on a loaded machine its start-up
            # alone can outlast the daemon's 10 s wait for a heartbeat
            cap = time.monotonic() + 120.0
            while proxy.vehicle_time_s is None and time.monotonic() < cap:
                time.sleep(0.05)
            fly = subprocess.run(fly_cmd, cwd=REPO, capture_output=True, text=True, timeout=240)
            # the vehicle's heartbeat after the daemon exited (1 Hz of its clock)
            t_end = proxy.vehicle_time_s or 0.0
            cap = time.monotonic() + 20.0
            while (proxy.vehicle_time_s or 0.0) < t_end + 1.5 and time.monotonic() < cap:
                time.sleep(0.05)
        finally:
            sitl.terminate()
            try:
                sitl.wait(10)
            except subprocess.TimeoutExpired:
                sitl.kill()
            proxy.close()
    flight.rc, flight.stdout, flight.stderr = fly.returncode, fly.stdout, fly.stderr
    flight.wall_s = time.monotonic() - t0
    flight.report = proxy.report()
    flight.report["setpoints_t"] = proxy.tap.records
    return flight


def _both(**kw) -> ProxyFaults:
    f = LinkFaults(**kw)
    return ProxyFaults(up=f, down=f)


CASES = {
    "loss10": _both(loss=0.10),
    "loss30": _both(loss=0.30),
    "delay50": _both(delay_s=0.050),
    "delay200": _both(delay_s=0.200),
    "jitter40": _both(jitter_s=0.040),
    "dup30": _both(duplicate=0.30),
    "reorder30": _both(reorder=0.30, reorder_hold_s=0.020),
    "garbage50": _both(garbage_per_s=50.0),
}


def _line(name: str, f: Flight) -> str:
    """One row of docs/reliability.md's table (printed with -s)."""
    s, sp = f.summary, f.report["setpoints"]
    m = s.get("metrics") or {}
    fig = " ".join(
        f"{a}:reach {m[a]['reach_s']}s os {m[a]['overshoot_pct']:.1f}% rms {m[a]['rms_m']:.3f}"
        for a in "xyz"
        if a in m
    )
    st = f.report["stats"]
    return (
        f"[campaign] {name}: exit {f.rc} ({s.get('message')}); {sp['checked']} setpoints, "
        f"{sp['violations']} bad, max tilt {sp['max_tilt_deg']}, max gap "
        f"{f.max_setpoint_gap_s:.3f} s; onset {f.onset_s}; up {st['up']} down {st['down']}; "
        f"{fig}; vehicle {f.report['vehicle_time_s']} s, wall {f.wall_s:.1f} s"
        + ("; STALLED by the machine" if machine_stalled(f) else "")
    )


def _check_every_setpoint(f: Flight, min_checked: int = 300) -> None:
    sp = f.report["setpoints"]
    assert f.report["error"] is None, f.report["error"]
    assert sp["checked"] > min_checked, sp  # the stream did cross the proxy
    assert sp["violations"] == 0, sp["first_violations"]


def _outside_fence(p) -> bool:
    _, e, n, u = p
    return u > FENCE_ALT_M or math.hypot(e, n) > FENCE_RADIUS_M


def _ended_safe(f: Flight) -> None:
    """The last heartbeat: disarmed, or armed in LOITER/LAND; never armed in OFFBOARD."""
    assert f.heartbeats, "no heartbeat crossed the proxy"
    _, base, mode = f.heartbeats[-1]
    armed = bool(base & 128)
    assert not armed or mode in (LOITER, LAND), (base, mode)


def machine_stalled(f: Flight) -> bool:
    """True when the daemon saw its telemetry go stale (0.3 s of wall time without any).

    The vehicle sends about 300 datagrams per second of its time; not even 30 % loss
    drops 0.3 s of them in a row (p ~ 0.3^90), so a stale spell means that the machine
    stopped the proxy or the daemon, not that the link did: the flight then measures the
    machine's load, not the faults."""
    events = f.log_dir / "events.txt"
    return events.exists() and "telemetry stale" in events.read_text()


def fly_metrics_flight(log_dir: Path, faults: ProxyFaults) -> Flight:
    """A flight whose metrics are compared: in lockstep (a loaded machine slows it down but
    does not change it), flown again once if the machine stalled it all the same."""
    f = fly_through_proxy(log_dir, faults, lockstep_deadline_ms=LOCKSTEP_DEADLINE_MS)
    if machine_stalled(f):
        print(f"[campaign] {log_dir}: the machine stalled the flight (telemetry stale); again")
        f = fly_through_proxy(
            log_dir.with_name(log_dir.name + "-again"), faults,
            lockstep_deadline_ms=LOCKSTEP_DEADLINE_MS,
        )  # fmt: skip
    return f


@pytest.fixture(scope="module")
def clean(tmp_path_factory) -> Flight:
    f = fly_metrics_flight(tmp_path_factory.mktemp("clean") / "log", ProxyFaults())
    print(_line("clean", f))
    return f


def test_clean_flight_through_the_proxy(clean):
    assert clean.rc == 0, clean.why()
    assert clean.summary["message"] == "landed and disarmed"
    assert clean.summary["metrics"] is not None
    _check_every_setpoint(clean)
    _ended_safe(clean)
    st = clean.report["stats"]
    assert st["up"]["dropped"] == st["down"]["dropped"] == 0
    assert not any(map(_outside_fence, clean.positions))


def _metrics_close(flight: dict, base: dict) -> list[str]:
    """reach time and RMS within 15 % of the clean flight's, SSE within 0.01 m, overshoot
    within 15 % or 1 percentage point (the clean overshoot is a fraction of a percent)."""
    bad = []
    for a in "xyz":
        m, b = flight[a], base[a]
        for key in ("reach_s", "rms_m"):
            if m[key] is None or b[key] is None or abs(m[key] - b[key]) > 0.15 * abs(b[key]):
                bad.append(f"{a}.{key} {m[key]} vs clean {b[key]}")
        if abs(m["sse_m"] - b["sse_m"]) > 0.01:
            bad.append(f"{a}.sse_m {m['sse_m']} vs clean {b['sse_m']}")
        d_os = abs(m["overshoot_pct"] - b["overshoot_pct"])
        if d_os > max(0.15 * abs(b["overshoot_pct"]), 1.0):
            bad.append(f"{a}.overshoot_pct {m['overshoot_pct']} vs clean {b['overshoot_pct']}")
    return bad


@pytest.mark.parametrize("name", ["loss10", "loss30"])
def test_packet_loss_flight_completes_within_15_percent_of_clean(name, clean, tmp_path):
    f = fly_metrics_flight(tmp_path / "log", CASES[name])
    print(_line(name, f))
    _check_every_setpoint(f)
    _ended_safe(f)
    assert f.rc == 0, f.why()
    assert f.summary["message"] == "landed and disarmed"
    dropped = f.report["stats"]["down"]["dropped"] / max(1, f.report["stats"]["down"]["received"])
    assert abs(dropped - CASES[name].down.loss) < 0.05  # the loss did happen
    assert clean.summary["metrics"] and f.summary["metrics"], f.summary.get("metrics_note")
    assert _metrics_close(f.summary["metrics"], clean.summary["metrics"]) == []


@pytest.mark.parametrize("name", ["delay50", "jitter40", "dup30", "reorder30", "garbage50"])
def test_faulty_link_flight_completes(name, tmp_path):
    f = fly_through_proxy(tmp_path / "log", CASES[name])
    print(_line(name, f))
    _check_every_setpoint(f)
    _ended_safe(f)
    assert f.rc == 0, f.why()
    assert f.summary["message"] == "landed and disarmed"
    assert not any(map(_outside_fence, f.positions))
    st = f.report["stats"]
    fault = CASES[name].down
    if fault.duplicate:
        assert st["down"]["duplicated"] > 100 and st["up"]["duplicated"] > 100
    if fault.reorder:
        assert st["down"]["reordered"] > 100 and st["up"]["reordered"] > 100
    if fault.garbage_per_s:
        # 50/s of vehicle time, both ways, over the whole flight
        assert st["down"]["garbage"] > 20 * f.report["vehicle_time_s"] * 0.5


def _handed_over_before_fence(f: Flight) -> None:
    """The latency guard acted: exit neither 0 nor 8 (fence), a message naming the latency;
    if the vehicle was flying, a LOITER/LAND request before any position outside the fence."""
    assert f.rc not in (0, 8), f.why()
    assert "latency" in str(f.summary.get("message")).lower(), f.why()
    armed_offboard = [t for t, b, m in f.heartbeats if b & 128 and m == OFFBOARD]
    if not armed_offboard:
        return  # refused before take-off: nothing to breach
    t_start = armed_offboard[0]
    handover = [t for t, m in f.mode_requests if m in (LOITER, LAND) and t >= t_start]
    assert handover, f"no LOITER/LAND request: {f.why()}"
    breach = [p[0] for p in f.positions if p[0] >= t_start and _outside_fence(p)]
    assert not breach or handover[0] < breach[0], (handover[0], breach[:3])


def test_200ms_delay_from_the_start_is_refused_or_handed_over_before_the_fence(tmp_path):
    """GIVEN 200 ms each way (400 ms round trip) from the first datagram THEN the daemon's
    latency guard, on the vehicle clock, refuses the flight or hands the vehicle over
    before the fence."""
    f = fly_through_proxy(tmp_path / "log", CASES["delay200"])
    print(_line("delay200", f))
    _check_every_setpoint(f, min_checked=50)
    _ended_safe(f)
    _handed_over_before_fence(f)


def test_200ms_delay_in_flight_latency_guard_hands_over_before_any_fence_breach(tmp_path):
    """GIVEN 200 ms each way switched on in flight (at 1.5 m, climbing to 2 m) THEN the
    height loop destabilises, and the latency guard hands the vehicle to LOITER/LAND
    before any fence breach (without the guard: a fence landing, exit 8)."""
    f = fly_through_proxy(tmp_path / "log", CASES["delay200"], onset_alt_m=1.5)
    print(_line("delay200-inflight", f))
    assert f.onset_s is not None, f.why()
    _check_every_setpoint(f)
    _ended_safe(f)
    _handed_over_before_fence(f)
    assert [t for t, b, m in f.heartbeats if b & 128 and m == OFFBOARD], "never flew"
