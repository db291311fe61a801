"""The step mission on real PX4 v1.14.3 SIH: our controllers through ``autopilot fly``, and
PX4's own position controller, side by side (issue 10, section 3).

    python benchmarks/px4_step.py                      # every controller + PX4's own, 2 variants
    python benchmarks/px4_step.py --controllers smc-nn-plus --variants sih --speed 1
    python benchmarks/px4_step.py --json out.json      # also write every figure as JSON

For every (variant, controller) a fresh PX4 SIH is started through
:func:`sitl_plant.px4.start_px4` (free instance, always stopped), so no flight inherits
another's estimator state. Variants: ``sih`` (PX4's default quad), ``sih-mass120``
(``SIH_MASS`` +20 % before arming, MPC_THR_HOVER left nominal), and ``virtual`` (our
virtual Pixhawk, ``sitl-plant run`` with default sensor noise and its estimator, no PX4;
``--variants virtual``). Our controllers fly
``config/missions/step.yaml`` as a subprocess ``autopilot fly --connect
udpout:127.0.0.1:<14580+N> --log DIR``. PX4's own position controller flies the same
mission reference as SET_POSITION_TARGET_LOCAL_NED position setpoints (a small pymavlink
client below, :func:`fly_px4_position`): OFFBOARD, arm, the reference's position at 50 Hz,
AUTO.LAND.

PX4 is asked to stream SIH's ground truth (HIL_STATE_QUATERNION, 50 Hz) to the same
socket, so the flight's tlog holds both the estimate (LOCAL_POSITION_NED, which the
controllers act on and the goals are measured on) and the truth.

One metrics function (:func:`autopilot.metrics.step_hold_metrics`) computes every figure
from the tlogs: per axis overshoot [%], time to stay within +-0.10 m of the target after
the step [s], RMS hold error over the 8 s before the step [m], and the max tilt [deg].
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

from autopilot.daemon import mission_end  # noqa: E402
from autopilot.frames import enu_to_ned, euler_zyx_from_quat, yaw_enu_to_ned  # noqa: E402
from autopilot.link.transport import Transport  # noqa: E402
from autopilot.metrics import step_hold_metrics  # noqa: E402
from autopilot.mission import MissionReference, load_mission  # noqa: E402
from sitl_plant.px4 import start_px4  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
MISSION = ROOT / "config" / "missions" / "step.yaml"
CONTROLLERS = ("smc-nn-plus", "se3", "pid", "smc-nn")
VARIANTS = ("sih", "sih-mass120")
PX4_OWN = "px4-position"
SIH_MASS_NOMINAL_KG = 1.0


# ---------------------------------------------------------------------------- flights
def _prepare(px4, variant: str) -> None:
    """Variant parameters (before arming) and the ground-truth stream."""
    if variant == "sih-mass120":
        r = px4.command("param", "set", "SIH_MASS", f"{1.2 * SIH_MASS_NOMINAL_KG:.3f}")
        if r.returncode != 0:
            raise RuntimeError(f"param set SIH_MASS failed: {r.stdout}{r.stderr}")
    elif variant != "sih":
        raise ValueError(f"unknown variant {variant!r}")


def _stream_truth(px4) -> None:
    port = str(px4.ports["offboard_listen"])
    px4.command("mavlink", "stream", "-u", port, "-s", "HIL_STATE_QUATERNION", "-r", "50")


def fly_ours(
    px4, controller: str, out: Path, mission: Path = MISSION, timeout_s: float = 240.0
) -> dict:
    """``autopilot fly`` with ``controller`` against ``px4``; returns what the log holds."""
    out.mkdir(parents=True, exist_ok=True)
    cmd = [
        sys.executable,
        "-m",
        "autopilot.cli",
        "fly",
        str(mission),
        "--connect",
        px4.offboard_url,
        "--sysid",
        str(px4.sysid),
        "--controller",
        controller,
        "--log",
        str(out),
        "--json",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # the truth stream goes to whoever PX4 answers on the offboard port: the daemon, once
    # it has sent its first heartbeat
    time.sleep(2.0)
    _stream_truth(px4)
    try:
        stdout, stderr = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        stdout, stderr = proc.communicate()
    (out / "stderr.txt").write_text(stderr)
    return _result_from_log(out, proc.returncode, stdout)


def fly_virtual(controller: str, out: Path, mission: Path = MISSION, timeout_s: float = 240.0):
    """``autopilot fly`` against our virtual Pixhawk (``sitl-plant run``, default sensors and
    its honest estimator, lockstep as fast as both sides compute); no ground-truth stream."""
    from autopilot.commands.demo import free_udp_ports, sitl_command

    out.mkdir(parents=True, exist_ok=True)
    p_daemon, p_hil, p_off = free_udp_ports(3)
    sitl_cmd = sitl_command(p_daemon, p_hil, p_off, realistic=True)
    with open(out / "sitl.log", "w") as sl:
        sitl = subprocess.Popen(sitl_cmd, cwd=ROOT, stdout=sl, stderr=subprocess.STDOUT)
        try:
            cmd = [
                sys.executable, "-m", "autopilot.cli", "fly", str(mission),
                "--connect", f"udpin:127.0.0.1:{p_daemon}", "--controller", controller,
                "--log", str(out), "--json",
            ]  # fmt: skip
            fly = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout_s)
        finally:
            sitl.terminate()
            try:
                sitl.wait(15)
            except subprocess.TimeoutExpired:
                sitl.kill()
    (out / "stderr.txt").write_text(fly.stderr)
    return _result_from_log(out, fly.returncode, fly.stdout)


def fly_external(controller: str, out: Path, mission: Path = MISSION) -> dict:
    """PX4 ``external`` (airframe none_iris) flying our plant (``sitl-plant run --autopilot
    external --hil-tcp``, default sensors), real time; ``autopilot fly`` on PX4's port."""
    out.mkdir(parents=True, exist_ok=True)
    px4 = start_px4("external", wait=False)
    plant = None
    try:
        cmd = [
            sys.executable, "-m", "sitl_plant.cli", "run", "--autopilot", "external",
            "--hil-tcp", f"127.0.0.1:{px4.ports['sim_tcp']}",
            "--autopilot-sysid", str(px4.sysid),
            # PX4's none_iris mixes for a quad X: the thesis airframe's arms rotated 45 deg
            "--set", "airframe.geometry=x",
        ]  # fmt: skip
        with open(out / "plant.log", "w") as pl:
            plant = subprocess.Popen(cmd, cwd=ROOT, stdout=pl, stderr=subprocess.STDOUT)
        px4.wait_ready(120.0)
        time.sleep(20.0)  # local position valid about 20 s after boot (shared notes)
        return fly_ours(px4, controller, out, mission)
    finally:
        px4.stop()
        if plant is not None:
            plant.terminate()
            try:
                plant.wait(15)
            except subprocess.TimeoutExpired:
                plant.kill()


