"""One contract, every sample source (the specification in drivers/sources.py).

Each entry of `SOURCES` opens a source with its far end (the simulator's socket, a
flight controller's serial line, an ESC on a CAN bus), and says what the far end
sends: honest traffic, item by item with the samples each must yield, and hostile
traffic. Every test runs on each entry, so a new source is one more entry.
"""

from __future__ import annotations

import asyncio
import itertools
import math
import time
from collections.abc import Awaitable, Callable, Coroutine
from dataclasses import dataclass
from typing import Any, TypeVar

import dronecan
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from drivers.can import BusConfig, CanBus, CanNode, DroneCanSettings, NodeIdentity, open_dronecan
from drivers.fc import FcConnection, FcSettings, FcSource
from drivers.hil import BATTERY_STATUS, HIL_GPS, HIL_SENSOR, RPM
from drivers.hil_link import HilSink, HilSource
from drivers.links import Faults, LoopbackLink
from drivers.mavlink import Encoder
from drivers.nmea import NmeaSource
from drivers.samples import ActuatorCommand, GpsFix, ImuSample, MagSample
from drivers.sources import Sample, SampleBatch, SampleSource, measurement
from sitl.config import load_boat_config
from sitl.link import FrameEncoder
from sitl.world import Home, World

HOME = Home(37.9838, 23.7275, 0.0)
T = TypeVar("T")
WAIT_S = 5.0


class Collector:
    """A SampleSink that records what it is given; its clock is set by the test."""

    def __init__(self, now_usec: int = 10_000_000) -> None:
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
class Opened:
    source: SampleSource
    send: Callable[[Any], None]  # one item of traffic from the far end
    close: Callable[[], None]  # the far end and whatever the source does not own


@dataclass
class Case:
    open: Callable[[], Awaitable[Opened]]
    honest: Callable[[], list[tuple[Any, dict[str, int]]]]  # items, samples each yields
    hostile: Callable[[], list[Any]]
    drives_clock: bool = False


# --- the simulator's HIL frames ------------------------------------------------------------------


async def _hil_open() -> Opened:
    link, peer = LoopbackLink.pair()
    source = HilSource(link, HilSink(link, Encoder(1, 1), lockstep=True))  # type: ignore[arg-type]
    return Opened(source, peer.send, peer.close)


def _hil_honest() -> list[tuple[Any, dict[str, int]]]:
    world = World(load_boat_config(), HOME, seed=5)
    frames = FrameEncoder(1, 51)
    items = []
    for _ in range(100):  # 3 s
        frame = world.advance(ActuatorCommand(0, 0, 0, 0), 30_000)
        counts = {"imu": len(frame.imu), "mag": len(frame.mag), "gps": len(frame.gps),
                  "rpm": len(frame.rpm), "battery": len(frame.battery)}  # fmt: skip
        items.append((frames.encode(frame), counts))
    return items


def _hil_hostile() -> list[Any]:
    enc = Encoder(1, 51)
    nan, inf = math.nan, math.inf
    return [
        b"\x00" * 40,
        enc.pack(HIL_SENSOR, (40_000, nan, 0, -9.8, inf, 0, 0, 0.2, 0, 0.4, 0, 0, 0, 0, 0x1FF, 0)),
        enc.pack(HIL_SENSOR, (10**15, *([0.0] * 13), 0, 0)),
        enc.pack(HIL_GPS, (40_000, 0, 0, 0, 65535, 65535, 0, 0, 0, 0, 65535, 3, 9, 0, 0)),
        enc.pack(RPM, (nan, 0.0)),
        # A battery report without a voltage (cell 0 UINT16_MAX) reads nothing of the pack.
        enc.pack(BATTERY_STATUS, (-1, -1, 0x7FFF, *[65535] * 10, -1, 0, 1, 1, -1, *[0] * 8)),
        enc.pack(HIL_SENSOR, (50_000, 0, 0, -9.8, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0x007, 0)),
    ]


# --- ESC status on a CAN bus ---------------------------------------------------------------------

EscStatus = dronecan.uavcan.equipment.esc.Status
_channels = itertools.count()


async def _can_open() -> Opened:
    channel = f"jetpilot-source-contract-{next(_channels)}-{time.monotonic_ns()}"
    sink, source = open_dronecan(DroneCanSettings(interface="virtual", channel=channel))
    esc = CanNode(CanBus.open(BusConfig("virtual", channel)), NodeIdentity(60, "org.test.esc"))

    def close() -> None:
        sink.close()
        esc.close()

    return Opened(source, lambda status: esc.broadcast(status), close)


