"""Test helpers for the flight-controller path: the simulated FC on one end of a link pair.

The peer is the real `sitl.fc.FlightController` around a real `World`, on one
end of a loopback pair (cutting every chunk at random places, as a byte stream
does) or of a pseudo-terminal whose other end our side opens as a serial port.
The runner's side is `RecordingSink`: a SampleSink on the monotonic clock that
keeps what it was handed, and checks the contract's timestamp rule as it goes.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import AsyncIterator, Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from drivers.fc import FcConnection, FcSettings, FcSource, ServoSettings, ServoSink
from drivers.links import Faults, Link, LoopbackLink
from drivers.links.pty import PtyLink
from drivers.links.serial import SerialLink
from drivers.sources import Sample, SampleBatch
from sitl.config import load_boat_config
from sitl.fc import FlightController
from sitl.world import Home, World

LINK_KINDS = ("loopback-stream", "pty-serial")
STAMP_SLACK_USEC = 200_000  # how old a sample may be at delivery (a loaded machine's scheduling)


@dataclass
class RecordingSink:
    """The runner's side of SampleSink: the monotonic clock, and a log of batches."""

    started: float = field(default_factory=time.monotonic)
    batches: list[SampleBatch] = field(default_factory=list)
    late: list[tuple[int, int]] = field(default_factory=list)  # (stamp, now) too old or ahead

    def now_usec(self) -> int:
        return round((time.monotonic() - self.started) * 1e6) + 10_000_000

    def deliver(self, batch: SampleBatch) -> None:
        now = self.now_usec()
        for sample in batch.samples:
            if not now - STAMP_SLACK_USEC <= sample.time_usec <= now:
                self.late.append((sample.time_usec, now))
        self.batches.append(batch)

    def samples(self, kind: type) -> list[Sample]:
        return [s for b in self.batches for s in b.samples if type(s) is kind]


async def until(condition: Callable[[], bool], timeout_s: float = 5.0) -> None:
    """Let the loop run until `condition` holds, failing after `timeout_s` (never a bare sleep)."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError("condition not met in time")
        await asyncio.sleep(0.005)


async def link_pair(kind: str, tmp: Path) -> tuple[Link, Link]:
    """(our end, the flight controller's end)."""
    if kind == "loopback-stream":
        ours, theirs = LoopbackLink.pair("fc", Faults(fragment=True), seed=5)
        return ours, theirs
    path = tmp / "ttyFC"
    theirs_pty = await PtyLink.open(f"pty:{path}")
    ours_serial = await SerialLink.open(f"{path}:115200")
    return ours_serial, theirs_pty


@dataclass
class FcRig:
    fc: FlightController
    connection: FcConnection
    source: FcSource
    servo: ServoSink | None
    sink: RecordingSink
    fc_link: Link
    tasks: list[asyncio.Task[object]]


@contextlib.asynccontextmanager
async def fc_rig(
    kind: str,
    tmp: Path,
    *,
    fc_params: Mapping[str, float] | None = None,
    fc: FcSettings | None = None,
    servo: ServoSettings | None = None,
    seed: int = 1,
) -> AsyncIterator[FcRig]:
    ours, theirs = await link_pair(kind, tmp)
    world = World(load_boat_config(None), Home(37.9838, 23.7275), seed)
    peer = FlightController(world, theirs, params=fc_params)
    connection = FcConnection(ours, fc or FcSettings())
    source = FcSource(connection)
    sink_side = ServoSink(connection, servo) if servo is not None else None
    recording = RecordingSink()
    tasks: list[asyncio.Task[object]] = [
        asyncio.ensure_future(peer.run()),
        asyncio.ensure_future(source.run(recording)),
    ]
    if sink_side is not None:
        tasks.append(asyncio.ensure_future(sink_side.run()))
    try:
        yield FcRig(peer, connection, source, sink_side, recording, theirs, tasks)
    finally:
        if sink_side is not None:
            sink_side.close()
        source.close()
        peer.stop()
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        theirs.close()
