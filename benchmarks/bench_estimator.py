"""Benchmark of the honest estimator (sitl_plant/vehicle/estimator.py): speed and accuracy.

Speed: feeds pre-generated HIL_SENSOR / HIL_GPS samples (the plant's default sensor
models, 250 Hz IMU, 10 Hz GPS with 0.2 s delay, a hovering vehicle turning slowly) and
prints microseconds per call of ``update_sensors``, ``update_gps`` and ``output``, and
the best all-in cost per IMU step (one loop, no per-call timers).

Accuracy (``--accuracy N``): flies the tests' 60 s flight (tests/test_estimator.py) with
N seeds per sensor profile and prints the worst position / attitude errors after 5 s.

Run: ``python benchmarks/bench_estimator.py [--accuracy 10]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys
import time

import numpy as np

from autopilot.frames import quat_from_euler_zyx
from sitl_plant.sensors import PROFILES, SensorConfig, SensorSuite, Truth
from sitl_plant.vehicle.estimator import Estimator, EstimatorConfig

RATE_HZ = 250.0


def make_samples(seconds: float, seed: int = 0):
    """(sensor samples, {index: gps sample}) of a hover with a slow yaw turn."""
    scfg = SensorConfig(gps_delay_s=0.2)
    suite = SensorSuite(PROFILES["default"], scfg, np.random.default_rng(seed), 1.0 / RATE_HZ)
    sensors, gps = [], {}
    n = int(seconds * RATE_HZ)
    for k in range(n):
        t = (k + 1) / RATE_HZ
        psi = 0.2 * math.sin(0.3 * t)
        truth = Truth(
            t_s=t,
            pos_enu_m=(0.0, 0.0, 5.0),
            vel_enu_m_s=(0.0, 0.0, 0.0),
            q_flu_to_enu=quat_from_euler_zyx(0.0, 0.0, psi),
            rate_flu_rad_s=(0.0, 0.0, 0.06 * math.cos(0.3 * t)),
            specific_force_flu_m_s2=(0.0, 0.0, 9.81),
        )
        sensors.append(suite.sample(truth))
        fix = suite.gps(truth)
        if fix is not None:
            gps[k] = fix
    cfg = EstimatorConfig(
        mag_declination_deg=scfg.mag_declination_deg,
        mag_inclination_deg=scfg.mag_inclination_deg,
        gps_delay_s=0.2,
    )
    return cfg, sensors, gps


def bench(seconds: float, repeats: int) -> None:
    cfg, sensors, gps = make_samples(seconds)
    best = None
    for _ in range(repeats):
        est = Estimator(cfg)
        t_sens = t_gps = t_out = 0.0
        clock = time.perf_counter
        for k, s in enumerate(sensors):
            t0 = clock()
            est.update_sensors(s)
            t1 = clock()
            fix = gps.get(k)
            if fix is not None:
                est.update_gps(fix)
                t_gps += clock() - t1
            t2 = clock()
            est.output()
            t_out += clock() - t2
            t_sens += t1 - t0
        res = (t_sens, t_gps, t_out)
        best = res if best is None or sum(res) < sum(best) else best
    t_sens, t_gps, t_out = best
    n_s, n_g = len(sensors), len(gps)
    total = t_sens + t_gps + t_out
    print(f"estimator benchmark: {seconds:.0f} s simulated, {n_s} sensor / {n_g} GPS samples")
    print(f"  update_sensors : {1e6 * t_sens / n_s:7.2f} us/call")
    print(f"  update_gps     : {1e6 * t_gps / n_g:7.2f} us/call")
    print(f"  output         : {1e6 * t_out / n_s:7.2f} us/call")
    print(f"  all, per IMU step (amortised): {1e6 * total / n_s:7.2f} us")
    # all-in: the loop a runner would run, timed as a whole (best of the repeats)
    best_loop = math.inf
    for _ in range(repeats):
        est = Estimator(cfg)
        t0 = time.perf_counter()
        for k, s in enumerate(sensors):
            est.update_sensors(s)
            fix = gps.get(k)
            if fix is not None:
                est.update_gps(fix)
            est.output()
        best_loop = min(best_loop, time.perf_counter() - t0)
    print(f"  all-in loop (sensors + GPS + output), per IMU step: {1e6 * best_loop / n_s:.2f} us"
          f" = {1e3 * best_loop / seconds:.2f} ms per simulated second"
          f" ({seconds / best_loop:.0f}x real time for the estimator alone)")  # fmt: skip
    if hasattr(os, "getloadavg"):
        print(f"  load average during the run: {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")


def accuracy(n_seeds: int) -> None:
    """Worst errors of the tests' 60 s flight over n_seeds seeds, per sensor profile."""
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
    from sitl_plant.sensors import NoiseChannel
    from tests.test_estimator import FLIGHT_PROFILE, flight, run

    traj = flight(60.0)
    profiles = [
        PROFILES["default"],
        FLIGHT_PROFILE,
        dataclasses.replace(FLIGHT_PROFILE, name="flight+0.5m", gps_h=NoiseChannel(sigma=0.5)),
        PROFILES["gazebo"],
    ]
    print(f"60 s flight, GPS 10 Hz delayed 0.2 s, errors after t = 5 s, {n_seeds} seeds")
    print(f"  {'profile':12s} {'pos max [m]':>12s} {'pos rms [m]':>12s} {'att max [deg]':>14s}")
    for prof in profiles:
        pmax, prms, amax = [], [], []
        for seed in range(1, n_seeds + 1):
            r = run(traj, seed=seed, profile=prof)
            conv = r.after(5.0)
            pe, ae = r.pos_err()[conv], r.att_err_deg()[conv]
            pmax.append(pe.max())
            prms.append(float(np.sqrt(np.mean(pe**2))))
            amax.append(ae.max())
        med = f"(median of the maxima: {np.median(pmax):.3f} m, {np.median(amax):.3f} deg)"
        print(f"  {prof.name:12s} {max(pmax):12.3f} {max(prms):12.3f} {max(amax):14.3f}   {med}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--accuracy", type=int, default=0, metavar="N", help="seeds per profile")
    args = ap.parse_args()
    bench(args.seconds, args.repeats)
    if args.accuracy > 0:
        accuracy(args.accuracy)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
