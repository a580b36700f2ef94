"""What guidance tells the shell, so it can send MISSION_ITEM_REACHED and MISSION_CURRENT."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class WaypointReached:
    seq: int


@dataclass(frozen=True, slots=True)
class CurrentItemChanged:
    seq: int


@dataclass(frozen=True, slots=True)
class MissionComplete:
    last_seq: int


GuidanceEvent = WaypointReached | CurrentItemChanged | MissionComplete
