"""Attitude steps through SET_ATTITUDE_TARGET: real PX4 vs our virtual Pixhawk, same plant.

Run: ``python benchmarks/attitude_steps.py [--autopilot both|px4|virtual] [--short]``

Both autopilots fly our plant (thesis airframe as a quad-X, ``--sensors default``) over
the HIL link:

* ``px4``: the bundled PX4 v1.14.3 SITL in ``external`` mode (airframe 10016 none_iris,
  stock MC_* gains), a TCP client of our plant (``sitl-plant run --autopilot external
  --hil-tcp 127.0.0.1:4560+N --autopilot-sysid N+1``). Its rotor geometry (CA_ROTOR*) is
  set over MAVLink to the plant's, as a user configures the real airframe;
* ``virtual``: ``sitl-plant run`` with our virtual Pixhawk (PX4 v1.14 inner-loop model,
  :mod:`sitl_plant.px4_model`, the geometry from the same airframe file).

One client (pymavlink, system 245 component 191, MAV_TYPE_ONBOARD_CONTROLLER heartbeats)
drives both with the same sequence, timed on the vehicle's clock (ATTITUDE
``time_boot_ms``): stream level setpoints, OFFBOARD, arm, climb to 3 m on a slow altitude
hold, then roll/pitch doublets of 5 and 15 deg (each: +a for 1.5 s, level 1.5 s, -a 1.5 s,
level 1.5 s), then an open-loop thrust step (+0.05 for 0.6 s). The altitude hold (same
law for both) only trims thrust; the attitude commands are identical steps.

Per step it reports, from the ATTITUDE stream: the 10-90 % rise time [s], the overshoot
[% of the step] and the 2 % settling time, averaged over the step's + and - halves, and for
the thrust step the change of vertical speed after 0.5 s. ``--json`` prints one object.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

REPO = Path(__file__).resolve().parents[1]

#: (label, axis 0 roll / 1 pitch, amplitude [deg]) in flight order.
STEPS_FULL = (("roll 5", 0, 5.0), ("pitch 5", 1, 5.0), ("roll 15", 0, 15.0), ("pitch 15", 1, 15.0))
STEPS_SHORT = (("roll 15", 0, 15.0), ("pitch 5", 1, 5.0))
HOLD_S = 1.5  # each quarter of a doublet
TAKEOFF_S = 6.0
Z_REF_M = 3.0
THRUST_STEP = 0.05
THRUST_STEP_S = 0.6


# ----------------------------------------------------------------------------- analysis
def step_metrics(t, y, t0: float, y0: float, y1: float, t_end: float) -> dict[str, float]:
    """Rise time 10-90 %, overshoot [%] and 2 % settling time of one step (t0 -> t_end).

    ``t`` [s], ``y`` samples; the step goes from ``y0`` to ``y1`` at ``t0``. Crossing times
    are interpolated linearly between samples.
    """
    amp = y1 - y0
    pts = [(ti, (yi - y0) / amp) for ti, yi in zip(t, y, strict=True) if t0 <= ti <= t_end]
    if len(pts) < 5:
        return {"rise_s": math.nan, "overshoot_pct": math.nan, "settle_s": math.nan}

    def cross(level: float) -> float:
        for (ta, a), (tb, b) in zip(pts, pts[1:], strict=False):
            if a < level <= b:
                return ta + (level - a) / (b - a) * (tb - ta)
        return math.nan

    rise = cross(0.9) - cross(0.1)
    peak = max(v for _, v in pts)
    settle = t0
    for ti, v in pts:
        if abs(v - 1.0) > 0.02:
            settle = ti
    return {
        "rise_s": rise,
        "overshoot_pct": max(0.0, (peak - 1.0) * 100.0),
        "settle_s": settle - t0,
    }


def _mean(vals):
    vals = [v for v in vals if math.isfinite(v)]
    return sum(vals) / len(vals) if vals else math.nan


# ----------------------------------------------------------------------------- client
@dataclass
class Flight:
    """What one client run recorded (vehicle clock)."""

    att: list[tuple[float, float, float]] = field(default_factory=list)  # t, roll, pitch
    vz: list[tuple[float, float]] = field(default_factory=list)  # t, vz NED [m/s]
    marks: dict[str, float] = field(default_factory=dict)  # phase name -> start t [s]
    t_armed: float | None = None
    error: str | None = None


class SequenceClient:
    """Drives one vehicle through the sequence (see the module docstring)."""

    def __init__(self, url: str, target_sysid: int, steps, hover_u: float, timeout_s: float):
        self.m = mavutil.mavlink_connection(url, source_system=245, source_component=191)
        self.target = target_sysid
        self.steps = steps
        self.hover_u = hover_u
        self.timeout_s = timeout_s
        self.flight = Flight()
        self.z = 0.0
        self.vz = 0.0
        self.z_int = 0.0
        self.armed = False
        self.mode = 0
        self.have_pos = False
        self._last_cmd = -10.0

    # -- helpers
    def _hb(self) -> None:
        self.m.mav.heartbeat_send(18, 8, 0, 0, 4)

    def _send(self, t_ms: int, roll: float, pitch: float, thrust: float) -> None:
        cr, sr = math.cos(roll / 2), math.sin(roll / 2)
        cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
        q = [cr * cp, sr * cp, cr * sp, -sr * sp]  # FRD->NED, yaw 0 (north)
        thrust = min(1.0, max(0.0, thrust))
        self.m.mav.set_attitude_target_send(t_ms, self.target, 1, 0x07, q, 0, 0, 0, thrust)

    def _command(self, cmd: int, *p: float) -> None:
        ps = list(p) + [0.0] * (7 - len(p))
        self.m.mav.command_long_send(self.target, 1, cmd, 0, *ps)

    def set_param(self, name: str, value: float) -> None:
        """PARAM_SET (REAL32)."""
        self.m.mav.param_set_send(self.target, 1, name.encode(), value, 9)

    def schedule(self):
        """[(name, t_start, t_end, roll, pitch, kind)] after arming (kind: hold/open)."""
        out = [("takeoff", 0.0, TAKEOFF_S, 0.0, 0.0, "hold")]
        t = TAKEOFF_S
        for label, axis, amp in self.steps:
            a = math.radians(amp)
            for sign, name in ((1, "+"), (0, "0+"), (-1, "-"), (0, "0-")):
                r = a * sign if axis == 0 else 0.0
                p = a * sign if axis == 1 else 0.0
                out.append((f"{label} {name}", t, t + HOLD_S, r, p, "hold"))
                t += HOLD_S
        out.append(("thrust +", t, t + THRUST_STEP_S, 0.0, 0.0, "open+"))
        t += THRUST_STEP_S
        out.append(("thrust -", t, t + THRUST_STEP_S, 0.0, 0.0, "open-"))
        t += THRUST_STEP_S
        out.append(("settle", t, t + 1.0, 0.0, 0.0, "hold"))
        return out, t + 1.0

    def run(self) -> Flight:
        """Fly the sequence; returns the recording (``error`` set on failure)."""
        f = self.flight
        sched, t_total = self.schedule()
        wall0 = time.monotonic()
        last_hb = -10.0
        t_first = None
        u_hold = self.hover_u
        phase_i = 0
        while True:
            now = time.monotonic()
            if now - wall0 > self.timeout_s:
                f.error = f"timeout after {self.timeout_s:.0f} s (armed: {self.armed})"
                break
            if now - last_hb > 1.0:
                self._hb()
                last_hb = now
            msg = self.m.recv_match(blocking=True, timeout=0.2)
            if msg is None:
                continue
            typ = msg.get_type()
            if msg.get_srcSystem() != self.target and typ != "BAD_DATA":
                continue
            if typ == "HEARTBEAT" and msg.get_srcComponent() == 1:
                self.armed = bool(msg.base_mode & 128)
                self.mode = msg.custom_mode
            elif typ == "LOCAL_POSITION_NED":
                self.z, self.vz = -msg.z, -msg.vz
                self.have_pos = True
                f.vz.append((msg.time_boot_ms * 1e-3, msg.vz))
            elif typ == "ATTITUDE":
                t = msg.time_boot_ms * 1e-3
                t_ms = msg.time_boot_ms
                if t_first is None:
                    t_first = t
                    self._command(511, 30, 4000)  # ATTITUDE at 250 Hz
                if self.armed and f.t_armed is None:
                    f.t_armed = t
                if f.t_armed is not None:
                    f.att.append((t, msg.roll, msg.pitch))
                if f.t_armed is None:
                    # stream level idle setpoints, then OFFBOARD and ARM (retried)
                    self._send(t_ms, 0.0, 0.0, 0.0)
                    ready = self.have_pos and t - t_first > 1.0
                    if ready and now - self._last_cmd > 0.5:
                        self._last_cmd = now
                        if self.mode != 393216:
                            self._command(176, 1, 6, 0)
                        else:
                            self._command(400, 1)
                    continue
                ta = t - f.t_armed
                while phase_i < len(sched) and ta >= sched[phase_i][2]:
                    phase_i += 1
                if phase_i >= len(sched):
                    self._send(t_ms, 0.0, 0.0, u_hold)
                    break
                name, t0, _t1, roll, pitch, kind = sched[phase_i]
                f.marks.setdefault(name, f.t_armed + t0)
                z_ref = Z_REF_M * min(1.0, ta / (0.7 * TAKEOFF_S))
                if kind == "hold":
                    e = z_ref - self.z
                    self.z_int = max(-0.1, min(0.1, self.z_int + 0.02 * e * 0.004))
                    u_hold = self.hover_u + 0.04 * e - 0.06 * self.vz + self.z_int
                    u = u_hold / max(0.5, math.cos(roll) * math.cos(pitch))
                else:
                    u = u_hold + (THRUST_STEP if kind == "open+" else -THRUST_STEP)
                self._send(t_ms, roll, pitch, u)
        if f.t_armed is None and f.error is None:
            f.error = "never armed"
        # disarm (force) so the vehicle does not sit armed without a stream
        for _ in range(3):
            self._command(400, 0, 21196)
            time.sleep(0.05)
        return f


def analyse(f: Flight, steps) -> dict:
    """Step metrics per doublet (mean of its + and - halves) and the thrust step."""
    out: dict[str, dict[str, float]] = {}
    t = [a[0] for a in f.att]
    for label, axis, amp in steps:
        a = math.radians(amp)
        y = [s[1 + axis] for s in f.att]
        res = []
        for half, y0, y1 in (("+", 0.0, a), ("-", 0.0, -a)):
            t0 = f.marks.get(f"{label} {half}")
            if t0 is None:
                continue
            res.append(step_metrics(t, y, t0, y0, y1, t0 + HOLD_S))
        out[label] = {
            k: _mean([r[k] for r in res]) for k in ("rise_s", "overshoot_pct", "settle_s")
        }
    t0 = f.marks.get("thrust +")
    if t0 is not None and len(f.vz) > 3:
        tv = [v[0] for v in f.vz]
        vv = [-v[1] for v in f.vz]  # up positive

        def at(tt: float) -> float:
            for i in range(len(tv) - 1):
                ta, tb, a, b = tv[i], tv[i + 1], vv[i], vv[i + 1]
                if ta <= tt <= tb:
                    return a + (b - a) * (tt - ta) / (tb - ta) if tb > ta else a
            return math.nan

        out["thrust +0.05"] = {"dvz_0.5s_m_s": at(t0 + 0.5) - at(t0)}
    return out


# ----------------------------------------------------------------------------- vehicles
def _airframe_file(tmp: Path) -> Path:
    src = (REPO / "config" / "quad_thesis.yaml").read_text()
    if "geometry: plus" not in src:
        raise RuntimeError("config/quad_thesis.yaml: expected 'geometry: plus' to switch to x")
    p = tmp / "quad_thesis_x.yaml"
    p.write_text(src.replace("geometry: plus", "geometry: x"))
    return p


def _hover_u(cfg_path: Path) -> float:
    from autopilot.config import load_quad_config

    return load_quad_config(cfg_path).airframe.hover_throttle


def _plant_cmd(cfg_path: Path, extra: list[str]) -> list[str]:
    return [
        sys.executable, "-m", "sitl_plant.cli", "run", "--config", str(cfg_path),
        "--sensors", "default", "--seed", "1", "--log-level", "WARNING", *extra,
    ]  # fmt: skip


def _free_udp_ports(n: int) -> list[int]:
    import socket

    socks, ports = [], []
    for _ in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        socks.append(s)
        ports.append(s.getsockname()[1])
    for s in socks:
        s.close()
    return ports


def _stop(p: subprocess.Popen) -> None:
    if p.poll() is None:
        p.terminate()
        try:
            p.wait(5)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(5)


def fly_virtual(cfg_path: Path, steps, timeout_s: float, log_dir: Path) -> Flight:
    """Our virtual Pixhawk (memory HIL link) on the plant."""
    p_bind, p_remote = _free_udp_ports(2)
    cmd = _plant_cmd(cfg_path, [
        "--hil-link", "memory", "--no-gcs",
        "--offboard-bind", f"127.0.0.1:{p_bind}", "--offboard-remote", f"127.0.0.1:{p_remote}",
    ])  # fmt: skip
    with open(log_dir / "virtual.log", "w") as lf:
        proc = subprocess.Popen(cmd, cwd=REPO, stdout=lf, stderr=subprocess.STDOUT)
        try:
            client = SequenceClient(
                f"udpin:127.0.0.1:{p_remote}", 1, steps, _hover_u(cfg_path), timeout_s
            )
            return client.run()
        finally:
            _stop(proc)


def fly_px4(cfg_path: Path, steps, timeout_s: float, log_dir: Path) -> Flight:
    """Real PX4 v1.14.3 (external) on the plant; CA_ROTOR* set to the plant's geometry."""
    from autopilot.config import load_quad_config
    from sitl_plant.px4 import reserve_instance, start_px4
    from sitl_plant.px4_model import rotors_for_airframe

    n, lock = reserve_instance()
    try:
        plant = subprocess.Popen(
            _plant_cmd(
                cfg_path,
                [
                    "--autopilot",
                    "external",
                    "--hil-tcp",
                    f"127.0.0.1:{4560 + n}",
                    "--autopilot-sysid",
                    str(n + 1),
                ],
            ),  # fmt: skip
            cwd=REPO,
            stdout=open(log_dir / "plant_px4.log", "w"),  # noqa: SIM115
            stderr=subprocess.STDOUT,
        )
        try:
            time.sleep(1.0)
            px4 = start_px4("external", instance=n, wait=False, workdir=log_dir / "px4")
            try:
                client = SequenceClient(
                    f"udpout:127.0.0.1:{14580 + n}", n + 1, steps, _hover_u(cfg_path), timeout_s
                )
                client._hb()
                af = load_quad_config(cfg_path).airframe
                rotors = rotors_for_airframe(af.geometry, af.arm_length_m, (0, 2, 1, 3))
                px4.wait_ready(timeout_s)
                for _ in range(2):  # PARAM_SET over UDP: send twice
                    for i, r in enumerate(rotors):
                        client.set_param(f"CA_ROTOR{i}_PX", r.position_frd_m[0])
                        client.set_param(f"CA_ROTOR{i}_PY", r.position_frd_m[1])
                    time.sleep(0.2)
                return client.run()
            finally:
                px4.stop()
        finally:
            _stop(plant)
    finally:
        lock.close()


