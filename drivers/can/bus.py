"""A python-can bus, opened by interface and channel, read on a thread, kept alive.

Every interface python-can has (socketcan, slcan, pcan, gs_usb, udp_multicast,
virtual, ...) opens unchanged with `CanBus.open(BusConfig(...))`. Frames go out
through python-can's own `send`; nothing calls `flush_tx_buffer`, which the
udp_multicast and virtual buses do not implement (the dronecan package's own
python-can driver calls it after every frame, so it cannot run on them).

Reading. One thread blocks in `recv` and keeps only the frames the owner wants
(`wanted(can_id)`, a few integer operations), in arrival order, in a bounded
deque; the owner is woken once per burst (`on_frames`), not once per frame. A
flood of traffic the owner does not care about therefore costs the reader a
filter per frame and never the owner's event loop.

Failures. Opening fails with one line (`CanError`). A bus that fails later (an
adapter unplugged, an interface taken down, a bus-off reported by the
controller) is said once in `events`, closed, and reopened every `reconnect_s`
until it works; that is said too. `send` never raises: it returns False and
counts the frame when the bus is down or its transmit queue is full, so a
sender can never go faster than the bus takes frames.

Our own frames come back on udp_multicast (the multicast loop), on no other
interface: `is_echo` tells a received frame we sent ourselves from one that
another node sent with our identity.
"""

from __future__ import annotations

import collections
import contextlib
import errno
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import can

from drivers.links.url import LinkError

RECV_POLL_S = 0.05  # how often the reader looks at `closed` while the bus is quiet
RECONNECT_S = 1.0
QUEUE_FRAMES = 4096  # frames kept for the owner; past it the newest are dropped and counted
ECHOING_INTERFACES = ("udp_multicast",)  # the multicast loop hands our frames back to us
ECHO_WINDOW_S = 2.0  # a frame we sent is expected back within this long, or forgotten
ECHO_SWEEP_EVERY = 1024  # sends between sweeps of the forgotten ones
CAN_ERR_BUSOFF = 0x40  # error-frame class bit (linux/can/error.h)
UDP_MULTICAST_PORT = 43113  # python-can's default


class CanError(LinkError):
    """A CAN bus that cannot be used (unknown interface, missing channel); one line."""


@dataclass(frozen=True, slots=True)
class BusConfig:
    interface: str  # a python-can interface name: socketcan, slcan, pcan, udp_multicast, ...
    channel: str  # as that interface spells it: can0, /dev/ttyACM0@115200, PCAN_USBBUS1, ...
    bitrate: int | None = None  # None: the interface's own (virtual and udp_multicast have none)

    def __post_init__(self) -> None:
        if self.interface not in can.interfaces.VALID_INTERFACES:
            known = ", ".join(sorted(can.interfaces.VALID_INTERFACES))
            raise CanError(f"unknown CAN interface {self.interface!r} (python-can has: {known})")
        if not self.channel:
            raise CanError(f"CAN interface {self.interface}: a channel is needed")
        if self.bitrate is not None and not 10_000 <= self.bitrate <= 8_000_000:
            raise CanError(f"CAN bitrate {self.bitrate}: must be 10000..8000000 bit/s")

    def __str__(self) -> str:
        return f"{self.interface}:{self.channel}"

    def bus_kwargs(self) -> dict[str, object]:
        """python-can's arguments. udp_multicast takes an optional port after the group
        (`239.74.163.2:43200`, `[ff15::1]:43200`), so test runs on one machine stay apart."""
        kwargs: dict[str, object] = {"interface": self.interface, "channel": self.channel}
        if self.interface == "udp_multicast":
            group, port = split_group_port(self.channel)
            kwargs["channel"], kwargs["port"] = group, port
        elif self.bitrate is not None and self.interface != "virtual":
            kwargs["bitrate"] = self.bitrate
        return kwargs


def split_group_port(channel: str) -> tuple[str, int]:
    """`GROUP`, `GROUP:PORT` or `[V6GROUP]:PORT` to (group, port)."""
    if channel.startswith("["):
        group, _, rest = channel[1:].partition("]")
        port_text = rest.removeprefix(":")
    elif channel.count(":") == 1:
        group, _, port_text = channel.partition(":")
    else:
        group, port_text = channel, ""
    if not port_text:
        return group, UDP_MULTICAST_PORT
    if not port_text.isdigit() or not 0 < int(port_text) < 65536:
        raise CanError(f"udp_multicast channel {channel!r}: the port must be 1..65535")
    return group, int(port_text)


