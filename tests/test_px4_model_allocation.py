"""PX4 v1.14 control allocation model: effectiveness, normalisation, desaturation, curve.

Hand-computed cases; the un-normalised ones are the cases of PX4's own
ControlAllocationSequentialDesaturationTest (quad-X at (+-1, +-1), CT 1, KM 0.05).
"""

import math

import numpy as np
import pytest

from sitl_plant.px4_model import (
    IRIS_ROTORS,
    SIH_QUADX_ROTORS,
    ControlAllocator,
    InnerLoopParams,
    Rotor,
    rotors_for_airframe,
)
from sitl_plant.px4_model.allocation import effectiveness_matrix

UNIT_X = (
    Rotor((1.0, 1.0, 0.0), 0.05, 1.0),
    Rotor((-1.0, -1.0, 0.0), 0.05, 1.0),
    Rotor((1.0, -1.0, 0.0), -0.05, 1.0),
    Rotor((-1.0, 1.0, 0.0), -0.05, 1.0),
)


def raw(airmode=0):
    return ControlAllocator(InnerLoopParams(rotors=UNIT_X, mc_airmode=airmode), normalize=False)


def test_effectiveness_of_one_rotor():
    # GIVEN rotor at (1, 1, 0) FRD pushing up (axis -z), CT 2, KM 0.05 (CCW)
    b = effectiveness_matrix((Rotor((1.0, 1.0, 0.0), 0.05, 2.0),))
    # THEN moment = CT (p x a) - CT KM a = 2 (-1, 1, 0) - 2 * 0.05 (0, 0, -1)
    assert b[:, 0] == pytest.approx([-2.0, 2.0, 0.1, 0.0, 0.0, -2.0])


def test_thrust_only_splits_evenly():
    a = raw().allocate((0.0, 0.0, 0.0), 0.75)
    assert a.actuator_sp == pytest.approx((0.1875,) * 4, abs=1e-6)


def test_thrust_and_small_yaw():
    a = raw().allocate((0.0, 0.0, 0.02), 0.75)
    # yaw factor 1 / (4 KM) = 5 per motor: +-0.1 (CCW motors 0, 1 up)
    assert a.actuator_sp == pytest.approx((0.2875, 0.2875, 0.0875, 0.0875), abs=1e-6)
    assert a.torque_achieved


def test_thrust_and_saturated_yaw_keeps_thrust():
    a = raw().allocate((0.0, 0.0, 0.25), 0.75)
    assert a.actuator_sp == pytest.approx((0.375, 0.375, 0.0, 0.0), abs=1e-6)
    assert not a.torque_achieved
    assert a.unallocated_torque[2] > 0.0


def test_thrust_and_pitch():
    a = raw().allocate((0.0, 0.1, 0.0), 0.75)
    assert a.actuator_sp == pytest.approx((0.2125, 0.1625, 0.2125, 0.1625), abs=1e-6)


def test_yaw_saturation_reduces_thrust_by_the_yaw_margin():
    # 0.8 per motor, yaw 1: yaw desaturates against 1.15, thrust then comes down to 1
    a = raw().allocate((0.0, 0.0, 1.0), 3.2)
    assert a.actuator_sp == pytest.approx((1.0, 1.0, 0.3, 0.3), abs=1e-6)


def test_pitch_saturation_reduces_thrust_only():
    a = raw().allocate((0.0, 2.0, 0.0), 3.0)
    over = 0.75 + 0.5 - 1.0
    hi, lo = 0.75 + 0.5 - over, 0.75 - 0.5 - over
    assert a.actuator_sp == pytest.approx((hi, lo, hi, lo), abs=1e-6)


def test_airmode_off_never_raises_thrust_at_zero():
    # zero thrust, yaw demand: nothing moves (PX4 AirmodeDisabledOnlyYaw)
    a = raw().allocate((0.0, 0.0, 1.0), 0.0)
    assert a.actuator_sp == (0.0, 0.0, 0.0, 0.0)