def run(which: str, short: bool, timeout_s: float, log_dir: Path) -> dict:
    """Fly the selected autopilots (in parallel threads) and analyse; returns the report."""
    steps = STEPS_SHORT if short else STEPS_FULL
    cfg = _airframe_file(log_dir)
    flights: dict[str, Flight] = {}
    errors: dict[str, str] = {}

    def go(name, fn):
        try:
            flights[name] = fn(cfg, steps, timeout_s, log_dir)
        except Exception as exc:  # noqa: BLE001 - reported
            errors[name] = f"{type(exc).__name__}: {exc}"

    names = ("px4", "virtual") if which == "both" else (which,)
    threads = [
        threading.Thread(target=go, args=(n, fly_px4 if n == "px4" else fly_virtual)) for n in names
    ]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    report: dict = {"steps": [s[0] for s in steps], "results": {}, "errors": dict(errors)}
    for name, f in flights.items():
        if f.error:
            report["errors"][name] = f.error
        report["results"][name] = analyse(f, steps)
    return report


def format_report(rep: dict) -> str:
    """A text table: per step and metric, PX4, virtual and virtual/PX4."""
    res = rep["results"]
    lines = []
    hdr = f"{'step':14s} {'metric':15s} {'PX4':>9s} {'virtual':>9s} {'ratio':>7s}"
    lines += [hdr, "-" * len(hdr)]
    keys = list(next(iter(res.values())).keys()) if res else []
    for step in keys:
        for metric in next(iter(res.values()))[step]:
            a = res.get("px4", {}).get(step, {}).get(metric, math.nan)
            b = res.get("virtual", {}).get(step, {}).get(metric, math.nan)
            ratio = b / a if a and math.isfinite(a) and math.isfinite(b) else math.nan
            lines.append(f"{step:14s} {metric:15s} {a:9.3f} {b:9.3f} {ratio:7.2f}")
    for k, v in rep["errors"].items():
        lines.append(f"error {k}: {v}")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--autopilot", choices=("both", "px4", "virtual"), default="both")
    ap.add_argument("--short", action="store_true", help="roll 15 and pitch 5 only (the test)")
    ap.add_argument("--timeout", type=float, default=150.0, help="wall-clock cap per flight [s]")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--log-dir", type=Path, default=None)
    args = ap.parse_args()
    log_dir = args.log_dir or Path(tempfile.mkdtemp(prefix="attitude-steps-"))
    log_dir.mkdir(parents=True, exist_ok=True)
    rep = run(args.autopilot, args.short, args.timeout, log_dir)
    print(json.dumps(rep) if args.json else format_report(rep))
    print(f"logs: {log_dir}", file=sys.stderr)
    return 1 if rep["errors"] else 0


if __name__ == "__main__":
    sys.exit(main())
