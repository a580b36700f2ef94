"""Guidance: missions, line-of-sight path following, RTL, guided targets, station keeping."""

from autopilot.guidance.events import (
    CurrentItemChanged,
    GuidanceEvent,
    MissionComplete,
    WaypointReached,
)
from autopilot.guidance.los import CrabEstimator, Leg, los_course
from autopilot.guidance.mission import MissionRunner, MissionTarget
from autopilot.guidance.navigator import IDLE, GuidanceOutput, Navigator, Task
from autopilot.guidance.station import StationKeeper, StationState

__all__ = [
    "IDLE",
    "CrabEstimator",
    "CurrentItemChanged",
    "GuidanceEvent",
    "GuidanceOutput",
    "Leg",
    "MissionComplete",
    "MissionRunner",
    "MissionTarget",
    "Navigator",
    "StationKeeper",
    "StationState",
    "Task",
    "WaypointReached",
    "los_course",
]
