"""The PARAM protocol and the parameters MAVSDK, QGC and our daemon read (PX4 v1.14.3)."""

from __future__ import annotations

import time

import pytest
from pymavlink.dialects.v20 import common as M

from tests.conformance.client import param_number
from tests.conformance.conftest import differs

pytestmark = [pytest.mark.conformance, pytest.mark.timeout(300)]

INT32, REAL32 = M.MAV_PARAM_TYPE_INT32, M.MAV_PARAM_TYPE_REAL32

#: name -> (type, value) read from PX4 v1.14.3 SIH (value None: airframe- or
#: speed-dependent, type only). MAVSDK: MIS_TAKEOFF_ALT, RTL_RETURN_ALT, MPC_XY_CRUISE,
#: SYS_FAILURE_EN, CAL_*_ID (calibration health); QGC: SYS_AUTOSTART, COM_RC_IN_MODE, ...;
#: our daemon: MPC_THR_HOVER, COM_OF_LOSS_T.
PX4_PARAMS = {
    "MPC_THR_HOVER": (REAL32, None),
    "COM_OF_LOSS_T": (REAL32, None),  # 0.5 x speed factor in PX4 SITL
    "COM_RC_LOSS_T": (REAL32, None),  # 0.5 x speed factor
    "COM_DL_LOSS_T": (INT32, None),  # 10 x speed factor
    "SYS_AUTOSTART": (INT32, None),
    "COM_OBL_RC_ACT": (INT32, 0),
    "COM_DISARM_LAND": (REAL32, 2.0),
    "COM_DISARM_PRFLT": (REAL32, 10.0),
    "COM_RC_IN_MODE": (INT32, 1),
    "COM_ARM_WO_GPS": (INT32, 1),
    "MIS_TAKEOFF_ALT": (REAL32, 2.5),
    "RTL_RETURN_ALT": (REAL32, 30.0),
    "RTL_CONE_ANG": (INT32, 45),
    "MPC_XY_CRUISE": (REAL32, 5.0),
    "MPC_XY_VEL_MAX": (REAL32, 12.0),
    "MPC_Z_VEL_MAX_UP": (REAL32, 3.0),
    "MPC_Z_VEL_MAX_DN": (REAL32, 1.5),
    "MPC_Z_V_AUTO_DN": (REAL32, 1.5),
    "MPC_LAND_SPEED": (REAL32, 0.7),
    "MPC_LAND_ALT1": (REAL32, 10.0),
    "MPC_LAND_ALT2": (REAL32, 5.0),
    "MPC_TKO_SPEED": (REAL32, 1.5),
    "MPC_TKO_RAMP_T": (REAL32, 3.0),
    "MPC_VEL_MANUAL": (REAL32, 10.0),
    "MPC_MAN_Y_MAX": (REAL32, 150.0),
    "MPC_HOLD_DZ": (REAL32, 0.1),
    "NAV_ACC_RAD": (REAL32, 2.0),
    "NAV_MC_ALT_RAD": (REAL32, 0.8),
    "NAV_DLL_ACT": (INT32, 0),
    "GF_ACTION": (INT32, 2),
    "SYS_FAILURE_EN": (INT32, 1),
    "CAL_ACC0_ID": (INT32, 1310988),
    "CAL_GYRO0_ID": (INT32, 1310988),
    "CAL_MAG0_ID": (INT32, 197388),
}


@pytest.fixture(scope="module")
def plist(vehicle):
    c = vehicle.client()
    try:
        return c.params()
    finally:
        vehicle.close_clients()


def test_param_list_is_complete_and_typed(plist):
    counts = {pv.param_count for pv in plist.values()}
    assert len(counts) == 1
    count = counts.pop()
    assert len(plist) >= count  # PX4 also sends _HASH_CHECK beyond the count
    idx = sorted(pv.param_index for pv in plist.values() if pv.param_index < count)
    assert idx == list(range(count))
    assert {pv.param_type for pv in plist.values() if pv.param_index < count} <= {INT32, REAL32}


@pytest.mark.parametrize("name", list(PX4_PARAMS))
def test_parameter_mavsdk_qgc_daemon_read(plist, name):
    ptype, value = PX4_PARAMS[name]
    assert name in plist, f"{name} missing"
    pv = plist[name]
    assert pv.param_type == ptype
    if value is not None:
        assert param_number(pv) == pytest.approx(value, rel=1e-6)


def test_read_one_by_name_and_by_index(off, plist):
    pv = off.param("MIS_TAKEOFF_ALT")
    assert pv is not None and pv.param_index == plist["MIS_TAKEOFF_ALT"].param_index
    since = time.monotonic()
    off.send("param_request_read_send", off.target, 1, b"", pv.param_index)
    by_idx = off.wait_msg(
        lambda m: m.get_type() == "PARAM_VALUE" and m.param_index == pv.param_index, 3.0, since
    )
    assert by_idx is not None and by_idx.param_id == "MIS_TAKEOFF_ALT"


def test_unknown_parameter_gets_no_answer(off):
    assert off.param("NO_SUCH_PARAM", timeout_s=1.5) is None


def test_set_real32_and_int32_echo_and_persist(off, gcs):
    try:
        pv = off.set_param("MPC_LAND_SPEED", 0.8, REAL32)
        assert pv is not None and param_number(pv) == pytest.approx(0.8)
        # the change is broadcast on the other link too
        assert gcs.wait_msg(
            lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "MPC_LAND_SPEED", 3.0,
            time.monotonic() - 3.0,
        ) is not None  # fmt: skip
        pv = off.set_param("COM_OBL_RC_ACT", 5, INT32)
        assert pv is not None and pv.param_type == INT32 and param_number(pv) == 5
        assert param_number(off.param("COM_OBL_RC_ACT")) == 5
    finally:
        off.set_param("MPC_LAND_SPEED", 0.7, REAL32)
        off.set_param("COM_OBL_RC_ACT", 0, INT32)


@differs(
    virtual="PX4 stores any value a PARAM_SET carries; the virtual Pixhawk refuses "
    "values outside its range (deliberately stricter) and echoes the old value"
)
def test_set_out_of_range_value_is_stored(off):
    try:
        pv = off.set_param("MPC_LAND_SPEED", 50.0, REAL32)
        assert pv is not None and param_number(pv) == pytest.approx(50.0)
    finally:
        off.set_param("MPC_LAND_SPEED", 0.7, REAL32)
