"""The link: a byte pipe the MAVLink (or NMEA) layers run over, whatever carries it.

Specification, which every implementation meets and `tests/test_link_contract.py`
checks on each of them (python-can's back-to-back suite is the model):

- `await open_link(url)` (see `drivers.links.registry`) returns an open link, or
  raises `LinkError` with one line (a port in use, a device that cannot be opened
  the first time, a name that does not resolve). A link that loses its peer later
  (a TCP server gone, a USB serial adapter unplugged) does not raise: it says so
  once in `events`, keeps trying to come back with a bounded back-off, and says so
  again when it is back; `up` tells which.
- `send(data)` never blocks and never raises for the peer's sake: it returns False
  when the bytes could not be handed to the operating system (no peer yet, link
  down, the write buffer past its high-water mark) and counts them in
  `stats.dropped_tx`. What has been handed over goes out in order.
- `await recv(timeout)` returns the next chunk, or None after `timeout` seconds or
  once the link is closed. `recv_from` also says which peer it came from (a UDP
  address, a TCP client's number, 0 for a link with one peer). Chunks are whole
  datagrams on datagram links (`stream` False) and arbitrary slices of a byte
  stream on stream links (`stream` True): a stream's parser keeps the tail of a
  packet cut across two chunks, one parser per peer.
- A `recv` never returns without giving the event loop a turn, so one task reading a
  busy link cannot starve the others.
- Received chunks wait in a queue bounded in chunks and in bytes; when it is full
  the newest chunk is dropped and counted (`stats.dropped_rx`), so a flood never
  grows memory and what was accepted first is kept.
- `close()` is idempotent, wakes a pending `recv` with None and releases the
  operating system's resources; `async with` closes on the way out.
- Time: a link reads only the monotonic clock, for its own back-off and for how
  long a listening link keeps serving a silent peer.
"""

from __future__ import annotations

import abc
import asyncio
import collections
from dataclasses import dataclass, field
from types import TracebackType
from typing import Self

from drivers.links.url import ConnectionUrl, LinkError, parse_url

Peer = object  # a UDP (host, port), a TCP client's number, or 0 for a single-peer link
QUEUE_CHUNKS = 1024
QUEUE_BYTES = 1 << 20


@dataclass
class LinkStats:
    sent: int = 0  # chunks handed to the operating system
    sent_bytes: int = 0
    received: int = 0
    received_bytes: int = 0
    dropped_tx: int = 0  # not sent: no peer, link down, or back-pressure
    dropped_rx: int = 0  # received while the queue was full
    errors: int = 0  # operating-system errors (ICMP unreachable, EIO, resets)
    reconnects: int = 0
    peers_refused: int = 0  # listening links: a new peer past the bound
    last_error: str = ""
    extra: dict[str, int] = field(default_factory=dict)


