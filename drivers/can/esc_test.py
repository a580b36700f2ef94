"""`python -m drivers.can esc-test`: spin the jets' ESCs at a low command, for a bench test.

For a boat on its trailer or a jet out of the water: after a warning and a
countdown (Ctrl-C stops it at any moment), the ESCs get RawCommand at the chosen
throttle for a few seconds, through the same `DroneCanSink` the autopilot uses
(so the stream, the slots and the safe set on the way out are the real ones),
while what the ESCs report is printed. Then zeros, and the bus is closed.
"""

from __future__ import annotations

import asyncio
import time
from typing import TextIO

from drivers.can.bus import CanBus
from drivers.can.esc_status import EscStatusSource
from drivers.can.node import CanNode, NodeIdentity
from drivers.can.settings import DroneCanSettings
from drivers.can.sink import DroneCanSink
from drivers.samples import ActuatorCommand, EscTelemetry
from drivers.sources import SampleBatch

MAX_TEST_THROTTLE = 0.3  # a bench test, not a run: above this, use the autopilot
MAX_TEST_S = 10.0
WARNING = (
    "WARNING: the jets' motors will turn. Keep hands, hair and loose cloth away from the "
    "intake and the nozzle; a waterjet run dry for long heats its seal: a few seconds only."
)


class _Printer:
    """The sample sink of the test: prints what the ESCs report, once a second each."""

    def __init__(self, out: TextIO) -> None:
        self.out = out
        self.started = time.monotonic()
        self._last_print: dict[int, float] = {}

    def now_usec(self) -> int:
        return round((time.monotonic() - self.started) * 1e6)

    def deliver(self, batch: SampleBatch) -> None:
        for sample in batch.samples:
            if not isinstance(sample, EscTelemetry):
                continue
            now = time.monotonic()
            if now - self._last_print.get(sample.index, -1.0) >= 1.0:
                self._last_print[sample.index] = now
                print(f"  ESC {sample.index}: {sample.rpm:.0f} rpm, {sample.voltage_v:.1f} V, "
                      f"{sample.current_a:.1f} A", file=self.out, flush=True)  # fmt: skip


async def esc_test(settings: DroneCanSettings, throttle: float, seconds: float,
                   countdown_s: int, out: TextIO) -> int:  # fmt: skip
    from drivers.can import bus_config

    identity = NodeIdentity(settings.node_id, "org.jetpilot.esc_test")
    node = CanNode(CanBus.open(bus_config(settings)), identity)
    sink = DroneCanSink(node, settings)
    source = EscStatusSource(node, settings)
    printer = _Printer(out)
    tasks = [asyncio.ensure_future(sink.run()), asyncio.ensure_future(source.run(printer))]
    try:
        print(WARNING, file=out, flush=True)
        print(f"ESC slots {list(settings.esc_indices)} on {node.bus.config} at "
              f"{throttle:.2f} ({round(throttle * 8191)} of 8191) for {seconds:g} s, in:",
              file=out, flush=True)  # fmt: skip
        period = 1.0 / settings.rate_hz
        for left in range(countdown_s, 0, -1):
            print(f"  {left}... (Ctrl-C to stop)", file=out, flush=True)
            second = time.monotonic() + 1.0
            while time.monotonic() < second:  # disarmed: zeros, the servos at trim
                sink.command(ActuatorCommand(printer.now_usec(), 0.0, 0.0, 0.0), False)
                await asyncio.sleep(period)
        print("  spinning", file=out, flush=True)
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            sink.command(ActuatorCommand(printer.now_usec(), throttle, 0.0, 0.0), True)
            await asyncio.sleep(period)
        sink.command(ActuatorCommand(printer.now_usec(), 0.0, 0.0, 0.0), False)
        print("done: zeros sent", file=out, flush=True)
        for line in sink.take_events() + source.take_events():
            print(line, file=out, flush=True)
    finally:
        source.close()
        sink.close()  # the safe set last, on every way out (Ctrl-C too)
        for task in tasks:
            task.cancel()
    return 0