def _can_honest() -> list[tuple[Any, dict[str, int]]]:
    return [
        (EscStatus(voltage=11.5, current=6.0, temperature=313.15, rpm=3000 + i, esc_index=i % 2),
         {"rpm": 1, "esc": 1})
        for i in range(40)
    ]  # fmt: skip


def _can_hostile() -> list[Any]:
    """Reports with nothing usable: a slot we do not drive, or a reverse RPM (refused for the
    RPM loop) together with a voltage or current that cannot be (refused as telemetry)."""
    nan, inf = float("nan"), float("inf")
    return [
        EscStatus(voltage=11.5, current=6.0, rpm=4000, esc_index=7),
        EscStatus(voltage=nan, current=6.0, rpm=-5000, esc_index=0),
        EscStatus(voltage=11.5, current=inf, rpm=-1, esc_index=1),
        EscStatus(voltage=1e9, current=-1e9, rpm=-(2**17), esc_index=1),
    ]


# --- a flight controller's MAVLink streams -------------------------------------------------------

_FC = Encoder(1, 1)  # the flight controller's ids
_FC_HEARTBEAT = mav.MAVLink_heartbeat_message(
    mav.MAV_TYPE_SURFACE_BOAT, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 1, 4, mav.MAV_STATE_STANDBY, 3)


async def _fc_open() -> Opened:
    link, peer = LoopbackLink.pair("fc", Faults(fragment=True), seed=9)  # a byte stream
    source = FcSource(FcConnection(link, FcSettings()))
    return Opened(source, peer.send, peer.close)


def _fc_honest() -> list[tuple[Any, dict[str, int]]]:
    items: list[tuple[Any, dict[str, int]]] = [(_FC.encode(_FC_HEARTBEAT), {})]
    for i in range(40):  # 0.8 s of RAW_IMU at 50 Hz, GPS at 5 Hz
        t = 5_000_000 + i * 20_000
        imu = mav.MAVLink_raw_imu_message(t, 10, -5, -1000, 1, 2, 3, 250, 10, 400, 0, 4500)
        items.append((_FC.encode(imu), {"imu": 1, "mag": 1}))
        if i % 10 == 9:
            gps = mav.MAVLink_gps_raw_int_message(t, 3, 379838000, 237275000, 5000, 80, 120,
                                                  150, 4500, 10)  # fmt: skip
            items.append((_FC.encode(gps), {"gps": 1}))
    return items


def _fc_hostile() -> list[Any]:
    nan = math.nan
    return [
        b"\xfd\x20garbage that is not a packet\x00",
        _FC.encode(mav.MAVLink_highres_imu_message(5_100_000, nan, 0, -9.8, 0, 0, 0, 0, 0, 0,
                                                   0, 0, 0, 0, 0x3F, 0)),
        _FC.encode(mav.MAVLink_raw_imu_message(5_100_000, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)),
        _FC.encode(mav.MAVLink_gps_raw_int_message(5_100_000, 3, 0, 0, 0, 80, 80, 0, 0, 9)),
        _FC.encode(mav.MAVLink_raw_imu_message(10**17, 0, 0, -1000, 0, 0, 0, 0, 0, 0, 0, 0)),
        # Another system's telemetry on the same cable.
        Encoder(7, 1).encode(mav.MAVLink_raw_imu_message(5_100_000, 0, 0, -1000, 0, 0, 0, 0, 0,
                                                         0, 0, 0)),
    ]


# --- an NMEA GPS and GPS compass ------------------------------------------------------------------


def _nmea(body: str) -> bytes:
    checksum = 0
    for ch in body.encode():
        checksum ^= ch
    return f"${body}*{checksum:02X}\r\n".encode()


async def _nmea_open() -> Opened:
    link, peer = LoopbackLink.pair("nmea", Faults(fragment=True), seed=4)
    return Opened(NmeaSource(link), peer.send, peer.close)


def _nmea_honest() -> list[tuple[Any, dict[str, int]]]:
    items: list[tuple[Any, dict[str, int]]] = []
    for i in range(40):
        items.append((_nmea(f"GPRMC,1200{i:02d},A,3759.0280,N,02343.6500,E,5.0,90.0,160826,,"),
                      {"gps": 1}))  # fmt: skip
        items.append((_nmea(f"HEHDT,{90 + i * 0.1:.1f},T"), {"heading": 1}))
    return items


