"""The virtual Pixhawk's parameter store and the MAVLink PARAM protocol (pure).

PX4 conventions mirrored from the real v1.14.3 log (``/work/shared/reference``):

* PARAM_VALUE carries ``param_count`` and ``param_index`` (index of the parameter in
  the sorted list); a PARAM_REQUEST_READ by name answers with ``param_index`` set.
* INT32 parameters (``param_type`` 6) travel *bytewise*: the int's four bytes are
  reinterpreted as a float32 (PX4 and MAVSDK do this; the log shows COM_RC_IN_MODE = 1
  as 1.4e-45). REAL32 parameters (type 9) travel as plain floats.
* A PARAM_SET of an unknown name is ignored (PX4 sends nothing); a value outside
  [min, max] or non-finite is refused and the current value is echoed back.

No sockets, no clock, no files: :meth:`ParamStore.to_json` / :meth:`ParamStore.load_json`
exchange text; the runner decides whether and where to persist it.
"""

from __future__ import annotations

import json
import math
import struct
from dataclasses import dataclass

#: MAV_PARAM_TYPE values
PARAM_TYPE_INT32 = 6
PARAM_TYPE_REAL32 = 9


@dataclass(frozen=True, slots=True)
class ParamDef:
    """One parameter's definition.

    Attributes
    ----------
    name : str
        PX4 name (at most 16 characters).
    default : float
        Default value (integer-valued for INT32 parameters).
    param_type : int
        :data:`PARAM_TYPE_INT32` or :data:`PARAM_TYPE_REAL32`.
    min_value, max_value : float
        Accepted range (inclusive).
    description : str
        Unit and meaning.
    """

    name: str
    default: float
    param_type: int = PARAM_TYPE_REAL32
    min_value: float = -math.inf
    max_value: float = math.inf
    description: str = ""


@dataclass(frozen=True, slots=True)
class ParamValue:
    """A PARAM_VALUE message's fields (value already in wire encoding)."""

    param_id: str
    wire_value: float
    param_type: int
    param_count: int
    param_index: int


def default_param_defs(hover_throttle: float, airframe_id: int = 4001) -> list[ParamDef]:
    """The parameters the virtual Pixhawk implements, with PX4's defaults.

    Parameters
    ----------
    hover_throttle : float
        Default MPC_THR_HOVER [0..1], the airframe's hover throttle
        (:attr:`autopilot.config.Airframe.hover_throttle`), so that level attitude with
        ``thrust = MPC_THR_HOVER`` hovers.
    airframe_id : int
        SYS_AUTOSTART value (4001 is PX4's generic quadrotor x; ours is a "+", see docs).
    """
    i, r = PARAM_TYPE_INT32, PARAM_TYPE_REAL32
    return [
        ParamDef("COM_DISARM_LAND", 2.0, r, -1.0, 20.0, "[s] auto-disarm after landing"),
        ParamDef("COM_DISARM_PRFLT", 10.0, r, -1.0, 20.0, "[s] auto-disarm if not taking off"),
        ParamDef("COM_OBL_RC_ACT", 0, i, 0, 7, "offboard-loss action (0 Position .. 7 Disarm)"),
        ParamDef("COM_OF_LOSS_T", 1.0, r, 0.0, 60.0, "[s] offboard-loss timeout"),
        ParamDef("MIS_TAKEOFF_ALT", 2.5, r, 0.0, 80.0, "[m] takeoff altitude above home"),
        ParamDef("MPC_LAND_SPEED", 0.7, r, 0.6, 10.0, "[m/s] landing descent speed"),
        ParamDef("MPC_THR_HOVER", hover_throttle, r, 0.1, 0.8, "[0..1] hover thrust"),
        ParamDef("MPC_TKO_SPEED", 1.5, r, 1.0, 5.0, "[m/s] takeoff climb speed"),
        ParamDef("MPC_XY_VEL_MAX", 12.0, r, 0.0, 20.0, "[m/s] max horizontal speed"),
        ParamDef("MPC_Z_VEL_MAX_DN", 1.5, r, 0.5, 4.0, "[m/s] max descent speed"),
        ParamDef("MPC_Z_VEL_MAX_UP", 3.0, r, 0.5, 8.0, "[m/s] max ascent speed"),
        ParamDef("NAV_ACC_RAD", 2.0, r, 0.05, 200.0, "[m] waypoint acceptance radius"),
        ParamDef("RTL_CONE_ANG", 45, i, 0, 90, "[deg] RTL cone half-angle (0 = no cone)"),
        ParamDef("RTL_RETURN_ALT", 30.0, r, 0.0, 150.0, "[m] RTL return altitude"),
        ParamDef("SYS_AUTOSTART", airframe_id, i, 0, 9999999, "airframe id"),
    ] + _merge_defs(inner_loop_param_defs(), px4_flight_param_defs())


