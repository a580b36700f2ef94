"""Mission items as the autopilot holds them, and the rules for accepting one.

Decoded at the MAVLink edge from MISSION_ITEM_INT (or legacy MISSION_ITEM) into
`MissionItem`; guidance reads nothing else. Following ArduPilot, item 0 is home.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

# MAV_CMD numbers of what a boat can fly.
NAV_WAYPOINT = 16
NAV_LOITER_UNLIM = 17
NAV_LOITER_TIME = 19
NAV_RETURN_TO_LAUNCH = 20
DO_JUMP = 177
DO_CHANGE_SPEED = 178
DO_SET_HOME = 179

SUPPORTED_COMMANDS = {
    NAV_WAYPOINT: "NAV_WAYPOINT",
    NAV_LOITER_UNLIM: "NAV_LOITER_UNLIM",
    NAV_LOITER_TIME: "NAV_LOITER_TIME",
    NAV_RETURN_TO_LAUNCH: "NAV_RETURN_TO_LAUNCH",
    DO_JUMP: "DO_JUMP",
    DO_CHANGE_SPEED: "DO_CHANGE_SPEED",
}
NAV_COMMANDS_WITH_POSITION = {NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME}

# MAV_FRAME values whose x/y are latitude/longitude; altitude is ignored on water.
GLOBAL_FRAMES = {0, 3, 5, 6, 10, 11}
MISSION_FRAME = 2  # MAV_FRAME_MISSION: no position (DO_ commands)

MISSION_TYPE_MISSION = 0


@dataclass(frozen=True, slots=True)
class MissionItem:
    seq: int
    command: int
    frame: int
    param1: float
    param2: float
    param3: float
    param4: float
    lat_deg: float
    lon_deg: float
    alt_m: float
    autocontinue: bool = True


def check_item(item: MissionItem) -> str | None:
    """The reason a mission item cannot be flown, or None when it can."""
    name = SUPPORTED_COMMANDS.get(item.command)
    if name is None and not (item.seq == 0 and item.command == NAV_WAYPOINT):
        return f"item {item.seq}: command {item.command} not supported"
    params = (item.param1, item.param2, item.param3, item.param4)
    if item.command in NAV_COMMANDS_WITH_POSITION or item.seq == 0:
        if item.frame not in GLOBAL_FRAMES:
            return f"item {item.seq}: frame {item.frame} not supported (use a global frame)"
        if not (math.isfinite(item.lat_deg) and -90.0 <= item.lat_deg <= 90.0):
            return f"item {item.seq}: latitude {item.lat_deg} out of range"
        if not (math.isfinite(item.lon_deg) and -180.0 <= item.lon_deg <= 180.0):
            return f"item {item.seq}: longitude {item.lon_deg} out of range"
        if item.seq > 0 and item.lat_deg == 0.0 and item.lon_deg == 0.0:
            return f"item {item.seq}: position 0, 0 (unset)"
    if item.command == DO_CHANGE_SPEED:
        speed = item.param2
        if not (math.isfinite(speed) and (speed == -1.0 or 0.0 < speed <= 10.0)):
            return f"item {item.seq}: speed {speed} m/s out of range (0, 10]"
    if item.command == NAV_LOITER_TIME and not (math.isfinite(item.param1) and item.param1 >= 0):
        return f"item {item.seq}: loiter time {item.param1} s must be >= 0"
    if item.command == DO_JUMP and not (item.param1 >= 1 and item.param1 == round(item.param1)):
        return f"item {item.seq}: jump target {item.param1} is not an item number"
    if any(math.isnan(p) for p in params if item.command in (DO_CHANGE_SPEED, DO_JUMP)):
        return f"item {item.seq}: NaN parameter"
    return None
