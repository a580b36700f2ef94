"""The ground station's side of the MAVLink mission protocol, over any link.

Upload: MISSION_COUNT -> the vehicle asks for each item (MISSION_REQUEST_INT, or a
legacy MISSION_REQUEST) -> MISSION_ITEM_INT each -> MISSION_ACK. Download:
MISSION_REQUEST_LIST -> MISSION_COUNT -> MISSION_REQUEST_INT for each item ->
MISSION_ITEM_INT -> our MISSION_ACK. Each request that gets no answer is sent again
after `retry_s`, at most `retries` times; every wait has its deadline, so an
unreachable or silent vehicle ends a transfer with `TransferError` (one line), never
a hang.

The vehicle is the first autopilot heard (a HEARTBEAT whose autopilot is not
MAV_AUTOPILOT_INVALID), or the system id asked for. Our heartbeats (a ground
station's, once a second) let a vehicle on a `udpout:` link, or one that serves only
peers it has heard, know where to answer. What comes back is outside input: every
answer is checked (its sequence number, its mission type, its numbers) before use,
and a STATUSTEXT the vehicle sends while refusing becomes part of the error.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

from autopilot.mission_items import GLOBAL_FRAMES, MissionItem
from drivers.errors import JetpilotError
from drivers.links import Link
from drivers.mavlink import Encoder, MAVLinkMessage, Parser

RETRY_S = 1.0
RETRIES = 5
HEARTBEAT_S = 1.0
REASON_WAIT_S = 0.3
MISSION = mav.MAV_MISSION_TYPE_MISSION
_DEG_E7 = 1e7
_RESULTS = {value: entry.name for value, entry in mav.enums["MAV_MISSION_RESULT"].items()}


class TransferError(JetpilotError):
    """A mission transfer that could not be done; the message is one line."""


class MissionClient:
    """One ground station talking the mission protocol to one vehicle over `link`."""

    def __init__(
        self,
        link: Link,
        *,
        sysid: int = 255,
        compid: int = mav.MAV_COMP_ID_MISSIONPLANNER,
        retry_s: float = RETRY_S,
        retries: int = RETRIES,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.link = link
        self.encoder = Encoder(sysid, compid)
        self.retry_s = retry_s
        self.retries = retries
        self.target: tuple[int, int] | None = None
        self.texts: list[str] = []  # the vehicle's STATUSTEXTs heard during the transfer
        self._clock = clock
        self._parsers: dict[Any, Parser] = {}
        self._next_heartbeat = 0.0

    # --- the vehicle ---------------------------------------------------------------------------

    async def find_vehicle(self, timeout_s: float, sysid: int | None = None) -> tuple[int, int]:
        """The (sysid, compid) of the first autopilot heard (or of `sysid`) within timeout_s."""
        deadline = self._clock() + timeout_s

        def is_vehicle(msg: MAVLinkMessage) -> bool:
            return (
                msg.get_type() == "HEARTBEAT"
                and msg.autopilot != mav.MAV_AUTOPILOT_INVALID
                and msg.type != mav.MAV_TYPE_GCS
                and (sysid is None or msg.get_srcSystem() == sysid)
            )

        heard = await self._receive_until(is_vehicle, deadline)
        if heard is None:
            who = "a vehicle" if sysid is None else f"vehicle {sysid}"
            raise TransferError(f"{self.link.url}: no heartbeat from {who} in {timeout_s:g} s")
        self.target = (heard.get_srcSystem(), heard.get_srcComponent())
        return self.target

    # --- upload --------------------------------------------------------------------------------

    async def upload(self, items: list[MissionItem]) -> None:
        """Send `items` (item 0 home); returns once the vehicle accepted them all."""
        target = self._need_target()
        count = mav.MAVLink_mission_count_message(*target, len(items), MISSION)
        sent: Any = count
        tries = 0
        done: set[int] = set()
        last: int | None = None  # the item sent last: the one a refusal is about
        while True:
            self._send(sent)
            answer = await self._receive_until(self._upload_answer, self._clock() + self.retry_s)
            if answer is None:
                tries += 1
                if tries > self.retries:
                    got = f"{len(done)} of {len(items)} items taken"
                    raise TransferError(f"upload: the vehicle stopped answering ({got})")
                continue
            tries = 0
            if answer.get_type() == "MISSION_ACK":
                if answer.type == mav.MAV_MISSION_ACCEPTED and len(done) == len(items):
                    return
                if answer.type == mav.MAV_MISSION_ACCEPTED:
                    continue  # an ACK of an earlier transfer: keep on
                await self._reason()
                about = "" if last is None else f" at item {last} ({_describe(items[last])})"
                raise TransferError(f"upload refused{about}: {self._result(answer.type)}")
            seq = int(answer.seq)
            if not 0 <= seq < len(items):
                raise TransferError(f"upload: the vehicle asked for item {seq} of {len(items)}")
            done.add(seq)
            last = seq
            sent = encode_item(items[seq], target)

    def _upload_answer(self, msg: MAVLinkMessage) -> bool:
        kind = msg.get_type()
        if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"):
            return bool(self._for_us(msg) and msg.mission_type == MISSION)
        return False

    # --- download ------------------------------------------------------------------------------

    async def download(self) -> list[MissionItem]:
        """The vehicle's mission, item 0 home."""
        target = self._need_target()
        request_list = mav.MAVLink_mission_request_list_message(*target, MISSION)
        count_msg = await self._ask(request_list, lambda m: m.get_type() == "MISSION_COUNT",
                                    "the mission's size")  # fmt: skip
        count = int(count_msg.count)
        items: list[MissionItem] = []
        for seq in range(count):

            def is_item(msg: MAVLinkMessage, seq: int = seq) -> bool:
                return msg.get_type() == "MISSION_ITEM_INT" and msg.seq == seq

            request = mav.MAVLink_mission_request_int_message(*target, seq, MISSION)
            items.append(decode_item(await self._ask(request, is_item, f"item {seq}")))
        self._send(mav.MAVLink_mission_ack_message(*target, mav.MAV_MISSION_ACCEPTED, MISSION))
        if not items:
            raise TransferError("download: the vehicle has no mission, not even home")
        return items

    async def _ask(
        self, request: Any, answers: Callable[[MAVLinkMessage], bool], what: str
    ) -> MAVLinkMessage:
        for _ in range(self.retries + 1):
            self._send(request)

            def matches(msg: MAVLinkMessage) -> bool:
                refused = (msg.get_type() == "MISSION_ACK" and self._for_us(msg)
                           and msg.mission_type == MISSION
                           and msg.type != mav.MAV_MISSION_ACCEPTED)  # fmt: skip
                if refused:
                    raise TransferError(f"download refused: {self._result(msg.type)}")
                return bool(self._for_us(msg) and getattr(msg, "mission_type", MISSION) == MISSION
                            and answers(msg))  # fmt: skip

            answer = await self._receive_until(matches, self._clock() + self.retry_s)
            if answer is not None:
                return answer
        raise TransferError(f"download: no answer for {what} after {self.retries + 1} requests")

    # --- receiving and sending -----------------------------------------------------------------

    def _need_target(self) -> tuple[int, int]:
        if self.target is None:
            raise RuntimeError("find_vehicle first")
        return self.target

    def _for_us(self, msg: MAVLinkMessage) -> bool:
        """From the vehicle and to us (or to everyone)."""
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if self.target is not None and src != self.target:
            return False
        ours = (self.encoder.sysid, self.encoder.compid)
        return getattr(msg, "target_system", 0) in (0, ours[0]) and getattr(
            msg, "target_component", 0
        ) in (0, ours[1])

    async def _reason(self) -> None:
        """A refusal's STATUSTEXT, if it follows the ACK in a datagram of its own."""
        if not self.texts:
            await self._receive_until(lambda m: m.get_type() == "STATUSTEXT",
                                      self._clock() + REASON_WAIT_S)  # fmt: skip

    def _result(self, result: int) -> str:
        name = _RESULTS.get(result, f"result {result}")
        said = f": {self.texts[-1]}" if self.texts else ""
        return f"{name}{said}"

    def _send(self, msg: Any) -> None:
        self.link.send(self.encoder.encode(msg))

    def _beat(self) -> None:
        now = self._clock()
        if now >= self._next_heartbeat:
            self._next_heartbeat = now + HEARTBEAT_S
            self._send(mav.MAVLink_heartbeat_message(
                mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE, 3
            ))  # fmt: skip

    async def _receive_until(
        self, done: Callable[[MAVLinkMessage], bool], deadline: float
    ) -> MAVLinkMessage | None:
        """Messages until one satisfies `done`, or None at `deadline`; heartbeats go out."""
        while True:
            self._beat()
            left = min(deadline, self._next_heartbeat) - self._clock()
            if self._clock() >= deadline:
                return None
            got = await self.link.recv_from(max(0.0, left))
            if got is None:
                if self.link.closed:
                    raise TransferError(f"{self.link.url}: the link closed")
                continue
            data, peer = got
            parser = self._parsers.get(peer)
            if parser is None:
                parser = self._parsers[peer] = Parser(stream=self.link.stream)
            found = None
            for msg in parser.feed(data):  # all of the chunk: a refusal's reason follows it
                if msg.get_type() == "STATUSTEXT" and self._for_us_or_any(msg):
                    self.texts.append(str(msg.text))
                if found is None and done(msg):
                    found = msg
            if found is not None:
                return found

    def _for_us_or_any(self, msg: MAVLinkMessage) -> bool:
        return self.target is None or (msg.get_srcSystem(), msg.get_srcComponent()) == self.target


