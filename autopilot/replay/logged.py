"""What a log says about its vehicle: parameters, missions, home, modes and messages.

Gathered from the decoded messages of a `LogIndex` (ask for `LOGGED_TYPES`),
for the replay's responder to answer a ground station with and for reports to
draw. Everything comes from outside and is checked before use: a mission item
that does not decode, a NaN parameter or a home at 0, 0 is left out and counted.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

from autopilot.gcs.wire import char_field
from autopilot.mission_items import GLOBAL_FRAMES, MISSION_TYPE_MISSION, MissionItem
from autopilot.replay.index import LogIndex
from drivers.mavlink import MAVLinkMessage

LOGGED_TYPES = (
    "HEARTBEAT",
    "PARAM_VALUE",
    "MISSION_COUNT",
    "MISSION_ITEM_INT",
    "MISSION_ITEM",
    "MISSION_CLEAR_ALL",
    "HOME_POSITION",
    "AUTOPILOT_VERSION",
    "STATUSTEXT",
)
# Messages the responder hands out on REQUEST_MESSAGE: the last copy the vehicle logged.
REQUESTABLE = ("AUTOPILOT_VERSION", "HOME_POSITION")
SAFETY_ARMED = 128


@dataclass(frozen=True)
class Mission:
    """A mission as a complete transfer carried it (item 0 is home, ArduPilot's way)."""

    record: int  # the record that completed the transfer
    items: tuple[MissionItem, ...]


@dataclass(frozen=True)
class ModeChange:
    record: int
    custom_mode: int
    armed: bool


@dataclass(frozen=True)
class Event:
    record: int
    severity: int
    text: str


@dataclass
class LoggedVehicle:
    sysid: int
    compid: int
    params: dict[str, tuple[float, int]] = field(default_factory=dict)  # name: value, type
    missions: list[Mission] = field(default_factory=list)  # in the order they completed
    home: tuple[float, float] | None = None  # lat, lon in degrees, the last one logged
    latest: dict[str, MAVLinkMessage] = field(default_factory=dict)  # REQUESTABLE, by name
    modes: list[ModeChange] = field(default_factory=list)  # each change of mode or arming
    events: list[Event] = field(default_factory=list)  # the vehicle's STATUSTEXTs
    refused: dict[str, int] = field(default_factory=dict)  # what did not check out, by kind

    @property
    def mission(self) -> Mission | None:
        """The last complete mission with more than home in it, else the last one."""
        for mission in reversed(self.missions):
            if len(mission.items) > 1:
                return mission
        return self.missions[-1] if self.missions else None

    def refuse(self, kind: str) -> None:
        self.refused[kind] = self.refused.get(kind, 0) + 1


def gather(index: LogIndex, vehicle: int | None) -> LoggedVehicle:
    """The vehicle's story in one log; missions from whichever side sent them."""
    sysid, compid = (1, 1) if vehicle is None else (vehicle >> 8, vehicle & 0xFF)
    out = LoggedVehicle(sysid, compid)

    def mine(msg: MAVLinkMessage) -> bool:
        return msg.get_srcSystem() == sysid and msg.get_srcComponent() == compid

    for _k, msg in index.of("PARAM_VALUE"):
        name = char_field(msg.param_id)
        if mine(msg) and name and math.isfinite(msg.param_value):
            out.params[name] = (float(msg.param_value), int(msg.param_type))
        elif mine(msg):
            out.refuse("param_value")
    for name in REQUESTABLE:
        copies = [msg for _k, msg in index.of(name) if mine(msg)]
        if copies:
            out.latest[name] = copies[-1]
    for _k, msg in index.of("HOME_POSITION"):
        lat, lon = msg.latitude / 1e7, msg.longitude / 1e7
        if mine(msg) and -90 <= lat <= 90 and -180 <= lon <= 180 and (lat, lon) != (0.0, 0.0):
            out.home = (lat, lon)
    _modes(index, mine, out)
    for k, msg in index.of("STATUSTEXT"):
        if mine(msg):
            out.events.append(Event(k, int(msg.severity), char_field(msg.text)))
    _missions(index, out)
    return out


def _modes(index: LogIndex, mine: Callable[[MAVLinkMessage], bool], out: LoggedVehicle) -> None:
    last: tuple[int, bool] | None = None
    for k, hb in index.of("HEARTBEAT"):
        if not mine(hb):
            continue
        now = (int(hb.custom_mode), bool(hb.base_mode & SAFETY_ARMED))
        if now != last:
            out.modes.append(ModeChange(k, *now))
            last = now


def _missions(index: LogIndex, out: LoggedVehicle) -> None:
    """Replays the mission transfers in record order; each complete one is a Mission."""
    traffic = sorted(
        [
            (k, m)
            for name in ("MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_CLEAR_ALL")
            for k, m in index.of(name)
        ],
        key=lambda pair: pair[0],
    )
    count = 0
    items: dict[int, MissionItem] = {}
    for k, msg in traffic:
        if getattr(msg, "mission_type", MISSION_TYPE_MISSION) != MISSION_TYPE_MISSION:
            continue
        kind = msg.get_type()
        if kind == "MISSION_CLEAR_ALL":
            out.missions.append(Mission(k, ()))
            count, items = 0, {}
        elif kind == "MISSION_COUNT":
            count, items = int(msg.count), {}
            if count == 0:
                out.missions.append(Mission(k, ()))
        elif count and 0 <= msg.seq < count:
            item = logged_item(msg)
            if item is None:
                out.refuse("mission_item")
                continue
            items[item.seq] = item
            if len(items) == count:
                out.missions.append(Mission(k, tuple(items[s] for s in range(count))))
                count, items = 0, {}


_INT32 = 2**31


def logged_item(msg: MAVLinkMessage) -> MissionItem | None:
    """A logged MISSION_ITEM_INT or MISSION_ITEM as it was, whatever its command (a log's
    mission need not be one our vehicle would fly); None if its place is not a number
    that can be sent again (non-finite, off the globe, past int32)."""
    x, y = float(msg.x), float(msg.y)
    frame = int(msg.frame)
    if msg.get_type() == "MISSION_ITEM_INT" and frame in GLOBAL_FRAMES:
        x, y = x / 1e7, y / 1e7
    if not (math.isfinite(x) and math.isfinite(y)):
        return None
    if frame in GLOBAL_FRAMES and not (abs(x) <= 90.0 and abs(y) <= 180.0):
        return None
    if frame not in GLOBAL_FRAMES and not (abs(x) < _INT32 and abs(y) < _INT32):
        return None
    return MissionItem(
        seq=int(msg.seq),
        command=int(msg.command),
        frame=frame,
        param1=float(msg.param1),
        param2=float(msg.param2),
        param3=float(msg.param3),
        param4=float(msg.param4),
        lat_deg=x,
        lon_deg=y,
        alt_m=float(msg.z),
        autocontinue=bool(msg.autocontinue),
    )
