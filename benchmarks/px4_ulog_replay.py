"""Replay a real PX4 v1.14 flight log through our inner-loop model, stage by stage.

Run: ``python benchmarks/px4_ulog_replay.py LOG.ulg`` (needs ``pip install pyulog``; the
log of ``benchmarks/attitude_steps.py --autopilot px4`` is in ``LOGDIR/px4/log/``).

Each stage of :mod:`sitl_plant.px4_model` gets PX4's own logged inputs and PX4's
parameters (initial plus changed, from the log), and its output is compared with PX4's
logged output:

* allocation: ``vehicle_torque_setpoint`` + ``vehicle_thrust_setpoint`` -> motors, vs
  ``actuator_motors`` (same ``timestamp_sample``);
* attitude: ``vehicle_attitude`` + ``vehicle_attitude_setpoint`` -> rate setpoint, vs
  ``vehicle_rates_setpoint`` (only where the logged attitude setpoint, subsampled by the
  logger, is known to be the one in force);
* rate loop: P + D + FF from ``vehicle_angular_velocity`` (rate and derivative) and the
  modelled rate setpoint, plus PX4's integrator (``rate_ctrl_status``, interpolated), vs
  ``vehicle_torque_setpoint``.

Printed: RMS (and max) error per axis beside the RMS of PX4's signal, in flight
(thrust > 0.05).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from sitl_plant.px4_model import AttitudeControl, ControlAllocator, InnerLoopParams


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("ulog")
    args = ap.parse_args()
    try:
        from pyulog import ULog
    except ImportError:
        print("needs pyulog (pip install pyulog)", file=sys.stderr)
        return 2
    u = ULog(args.ulog)
    d = {x.name: x.data for x in u.data_list if x.multi_id == 0}
    params = dict(u.initial_parameters)
    for _t, k, v in u.changed_parameters:
        params[k] = v
    p = InnerLoopParams.from_px4(params)

    def report(name, err, sig, n):
        err, sig = np.array(err), np.array(sig)
        rms_e = np.sqrt((err**2).mean(0))
        rms_s = np.sqrt((sig**2).mean(0))
        print(f"{name:10s} n={n:5d}  rms error {np.array2string(rms_e, precision=5)}  "
              f"max {np.array2string(np.abs(err).max(0), precision=5)}  "
              f"rms PX4 {np.array2string(rms_s, precision=5)}")  # fmt: skip

    # allocation
    tq, th, am = d["vehicle_torque_setpoint"], d["vehicle_thrust_setpoint"], d["actuator_motors"]
    al = ControlAllocator(p)
    tidx = {t: i for i, t in enumerate(tq["timestamp_sample"])}
    n_mot = al.n
    err, sig = [], []
    for i in range(len(am["timestamp"])):
        j = tidx.get(am["timestamp_sample"][i])
        if j is None:
            continue
        k = np.searchsorted(th["timestamp_sample"], am["timestamp_sample"][i], side="right") - 1
        thrust = -float(th["xyz[2]"][k])
        if thrust < 0.05:
            continue
        a = al.allocate(tuple(float(tq[f"xyz[{n}]"][j]) for n in range(3)), thrust)
        px = [float(am[f"control[{n}]"][i]) for n in range(n_mot)]
        err.append(np.subtract(a.motors, px))
        sig.append(px)
    report("allocation", err, sig, len(err))

    # attitude
    att, rsp, asp = (
        d["vehicle_attitude"],
        d["vehicle_rates_setpoint"],
        d["vehicle_attitude_setpoint"],
    )
    ac = AttitudeControl(p)
    ta, ts = att["timestamp"], asp["timestamp"]
    qd_all = np.stack([asp[f"q_d[{n}]"] for n in range(4)], 1)

    def qd_at(t):
        k = np.searchsorted(ts, t) - 1
        if k < 0 or k + 1 >= len(ts) or not np.allclose(qd_all[k], qd_all[k + 1]):
            return None  # the setpoint may have changed between two logged samples
        return tuple(float(v) for v in qd_all[k]), float(asp["yaw_sp_move_rate"][k])

    def q_at(t):
        j = np.searchsorted(ta, t) - 1
        return None if j < 0 else tuple(float(att[f"q[{n}]"][j]) for n in range(4))

    err, sig = [], []
    for i in range(len(rsp["timestamp"])):
        t = rsp["timestamp"][i]
        sp, q = qd_at(t), q_at(t)
        if rsp["thrust_body[2]"][i] > -0.05 or sp is None or q is None:
            continue
        px = (rsp["roll"][i], rsp["pitch"][i], rsp["yaw"][i])
        err.append(np.subtract(ac.update(q, *sp), px))
        sig.append(px)
    report("attitude", err, sig, len(err))

    # rate loop
    av, st = d["vehicle_angular_velocity"], d["rate_ctrl_status"]
    kp, _ki, kd, kff = p.rate_gains
    idx = {t: i for i, t in enumerate(av["timestamp_sample"])}
    err, sig = [], []
    for i in range(len(tq["timestamp"])):
        s = tq["timestamp_sample"][i]
        j = idx.get(s)
        if j is None:
            continue
        t = av["timestamp"][j]
        sp, q = qd_at(t), q_at(t)
        k = np.searchsorted(th["timestamp_sample"], s, side="right") - 1
        if sp is None or q is None or k < 0 or -th["xyz[2]"][k] < 0.05:
            continue
        rsp_m = ac.update(q, *sp)
        rate = [float(av[f"xyz[{n}]"][j]) for n in range(3)]
        acc = [float(av[f"xyz_derivative[{n}]"][j]) for n in range(3)]
        integ = [
            np.interp(s, st["timestamp"], st[f"{a}speed_integ"]) for a in ("roll", "pitch", "yaw")
        ]
        ours = [kp[n] * (rsp_m[n] - rate[n]) - kd[n] * acc[n] + kff[n] * rsp_m[n] + integ[n]
                for n in range(3)]  # fmt: skip
        px = [float(tq[f"xyz[{n}]"][i]) for n in range(3)]
        err.append(np.subtract(ours, px))
        sig.append(px)
    report("rate loop", err, sig, len(err))
    return 0


if __name__ == "__main__":
    sys.exit(main())