def test_airmode_rp_raises_thrust_for_roll_at_zero_thrust():
    a = raw(airmode=1).allocate((0.4, 0.0, 0.0), 0.0)
    assert min(a.actuator_sp) == pytest.approx(0.0, abs=1e-9)
    assert max(a.actuator_sp) > 0.0


def test_normalised_symmetric_quad():
    # GIVEN PX4's SIH quad-X, normalised as PX4 does
    al = ControlAllocator(InnerLoopParams(rotors=SIH_QUADX_ROTORS))
    s = 1.0 / math.sqrt(2.0)
    # THEN thrust 1 -> every motor 1; roll/pitch columns +-1/sqrt(2); yaw column +-1
    assert al.mix[:, 5] == pytest.approx([-1.0] * 4)
    assert al.mix[:, 0] == pytest.approx([-s, s, s, -s])
    assert al.mix[:, 1] == pytest.approx([s, -s, s, -s])
    assert al.mix[:, 2] == pytest.approx([1.0, 1.0, -1.0, -1.0])
    a = al.allocate((0.1, 0.0, 0.0), 0.5)
    assert a.motors == pytest.approx((0.5 - 0.1 * s, 0.5 + 0.1 * s, 0.5 + 0.1 * s, 0.5 - 0.1 * s))


def test_iris_roll_is_weaker_than_pitch():
    # iris: roll arms 0.19-0.245 m, pitch 0.1515 m. The common roll/pitch scale is set by
    # the larger (pitch) column, so a unit roll command moves the motors less than pitch.
    al = ControlAllocator(InnerLoopParams(rotors=IRIS_ROTORS))
    assert np.max(np.abs(al.mix[:, 0])) < 0.75 * np.max(np.abs(al.mix[:, 1]))


def test_clip_and_unallocated_thrust():
    al = ControlAllocator(InnerLoopParams(rotors=SIH_QUADX_ROTORS))
    a = al.allocate((0.0, 0.0, 0.0), 1.5)
    assert a.motors == pytest.approx((1.0, 1.0, 1.0, 1.0))
    assert a.unallocated_thrust == pytest.approx(0.5)


@pytest.mark.parametrize("fac,rel,u", [(0.0, 0.5, 0.5), (0.5, 0.5, (math.sqrt(5) - 1) / 2)])
def test_thrust_curve(fac, rel, u):
    al = ControlAllocator(InnerLoopParams(rotors=SIH_QUADX_ROTORS, thr_mdl_fac=fac))
    assert al.thrust_curve(rel) == pytest.approx(u)
    assert al.allocate((0.0, 0.0, 0.0), rel).motors == pytest.approx((u,) * 4)


def test_non_finite_torque_gives_finite_motors():
    al = ControlAllocator(InnerLoopParams(rotors=SIH_QUADX_ROTORS))
    a = al.allocate((math.nan, 0.0, 0.0), 0.5)
    assert all(math.isfinite(m) and 0.0 <= m <= 1.0 for m in a.motors)


def test_rotors_for_airframe_matches_px4_quad_x_order():
    # thesis "x" airframe in PX4 output order = the SIH quad-X layout (same arm)
    arm = 0.15 * math.sqrt(2.0)
    r = rotors_for_airframe("x", arm, (0, 2, 1, 3))
    for got, want in zip(r, SIH_QUADX_ROTORS, strict=True):
        assert got.position_frd_m == pytest.approx(want.position_frd_m)
        assert got.km == want.km
    plus = rotors_for_airframe("plus", 0.2, (0, 1, 2, 3))
    assert plus[1].position_frd_m == pytest.approx((0.0, -0.2, 0.0))  # FLU +y -> FRD -y
    with pytest.raises(ValueError, match="geometry"):
        rotors_for_airframe("hex", 0.2, (0, 1, 2, 3))
