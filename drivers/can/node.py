"""A DroneCAN node on a `CanBus`: our node id, NodeStatus, GetNodeInfo, and subscriptions.

Every transfer is made and read by the dronecan package: its DSDL types encode
and decode the payloads, its `Transfer` splits them into frames (tail byte,
toggle bit, transfer id, the CRC of a multi-frame transfer) and puts frames back
together (`TransferManager`). What this module adds is what a node on a hostile
bus needs and the package's own `Node` does not do:

- Only what we subscribed to is reassembled. The reader thread keeps a frame if
  it is a message of a subscribed type, a service frame addressed to us, or a
  frame that claims our node id; everything else (a flood, unknown data type
  ids) is dropped by an integer test before any decoding.
- A transfer that does not decode (a bad CRC, a toggle out of order, a payload
  too short, an unknown type) is counted by kind and said once; it never raises
  out of the node. Partial transfers (a multi-frame transfer cut short) are
  forgotten after `PARTIAL_TIMEOUT_S`, and at most `PARTIAL_MAX` are kept.
- A frame with our node id as its source that is not our own echo means a second
  node uses our id: said once, counted, and NodeStatus turns to ERROR.
- NodeStatus at `status_period_s` (1 Hz), drift-free, with a health that is the
  worst of the conditions the owners set (`set_condition`) and a mode the owner
  sets (INITIALIZATION until it says OPERATIONAL).

Threads: frames arrive on the bus's reader thread; they are decoded and handed
to the handlers on the event loop's thread (or on whoever calls
`process_pending`), so handlers never race the rest of the process.
"""

from __future__ import annotations

import asyncio
import contextlib
import hashlib
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import dronecan
from dronecan import transport

from drivers.can.bus import BusView, CanBus
from drivers.sources import SourceReport

NodeStatus = dronecan.uavcan.protocol.NodeStatus
GetNodeInfo = dronecan.uavcan.protocol.GetNodeInfo
HEALTH_OK, HEALTH_WARNING, HEALTH_ERROR, HEALTH_CRITICAL = 0, 1, 2, 3
MODE_OPERATIONAL, MODE_INITIALIZATION, MODE_MAINTENANCE = 0, 1, 2
HEALTH_NAMES = {0: "OK", 1: "WARNING", 2: "ERROR", 3: "CRITICAL"}
MODE_NAMES = {0: "OPERATIONAL", 1: "INITIALIZATION", 2: "MAINTENANCE", 3: "SOFTWARE_UPDATE",
              7: "OFFLINE"}  # fmt: skip
PRIORITY_HIGH = 8  # actuator commands: a lower number wins arbitration on a real bus
PRIORITY_STATUS = 20  # the dronecan package's default
PRIORITY_LOWEST = 31
PARTIAL_TIMEOUT_S = 1.0
PARTIAL_MAX = 256
SERVICE_TIMEOUT_S = 1.0
_DECODE_ERRORS = (transport.TransferError, ValueError, IndexError, KeyError, TypeError,
                  struct.error, OverflowError, AttributeError)  # fmt: skip

Handler = Callable[[Any, int, float], None]  # (payload, source node id, monotonic arrival)


@dataclass(frozen=True, slots=True)
class NodeIdentity:
    node_id: int  # 1..127
    name: str  # reverse-domain, as GetNodeInfo carries it: "org.jetpilot.autopilot"
    software_major: int = 0
    software_minor: int = 1

    def __post_init__(self) -> None:
        if not 1 <= self.node_id <= 127:
            raise ValueError(f"node id must be 1..127, got {self.node_id}")
        if not 0 < len(self.name.encode()) <= 80:
            raise ValueError(f"node name must be 1..80 bytes, got {self.name!r}")

    def unique_id(self) -> bytes:
        """16 bytes that stay the same across restarts of the same node (name and id)."""
        return hashlib.sha256(f"{self.name}/{self.node_id}".encode()).digest()[:16]


def message_dtid(can_id: int) -> int:
    return (can_id >> 8) & 0xFFFF


def source_node(can_id: int) -> int:
    return can_id & 0x7F


def is_service(can_id: int) -> bool:
    return bool(can_id & 0x80)