def _merge_defs(first: list[ParamDef], second: list[ParamDef]) -> list[ParamDef]:
    """``first`` plus the definitions of ``second`` whose names ``first`` lacks."""
    names = {d.name for d in first}
    return first + [d for d in second if d.name not in names]


def float_to_wire(value: float, param_type: int) -> float:
    """Encode a value for PARAM_VALUE/PARAM_SET (INT32 bytewise as float32)."""
    if param_type == PARAM_TYPE_INT32:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def wire_to_float(wire: float, param_type: int) -> float:
    """Decode a PARAM_SET value (INT32 bytewise) into the parameter's value."""
    if param_type == PARAM_TYPE_INT32:
        try:
            return float(struct.unpack("<i", struct.pack("<f", wire))[0])
        except (OverflowError, struct.error):
            return math.nan
    return float(wire)


class ParamStore:
    """Named parameters with validation and the PARAM protocol.

    Parameters
    ----------
    defs : list[ParamDef]
        The parameters, in any order; the protocol index is the sorted-name order.
    """

    def __init__(self, defs: list[ParamDef]):
        self._defs = {d.name: d for d in sorted(defs, key=lambda d: d.name)}
        self._names = list(self._defs)
        self._values = {d.name: float(d.default) for d in self._defs.values()}
        self.rejected_sets = 0

    # ------------------------------------------------------------------ plain access
    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def __contains__(self, name: str) -> bool:
        return name in self._values

    @property
    def names(self) -> list[str]:
        """Parameter names in protocol-index order."""
        return list(self._names)

    def definition(self, name: str) -> ParamDef:
        """The :class:`ParamDef` of ``name`` (KeyError if unknown)."""
        return self._defs[name]

    def set(self, name: str, value: float) -> bool:
        """Set ``name`` to ``value`` if known, finite and in range; returns success."""
        d = self._defs.get(name)
        if d is None or not math.isfinite(value) or not (d.min_value <= value <= d.max_value):
            self.rejected_sets += 1
            return False
        if d.param_type == PARAM_TYPE_INT32:
            if value != int(value):
                self.rejected_sets += 1
                return False
            value = float(int(value))
        self._values[name] = float(value)
        return True

    def values(self) -> dict[str, float]:
        """Copy of every value by name."""
        return dict(self._values)

    # ------------------------------------------------------------------ protocol
    def value_message(self, name: str) -> ParamValue:
        """PARAM_VALUE fields for ``name``."""
        d = self._defs[name]
        return ParamValue(
            name,
            float_to_wire(self._values[name], d.param_type),
            d.param_type,
            len(self._names),
            self._names.index(name),
        )

    def handle_request_list(self) -> list[ParamValue]:
        """PARAM_REQUEST_LIST -> every PARAM_VALUE in index order."""
        return [self.value_message(n) for n in self._names]

    def handle_request_read(self, param_id: str, param_index: int) -> list[ParamValue]:
        """PARAM_REQUEST_READ: by index if ``param_index`` >= 0, else by name."""
        if param_index >= 0:
            if param_index < len(self._names):
                return [self.value_message(self._names[param_index])]
            return []
        name = _clean_id(param_id)
        return [self.value_message(name)] if name in self._defs else []

    def handle_set(self, param_id: str, wire_value: float, param_type: int) -> list[ParamValue]:
        """PARAM_SET -> PARAM_VALUE with the (new or unchanged) value; unknown name -> []."""
        name = _clean_id(param_id)
        d = self._defs.get(name)
        if d is None:
            self.rejected_sets += 1
            return []
        if param_type in (PARAM_TYPE_INT32, PARAM_TYPE_REAL32):
            value = wire_to_float(wire_value, param_type)
        else:  # other integer types are sent as plain floats by some GCSs
            value = float(wire_value)
        self.set(name, value)
        return [self.value_message(name)]

    # ------------------------------------------------------------------ persistence (text)
    def to_json(self) -> str:
        """Values that differ from their defaults, as JSON text."""
        changed = {n: v for n, v in self._values.items() if v != float(self._defs[n].default)}
        return json.dumps(changed, indent=1, sort_keys=True)

    def load_json(self, text: str, source: str = "<params>") -> None:
        """Apply values saved by :meth:`to_json`; ValueError naming ``source`` and key."""
        try:
            data = json.loads(text) if text.strip() else {}
        except json.JSONDecodeError as exc:
            raise ValueError(f"{source}:{exc.lineno}:{exc.colno}: {exc.msg}") from None
        if not isinstance(data, dict):
            raise ValueError(f"{source}: expected a JSON object of name -> value")
        for name, value in data.items():
            if name not in self._defs:
                raise ValueError(f"{source}: {name}: unknown parameter")
            if not isinstance(value, int | float) or not self.set(name, float(value)):
                raise ValueError(f"{source}: {name}: invalid value {value!r}")


