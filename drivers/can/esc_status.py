"""`EscStatusSource`: the ESCs' `uavcan.equipment.esc.Status`, as samples on the vehicle clock.

Each status from an ESC in one of our RawCommand slots (`esc_indices`) becomes
an `RpmSample` (the jets share one shaft speed: each ESC's report is one
measurement of it, for the RPM loop) and an `EscTelemetry` (voltage, current,
temperature, for the ground station), stamped with the vehicle clock when it
arrives (esc.Status carries no time of its own).

What it refuses, counted by kind and said once: a status from a slot we do not
command (`esc_foreign_index`), a negative rpm (`esc_reverse`: the jets do not
turn backwards; the RPM is not delivered, the telemetry is), a voltage or
current that is not finite or is absurd (`esc_bad_power`: the telemetry is not
delivered, the RPM is).

Silence. An ESC slot that has not reported for `esc_silence_s` is said once
("ESC 1 silent ...") and turns our NodeStatus to WARNING; it delivers nothing,
so the vehicle's RPM goes stale and the RPM loop falls back to open loop (the
vehicle ignores an RPM older than 0.5 s). A report after that is said too.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from collections.abc import Callable
from typing import Any

import dronecan

from drivers.can.node import HEALTH_WARNING, CanNode
from drivers.can.settings import DroneCanSettings
from drivers.samples import EscTelemetry, RpmSample
from drivers.sources import SampleBatch, SampleSink, SourceReport

EscStatus = dronecan.uavcan.equipment.esc.Status
KELVIN = 273.15
MAX_VOLTAGE_V = 1000.0
MAX_CURRENT_A = 2000.0
CHECK_PERIOD_S = 0.05


class EscStatusSource:
    def __init__(
        self,
        node: CanNode,
        settings: DroneCanSettings,
        now_usec: Callable[[], int] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        """`now_usec` stamps samples (default: the sink's `now_usec` given to `run`)."""
        self.name = "dronecan"
        self.last_sample_wall = time.monotonic()
        self.node = node
        self.settings = settings
        self.report = SourceReport()
        self._now_usec = now_usec
        self._sink: SampleSink | None = None
        self._clock = clock
        self._started = clock()
        self._last_heard: dict[int, float] = {}
        self._silent: set[int] = set()
        self._closed = asyncio.Event()
        node.subscribe(EscStatus, self._on_status)

    @property
    def counters(self) -> dict[str, int]:
        return dict(self.report.counters)

    def take_events(self) -> list[str]:
        return self.report.take_events()

    def silent(self) -> set[int]:
        """The ESC slots currently reported silent."""
        return set(self._silent)

    # --- input -----------------------------------------------------------------------------

    def _on_status(self, status: Any, source: int, arrival: float) -> None:
        index = int(status.esc_index)
        if index not in self.settings.esc_indices:
            self.report.refuse("esc_foreign_index",
                               f"dronecan: esc.Status from node {source} for slot {index}, "
                               f"which we do not command; ignored")  # fmt: skip
            return
        self._last_heard[index] = arrival
        if index in self._silent:
            self._silent.discard(index)
            self.report.events.append(f"dronecan: ESC {index} (node {source}) reports again")
            self._health()
        sink = self._sink
        if sink is None:
            return  # not running yet: nothing to stamp the samples on
        now = self._now_usec() if self._now_usec is not None else sink.now_usec()
        samples: list[Any] = []
        rpm = float(status.rpm)
        if rpm < 0.0:
            self.report.refuse("esc_reverse", f"dronecan: ESC {index} reports {rpm:.0f} rpm "
                                              f"(reverse); RPM not used")  # fmt: skip
        else:
            samples.append(RpmSample(now, rpm))
            self.report.count("rpm")
        voltage, current = float(status.voltage), float(status.current)
        temperature = float(status.temperature)
        if not (math.isfinite(voltage) and 0.0 <= voltage <= MAX_VOLTAGE_V
                and math.isfinite(current) and abs(current) <= MAX_CURRENT_A):  # fmt: skip
            self.report.refuse("esc_bad_power", f"dronecan: ESC {index} reports {voltage} V, "
                                                f"{current} A; telemetry not used")  # fmt: skip
        else:
            known = math.isfinite(temperature) and temperature > 0.0
            celsius = temperature - KELVIN if known else math.nan
            samples.append(EscTelemetry(now, index, max(rpm, 0.0), voltage, current, celsius))
            self.report.count("esc")
        if samples:
            self.last_sample_wall = time.monotonic()
            sink.deliver(SampleBatch(self.name, samples))

    # --- silence ---------------------------------------------------------------------------

    def check(self, now: float | None = None) -> None:
        """Say which ESCs fell silent; `run` calls this every CHECK_PERIOD_S."""
        now = self._clock() if now is None else now
        timeout = self.settings.esc_silence_s
        for index in self.settings.esc_indices:
            heard = self._last_heard.get(index, self._started)
            if now - heard > timeout and index not in self._silent:
                self._silent.add(index)
                self.report.count("esc_silent")
                never = index not in self._last_heard
                self.report.events.append(
                    f"dronecan: ESC {index} silent for {now - heard:.1f} s"
                    f"{' (never heard)' if never else ''}; its RPM is not used"
                )
                self._health()

    def _health(self) -> None:
        self.node.set_condition("ESC silent", HEALTH_WARNING, bool(self._silent))

    async def run(self, sink: SampleSink) -> None:
        self._sink = sink
        self.node.attach(asyncio.get_running_loop())
        self._started = self._clock()
        closed = self._closed
        while not closed.is_set():
            self.node.process_pending()
            self.check()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(closed.wait(), CHECK_PERIOD_S)
        self._sink = None

    def close(self) -> None:
        """Stops `run`; the node (and its bus) belongs to the sink, which closes it."""
        self._closed.set()