def _result_from_log(out: Path, code: int, stdout: str) -> dict:
    """What a daemon flight directory holds, in the form :func:`flight_figures` reads."""
    try:
        summary = json.loads(stdout) if stdout.strip() else {}
    except json.JSONDecodeError:
        summary = {}
    npz = out / "flight.npz"
    if not npz.exists():
        return {"ok": False, "exit": code, "why": (out / "stderr.txt").read_text()[-800:]}
    log = np.load(npz)
    t_s = log["t_s"]
    if t_s.size == 0:
        return {"ok": False, "exit": code, "why": (out / "stderr.txt").read_text()[-800:]}
    t0 = float(t_s[0] - log["t_mission_s"][0])
    series = series_from_tlog(out / "flight.tlog")
    est = series["est"]
    k = min(50, len(t_s))
    anchor = tuple(
        float(np.mean(np.interp(t_s[:k], est[0], est[1][:, i]) - log[f"pos_enu_m_{ax}"][:k]))
        for i, ax in enumerate("xyz")
    )
    link = summary.get("link") or {}
    return {
        "ok": code == 0,
        "exit": code,
        "summary": summary,
        "t0_s": t0,
        "anchor_enu_m": anchor,
        "series": series,
        "setpoints": len(t_s),
        "interventions": link.get("interventions"),
        "thrust_map": link.get("thrust_map"),
    }