def _describe(item: MissionItem) -> str:
    name = mav.enums["MAV_CMD"].get(item.command)
    return f"{name.name if name is not None else 'command'} {item.command}, frame {item.frame}"


def encode_item(item: MissionItem, target: tuple[int, int]) -> Any:
    """MISSION_ITEM_INT: a global frame's position in 1e-7 degree, other frames' x/y as is."""
    scale = _DEG_E7 if item.frame in GLOBAL_FRAMES else 1.0
    return mav.MAVLink_mission_item_int_message(
        *target, item.seq, item.frame, item.command, 0, int(item.autocontinue),
        item.param1, item.param2, item.param3, item.param4,
        round(item.lat_deg * scale), round(item.lon_deg * scale), item.alt_m, MISSION,
    )  # fmt: skip


def decode_item(msg: Any) -> MissionItem:
    """A downloaded MISSION_ITEM_INT, checked: the numbers a file can hold."""
    values = (msg.param1, msg.param2, msg.param3, msg.param4, msg.z)
    if any(math.isinf(v) for v in values):
        raise TransferError(f"download: item {msg.seq} has an infinite parameter")
    if msg.autocontinue not in (0, 1):
        raise TransferError(f"download: item {msg.seq}: autocontinue {msg.autocontinue}")
    divisor = _DEG_E7 if msg.frame in GLOBAL_FRAMES else 1.0
    return MissionItem(
        int(msg.seq), int(msg.command), int(msg.frame), msg.param1, msg.param2, msg.param3,
        msg.param4, msg.x / divisor, msg.y / divisor, msg.z, bool(msg.autocontinue),
    )  # fmt: skip


async def with_deadline(coroutine: Any, timeout_s: float, what: str) -> Any:
    """`coroutine`, or TransferError when it is not done within `timeout_s` (a last bound)."""
    try:
        return await asyncio.wait_for(coroutine, timeout_s)
    except TimeoutError:
        raise TransferError(f"{what}: not done in {timeout_s:g} s") from None
