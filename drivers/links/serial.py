"""Serial links (`/dev/ttyUSB0:57600`, `/dev/serial/by-id/...:115200`), on pyserial-asyncio-fast.

A byte stream (`stream` True) with one peer. A device missing at open is an
error (a typo in the path should fail at once); one that disappears later (a
USB adapter unplugged, a radio browning out) is said once, reopened with a
doubling back-off up to 2 s while the path is absent or unusable, and said
again once it is back. Meanwhile `send` drops and counts, and the owner's
failsafes see the silence as they would any other.
"""

from __future__ import annotations

import asyncio
import select
from typing import cast

import serial
import serial_asyncio_fast

from drivers.links.base import Backoff, Link
from drivers.links.url import ConnectionUrl, LinkError

HIGH_WATER_BYTES = 16 * 1024


class _SerialProtocol(asyncio.Protocol):
    def __init__(self, link: SerialLink) -> None:
        self.link = link
        self.transport: asyncio.Transport | None = None
        self.lost: asyncio.Future[None] = asyncio.get_running_loop().create_future()

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = cast(asyncio.Transport, transport)

    def data_received(self, data: bytes) -> None:
        self.link._deliver(data)

    def connection_lost(self, exc: Exception | None) -> None:
        if exc is not None:
            self.link._error(exc)
        self.link._up = False
        if not self.lost.done():
            self.lost.set_result(None)


class SerialLink(Link):
    stream = True

    def __init__(
        self,
        url: ConnectionUrl,
        queue_chunks: int = 1024,
        high_water_bytes: int = HIGH_WATER_BYTES,
        backoff: Backoff | None = None,
    ) -> None:
        super().__init__(url, queue_chunks)
        if url.scheme != "serial":
            raise LinkError(f"{url}: not a serial link")
        self.high_water_bytes = high_water_bytes
        self.backoff = backoff or Backoff(0.1, 2.0)
        self._protocol: _SerialProtocol | None = None
        self._task: asyncio.Task[None] | None = None

    async def _open(self) -> None:
        try:
            await self._connect()
        except (serial.SerialException, OSError, ValueError) as exc:
            raise LinkError(f"{self.url}: cannot open: {_reason(exc)}") from None
        self._task = asyncio.get_running_loop().create_task(self._keep_up())

    async def _connect(self) -> None:
        loop = asyncio.get_running_loop()
        protocol = _SerialProtocol(self)
        transport, _ = await serial_asyncio_fast.create_serial_connection(
            loop, lambda: protocol, self.url.device, baudrate=self.url.baud
        )
        protocol.transport = transport  # connection_made comes a loop turn later
        self._protocol = protocol
        self._up = True

    async def _keep_up(self) -> None:
        while not self.closed:
            protocol = self._protocol
            if protocol is not None:
                self.backoff.reset()
                await protocol.lost
                if self.closed:
                    return
                self._protocol = None
                self._say(f"device lost ({self.stats.last_error or 'closed'}); reopening")
            await asyncio.sleep(self.backoff.next_delay())
            try:
                await self._connect()
            except (serial.SerialException, OSError, ValueError):
                continue
            self.stats.reconnects += 1
            self._say("device back")

    def _send(self, data: bytes) -> bool:
        protocol = self._protocol
        transport = protocol.transport if protocol is not None else None
        if transport is None or transport.is_closing():
            return False
        if transport.get_write_buffer_size() > self.high_water_bytes:
            return False  # a radio slower than what is sent: drop here, not in memory
        # pyserial's non-blocking write spins until the device takes every byte when the
        # device's buffer is full (EAGAIN is retried, not returned), which would freeze the
        # loop for as long as nobody reads: ask the device first.
        device = cast(serial.Serial, transport.serial)  # type: ignore[attr-defined]
        if not select.select([], [device.fileno()], [], 0.0)[1]:
            return False
        transport.write(data)
        return True

    def _close(self) -> None:
        if self._task is not None:
            self._task.cancel()
        protocol = self._protocol
        if protocol is not None and protocol.transport is not None:
            protocol.transport.close()


def _reason(exc: BaseException) -> str:
    text = str(exc).strip() or type(exc).__name__
    return text.splitlines()[0]
