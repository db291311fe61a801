"""Round trips and hand-checked cases for the one frames module."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot import frames as F

angle = st.floats(-math.pi + 1e-3, math.pi - 1e-3)
tilt = st.floats(-1.4, 1.4)
coord = st.floats(-1e4, 1e4)
vec = st.tuples(coord, coord, coord)


def _close(a, b, tol=1e-9):
    return all(abs(x - y) <= tol for x, y in zip(a, b, strict=True))


def _mat_vec(m, v):
    return tuple(sum(m[i][j] * v[j] for j in range(3)) for i in range(3))


def _same_rotation(q1, q2, tol=1e-9):
    d = abs(sum(a * b for a, b in zip(q1, q2, strict=True)))
    return abs(d - 1.0) < tol


@given(vec)
def test_enu_ned_round_trip(v):
    assert F.ned_to_enu(F.enu_to_ned(v)) == v
    assert F.frd_to_flu(F.flu_to_frd(v)) == v


def test_enu_ned_axes():
    # GIVEN east, north, up in ENU THEN NED is (north, east, down)
    assert F.enu_to_ned((1.0, 0.0, 0.0)) == (0.0, 1.0, -0.0)
    assert F.enu_to_ned((0.0, 1.0, 0.0)) == (1.0, 0.0, -0.0)
    assert F.enu_to_ned((0.0, 0.0, 1.0)) == (0.0, 0.0, -1.0)


@given(angle, tilt, angle)
def test_euler_quat_matrix_agree(phi, theta, psi):
    q = F.quat_from_euler_zyx(phi, theta, psi)
    r = F.euler_zyx_to_rotation(phi, theta, psi)
    r_q = F.quat_to_rotation(q)
    assert all(_close(r[i], r_q[i], 1e-12) for i in range(3))
    assert _close(F.euler_zyx_from_quat(q), (phi, theta, psi), 1e-7)
    assert _same_rotation(F.rotation_to_quat(r), q)


def test_eq_2_9_hand_case():
    # A pure yaw of 90 deg maps body x onto inertial y (eq. 2.9).
    r = F.euler_zyx_to_rotation(0.0, 0.0, math.pi / 2)
    assert _close(_mat_vec(r, (1.0, 0.0, 0.0)), (0.0, 1.0, 0.0), 1e-15)
    # Positive pitch tilts body x downward (toward -z), so thrust (+z) tilts to +x.
    r = F.euler_zyx_to_rotation(0.0, 0.1, 0.0)
    assert _mat_vec(r, (1.0, 0.0, 0.0))[2] < 0.0
    assert _mat_vec(r, (0.0, 0.0, 1.0))[0] > 0.0
    # Positive roll tilts thrust toward -y.
    r = F.euler_zyx_to_rotation(0.1, 0.0, 0.0)
    assert _mat_vec(r, (0.0, 0.0, 1.0))[1] < 0.0


@given(angle, tilt, angle, vec)
@settings(max_examples=200)
def test_attitude_frame_change_is_consistent(phi, theta, psi, v_flu):
    # GIVEN a thesis attitude WHEN converted to FRD->NED
    q_fe = F.quat_from_euler_zyx(phi, theta, psi)
    q_fn = F.q_flu_enu_to_frd_ned(q_fe)
    # THEN rotating the same physical vector agrees in both frame families
    v_enu = F.quat_rotate(q_fe, v_flu)
    v_ned = F.quat_rotate(q_fn, F.flu_to_frd(v_flu))
    assert _close(F.enu_to_ned(v_enu), v_ned, 1e-6 * (1 + max(map(abs, v_flu))))
    # AND the conversion round-trips
    assert _same_rotation(F.q_frd_ned_to_flu_enu(q_fn), q_fe)


@given(angle, st.floats(-1.3, 1.3), angle)
def test_euler_frame_change_matches_quaternion(phi, theta, psi):
    q_fn = F.q_flu_enu_to_frd_ned(F.quat_from_euler_zyx(phi, theta, psi))
    e_ned = F.euler_zyx_from_quat(q_fn)
    expect = F.euler_enu_to_ned((phi, theta, psi))
    assert _close(e_ned[:2], expect[:2], 1e-7)
    assert abs(F.wrap_pi(e_ned[2] - expect[2])) < 1e-7
    back = F.euler_ned_to_enu(expect)
    assert _close(back[:2], (phi, theta), 1e-12)
    assert abs(F.wrap_pi(back[2] - psi)) < 1e-12


def test_yaw_conventions():
    # Thesis psi = 0 faces east; NED yaw = 0 faces north.
    assert F.yaw_enu_to_ned(0.0) == pytest.approx(math.pi / 2)
    assert F.yaw_enu_to_ned(math.pi / 2) == pytest.approx(0.0)
    assert F.yaw_ned_to_enu(F.yaw_enu_to_ned(0.3)) == pytest.approx(0.3)


@given(angle, tilt, angle, vec)
def test_euler_rate_transform_round_trip(phi, theta, psi, w):
    e = (phi, theta, psi)
    rates = F.euler_rates_from_body_rates(e, w)
    assert _close(F.body_rates_from_euler_rates(e, rates), w, 1e-6 * (1 + max(map(abs, w))))


def test_quat_rotate_matches_matrix():
    q = F.quat_normalize((0.9, 0.1, -0.3, 0.2))
    m = F.quat_to_rotation(q)
    v = (0.3, -1.2, 2.5)
    assert _close(F.quat_rotate(q, v), _mat_vec(m, v), 1e-12)
    assert _close(F.quat_rotate_inverse(q, F.quat_rotate(q, v)), v, 1e-12)


def test_quat_normalize_rejects_bad_input():
    with pytest.raises(ValueError):
        F.quat_normalize((0.0, 0.0, 0.0, 0.0))
    with pytest.raises(ValueError):
        F.quat_normalize((math.nan, 0.0, 0.0, 1.0))


@given(
    st.floats(-80, 80),
    st.floats(-179, 179),
    st.floats(-5000, 5000),
    st.floats(-2000, 2000),
    st.floats(-500, 500),
)
def test_geodetic_round_trip(lat0, lon0, north, east, down):
    lat, lon, alt = F.ned_to_geodetic((north, east, down), lat0, lon0, 100.0)
    back = F.geodetic_to_ned(lat, lon, alt, lat0, lon0, 100.0)
    assert _close(back, (north, east, down), 1e-3)


def test_geodetic_hand_case():
    # 1 deg of latitude on a 6371 km sphere is 111.19 km.
    lat, lon, alt = F.ned_to_geodetic((111_194.93, 0.0, -10.0), 0.0, 0.0, 50.0)
    assert lat == pytest.approx(1.0, abs=1e-6)
    assert lon == pytest.approx(0.0, abs=1e-12)
    assert alt == pytest.approx(60.0)
