"""DroneCAN on a real python-can bus: what the sink sends, bad traffic, ESC silence, the
simulator's ESC. Every frame is read back by a listener node that decodes it with the
dronecan package. In-process on the `virtual` interface (a channel per test), about 5 s.
"""

from __future__ import annotations

import asyncio
import itertools
import math
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from typing import Any

import can
import dronecan
import pytest
from dronecan import transport

from drivers.can import BusConfig, CanBus, CanError, CanNode, DroneCanSettings, open_dronecan
from drivers.can.node import HEALTH_ERROR, NodeIdentity
from drivers.can.sync import sync_mark
from drivers.samples import ActuatorCommand, EscTelemetry, RpmSample
from drivers.sources import SampleBatch
from drivers.tomlconfig import ConfigError
from sitl.can_nodes import SimCanActuators, SimCanOptions

pytestmark = pytest.mark.timeout(60)
RawCommand = dronecan.uavcan.equipment.esc.RawCommand
ArrayCommand = dronecan.uavcan.equipment.actuator.ArrayCommand
NodeStatus = dronecan.uavcan.protocol.NodeStatus
EscStatus = dronecan.uavcan.equipment.esc.Status
WAIT_S = 5.0
_channels = itertools.count()


def channel() -> str:
    return f"jetpilot-test-{next(_channels)}-{time.monotonic_ns()}"


@dataclass
class Heard:
    raw: list[tuple[float, list[int]]] = field(default_factory=list)
    servos: list[tuple[float, dict[int, tuple[int, float]]]] = field(default_factory=list)
    status: list[Any] = field(default_factory=list)


def listener(ch: str) -> tuple[CanNode, Heard]:
    """A node of the test's that decodes what our node sends (node id 100)."""
    node = CanNode(CanBus.open(BusConfig("virtual", ch)), NodeIdentity(100, "org.test.listener"))
    heard = Heard()
    node.subscribe(RawCommand, lambda m, s, t: heard.raw.append((t, list(m.cmd))))
    node.subscribe(ArrayCommand, lambda m, s, t: heard.servos.append(
        (t, {c.actuator_id: (c.command_type, c.command_value) for c in m.commands})))
    node.subscribe(NodeStatus, lambda m, s, t: heard.status.append((s, m)))
    return node, heard


async def until(condition: Callable[[], bool], *nodes: CanNode) -> None:
    deadline = time.monotonic() + WAIT_S
    while not condition():
        assert time.monotonic() < deadline, "condition not met in time"
        for node in nodes:
            node.process_pending()
        await asyncio.sleep(0.005)


def test_every_frame_decodes_to_the_command_given_zeros_disarmed_safe_when_stale_and_closed(
) -> None:
    ch = channel()
    settings = DroneCanSettings(interface="virtual", channel=ch, esc_indices=(3, 1))
    sink, source = open_dronecan(settings)
    node, heard = listener(ch)

    def last_set() -> tuple[list[int], dict[int, tuple[int, float]]]:
        return heard.raw[-1][1], heard.servos[-1][1]

    async def main() -> None:
        node.attach(asyncio.get_running_loop())
        runner = asyncio.ensure_future(sink.run())
        await until(lambda: any(s == 10 for s, _ in heard.status), node)  # NodeStatus present
        info = await node.request(dronecan.uavcan.protocol.GetNodeInfo.Request(), 10)
        assert bytes(info.name) == b"org.jetpilot.autopilot"

        sink.command(ActuatorCommand(1_000, 0.6, -0.4, 0.5), True)
        await until(lambda: bool(heard.servos) and heard.raw[-1][1] != [0, 0, 0, 0], node)
        raw, servos = last_set()
        assert raw == [0, round(0.6 * 8191), 0, round(0.6 * 8191)]  # both jets, slots 3 and 1
        assert servos[1] == (0, pytest.approx(-0.4, abs=1e-3))  # the nozzle, unitless
        assert servos[2] == (0, pytest.approx(0.0, abs=1e-3))  # bucket half down: -1..1 -> 0

        sink.command(ActuatorCommand(2_000, 0.6, -0.4, 0.5), False)
        await until(lambda: heard.raw[-1][1] == [0, 0, 0, 0], node)
        assert last_set()[1] == {1: (0, 0.0), 2: (0, -1.0)}  # trim: nozzle centred, bucket up

        sink.command(ActuatorCommand(3_000, 0.8, 0.2, 0.0), True)
        await until(lambda: heard.raw[-1][1][1] == round(0.8 * 8191), node)
        count = len(heard.raw)
        sink.check(now=time.monotonic() + 1.0)  # no tick for longer than stale_s
        await until(lambda: len(heard.raw) > count, node)
        assert last_set() == ([0, 0, 0, 0], {1: (0, 0.0), 2: (0, -1.0)})
        assert any("no control tick" in line for line in sink.take_events())

        sink.command(ActuatorCommand(4_000, 0.8, 0.2, 0.0), True)
        await until(lambda: heard.raw[-1][1][1] == round(0.8 * 8191), node)
        sink.close()
        source.close()
        await until(lambda: heard.raw[-1][1] == [0, 0, 0, 0], node)
        assert last_set()[1] == {1: (0, 0.0), 2: (0, -1.0)}  # the last word is the safe set
        runner.cancel()

    try:
        asyncio.run(main())
    finally:
        sink.close()
        node.close()