class Link(abc.ABC):
    """The base of every link; subclasses implement `_open`, `_send` and `_close`."""

    stream: bool = False

    def __init__(self, url: ConnectionUrl, queue_chunks: int = QUEUE_CHUNKS) -> None:
        self.url = url
        self.stats = LinkStats()
        self.events: list[str] = []  # one line per change of state, drained by the owner
        self._queue: collections.deque[tuple[bytes, Peer]] = collections.deque()
        self._queue_chunks = queue_chunks
        self._queue_bytes = QUEUE_BYTES
        self._queued_bytes = 0
        self._waiter: asyncio.Future[tuple[bytes, Peer]] | None = None
        self._closed = False
        self._up = False

    # --- what subclasses implement ---------------------------------------------------------

    @abc.abstractmethod
    async def _open(self) -> None:
        """Acquire the resources; raise LinkError (one line) when that is impossible."""

    @abc.abstractmethod
    def _send(self, data: bytes) -> bool:
        """Hand `data` to the operating system; False when it could not be."""

    @abc.abstractmethod
    def _close(self) -> None:
        """Release the resources (called once)."""

    # --- public ------------------------------------------------------------------------------

    @classmethod
    async def open(cls, url: ConnectionUrl | str, **options: object) -> Self:
        link = cls(parse_url(url) if isinstance(url, str) else url, **options)  # type: ignore[arg-type]
        await link._open()
        return link

    @property
    def up(self) -> bool:
        """Whether the link has somewhere to send now (connected, device present)."""
        return self._up and not self._closed

    @property
    def closed(self) -> bool:
        return self._closed

    def send(self, data: bytes) -> bool:
        if self._closed:
            raise LinkError(f"{self.url}: send on a closed link")
        if not self._up or not self._send(data):
            self.stats.dropped_tx += 1
            return False
        self.stats.sent += 1
        self.stats.sent_bytes += len(data)
        return True

    async def recv(self, timeout: float | None = None) -> bytes | None:
        got = await self.recv_from(timeout)
        return None if got is None else got[0]

    async def recv_from(self, timeout: float | None = None) -> tuple[bytes, Peer] | None:
        if self._queue:
            # A backlog is handed out one loop turn at a time: a task that reads a link as
            # fast as it can must not starve the others (a ground station's heartbeat among
            # them) for as long as the backlog lasts.
            await asyncio.sleep(0)
            if self._queue:
                return self._pop()
        if self._closed:
            return None
        loop = asyncio.get_running_loop()
        waiter: asyncio.Future[tuple[bytes, Peer]] = loop.create_future()
        self._waiter = waiter
        timer = None if timeout is None else loop.call_later(timeout, _expire, waiter)
        try:
            return await waiter
        except _Expired:
            return None
        finally:
            if timer is not None:
                timer.cancel()
            if self._waiter is waiter:
                self._waiter = None

    def recv_nowait(self) -> bytes | None:
        return self._pop()[0] if self._queue else None

    def pending(self) -> bool:
        """Whether a chunk waits to be received."""
        return bool(self._queue)

    def interrupt(self) -> None:
        """Wake a pending `recv` with None now (a stop request), keeping the link open."""
        self._wake_empty()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._up = False
        self._close()
        self._wake_empty()

    def take_events(self) -> list[str]:
        events, self.events = self.events, []
        return events

    async def __aenter__(self) -> Self:
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # --- for subclasses ----------------------------------------------------------------------

    def _deliver(self, data: bytes, peer: Peer = 0) -> None:
        """A chunk arrived: to the waiting `recv`, else to the queue, else dropped."""
        self.stats.received += 1
        self.stats.received_bytes += len(data)
        waiter = self._waiter
        if waiter is not None and not waiter.done():
            self._waiter = None
            waiter.set_result((data, peer))
        elif (
            len(self._queue) < self._queue_chunks
            and self._queued_bytes + len(data) <= self._queue_bytes
        ):
            self._queue.append((data, peer))
            self._queued_bytes += len(data)
        else:
            self.stats.dropped_rx += 1

    def _pop(self) -> tuple[bytes, Peer]:
        chunk = self._queue.popleft()
        self._queued_bytes -= len(chunk[0])
        return chunk

    def _error(self, exc: BaseException | str) -> None:
        self.stats.errors += 1
        self.stats.last_error = str(exc)

    def _say(self, line: str) -> None:
        self.events.append(f"{self.url}: {line}")

    def _wake_empty(self) -> None:
        waiter, self._waiter = self._waiter, None
        if waiter is not None and not waiter.done():
            waiter.set_exception(_Expired())

    def __repr__(self) -> str:
        state = "closed" if self._closed else "up" if self._up else "down"
        return f"<{type(self).__name__} {self.url} {state}>"


class _Expired(Exception):
    """Internal: a receive that timed out or whose link closed."""


def _expire(waiter: asyncio.Future[tuple[bytes, Peer]]) -> None:
    if not waiter.done():
        waiter.set_exception(_Expired())


class Backoff:
    """Delays between attempts to reopen a link: doubling from `first_s` up to `max_s`."""

    def __init__(self, first_s: float = 0.2, max_s: float = 5.0) -> None:
        self.first_s = first_s
        self.max_s = max_s
        self._next = first_s

    def next_delay(self) -> float:
        delay = self._next
        self._next = min(self._next * 2.0, self.max_s)
        return delay

    def reset(self) -> None:
        self._next = self.first_s
