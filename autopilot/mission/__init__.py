"""Missions: YAML schema and validation, reference generation, MAVLink items, transfer.

See ``docs/missions.md``. Public API::

    from autopilot.mission import load_mission, load_mission_text, Mission, MissionReference
"""

from autopilot.mission.reference import MissionReference, PreStepHold
from autopilot.mission.schema import (
    Mission,
    load_mission,
    load_mission_text,
)

__all__ = ["Mission", "MissionReference", "PreStepHold", "load_mission", "load_mission_text"]
