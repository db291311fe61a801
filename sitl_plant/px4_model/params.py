"""Parameters of the PX4 v1.14 inner loop, loadable from a PX4 parameter dict (pure).

Every field carries PX4's parameter name in its docstring and PX4 v1.14's default
(``mc_att_control_params.c``, ``mc_rate_control_params.c``, the control allocator's
``CA_*`` and ``THR_MDL_FAC``, the sensors module's ``IMU_*``). The rotor geometry
default is the SITL iris airframe (``10016_none_iris``); the SIH quad-X uses
:data:`SIH_QUADX_ROTORS`. :meth:`InnerLoopParams.from_px4` reads the same names from any
``{name: value}`` mapping (PX4's ``param show`` output, a vehicle's PARAM_VALUE list,
our virtual Pixhawk's store); names it does not know are ignored, missing ones keep
PX4's default, a non-finite or out-of-range value raises ValueError naming the key.

Frames: rotor positions are body FRD [m] (PX4's CA_ROTORn_PX/PY/PZ); ``km`` > 0 is a
counter-clockwise rotor seen from above (PX4's CA_ROTORn_KM sign convention).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace

from autopilot.types import Vec3


@dataclass(frozen=True, slots=True)
class Rotor:
    """One rotor of the effectiveness matrix (PX4 ``CA_ROTORn_*``).

    Attributes
    ----------
    position_frd_m : Vec3
        CA_ROTORn_PX, _PY, _PZ [m], body FRD.
    km : float
        CA_ROTORn_KM [m]: moment / thrust; > 0 counter-clockwise (default 0.05).
    ct : float
        CA_ROTORn_CT [N] thrust at full command (default 6.5; it cancels in the
        normalised allocation).
    axis_frd : Vec3
        CA_ROTORn_AX, _AY, _AZ: thrust axis, body FRD (default (0, 0, -1), up).
    """

    position_frd_m: Vec3
    km: float = 0.05
    ct: float = 6.5
    axis_frd: Vec3 = (0.0, 0.0, -1.0)


#: ``10016_none_iris`` (PX4 SITL's external-simulator airframe), output order 0..3.
IRIS_ROTORS: tuple[Rotor, ...] = (
    Rotor((0.1515, 0.245, 0.0), 0.05),
    Rotor((-0.1515, -0.1875, 0.0), 0.05),
    Rotor((0.1515, -0.245, 0.0), -0.05),
    Rotor((-0.1515, 0.1875, 0.0), -0.05),
)
#: ``10040_sihsim_quadx`` (PX4's SIH quad-X), output order 0..3.
SIH_QUADX_ROTORS: tuple[Rotor, ...] = (
    Rotor((0.15, 0.15, 0.0), 0.05),
    Rotor((-0.15, -0.15, 0.0), 0.05),
    Rotor((0.15, -0.15, 0.0), -0.05),
    Rotor((-0.15, 0.15, 0.0), -0.05),
)


@dataclass(frozen=True, slots=True)
class InnerLoopParams:
    """PX4 v1.14 attitude, rate and allocation parameters (PX4 names and defaults).

    Attributes
    ----------
    mc_roll_p, mc_pitch_p, mc_yaw_p : float
        MC_ROLL_P 6.5, MC_PITCH_P 6.5, MC_YAW_P 2.8 [1/s]: attitude error -> rate.
    mc_yaw_weight : float
        MC_YAW_WEIGHT 0.4 [-]: yaw's share of the attitude correction.
    mc_rollrate_max_deg, mc_pitchrate_max_deg, mc_yawrate_max_deg : float
        MC_ROLLRATE_MAX 220, MC_PITCHRATE_MAX 220, MC_YAWRATE_MAX 200 [deg/s].
    mc_rollrate_p, _i, _d, _ff, _k : float
        MC_ROLLRATE_P 0.15, _I 0.2, _D 0.003, _FF 0, _K 1 (normalised torque per rad/s).
    mc_pitchrate_p, _i, _d, _ff, _k : float
        MC_PITCHRATE_P 0.15, _I 0.2, _D 0.003, _FF 0, _K 1.
    mc_yawrate_p, _i, _d, _ff, _k : float
        MC_YAWRATE_P 0.2, _I 0.1, _D 0, _FF 0, _K 1.
    mc_rr_int_lim, mc_pr_int_lim, mc_yr_int_lim : float
        MC_RR_INT_LIM, MC_PR_INT_LIM, MC_YR_INT_LIM 0.3 (normalised torque).
    mc_airmode : int
        MC_AIRMODE 0 (disabled; 1 roll/pitch, 2 roll/pitch/yaw).
    thr_mdl_fac : float
        THR_MDL_FAC 0: rel_thrust = f u^2 + (1 - f) u.
    imu_gyro_cutoff_hz, imu_dgyro_cutoff_hz : float
        IMU_GYRO_CUTOFF 40, IMU_DGYRO_CUTOFF 30 [Hz]: low-pass of the rate and of its
        derivative (PX4's ``vehicle_angular_velocity``); <= 0 disables the filter.
    rotors : tuple[Rotor, ...]
        CA_ROTOR_COUNT and CA_ROTORn_* (default: the iris), in output order.
    """

    mc_roll_p: float = 6.5
    mc_pitch_p: float = 6.5
    mc_yaw_p: float = 2.8
    mc_yaw_weight: float = 0.4
    mc_rollrate_max_deg: float = 220.0
    mc_pitchrate_max_deg: float = 220.0
    mc_yawrate_max_deg: float = 200.0
    mc_rollrate_p: float = 0.15
    mc_rollrate_i: float = 0.2
    mc_rollrate_d: float = 0.003
    mc_rollrate_ff: float = 0.0
    mc_rollrate_k: float = 1.0
    mc_pitchrate_p: float = 0.15
    mc_pitchrate_i: float = 0.2
    mc_pitchrate_d: float = 0.003
    mc_pitchrate_ff: float = 0.0
    mc_pitchrate_k: float = 1.0
    mc_yawrate_p: float = 0.2
    mc_yawrate_i: float = 0.1
    mc_yawrate_d: float = 0.0
    mc_yawrate_ff: float = 0.0
    mc_yawrate_k: float = 1.0
    mc_rr_int_lim: float = 0.3
    mc_pr_int_lim: float = 0.3
    mc_yr_int_lim: float = 0.3
    mc_airmode: int = 0
    thr_mdl_fac: float = 0.0
    imu_gyro_cutoff_hz: float = 40.0
    imu_dgyro_cutoff_hz: float = 30.0
    rotors: tuple[Rotor, ...] = IRIS_ROTORS

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name == "rotors":
                continue
            v = getattr(self, f.name)
            if not math.isfinite(v):
                raise ValueError(f"{f.name.upper()}: non-finite value {v!r}")
        if not 0.0 <= self.thr_mdl_fac <= 1.0:
            raise ValueError(f"THR_MDL_FAC: {self.thr_mdl_fac} outside [0, 1]")
        if self.mc_airmode not in (0, 1, 2):
            raise ValueError(f"MC_AIRMODE: {self.mc_airmode} not in (0, 1, 2)")
        if not 1 <= len(self.rotors) <= 12:
            raise ValueError(f"CA_ROTOR_COUNT: {len(self.rotors)} outside 1..12")
        for name in ("mc_rollrate_max_deg", "mc_pitchrate_max_deg", "mc_yawrate_max_deg"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"{name.upper()[:-4]}: must be > 0")

    # ------------------------------------------------------------------ derived
    @property
    def att_p(self) -> Vec3:
        """(MC_ROLL_P, MC_PITCH_P, MC_YAW_P) [1/s]."""
        return (self.mc_roll_p, self.mc_pitch_p, self.mc_yaw_p)

    @property
    def rate_max_rad_s(self) -> Vec3:
        """Body-rate setpoint limits [rad/s] (roll, pitch, yaw)."""
        return (
            math.radians(self.mc_rollrate_max_deg),
            math.radians(self.mc_pitchrate_max_deg),
            math.radians(self.mc_yawrate_max_deg),
        )

    @property
    def rate_gains(self) -> tuple[Vec3, Vec3, Vec3, Vec3]:
        """(P, I, D, FF) per axis, with MC_*RATE_K applied to P, I, D as PX4 does."""
        k = (self.mc_rollrate_k, self.mc_pitchrate_k, self.mc_yawrate_k)
        p = (self.mc_rollrate_p, self.mc_pitchrate_p, self.mc_yawrate_p)
        i = (self.mc_rollrate_i, self.mc_pitchrate_i, self.mc_yawrate_i)
        d = (self.mc_rollrate_d, self.mc_pitchrate_d, self.mc_yawrate_d)
        ff = (self.mc_rollrate_ff, self.mc_pitchrate_ff, self.mc_yawrate_ff)
        return (
            (k[0] * p[0], k[1] * p[1], k[2] * p[2]),
            (k[0] * i[0], k[1] * i[1], k[2] * i[2]),
            (k[0] * d[0], k[1] * d[1], k[2] * d[2]),
            ff,
        )

    @property
    def rate_int_lim(self) -> Vec3:
        """(MC_RR_INT_LIM, MC_PR_INT_LIM, MC_YR_INT_LIM)."""
        return (self.mc_rr_int_lim, self.mc_pr_int_lim, self.mc_yr_int_lim)

    # ------------------------------------------------------------------ PX4 names
    @classmethod
    def from_px4(cls, params: Mapping[str, float], base: InnerLoopParams | None = None):
        """Parameters from a PX4 ``{NAME: value}`` mapping (unknown names ignored).

        ``base`` supplies what the mapping lacks (default: PX4's defaults). The rotor
        geometry is replaced when ``CA_ROTOR_COUNT`` is given; each rotor's missing
        ``CA_ROTORn_*`` keys take PX4's defaults (position 0, KM 0.05, CT 6.5, axis up).
        """
        b = base or cls()
        kw: dict[str, object] = {}
        for f in fields(cls):
            if f.name == "rotors":
                continue
            key = _px4_name(f.name)
            if key in params:
                v = _finite(params, key)
                kw[f.name] = int(v) if f.name == "mc_airmode" else v
        if "CA_ROTOR_COUNT" in params:
            n = int(_finite(params, "CA_ROTOR_COUNT"))
            if not 1 <= n <= 12:
                raise ValueError(f"CA_ROTOR_COUNT: {n} outside 1..12")
            rotors = []
            for i in range(n):

                def g(s: str, d: float, i: int = i) -> float:
                    key = f"CA_ROTOR{i}_{s}"
                    return _finite(params, key) if key in params else d

                rotors.append(
                    Rotor(
                        (g("PX", 0.0), g("PY", 0.0), g("PZ", 0.0)),
                        g("KM", 0.05),
                        g("CT", 6.5),
                        (g("AX", 0.0), g("AY", 0.0), g("AZ", -1.0)),
                    )
                )
            kw["rotors"] = tuple(rotors)
        return replace(b, **kw)

    def to_px4(self) -> dict[str, float]:
        """The PX4 ``{NAME: value}`` mapping of these parameters (inverse of from_px4)."""
        out: dict[str, float] = {}
        for f in fields(self):
            if f.name != "rotors":
                out[_px4_name(f.name)] = float(getattr(self, f.name))
        out["CA_ROTOR_COUNT"] = float(len(self.rotors))
        for i, r in enumerate(self.rotors):
            for s, v in zip(("PX", "PY", "PZ"), r.position_frd_m, strict=True):
                out[f"CA_ROTOR{i}_{s}"] = v
            for s, v in zip(("AX", "AY", "AZ"), r.axis_frd, strict=True):
                out[f"CA_ROTOR{i}_{s}"] = v
            out[f"CA_ROTOR{i}_KM"] = r.km
            out[f"CA_ROTOR{i}_CT"] = r.ct
        return out


_SPECIAL = {
    "mc_rollrate_max_deg": "MC_ROLLRATE_MAX",
    "mc_pitchrate_max_deg": "MC_PITCHRATE_MAX",
    "mc_yawrate_max_deg": "MC_YAWRATE_MAX",
    "imu_gyro_cutoff_hz": "IMU_GYRO_CUTOFF",
    "imu_dgyro_cutoff_hz": "IMU_DGYRO_CUTOFF",
}


def _px4_name(field_name: str) -> str:
    return _SPECIAL.get(field_name, field_name.upper())


def _finite(params: Mapping[str, float], key: str) -> float:
    try:
        v = float(params[key])
    except (TypeError, ValueError):
        raise ValueError(f"{key}: not a number: {params[key]!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{key}: non-finite value {v!r}")
    return v


def rotors_for_airframe(
    geometry: str, arm_length_m: float, output_order: tuple[int, ...], km: float = 0.05
) -> tuple[Rotor, ...]:
    """CA_ROTOR geometry of our airframe, in HIL output order (what a user would set).

    ``geometry`` "plus" (thesis rotor 1 on +x, 2 on +y, 3 on -x, 4 on -y, FLU) or "x"
    (rotor 1 front-right, 2 front-left, 3 rear-left, 4 rear-right); rotors 1 and 3 spin
    counter-clockwise (km > 0). ``output_order[k]`` is the 0-based thesis rotor driven by
    output k (:data:`autopilot.control.allocation.MOTOR_ORDERS`). Positions are converted
    FLU -> FRD by :func:`autopilot.frames.flu_to_frd` only.
    """
    from autopilot.frames import flu_to_frd

    lx = arm_length_m
    s = arm_length_m / math.sqrt(2.0)
    if geometry == "plus":
        flu = ((lx, 0.0, 0.0), (0.0, lx, 0.0), (-lx, 0.0, 0.0), (0.0, -lx, 0.0))
    elif geometry == "x":
        flu = ((s, -s, 0.0), (s, s, 0.0), (-s, s, 0.0), (-s, -s, 0.0))
    else:
        raise ValueError(f"unknown rotor geometry {geometry!r} (allowed: plus, x)")
    spin = (km, -km, km, -km)  # rotors 1 and 3 counter-clockwise
    return tuple(Rotor(flu_to_frd(flu[i]), spin[i]) for i in output_order)
