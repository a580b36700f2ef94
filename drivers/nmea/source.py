"""`--sensors nmea:WHERE`: an NMEA GPS or GPS compass as a `SampleSource`.

WHERE is a link URL, as for every link (`drivers.links`): a serial port
(`nmea:/dev/ttyUSB1:4800`, `nmea:/dev/serial/by-id/...:38400`), a TCP feed from a
chart plotter's multiplexer (`nmea:tcp:192.168.1.10:10110`), UDP
(`nmea:udpin:0.0.0.0:10110`) or a pseudo-terminal; or a file of NMEA lines
(`nmea:track.nmea`), played in real time (times `file_speedup`) paced by the
UTC times of its GGA/RMC/GLL/ZDA sentences, for replay and tests.

Every sentence is stamped on the vehicle clock at receipt, minus `latency_s`
(a receiver's output lags its measurement). A serial device that goes away is
the link's business (said once, reopened); the source says when the sentences
stop (`stale_s`) and when they come back.

```toml
[nmea]
latency_s = 0.05
uere_m = 1.5        # HDOP x this is the position error when there is no GST
heading_std_deg = 1.0
```
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import re
import time
from dataclasses import dataclass
from pathlib import Path

from drivers.links import Link, LinkError, LoopbackHub, open_link, parse_url
from drivers.nmea.decode import NmeaDecoder, NmeaDecodeSettings
from drivers.sources import SampleBatch, SampleSink, SourceReport
from drivers.tomlconfig import bounded

_UTC = re.compile(rb"^\$..(?:GGA|RMC|GLL|ZDA|GNS),(\d{2})(\d{2})(\d{2}(?:\.\d+)?)")
_UTC_GLL = re.compile(rb"^\$..GLL,(?:[^,]*,){4}(\d{2})(\d{2})(\d{2}(?:\.\d+)?)")


@dataclass(frozen=True, slots=True)
class NmeaSettings:
    latency_s: float = bounded(0.0, lo=0.0, hi=2.0, unit="s", doc="subtracted from receipt time")
    uere_m: float = bounded(1.5, lo=0.1, hi=50.0, unit="m", doc="HDOP x this = position error")
    stale_s: float = bounded(2.0, lo=0.2, hi=60.0, unit="s", doc="silence reported after this")
    file_speedup: float = bounded(1.0, lo=0.1, hi=1000.0, doc="a file is played this much faster")
    heading_std_deg: float = bounded(
        1.0, lo=0.01, hi=30.0, unit="deg", doc="1-sigma error of HDT/HDG/THS, which do not say")

    def decode_settings(self) -> NmeaDecodeSettings:
        return NmeaDecodeSettings(latency_usec=round(self.latency_s * 1e6), uere_m=self.uere_m,
                                  heading_std_rad=math.radians(self.heading_std_deg))


class NmeaSource:
    def __init__(
        self,
        where: Link | Path,
        settings: NmeaSettings | None = None,
        name: str = "nmea",
    ) -> None:
        self.name = name
        self.settings = settings or NmeaSettings()
        self.report = SourceReport()
        self.decoder = NmeaDecoder(self.settings.decode_settings(), self.report, name)
        self.link = where if isinstance(where, Link) else None
        self.path = where if isinstance(where, Path) else None
        self._closed = False
        self._wake = asyncio.Event()
        self._last_data: float | None = None
        # The contract's watchdog time: when the last samples were handed over (creation first).
        self.last_sample_wall = time.monotonic()
        self._silent = False

    @property
    def counters(self) -> dict[str, int]:
        return self.report.counters

    def take_events(self) -> list[str]:
        link_events = self.link.take_events() if self.link is not None else []
        return [*link_events, *self.report.take_events()]

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._wake.set()
        if self.link is not None:
            self.link.close()

    async def run(self, sink: SampleSink) -> None:
        if self.link is not None:
            await self._run_link(self.link, sink)
        elif self.path is not None:
            await self._run_file(self.path, sink)

    def feed(self, data: bytes, sink: SampleSink) -> None:
        """Decode `data` received now and deliver what it gives, as one batch."""
        self._arrived()
        samples = self.decoder.feed(data, sink.now_usec())
        if samples:
            self.last_sample_wall = time.monotonic()
            sink.deliver(SampleBatch(self.name, samples))

    async def _run_link(self, link: Link, sink: SampleSink) -> None:
        while not self._closed and not link.closed:
            data = await link.recv(min(0.5, self.settings.stale_s / 2))
            if data is None:
                self._check_silence()
                continue
            self.feed(data, sink)

    async def _run_file(self, path: Path, sink: SampleSink) -> None:
        """Each line when its time comes: the UTC time of the last timed sentence, from the
        first one, over `file_speedup`; a file is read whole (NMEA logs are small)."""
        try:
            lines = path.read_bytes().splitlines(keepends=True)
        except OSError as exc:
            self.report.refuse("file", f"{self.name}: cannot read {path}: {exc.strerror}")
            return
        start_wall = time.monotonic()
        first_utc: float | None = None
        previous_utc = 0.0
        days = 0.0
        for line in lines:
            if self._closed:
                return
            utc = _utc_seconds(line)
            if utc is not None:
                if utc + days < previous_utc - 43200.0:
                    days += 86400.0  # the file crossed midnight
                utc += days
                previous_utc = utc
                if first_utc is None:
                    first_utc = utc
                due = start_wall + (utc - first_utc) / self.settings.file_speedup
                delay = due - time.monotonic()
                if delay > 0:
                    with contextlib.suppress(TimeoutError):
                        await asyncio.wait_for(self._wake.wait(), delay)
            self.feed(line, sink)

    def _arrived(self) -> None:
        self._last_data = time.monotonic()
        if self._silent:
            self._silent = False
            self.report.events.append(f"{self.name}: sentences arriving again")

    def _check_silence(self) -> None:
        last = self._last_data
        if last is None or self._silent:
            return
        silent = time.monotonic() - last
        if silent > self.settings.stale_s:
            self._silent = True
            self.report.count("stale")
            self.report.events.append(f"{self.name}: no NMEA sentence for {silent:.1f} s")


def _utc_seconds(line: bytes) -> float | None:
    match = _UTC_GLL.match(line) if line[3:6] == b"GLL" else _UTC.match(line)
    if match is None:
        return None
    hours, minutes, seconds = match.groups()
    return int(hours) * 3600.0 + int(minutes) * 60.0 + float(seconds)


async def open_nmea(
    spec: str, settings: NmeaSettings | None = None, *, loopback: LoopbackHub | None = None
) -> NmeaSource:
    """`spec` is what follows `nmea:` (see the module doc); LinkError, one line, if unusable."""
    where = spec.removeprefix("nmea:")
    if not where:
        raise LinkError("nmea: expected nmea:DEVICE:BAUD, nmea:tcp:HOST:PORT or nmea:FILE")
    path = Path(where)
    if path.is_file():
        return NmeaSource(path, settings)
    try:
        url = parse_url(where)
    except LinkError as exc:
        raise LinkError(f"nmea:{where}: not a file, and {exc}") from None
    return NmeaSource(await open_link(url, loopback=loopback), settings)
