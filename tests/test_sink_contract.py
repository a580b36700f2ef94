"""One output-safety contract, every actuator sink (the specification in drivers/sinks.py).

Each entry of `SINKS` makes a sink and a probe that reads what its far end (the
simulator, a flight controller, an ESC) would apply now; every test runs on each.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import pytest

from drivers.hil import decode_actuators
from drivers.hil_link import HilSink
from drivers.links import LoopbackLink
from drivers.mavlink import Encoder, Parser
from drivers.samples import ActuatorCommand
from drivers.sinks import GuardedSink, OutputLimits


@dataclass
class Rig:
    sink: GuardedSink
    applied: Callable[[], ActuatorCommand | None]  # what the far end holds now


def _hil(limits: OutputLimits) -> Rig:
    link, peer = LoopbackLink.pair()
    sink = HilSink(link, Encoder(1, 1), lockstep=False, limits=limits)
    parser = Parser()
    held: list[ActuatorCommand] = []

    def applied() -> ActuatorCommand | None:
        sink.answer(sink.answered_usec + 1)  # what a frame's answer would carry now
        while (data := peer.recv_nowait()) is not None:
            held.extend(decode_actuators(raw).command for raw in parser.feed_raw(data))
        return held[-1] if held else None

    return Rig(sink, applied)


SINKS: dict[str, Callable[[OutputLimits], Rig]] = {"hil": _hil}


@pytest.fixture(params=sorted(SINKS))
def make(request: pytest.FixtureRequest) -> Iterator[Callable[..., Rig]]:
    rigs: list[Rig] = []

    def factory(**limits: float) -> Rig:
        rig = SINKS[request.param](OutputLimits(**limits))
        rigs.append(rig)
        return rig

    yield factory
    for rig in rigs:
        rig.sink.close()


def values(command: ActuatorCommand | None) -> tuple[float, float, float]:
    assert command is not None
    return (command.throttle, command.nozzle, command.bucket)


SAFE = (0.0, 0.0, 0.0)


def test_disarmed_is_motor_zero_and_servos_at_trim(make: Callable[..., Rig]) -> None:
    rig = make()
    rig.sink.command(ActuatorCommand(1000, 0.8, 0.5, 1.0), armed=False)
    assert values(rig.applied()) == SAFE


def test_an_armed_command_passes_inside_its_ranges_and_nan_never_reaches_the_wire(
    make: Callable[..., Rig],
) -> None:
    rig = make()
    rig.sink.command(ActuatorCommand(1000, 0.6, -0.25, 0.5), armed=True)
    assert values(rig.applied()) == pytest.approx((0.6, -0.25, 0.5), abs=1e-6)
    rig.sink.command(ActuatorCommand(2000, 1.5, -2.0, math.nan), armed=True)
    assert values(rig.applied()) == pytest.approx((1.0, -1.0, 0.0), abs=1e-6)


def test_slew_limits_hold_in_the_commands_own_time(make: Callable[..., Rig]) -> None:
    rig = make(nozzle_per_s=1.0, throttle_up_per_s=2.0, bucket_per_s=4.0)
    rig.sink.command(ActuatorCommand(0, 0.0, 0.0, 0.0), armed=True)
    rig.sink.command(ActuatorCommand(100_000, 1.0, 1.0, 1.0), armed=True)  # 0.1 s later
    assert values(rig.applied()) == pytest.approx((0.2, 0.1, 0.4), abs=1e-6)
    rig.sink.command(ActuatorCommand(200_000, 0.0, 1.0, 1.0), armed=True)
    throttle, nozzle, _ = values(rig.applied())
    assert throttle == 0.0  # cutting the motor is never slowed down
    assert nozzle == pytest.approx(0.2, abs=1e-6)


def test_no_tick_for_stale_s_makes_the_outputs_safe_and_says_so_once(
    make: Callable[..., Rig],
) -> None:
    rig = make()
    rig.sink.command(ActuatorCommand(1000, 0.8, 0.3, 0.0), armed=True)
    later = time.monotonic() + rig.sink.guard.limits.stale_s + 0.1
    rig.sink.check(later)
    rig.sink.check(later + 0.1)
    assert values(rig.applied()) == SAFE
    events = rig.sink.take_events()
    assert len(events) == 1 and "no control tick" in events[0]
    rig.sink.command(ActuatorCommand(2000, 0.5, 0.0, 0.0), armed=True)
    assert values(rig.applied()) == pytest.approx((0.5, 0.0, 0.0))
    assert "follow the control ticks again" in rig.sink.take_events()[0]


def test_silent_sensors_make_the_outputs_safe_even_while_ticks_go_on(
    make: Callable[..., Rig],
) -> None:
    rig = make()
    silence = [0.0]
    rig.sink.watch_source(lambda: silence[0])
    rig.sink.command(ActuatorCommand(1000, 0.8, 0.3, 0.0), armed=True)
    assert values(rig.applied()) == pytest.approx((0.8, 0.3, 0.0))
    silence[0] = 1.0
    rig.sink.command(ActuatorCommand(2000, 0.8, 0.3, 0.0), armed=True)
    assert values(rig.applied()) == SAFE
    assert "no sensor data" in rig.sink.take_events()[0]


def test_close_sends_the_safe_value_last_and_is_idempotent(make: Callable[..., Rig]) -> None:
    rig = make()
    rig.sink.command(ActuatorCommand(1000, 0.9, 0.5, 0.0), armed=True)
    rig.sink.close()
    rig.sink.close()
    assert values(rig.applied()) == SAFE
    rig.sink.command(ActuatorCommand(2000, 0.9, 0.5, 0.0), armed=True)  # ignored once closed
    assert values(rig.applied()) == SAFE


def test_its_own_task_falls_back_within_half_a_second_of_the_last_tick(
    make: Callable[..., Rig],
) -> None:
    async def scenario() -> float:
        rig = make()
        task = asyncio.create_task(rig.sink.run())
        rig.sink.command(ActuatorCommand(1000, 0.9, 0.5, 0.0), armed=True)
        last_tick = time.monotonic()
        while values(rig.applied()) != SAFE:
            assert time.monotonic() - last_tick < 2.0
            await asyncio.sleep(0.01)
        task.cancel()
        return time.monotonic() - last_tick

    assert asyncio.run(asyncio.wait_for(scenario(), 5.0)) < 0.5
