"""The MAVLink mission protocol: upload, download and clear, for mission_type MISSION only.

Upload: MISSION_COUNT -> MISSION_REQUEST_INT for the lowest missing seq (sent at
once, MAVSDK gives up after 0.5 s) -> MISSION_ITEM_INT (or legacy MISSION_ITEM)
-> ... -> MISSION_ACK. Items may come twice or out of order; a request that got
no answer is repeated after `timeout_s`, `max_retries` times, then the upload is
cancelled. Every item arrives checked (`inbound_mission.py`); a refused one
ends its sender's upload with the error ACK and the stored mission is kept.
Only a complete, valid upload replaces it (through `on_mission`).

One upload at a time, and it blocks nobody for long: another sender's
MISSION_COUNT is refused (MAV_MISSION_DENIED and a STATUSTEXT saying when to
try again) only while the upload makes progress, that is within `timeout_s` of
its start or of its last new item. An upload that stalls longer is taken over
by the next sender, and its owner is told. A MISSION_COUNT repeated by the
owner restarts the upload but not its clock, so counts alone (one every few
seconds, from a confused or hostile station) never hold the protocol.

The mission cannot be cleared while AUTO flies it (as ArduPilot's
`AP_Mission::clear` refuses while running): a MISSION_CLEAR_ALL or an empty
upload then gets MAV_MISSION_DENIED and a STATUSTEXT. A non-empty upload in
AUTO is accepted; the vehicle decides how it carries on and says so.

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

from pymavlink.dialects.v20 import ardupilotmega as mav

from autopilot.gcs.fields import Refusal
from autopilot.gcs.inbound_mission import (
    MissionAck,
    MissionClearAll,
    MissionCount,
    MissionItemIn,
    MissionRequest,
    MissionRequestList,
)
from autopilot.gcs.vehicle_api import VehicleSnapshot
from autopilot.gcs.wire import Reply
from autopilot.mission_items import (
    GLOBAL_FRAMES,
    MISSION_TYPE_MISSION,
    NAV_WAYPOINT,
    MissionItem,
    check_mission,
)

Peer = tuple[int, int]
_DEG_E7 = 1e7


def encode_item(
    item: MissionItem, target: tuple[int, int], current: bool
) -> mav.MAVLink_mission_item_int_message:
    """An accepted item as MISSION_ITEM_INT (check_item made sure x/y fit its int32)."""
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
    peer: Peer
    count: int
    items: dict[int, MissionItem]
    deadline: float  # of the pending request
    progress_at: float  # the upload's start or its last new item: its own clock
    retries: int = 0

    def lowest_missing(self) -> int:
        return next(seq for seq in range(self.count) if seq not in self.items)


def _who(peer: Peer) -> str:
    return f"{peer[0]}/{peer[1]}"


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
        self._notices: list[tuple[int, Reply]] = []  # for other links, sent at the next tick

    @property
    def items(self) -> list[MissionItem]:
        """The stored mission, item 0 the home slot as uploaded; empty when cleared."""
        return list(self._items)

    @property
    def uploading(self) -> bool:
        return self._upload is not None

    def restore(self, items: list[MissionItem]) -> None:
        """A mission checked elsewhere (the state folder's), without telling `on_mission`."""
        self._items = list(items)

    # Upload.

    def on_count(self, link: int, msg: MissionCount, now: float, running: bool) -> Reply:
        """`running`: AUTO is flying the stored mission (an empty upload would clear it)."""
        peer = msg.src
        if msg.mission_type != MISSION_TYPE_MISSION:
            return self._ack(peer, mav.MAV_MISSION_UNSUPPORTED, msg.mission_type)
        upload = self._upload
        started = now
        if upload is not None and (upload.link, upload.peer) == (link, peer):
            started = upload.progress_at  # a repeated count restarts the upload, not its clock
        elif upload is not None:
            idle = now - upload.progress_at
            if idle <= self._timeout_s:
                reply = self._ack(peer, mav.MAV_MISSION_DENIED)
                reply.reason = (
                    f"mission upload refused: {_who(upload.peer)} is uploading; "
                    f"free {self._timeout_s - idle:.1f} s after its last item"
                )
                return reply
            self._cancel(upload, f"taken over by {_who(peer)} after {idle:.1f} s without an item")
        self._upload = None
        if msg.count > self._max_items:
            reply = self._ack(peer, mav.MAV_MISSION_NO_SPACE)
            reply.reason = f"mission of {msg.count} items refused: at most {self._max_items}"
            return reply
        if msg.count == 0:
            return self._clear(peer, running)
        self._upload = _Upload(link, peer, msg.count, {}, now + self._timeout_s, started)
        return Reply([self._request(peer, 0)])

    def on_item(self, link: int, msg: MissionItemIn, now: float) -> Reply:
        upload = self._upload
        peer = msg.src
        if msg.item is None:
            return self._ack(peer, mav.MAV_MISSION_UNSUPPORTED, msg.mission_type)
        seq = msg.item.seq
        if upload is None or (upload.link, upload.peer) != (link, peer):
            return Reply(reason=f"mission item {seq} ignored: no upload of yours in progress")
        if not seq < upload.count:
            return Reply(reason=f"mission item {seq} ignored: the upload has {upload.count}")
        if seq in upload.items:
            # A duplicate: the request it answers is already satisfied; the timeout re-asks.
            return Reply()
        upload.items[seq] = msg.item
        upload.progress_at = now
        if len(upload.items) == upload.count:
            self._upload = None
            items = [upload.items[s] for s in range(upload.count)]
            problem = check_mission(items)
            if problem is not None:
                reply = self._ack(peer, problem.error)
                reply.reason = f"mission refused: {problem.text}"
                return reply
            return self._accept(peer, items)
        upload.retries = 0
        upload.deadline = now + self._timeout_s
        return Reply([self._request(peer, upload.lowest_missing())])

    def on_refused_item(self, link: int, peer: Peer, refusal: Refusal) -> Reply:
        """An item the edge refused: it ends its sender's upload; the stored mission stays."""
        upload = self._upload
        if upload is not None and (upload.link, upload.peer) == (link, peer):
            self._upload = None
        return self._ack(peer, refusal.mission_error)

    def on_gcs_ack(self, link: int, msg: MissionAck) -> Reply:
        """A ground station's MISSION_ACK: ends a download (nothing to do) or cancels its upload."""
        upload = self._upload
        if upload is not None and (upload.link, upload.peer) == (link, msg.src):
            self._upload = None
            return Reply(reason=f"mission upload cancelled by the ground station ({msg.result})")
        return Reply()

    def next_deadline(self) -> float:
        """When `tick` next has something to do (inf when no upload is waiting)."""
        if self._notices:
            return -math.inf
        return math.inf if self._upload is None else self._upload.deadline

    def tick(self, now: float) -> list[tuple[int, Reply]]:
        """Notices for other links, and the re-request of an item whose request timed out;
        the upload is given up after the retries."""
        out, self._notices = self._notices, []
        upload = self._upload
        if upload is None or now < upload.deadline:
            return out
        if upload.retries >= self._max_retries:
            self._upload = None
            reply = self._ack(upload.peer, mav.MAV_MISSION_OPERATION_CANCELLED)
            reply.reason = f"mission upload timed out waiting for item {upload.lowest_missing()}"
            out.append((upload.link, reply))
            return out
        upload.retries += 1
        upload.deadline = now + self._timeout_s
        out.append((upload.link, Reply([self._request(upload.peer, upload.lowest_missing())])))
        return out

    # Download and clear.

    def on_request_list(self, msg: MissionRequestList, snapshot: VehicleSnapshot) -> Reply:
        peer = msg.src
        count = len(self._download(snapshot)) if msg.mission_type == MISSION_TYPE_MISSION else 0
        return Reply([mav.MAVLink_mission_count_message(peer[0], peer[1], count, msg.mission_type)])

    def on_request(self, msg: MissionRequest, snapshot: VehicleSnapshot) -> Reply:
        peer = msg.src
        if msg.mission_type != MISSION_TYPE_MISSION:
            return self._ack(peer, mav.MAV_MISSION_UNSUPPORTED, msg.mission_type)
        items = self._download(snapshot)
        if not msg.seq < len(items):
            reply = self._ack(peer, mav.MAV_MISSION_INVALID_SEQUENCE)
            reply.reason = f"mission item {msg.seq} requested: the mission has {len(items)}"
            return reply
        current = msg.seq == snapshot.mission_current
        return Reply([encode_item(items[msg.seq], peer, current)])

    def on_clear_all(self, link: int, msg: MissionClearAll, running: bool) -> Reply:
        peer = msg.src
        if msg.mission_type != MISSION_TYPE_MISSION:
            return self._ack(peer, mav.MAV_MISSION_UNSUPPORTED, msg.mission_type)
        return self._clear(peer, running, link)

    # Helpers.

    def _clear(self, peer: Peer, running: bool, link: int | None = None) -> Reply:
        if running:
            reply = self._ack(peer, mav.MAV_MISSION_DENIED)
            reply.reason = "mission clear refused: AUTO is flying it (change mode first)"
            return reply
        upload = self._upload
        if upload is not None and (upload.link, upload.peer) != (link, peer):
            self._cancel(upload, f"the mission was cleared by {_who(peer)}")
        self._upload = None
        return self._accept(peer, [])

    def _cancel(self, upload: _Upload, why: str) -> None:
        """End another sender's upload and tell it, on its own link, at the next tick."""
        reply = self._ack(upload.peer, mav.MAV_MISSION_OPERATION_CANCELLED)
        reply.reason = f"mission upload by {_who(upload.peer)} cancelled: {why}"
        self._notices.append((upload.link, reply))
        self._upload = None

    def _download(self, snapshot: VehicleSnapshot) -> list[MissionItem]:
        stored_home = self._items[0] if self._items else None
        return [home_item(snapshot, stored_home), *self._items[1:]]

    def _accept(self, peer: Peer, items: list[MissionItem]) -> Reply:
        self._on_mission(list(items))
        self._items = items
        return self._ack(peer, mav.MAV_MISSION_ACCEPTED)

    @staticmethod
    def _request(peer: Peer, seq: int) -> mav.MAVLink_mission_request_int_message:
        return mav.MAVLink_mission_request_int_message(peer[0], peer[1], seq, MISSION_TYPE_MISSION)

    @staticmethod
    def _ack(peer: Peer, result: int, mission_type: int = MISSION_TYPE_MISSION) -> Reply:
        return Reply([mav.MAVLink_mission_ack_message(peer[0], peer[1], result, mission_type)])
