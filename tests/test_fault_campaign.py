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

The vehicle runs **free** (PX4-like: no `--lockstep-offboard`) at `--speed 2`.
Lockstep would hide a delay (the setpoint takes effect at the deadline whenever it
arrives, and the proxy's vehicle clock would stand still with the vehicle's) and distorts
a loss: with the default 10 ms deadline each lost frame stalls the vehicle until its wall
timeout; with a longer deadline the control delay grows, and a vehicle released by the
timeout runs on as fast as the machine allows (tried: 30 % loss then cost 14-46 % of
reach time in lockstep, about 1 % free-running). At 2x, PX4's one second of COM_OF_LOSS_T
would be half a second of wall time, so the vehicle's COM_OF_LOSS_T is scaled by the speed
(2 s): the wall-time tolerance of a real vehicle.

A free-running vehicle is not load-proof: a daemon or proxy descheduled for h s of wall
time leaves it on its last setpoint for 2h s of its time. The metrics flights (clean, loss)
therefore detect that (:func:`machine_stalled`: a setpoint gap above 0.15 s of vehicle
time around the step at the proxy, which sees them before any fault; more than 2 % of
the daemon's answers later than 30 ms of vehicle time after the frame they answer; or
"telemetry stale" in the daemon's events) and are flown again, at 1x and then at 0.5x
(a busy machine gives the daemon more wall time per vehicle second: it slows the test
down instead of failing it); if the machine disturbs all three, the test fails and says
so. The other cases assert completion
or the hand-over, not metrics. The largest setpoint gap is printed for every case
(`pytest -s`).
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
HOLD_S = 7.0  # tests/data/fault_step.yaml's step hold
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
    speed: float = SPEED,
) -> Flight:
    """Start the vehicle, the proxy and `autopilot fly`; return what happened.

    ``onset_alt_m``: the faults start once the vehicle, armed in OFFBOARD, first reports
    this altitude [m] (None: from the start). ``fly_args``: more `autopilot fly` options.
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
    sitl_cmd = sitl_command(p_front, p_hil, p_off, realistic=False, speed=speed)
    sitl_cmd.remove("--lockstep-offboard")  # free-running, PX4-like (module docstring)
    params = log_dir.parent / f"{log_dir.name}-params.json"
    params.write_text(json.dumps({"COM_OF_LOSS_T": 1.0 * speed}))  # module docstring
    sitl_cmd += ["--params-file", str(params)]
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


def _down(**kw) -> ProxyFaults:
    """Faults on the telemetry direction only: a one-way delay/jitter as the issue names it."""
    return ProxyFaults(down=LinkFaults(**kw))


def _both(**kw) -> ProxyFaults:
    f = LinkFaults(**kw)
    return ProxyFaults(up=f, down=f)


CASES = {
    "loss10": _both(loss=0.10),
    "loss30": _both(loss=0.30),
    "delay50": _down(delay_s=0.050),
    "delay200": _both(delay_s=0.200),
    "jitter40": _down(jitter_s=0.040),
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
        + f"; late answers {late_answer_fraction(f):.1%}"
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


#: largest gap between the daemon's setpoints at the proxy [s of vehicle time] for a flight
#: not stalled by the machine. The proxy sees the setpoints before any fault, and the daemon
#: sends at 100 Hz, re-sending on a timer when telemetry is late: quiet-machine flights,
#: lossy ones included, stay below 0.1 s; a daemon or proxy descheduled for 75 ms of wall
#: time (at 2x) exceeds it.
STALL_GAP_S = 0.15


def step_window_gap_s(f: Flight) -> float:
    """Largest setpoint gap [s of vehicle time] from 1 s before the step to the end of its
    hold (the part of the flight the compared metrics measure); nan if unknown."""
    w = _step_window(f)
    if w is None:
        return math.nan
    ts = [r[1] for r in f.report["setpoints_t"] if r[1] is not None and w[0] <= r[1] <= w[1]]
    return max((b - a for a, b in zip(ts, ts[1:], strict=False)), default=math.nan)


#: the daemon's answer to a telemetry frame, at the proxy (before any fault), later than
#: this [s of vehicle time] after the frame's time stamp is late. On a quiet machine the
#: daemon answers within a few ms of wall time (x2 at 2x, plus the proxy's quantisation
#: to the newest telemetry it saw); a late answer is the machine, never the link.
LATE_ANSWER_S = 0.03
#: more late answers than this fraction around the step: the machine disturbed the flight
LATE_FRACTION = 0.02
#: the speeds of the attempts: a machine too busy for 2x gets more wall time per vehicle
#: second, so a busy machine slows the test down instead of failing it
ATTEMPT_SPEEDS = (SPEED, 1.0, 0.5)


def _step_window(f: Flight) -> tuple[float, float] | None:
    """[1 s before the step, end of its hold] in vehicle time [s], or None (no mission)."""
    import re

    events = f.log_dir / "events.txt"
    if not events.exists():
        return None
    m = re.search(r"mission clock started at vehicle t=([0-9.]+)", events.read_text())
    onset = f.summary.get("onset_s")
    if m is None or onset is None:
        return None
    t0 = float(m.group(1)) + onset - 1.0
    return t0, t0 + 1.0 + HOLD_S


def late_answer_fraction(f: Flight) -> float:
    """Fraction of the daemon's answers around the step that came later than
    :data:`LATE_ANSWER_S` after the frame they answer (first setpoint per frame time
    stamp; re-sends on the daemon's timer are not answers); nan if unknown."""
    w = _step_window(f)
    if w is None:
        return math.nan
    first: dict[int, float] = {}
    for _, t_vehicle, ms, _, _ in f.report["setpoints_t"]:
        if t_vehicle is not None and w[0] <= t_vehicle <= w[1] and ms not in first:
            first[ms] = t_vehicle - ms * 1e-3
    if not first:
        return math.nan
    return sum(lat > LATE_ANSWER_S for lat in first.values()) / len(first)


def machine_stalled(f: Flight) -> bool:
    """True when the machine, not the link, disturbed the measured part of the flight: a
    setpoint gap above :data:`STALL_GAP_S` around the step (:func:`step_window_gap_s`),
    more than :data:`LATE_FRACTION` of the daemon's answers late
    (:func:`late_answer_fraction`), or the daemon's telemetry going stale (0.3 s of wall
    time without a datagram, which not even 30 % loss produces: p ~ 0.3^90)."""
    events = f.log_dir / "events.txt"
    if not events.exists():
        return False
    gap = step_window_gap_s(f)  # nan: no mission flown, nothing to measure
    late = late_answer_fraction(f)
    return "telemetry stale" in events.read_text() or gap > STALL_GAP_S or late > LATE_FRACTION


def fly_metrics_flight(log_dir: Path, faults: ProxyFaults) -> Flight:
    """A flight whose metrics are compared, free-running (the faithful, PX4-like model of
    a lossy link); flown again, slower each time (:data:`ATTEMPT_SPEEDS`), while the
    machine disturbs it. Every attempt disturbed fails the test, saying so."""
    seen = []
    for k, speed in enumerate(ATTEMPT_SPEEDS):
        f = fly_through_proxy(log_dir.with_name(f"{log_dir.name}-{k}"), faults, speed=speed)
        if not machine_stalled(f):
            return f
        seen.append((speed, round(step_window_gap_s(f), 3), round(late_answer_fraction(f), 3)))
        print(
            f"[campaign] {log_dir}: the machine disturbed attempt {k + 1} at {speed}x "
            f"(largest gap {seen[-1][1]} s, late answers {seen[-1][2]:.1%})"
        )
    pytest.fail(
        f"the machine disturbed all {len(ATTEMPT_SPEEDS)} attempts ((speed, largest setpoint "
        f"gap [s of vehicle time], late answers) = {seen}): these metrics would measure the "
        "machine's load, not the link"
    )


def window_metrics(f: Flight) -> dict:
    """Per-axis step metrics over the hold [onset, onset + 7 s] from flight.npz (the
    summary's RMS also covers the hand-over to AUTO.LAND, whose length varies)."""
    import numpy as np

    from autopilot.metrics import flight_metrics

    s = f.summary
    with np.load(f.log_dir / "flight.npz") as z:
        a = {k: z[k] for k in z.files}
    t = a["t_mission_s"]
    m = (t >= 0.0) & (t <= s["onset_s"] + HOLD_S)
    pos = np.stack([a[f"pos_enu_m_{c}"][m] for c in "xyz"], 1)
    ref = np.stack([a[f"ref_pos_enu_m_{c}"][m] for c in "xyz"], 1)
    eul = np.stack([a[f"euler_rad_{c}"][m] for c in ("phi", "theta", "psi")], 1)
    fm = flight_metrics(
        t[m], pos, ref, eul, np.zeros_like(pos), s["onset_s"], tuple(s["hold_enu_m"])
    )
    return {
        ax: {
            "reach_s": v.reach_s,
            "overshoot_pct": v.overshoot_pct,
            "sse_m": v.sse_m,
            "rms_m": v.rms_m,
        }
        for ax, v in fm.axes.items()
    }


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
    base, got = window_metrics(clean), window_metrics(f)
    print(f"[campaign] {name} window metrics {got}; clean {base}")
    assert _metrics_close(got, base) == []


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
