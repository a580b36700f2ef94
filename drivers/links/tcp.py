"""TCP links: `tcp:HOST:PORT` connects (and reconnects), `tcpin:HOST:PORT` serves clients.

Both are byte streams (`stream` True). A client that cannot connect at open,
or loses its server later, retries with a doubling back-off up to 5 s and says
each change once. A server takes up to `max_clients` at a time; each client is
a peer of its own (`recv_from` gives its number) and every send goes to all.
A peer whose socket buffer is past `high_water_bytes` (a slow radio bridge, a
stalled client) is skipped and the chunk counted as dropped, so a slow reader
never grows memory or delays the others.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import socket
from typing import cast

from drivers.links.base import Backoff, Link
from drivers.links.url import ConnectionUrl, LinkError

HIGH_WATER_BYTES = 64 * 1024
MAX_CLIENTS = 8


class _Stream(asyncio.Protocol):
    """One TCP connection, handing its bytes to the link as chunks of peer `number`."""

    def __init__(self, link: _TcpLink, number: int) -> None:
        self.link = link
        self.number = number
        self.transport: asyncio.Transport | None = None
        self.lost: asyncio.Future[None] = asyncio.get_running_loop().create_future()

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = cast(asyncio.Transport, transport)
        sock = self.transport.get_extra_info("socket")
        if sock is not None:
            # MAVLink packets are small and latency matters more than throughput.
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.link._connected(self)

    def data_received(self, data: bytes) -> None:
        self.link._deliver(data, self.number)

    def connection_lost(self, exc: Exception | None) -> None:
        if exc is not None:
            self.link._error(exc)
        self.link._disconnected(self)
        if not self.lost.done():
            self.lost.set_result(None)

    def write(self, data: bytes, high_water: int) -> bool:
        transport = self.transport
        if transport is None or transport.is_closing():
            return False
        if transport.get_write_buffer_size() > high_water:
            return False
        transport.write(data)
        return True


class _TcpLink(Link):
    stream = True

    def __init__(
        self, url: ConnectionUrl, queue_chunks: int = 1024, high_water_bytes: int = HIGH_WATER_BYTES
    ) -> None:
        super().__init__(url, queue_chunks)
        self.high_water_bytes = high_water_bytes
        self._streams: dict[int, _Stream] = {}
        self._numbers = itertools.count(1)

    @property
    def peers(self) -> list[int]:
        return list(self._streams)

    def _send(self, data: bytes) -> bool:
        sent = False
        for stream in list(self._streams.values()):
            if stream.write(data, self.high_water_bytes):
                sent = True
            else:
                self.stats.extra["slow_peer_drops"] = self.stats.extra.get("slow_peer_drops", 0) + 1
        return sent

    def _connected(self, stream: _Stream) -> None:
        self._streams[stream.number] = stream
        self._up = True

    def _disconnected(self, stream: _Stream) -> None:
        self._streams.pop(stream.number, None)
        self._up = bool(self._streams)

    def _close_streams(self) -> None:
        for stream in list(self._streams.values()):
            if stream.transport is not None:
                stream.transport.close()
        self._streams.clear()


class TcpClientLink(_TcpLink):
    """`tcp:HOST:PORT`: one connection to a server, kept up by reconnecting."""

    def __init__(
        self,
        url: ConnectionUrl,
        queue_chunks: int = 1024,
        high_water_bytes: int = HIGH_WATER_BYTES,
        backoff: Backoff | None = None,
        require_at_open: bool = False,
    ) -> None:
        super().__init__(url, queue_chunks, high_water_bytes)
        self.backoff = backoff or Backoff()
        self.require_at_open = require_at_open
        self._task: asyncio.Task[None] | None = None

    async def _open(self) -> None:
        url = self.url
        try:
            await self._connect()
        except socket.gaierror as exc:
            raise LinkError(f"{url}: cannot resolve {url.host!r}: {exc.strerror}") from None
        except OSError as exc:
            if self.require_at_open:
                raise LinkError(f"{url}: cannot connect: {exc.strerror or exc}") from None
            self._say(f"cannot connect ({exc.strerror or exc}); retrying")
        self._task = asyncio.get_running_loop().create_task(self._keep_up())

    async def _connect(self) -> _Stream:
        loop = asyncio.get_running_loop()
        number = next(self._numbers)
        _, protocol = await loop.create_connection(
            lambda: _Stream(self, number), self.url.host, self.url.port
        )
        return protocol

    async def _keep_up(self) -> None:
        while not self.closed:
            stream = next(iter(self._streams.values()), None)
            if stream is not None:
                self.backoff.reset()
                await stream.lost
                if self.closed:
                    return
                self._say("connection lost; reconnecting")
            await asyncio.sleep(self.backoff.next_delay())
            try:
                await self._connect()
            except OSError:
                continue
            self.stats.reconnects += 1
            self._say("connected")

    def _close(self) -> None:
        if self._task is not None:
            self._task.cancel()
        self._close_streams()


class TcpServerLink(_TcpLink):
    """`tcpin:HOST:PORT`: a server; every client is a peer, every send goes to all."""

    def __init__(
        self,
        url: ConnectionUrl,
        queue_chunks: int = 1024,
        high_water_bytes: int = HIGH_WATER_BYTES,
        max_clients: int = MAX_CLIENTS,
    ) -> None:
        super().__init__(url, queue_chunks, high_water_bytes)
        self.max_clients = max_clients
        self._server: asyncio.Server | None = None

    async def _open(self) -> None:
        loop = asyncio.get_running_loop()
        try:
            self._server = await loop.create_server(
                self._accept, self.url.host, self.url.port, reuse_address=True
            )
        except socket.gaierror as exc:
            host = self.url.host
            raise LinkError(f"{self.url}: cannot resolve {host!r}: {exc.strerror}") from None
        except OSError as exc:
            raise LinkError(f"{self.url}: cannot listen: {exc.strerror or exc}") from None

    @property
    def up(self) -> bool:
        # A server with no client yet is up: it is there to be reached.
        return not self.closed

    @property
    def local_address(self) -> tuple[str, int]:
        if self._server is None or not self._server.sockets:
            raise RuntimeError("link is not open")
        host, port = self._server.sockets[0].getsockname()[:2]
        return host, port

    def _accept(self) -> asyncio.Protocol:
        return _Stream(self, next(self._numbers))

    def _connected(self, stream: _Stream) -> None:
        if len(self._streams) >= self.max_clients:
            self.stats.peers_refused += 1
            self._say(f"{self.max_clients} clients already connected; one more refused")
            if stream.transport is not None:
                stream.transport.close()
            return
        super()._connected(stream)
        self._say(f"client {stream.number} connected")

    def _disconnected(self, stream: _Stream) -> None:
        if stream.number in self._streams:
            self._say(f"client {stream.number} disconnected")
        super()._disconnected(stream)

    def send(self, data: bytes) -> bool:
        # A server without clients drops quietly: nobody is listening yet.
        if not self._streams and not self.closed:
            self.stats.dropped_tx += 1
            return False
        self._up = bool(self._streams)
        return super().send(data)

    def _close(self) -> None:
        if self._server is not None:
            self._server.close()
        self._close_streams()
