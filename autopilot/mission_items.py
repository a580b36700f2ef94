"""Mission items as the autopilot holds them, and the rules for accepting one.

Decoded at the MAVLink edge from MISSION_ITEM_INT (or legacy MISSION_ITEM) into
`MissionItem`; guidance reads nothing else. Following ArduPilot, item 0 is home.

`check_item` is the one place the numbers of an item are judged: every
parameter, the position and the altitude, for NaN, infinities, range and whole
numbers, per command. A refusal comes with the MAV_MISSION_RESULT a ground
station shows (which parameter was wrong), so the GCS edge only has to pass it
on. Guidance relies on it: a DO_JUMP's target and count are whole numbers in
range, a position is finite, so `int()` and `round()` cannot fail downstream.

NaN is MAVLink's "not set" for a parameter, so it is accepted where a parameter
is unused or has a default (a waypoint's hold time), and refused where the item
means nothing without it (a jump's target). An infinity means nothing anywhere.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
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
MAV_FRAME_LAST = 21  # MAV_FRAME values run 0..21

MISSION_TYPE_MISSION = 0
MAX_SEQ = 65535  # seq is a uint16 on the wire
MAX_HOLD_S = 65535.0  # ArduPilot keeps a hold or loiter time in a uint16
MAX_JUMP_REPEAT = 32767  # ArduPilot keeps a jump's repeat count in an int16; -1 is for ever
MAX_SPEED_MPS = 10.0  # the top of WP_SPEED's range: no item asks for more
INT32_MAX = 2**31 - 1
_DEG_E7 = 1e7

# MAV_MISSION_RESULT values, kept here so the core need not import pymavlink.
MISSION_ACCEPTED = 0
MISSION_ERROR = 1
MISSION_UNSUPPORTED_FRAME = 2
MISSION_UNSUPPORTED = 3
MISSION_NO_SPACE = 4
MISSION_INVALID = 5
MISSION_INVALID_PARAM1 = 6  # ..PARAM4 = 9, then PARAM5_X = 10, PARAM6_Y = 11, PARAM7 = 12
MISSION_INVALID_PARAM5_X = 10
MISSION_INVALID_PARAM6_Y = 11
MISSION_INVALID_PARAM7 = 12
MISSION_INVALID_SEQUENCE = 13
MISSION_DENIED = 14
MISSION_OPERATION_CANCELLED = 15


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


@dataclass(frozen=True, slots=True)
class ItemProblem:
    """Why an item (or a mission) was refused: the MAV_MISSION_RESULT and one line."""

    error: int
    text: str
    field: str  # the stable name of what was wrong ("param1", "x", "command", ...)


class _Refused(Exception):
    def __init__(self, problem: ItemProblem) -> None:
        super().__init__(problem.text)
        self.problem = problem


def is_positional(item: MissionItem) -> bool:
    """Whether x/y are a position that is flown to (item 0, home, always is)."""
    return item.command in NAV_COMMANDS_WITH_POSITION or item.seq == 0


def check_item(item: MissionItem) -> ItemProblem | None:
    """Why a mission item cannot be flown, or None when it can."""
    try:
        _check(item)
    except _Refused as refused:
        return refused.problem
    return None


def check_mission(items: Sequence[MissionItem]) -> ItemProblem | None:
    """What only the whole mission shows: seqs in order and jumps that land inside it."""
    for index, item in enumerate(items):
        if item.seq != index:
            return ItemProblem(MISSION_INVALID_SEQUENCE, f"item {index} has seq {item.seq}", "seq")
        if item.command == DO_JUMP and not item.param1 < len(items):
            text = f"item {item.seq}: jump target {item.param1:g} beyond the last item"
            return ItemProblem(MISSION_INVALID_PARAM1, text, "param1")
    return None


def _fail(item: MissionItem, error: int, field: str, text: str) -> _Refused:
    return _Refused(ItemProblem(error, f"item {item.seq}: {text}", field))


def _check(item: MissionItem) -> None:
    if not 0 <= item.seq <= MAX_SEQ:
        raise _fail(item, MISSION_INVALID_SEQUENCE, "seq", f"seq outside 0..{MAX_SEQ}")
    if item.command not in SUPPORTED_COMMANDS:
        raise _fail(item, MISSION_UNSUPPORTED, "command", f"command {item.command} not supported")
    params = (item.param1, item.param2, item.param3, item.param4)
    for index, value in enumerate(params):
        if math.isinf(value):
            field = f"param{index + 1}"
            raise _fail(item, MISSION_INVALID_PARAM1 + index, field, f"{field} is {value}")
    _check_position(item)
    if math.isinf(item.alt_m):
        raise _fail(item, MISSION_INVALID_PARAM7, "z", f"altitude is {item.alt_m}")
    _check_params(item)


def _check_position(item: MissionItem) -> None:
    lat, lon = item.lat_deg, item.lon_deg
    if is_positional(item):
        if item.frame not in GLOBAL_FRAMES:
            raise _fail(
                item,
                MISSION_UNSUPPORTED_FRAME,
                "frame",
                f"frame {item.frame} not supported (use a global frame)",
            )
        if not (math.isfinite(lat) and -90.0 <= lat <= 90.0):
            raise _fail(item, MISSION_INVALID_PARAM5_X, "x", f"latitude {lat} out of range")
        if not (math.isfinite(lon) and -180.0 <= lon <= 180.0):
            raise _fail(item, MISSION_INVALID_PARAM6_Y, "y", f"longitude {lon} out of range")
        if item.seq > 0 and lat == 0.0 and lon == 0.0:
            raise _fail(item, MISSION_INVALID_PARAM5_X, "x", "position 0, 0 (unset)")
        return
    if not 0 <= item.frame <= MAV_FRAME_LAST:
        raise _fail(item, MISSION_UNSUPPORTED_FRAME, "frame", f"frame {item.frame} unknown")
    # Unused here, but sent back on a download, where they must fit MISSION_ITEM_INT's int32.
    scale = _DEG_E7 if item.frame in GLOBAL_FRAMES else 1.0
    for value, field, error in (
        (lat, "x", MISSION_INVALID_PARAM5_X),
        (lon, "y", MISSION_INVALID_PARAM6_Y),
    ):
        if not (math.isfinite(value) and abs(value * scale) <= INT32_MAX):
            raise _fail(item, error, field, f"{field} {value} cannot be stored")


def _check_params(item: MissionItem) -> None:
    command = item.command
    if command == NAV_WAYPOINT:
        hold = item.param1  # NaN: no hold, as 0
        if not (math.isnan(hold) or 0.0 <= hold <= MAX_HOLD_S):
            text = f"hold time {hold:g} s outside 0..{MAX_HOLD_S:g}"
            raise _fail(item, MISSION_INVALID_PARAM1, "param1", text)
    elif command == NAV_LOITER_TIME:
        if not (0.0 <= item.param1 <= MAX_HOLD_S):  # NaN fails: the time is the item
            text = f"loiter time {item.param1:g} s outside 0..{MAX_HOLD_S:g}"
            raise _fail(item, MISSION_INVALID_PARAM1, "param1", text)
    elif command == DO_JUMP:
        if not _whole_in(item.param1, 1, MAX_SEQ):
            text = f"jump target {item.param1:g} is not an item number"
            raise _fail(item, MISSION_INVALID_PARAM1, "param1", text)
        if not _whole_in(item.param2, -1, MAX_JUMP_REPEAT):
            text = f"jump repeat {item.param2:g} is not -1 (for ever) .. {MAX_JUMP_REPEAT}"
            raise _fail(item, MISSION_INVALID_PARAM1 + 1, "param2", text)
    elif command == DO_CHANGE_SPEED:
        speed = item.param2
        if not (speed == -1.0 or 0.0 < speed <= MAX_SPEED_MPS):
            text = f"speed {speed} m/s out of range (0, {MAX_SPEED_MPS:g}] (or -1)"
            raise _fail(item, MISSION_INVALID_PARAM1 + 1, "param2", text)


def _whole_in(value: float, lo: int, hi: int) -> bool:
    return math.isfinite(value) and value == int(value) and lo <= value <= hi