def test_radians_servos_and_the_settings_refuse_bad_values_in_one_line() -> None:
    s = DroneCanSettings(servo_units="radians", nozzle_min=-0.5, nozzle_trim=0.05,
                         nozzle_max=0.5, bucket_up=0.0, bucket_down=1.2)  # fmt: skip
    assert s.command_type == 1
    assert s.nozzle_value(1.0) == 0.5 and s.nozzle_value(-1.0) == -0.5
    assert s.nozzle_value(0.0) == 0.05 and s.bucket_value(1.0) == 1.2
    for nozzle in (-1.0, -0.3, 0.0, 0.7, 1.0):
        assert s.nozzle_from_value(s.nozzle_value(nozzle)) == pytest.approx(nozzle)
    for bad, reason in (({"node_id": 0}, "node_id"), ({"esc_indices": (1, 1)}, "esc_indices"),
                        ({"nozzle_max": 2.0}, "nozzle_max"), ({"rate_hz": math.nan}, "rate_hz"),
                        ({"servo_units": "degrees"}, "servo_units"),
                        ({"bucket_actuator_id": 1}, "must differ")):  # fmt: skip
        with pytest.raises(ConfigError, match=reason):
            replace(DroneCanSettings(), **bad)
    with pytest.raises(CanError, match="unknown CAN interface"):
        BusConfig("nope", "x")


class Flood:
    """A foreign node at a saturated 1 Mbit/s bus's rate, sending what a bus must survive:
    unknown data type ids, multi-frame transfers cut short, frames claiming our node id."""

    RATE_HZ = 7_000

    def __init__(self, ch: str, our_id: int) -> None:
        self.bus = can.Bus(interface="virtual", channel=ch)
        self.our_id = our_id
        self.stop = threading.Event()
        self.sent = 0
        self.thread = threading.Thread(target=self._run, daemon=True)

    def frames(self) -> Iterator[tuple[int, bytes]]:
        truncated = transport.Transfer(
            payload=ArrayCommand(commands=[dronecan.uavcan.equipment.actuator.Command(
                actuator_id=1, command_type=0, command_value=1.0)] * 4),
            source_node_id=77, transfer_id=0, transfer_priority=0).to_frames()  # fmt: skip
        claim = transport.Transfer(payload=NodeStatus(uptime_sec=5), source_node_id=self.our_id,
                                   transfer_id=3).to_frames()[0]  # fmt: skip
        for n in itertools.count():
            dtid = 30000 + n % 1000  # no such types
            yield (0 << 24) | (dtid << 8) | 77, bytes([n & 0xFF] * 7) + bytes([0xC0 | n & 0x1F])
            if n % 50 == 0:
                yield truncated[0].message_id, bytes(truncated[0].bytes)  # start, never the end
            if n % 500 == 0:
                yield claim.message_id, bytes(claim.bytes)

    def _run(self) -> None:
        start = time.monotonic()
        for can_id, data in self.frames():
            if self.stop.is_set():
                return
            self.bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=True))
            self.sent += 1
            ahead = self.sent / self.RATE_HZ - (time.monotonic() - start)
            if ahead > 0:
                time.sleep(ahead)

    def __enter__(self) -> Flood:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join(timeout=2)
        self.bus.shutdown()


def test_bad_traffic_flood_unknown_types_truncated_transfers_and_our_id_claimed() -> None:
    ch = channel()
    settings = DroneCanSettings(interface="virtual", channel=ch)
    sink, source = open_dronecan(settings)
    node, heard = listener(ch)
    period = 1.0 / settings.rate_hz

    async def main() -> None:
        node.attach(asyncio.get_running_loop())
        runner = asyncio.ensure_future(sink.run())
        sink.command(ActuatorCommand(0, 0.35, 0.1, 0.0), True)
        with Flood(ch, settings.node_id) as flood:
            start = time.monotonic()
            await asyncio.sleep(0.2)
            first = len(heard.raw)
            while time.monotonic() - start < 1.2:
                sink.command(ActuatorCommand(0, 0.35, 0.1, 0.0), True)  # ticks at 33 Hz
                await asyncio.sleep(0.03)
                node.process_pending()
            assert flood.sent > 5_000
        node.process_pending()
        stream = heard.raw[first:]
        gaps = [b[0] - a[0] for a, b in itertools.pairwise(stream)]
        assert max(gaps) <= 2 * period, f"a command was delayed past one period: {max(gaps)}"
        assert all(cmd == [round(0.35 * 8191)] * 2 for _, cmd in stream)
        assert all(servos == {1: (0, pytest.approx(0.1, abs=1e-3)), 2: (0, -1.0)}
                   for _, servos in heard.servos[first:])  # fmt: skip
        events = sink.take_events()
        assert any("uses our node id 10" in line for line in events), events
        assert sink.node.health == HEALTH_ERROR  # NodeStatus says it
        assert sink.node.report.counters["can_node_id_conflict"] >= 1
        runner.cancel()

    try:
        asyncio.run(main())
    finally:
        sink.close()
        source.close()
        node.close()