def _clean_id(param_id: str | bytes) -> str:
    if isinstance(param_id, bytes):
        param_id = param_id.decode("ascii", "replace")
    return param_id.split("\x00", 1)[0].strip()


def inner_loop_param_defs() -> list[ParamDef]:
    """PX4 v1.14's inner-loop parameters (:mod:`sitl_plant.px4_model`), PX4 defaults.

    The virtual Pixhawk's attitude, rate and allocation model reads these from the store
    (so PARAM_SET retunes it as on PX4). The rotor geometry (CA_ROTOR*) is not a
    parameter here: it comes from the airframe.
    """
    from sitl_plant.px4_model import InnerLoopParams

    i, r = PARAM_TYPE_INT32, PARAM_TYPE_REAL32
    d = InnerLoopParams().to_px4()
    ranges = {
        "MC_ROLL_P": (0.0, 12.0, "[1/s] roll attitude gain"),
        "MC_PITCH_P": (0.0, 12.0, "[1/s] pitch attitude gain"),
        "MC_YAW_P": (0.0, 5.0, "[1/s] yaw attitude gain"),
        "MC_YAW_WEIGHT": (0.0, 1.0, "[-] yaw weight of the attitude control"),
        "MC_ROLLRATE_MAX": (0.0, 1800.0, "[deg/s] max roll rate"),
        "MC_PITCHRATE_MAX": (0.0, 1800.0, "[deg/s] max pitch rate"),
        "MC_YAWRATE_MAX": (0.0, 1800.0, "[deg/s] max yaw rate"),
        "MC_RR_INT_LIM": (0.0, 1.0, "roll-rate integrator limit"),
        "MC_PR_INT_LIM": (0.0, 1.0, "pitch-rate integrator limit"),
        "MC_YR_INT_LIM": (0.0, 1.0, "yaw-rate integrator limit"),
        "THR_MDL_FAC": (0.0, 1.0, "[-] thrust model factor"),
        "IMU_GYRO_CUTOFF": (0.0, 1000.0, "[Hz] gyro low-pass cutoff (0 = off)"),
        "IMU_DGYRO_CUTOFF": (0.0, 1000.0, "[Hz] D-term low-pass cutoff (0 = off)"),
    }
    defs = [ParamDef("MC_AIRMODE", d["MC_AIRMODE"], i, 0, 2, "airmode (0 off, 1 RP, 2 RPY)")]
    for axis in ("ROLL", "PITCH", "YAW"):
        for term, lo, hi in (("P", 0.0, 1.0), ("I", 0.0, 2.0), ("D", 0.0, 0.1),
                             ("FF", 0.0, 1.0), ("K", 0.01, 5.0)):  # fmt: skip
            name = f"MC_{axis}RATE_{term}"
            defs.append(ParamDef(name, d[name], r, lo, hi, f"{axis.lower()}-rate {term}"))
    for name, (lo, hi, text) in ranges.items():
        defs.append(ParamDef(name, d[name], r, lo, hi, text))
    return defs


