"""Control allocation: eq. 2.24 round trip, limits, saturation priority, motor orders."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.config import Airframe, load_quad_config
from autopilot.control import allocation as al
from autopilot.types import TorqueCommand
from tests.conftest import CONFIG

_AF = load_quad_config(CONFIG / "quad_thesis.yaml").airframe
GEOMETRIES = ("plus", "x")


def _airframe(geometry: str) -> Airframe:
    return dataclasses.replace(_AF, geometry=geometry)


def _in_limits(omega, motor) -> bool:
    return all(math.isfinite(o) and motor.omega_min_rpm <= o <= motor.omega_max_rpm for o in omega)


# --------------------------------------------------------------------------- eq. 2.24
@pytest.mark.parametrize("geometry", GEOMETRIES)
def test_forward_matches_rotor_positions_cross_thrust(geometry):
    # Independent of the factor table: torque = sum r_i x (0, 0, C_T w_i) + yaw reaction.
    af = _airframe(geometry)
    l = af.arm_length_m
    az0 = 0.0 if geometry == "plus" else -math.pi / 4
    spin = (1, -1, 1, -1)  # +1 = counter-clockwise seen from the top (rotors 1 and 3)
    omega = (4100.0, 3700.0, 5200.0, 2900.0)
    thrust = np.zeros(3)
    torque = np.zeros(3)
    for i, o in enumerate(omega):
        a = az0 + i * math.pi / 2  # rotor 1 on +x (plus) or front-right (x), then CCW
        r = np.array([l * math.cos(a), l * math.sin(a), 0.0])
        f = np.array([0.0, 0.0, af.c_t_n_per_rpm2 * o * o])
        thrust += f
        torque += np.cross(r, f)
        torque[2] -= spin[i] * af.c_h_nm_per_rpm2 * o * o  # reaction opposes the spin
    u1, tau = al.Allocator(af).forward(omega)
    assert u1 == pytest.approx(thrust[2], rel=1e-12)
    assert tau == pytest.approx(tuple(torque), rel=1e-9, abs=1e-12)


def test_forward_is_eq_2_24_for_plus():
    af = _airframe("plus")
    ct, ch, l = af.c_t_n_per_rpm2, af.c_h_nm_per_rpm2, af.arm_length_m
    o = (4000.0, 4100.0, 4200.0, 4300.0)
    w = [x * x for x in o]
    u1, (u2, u3, u4) = al.Allocator(af).forward(o)
    assert u1 == pytest.approx(ct * sum(w))
    assert u2 == pytest.approx(l * ct * (w[1] - w[3]))
    assert u3 == pytest.approx(l * ct * (w[2] - w[0]))
    assert u4 == pytest.approx(ch * (w[1] + w[3] - w[0] - w[2]))


@pytest.mark.parametrize("geometry", GEOMETRIES)
def test_hover_thrust_without_torque_gives_equal_hover_speeds(geometry):
    af = _airframe(geometry)
    rc = al.Allocator(af).allocate(TorqueCommand(af.weight_n, (0.0, 0.0, 0.0)))
    assert not rc.saturated
    for o in rc.omega_rpm:
        assert o == pytest.approx(af.hover_omega_rpm, rel=1e-12)


@settings(max_examples=300, deadline=None)
@given(
    geometry=st.sampled_from(GEOMETRIES),
    frac=st.tuples(*(st.floats(0.0, 1.0) for _ in range(4))),
)
def test_feasible_commands_round_trip(geometry, frac):
    # GIVEN any command produced by in-limit rotor speeds (so it is feasible)
    af = _airframe(geometry)
    m = af.motor
    omega = tuple(m.omega_min_rpm + f * (m.omega_max_rpm - m.omega_min_rpm) for f in frac)
    alloc = al.Allocator(af)
    u1, tau = alloc.forward(omega)
    # WHEN it is allocated
    rc = alloc.allocate(TorqueCommand(u1, tau))
    # THEN the same speeds come back, unsaturated, and forward() reproduces the command
    assert _in_limits(rc.omega_rpm, m)
    assert rc.omega_rpm == pytest.approx(omega, rel=1e-6, abs=0.05)
    u1b, taub = alloc.forward(rc.omega_rpm)
    assert u1b == pytest.approx(u1, rel=1e-9, abs=1e-9)
    assert taub == pytest.approx(tau, rel=1e-6, abs=1e-7)
    # boundary values (frac exactly 0 or 1) may round into "saturated"; interior never
    if all(1e-6 < f < 1 - 1e-6 for f in frac):
        assert not rc.saturated


_ANY = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=500, deadline=None)
@given(
    geometry=st.sampled_from(GEOMETRIES),
    u1=_ANY | st.floats(-100.0, 100.0),
    tau=st.tuples(*(_ANY | st.floats(-5.0, 5.0) for _ in range(3))),
    valid=st.booleans(),
)
def test_output_always_finite_and_within_limits(geometry, u1, tau, valid):
    af = _airframe(geometry)
    rc = al.Allocator(af).allocate(TorqueCommand(u1, tau, valid))
    assert len(rc.omega_rpm) == 4
    assert _in_limits(rc.omega_rpm, af.motor)
    finite = all(math.isfinite(v) for v in (u1, *tau))
    if not (valid and finite):
        assert rc.saturated and rc.omega_rpm == (af.motor.omega_min_rpm,) * 4


# --------------------------------------------------------------------------- priority
@pytest.mark.parametrize("geometry", GEOMETRIES)
def test_low_collective_gives_way_to_roll_pitch_then_yaw_gives_way(geometry):
    # The thesis (1,1,3) step: U1 dips to ~2.4 N while roll/pitch torque is demanded.
    af = _airframe(geometry)
    alloc = al.Allocator(af)
    cmd = TorqueCommand(2.4, (0.3, -0.2, 0.05))
    rc = alloc.allocate(cmd)
    u1, (u2, u3, u4) = alloc.forward(rc.omega_rpm)
    assert rc.saturated and _in_limits(rc.omega_rpm, af.motor)
    assert (u2, u3) == pytest.approx((0.3, -0.2), rel=1e-9)  # roll/pitch kept exactly
    assert u1 > 2.4  # collective raised to make room
    assert 0.0 <= u4 <= 0.05 + 1e-12  # yaw kept only as far as it fits, never reversed
    _check_lexicographic(af, cmd)
    assert min(rc.omega_rpm) == pytest.approx(af.motor.omega_min_rpm)


@pytest.mark.parametrize("geometry", GEOMETRIES)
def test_high_collective_is_lowered_to_keep_roll_pitch(geometry):
    af = _airframe(geometry)
    alloc = al.Allocator(af)
    rc = alloc.allocate(TorqueCommand(0.98 * af.max_thrust_n, (0.4, 0.0, 0.0)))
    u1, (u2, u3, u4) = alloc.forward(rc.omega_rpm)
    assert rc.saturated
    assert u2 == pytest.approx(0.4, rel=1e-9) and abs(u3) < 1e-9 and abs(u4) < 1e-9
    assert u1 < 0.98 * af.max_thrust_n
    assert max(rc.omega_rpm) == pytest.approx(af.motor.omega_max_rpm)


@pytest.mark.parametrize("geometry", GEOMETRIES)
def test_yaw_gives_way_before_collective(geometry):
    af = _airframe(geometry)
    alloc = al.Allocator(af)
    rc = alloc.allocate(TorqueCommand(af.weight_n, (0.0, 0.0, -1.0)))  # far beyond C_H range
    u1, (u2, u3, u4) = alloc.forward(rc.omega_rpm)
    assert rc.saturated
    assert u1 == pytest.approx(af.weight_n, rel=1e-9)
    assert abs(u2) < 1e-9 and abs(u3) < 1e-9
    assert -1.0 < u4 < -0.01  # as much yaw as fits at this collective, same sign


@pytest.mark.parametrize("geometry", GEOMETRIES)
def test_roll_pitch_beyond_capacity_is_scaled_with_direction_kept(geometry):
    af = _airframe(geometry)
    alloc = al.Allocator(af)
    rc = alloc.allocate(TorqueCommand(af.weight_n, (30.0, -10.0, 0.2)))
    u1, (u2, u3, u4) = alloc.forward(rc.omega_rpm)
    assert rc.saturated and _in_limits(rc.omega_rpm, af.motor)
    assert u2 / u3 == pytest.approx(-3.0, rel=1e-9)
    assert 0.0 < u2 < 30.0
    assert max(rc.omega_rpm) == pytest.approx(af.motor.omega_max_rpm)
    assert min(rc.omega_rpm) == pytest.approx(af.motor.omega_min_rpm)
    assert 0.0 <= u4 <= 0.2 + 1e-12


@pytest.mark.parametrize("geometry", GEOMETRIES)
def test_just_infeasible_yaw_costs_yaw_not_collective(geometry):
    # GIVEN the feasible corner (omega_min, omega_min, omega_min, omega_max) ...
    af = _airframe(geometry)
    m = af.motor
    alloc = al.Allocator(af)
    u1, (u2, u3, u4) = alloc.forward((m.omega_min_rpm,) * 3 + (m.omega_max_rpm,))
    # ... and 1 % more yaw than it holds
    rc = alloc.allocate(TorqueCommand(u1, (u2, u3, 1.01 * u4)))
    v1, (v2, v3, v4) = alloc.forward(rc.omega_rpm)
    # THEN collective and roll/pitch are kept and yaw gives up about 1 %
    assert rc.saturated
    assert v1 == pytest.approx(u1, rel=1e-9)
    assert (v2, v3) == pytest.approx((u2, u3), rel=1e-9, abs=1e-12)
    assert v4 == pytest.approx(u4, rel=1e-6)


def _check_lexicographic(af: Airframe, cmd: TorqueCommand) -> None:
    """Brute-force check of the priority: no grid point does better at any level."""
    alloc = al.Allocator(af)
    rc = alloc.allocate(cmd)
    assert _in_limits(rc.omega_rpm, af.motor)
    kx, ky, kz = (np.array(k) for k in al.geometry_factors(af.geometry))
    ct, ch, lct = af.c_t_n_per_rpm2, af.c_h_nm_per_rpm2, af.arm_length_m * af.c_t_n_per_rpm2
    w_min, w_max = af.motor.omega_min_rpm**2, af.motor.omega_max_rpm**2
    u1, (u2, u3, u4) = cmd.thrust_n, cmd.torque_flu_n_m
    v1, (v2, v3, v4) = alloc.forward(rc.omega_rpm)
    scale = w_max - w_min
    # roll/pitch part actually used, and whether the full one would have fitted
    a_full = kx * u2 / (lct * kx @ kx) + ky * u3 / (lct * ky @ ky)
    a_used = kx * v2 / (lct * kx @ kx) + ky * v3 / (lct * ky @ ky)
    if np.ptp(a_full) <= scale * (1 - 1e-9):
        assert a_used == pytest.approx(a_full, rel=1e-7, abs=1e-6 * scale)
    else:  # scaled, same direction, as large as fits
        s = np.ptp(a_used) / np.ptp(a_full)
        assert a_used == pytest.approx(s * a_full, abs=1e-6 * scale)
        assert np.ptp(a_used) == pytest.approx(scale, rel=1e-7)
    d_full = kz * u4 / (ch * kz @ kz)
    t_req = u1 / (4 * ct)
    t_used = v1 / (4 * ct)
    ks = np.linspace(0.0, 1.0, 401)
    lo = np.max(w_min - a_used[None, :] - ks[:, None] * d_full[None, :], axis=1)
    hi = np.min(w_max - a_used[None, :] - ks[:, None] * d_full[None, :], axis=1)
    ok = lo <= hi
    assert ok.any()
    best_t_err = np.min(np.abs(np.clip(t_req, lo[ok], hi[ok]) - t_req))
    assert abs(t_used - t_req) <= best_t_err + 1e-6 * scale
    # yaw: never reversed or amplified, not less than any grid point allows at t_used
    tol_tau = 1e-9 + 1e-7 * abs(u4)
    assert v4 * u4 >= -tol_tau * abs(u4) and abs(v4) <= abs(u4) + tol_tau
    w_k = t_used + a_used[None, :] + ks[:, None] * d_full[None, :]
    fits = np.all((w_k >= w_min - 1e-6 * scale) & (w_k <= w_max + 1e-6 * scale), axis=1)
    if fits.any():
        # the bound slack eps_w lets the grid fit up to eps_w / D more yaw fraction,
        # i.e. up to 4 C_H eps_w more yaw torque
        slack_tau = 2.0 * 4.0 * ch * 1e-6 * scale
        assert abs(v4) >= ks[fits].max() * abs(u4) - tol_tau - slack_tau


@settings(max_examples=200, deadline=None)
@given(
    geometry=st.sampled_from(GEOMETRIES),
    u1=st.floats(-5.0, 60.0),
    tau=st.tuples(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5), st.floats(-0.3, 0.3)),
)
def test_priority_is_lexicographically_optimal(geometry, u1, tau):
    _check_lexicographic(_airframe(geometry), TorqueCommand(u1, tau))


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_or_invalid_gives_minimum_speed(bad):
    alloc = al.Allocator(_AF)
    wmin = _AF.motor.omega_min_rpm
    for cmd in (
        TorqueCommand(bad, (0.0, 0.0, 0.0)),
        TorqueCommand(_AF.weight_n, (0.0, bad, 0.0)),
        TorqueCommand(_AF.weight_n, (0.0, 0.0, 0.0), valid=False),
    ):
        rc = alloc.allocate(cmd)
        assert rc.saturated and rc.omega_rpm == (wmin, wmin, wmin, wmin)


def test_huge_finite_demand_keeps_its_direction():
    alloc = al.Allocator(_AF)
    rc = alloc.allocate(TorqueCommand(1e308, (1e308, -1e308, 1e308)))
    m = _AF.motor
    # roll + (rotor 2 up, 4 down), pitch - (rotor 1 up, 3 down): rotors 1, 2 max, 3, 4 min
    assert rc.omega_rpm == pytest.approx(
        (m.omega_max_rpm, m.omega_max_rpm, m.omega_min_rpm, m.omega_min_rpm)
    )


# --------------------------------------------------------------------------- orders, throttle
def test_motor_orders():
    assert al.MOTOR_ORDERS["thesis_plus"] == (0, 1, 2, 3)
    # PX4 iris: 0 front-right CCW = rotor 1, 1 rear-left CCW = rotor 3,
    #           2 front-left CW = rotor 2, 3 rear-right CW = rotor 4
    assert al.MOTOR_ORDERS["px4_quad_x"] == (0, 2, 1, 3)
    kx, ky, kz = al.geometry_factors("x")
    order = al.MOTOR_ORDERS["px4_quad_x"]
    front_right, rear_left, front_left, rear_right = order
    assert kz[front_right] < 0 and kz[rear_left] < 0  # CCW: reaction torque is -z
    assert kz[front_left] > 0 and kz[rear_right] > 0
    assert ky[front_right] < 0 and ky[front_left] < 0  # front rotors pitch nose up (theta -)
    assert kx[front_right] < 0 and kx[rear_right] < 0  # right rotors lift the right side: roll -
    for name in al.MOTOR_ORDERS:
        o = al.MOTOR_ORDERS[name]
        v = (1.0, 2.0, 3.0, 4.0)
        assert al.from_output_order(al.to_output_order(v, o), o) == v
    assert al.to_output_order((1.0, 2.0, 3.0, 4.0), order) == (1.0, 3.0, 2.0, 4.0)
    assert al.motor_order("px4_quad_x", "x") == order
    with pytest.raises(ValueError):
        al.motor_order("px4_quad_x", "plus")
    with pytest.raises(ValueError):
        al.motor_order("hexa", "plus")
    with pytest.raises(ValueError):
        al.geometry_factors("y")


def test_rotor_throttle_round_trip_and_hover_throttle():
    m = _AF.motor
    w = _AF.hover_omega_rpm
    th = al.rotor_throttle((w, m.omega_min_rpm, m.omega_max_rpm, math.nan), m)
    assert th == pytest.approx((_AF.hover_throttle, 0.0, 1.0, 0.0))
    assert th[0] == pytest.approx((w - 976.2) / 8058.4)
    back = al.rotor_omega_from_throttle(th[:3] + (2.0,), m)
    assert back == pytest.approx((w, m.omega_min_rpm, m.omega_max_rpm, m.omega_max_rpm))
    assert al.rotor_omega_from_throttle((math.nan,) * 4, m) == (m.omega_min_rpm,) * 4
