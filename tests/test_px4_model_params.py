"""InnerLoopParams: PX4 names, defaults, validation."""

import math

import pytest

from sitl_plant.px4_model import IRIS_ROTORS, InnerLoopParams


def test_defaults_are_px4_v1_14():
    p = InnerLoopParams()
    assert p.att_p == (6.5, 6.5, 2.8)
    assert p.mc_yaw_weight == 0.4
    assert p.rate_gains[0] == (0.15, 0.15, 0.2)
    assert p.rate_gains[1] == (0.2, 0.2, 0.1)
    assert p.rate_gains[2] == (0.003, 0.003, 0.0)
    assert p.rate_int_lim == (0.3, 0.3, 0.3)
    assert p.rate_max_rad_s == pytest.approx(tuple(math.radians(v) for v in (220, 220, 200)))
    assert p.rotors == IRIS_ROTORS


def test_from_px4_reads_names_and_ignores_others():
    p = InnerLoopParams.from_px4(
        {"MC_ROLL_P": 5.0, "MC_ROLLRATE_MAX": 180.0, "MC_AIRMODE": 1.0, "SYS_AUTOSTART": 10016}
    )
    assert p.mc_roll_p == 5.0 and p.mc_rollrate_max_deg == 180.0 and p.mc_airmode == 1
    assert p.mc_pitch_p == 6.5


def test_from_px4_rotors_round_trip():
    p = InnerLoopParams(mc_yaw_p=3.0)
    assert InnerLoopParams.from_px4(p.to_px4()) == p
    q = InnerLoopParams.from_px4({"CA_ROTOR_COUNT": 2, "CA_ROTOR0_PX": 0.3, "CA_ROTOR1_KM": -0.1})
    assert len(q.rotors) == 2
    assert q.rotors[0].position_frd_m == (0.3, 0.0, 0.0)
    assert q.rotors[1].km == -0.1 and q.rotors[0].km == 0.05


@pytest.mark.parametrize(
    "params,key",
    [
        ({"MC_ROLL_P": math.nan}, "MC_ROLL_P"),
        ({"MC_YAWRATE_I": "x"}, "MC_YAWRATE_I"),
        ({"THR_MDL_FAC": 2.0}, "THR_MDL_FAC"),
        ({"MC_AIRMODE": 3}, "MC_AIRMODE"),
        ({"CA_ROTOR_COUNT": 0}, "CA_ROTOR_COUNT"),
        ({"CA_ROTOR_COUNT": 1, "CA_ROTOR0_PY": math.inf}, "CA_ROTOR0_PY"),
    ],
)
def test_bad_values_name_the_key(params, key):
    with pytest.raises(ValueError, match=key):
        InnerLoopParams.from_px4(params)
