"""Connection URLs and the asyncio UDP endpoint the MAVLink links run over.

URLs follow pymavlink/MAVProxy: `udpin:HOST:PORT` listens (replies go to the
last peer heard), `udpout:HOST:PORT` sends to a fixed address (and hears only
it). `tcpin:`, `tcp:` and serial devices parse, but opening them is refused
with a one-line reason until they are implemented.
"""

from __future__ import annotations

import asyncio
import collections
import os
import select
import socket
import time
import typing
from collections.abc import Sequence
from dataclasses import dataclass
from types import TracebackType

UDP_SCHEMES = ("udpin", "udpout")
_ALL_SCHEMES = ("udpin", "udpout", "tcpin", "tcp")
MAX_DATAGRAM_BYTES = 65535


class LinkError(Exception):
    """A link that cannot be used (bad URL, unsupported kind, port not bindable); one line."""


@dataclass(frozen=True, slots=True)
class ConnectionUrl:
    scheme: str  # udpin, udpout, tcpin, tcp or serial
    host: str = ""
    port: int = 0
    device: str = ""  # serial only
    baud: int = 0  # serial only

    def __str__(self) -> str:
        if self.scheme == "serial":
            return f"{self.device}:{self.baud}"
        return f"{self.scheme}:{self.host}:{self.port}"


def parse_url(text: str, supported: tuple[str, ...] = UDP_SCHEMES) -> ConnectionUrl:
    """Parse a connection string; LinkError names the problem in one line."""
    text = text.strip()
    if text.startswith("/") or text.upper().startswith("COM"):
        device, _, baud = text.rpartition(":")
        if not device or not baud.isdigit() or int(baud) <= 0:
            raise LinkError(f"{text!r}: a serial link is DEVICE:BAUD, e.g. /dev/ttyUSB0:57600")
        url = ConnectionUrl("serial", device=device, baud=int(baud))
    else:
        scheme, sep, rest = text.partition(":")
        host, sep2, port_text = rest.rpartition(":")
        if not sep or not sep2 or scheme not in _ALL_SCHEMES:
            raise LinkError(
                f"{text!r}: expected udpin:HOST:PORT, udpout:HOST:PORT, tcpin:HOST:PORT, "
                "tcp:HOST:PORT or DEVICE:BAUD"
            )
        # Port 0 asks the OS for a free port, which only makes sense when listening.
        lowest = 0 if scheme in ("udpin", "tcpin") else 1
        if not port_text.isdigit() or not lowest <= int(port_text) < 65536:
            raise LinkError(f"{text!r}: port must be {lowest}..65535, got {port_text!r}")
        if not host:
            raise LinkError(f"{text!r}: missing host")
        url = ConnectionUrl(scheme, host=host, port=int(port_text))
    if url.scheme not in supported:
        raise LinkError(
            f"{text!r}: {url.scheme} links are not supported yet (use {' or '.join(supported)})"
        )
    return url


