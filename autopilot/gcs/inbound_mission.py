"""The mission messages checked into values: counts, items, requests, acks, clear, set current.

An item's wire fields (types, seq, current, autocontinue, mission_type, the
int32 or float x/y) are checked here; what its numbers mean for its command is
`mission_items.check_item`'s, called from here, so each item is judged in one
pass and a refusal carries the MAV_MISSION_RESULT that names the bad field.
Fence and rally (mission_type 1 and 2) pass as values the protocol answers
UNSUPPORTED; any other mission_type is refused here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

from autopilot.gcs.fields import Bad, real, sint, uint
from autopilot.gcs.wire import sender
from autopilot.mission_items import (
    GLOBAL_FRAMES,
    MISSION_INVALID_PARAM1,
    MISSION_INVALID_PARAM5_X,
    MISSION_INVALID_PARAM6_Y,
    MISSION_INVALID_PARAM7,
    MISSION_INVALID_SEQUENCE,
    MISSION_TYPE_MISSION,
    MISSION_UNSUPPORTED,
    MISSION_UNSUPPORTED_FRAME,
    NAV_WAYPOINT,
    MissionItem,
    check_item,
)

Src = tuple[int, int]
_DEG_E7 = 1e7
GUIDED_ITEM = 2  # MISSION_ITEM current=2: a guided target, not part of an upload
MISSION_TYPES = (
    mav.MAV_MISSION_TYPE_MISSION,
    mav.MAV_MISSION_TYPE_FENCE,
    mav.MAV_MISSION_TYPE_RALLY,
    mav.MAV_MISSION_TYPE_ALL,
)


@dataclass(frozen=True, slots=True)
class MissionCount:
    src: Src
    count: int
    mission_type: int


@dataclass(frozen=True, slots=True)
class MissionItemIn:
    """An item of an upload; `item` is None for fence and rally (answered UNSUPPORTED)."""

    src: Src
    item: MissionItem | None
    mission_type: int


@dataclass(frozen=True, slots=True)
class GuidedTarget:
    """MISSION_ITEM(_INT) with current=2: the legacy guided go-to MAVProxy's `guided` sends."""

    src: Src
    lat_deg: float
    lon_deg: float
    mission_type: int


@dataclass(frozen=True, slots=True)
class MissionRequestList:
    src: Src
    mission_type: int


@dataclass(frozen=True, slots=True)
class MissionRequest:
    src: Src
    seq: int
    mission_type: int


@dataclass(frozen=True, slots=True)
class MissionAck:
    src: Src
    result: int
    mission_type: int


@dataclass(frozen=True, slots=True)
class MissionClearAll:
    src: Src
    mission_type: int


@dataclass(frozen=True, slots=True)
class MissionSetCurrent:
    src: Src
    seq: int


def _targets(msg: Any) -> None:
    uint(msg, "target_system", 8)
    uint(msg, "target_component", 8)


def mission_type(msg: Any) -> int:
    value = uint(msg, "mission_type", 8, mission_error=MISSION_UNSUPPORTED)
    if value not in MISSION_TYPES:
        raise Bad(
            "mission_type",
            "value",
            f"mission_type {value} unknown",
            mission_error=MISSION_UNSUPPORTED,
        )
    return value


def check_count(msg: Any, _ctx: Any) -> MissionCount:
    _targets(msg)
    kind = mission_type(msg)
    count = uint(msg, "count", 16)
    return MissionCount(sender(msg), count, kind)


def check_item_int(msg: Any, _ctx: Any) -> MissionItemIn | GuidedTarget:
    return _item(msg, integer_xy=True)


def check_item_legacy(msg: Any, _ctx: Any) -> MissionItemIn | GuidedTarget:
    return _item(msg, integer_xy=False)


