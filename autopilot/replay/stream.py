"""A log streamed back to a ground station, as if its vehicle were live (`--to URL`).

What goes out is what the vehicle sent (see `origins`): not the recorded ground
station's own packets, not the simulator's link, not the vehicle's replies to
the recorded station. Each packet leaves at its time on the log's timeline
(`timeline`), divided by `speed`, against absolute deadlines on the event loop's
monotonic clock, so lateness never accumulates. Packets are renumbered per
source as they go (the sequence numbers of the packets left out would read as
link loss to the ground station); signed packets keep theirs, as the signature
covers it.

Meanwhile whatever the ground station sends is parsed and answered by the
`Responder`, as the vehicle. On a listening URL the stream starts when a station
is there: a TCP client connected (tcpin:), a UDP peer heard (udpin:).

Cancellation (Ctrl-C, SIGTERM) ends the stream between two packets and closes the
link; `stream` then returns normally with `stopped` set and the position it reached.
"""

from __future__ import annotations

import asyncio
import contextlib
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TextIO

from fastcrc import crc16

from autopilot.replay.load import LoadedLog
from autopilot.replay.reader import MAGIC_V2
from autopilot.replay.responder import Responder
from drivers.links import Link, Peer, open_link
from drivers.mavlink import Encoder, Parser, RawPacket

_YIELD_EVERY = 256  # packets sent back to back before the responder gets a turn
_EARLY_S = 0.0005  # a packet due this soon goes now rather than after a sleep
_REPLY_BURST = 32  # replies sent back to back (a parameter list is paced: ~10,000 per second)
_REPLY_PAUSE_S = 0.003
_STATION_POLL_S = 0.05


@dataclass
class StreamResult:
    sent: int = 0
    passes: int = 0  # complete passes over the log (several with --loop)
    position_s: float = 0.0  # log time of the last packet sent
    stopped: bool = False  # ended by Ctrl-C or SIGTERM rather than by the end of the log
    wall_time_s: float = 0.0
    answered: dict[str, int] = field(default_factory=dict)
    ignored: dict[str, int] = field(default_factory=dict)
    link_dropped: int = 0  # packets the link could not hand over (no peer yet, back-pressure)


def renumbered(raw: RawPacket, seq: int) -> bytes:
    """The packet with sequence number `seq` and its CRC redone (MAVLink 1 or 2, unsigned)."""
    buf = bytearray(raw.buf)
    if buf[0] == MAGIC_V2:
        buf[4] = seq
        crc_end = 10 + buf[1]
    else:
        buf[2] = seq
        crc_end = 6 + buf[1]
    crc = crc16.mcrf4xx(bytes((raw.spec.crc_extra,)), crc16.mcrf4xx(bytes(buf[1:crc_end])))
    buf[crc_end] = crc & 0xFF
    buf[crc_end + 1] = crc >> 8
    return bytes(buf)


