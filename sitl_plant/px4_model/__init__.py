"""PX4 v1.14 multicopter inner loop, modelled in pure Python (attitude, rate, allocation).

See :mod:`sitl_plant.px4_model.inner_loop` for the interface.
"""

from sitl_plant.px4_model.allocation import AllocationResult, ControlAllocator
from sitl_plant.px4_model.attitude_control import AttitudeControl
from sitl_plant.px4_model.inner_loop import InnerLoopOutput, InnerLoopSetpoint, Px4InnerLoop
from sitl_plant.px4_model.params import (
    IRIS_ROTORS,
    SIH_QUADX_ROTORS,
    InnerLoopParams,
    Rotor,
    rotors_for_airframe,
)
from sitl_plant.px4_model.rate_control import GyroFilter, LowPass2p, RateControl

__all__ = [
    "IRIS_ROTORS",
    "SIH_QUADX_ROTORS",
    "AllocationResult",
    "AttitudeControl",
    "ControlAllocator",
    "GyroFilter",
    "InnerLoopOutput",
    "InnerLoopParams",
    "InnerLoopSetpoint",
    "LowPass2p",
    "Px4InnerLoop",
    "RateControl",
    "Rotor",
    "rotors_for_airframe",
]