class UdpEndpoint(asyncio.DatagramProtocol):
    """One UDP socket: `send(bytes)`, `await recv(timeout)`, idempotent `close()`.

    Received datagrams wait in a bounded queue; when it is full the newest is
    dropped and counted, so a flood never grows memory.
    """

    def __init__(self, url: ConnectionUrl, queue_size: int = 1024) -> None:
        self.url = url
        self.peer: tuple[str, int] | None = None
        self.sent = 0
        self.received = 0
        self.dropped = 0
        self.send_errors = 0
        self.last_error = ""
        self._queue: collections.deque[bytes] = collections.deque()
        self._queue_size = queue_size
        self._waiter: asyncio.Future[bytes] | None = None
        self._transport: asyncio.DatagramTransport | None = None
        self._sock: socket.socket | None = None
        self._closed = False

    @classmethod
    async def open(cls, url: ConnectionUrl | str, queue_size: int = 1024) -> UdpEndpoint:
        if isinstance(url, str):
            url = parse_url(url)
        if url.scheme not in UDP_SCHEMES:
            raise LinkError(f"{url}: not a UDP link")
        loop = asyncio.get_running_loop()
        endpoint = cls(url, queue_size)
        try:
            if url.scheme == "udpin":
                transport, _ = await loop.create_datagram_endpoint(
                    lambda: endpoint, local_addr=(url.host, url.port)
                )
            else:
                transport, _ = await loop.create_datagram_endpoint(
                    lambda: endpoint, remote_addr=(url.host, url.port)
                )
                endpoint.peer = (url.host, url.port)
        except socket.gaierror as exc:
            raise LinkError(f"{url}: cannot resolve {url.host!r}: {exc.strerror}") from None
        except OSError as exc:
            raise LinkError(f"{url}: cannot bind or connect: {exc.strerror or exc}") from None
        # connection_made runs on the next loop turn; the endpoint is usable now.
        endpoint._transport = transport
        # `poll` reads the transport's socket through a duplicate of its descriptor,
        # because asyncio's wrapper of the socket refuses recvfrom. Both read one queue;
        # the transport shrugs off a read that `poll` left empty.
        wrapped = transport.get_extra_info("socket")
        try:
            endpoint._sock = socket.fromfd(wrapped.fileno(), wrapped.family, wrapped.type)
        except OSError as exc:
            transport.close()
            raise LinkError(f"{url}: cannot share the socket: {exc.strerror or exc}") from None
        endpoint._sock.setblocking(False)
        return endpoint

    @property
    def local_address(self) -> tuple[str, int]:
        if self._transport is None:
            raise RuntimeError("endpoint is not open")
        host, port = self._transport.get_extra_info("sockname")[:2]
        return host, port

    @property
    def closed(self) -> bool:
        return self._closed

    # asyncio.DatagramProtocol

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self._transport = typing.cast(asyncio.DatagramTransport, transport)

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.received += 1
        if self.url.scheme == "udpin":
            self.peer = addr
        waiter = self._waiter
        if waiter is not None and not waiter.done():
            self._waiter = None
            waiter.set_result(data)
        elif len(self._queue) < self._queue_size:
            self._queue.append(data)
        else:
            self.dropped += 1

    def error_received(self, exc: Exception) -> None:
        # ICMP "port unreachable" while the peer is not up yet: count it, keep going.
        self.send_errors += 1
        self.last_error = str(exc)

    def connection_lost(self, exc: Exception | None) -> None:
        self._closed = True
        if self._sock is not None:
            self._sock.close()
        self._wake_with_close()

    # public

    def send(self, data: bytes) -> bool:
        """Send one datagram; False when there is nobody to send to yet (udpin before a peer)."""
        transport = self._transport
        if transport is None or self._closed:
            raise LinkError(f"{self.url}: send on a closed link")
        if self.url.scheme == "udpin":
            if self.peer is None:
                return False
            transport.sendto(data, self.peer)
        else:
            transport.sendto(data)
        self.sent += 1
        return True

    def recv_nowait(self) -> bytes | None:
        return self._queue.popleft() if self._queue else None

    def poll(self, budget_s: float, watch: Sequence[UdpEndpoint] = ()) -> bytes | None:
        """The next datagram if one arrives within `budget_s`, waited for without sleeping.

        A lockstep peer answers in less time than the kernel takes to wake a process
        that went to sleep waiting for it (tens of microseconds, more on a virtual
        machine), so a short spin saves a wake-up on every frame. The event loop does
        not run meanwhile: callers bound the budget and yield between polls. An endpoint
        of `watch` with something to read comes first: the poll then ends with None at
        once, even with a datagram of its own waiting, so that a stream of those never
        keeps the watched endpoint's task waiting.
        """
        if watch and any_pending(watch):
            return None
        if self._queue:
            return self._queue.popleft()
        sock = self._sock
        if sock is None or self._closed:
            return None
        clock = time.perf_counter
        deadline = clock() + budget_s
        while True:
            try:
                data, addr = sock.recvfrom(MAX_DATAGRAM_BYTES)
            except (BlockingIOError, InterruptedError):
                if clock() >= deadline or (watch and any_pending(watch)):
                    return None
                continue
            except OSError as exc:
                self.error_received(exc)
                return None
            self.received += 1
            if self.url.scheme == "udpin":
                self.peer = addr
            return data

    def pending(self) -> bool:
        """Whether a datagram waits, queued or still in the socket."""
        if self._queue:
            return True
        sock = self._sock
        if sock is None or self._closed:
            return False
        return bool(select.select([sock], [], [], 0.0)[0])

    async def recv(self, timeout: float | None = None) -> bytes | None:
        """The next datagram, or None after `timeout` seconds (or once closed)."""
        if self._queue:
            return self._queue.popleft()
        if self._closed:
            return None
        loop = asyncio.get_running_loop()
        waiter: asyncio.Future[bytes] = loop.create_future()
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

    def interrupt(self) -> None:
        """Wake a pending `recv` with None now (a stop request), keeping the socket open."""
        self._wake_with_close()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._transport is not None:
            self._transport.close()
        if self._sock is not None:
            self._sock.close()
        self._wake_with_close()

    async def __aenter__(self) -> UdpEndpoint:
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def _wake_with_close(self) -> None:
        waiter, self._waiter = self._waiter, None
        if waiter is not None and not waiter.done():
            waiter.set_exception(_Expired())


