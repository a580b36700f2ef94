"""UDP links: `udpout:HOST:PORT` sends to one address, `udpin:HOST:PORT` listens.

A listening link serves every peer heard in the last `peer_timeout_s` seconds, up
to `max_peers`: each gets everything sent, so no peer can take another's
telemetry by speaking last (pymavlink's udpin answers only the last one heard).
A new peer past the bound is not served until a slot goes silent; it is counted
and said once, and the peers already served keep their slots.

`poll` reads the socket without the event loop, for a lockstep peer that answers
sooner than the kernel wakes a sleeping process (`AdaptiveSpin`).
"""

from __future__ import annotations

import asyncio
import os
import select
import socket
import time
import typing
from collections.abc import Sequence

from drivers.links.base import Link
from drivers.links.url import ConnectionUrl, LinkError, parse_url

MAX_DATAGRAM_BYTES = 65535
PEER_TIMEOUT_S = 5.0
MAX_PEERS = 8


class UdpLink(Link, asyncio.DatagramProtocol):
    """One UDP socket; see the module docstring for who is sent to."""

    def __init__(
        self,
        url: ConnectionUrl,
        queue_chunks: int = 1024,
        peer_timeout_s: float = PEER_TIMEOUT_S,
        max_peers: int = MAX_PEERS,
    ) -> None:
        super().__init__(url, queue_chunks)
        if url.scheme not in ("udpin", "udpout"):
            raise LinkError(f"{url}: not a UDP link")
        self.peer_timeout_s = peer_timeout_s
        self.max_peers = max_peers
        # Listening: peer address -> monotonic time it was last heard.
        self._peers: dict[tuple[str, int], float] = {}
        self._said_full = False
        self._transport: asyncio.DatagramTransport | None = None
        self._sock: socket.socket | None = None

    async def _open(self) -> None:
        url = self.url
        loop = asyncio.get_running_loop()
        try:
            if url.scheme == "udpin":
                transport, _ = await loop.create_datagram_endpoint(
                    lambda: self, local_addr=(url.host, url.port)
                )
            else:
                transport, _ = await loop.create_datagram_endpoint(
                    lambda: self, remote_addr=(url.host, url.port)
                )
        except socket.gaierror as exc:
            raise LinkError(f"{url}: cannot resolve {url.host!r}: {exc.strerror}") from None
        except OSError as exc:
            raise LinkError(f"{url}: cannot bind or connect: {exc.strerror or exc}") from None
        self._transport = transport  # connection_made runs on the next loop turn
        # `poll` reads through a duplicate of the descriptor, because asyncio's wrapper of
        # the socket refuses recvfrom. Both read one queue; the transport shrugs off a read
        # that `poll` left empty.
        wrapped = transport.get_extra_info("socket")
        try:
            self._sock = socket.fromfd(wrapped.fileno(), wrapped.family, wrapped.type)
        except OSError as exc:
            transport.close()
            raise LinkError(f"{url}: cannot share the socket: {exc.strerror or exc}") from None
        self._sock.setblocking(False)
        self._up = True

    @property
    def local_address(self) -> tuple[str, int]:
        if self._transport is None:
            raise RuntimeError("link is not open")
        host, port = self._transport.get_extra_info("sockname")[:2]
        return host, port

    @property
    def peers(self) -> list[tuple[str, int]]:
        """Who a send reaches now."""
        if self.url.scheme == "udpout":
            return [(self.url.host, self.url.port)]
        self._forget_silent(time.monotonic())
        return list(self._peers)

    @property
    def peer(self) -> tuple[str, int] | None:
        """The peer heard last (udpin) or the fixed one (udpout); None before any."""
        peers = self.peers
        return peers[-1] if peers else None

    # asyncio.DatagramProtocol

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self._transport = typing.cast(asyncio.DatagramTransport, transport)

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        if self.url.scheme == "udpin" and not self._heard(addr):
            return
        self._deliver(data, addr)

    def error_received(self, exc: Exception) -> None:
        # ICMP "port unreachable" while the peer is not up yet: count it, keep going.
        self._error(exc)

    def connection_lost(self, exc: Exception | None) -> None:
        self._up = False
        if self._sock is not None:
            self._sock.close()
        self._wake_empty()

    # Link

    def _send(self, data: bytes) -> bool:
        transport = self._transport
        if transport is None:
            return False
        if self.url.scheme == "udpout":
            transport.sendto(data)
            return True
        peers = self._peers
        if not peers:
            return False
        now = time.monotonic()
        if len(peers) > 1 or now - next(iter(peers.values())) > self.peer_timeout_s:
            self._forget_silent(now)
        for addr in peers:
            transport.sendto(data, addr)
        return bool(peers)

    def _close(self) -> None:
        if self._transport is not None:
            self._transport.close()
        if self._sock is not None:
            self._sock.close()

    # Polling without the event loop

    def poll(self, budget_s: float, watch: Sequence[Link] = ()) -> bytes | None:
        """The next datagram if one arrives within `budget_s`, waited for without sleeping.

        The event loop does not run meanwhile: callers bound the budget and yield
        between polls. A link of `watch` with something to read comes first: the poll
        then ends with None at once, even with a datagram of its own waiting, so that a
        stream of those never keeps the watched link's task waiting.
        """
        if watch and any_pending(watch):
            return None
        if self._queue:
            return self._pop()[0]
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
                self._error(exc)
                return None
            if self.url.scheme == "udpin" and not self._heard(addr):
                continue
            self.stats.received += 1
            self.stats.received_bytes += len(data)
            return data

    def pending(self) -> bool:
        """Whether a datagram waits, queued or still in the socket."""
        if self._queue:
            return True
        sock = self._sock
        if sock is None or self._closed:
            return False
        return bool(select.select([sock], [], [], 0.0)[0])

    # Peers of a listening link

    def _heard(self, addr: tuple[str, int]) -> bool:
        """Note `addr` as heard now; False when it is a new peer past the bound."""
        peers = self._peers
        now = time.monotonic()
        if addr in peers:
            peers[addr] = now
            return True
        if len(peers) >= self.max_peers:
            self._forget_silent(now)
        if len(peers) >= self.max_peers:
            self.stats.peers_refused += 1
            if not self._said_full:
                self._said_full = True
                self._say(f"{self.max_peers} peers already served; {addr[0]}:{addr[1]} refused")
            return False
        peers[addr] = now
        return True

    def _forget_silent(self, now: float) -> None:
        silent = [a for a, heard in self._peers.items() if now - heard > self.peer_timeout_s]
        for addr in silent:
            del self._peers[addr]


async def open_udp(url: ConnectionUrl | str, **options: typing.Any) -> UdpLink:
    """Open a UDP link for `url` (`async with await open_udp(...) as link:`)."""
    return await UdpLink.open(parse_url(url) if isinstance(url, str) else url, **options)


def any_pending(links: Sequence[Link]) -> bool:
    return any(link.pending() for link in links)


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
    cut short by a watched link (`interrupted`) is no miss.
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

    def poll(self, link: UdpLink, watch: Sequence[Link] = ()) -> bytes | None:
        self.interrupted = False
        if not self._active:
            return None
        data = link.poll(self.budget_s, watch)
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
