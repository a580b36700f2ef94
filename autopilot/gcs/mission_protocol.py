"""The MAVLink mission protocol: upload, download and clear, for mission_type MISSION only.

Upload: MISSION_COUNT -> MISSION_REQUEST_INT for the lowest missing seq (sent at
once, MAVSDK gives up after 0.5 s) -> MISSION_ITEM_INT (or legacy MISSION_ITEM)
-> ... -> MISSION_ACK. Items may come twice or out of order; a request that got
no answer is repeated after `timeout_s`, `max_retries` times, then the upload is
cancelled. Every item is decoded into `MissionItem` and checked as it arrives;
the first bad one ends the upload with an error ACK and the stored mission is
kept. Only a complete, valid upload replaces it (through `on_mission`).

Download is stateless: MISSION_REQUEST_LIST -> MISSION_COUNT, then any
MISSION_REQUEST(_INT) is answered with MISSION_ITEM_INT from the stored mission,
item 0 being the current home (ArduPilot's convention). No final ACK is awaited.
Fence and rally are not implemented: uploads and clears are refused with
MAV_MISSION_UNSUPPORTED, downloads get a count of 0.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeAlias

from pymavlink.dialects.v20 import ardupilotmega as mav

from autopilot.gcs.vehicle_api import VehicleSnapshot
from autopilot.gcs.wire import Reply, sender
from autopilot.mission_items import (
    DO_CHANGE_SPEED,
    DO_JUMP,
    GLOBAL_FRAMES,
    MISSION_TYPE_MISSION,
    NAV_COMMANDS_WITH_POSITION,
    NAV_LOITER_TIME,
    NAV_WAYPOINT,
    SUPPORTED_COMMANDS,
    MissionItem,
    check_item,
)

ItemMessage: TypeAlias = mav.MAVLink_mission_item_int_message | mav.MAVLink_mission_item_message
_DEG_E7 = 1e7


def decode_item(msg: ItemMessage) -> MissionItem:
    """A MISSION_ITEM_INT or legacy MISSION_ITEM as a MissionItem (x/y to degrees in global
    frames; otherwise x/y are kept as the raw param5/param6)."""
    x, y = float(msg.x), float(msg.y)
    if isinstance(msg, mav.MAVLink_mission_item_int_message) and msg.frame in GLOBAL_FRAMES:
        x, y = x / _DEG_E7, y / _DEG_E7
    return MissionItem(
        seq=msg.seq,
        command=msg.command,
        frame=msg.frame,
        param1=msg.param1,
        param2=msg.param2,
        param3=msg.param3,
        param4=msg.param4,
        lat_deg=x,
        lon_deg=y,
        alt_m=msg.z,
        autocontinue=bool(msg.autocontinue),
    )


def encode_item(
    item: MissionItem, target: tuple[int, int], current: bool
) -> mav.MAVLink_mission_item_int_message:
    scale = _DEG_E7 if item.frame in GLOBAL_FRAMES else 1.0
    return mav.MAVLink_mission_item_int_message(
        target_system=target[0],
        target_component=target[1],
        seq=item.seq,
        frame=item.frame,
        command=item.command,
        current=int(current),
        autocontinue=int(item.autocontinue),
        param1=item.param1,
        param2=item.param2,
        param3=item.param3,
        param4=item.param4,
        x=round(item.lat_deg * scale),
        y=round(item.lon_deg * scale),
        z=item.alt_m,
        mission_type=MISSION_TYPE_MISSION,
    )


def error_type(item: MissionItem) -> int:
    """The MAV_MISSION_RESULT for an item `check_item` refused."""
    if item.command not in SUPPORTED_COMMANDS and not (
        item.seq == 0 and item.command == NAV_WAYPOINT
    ):
        return mav.MAV_MISSION_UNSUPPORTED
    positional = item.command in NAV_COMMANDS_WITH_POSITION or item.seq == 0
    if positional:
        if item.frame not in GLOBAL_FRAMES:
            return mav.MAV_MISSION_UNSUPPORTED_FRAME
        lat_ok = math.isfinite(item.lat_deg) and -90.0 <= item.lat_deg <= 90.0
        if not lat_ok or (item.seq > 0 and item.lat_deg == 0.0 and item.lon_deg == 0.0):
            return mav.MAV_MISSION_INVALID_PARAM5_X
        if not (math.isfinite(item.lon_deg) and -180.0 <= item.lon_deg <= 180.0):
            return mav.MAV_MISSION_INVALID_PARAM6_Y
    if item.command == DO_CHANGE_SPEED:
        return mav.MAV_MISSION_INVALID_PARAM2
    if item.command in (NAV_LOITER_TIME, DO_JUMP):
        return mav.MAV_MISSION_INVALID_PARAM1
    return mav.MAV_MISSION_INVALID


def home_item(snapshot: VehicleSnapshot, stored: MissionItem | None) -> MissionItem:
    """Item 0 of a download: the current home, else the uploaded home slot, else zeros."""
    if snapshot.home_lat_deg is not None and snapshot.home_lon_deg is not None:
        return MissionItem(
            0, NAV_WAYPOINT, mav.MAV_FRAME_GLOBAL, 0.0, 0.0, 0.0, 0.0,
            snapshot.home_lat_deg, snapshot.home_lon_deg, snapshot.home_alt_m,
        )  # fmt: skip
    if stored is not None:
        return stored
    return MissionItem(0, NAV_WAYPOINT, mav.MAV_FRAME_GLOBAL, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@dataclass(slots=True)
class _Upload:
    link: int
    peer: tuple[int, int]
    count: int
    items: dict[int, MissionItem]
    deadline: float
    retries: int = 0

    def lowest_missing(self) -> int:
        return next(seq for seq in range(self.count) if seq not in self.items)


class MissionProtocol:
    """One mission, one upload at a time. `on_mission` receives each accepted mission."""

    def __init__(
        self,
        on_mission: Callable[[list[MissionItem]], None],
        timeout_s: float = 1.0,
        max_retries: int = 5,
        max_items: int = 1000,
    ) -> None:
        self._on_mission = on_mission
        self._timeout_s = timeout_s
        self._max_retries = max_retries
        self._max_items = max_items
        self._items: list[MissionItem] = []
        self._upload: _Upload | None = None

    @property
    def items(self) -> list[MissionItem]:
        """The stored mission, item 0 the home slot as uploaded; empty when cleared."""
        return list(self._items)

    @property
    def uploading(self) -> bool:
        return self._upload is not None

    # Upload.

    def on_count(self, link: int, msg: mav.MAVLink_mission_count_message, now: float) -> Reply:
        peer = sender(msg)
        if msg.mission_type != MISSION_TYPE_MISSION:
            return self._ack(peer, mav.MAV_MISSION_UNSUPPORTED, msg.mission_type)
        upload = self._upload
        if upload is not None and (upload.link, upload.peer) != (link, peer):
            reply = self._ack(peer, mav.MAV_MISSION_DENIED)
            reply.reason = "mission upload refused: another upload is in progress"
            return reply
        self._upload = None
        if msg.count > self._max_items:
            reply = self._ack(peer, mav.MAV_MISSION_NO_SPACE)
            reply.reason = f"mission of {msg.count} items refused: at most {self._max_items}"
            return reply
        if msg.count == 0:
            return self._accept(peer, [])
        self._upload = _Upload(link, peer, msg.count, {}, now + self._timeout_s)
        return Reply([self._request(peer, 0)])

    def on_item(self, link: int, msg: ItemMessage, now: float) -> Reply:
        upload = self._upload
        peer = sender(msg)
        if msg.mission_type != MISSION_TYPE_MISSION:
            return self._ack(peer, mav.MAV_MISSION_UNSUPPORTED, msg.mission_type)
        if upload is None or (upload.link, upload.peer) != (link, peer):
            return Reply(reason=f"mission item {msg.seq} ignored: no upload in progress")
        if not 0 <= msg.seq < upload.count:
            return Reply(reason=f"mission item {msg.seq} ignored: the upload has {upload.count}")
        if msg.seq in upload.items:
            # A duplicate: the request it answers is already satisfied; the timeout re-asks.
            return Reply()
        item = decode_item(msg)
        reason = check_item(item)
        if reason is not None:
            self._upload = None
            reply = self._ack(peer, error_type(item))
            reply.reason = f"mission refused: {reason}"
            return reply
        upload.items[msg.seq] = item
        if len(upload.items) == upload.count:
            self._upload = None
            items = [upload.items[seq] for seq in range(upload.count)]
            reason = _check_jumps(items)
            if reason is not None:
                reply = self._ack(peer, mav.MAV_MISSION_INVALID_PARAM1)
                reply.reason = f"mission refused: {reason}"
                return reply
            return self._accept(peer, items)
        upload.retries = 0
        upload.deadline = now + self._timeout_s
        return Reply([self._request(peer, upload.lowest_missing())])

    def on_gcs_ack(self, link: int, msg: mav.MAVLink_mission_ack_message) -> Reply:
        """A ground station's MISSION_ACK: ends a download (nothing to do) or cancels its upload."""
        upload = self._upload
        if upload is not None and (upload.link, upload.peer) == (link, sender(msg)):
            self._upload = None
            return Reply(reason=f"mission upload cancelled by the ground station ({msg.type})")
        return Reply()

    def next_deadline(self) -> float:
        """When `tick` next has something to do (inf when no upload is waiting)."""
        return math.inf if self._upload is None else self._upload.deadline

    def tick(self, now: float) -> tuple[int, Reply] | None:
        """Re-request a missing item whose request timed out; give up after the retries."""
        upload = self._upload
        if upload is None or now < upload.deadline:
            return None
        if upload.retries >= self._max_retries:
            self._upload = None
            reply = self._ack(upload.peer, mav.MAV_MISSION_OPERATION_CANCELLED)
            missing = upload.lowest_missing()
            reply.reason = f"mission upload timed out waiting for item {missing}"
            return upload.link, reply
        upload.retries += 1
        upload.deadline = now + self._timeout_s
        return upload.link, Reply([self._request(upload.peer, upload.lowest_missing())])

    # Download and clear.

    def on_request_list(
        self, msg: mav.MAVLink_mission_request_list_message, snapshot: VehicleSnapshot
    ) -> Reply:
        peer = sender(msg)
        count = len(self._download(snapshot)) if msg.mission_type == MISSION_TYPE_MISSION else 0
        return Reply([mav.MAVLink_mission_count_message(peer[0], peer[1], count, msg.mission_type)])

    def on_request(
        self,
        msg: mav.MAVLink_mission_request_int_message | mav.MAVLink_mission_request_message,
        snapshot: VehicleSnapshot,
    ) -> Reply:
        peer = sender(msg)
        if msg.mission_type != MISSION_TYPE_MISSION:
            return self._ack(peer, mav.MAV_MISSION_UNSUPPORTED, msg.mission_type)
        items = self._download(snapshot)
        if not 0 <= msg.seq < len(items):
            reply = self._ack(peer, mav.MAV_MISSION_INVALID_SEQUENCE)
            reply.reason = f"mission item {msg.seq} requested: the mission has {len(items)}"
            return reply
        current = msg.seq == snapshot.mission_current
        return Reply([encode_item(items[msg.seq], peer, current)])

    def on_clear_all(self, msg: mav.MAVLink_mission_clear_all_message) -> Reply:
        peer = sender(msg)
        if msg.mission_type != MISSION_TYPE_MISSION:
            return self._ack(peer, mav.MAV_MISSION_UNSUPPORTED, msg.mission_type)
        self._upload = None
        return self._accept(peer, [])

    # Helpers.

    def _download(self, snapshot: VehicleSnapshot) -> list[MissionItem]:
        stored_home = self._items[0] if self._items else None
        return [home_item(snapshot, stored_home), *self._items[1:]]

    def _accept(self, peer: tuple[int, int], items: list[MissionItem]) -> Reply:
        self._on_mission(list(items))
        self._items = items
        return self._ack(peer, mav.MAV_MISSION_ACCEPTED)

    @staticmethod
    def _request(peer: tuple[int, int], seq: int) -> mav.MAVLink_mission_request_int_message:
        return mav.MAVLink_mission_request_int_message(peer[0], peer[1], seq, MISSION_TYPE_MISSION)

    @staticmethod
    def _ack(peer: tuple[int, int], result: int, mission_type: int = MISSION_TYPE_MISSION) -> Reply:
        return Reply([mav.MAVLink_mission_ack_message(peer[0], peer[1], result, mission_type)])


def _check_jumps(items: list[MissionItem]) -> str | None:
    for item in items:
        if item.command == DO_JUMP and not 1 <= item.param1 < len(items):
            return f"item {item.seq}: jump target {item.param1:g} beyond the last item"
    return None
