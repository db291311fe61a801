"""Plant step cost: pure-Python vs numba kernel (prints us/step and steps/s).

Run: ``python benchmarks/bench_plant.py [--steps N] [--repeats R] [--clock cpu|wall]``

Each figure is the best of R repeats of N consecutive 1 ms steps of a vehicle
manoeuvring in the air (rotor speeds alternating around hover, so no branch is
short-cut), so it is the cost of :func:`sitl_plant.dynamics.step` including the
PlantState construction. "kernel only" times the flat kernel without building the
PlantState. The allocator figure is one :meth:`Allocator.allocate` call. Times are
CPU time of this process by default (``--clock wall`` for wall time), so that other
processes on the machine disturb the figures less.
"""

from __future__ import annotations

import argparse
import math
import time

from autopilot.config import load_quad_config
from autopilot.control.allocation import Allocator
from autopilot.types import RotorCommand, TorqueCommand
from sitl_plant import dynamics as d

#: The timing clock, set by ``--clock``: CPU time of this process (default; robust to
#: other processes competing for the cores) or wall time.
_CLOCK = [time.process_time]


def _bench_step(params: d.PlantParams, n: int, repeats: int) -> float:
    w = params.hover_omega_rpm
    cmds = [
        RotorCommand((w * 1.01, w * 0.99, w * 1.005, w * 0.995)),
        RotorCommand((w * 0.99, w * 1.01, w * 0.995, w * 1.005)),
    ]
    dist = d.Disturbance((0.1, -0.2, 0.05), (0.0, 0.0, 0.0))
    best = float("inf")
    for _ in range(repeats):
        s = d.initial_state((0.0, 0.0, 50.0), hover=True, params=params)
        step = d.step
        assert not s.on_ground
        t0 = _CLOCK[0]()
        for i in range(n):
            s = step(params, s, cmds[(i >> 6) & 1], 0.001, dist)
        best = min(best, _CLOCK[0]() - t0)
        if s.on_ground or not all(abs(r) < 50.0 for r in s.rate_flu_rad_s):
            raise RuntimeError(f"benchmark manoeuvre left the intended regime: {s}")
    return best / n


def _bench_kernel(params: d.PlantParams, n: int, repeats: int, f=None) -> float:
    w = params.hover_omega_rpm
    cmds = [(w * 1.01, w * 0.99, w * 1.005, w * 0.995), (w * 0.99, w * 1.01, w * 0.995, w * 1.005)]
    f, k = (params._impl if f is None else f), params._k
    force, torque = (0.1, -0.2, 0.05), (0.0, 0.0, 0.0)
    best = float("inf")
    for _ in range(repeats):
        pos, vel, q, rate, om = (
            (0.0, 0.0, 50.0),
            (0.0, 0.0, 0.0),
            (1.0, 0.0, 0.0, 0.0),
            (
                0.0,
                0.0,
                0.0,
            ),
            (w, w, w, w),
        )
        t0 = _CLOCK[0]()
        for i in range(n):
            pos, vel, q, rate, om, _acc, _g = f(
                pos, vel, q, rate, om, cmds[(i >> 6) & 1], False, 0.001, force, torque, k
            )
        best = min(best, _CLOCK[0]() - t0)
    return best / n