def fly_px4_position(
    px4, out: Path, mission: Path = MISSION, rate_hz: float = 50.0, timeout_s: float = 240.0
) -> dict:
    """PX4's own position controller: the mission reference as position setpoints."""
    out.mkdir(parents=True, exist_ok=True)
    m = load_mission(mission)
    ref = MissionReference(m)
    t_end, _ = mission_end(ref, m)
    link = Transport(px4.offboard_url, source_system=245, source_component=191,
                     tlog_path=out / "flight.tlog")  # fmt: skip
    mav = link.conn.mav
    sysid = px4.sysid
    deadline = time.monotonic() + timeout_s
    state = {"t_boot": None, "pos": None, "armed": False, "mode": None, "landed": None}

    def pump(wait: float = 0.01) -> None:
        link.wait(wait)
        for msg in link.drain():
            if msg.get_srcSystem() != sysid:
                continue
            t = msg.get_type()
            if t == "LOCAL_POSITION_NED":
                state["t_boot"] = msg.time_boot_ms / 1000.0
                state["pos"] = (msg.x, msg.y, msg.z)
            elif t == "HEARTBEAT" and msg.get_srcComponent() == 1:
                state["armed"] = bool(msg.base_mode & 128)
                state["mode"] = msg.custom_mode
            elif t == "EXTENDED_SYS_STATE":
                state["landed"] = msg.landed_state

    def heartbeat() -> None:
        link.send(mav.heartbeat_encode(18, 8, 0, 0, 0))

    def interval(msg_id: int, hz: float) -> None:
        link.send(mav.command_long_encode(sysid, 1, 511, 0, msg_id, 1e6 / hz, 0, 0, 0, 0, 0))

    def setpoint(pos_ned, yaw_ned: float) -> None:
        mask = 0x0DF8  # position + yaw: ignore velocity, acceleration, yaw rate
        t_ms = int((state["t_boot"] or 0.0) * 1000) & 0xFFFFFFFF
        link.send(mav.set_position_target_local_ned_encode(
            t_ms, sysid, 1, 1, mask, pos_ned[0], pos_ned[1], pos_ned[2],
            0, 0, 0, 0, 0, 0, yaw_ned, 0))  # fmt: skip

    heartbeat()
    last_hb = time.monotonic()
    for mid in (32, 31, 30, 245):  # LOCAL_POSITION_NED, ATTITUDE_QUATERNION, ATTITUDE, EXT_SYS
        interval(mid, 50.0 if mid != 245 else 5.0)
    while state["pos"] is None and time.monotonic() < deadline:
        pump(0.05)
        if time.monotonic() - last_hb > 1.0:
            heartbeat()
            last_hb = time.monotonic()
    _stream_truth(px4)
    if state["pos"] is None:
        link.close()
        return {"ok": False, "why": "no LOCAL_POSITION_NED"}
    n0 = state["pos"]
    anchor_enu = (n0[1], n0[0], -n0[2])
    yaw0 = yaw_enu_to_ned(ref.sample(0.0).yaw_rad)

    def ref_ned(t_m: float):
        r = ref.sample(max(0.0, t_m))
        p = r.pos_enu_m
        pe = (p[0] + anchor_enu[0], p[1] + anchor_enu[1], p[2] + anchor_enu[2])
        return enu_to_ned(pe), yaw_enu_to_ned(r.yaw_rad)

    period = 1.0 / rate_hz
    phase = "prestream"
    t_phase = time.monotonic()
    t0 = None
    last_sp = 0.0
    ok = False
    while time.monotonic() < deadline:
        pump(0.002)
        now = time.monotonic()
        if now - last_hb > 1.0:
            heartbeat()
            last_hb = now
        tb = state["t_boot"] or 0.0
        if now - last_sp >= period and phase != "landing":
            last_sp = now
            if t0 is None:
                setpoint(enu_to_ned(anchor_enu), yaw0)
            else:
                p, y = ref_ned(tb - t0)
                setpoint(p, y)
        if phase == "prestream" and now - t_phase > 1.0:
            link.send(mav.command_long_encode(sysid, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0))
            phase, t_phase = "offboard", now
        elif phase == "offboard":
            if state["mode"] == 393216:
                link.send(mav.command_long_encode(sysid, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
                phase, t_phase = "arming", now
            elif now - t_phase > 2.0:
                phase = "prestream"
        elif phase == "arming":
            if state["armed"]:
                t0 = tb
                phase = "mission"
            elif now - t_phase > 2.0:
                link.send(mav.command_long_encode(sysid, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
                t_phase = now
        elif phase == "mission" and tb - t0 >= t_end:
            link.send(mav.command_long_encode(sysid, 1, 176, 0, 1, 4, 6, 0, 0, 0, 0))
            phase, t_phase = "landing", now
        elif phase == "landing":
            if not state["armed"]:
                ok = True
                break
            if now - t_phase > 3.0 and state["mode"] != 100925440:
                link.send(mav.command_long_encode(sysid, 1, 176, 0, 1, 4, 6, 0, 0, 0, 0))
                t_phase = now
    link.close()
    if t0 is None:
        return {"ok": False, "why": f"never armed (phase {phase})"}
    return {
        "ok": ok,
        "exit": 0 if ok else 1,
        "t0_s": t0,
        "anchor_enu_m": anchor_enu,
        "series": series_from_tlog(out / "flight.tlog"),
    }


# ---------------------------------------------------------------------------- logs
def series_from_tlog(path: Path) -> dict:
    """Time series of the vehicle's messages in a tlog (vehicle clock, seconds).

    ``est``: LOCAL_POSITION_NED as (t, pos ENU (N, 3)); ``att``: ATTITUDE_QUATERNION as
    (t, euler (N, 3), thesis frames); ``truth``: HIL_STATE_QUATERNION as (t, pos ENU
    (N, 3)) from lat/lon/alt on a flat Earth about its first sample (None without it),
    stamped with the newest vehicle time received before it when its time_usec is 0 (SIH).
    """
    conn = mavutil.mavlink_connection(str(path), dialect="common")
    est_t, est_p, att_t, att_e, tr_t, tr_p = [], [], [], [], [], []
    lat0 = None
    t_last = None  # SIH sends HIL_STATE_QUATERNION with time_usec = 0: stamp it on arrival
    while True:
        msg = conn.recv_match(type=["LOCAL_POSITION_NED", "ATTITUDE_QUATERNION",
                                    "HIL_STATE_QUATERNION"])  # fmt: skip
        if msg is None:
            break
        t = msg.get_type()
        if t == "LOCAL_POSITION_NED":
            t_last = msg.time_boot_ms / 1000.0
            est_t.append(t_last)
            est_p.append((msg.y, msg.x, -msg.z))
        elif t == "ATTITUDE_QUATERNION":
            from autopilot.frames import q_frd_ned_to_flu_enu

            q = q_frd_ned_to_flu_enu((msg.q1, msg.q2, msg.q3, msg.q4))
            t_last = max(t_last or 0.0, msg.time_boot_ms / 1000.0)
            att_t.append(msg.time_boot_ms / 1000.0)
            att_e.append(euler_zyx_from_quat(q))
        elif t_last is not None:
            lat, lon, alt = msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3
            if lat0 is None:
                lat0, lon0, alt0 = lat, lon, alt
            n = math.radians(lat - lat0) * 6378137.0
            e = math.radians(lon - lon0) * 6378137.0 * math.cos(math.radians(lat0))
            tr_t.append(msg.time_usec / 1e6 if msg.time_usec else t_last)
            tr_p.append((e, n, alt - alt0))

    def arr(t, v):
        if not t:
            return None
        tt = np.asarray(t)
        order = np.argsort(tt, kind="stable")
        return tt[order], np.asarray(v)[order]

    return {"est": arr(est_t, est_p), "att": arr(att_t, att_e), "truth": arr(tr_t, tr_p)}


def flight_figures(result: dict, mission: Path = MISSION) -> dict | None:
    """The metrics of one flight (estimate and truth) from its tlog series."""
    if "series" not in result or result["series"]["est"] is None:
        return None
    m = load_mission(mission)
    ref = MissionReference(m)
    t_end, _ = mission_end(ref, m)
    onset = ref.step_onset_s
    hold = ref.pre_step_hold.pos_enu_m
    target = ref.sample(t_end).pos_enu_m
    t0 = result["t0_s"]
    anchor = np.asarray(result["anchor_enu_m"])
    te, pe = result["series"]["est"]
    att = result["series"]["att"]
    eul = None
    if att is not None:
        eul = np.stack([np.interp(te, att[0], att[1][:, i]) for i in range(3)], axis=1)
    est = step_hold_metrics(te - t0, pe - anchor, onset, hold, target, t_end, euler_rad=eul)
    truth = None
    tr = result["series"]["truth"]
    if tr is not None and tr[0].size > 10:
        tt, pt = tr
        # truth in the mission frame: its offset from the estimate at the mission start
        k = (te >= t0) & (te <= t0 + 1.0)
        if np.any(k):
            off = np.array([np.mean(np.interp(te[k], tt, pt[:, i]) - pe[k, i]) for i in range(3)])
            truth = step_hold_metrics(tt - t0, pt - off - anchor, onset, hold, target, t_end)
    return {"est": est, "truth": truth}


# ---------------------------------------------------------------------------- table
def _fmt(v, spec: str = ".1f") -> str:
    return "-" if v is None else format(v, spec)


def table(rows: list[dict]) -> str:
    """Markdown table of the figures (estimate; truth in brackets for hold RMS)."""
    head = (
        "| variant | controller | exit | overshoot x / y / z [%] | within ±0.10 m after "
        "x / y / z [s] | hold RMS x / y / z [m] (truth) | max tilt [deg] |\n"
        "|---|---|---|---|---|---|---:|"
    )
    out = [head]
    for r in rows:
        f = r.get("figures")
        if f is None:
            out.append(f"| {r['variant']} | {r['controller']} | {r.get('exit')} | failed | | | |")
            continue
        a = f["est"]["axes"]
        tr = f["truth"]["axes"] if f["truth"] else None
        ov = " / ".join(_fmt(a[k].overshoot_pct) for k in "xyz")
        st = " / ".join(_fmt(a[k].settle_s, ".2f") for k in "xyz")
        hr = " / ".join(_fmt(a[k].hold_rms_m, ".3f") for k in "xyz")
        if tr is not None:
            hr += " (" + " / ".join(_fmt(tr[k].hold_rms_m, ".3f") for k in "xyz") + ")"
        tilt = _fmt(f["est"]["max_tilt_deg"])
        out.append(f"| {r['variant']} | {r['controller']} | {r.get('exit')} | {ov} | {st} | "
                   f"{hr} | {tilt} |")  # fmt: skip
    return "\n".join(out)


def truth_table(rows: list[dict]) -> str:
    """The same figures on SIH's ground truth (HIL_STATE_QUATERNION)."""
    out = [
        "| variant | controller | overshoot x / y / z [%] | within ±0.10 m x / y / z [s] "
        "| SSE x / y / z [m] |\n|---|---|---|---|---|"
    ]
    for r in rows:
        f = r.get("figures")
        if not f or not f["truth"]:
            continue
        a = f["truth"]["axes"]
        out.append(
            f"| {r['variant']} | {r['controller']} | "
            + " / ".join(_fmt(a[k].overshoot_pct) for k in "xyz")
            + " | "
            + " / ".join(_fmt(a[k].settle_s, ".2f") for k in "xyz")
            + " | "
            + " / ".join(_fmt(a[k].sse_m, ".3f") for k in "xyz")
            + " |"
        )
    return "\n".join(out)


def _jsonable(rows: list[dict]) -> list[dict]:
    out = []
    for r in rows:
        f = r.get("figures")
        d = {k: v for k, v in r.items() if k != "figures"}
        if f:
            d["est"] = {k: v.as_dict() for k, v in f["est"]["axes"].items()}
            d["max_tilt_deg"] = f["est"]["max_tilt_deg"]
            if f["truth"]:
                d["truth"] = {k: v.as_dict() for k, v in f["truth"]["axes"].items()}
        out.append(d)
    return out


def run_one(variant: str, controller: str, speed: float, workdir: Path) -> dict:
    """One fresh PX4 SIH, one flight; the row of the table."""
    t_wall = time.monotonic()
    out = workdir / f"{variant}-{controller}"
    if variant == "external":
        if controller == PX4_OWN:
            return {"variant": variant, "controller": controller, "exit": None, "figures": None,
                    "why": "not flown"}  # fmt: skip
        res = fly_external(controller, out)
    elif variant == "virtual":
        if controller == PX4_OWN:
            return {"variant": variant, "controller": controller, "exit": None, "figures": None,
                    "why": "the virtual Pixhawk has no position controller"}  # fmt: skip
        res = fly_virtual(controller, out)
    else:
        px4 = start_px4("sih", speed=speed)
        try:
            _prepare(px4, variant)
            if controller == PX4_OWN:
                res = fly_px4_position(px4, out)
            else:
                res = fly_ours(px4, controller, out)
        finally:
            px4.stop()
    if "t0_s" in res:
        meta = {"t0_s": res["t0_s"], "anchor_enu_m": list(res["anchor_enu_m"])}
        (out / "meta.json").write_text(json.dumps(meta))
    row = {
        "variant": variant,
        "controller": controller,
        "exit": res.get("exit"),
        "ok": res.get("ok"),
        "interventions": res.get("interventions"),
        "thrust_map": res.get("thrust_map"),
        "log": str(out),
        "wall_s": round(time.monotonic() - t_wall, 1),
    }
    try:
        row["figures"] = flight_figures(res)
    except ValueError as exc:
        row["figures"] = None
        row["why"] = str(exc)
    if not res.get("ok") and "why" in res:
        row["why"] = res["why"]
    return row


def figures_from_dir(out: Path) -> dict | None:
    """Recompute the figures of a kept flight directory (``meta.json`` + ``flight.tlog``)."""
    meta = json.loads((out / "meta.json").read_text())
    meta["series"] = series_from_tlog(out / "flight.tlog")
    return flight_figures(meta)


#: The ablation: each part of smc-nn-plus's product-loop design switched off on its own
#: (``extra_gains.smc_nn_plus`` overrides).
ABLATION = (
    ("full design", {}),
    ("no prediction (predict_s 0)", {"predict_s": 0.0}),
    ("no observer: reported velocity, no DOB", {"vel_obs_omega": 0.0, "dob_omega": 0.0}),
    ("velocity observer, no DOB", {"dob_omega": 0.0}),
    ("DOB, no thrust effectiveness", {"thrust_adapt_rate": 0.0}),
    ("DOB + ISM integral (k_i 0.5 / 1.0)", {"ki_xy": 0.5, "ki_z": 1.0}),
    ("no NN adaptation (alpha, beta fixed)", {"use_alpha_nn": 0.0, "use_beta_nn": 0.0}),
    ("no yaw limit", {"yaw_err_max_deg": 0.0}),
    ("tilt cone 40 deg (the link clamps at 12)", {"tilt_margin_deg": -28.0}),
)


def ablation(sensors: str = "default", seed: int = 1) -> str:
    """In-process ablation in the product loop (``--loop px4``): markdown table.

    Each row flies step, step-mass120 and step-wind with one part switched off; figures
    on the plant's true position (the in-process log): overshoot [%], time to stay within
    +-0.10 m and +-0.02 m after the step [s].
    """
    import dataclasses

    from autopilot.config import load_quad_config
    from sitl_plant.scenario import load_scenario
    from sitl_plant.simulate import simulate

    base = load_quad_config()
    rows = [
        "| variant | scenario | overshoot x / y / z [%] | within ±0.10 m x / y / z [s] "
        "| within ±0.02 m x / y / z [s] | status |\n|---|---|---|---|---|---|"
    ]
    for label, over in ABLATION:
        extra = dict(base.extra_gains)
        plus = dict(extra.get("smc_nn_plus", {}))
        if "tilt_margin_deg" in over:
            # a 40 deg cone: the margin cannot be negative, so the link limit is raised
            lim = dataclasses.replace(base.limits, tilt_max_deg=40.5)
            cfg0 = dataclasses.replace(base, limits=lim)
            over = {}
        else:
            cfg0 = base
        plus.update(over)
        extra["smc_nn_plus"] = plus
        cfg = dataclasses.replace(cfg0, extra_gains=extra)
        for sc_name in ("step", "step-mass120", "step-wind"):
            sc = load_scenario(sc_name)
            sc = dataclasses.replace(
                sc, world=dataclasses.replace(sc.world, sensors=sensors, seed=seed)
            )
            r = simulate(sc, cfg, "smc-nn-plus", loop="px4")
            target = tuple(float(v) for v in r.log.ref_pos_enu_m[-1])
            fig = step_hold_metrics(r.log.t_s, r.log.pos_enu_m, r.onset_s, r.hold_enu_m, target)
            a = fig["axes"]
            m = r.metrics.axes
            rows.append(
                f"| {label} | {sc_name} | "
                + " / ".join(_fmt(a[k].overshoot_pct) for k in "xyz")
                + " | "
                + " / ".join(_fmt(a[k].settle_s, ".2f") for k in "xyz")
                + " | "
                + " / ".join(_fmt(m[k].reach_s, ".2f") for k in "xyz")
                + f" | {r.status} |"
            )
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--controllers", default=",".join((*CONTROLLERS, PX4_OWN)))
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--speed", type=float, default=1.0, help="PX4 SIH speed factor")
    ap.add_argument("--out", type=Path, default=None, help="keep the logs here")
    ap.add_argument("--json", type=Path, default=None, help="write the figures as JSON")
    ap.add_argument(
        "--ablation",
        choices=("ideal", "default"),
        default=None,
        help="instead: the in-process ablation (--loop px4) with these sensors",
    )
    args = ap.parse_args(argv)
    if args.ablation:
        print(ablation(args.ablation))
        return 0
    workdir = args.out or Path(tempfile.mkdtemp(prefix="px4-step-"))
    rows = []
    for variant in args.variants.split(","):
        for c in args.controllers.split(","):
            print(f"[px4_step] {variant} / {c} ...", file=sys.stderr, flush=True)
            row = run_one(variant, c, args.speed, workdir)
            rows.append(row)
            print(table([row]).splitlines()[-1], file=sys.stderr, flush=True)
    print(f"PX4 v1.14.3 SIH, speed {args.speed:g}x, mission {MISSION.name}; logs in {workdir}")
    print("Estimate (LOCAL_POSITION_NED), hold RMS on the truth in brackets:\n")
    print(table(rows))
    print("\nGround truth (HIL_STATE_QUATERNION):\n")
    print(truth_table(rows))
    if args.json:
        args.json.write_text(json.dumps(_jsonable(rows), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