class Samples:
    """The runner's side of the seam: a clock and the batches delivered."""

    def __init__(self) -> None:
        self.batches: list[SampleBatch] = []

    def now_usec(self) -> int:
        return 42_000_000

    def deliver(self, batch: SampleBatch) -> None:
        self.batches.append(batch)

    def of(self, kind: type) -> list[Any]:
        return [s for b in self.batches for s in b.samples if isinstance(s, kind)]


def test_esc_status_is_rpm_and_telemetry_until_silence_is_said_and_rpm_stops() -> None:
    ch = channel()
    settings = DroneCanSettings(interface="virtual", channel=ch, esc_silence_s=0.2)
    sink, source = open_dronecan(settings)
    esc = CanNode(CanBus.open(BusConfig("virtual", ch)), NodeIdentity(60, "org.test.esc"))
    samples = Samples()

    def report(rpm: int) -> None:
        for slot in (0, 1):
            esc.broadcast(EscStatus(voltage=11.5, current=6.0, temperature=313.15, rpm=rpm,
                                    esc_index=slot))  # fmt: skip
        esc.broadcast(EscStatus(voltage=11.5, current=6.0, rpm=rpm, esc_index=7))  # not ours

    async def main() -> None:
        task = asyncio.ensure_future(source.run(samples))
        deadline = time.monotonic() + 0.6
        while time.monotonic() < deadline:
            report(4321)
            await asyncio.sleep(0.02)
        await until(lambda: len(samples.of(RpmSample)) >= 20)
        telemetry = samples.of(EscTelemetry)
        assert {t.index for t in telemetry} == {0, 1}
        assert telemetry[-1].voltage_v == 11.5 and telemetry[-1].current_a == 6.0
        assert telemetry[-1].temperature_c == pytest.approx(40.0, abs=0.25)  # float16
        assert all(s.rpm == 4321 and s.time_usec == 42_000_000 for s in samples.of(RpmSample))
        assert source.counters["esc_foreign_index"] >= 1
        source.take_events()
        silent_from = len(samples.of(RpmSample))
        await until(lambda: source.silent() == {0, 1})  # the ESCs stop reporting
        events = source.take_events()
        assert sum("silent" in line for line in events) == 2, events
        assert sink.node.health >= 1  # our NodeStatus: WARNING
        await asyncio.sleep(0.1)
        assert len(samples.of(RpmSample)) == silent_from  # no RPM delivered while silent
        report(1000)
        await until(lambda: not source.silent())
        assert any("reports again" in line for line in source.take_events())
        source.close()
        await task

    try:
        asyncio.run(main())
    finally:
        sink.close()
        esc.close()


def _esc_throttles(
    commanded: Callable[[int], bool], until_usec: int
) -> tuple[dict[int, float], Any]:
    """The simulator's ESC in lockstep on a virtual bus: a mark every 30 ms frame, a
    RawCommand before it in the frames `commanded` says; its throttle at each frame."""
    ch = channel()
    settings = DroneCanSettings(interface="virtual", channel=ch)
    sim = SimCanActuators.open(SimCanOptions(BusConfig("virtual", ch), settings))
    autopilot = CanNode(CanBus.open(BusConfig("virtual", ch)), NodeIdentity(10, "org.test.ap"))
    throttles: dict[int, float] = {}

    async def main() -> None:
        await sim.start()
        for t in range(30_000, until_usec, 30_000):
            if commanded(t):
                autopilot.broadcast(RawCommand(cmd=[4096, 4096]), 8)
            autopilot.broadcast(sync_mark(t), 31)
            throttles[t] = (await sim.lockstep_command(t)).throttle

    try:
        asyncio.run(main())
    finally:
        sim.close()
        autopilot.close()
    return throttles, sim


def test_the_simulators_esc_stops_its_motor_after_half_a_second_without_raw_command() -> None:
    """Simulated time: RawCommand until 0.3 s, then only the lockstep marks go on."""
    throttles, sim = _esc_throttles(lambda t: t <= 300_000, 1_200_000)
    assert sim.sync_late == 0
    assert throttles[300_000] == pytest.approx(4096 / 8191)
    assert all(throttles[t] == pytest.approx(4096 / 8191) for t in throttles if t <= 800_000)
    assert all(throttles[t] == 0.0 for t in throttles if t > 800_000)
    assert sim.esc.stopped


def test_the_simulators_esc_counts_its_timeout_from_power_up_not_from_time_zero(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """A first RawCommand heard a frame after the first marks is a late start, not a stop."""
    throttles, sim = _esc_throttles(lambda t: t >= 90_000, 300_000)
    assert throttles[30_000] == throttles[60_000] == 0.0  # still until commanded
    assert throttles[270_000] == pytest.approx(4096 / 8191)
    assert not sim.esc.stopped
    assert "motor stopped" not in capsys.readouterr().err