@dataclass
class BusStats:
    sent: int = 0
    received: int = 0  # every frame read off the bus
    kept: int = 0  # frames the owner wanted
    dropped_tx: int = 0  # not sent: bus down or its transmit queue full
    dropped_rx: int = 0  # wanted, but the owner's queue was full
    errors: int = 0
    reconnects: int = 0
    last_error: str = ""
    extra: dict[str, int] = field(default_factory=dict)


def _open_python_can(config: BusConfig) -> can.BusABC:
    try:
        return can.Bus(**config.bus_kwargs())  # type: ignore[arg-type]
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        reason = str(exc).strip() or type(exc).__name__
        raise CanError(f"cannot open CAN bus {config}: {reason}") from None


class CanBus:
    """One open bus: `send` from the owner's thread, frames read on a thread of its own."""

    def __init__(self, config: BusConfig, bus: can.BusABC) -> None:
        self.config = config
        self.stats = BusStats()
        self.events: list[str] = []
        self.wanted: Callable[[int], bool] = lambda can_id: True
        self.on_frames: Callable[[], None] | None = None  # called from the reader thread
        self.frames: collections.deque[tuple[int, bytes, float]] = collections.deque()
        self._bus: can.BusABC | None = bus
        self._lock = threading.Lock()
        self._closed = False
        self._up = True
        self._echoes = config.interface in ECHOING_INTERFACES
        self._sent_times: dict[tuple[int, bytes], collections.deque[float]] = {}
        self._sends_since_sweep = 0
        self._thread = threading.Thread(target=self._read, name=f"can-{config}", daemon=True)
        self._thread.start()

    @classmethod
    def open(cls, config: BusConfig) -> CanBus:
        """Open the bus now, or raise `CanError` with one line."""
        return cls(config, _open_python_can(config))

    @property
    def up(self) -> bool:
        return self._up and not self._closed

    # --- sending ---------------------------------------------------------------------------

    def send(self, can_id: int, data: bytes) -> bool:
        """Hand one extended frame to the bus; False (counted) when it cannot take it."""
        bus = self._bus
        if bus is None or self._closed:
            self.stats.dropped_tx += 1
            return False
        message = can.Message(arbitration_id=can_id, data=data, is_extended_id=True)
        try:
            bus.send(message, timeout=0.0)
        except can.CanOperationError as exc:
            self.stats.dropped_tx += 1
            if _is_queue_full(exc):
                self.stats.extra["tx_queue_full"] = self.stats.extra.get("tx_queue_full", 0) + 1
                return False
            self._failed(f"send failed: {exc}")
            return False
        except (OSError, ValueError) as exc:
            self.stats.dropped_tx += 1
            if isinstance(exc, OSError) and exc.errno == errno.ENOBUFS:
                return False
            self._failed(f"send failed: {exc}")
            return False
        self.stats.sent += 1
        self._remember(can_id, bytes(data))
        return True

    def _remember(self, can_id: int, data: bytes) -> None:
        if not self._echoes:
            return
        now = time.monotonic()
        with self._lock:
            self._sent_times.setdefault((can_id, data), collections.deque()).append(now)
            self._sends_since_sweep += 1
            if self._sends_since_sweep >= ECHO_SWEEP_EVERY:
                self._sends_since_sweep = 0
                old = now - ECHO_WINDOW_S
                for key in list(self._sent_times):
                    times = self._sent_times[key]
                    while times and times[0] < old:
                        times.popleft()
                    if not times:
                        del self._sent_times[key]

    def is_echo(self, can_id: int, data: bytes) -> bool:
        """Whether a received frame is one we sent (udp_multicast loops our frames back).

        Echoes come back in the order the frames went out, so each takes the oldest
        send of the same frame within ECHO_WINDOW_S."""
        if not self._echoes:
            return False
        old = time.monotonic() - ECHO_WINDOW_S
        with self._lock:
            times = self._sent_times.get((can_id, data))
            while times and times[0] < old:
                times.popleft()
            if not times:
                return False
            times.popleft()
            return True

    # --- reading ---------------------------------------------------------------------------

    def take_frames(self) -> list[tuple[int, bytes, float]]:
        """The frames kept since the last call: (can_id, data, monotonic arrival time)."""
        frames = self.frames
        out = []
        while frames:
            out.append(frames.popleft())
        return out

    def _read(self) -> None:
        stats, frames = self.stats, self.frames
        while not self._closed:
            bus = self._bus
            if bus is None:
                self._reopen_later()
                continue
            try:
                message = bus.recv(RECV_POLL_S)
            except (can.CanError, OSError, ValueError) as exc:
                if not self._closed:
                    self._failed(f"receive failed: {exc}")
                continue
            if message is None:
                continue
            stats.received += 1
            if message.is_error_frame:
                if message.arbitration_id & CAN_ERR_BUSOFF:
                    self._failed("the controller reports bus-off")
                continue
            if not message.is_extended_id or message.is_remote_frame or message.is_fd:
                continue  # DroneCAN is classic CAN with 29-bit identifiers
            can_id = message.arbitration_id
            if not self.wanted(can_id):
                continue
            if len(frames) >= QUEUE_FRAMES:
                stats.dropped_rx += 1
                continue
            stats.kept += 1
            was_empty = not frames
            frames.append((can_id, bytes(message.data), time.monotonic()))
            on_frames = self.on_frames
            if was_empty and on_frames is not None:
                on_frames()

    def _failed(self, reason: str) -> None:
        with self._lock:
            bus, self._bus = self._bus, None
            if bus is None:
                return
            self.stats.errors += 1
            self.stats.last_error = reason
            if self._up:
                self._up = False
                self.events.append(
                    f"can {self.config}: {reason}; reopening it every {RECONNECT_S:g} s"
                )
        _shutdown(bus)

    def _reopen_later(self) -> None:
        deadline = time.monotonic() + RECONNECT_S
        while not self._closed and time.monotonic() < deadline:
            time.sleep(RECV_POLL_S)
        if self._closed:
            return
        try:
            bus = _open_python_can(self.config)
        except CanError:
            return
        with self._lock:
            if self._closed:
                _shutdown(bus)
                return
            self._bus = bus
            self._up = True
            self.stats.reconnects += 1
            self.events.append(f"can {self.config}: bus back")

    def take_events(self) -> list[str]:
        with self._lock:
            events, self.events = self.events, []
        return events

    # --- lifecycle -------------------------------------------------------------------------

    def close(self) -> None:
        """Idempotent; waits for the reader to stop, then shuts the python-can bus down."""
        if self._closed:
            return
        self._closed = True
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        with self._lock:
            bus, self._bus = self._bus, None
        if bus is not None:
            _shutdown(bus)

    def __enter__(self) -> CanBus:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def _is_queue_full(exc: can.CanOperationError) -> bool:
    code = getattr(exc, "error_code", None)
    cause = exc.__cause__
    return code == errno.ENOBUFS or (isinstance(cause, OSError) and cause.errno == errno.ENOBUFS)


