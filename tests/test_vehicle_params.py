"""Pure tests of the parameter store and the PARAM protocol encoding."""

from __future__ import annotations

import math
import struct

import pytest

from autopilot.config import load_quad_config
from sitl_plant.vehicle.params import (
    PARAM_TYPE_INT32,
    PARAM_TYPE_REAL32,
    ParamStore,
    default_param_defs,
    float_to_wire,
    wire_to_float,
)

QUAD = load_quad_config()
REQUIRED = (
    "MPC_THR_HOVER",
    "COM_OF_LOSS_T",
    "COM_OBL_RC_ACT",
    "MIS_TAKEOFF_ALT",
    "MPC_XY_VEL_MAX",
    "MPC_Z_VEL_MAX_UP",
    "MPC_LAND_SPEED",
    "SYS_AUTOSTART",
)


@pytest.fixture
def store():
    return ParamStore(default_param_defs(QUAD.airframe.hover_throttle))


def test_required_parameters_and_px4_defaults(store):
    for name in REQUIRED:
        assert name in store
    assert store["MPC_THR_HOVER"] == pytest.approx(QUAD.airframe.hover_throttle)
    assert 0.3 < store["MPC_THR_HOVER"] < 0.45  # thesis airframe: 0.389
    assert store["COM_OF_LOSS_T"] == 1.0
    assert store["COM_OBL_RC_ACT"] == 0
    assert store.definition("COM_OBL_RC_ACT").param_type == PARAM_TYPE_INT32
    assert store.definition("MPC_THR_HOVER").param_type == PARAM_TYPE_REAL32


def test_int32_params_travel_bytewise_like_px4():
    # the reference log: COM_RC_IN_MODE = 1 arrives as 1.401298464324817e-45
    assert float_to_wire(1, PARAM_TYPE_INT32) == pytest.approx(1.401298464324817e-45)
    assert wire_to_float(1.401298464324817e-45, PARAM_TYPE_INT32) == 1.0
    assert wire_to_float(float_to_wire(4001, PARAM_TYPE_INT32), PARAM_TYPE_INT32) == 4001
    assert float_to_wire(0.5, PARAM_TYPE_REAL32) == 0.5


def test_request_list_indices_and_count(store):
    vals = store.handle_request_list()
    assert [v.param_index for v in vals] == list(range(len(vals)))
    assert all(v.param_count == len(vals) for v in vals)
    assert [v.param_id for v in vals] == sorted(v.param_id for v in vals)


def test_request_read_by_name_and_index(store):
    (v,) = store.handle_request_read("MPC_THR_HOVER", -1)
    assert v.param_id == "MPC_THR_HOVER" and v.wire_value == pytest.approx(store["MPC_THR_HOVER"])
    (w,) = store.handle_request_read("", v.param_index)
    assert w == v
    assert store.handle_request_read("NO_SUCH_PARAM", -1) == []
    assert store.handle_request_read("", 999) == []
    # NUL-padded id, as pymavlink may deliver it
    assert store.handle_request_read("COM_OF_LOSS_T\x00\x00", -1)[0].param_id == "COM_OF_LOSS_T"


def test_set_accepts_valid_and_echoes_current_on_invalid(store):
    (v,) = store.handle_set("MPC_THR_HOVER", 0.42, PARAM_TYPE_REAL32)
    assert store["MPC_THR_HOVER"] == pytest.approx(0.42)
    assert v.wire_value == pytest.approx(0.42)
    for bad in (math.nan, math.inf, 5.0, -1.0):
        (v,) = store.handle_set("MPC_THR_HOVER", bad, PARAM_TYPE_REAL32)
        assert v.wire_value == pytest.approx(0.42)
    assert store.rejected_sets == 4
    assert store.handle_set("NOPE", 1.0, PARAM_TYPE_REAL32) == []
    (v,) = store.handle_set("COM_OBL_RC_ACT", float_to_wire(4, PARAM_TYPE_INT32), PARAM_TYPE_INT32)
    assert store["COM_OBL_RC_ACT"] == 4
    assert struct.unpack("<i", struct.pack("<f", v.wire_value))[0] == 4
    (v,) = store.handle_set("COM_OBL_RC_ACT", float_to_wire(9, PARAM_TYPE_INT32), PARAM_TYPE_INT32)
    assert store["COM_OBL_RC_ACT"] == 4  # out of range 0..7


def test_json_persistence_round_trip_and_errors(store):
    store.set("MIS_TAKEOFF_ALT", 4.0)
    text = store.to_json()
    fresh = ParamStore(default_param_defs(QUAD.airframe.hover_throttle))
    fresh.load_json(text, "p.json")
    assert fresh["MIS_TAKEOFF_ALT"] == 4.0
    assert "MPC_THR_HOVER" not in text  # only changed values are saved
    with pytest.raises(ValueError, match=r"p.json: NOPE: unknown parameter"):
        fresh.load_json('{"NOPE": 1}', "p.json")
    with pytest.raises(ValueError, match=r"p.json: MPC_THR_HOVER: invalid value"):
        fresh.load_json('{"MPC_THR_HOVER": 3.0}', "p.json")
    with pytest.raises(ValueError, match=r"p.json:1:"):
        fresh.load_json("{oops", "p.json")
