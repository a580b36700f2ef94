"""The asyncio shell around `GcsServer`: receive loops per link and a drift-free tick loop.

A link is three small parts the integrator takes from `drivers/` (any objects
of these shapes will do, so nothing here imports a driver): an endpoint that
sends and receives datagrams, an encoder that packs a pymavlink message, and a
parser that turns a datagram into pymavlink messages. `tap`, when given, sees
every packet in and out (the .tlog writer).

With a real-time clock, `run()` does everything. A lockstep integrator that
owns the timing instead calls `tick(now)` from its own loop and runs only the
receive loops (`receive(link_id)`).
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

from pymavlink.dialects.v20 import ardupilotmega as mav

from autopilot.gcs.server import GcsServer


class Endpoint(Protocol):
    def send(self, data: bytes) -> bool: ...

    async def recv(self, timeout: float | None = None) -> bytes | None: ...

    @property
    def closed(self) -> bool: ...


class Encoder(Protocol):
    def encode(self, msg: mav.MAVLink_message) -> bytes: ...


class Parser(Protocol):
    def feed(self, data: bytes) -> list[mav.MAVLink_message]: ...


Tap = Callable[[bytes, bool], None]  # (packet, outgoing)


@dataclass
class GcsLink:
    endpoint: Endpoint
    encoder: Encoder
    parser: Parser
    tap: Tap | None = None


class GcsService:
    """Runs a `GcsServer` over links; `clock()` gives the server's `now` in seconds."""

    def __init__(
        self,
        server: GcsServer,
        links: Sequence[GcsLink],
        clock: Callable[[], float],
        period_s: float = 0.02,
    ) -> None:
        if period_s <= 0:
            raise ValueError(f"tick period {period_s} s must be positive")
        self.server = server
        self.links = list(links)
        self.period_s = period_s
        self.overruns = 0
        self.ticks = 0
        self._clock = clock
        now = clock()
        for link_id in range(len(self.links)):
            server.add_link(link_id, now)

    async def run(self) -> None:
        """Receive on every link and tick until cancelled (or every endpoint closes)."""
        async with asyncio.TaskGroup() as group:
            for link_id in range(len(self.links)):
                group.create_task(self.receive(link_id))
            group.create_task(self.tick_loop())

    async def receive(self, link_id: int) -> None:
        """Hand every message of `link_id` to the server and send its replies back there."""
        link = self.links[link_id]
        while not link.endpoint.closed:
            data = await link.endpoint.recv()
            if data is None:
                continue  # closed: the loop condition ends it
            for msg in link.parser.feed(data):
                if link.tap is not None:
                    link.tap(bytes(msg.get_msgbuf()), False)
                self._send(link, self.server.on_message(link_id, msg, self._clock()))

    async def tick_loop(self) -> None:
        """Tick every `period_s`: deadlines advance by whole periods; a late tick is counted."""
        deadline = self._clock()
        while not all(link.endpoint.closed for link in self.links):
            self.tick(self._clock())
            deadline += self.period_s
            delay = deadline - self._clock()
            if delay < 0:
                self.overruns += 1
                deadline = self._clock()  # start over rather than tick in a burst
                delay = 0.0
            await asyncio.sleep(delay)

    def tick(self, now: float) -> None:
        self.ticks += 1
        for link_id, messages in self.server.tick(now).items():
            if link_id < len(self.links):
                self._send(self.links[link_id], messages)

    @staticmethod
    def _send(link: GcsLink, messages: list[mav.MAVLink_message]) -> None:
        if link.endpoint.closed:
            return
        for msg in messages:
            data = link.encoder.encode(msg)
            if link.tap is not None:
                link.tap(data, True)
            link.endpoint.send(data)