class _Expired(Exception):
    """Internal: a receive that timed out or whose link closed."""


def _expire(waiter: asyncio.Future[bytes]) -> None:
    if not waiter.done():
        waiter.set_exception(_Expired())


async def open_udp(url: ConnectionUrl | str, queue_size: int = 1024) -> UdpEndpoint:
    """Open a UDP endpoint for `url` (`async with await open_udp(...) as link:`)."""
    return await UdpEndpoint.open(url, queue_size)


def any_pending(endpoints: Sequence[UdpEndpoint]) -> bool:
    return any(endpoint.pending() for endpoint in endpoints)


def spinning_pays() -> bool:
    """Whether waiting by polling can ever win: only with a core to spare for the peer."""
    # sched_getaffinity (the cores this process may use) is Linux's; elsewhere, all of them.
    usable = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    return (len(usable) if usable is not None else os.cpu_count() or 1) >= 2


async def let_the_loop_run() -> None:
    """Give the event loop the turns a datagram it reads needs to reach its task.

    In the first turn the transport reads the socket and wakes the waiting task, which
    runs in the second; a task that yields once would be resumed before it, being
    first in the queue. Three yields let every such task run before the caller goes on.
    """
    for _ in range(3):
        await asyncio.sleep(0)


class AdaptiveSpin:
    """Wait for a lockstep peer's next datagram by polling, while that keeps paying.

    Polling pays only while the answers come within `budget_s` of asking; a peer that
    runs in real time, or one that is slow for a while, would make every poll burn
    its budget first. So the spin stops after one poll comes back empty and starts
    again once an answer, waited for the ordinary way, came within the budget. A poll
    cut short by a watched endpoint (`interrupted`) is no miss.
    """

    # While answers come by polling the event loop does not run; it gets a turn this often
    # (signals, the other links), not after every answer: a turn costs a few microseconds.
    YIELD_EVERY_S = 0.001

    def __init__(self, budget_s: float) -> None:
        self.budget_s = budget_s if budget_s > 0.0 and spinning_pays() else 0.0
        self._active = self.budget_s > 0.0
        self.hits = 0
        self.misses = 0
        self.interrupted = False
        self._loop_ran = time.perf_counter()

    def loop_due(self) -> bool:
        """Whether the event loop has waited YIELD_EVERY_S since its last turn (then yield)."""
        now = time.perf_counter()
        if now - self._loop_ran < self.YIELD_EVERY_S:
            return False
        self._loop_ran = now
        return True

    def poll(self, endpoint: UdpEndpoint, watch: Sequence[UdpEndpoint] = ()) -> bytes | None:
        self.interrupted = False
        if not self._active:
            return None
        data = endpoint.poll(self.budget_s, watch)
        if data is not None:
            self.hits += 1
        elif watch and any_pending(watch):
            self.interrupted = True
        else:
            self._active = False
            self.misses += 1
        return data

    def answered_after(self, waited_s: float) -> None:
        """An answer arrived `waited_s` after asking, without the spin's help."""
        self._active = self.budget_s > 0.0 and waited_s < self.budget_s
