"""Controller output -> the SET_ATTITUDE_TARGET we send, and what it teaches the thrust
map (pure). One step shared by the daemon (``autopilot fly``) and the in-process product
loop (``sitl-plant sim --loop px4``), so both send the same setpoint for the same state.

Data flow: state + reference -> controller (:class:`PositionController`) -> thesis
:class:`AttitudeCommand` (U1 [N], roll/pitch/yaw [rad]) -> :func:`setpoint_from_command`
(limits, thrust normalisation through the vehicle's thrust map) -> the hover-thrust
estimate observes the normalised thrust it caused (``AdaptiveThrustMap.observe``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot.control.base import PositionController
from autopilot.link.codec import AttitudeSetpoint, SetpointLimits, setpoint_from_command
from autopilot.thrust import AdaptiveThrustMap
from autopilot.types import AttitudeCommand, Reference, VehicleState

#: height above the take-off point [m] from which the hover-thrust estimate learns
AIRBORNE_ABOVE_M = 0.3


@dataclass(frozen=True, slots=True)
class SetpointStep:
    """One step's result: the controller's command, the setpoint to send (NED/FRD, thrust
    normalised), and the interventions (clamps, replacements) as short event strings."""

    command: AttitudeCommand
    setpoint: AttitudeSetpoint
    events: tuple[str, ...]


def setpoint_step(
    t_s: float,
    position: PositionController,
    thrust: AdaptiveThrustMap,
    limits: SetpointLimits,
    state: VehicleState,
    ref: Reference,
    time_boot_ms: int,
    height_above_takeoff_m: float,
    body_rate_feedforward: bool = False,
) -> SetpointStep:
    """Run the controller at time ``t_s`` [s] on ``state`` / ``ref`` and build the setpoint
    stamped ``time_boot_ms`` [ms]; the thrust map's hover estimate observes it (learning
    only above :data:`AIRBORNE_ABOVE_M` over the take-off point)."""
    cmd = position.update(t_s, state, ref)
    sp, events = setpoint_from_command(
        cmd,
        thrust.thrust_norm,
        limits,
        time_boot_ms,
        state.euler_rad[2],
        thrust.hover_thrust_norm,
        body_rate_feedforward,
    )
    phi, theta = state.euler_rad[0], state.euler_rad[1]
    thrust.observe(  # in-flight hover-thrust estimate (autopilot/control/hover_thrust.py)
        t_s,
        state.vel_enu_m_s[2],
        math.cos(phi) * math.cos(theta),
        sp.thrust_norm,
        height_above_takeoff_m > AIRBORNE_ABOVE_M,
    )
    return SetpointStep(cmd, sp, tuple(events))