def px4_flight_param_defs() -> list[ParamDef]:
    """PX4 v1.14.3 parameters that shape flight behaviour or that MAVSDK, QGC and our
    daemon read, with the values PX4 v1.14.3 SIH reports (read over MAVLink from the
    bundled SITL, ``tests/conformance/test_params.py``). Stored, listed, read and set as
    on PX4; the ones the virtual Pixhawk's controllers use are listed in
    ``docs/virtual-pixhawk.md`` (the others only store their value)."""
    i, r = PARAM_TYPE_INT32, PARAM_TYPE_REAL32
    return [
        ParamDef("COM_ARM_WO_GPS", 1, i),
        ParamDef("COM_DL_LOSS_T", 10, i),  # PX4 SITL at speed S: 10 S
        ParamDef("COM_FAIL_ACT_T", 5, r),
        ParamDef("COM_POSCTL_NAVL", 0, i),
        ParamDef("COM_RC_IN_MODE", 1, i),
        ParamDef("COM_RCL_EXCEPT", 0, i),
        ParamDef("COM_TAKEOFF_ACT", 0, i),
        ParamDef("COM_LOW_BAT_ACT", 2, i),
        ParamDef("COM_ARM_AUTH_REQ", 0, i),
        ParamDef("COM_RC_LOSS_T", 0.5, r),  # PX4 SITL at speed S: 0.5 S
        ParamDef("MPC_ACC_HOR", 3, r),
        ParamDef("MPC_ACC_HOR_MAX", 5, r),
        ParamDef("MPC_ACC_DOWN_MAX", 3, r),
        ParamDef("MPC_ACC_UP_MAX", 4, r),
        ParamDef("MPC_JERK_AUTO", 4, r),
        ParamDef("MPC_JERK_MAX", 8, r),
        ParamDef("MPC_LAND_ALT1", 10, r),
        ParamDef("MPC_LAND_ALT2", 5, r),
        ParamDef("MPC_LAND_ALT3", 1, r),
        ParamDef("MPC_LAND_CRWL", 0.3, r),
        ParamDef("MPC_MAN_TILT_MAX", 35, r),
        ParamDef("MPC_MAN_Y_MAX", 150, r),
        ParamDef("MPC_POS_MODE", 4, i),
        ParamDef("MPC_THR_MAX", 1, r),
        ParamDef("MPC_THR_MIN", 0.12, r),
        ParamDef("MPC_TILTMAX_AIR", 45, r),
        ParamDef("MPC_TILTMAX_LND", 12, r),
        ParamDef("MPC_TKO_RAMP_T", 3, r),
        ParamDef("MPC_VEL_MANUAL", 10, r),
        ParamDef("MPC_XY_CRUISE", 5, r),
        ParamDef("MPC_XY_P", 0.95, r),
        ParamDef("MPC_XY_VEL_P_ACC", 1.8, r),
        ParamDef("MPC_XY_VEL_I_ACC", 0.4, r),
        ParamDef("MPC_XY_VEL_D_ACC", 0.2, r),
        ParamDef("MPC_Z_P", 1, r),
        ParamDef("MPC_Z_VEL_P_ACC", 4, r),
        ParamDef("MPC_Z_VEL_I_ACC", 2, r),
        ParamDef("MPC_Z_VEL_D_ACC", 0, r),
        ParamDef("MPC_Z_V_AUTO_UP", 3, r),
        ParamDef("MPC_Z_V_AUTO_DN", 1.5, r),
        ParamDef("MPC_YAWRAUTO_MAX", 45, r),
        ParamDef("MPC_HOLD_DZ", 0.1, r),
        ParamDef("MPC_HOLD_MAX_XY", 0.8, r),
        ParamDef("MPC_HOLD_MAX_Z", 0.6, r),
        ParamDef("MPC_USE_HTE", 1, i),
        ParamDef("MPC_THR_CURVE", 0, i),
        ParamDef("MC_ROLL_P", 6.5, r),
        ParamDef("MC_PITCH_P", 6.5, r),
        ParamDef("MC_YAW_P", 2.8, r),
        ParamDef("MC_YAW_WEIGHT", 0.4, r),
        ParamDef("MC_ROLLRATE_P", 0.15, r),
        ParamDef("MC_ROLLRATE_I", 0.2, r),
        ParamDef("MC_ROLLRATE_D", 0.003, r),
        ParamDef("MC_PITCHRATE_P", 0.15, r),
        ParamDef("MC_PITCHRATE_I", 0.2, r),
        ParamDef("MC_PITCHRATE_D", 0.003, r),
        ParamDef("MC_YAWRATE_P", 0.2, r),
        ParamDef("MC_YAWRATE_I", 0.1, r),
        ParamDef("MC_YAWRATE_D", 0, r),
        ParamDef("MC_ROLLRATE_MAX", 220, r),
        ParamDef("MC_PITCHRATE_MAX", 220, r),
        ParamDef("MC_YAWRATE_MAX", 200, r),
        ParamDef("MC_AIRMODE", 0, i),
        ParamDef("NAV_MC_ALT_RAD", 0.8, r),
        ParamDef("NAV_DLL_ACT", 0, i),
        ParamDef("NAV_RCL_ACT", 2, i),
        ParamDef("NAV_LOITER_RAD", 80, r),
        ParamDef("NAV_FORCE_VT", 1, i),
        ParamDef("RTL_DESCEND_ALT", 10, r),
        ParamDef("RTL_LAND_DELAY", 0, r),
        ParamDef("RTL_MIN_DIST", 10, r),
        ParamDef("RTL_TYPE", 0, i),
        ParamDef("GF_ACTION", 2, i),
        ParamDef("GF_MAX_HOR_DIST", 0, r),
        ParamDef("GF_MAX_VER_DIST", 0, r),
        ParamDef("GF_SOURCE", 0, i),
        ParamDef("GF_PREDICT", 0, i),
        ParamDef("GF_ALTMODE", 0, i),
        ParamDef("LNDMC_ALT_MAX", -1, r),
        ParamDef("LNDMC_Z_VEL_MAX", 0.25, r),
        ParamDef("LNDMC_XY_VEL_MAX", 1.5, r),
        ParamDef("LNDMC_ROT_MAX", 20, r),
        ParamDef("MIS_DIST_1WP", 900, r),
        ParamDef("MIS_YAW_TMT", -1, r),
        ParamDef("MIS_YAW_ERR", 12, r),
        ParamDef("SYS_AUTOCONFIG", 0, i),
        ParamDef("SYS_FAILURE_EN", 1, i),
        ParamDef("SYS_HITL", 0, i),
        ParamDef("SYS_MC_EST_GROUP", 2, i),
        ParamDef("CAL_ACC0_ID", 1310988, i),
        ParamDef("CAL_GYRO0_ID", 1310988, i),
        ParamDef("CAL_MAG0_ID", 197388, i),
        ParamDef("MAV_COMP_ID", 1, i),
        ParamDef("MAV_TYPE", 2, i),
        ParamDef("BAT1_N_CELLS", 4, i),
        ParamDef("BAT1_CAPACITY", -1, r),
        ParamDef("BAT1_V_CHARGED", 4.05, r),
        ParamDef("BAT1_V_EMPTY", 3.6, r),
        ParamDef("BAT_LOW_THR", 0.15, r),
        ParamDef("BAT_CRIT_THR", 0.07, r),
        ParamDef("BAT_EMERGEN_THR", 0.05, r),
        ParamDef("HTE_HT_NOISE", 0.0036, r),
        ParamDef("HTE_THR_RANGE", 0.2, r),
        ParamDef("CBRK_SUPPLY_CHK", 894281, i),
        ParamDef("CBRK_USB_CHK", 197848, i),
        ParamDef("EKF2_HGT_REF", 1, i),
        ParamDef("EKF2_GPS_CTRL", 7, i),
    ]
