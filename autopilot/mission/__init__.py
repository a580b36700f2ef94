"""Missions from files, for a ground station: `python -m autopilot.mission upload|download`.

`files` reads and writes QGC WPL 110 and QGroundControl `.plan` files; `transfer`
is the ground station's side of the MAVLink mission protocol over any link. Not to
be confused with `autopilot.mission_items` (the items as the vehicle holds them)
or `autopilot.guidance.mission` (flying them).
"""

from autopilot.mission.files import (
    MissionFileError,
    format_plan,
    format_wpl,
    read_mission,
    write_mission,
)
from autopilot.mission.transfer import MissionClient, TransferError

__all__ = [
    "MissionClient",
    "MissionFileError",
    "TransferError",
    "format_plan",
    "format_wpl",
    "read_mission",
    "write_mission",
]
