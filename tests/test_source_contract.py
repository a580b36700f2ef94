"""One contract, every sample source (the specification in drivers/sources.py).

Each entry of `SOURCES` says how to make a source on one end of a link and what its
hardware (or simulator) sends: honest traffic with the samples it must yield, and
hostile traffic. Every test runs on each entry, so a new source is one more entry.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Callable, Coroutine
from dataclasses import dataclass, field
from typing import Any, TypeVar

import pytest

from drivers.hil import HIL_GPS, HIL_SENSOR, RPM
from drivers.hil_link import HilSink, HilSource
from drivers.links import Faults, Link, LoopbackLink
from drivers.mavlink import Encoder
from drivers.samples import ActuatorCommand, GpsFix, ImuSample, MagSample
from drivers.sources import Sample, SampleBatch, SampleSource, measurement
from sitl.config import load_boat_config
from sitl.link import FrameEncoder
from sitl.world import Home, World

HOME = Home(37.9838, 23.7275, 0.0)
T = TypeVar("T")


class Collector:
    """A SampleSink that records what it is given; its clock is set by the test."""

    def __init__(self, now_usec: int = 0) -> None:
        self.now = now_usec
        self.batches: list[SampleBatch] = []

    def now_usec(self) -> int:
        return self.now

    def deliver(self, batch: SampleBatch) -> None:
        if batch.clock_usec is not None:
            self.now = max(self.now, batch.clock_usec)
        self.batches.append(batch)

    @property
    def samples(self) -> list[Sample]:
        return [s for batch in self.batches for s in batch.samples]


@dataclass
class Case:
    make: Callable[[Link], SampleSource]
    honest: Callable[[], tuple[list[bytes], dict[str, int]]]  # chunks, samples expected by kind
    hostile: Callable[[], list[bytes]]
    stream: bool = False
    drives_clock: bool = False
    extra: dict[str, object] = field(default_factory=dict)


def _hil_make(link: Link) -> SampleSource:
    return HilSource(link, HilSink(link, Encoder(1, 1), lockstep=True))  # type: ignore[arg-type]


def _hil_honest() -> tuple[list[bytes], dict[str, int]]:
    world = World(load_boat_config(), HOME, seed=5)
    frames = FrameEncoder(1, 51)
    chunks = [frames.encode(world.advance(ActuatorCommand(0, 0, 0, 0), 30_000)) for _ in range(100)]
    # 3 s of frames: IMU at 100 Hz, magnetometer at 50, GPS at 5, RPM at 10.
    return chunks, {"imu": 300, "mag": 150, "gps": 15, "rpm": 30}


def _hil_hostile() -> list[bytes]:
    enc = Encoder(1, 51)
    nan, inf = math.nan, math.inf
    return [
        b"\x00" * 40,
        enc.pack(HIL_SENSOR, (40_000, nan, 0, -9.8, inf, 0, 0, 0.2, 0, 0.4, 0, 0, 0, 0, 0x1FF, 0)),
        enc.pack(HIL_SENSOR, (10**15, *([0.0] * 13), 0, 0)),
        enc.pack(HIL_GPS, (40_000, 0, 0, 0, 65535, 65535, 0, 0, 0, 0, 65535, 3, 9, 0, 0)),
        enc.pack(RPM, (nan, 0.0)),
        enc.pack(HIL_SENSOR, (50_000, 0, 0, -9.8, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0x007, 0)),
    ]


SOURCES: dict[str, Case] = {
    "hil": Case(_hil_make, _hil_honest, _hil_hostile, drives_clock=True),
}


@pytest.fixture(params=sorted(SOURCES))
def case(request: pytest.FixtureRequest) -> Case:
    return SOURCES[request.param]


async def feed(case: Case, chunks: list[bytes], sink: Collector) -> SampleSource:
    """Run the source on one end of a loopback link and send `chunks` from the other."""
    link, peer = LoopbackLink.pair(faults=Faults(fragment=case.stream), seed=7)
    source = case.make(link)
    task = asyncio.create_task(source.run(sink))
    for chunk in chunks:
        peer.send(chunk)
        await asyncio.sleep(0)
    deadline = time.monotonic() + 5.0
    while link.pending() and time.monotonic() < deadline:
        await asyncio.sleep(0.001)
    for _ in range(5):
        await asyncio.sleep(0)
    source.close()
    await asyncio.wait_for(task, 5.0)  # run() ends once closed
    return source


def run(coro: Coroutine[Any, Any, T]) -> T:
    return asyncio.run(asyncio.wait_for(coro, 20.0))


def test_honest_traffic_yields_every_sample_in_time_order_on_the_vehicle_clock(
    case: Case,
) -> None:
    chunks, expected = case.honest()
    sink = Collector()
    run(feed(case, chunks, sink))
    counts: dict[str, int] = {}
    for sample in sink.samples:
        counts[measurement(sample)] = counts.get(measurement(sample), 0) + 1
    assert counts == expected
    for batch in sink.batches:
        times = [s.time_usec for s in batch.samples if type(s) in (ImuSample, MagSample)]
        assert times == sorted(times)
        if case.drives_clock:
            assert batch.clock_usec is not None and all(t <= batch.clock_usec for t in times)
        else:
            assert batch.clock_usec is None
    assert all(s.time_usec <= sink.now + 50_000 for s in sink.samples)


def test_hostile_traffic_is_counted_said_once_and_never_delivered_or_raised(case: Case) -> None:
    chunks, _ = case.honest()
    sink = Collector()
    source = run(feed(case, [*chunks[:20], *case.hostile() * 3, *chunks[20:40]], sink))
    for sample in sink.samples:
        for name in sample.__slots__:  # type: ignore[union-attr]
            value = getattr(sample, name)
            values = value if isinstance(value, tuple) else (value,)
            assert all(math.isfinite(v) for v in values if isinstance(v, float)), sample
    assert sum(source.counters.values()) >= len(case.hostile())
    events = source.take_events()
    assert len(events) == len(set(events)), events  # each kind said once
    assert all("\n" not in line for line in events)
    gps = [s for s in sink.samples if isinstance(s, GpsFix)]
    assert all(-90 <= g.lat_deg <= 90 and -180 <= g.lon_deg <= 180 for g in gps)


def test_a_time_far_from_the_stream_moves_nothing(case: Case) -> None:
    chunks, _ = case.honest()
    sink = Collector()
    run(feed(case, [*chunks[:10], *case.hostile(), *chunks[10:20]], sink))
    times = [s.time_usec for s in sink.samples]
    assert max(times) - min(times) < 10_000_000  # no sample from the stamp 30 years ahead


def test_it_notes_when_it_last_delivered(case: Case) -> None:
    chunks, _ = case.honest()
    before = time.monotonic()
    source = run(feed(case, chunks[:5], Collector()))
    assert source.last_sample_wall >= before