def _shutdown(bus: can.BusABC) -> None:
    with contextlib.suppress(can.CanError, OSError):
        bus.shutdown()


class BusView:
    """One node's share of a `CanBus` several nodes in one process sit on (one socket, one
    reader thread): frames go to every view that wants them; sends and echoes are the bus's.
    """

    def __init__(self, hub: BusHub) -> None:
        self.hub = hub
        self.config = hub.bus.config
        self.stats = hub.bus.stats
        self.wanted: Callable[[int], bool] = lambda can_id: True
        self.on_frames: Callable[[], None] | None = None
        self.frames: collections.deque[tuple[int, bytes, float]] = collections.deque()

    @property
    def up(self) -> bool:
        return self.hub.bus.up

    def send(self, can_id: int, data: bytes) -> bool:
        return self.hub.bus.send(can_id, data)

    def is_echo(self, can_id: int, data: bytes) -> bool:
        return self.hub.bus.is_echo(can_id, data)

    def take_frames(self) -> list[tuple[int, bytes, float]]:
        self.hub.spread()
        frames = self.frames
        out = []
        while frames:
            out.append(frames.popleft())
        return out

    def take_events(self) -> list[str]:
        return self.hub.take_events(self)

    def close(self) -> None:
        self.hub.release(self)


class BusHub:
    """Shares one `CanBus` among `BusView`s; the bus closes with the last view."""

    def __init__(self, bus: CanBus) -> None:
        self.bus = bus
        self.views: list[BusView] = []
        self._events_to: BusView | None = None
        bus.wanted = self._wanted
        bus.on_frames = self._on_frames

    def view(self) -> BusView:
        view = BusView(self)
        self.views.append(view)
        if self._events_to is None:
            self._events_to = view  # the bus's own events are said once, by the first view
        return view

    def _wanted(self, can_id: int) -> bool:
        return any(view.wanted(can_id) for view in self.views)

    def _on_frames(self) -> None:
        for view in self.views:
            if view.on_frames is not None:
                view.on_frames()

    def spread(self) -> None:
        for can_id, data, arrival in self.bus.take_frames():
            for view in self.views:
                if view.wanted(can_id):
                    view.frames.append((can_id, data, arrival))

    def take_events(self, view: BusView) -> list[str]:
        return self.bus.take_events() if view is self._events_to else []

    def release(self, view: BusView) -> None:
        if view in self.views:
            self.views.remove(view)
        if not self.views:
            self.bus.close()
