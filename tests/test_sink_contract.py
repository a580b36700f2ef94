"""One output-safety contract, every actuator sink (the specification in drivers/sinks.py).

Each entry of `SINKS` makes a sink and a probe that reads what its far end (the
simulator, a flight controller, an ESC) would apply now; every test runs on each.
"""

from __future__ import annotations

import asyncio
import itertools
import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import dronecan
import pytest

from drivers.can import BusConfig, CanBus, CanNode, DroneCanSettings, NodeIdentity, open_dronecan
from drivers.fc import FcConnection, FcSettings, ServoOutput, ServoSettings, ServoSink
from drivers.hil import decode_actuators
from drivers.hil_link import HilSink
from drivers.links import LoopbackLink
from drivers.mavlink import Encoder, Parser
from drivers.samples import ActuatorCommand
from drivers.sinks import GuardedSink, OutputLimits

RawCommand = dronecan.uavcan.equipment.esc.RawCommand
ArrayCommand = dronecan.uavcan.equipment.actuator.ArrayCommand


@dataclass
class Rig:
    sink: GuardedSink
    applied: Callable[[], ActuatorCommand | None]  # what the far end holds now
    cleanup: Callable[[], None] = lambda: None
    resolution: float = 1e-6  # the wire's: a float32, 14-bit ESC commands, float16 servos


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


_channels = itertools.count()


def _dronecan(limits: OutputLimits) -> Rig:
    """The sink on a virtual CAN bus, read back by a listener node with the dronecan package
    (the default servo mapping: unitless, nozzle -1..1 as is, bucket up -1 .. down +1)."""
    channel = f"jetpilot-sink-contract-{next(_channels)}-{time.monotonic_ns()}"
    sink, _source = open_dronecan(
        DroneCanSettings(interface="virtual", channel=channel), None, limits
    )
    listener = CanNode(CanBus.open(BusConfig("virtual", channel)), NodeIdentity(100, "org.test"))
    raw: list[list[int]] = []
    servos: list[dict[int, float]] = []
    listener.subscribe(RawCommand, lambda m, _s, _t: raw.append(list(m.cmd)))
    listener.subscribe(
        ArrayCommand,
        lambda m, _s, _t: servos.append({c.actuator_id: c.command_value for c in m.commands}),
    )

    def applied() -> ActuatorCommand | None:
        if not sink.closed:
            sink.check()  # the stream's turn: a set the bus budget held back goes out
        deadline = time.monotonic() + 2.0
        while len(servos) < sink.sets_sent and time.monotonic() < deadline:
            listener.process_pending()
            time.sleep(0.001)  # the virtual bus hands frames over on its reader thread
        if not raw or not servos:
            return None
        nozzle_id = sink.settings.nozzle_actuator_id
        bucket_id = sink.settings.bucket_actuator_id
        throttle = max(raw[-1]) / 8191
        return ActuatorCommand(0, throttle, servos[-1][nozzle_id], (servos[-1][bucket_id] + 1) / 2)

    return Rig(sink, applied, listener.close, resolution=2e-3)


def _servo(limits: OutputLimits) -> Rig:
    """RC_CHANNELS_OVERRIDE to a flight controller, read back into the command through the
    outputs' travel (drivers/fc/servo.py: trim is the safe pulse of each)."""
    link, peer = LoopbackLink.pair("fc")
    settings = ServoSettings()
    sink = ServoSink(FcConnection(link, FcSettings()), settings, limits)
    parser = Parser()
    held: list[ActuatorCommand] = []

    def unmap(output: ServoOutput, pulse: int) -> float:
        x = (pulse - output.trim_us) / (
            (output.max_us - output.trim_us) if pulse >= output.trim_us
            else (output.trim_us - output.min_us))  # fmt: skip
        return -x if output.reversed else x

    def applied() -> ActuatorCommand | None:
        while (data := peer.recv_nowait()) is not None:
            for raw in parser.feed_raw(data):
                if raw.spec.name == "RC_CHANNELS_OVERRIDE":
                    values = raw.spec.unpack_args(raw.payload)[2:]  # chan1_raw ... chan18_raw
                    held.append(ActuatorCommand(
                        0, unmap(settings.motor, values[settings.motor.channel - 1]),
                        unmap(settings.nozzle, values[settings.nozzle.channel - 1]),
                        unmap(settings.bucket, values[settings.bucket.channel - 1])))  # fmt: skip
        return held[-1] if held else None

    return Rig(sink, applied, peer.close, resolution=3e-3)  # 1 us in 400 us


SINKS: dict[str, Callable[[OutputLimits], Rig]] = {
    "hil": _hil, "dronecan": _dronecan, "servo": _servo,
}  # fmt: skip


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
        rig.cleanup()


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
    assert values(rig.applied()) == pytest.approx((0.6, -0.25, 0.5), abs=rig.resolution)
    rig.sink.command(ActuatorCommand(2000, 1.5, -2.0, math.nan), armed=True)
    assert values(rig.applied()) == pytest.approx((1.0, -1.0, 0.0), abs=rig.resolution)


def test_slew_limits_hold_in_the_commands_own_time(make: Callable[..., Rig]) -> None:
    rig = make(nozzle_per_s=1.0, throttle_up_per_s=2.0, bucket_per_s=4.0)
    rig.sink.command(ActuatorCommand(0, 0.0, 0.0, 0.0), armed=True)
    rig.sink.command(ActuatorCommand(100_000, 1.0, 1.0, 1.0), armed=True)  # 0.1 s later
    assert values(rig.applied()) == pytest.approx((0.2, 0.1, 0.4), abs=rig.resolution)
    rig.sink.command(ActuatorCommand(200_000, 0.0, 1.0, 1.0), armed=True)
    throttle, nozzle, _ = values(rig.applied())
    assert throttle == 0.0  # cutting the motor is never slowed down
    assert nozzle == pytest.approx(0.2, abs=rig.resolution)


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
    assert values(rig.applied()) == pytest.approx((0.5, 0.0, 0.0), abs=rig.resolution)
    assert "follow the control ticks again" in rig.sink.take_events()[0]


def test_silent_sensors_make_the_outputs_safe_even_while_ticks_go_on(
    make: Callable[..., Rig],
) -> None:
    rig = make()
    silence = [0.0]
    rig.sink.watch_source(lambda: silence[0])
    rig.sink.command(ActuatorCommand(1000, 0.8, 0.3, 0.0), armed=True)
    assert values(rig.applied()) == pytest.approx((0.8, 0.3, 0.0), abs=rig.resolution)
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