class ProgressLine:
    """Where the stream is, on one line of stderr (rewritten on a terminal, else every 10 s)."""

    def __init__(
        self, total_s: float, speed: float, looping: bool = False, out: TextIO = sys.stderr
    ) -> None:
        self.total_s = total_s
        self.speed = speed
        self.looping = looping
        self.out = out
        self._tty = out.isatty()
        self._every_s = 0.25 if self._tty else 10.0
        self._next = 0.0
        self._shown = False

    def update(self, position_s: float, sent: int, passes: int, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now < self._next:
            return
        self._next = now + self._every_s
        share = 100.0 * position_s / self.total_s if self.total_s > 0 else 100.0
        loop = f"  pass {passes + 1}" if self.looping else ""
        line = (
            f"replay {position_s:8.1f} / {self.total_s:.1f} s ({share:5.1f} %)"
            f"  {self.speed:g}x  {sent} sent{loop}"
        )
        if self._tty:
            self.out.write("\r" + line)
        else:
            self.out.write(line + "\n")
        self.out.flush()
        self._shown = True

    def close(self) -> None:
        if self._shown and self._tty:
            self.out.write("\n")
            self.out.flush()


class Streamer:
    def __init__(
        self,
        log: LoadedLog,
        link: Link,
        speed: float,
        from_s: float,
        loop: bool,
        progress: ProgressLine | None,
    ) -> None:
        self.log = log
        self.link = link
        self.speed = speed
        self.from_s = from_s
        self.loop = loop
        self.progress = progress
        self.result = StreamResult()
        self.responder = Responder(log.vehicle)
        self._encoders: dict[int, Encoder] = {}
        self._heard = asyncio.Event()  # a station has spoken
        vehicle = log.vehicle
        self._vehicle_source = vehicle.sysid << 8 | vehicle.compid

    def _encoder(self, source: int) -> Encoder:
        encoder = self._encoders.get(source)
        if encoder is None:
            encoder = self._encoders[source] = Encoder(max(1, source >> 8), source & 0xFF)
        return encoder

    def _packet(self, raw: RawPacket) -> bytes:
        if raw.signed:
            return raw.buf
        encoder = self._encoder(raw.sysid << 8 | raw.compid)
        mav = encoder.mav
        seq = mav.seq
        mav.seq = (seq + 1) & 0xFF
        return renumbered(raw, seq)

    def _send(self, data: bytes) -> None:
        if not self.link.send(data):
            self.result.link_dropped += 1

    async def run(self) -> StreamResult:
        started = time.monotonic()
        try:
            async with asyncio.TaskGroup() as group:
                answering = group.create_task(self._answer())
                try:
                    await self._stream()
                finally:
                    answering.cancel()
        except asyncio.CancelledError:
            self.result.stopped = True
            task = asyncio.current_task()
            if task is not None:
                task.uncancel()
        self.result.wall_time_s = time.monotonic() - started
        self.result.answered = dict(self.responder.answered)
        self.result.ignored = dict(self.responder.ignored)
        if self.progress is not None:
            r = self.result
            self.progress.update(r.position_s, r.sent, r.passes, force=True)
            self.progress.close()
        return self.result

    async def _stream(self) -> None:
        if self.link.url.listening:
            await self._wait_for_station()
        while True:
            sent_before = self.result.sent
            await self._one_pass()
            self.result.passes += 1
            if not self.loop or self.result.sent == sent_before:
                return  # looping over nothing to send would only spin

    async def _wait_for_station(self) -> None:
        """Until a TCP client connects or a UDP peer speaks: the log starts for a station,
        not for an empty port (a ground station sends heartbeats from the start)."""
        link = self.link
        # UDP and TCP links list their peers (not part of the Link contract, hence getattr).
        while not (self._heard.is_set() or getattr(link, "peers", None)):
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._heard.wait(), _STATION_POLL_S)

    async def _one_pass(self) -> None:
        loop = asyncio.get_running_loop()
        clock = loop.time
        t = self.log.timeline.t_s.tolist()
        send = self.log.origins.to_ground_station.tolist()
        records = len(t)
        from_s, speed = self.from_s, self.speed
        start = clock()
        burst = 0
        result = self.result
        progress = self.progress
        for k, (_stamp, raw) in enumerate(self.log.index.reader):
            if k >= records:
                break  # the file grew since it was indexed
            if not send[k] or t[k] < from_s:
                continue
            delay = start + (t[k] - from_s) / speed - clock()
            if delay > _EARLY_S:
                await asyncio.sleep(delay)
                burst = 0
            elif burst >= _YIELD_EVERY:
                await asyncio.sleep(0)
                burst = 0
            self._send(self._packet(raw))
            burst += 1
            result.sent += 1
            result.position_s = t[k]
            if progress is not None:
                progress.update(t[k], result.sent, result.passes)

    async def _answer(self) -> None:
        parsers: dict[Peer, Parser] = {}
        link = self.link
        vehicle_encoder = self._encoder(self._vehicle_source)
        while not link.closed:
            got = await link.recv_from(timeout=1.0)
            if got is None:
                continue
            data, peer = got
            self._heard.set()
            parser = parsers.get(peer)
            if parser is None:
                parser = parsers[peer] = Parser(stream=link.stream)
            for msg in parser.feed(data):
                replies = self.responder.handle(msg, time.time())
                for i, reply in enumerate(replies):
                    if i and not i % _REPLY_BURST:
                        await asyncio.sleep(_REPLY_PAUSE_S)  # a parameter list: not all at once
                    self._send(vehicle_encoder.encode(reply))


async def stream(
    log: LoadedLog,
    url: str,
    speed: float = 1.0,
    from_s: float = 0.0,
    loop: bool = False,
    progress: ProgressLine | None = None,
    on_open: Callable[[], None] | None = None,
) -> StreamResult:
    """Open `url` (LinkError if it cannot be), stream the log, close the link.

    `on_open` runs once the link is open, before the first packet (to say what starts).
    """
    link = await open_link(url)
    try:
        if on_open is not None:
            on_open()
        return await Streamer(log, link, speed, from_s, loop, progress).run()
    finally:
        link.close()