def service_dest(can_id: int) -> int:
    return (can_id >> 8) & 0x7F


def service_dtid(can_id: int) -> int:
    return (can_id >> 16) & 0xFF


class CanNode:
    """One node id on the bus; see the module doc."""

    def __init__(
        self,
        bus: CanBus | BusView,
        identity: NodeIdentity,
        *,
        status_period_s: float = 1.0,
        listen_all: bool = False,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        """`listen_all` keeps every message frame (the monitor); a node that only
        commands and reads status keeps what it subscribed to."""
        self.bus = bus
        self.identity = identity
        self.node_id = identity.node_id
        self.status_period_s = status_period_s
        self.report = SourceReport()
        self.mode = MODE_INITIALIZATION
        self.vendor_status = 0
        self.conditions: dict[str, int] = {}  # reason -> health while it holds
        self.transfers_in = 0
        self.transfers_out = 0
        self._clock = clock
        self._started = clock()
        self._listen_all = listen_all
        self._handlers: dict[tuple[int, bool], list[Handler]] = {}
        self._message_dtids: set[int] = set()
        self._manager = transport.TransferManager()
        self._partial_started: dict[Any, float] = {}
        self._next_tid: dict[Any, int] = {}
        self._pending: dict[tuple[int, int, int], asyncio.Future[Any]] = {}
        self._loop: asyncio.AbstractEventLoop | None = None
        self._wake_scheduled = False
        self._closed = False
        self.on_conflict: Callable[[int], None] | None = None
        # Every transfer decoded, whatever its type (the monitor counts rates with it).
        self.on_transfer: Callable[[transport.Transfer, float], None] | None = None
        self.subscribe_service(GetNodeInfo, self._answer_node_info)
        bus.wanted = self._wanted

    # --- health ----------------------------------------------------------------------------

    @property
    def health(self) -> int:
        return max(self.conditions.values(), default=HEALTH_OK)

    def set_condition(self, reason: str, health: int, active: bool) -> None:
        """Hold `health` while `reason` is active; NodeStatus carries the worst held."""
        if active:
            self.conditions[reason] = health
        else:
            self.conditions.pop(reason, None)

    def uptime_s(self) -> int:
        return int(self._clock() - self._started)

    # --- subscriptions ---------------------------------------------------------------------

    def subscribe(self, data_type: Any, handler: Handler) -> None:
        """Call `handler(payload, source_node_id, arrival)` for each message of `data_type`."""
        self._message_dtids.add(data_type.default_dtid)
        self._handlers.setdefault((data_type.default_dtid, False), []).append(handler)

    def subscribe_service(self, data_type: Any, handler: Callable[[Any, int], Any]) -> None:
        """Answer requests of `data_type` addressed to us with `handler(request, source)`."""

        def respond(payload: Any, source: int, _arrival: float) -> None:
            response = handler(payload, source)
            if response is not None:
                self._respond(response, source, self._current_tid, self._current_priority)

        self._handlers.setdefault((data_type.default_dtid, True), []).append(respond)

    def _wanted(self, can_id: int) -> bool:
        """The reader thread's filter: a few integer operations per frame."""
        if can_id & 0x80:
            return (can_id >> 8) & 0x7F == self.node_id
        source = can_id & 0x7F
        if source == self.node_id:
            return True
        if source == 0:
            return False  # anonymous frames (dynamic id allocation): not ours to read
        return self._listen_all or ((can_id >> 8) & 0xFFFF) in self._message_dtids

    # --- reading ---------------------------------------------------------------------------

    def attach(self, loop: asyncio.AbstractEventLoop) -> None:
        """Process frames on `loop` as they arrive (woken once per burst)."""
        self._loop = loop
        self.bus.on_frames = self._wake

    def _wake(self) -> None:
        loop = self._loop
        if loop is None or self._wake_scheduled or self._closed:
            return
        self._wake_scheduled = True
        with contextlib.suppress(RuntimeError):  # the loop closed under us: shutting down
            loop.call_soon_threadsafe(self._woken)

    def _woken(self) -> None:
        self._wake_scheduled = False
        self.process_pending()

    def process_pending(self) -> int:
        """Decode and dispatch every frame read so far; the number of transfers completed."""
        done = 0
        for can_id, data, arrival in self.bus.take_frames():
            if self._closed:
                break
            if can_id & 0x7F == self.node_id and not can_id & 0x80:
                if self.bus.is_echo(can_id, data):
                    continue
                self._conflict(can_id)
                continue
            if can_id & 0x80 and can_id & 0x7F == self.node_id:
                if not self.bus.is_echo(can_id, data):
                    self._conflict(can_id)
                continue
            done += self._frame(can_id, data, arrival)
        return done

    def _frame(self, can_id: int, data: bytes, arrival: float) -> int:
        frame = transport.Frame(can_id, data, ts_monotonic=arrival)
        if not data:
            self.report.refuse("can_empty_frame", f"can: empty frame from node {can_id & 0x7F}")
            return 0
        key = frame.transfer_key
        if frame.start_of_transfer and not frame.end_of_transfer:
            self._partial_started[key] = arrival
            if len(self._partial_started) > PARTIAL_MAX:
                self._forget_partials(arrival, keep_newest=PARTIAL_MAX // 2)
        frames = self._manager.receive_frame(frame)
        if not frames:
            return 0
        self._partial_started.pop(key, None)
        received = transport.Transfer()
        try:
            received.from_frames(frames)
        except _DECODE_ERRORS as exc:
            kind = _error_kind(exc)
            self.report.refuse(kind, f"can: transfer from node {can_id & 0x7F} dropped: {exc}")
            return 0
        self.transfers_in += 1
        if self.on_transfer is not None:
            self.on_transfer(received, arrival)
        service = received.service_not_message
        if service and not received.request_not_response:
            self._on_response(received)
            return 1
        handlers = self._handlers.get((received.data_type_id, service))
        if not handlers:
            return 1
        self._current_tid = received.transfer_id
        self._current_priority = received.transfer_priority
        for handler in handlers:
            handler(received.payload, received.source_node_id, arrival)
        return 1

    def _forget_partials(self, now: float, keep_newest: int | None = None) -> None:
        """Drop partial transfers older than PARTIAL_TIMEOUT_S (or all but the newest)."""
        started = self._partial_started
        if keep_newest is not None:
            old = sorted(started, key=started.__getitem__)[: max(0, len(started) - keep_newest)]
        else:
            old = [key for key, t in started.items() if now - t > PARTIAL_TIMEOUT_S]
        active, stamps = self._manager.active_transfers, self._manager.active_transfer_timestamps
        for key in old:
            del started[key]
            active.pop(key, None)
            stamps.pop(key, None)
        if old:
            self.report.count("can_partial_dropped", len(old))
            self.report.say_once(
                "can_partial_dropped", "can: multi-frame transfer(s) cut short, dropped"
            )
        # What the manager keeps without a start we saw (never, but be sure it is bounded).
        for key in [k for k in active if k not in started]:
            active.pop(key, None)
            stamps.pop(key, None)

    def _conflict(self, can_id: int) -> None:
        self.report.count("can_node_id_conflict")
        self.set_condition("node id conflict", HEALTH_ERROR, True)
        self.report.say_once(
            "can_node_id_conflict",
            f"can: another node on {self.bus.config} uses our node id {self.node_id} "
            f"(frame 0x{can_id:08x}); give one of them another id",
        )
        if self.on_conflict is not None:
            self.on_conflict(can_id)

    # --- sending ---------------------------------------------------------------------------

    def broadcast(self, payload: Any, priority: int = PRIORITY_STATUS) -> bool:
        """Send a message; False when the bus did not take every frame of it."""
        data_type = transport.get_dronecan_data_type(payload)
        tid = self._take_tid(data_type.default_dtid)
        made = transport.Transfer(
            payload=payload,
            source_node_id=self.node_id,
            transfer_id=tid,
            transfer_priority=priority,
        )
        return self._send(made)

    def request(
        self, payload: Any, dest: int, priority: int = PRIORITY_STATUS
    ) -> asyncio.Future[Any]:
        """Send a service request; the future gets the response payload, or None after 1 s."""
        loop = asyncio.get_running_loop()
        data_type = transport.get_dronecan_data_type(payload)
        tid = self._take_tid((data_type.default_dtid, dest))
        made = transport.Transfer(
            payload=payload,
            source_node_id=self.node_id,
            dest_node_id=dest,
            transfer_id=tid,
            transfer_priority=priority,
            service_not_message=True,
            request_not_response=True,
        )
        future: asyncio.Future[Any] = loop.create_future()
        key = (data_type.default_dtid, dest, tid)
        self._pending[key] = future
        loop.call_later(SERVICE_TIMEOUT_S, self._timeout, key, future)
        self._send(made)
        return future

    def _timeout(self, key: tuple[int, int, int], future: asyncio.Future[Any]) -> None:
        if self._pending.get(key) is future:
            del self._pending[key]
        if not future.done():
            future.set_result(None)

    def _on_response(self, received: transport.Transfer) -> None:
        key = (received.data_type_id, received.source_node_id, received.transfer_id)
        future = self._pending.pop(key, None)
        if future is not None and not future.done():
            future.set_result(received.payload)

    def _respond(self, payload: Any, dest: int, tid: int, priority: int) -> None:
        made = transport.Transfer(
            payload=payload,
            source_node_id=self.node_id,
            dest_node_id=dest,
            transfer_id=tid,
            transfer_priority=priority,
            service_not_message=True,
            request_not_response=False,
        )
        self._send(made)

    def _send(self, made: transport.Transfer) -> bool:
        ok = True
        send = self.bus.send
        for frame in made.to_frames():
            ok = send(frame.message_id, bytes(frame.bytes)) and ok
        if ok:
            self.transfers_out += 1
        return ok

    def _take_tid(self, key: Any) -> int:
        tid = self._next_tid.get(key, 0)
        self._next_tid[key] = (tid + 1) & 0x1F
        return tid

    # --- NodeStatus and GetNodeInfo ----------------------------------------------------------

    def status(self) -> Any:
        return NodeStatus(
            uptime_sec=self.uptime_s(),
            health=self.health,
            mode=self.mode,
            sub_mode=0,
            vendor_specific_status_code=self.vendor_status & 0xFFFF,
        )

    def publish_status(self) -> bool:
        return self.broadcast(self.status(), PRIORITY_STATUS)

    def _answer_node_info(self, _request: Any, _source: int) -> Any:
        info = GetNodeInfo.Response()
        info.status = self.status()
        info.software_version.major = self.identity.software_major
        info.software_version.minor = self.identity.software_minor
        info.hardware_version.unique_id = list(self.identity.unique_id())
        info.name = self.identity.name
        return info

    def housekeeping(self, now: float | None = None) -> None:
        """Forget stale partial transfers; `run` calls this with each NodeStatus."""
        self._forget_partials(self._clock() if now is None else now)

    async def run(self) -> None:
        """NodeStatus every `status_period_s`, drift-free, until `close()`."""
        self.attach(asyncio.get_running_loop())
        period = self.status_period_s
        deadline = self._clock()
        while not self._closed:
            self.process_pending()
            self.publish_status()
            self.housekeeping()
            deadline += period
            await asyncio.sleep(max(0.0, deadline - self._clock()))
            if self._clock() - deadline > period:
                deadline = self._clock()  # overslept (a paused process): no burst after

    def take_events(self) -> list[str]:
        return self.bus.take_events() + self.report.take_events()

    def close(self) -> None:
        """Idempotent; closes the bus (the node owns it)."""
        if self._closed:
            return
        self._closed = True
        for future in self._pending.values():
            if not future.done():
                future.set_result(None)
        self._pending.clear()
        self.bus.close()

    _current_tid = 0
    _current_priority = PRIORITY_STATUS


def _error_kind(exc: Exception) -> str:
    text = str(exc)
    if "CRC" in text:
        return "can_bad_crc"
    if "Unrecognised" in text:
        return "can_unknown_type"
    if "Toggle" in text or "Start of" in text or "End of" in text or "Transfer ID" in text:
        return "can_bad_framing"
    return "can_bad_payload"
