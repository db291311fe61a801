"""The PX4 v1.14 multicopter inner loop in one pure class: attitude -> rate -> allocation.

Interface (used by the virtual Pixhawk and by ``sitl-plant sim --loop px4``)::

    from sitl_plant.px4_model import InnerLoopParams, InnerLoopSetpoint, Px4InnerLoop

    loop = Px4InnerLoop(InnerLoopParams.from_px4(px4_params), sample_hz=250.0)
    out = loop.update(dt_s, q_frd_to_ned, gyro_frd_rad_s, InnerLoopSetpoint(q_sp, thrust))
    out.motors            # tuple of motor commands [0, 1] in output (HIL) order

One :meth:`Px4InnerLoop.update` is one PX4 control cycle on a new gyro sample:

1. gyro filters (IMU_GYRO_CUTOFF on the rate, IMU_DGYRO_CUTOFF on its derivative);
2. ``AttitudeControl`` (MC_*_P, MC_YAW_WEIGHT, MC_*RATE_MAX) -> body-rate setpoint, or
   the setpoint's own body rates in rate mode (``q_frd_to_ned is None``);
3. ``RateControl`` (MC_*RATE_P/I/D/FF/K, MC_*_INT_LIM, anti-windup from the previous
   cycle's allocation, integrator frozen when ``landed``) -> normalised torque;
4. ``ControlAllocator`` (CA_ROTOR*, MC_AIRMODE, THR_MDL_FAC) -> motor commands.

As in PX4, the allocator's saturation reaches the rate loop one cycle later (through
``control_allocator_status``), and a non-finite torque is replaced by 0. Frames: body
FRD, world NED, quaternions (w, x, y, z); convert from the thesis frames with
:mod:`autopilot.frames` only. Time is the argument ``dt_s``; no clock, no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot.types import Quat, Vec3
from sitl_plant.px4_model.allocation import ControlAllocator
from sitl_plant.px4_model.attitude_control import AttitudeControl
from sitl_plant.px4_model.params import InnerLoopParams
from sitl_plant.px4_model.rate_control import GyroFilter, RateControl

_EPS = 1.1920929e-07  # FLT_EPSILON: PX4's saturation threshold on the unallocated torque


@dataclass(frozen=True, slots=True)
class InnerLoopSetpoint:
    """What SET_ATTITUDE_TARGET (or PX4's position controller) gives the inner loop.

    Attributes
    ----------
    q_frd_to_ned : Quat | None
        Desired attitude (w, x, y, z), unit; None = body-rate mode.
    thrust_norm : float
        Collective thrust [0, 1] (PX4 ``thrust_body[2] = -thrust``).
    rate_frd_rad_s : Vec3
        Body-rate setpoint [rad/s], FRD, used in body-rate mode only (PX4 v1.14 ignores
        roll/pitch rates that come with an attitude).
    yaw_rate_ff_rad_s : float
        Attitude mode: yaw-rate feed-forward [rad/s] about NED z; NaN = none.
    """

    q_frd_to_ned: Quat | None
    thrust_norm: float
    rate_frd_rad_s: Vec3 = (0.0, 0.0, 0.0)
    yaw_rate_ff_rad_s: float = math.nan


@dataclass(frozen=True, slots=True)
class InnerLoopOutput:
    """One cycle's result.

    Attributes
    ----------
    motors : tuple[float, ...]
        Motor commands [0, 1], output order (CA_ROTOR order).
    rate_sp_frd_rad_s : Vec3
        Body-rate setpoint [rad/s], FRD.
    torque_norm : Vec3
        Normalised torque setpoint (roll, pitch, yaw), FRD.
    thrust_norm : float
        Collective thrust setpoint [0, 1].
    unallocated_torque : Vec3
        Torque the motors could not produce (normalised).
    saturated : bool
        Some torque was not allocated.
    """

    motors: tuple[float, ...]
    rate_sp_frd_rad_s: Vec3
    torque_norm: Vec3
    thrust_norm: float
    unallocated_torque: Vec3
    saturated: bool


def _finite_or_zero(v: float) -> float:
    return v if math.isfinite(v) else 0.0


class Px4InnerLoop:
    """PX4's mc_att_control + mc_rate_control + control_allocator (see module docstring).

    Parameters
    ----------
    params : InnerLoopParams
        PX4 parameters (:meth:`InnerLoopParams.from_px4`).
    sample_hz : float
        Gyro / control-cycle rate [Hz] the filters are designed for (PX4 SITL: the
        simulator's HIL_SENSOR rate, 250 Hz).
    """

    def __init__(self, params: InnerLoopParams | None = None, sample_hz: float = 250.0):
        if not (math.isfinite(sample_hz) and sample_hz > 0.0):
            raise ValueError(f"sample_hz must be > 0, got {sample_hz!r}")
        self.params = params or InnerLoopParams()
        self.sample_hz = sample_hz
        self.attitude = AttitudeControl(self.params)
        self.rate = RateControl(self.params)
        self.allocator = ControlAllocator(self.params)
        self.gyro = GyroFilter(
            sample_hz, self.params.imu_gyro_cutoff_hz, self.params.imu_dgyro_cutoff_hz
        )
        self.n_motors = self.allocator.n
        self.last: InnerLoopOutput | None = None

    def reset(self) -> None:
        """Zero the integrators, the filters and the saturation feedback (PX4: disarm)."""
        self.rate.reset()
        self.gyro.reset()
        self.last = None

    def update(
        self,
        dt_s: float,
        q_frd_to_ned: Quat,
        gyro_frd_rad_s: Vec3,
        setpoint: InnerLoopSetpoint,
        landed: bool = False,
    ) -> InnerLoopOutput:
        """One control cycle; see the module docstring.

        Parameters
        ----------
        dt_s : float
            Time since the previous cycle [s].
        q_frd_to_ned : Quat
            Estimated attitude (w, x, y, z), FRD -> NED.
        gyro_frd_rad_s : Vec3
            Body rate [rad/s], FRD, unfiltered (the filters are PX4's).
        setpoint : InnerLoopSetpoint
            Attitude (or body-rate) and thrust setpoint.
        landed : bool
            PX4's landed / maybe-landed flag (freezes the rate integrator).
        """
        rate, accel = self.gyro.update(gyro_frd_rad_s, dt_s)
        if setpoint.q_frd_to_ned is not None:
            rate_sp = self.attitude.update(
                q_frd_to_ned, setpoint.q_frd_to_ned, setpoint.yaw_rate_ff_rad_s
            )
        else:
            rs = setpoint.rate_frd_rad_s
            rate_sp = (
                rs[0] if math.isfinite(rs[0]) else rate[0],
                rs[1] if math.isfinite(rs[1]) else rate[1],
                rs[2] if math.isfinite(rs[2]) else rate[2],
            )
        last = self.last
        if last is not None:  # allocator feedback of the previous cycle
            if last.saturated:
                u = last.unallocated_torque
                self.rate.set_saturation(
                    (u[0] > _EPS, u[1] > _EPS, u[2] > _EPS),
                    (u[0] < -_EPS, u[1] < -_EPS, u[2] < -_EPS),
                )
            else:
                self.rate.set_saturation((False,) * 3, (False,) * 3)
        t = self.rate.update(rate, rate_sp, accel, dt_s, landed)
        torque = (_finite_or_zero(t[0]), _finite_or_zero(t[1]), _finite_or_zero(t[2]))
        thrust = setpoint.thrust_norm
        thrust = 0.0 if not math.isfinite(thrust) else (0.0 if thrust < 0.0 else min(thrust, 1.0))
        a = self.allocator.allocate(torque, thrust)
        out = InnerLoopOutput(
            a.motors, rate_sp, torque, thrust, a.unallocated_torque, not a.torque_achieved
        )
        self.last = out
        return out