def _nmea_hostile() -> list[Any]:
    return [
        b"# a comment line\r\n",
        b"59.0280,N,02343.6500,E,5.0,90.0*00\r\n",  # the tail of a line, joined mid-way
        _nmea("GPRMC,120000,A,3759.0280,N,02343.6500,E,5.0,90.0,160826,,")[:-5] + b"00\r\n",
        _nmea("GPGLC,9960,,,,,,,,,,,,"),
        _nmea("GPRMC,120000,A,3759.0280,N,02343.6500,E,nan,90.0,160826,,"),
        _nmea("HEHDT,inf,T"),
        _nmea("QQRMC,120000,A,3759.0280,N,02343.6500,E,5.0,90.0,160826,,"),
    ]


SOURCES: dict[str, Case] = {
    "hil": Case(_hil_open, _hil_honest, _hil_hostile, drives_clock=True),
    "dronecan": Case(_can_open, _can_honest, _can_hostile),
    "fc": Case(_fc_open, _fc_honest, _fc_hostile),
    "nmea": Case(_nmea_open, _nmea_honest, _nmea_hostile),
}


@pytest.fixture(params=sorted(SOURCES))
def case(request: pytest.FixtureRequest) -> Case:
    return SOURCES[request.param]


async def feed(case: Case, items: list[Any], expected_samples: int) -> tuple[Collector, Opened]:
    """Run the source, send `items` from its far end, and wait (bounded) for the samples."""
    opened = await case.open()
    sink = Collector()
    task = asyncio.create_task(opened.source.run(sink))
    await asyncio.sleep(0)
    try:
        for item in items:
            opened.send(item)
            await asyncio.sleep(0)
        deadline = time.monotonic() + WAIT_S
        while len(sink.samples) < expected_samples and time.monotonic() < deadline:
            await asyncio.sleep(0.002)
    finally:
        opened.source.close()
        await asyncio.wait_for(task, WAIT_S)  # run() ends once closed
        opened.close()
    return sink, opened


def run(coro: Coroutine[Any, Any, T]) -> T:
    return asyncio.run(asyncio.wait_for(coro, 30.0))


def total(items: list[tuple[Any, dict[str, int]]]) -> dict[str, int]:
    counts: dict[str, int] = {}
    for _, each in items:
        for kind, n in each.items():
            counts[kind] = counts.get(kind, 0) + n
    return {kind: n for kind, n in counts.items() if n}


def test_honest_traffic_yields_every_sample_in_time_order_on_the_vehicle_clock(
    case: Case,
) -> None:
    items = case.honest()
    expected = total(items)
    sink, _ = run(feed(case, [item for item, _ in items], sum(expected.values())))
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
    items = case.honest()
    hostile = case.hostile()
    traffic = [*[i for i, _ in items[:20]], *hostile * 3, *[i for i, _ in items[20:40]]]
    expected = sum(total(items[:40]).values())
    sink, opened = run(feed(case, traffic, expected))
    assert len(sink.samples) == expected  # the honest ones, all of them, and only them
    for sample in sink.samples:
        for name in sample.__slots__:  # type: ignore[union-attr]
            value = getattr(sample, name)
            values = value if isinstance(value, tuple) else (value,)
            assert all(math.isfinite(v) for v in values if isinstance(v, float)), sample
    assert sum(opened.source.counters.values()) >= len(hostile)
    events = opened.source.take_events()
    assert len(events) == len(set(events)), events  # each kind said once
    assert all("\n" not in line for line in events)
    gps = [s for s in sink.samples if isinstance(s, GpsFix)]
    assert all(-90 <= g.lat_deg <= 90 and -180 <= g.lon_deg <= 180 for g in gps)


def test_no_sample_is_stamped_far_from_the_vehicle_clock(case: Case) -> None:
    items = case.honest()
    traffic = [*[i for i, _ in items[:10]], *case.hostile(), *[i for i, _ in items[10:20]]]
    sink, _ = run(feed(case, traffic, sum(total(items[:20]).values())))
    times = [s.time_usec for s in sink.samples]
    assert times and max(times) - min(times) < 10_000_000  # nothing from a stamp years away
    assert max(times) <= sink.now + 50_000


def test_it_notes_when_it_last_delivered(case: Case) -> None:
    items = case.honest()[:5]
    before = time.monotonic()
    _, opened = run(feed(case, [i for i, _ in items], sum(total(items).values())))
    assert opened.source.last_sample_wall >= before
