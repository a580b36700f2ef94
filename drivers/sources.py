"""The sample-source seam: whatever turns a link's or a bus's traffic into samples.

A source (the simulator's HIL frames, a flight controller's MAVLink streams, an
NMEA GPS, DroneCAN ESC status, a log) decodes at the edge into the values of
`drivers.samples`, stamps each on the vehicle clock and hands them over in
batches to a `SampleSink` (the control runner). Its contract, which
`tests/test_source_contract.py` checks on every source:

- `await run(sink)` reads until `close()`; it never raises for what arrives
  (bad bytes, NaN, absurd values, a sensor that stops): that is counted in
  `counters` by kind and said once in `take_events()`, and the rest goes on.
  Only a bug raises.
- Every sample handed over is finite, in range and stamped on the vehicle clock
  (`sink.now_usec()`'s time base), never ahead of it by more than the source's
  own latency allowance; a sample that cannot be stamped (its source's clock
  jumped, went back, or never synchronised) is refused and counted.
- Batches hold the samples that arrived together, in time order.
- `last_sample_wall` is the monotonic time the last sample was handed over: the
  host's watchdogs (the sinks' fallback to safe values) read it.
- A source that drives the vehicle clock (the simulator in SITL) sets
  `SampleBatch.clock_usec`: the vehicle time the batch brings the clock to.
  Every other source leaves it None and the clock runs on its own.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol, TypeAlias

from drivers.samples import (
    BatterySample,
    EscTelemetry,
    GpsFix,
    HeadingSample,
    ImuSample,
    MagSample,
    PressureSample,
    RpmSample,
)

Sample: TypeAlias = (
    ImuSample
    | MagSample
    | GpsFix
    | RpmSample
    | HeadingSample
    | PressureSample
    | BatterySample
    | EscTelemetry
)

# What each sample measures: the names a config uses to say which source feeds what.
MEASUREMENTS: dict[type, str] = {
    ImuSample: "imu",
    MagSample: "mag",
    GpsFix: "gps",
    RpmSample: "rpm",
    HeadingSample: "heading",
    PressureSample: "pressure",
    BatterySample: "battery",
    EscTelemetry: "esc",
}


def measurement(sample: Sample) -> str:
    return MEASUREMENTS[type(sample)]


@dataclass(slots=True)
class SampleBatch:
    """Samples that arrived together, in time order, on the vehicle clock."""

    source: str  # the source's name, which the config's routes refer to
    samples: Sequence[Sample] = ()
    clock_usec: int | None = None  # set only by a source that drives the vehicle clock


class SampleSink(Protocol):
    """Where a source delivers: the control runner."""

    def now_usec(self) -> int:
        """The vehicle clock, to stamp samples on."""
        ...

    def deliver(self, batch: SampleBatch) -> None: ...


class SampleSource(Protocol):
    name: str
    last_sample_wall: float  # monotonic time of the last sample handed over (for watchdogs)

    async def run(self, sink: SampleSink) -> None: ...

    def close(self) -> None: ...

    @property
    def counters(self) -> dict[str, int]:
        """Samples decoded and refused, by kind (stable keys, e.g. "gps", "imu_nonfinite")."""
        ...

    def take_events(self) -> list[str]:
        """One line per new condition since the last call (first bad input of a kind, a
        device lost or back, a reboot of the source noticed)."""
        ...


@dataclass
class SourceReport:
    """Counters and once-said lines, for sources to keep their bookkeeping in one way."""

    counters: dict[str, int] = field(default_factory=dict)
    events: list[str] = field(default_factory=list)
    _said: set[str] = field(default_factory=set)

    def count(self, kind: str, n: int = 1) -> None:
        self.counters[kind] = self.counters.get(kind, 0) + n

    def refuse(self, kind: str, line: str) -> None:
        """Count a refusal of `kind` and say `line` the first time that kind happens."""
        self.count(kind)
        self.say_once(kind, line)

    def say_once(self, kind: str, line: str) -> None:
        if kind not in self._said:
            self._said.add(kind)
            self.events.append(line)

    def take_events(self) -> list[str]:
        events, self.events = self.events, []
        return events