def _item(msg: Any, integer_xy: bool) -> MissionItemIn | GuidedTarget:
    _targets(msg)
    kind = mission_type(msg)
    seq = uint(msg, "seq", 16, mission_error=MISSION_INVALID_SEQUENCE)
    refused = f"mission refused: item {seq}"
    frame = uint(msg, "frame", 8, mission_error=MISSION_UNSUPPORTED_FRAME, prefix=refused)
    command = uint(msg, "command", 16, mission_error=MISSION_UNSUPPORTED, prefix=refused)
    current = uint(msg, "current", 8, prefix=refused)
    if current > GUIDED_ITEM:
        raise Bad("current", "value", f"current {current} is not 0, 1 or 2", prefix=refused)
    autocontinue = uint(msg, "autocontinue", 8, prefix=refused)
    if autocontinue > 1:
        text = f"autocontinue {autocontinue} is not 0 or 1"
        raise Bad("autocontinue", "value", text, prefix=refused)
    p1, p2, p3, p4 = (
        real(
            getattr(msg, f"param{i}", None),
            f"param{i}",
            nan=True,
            mission_error=MISSION_INVALID_PARAM1 + i - 1,
            prefix=refused,
        )
        for i in range(1, 5)
    )
    x, y = _xy(msg, frame, integer_xy, refused)
    z = real(
        getattr(msg, "z", None), "z", nan=True, mission_error=MISSION_INVALID_PARAM7, prefix=refused
    )
    if current == GUIDED_ITEM:
        return _guided(msg, command, frame, x, y, kind)
    if kind != MISSION_TYPE_MISSION:
        return MissionItemIn(sender(msg), None, kind)
    item = MissionItem(seq, command, frame, p1, p2, p3, p4, x, y, z, bool(autocontinue))
    problem = check_item(item)
    if problem is not None:
        field = problem.field
        raise Bad(
            field, _kind(item, field), problem.text, mission_error=problem.error,
            prefix="mission refused",
        )  # fmt: skip
    return MissionItemIn(sender(msg), item, kind)


def _xy(msg: Any, frame: int, integer_xy: bool, refused: str) -> tuple[float, float]:
    """x/y as MissionItem keeps them: degrees in a global frame, else as sent."""
    x_error, y_error = MISSION_INVALID_PARAM5_X, MISSION_INVALID_PARAM6_Y
    if integer_xy:
        x = sint(msg, "x", 32, mission_error=x_error, prefix=refused)
        y = sint(msg, "y", 32, mission_error=y_error, prefix=refused)
        if frame in GLOBAL_FRAMES:
            return x / _DEG_E7, y / _DEG_E7
        return float(x), float(y)
    # Legacy float x/y: check_item judges NaN and range for the command.
    return (
        real(getattr(msg, "x", None), "x", nan=True, mission_error=x_error, prefix=refused),
        real(getattr(msg, "y", None), "y", nan=True, mission_error=y_error, prefix=refused),
    )


def _kind(item: MissionItem, field: str) -> str:
    """The stable kind of an item problem, for the counters: inf, nan or what was wrong."""
    values = {
        "param1": item.param1,
        "param2": item.param2,
        "param3": item.param3,
        "param4": item.param4,
        "x": item.lat_deg,
        "y": item.lon_deg,
        "z": item.alt_m,
    }
    value = values.get(field)
    if value is not None and math.isinf(value):
        return "inf"
    if value is not None and math.isnan(value):
        return "nan"
    return {"command": "unsupported", "frame": "unsupported"}.get(field, "range")


def _guided(msg: Any, command: int, frame: int, x: float, y: float, kind: int) -> GuidedTarget:
    refused = "guided target refused"
    if command != NAV_WAYPOINT:
        text = f"a guided target is a NAV_WAYPOINT, not {command}"
        raise Bad("command", "value", text, prefix=refused)
    if frame not in GLOBAL_FRAMES:
        text = f"frame {frame} has no latitude/longitude"
        raise Bad("frame", "value", text, mission_error=MISSION_UNSUPPORTED_FRAME, prefix=refused)
    lat = real(x, "x", -90.0, 90.0, mission_error=MISSION_INVALID_PARAM5_X, prefix=refused)
    lon = real(y, "y", -180.0, 180.0, mission_error=MISSION_INVALID_PARAM6_Y, prefix=refused)
    if lat == 0.0 and lon == 0.0:
        text = "position 0, 0 (unset)"
        raise Bad("x", "unset", text, mission_error=MISSION_INVALID_PARAM5_X, prefix=refused)
    return GuidedTarget(sender(msg), lat, lon, kind)


def check_request_list(msg: Any, _ctx: Any) -> MissionRequestList:
    _targets(msg)
    return MissionRequestList(sender(msg), mission_type(msg))


def check_request(msg: Any, _ctx: Any) -> MissionRequest:
    _targets(msg)
    kind = mission_type(msg)
    seq = uint(msg, "seq", 16, mission_error=MISSION_INVALID_SEQUENCE)
    return MissionRequest(sender(msg), seq, kind)


def check_ack(msg: Any, _ctx: Any) -> MissionAck:
    _targets(msg)
    kind = mission_type(msg)
    return MissionAck(sender(msg), uint(msg, "type", 8), kind)


def check_clear_all(msg: Any, _ctx: Any) -> MissionClearAll:
    _targets(msg)
    return MissionClearAll(sender(msg), mission_type(msg))


def check_set_current(msg: Any, _ctx: Any) -> MissionSetCurrent:
    _targets(msg)
    return MissionSetCurrent(sender(msg), uint(msg, "seq", 16))