def _naive_rk4_factory(params: d.PlantParams):
    """The "before": a textbook RK4 on a 17-float list state (helper-function style).

    Same physics as the kernel (rotor lag integrated by RK4 here), written the usual
    way: a derivative function returning a list, vector helpers, list comprehensions.
    Used only as the baseline figure.
    """
    af = params.airframe
    m = params.mass_kg
    ix, iy, iz = params.inertia_kg_m2
    ct, ch, l_arm = af.c_t_n_per_rpm2, af.c_h_nm_per_rpm2, af.arm_length_m
    jm = af.rotor_inertia_kg_m2 * math.pi / 30.0
    g = af.gravity_m_s2
    tm = params.time_constant_s

    def quat_rotate(q, v):
        w, x, y, z = q
        r = (
            (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
            (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
            (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
        )
        return [sum(r[i][j] * v[j] for j in range(3)) for i in range(3)]

    def cross(a, b):
        return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]

    def deriv(y, cmd, force, torque):
        vel, q, w, om = y[3:6], y[6:10], y[10:13], y[13:17]
        sq = [o * o for o in om]
        u1 = ct * sum(sq)
        u2 = l_arm * ct * (sq[1] - sq[3])
        u3 = l_arm * ct * (sq[2] - sq[0])
        u4 = ch * (sq[1] + sq[3] - sq[0] - sq[2])
        thrust = quat_rotate(q, [0.0, 0.0, u1])
        acc = [(thrust[i] + force[i]) / m for i in range(3)]
        acc[2] -= g
        gyr = jm * (om[0] - om[1] + om[2] - om[3])
        inertia = [ix, iy, iz]
        iw = [inertia[i] * w[i] for i in range(3)]
        wxiw = cross(w, iw)
        tau = [u2 - gyr * w[1] + torque[0], u3 + gyr * w[0] + torque[1], u4 + torque[2]]
        dw = [(tau[i] - wxiw[i]) / inertia[i] for i in range(3)]
        qw, qx, qy, qz = q
        p, qq, r = w
        dq = [
            -0.5 * (qx * p + qy * qq + qz * r),
            0.5 * (qw * p + qy * r - qz * qq),
            0.5 * (qw * qq + qz * p - qx * r),
            0.5 * (qw * r + qx * qq - qy * p),
        ]
        dom = [(cmd[i] - om[i]) / tm for i in range(4)]
        return list(vel) + acc + dq + dw + dom

    def step(state, rotor_cmd, dt, dist):
        y = [
            *state.pos_enu_m,
            *state.vel_enu_m_s,
            *state.q_flu_to_enu,
            *state.rate_flu_rad_s,
            *state.omega_rpm,
        ]
        c, f, t = rotor_cmd.omega_rpm, dist.force_enu_n, dist.torque_flu_n_m
        k1 = deriv(y, c, f, t)
        k2 = deriv([a + 0.5 * dt * b for a, b in zip(y, k1, strict=True)], c, f, t)
        k3 = deriv([a + 0.5 * dt * b for a, b in zip(y, k2, strict=True)], c, f, t)
        k4 = deriv([a + dt * b for a, b in zip(y, k3, strict=True)], c, f, t)
        y = [
            a + dt / 6.0 * (b1 + 2 * b2 + 2 * b3 + b4)
            for a, b1, b2, b3, b4 in zip(y, k1, k2, k3, k4, strict=True)
        ]
        n = math.sqrt(sum(v * v for v in y[6:10]))
        y[6:10] = [v / n for v in y[6:10]]
        acc = deriv(y, c, f, t)[3:6]
        return d.PlantState(
            state.t_s + dt,
            tuple(y[0:3]),
            tuple(y[3:6]),
            tuple(y[6:10]),
            tuple(y[10:13]),
            tuple(y[13:17]),
            tuple(acc),
            False,
        )

    return step


def _bench_naive(params: d.PlantParams, n: int, repeats: int) -> float:
    naive = _naive_rk4_factory(params)
    w = params.hover_omega_rpm
    cmd = RotorCommand((w * 1.01, w * 0.99, w * 1.005, w * 0.995))
    dist = d.Disturbance((0.1, -0.2, 0.05), (0.0, 0.0, 0.0))
    # sanity: the baseline computes the same thing as the kernel (to RK4 accuracy)
    s_ref = s_naive = d.initial_state((0.0, 0.0, 50.0), hover=True, params=params)
    for _ in range(100):
        s_ref = d.step(params, s_ref, cmd, 0.001, dist)
        s_naive = naive(s_naive, cmd, 0.001, dist)
    err = max(abs(a - b) for a, b in zip(s_ref.rate_flu_rad_s, s_naive.rate_flu_rad_s, strict=True))
    if err > 1e-6:
        raise RuntimeError(f"naive baseline disagrees with the kernel by {err}")
    best = float("inf")
    for _ in range(repeats):
        s = d.initial_state((0.0, 0.0, 50.0), hover=True, params=params)
        t0 = _CLOCK[0]()
        for _ in range(n):
            s = naive(s, cmd, 0.001, dist)
        best = min(best, _CLOCK[0]() - t0)
    return best / n


def _bench_alloc(airframe, n: int, repeats: int) -> float:
    al = Allocator(airframe)
    cmds = [
        TorqueCommand(airframe.weight_n, (0.05, -0.03, 0.01)),
        TorqueCommand(2.4, (0.3, -0.2, 0.05)),  # saturating
    ]
    best = float("inf")
    for _ in range(repeats):
        t0 = _CLOCK[0]()
        for i in range(n):
            al.allocate(cmds[i & 1])
        best = min(best, _CLOCK[0]() - t0)
    return best / n


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--clock", choices=("cpu", "wall"), default="cpu")
    args = ap.parse_args()
    _CLOCK[0] = time.process_time if args.clock == "cpu" else time.perf_counter
    print(f"clock: {args.clock} time, best of {args.repeats} x {args.steps} steps")
    af = load_quad_config().airframe
    t_import = time.perf_counter()
    kernels = d.available_kernels()  # imports numba and loads (or compiles) the kernel
    t_import = time.perf_counter() - t_import
    print(f"kernels available: {', '.join(kernels)} (found in {t_import:.2f} s wall)")
    base = d.PlantParams(af, kernel="python", ground_enabled=False)
    per_n = _bench_naive(base, max(1, args.steps // 4), args.repeats)
    print(
        f" naive: step {per_n * 1e6:6.2f} us/step ({1.0 / per_n:9.0f} steps/s, "
        f"{1e-3 / per_n:6.1f}x real time at 1 kHz)  [textbook list-based RK4, the 'before']"
    )
    for kern in kernels:
        params = d.PlantParams(af, kernel=kern, ground_enabled=False)
        per = _bench_step(params, args.steps, args.repeats)
        per_k = _bench_kernel(params, args.steps, args.repeats)
        print(
            f"{kern:>6}: step {per * 1e6:6.2f} us/step ({1.0 / per:9.0f} steps/s, "
            f"{1e-3 / per:6.1f}x real time at 1 kHz); kernel only {per_k * 1e6:6.2f} us"
        )
    if "numba" in kernels:
        from sitl_plant._kernel_numba import rk4_flat_dispatcher

        params = d.PlantParams(af, kernel="numba", ground_enabled=False)
        per_k = _bench_kernel(params, args.steps, args.repeats, rk4_flat_dispatcher)
        print(
            f" numba via its dispatcher (typed call, not used): kernel only {per_k * 1e6:6.2f} us"
        )
    per_a = _bench_alloc(af, args.steps, args.repeats)
    print(f"allocator: {per_a * 1e6:6.2f} us/call ({1.0 / per_a:9.0f} calls/s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
