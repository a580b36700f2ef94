"""DroneCAN command sets (RawCommand + ArrayCommand) per second, sustained with none lost.

`python bench/can.py` prints, for python-can's `virtual` and `udp_multicast`
interfaces, the highest rate of the ladder at which a listener node decoded every
set sent for a second (goal: >= 1,000 per second, twenty times what the jets need),
and the cost of encoding one set with the dronecan package (DSDL pack and the
transfer layer's frames) in microseconds. The listener runs in the same process
on its own bus (its reader thread shares the GIL with the sender: a lower bound
for two processes). For the record, the dronecan package's own python-can driver
is tried on the same buses: it calls `flush_tx_buffer()`, which they lack.
"""

from __future__ import annotations

import sys
from pathlib import Path

# This file is named can.py: python-can's `can` must not resolve to it.
_HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]
sys.path.insert(0, str(_HERE.parent))

import asyncio  # noqa: E402
import socket  # noqa: E402
import time  # noqa: E402

import dronecan  # noqa: E402

from drivers.can import BusConfig, CanBus, CanNode, DroneCanSettings  # noqa: E402
from drivers.can.node import NodeIdentity  # noqa: E402
from drivers.can.sink import DroneCanSink  # noqa: E402
from drivers.samples import ActuatorCommand  # noqa: E402

RawCommand = dronecan.uavcan.equipment.esc.RawCommand
ArrayCommand = dronecan.uavcan.equipment.actuator.ArrayCommand
LADDER = (250, 500, 1000, 2000, 4000)
SECONDS = 1.0


def channel(interface: str, n: int) -> str:
    if interface == "virtual":
        return f"bench-{n}"
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("", 0))
        return f"239.74.163.2:{sock.getsockname()[1]}"


def encode_cost_us(fresh: bool, n: int = 3000) -> float:
    """One set to frames: the sink's messages filled in place (candidate), or new dronecan
    messages built for each set (baseline)."""
    from dronecan import transport

    from drivers.can.sink import fresh_messages

    settings = DroneCanSettings(interface="virtual", channel="bench-encode")
    bus = CanBus.open(BusConfig("virtual", "bench-encode"))
    sink = DroneCanSink(CanNode(bus, NodeIdentity(10, "org.bench")), settings)
    start = time.perf_counter()
    for i in range(n):
        if fresh:
            sink._raw, sink._servos = fresh_messages(settings)
        raw, servos = sink.encode(ActuatorCommand(i, (i % 100) / 100, 0.3, 0.0))
        for payload in (raw, servos):
            transport.Transfer(payload=payload, source_node_id=10, transfer_id=i & 31,
                               transfer_priority=8).to_frames()  # fmt: skip
    cost = (time.perf_counter() - start) / n * 1e6
    sink.close()
    return cost


async def sustained(interface: str, rate: int, n: int) -> tuple[int, int, float]:
    """Sets sent at `rate` for SECONDS, sets the listener decoded whole, the rate reached."""
    ch = channel(interface, n)
    sender = CanNode(CanBus.open(BusConfig(interface, ch)), NodeIdentity(10, "org.bench.tx"))
    receiver = CanNode(CanBus.open(BusConfig(interface, ch)), NodeIdentity(11, "org.bench.rx"))
    got = {"raw": 0, "array": 0}
    receiver.subscribe(RawCommand, lambda m, s, t: got.__setitem__("raw", got["raw"] + 1))
    receiver.subscribe(ArrayCommand, lambda m, s, t: got.__setitem__("array", got["array"] + 1))
    receiver.attach(asyncio.get_running_loop())
    sink = DroneCanSink(sender, DroneCanSettings(interface=interface, channel=ch))
    total = round(rate * SECONDS)
    start = time.perf_counter()
    for i in range(total):
        raw, servos = sink.encode(ActuatorCommand(i, (i % 100) / 100, 0.3, 0.0))
        sender.broadcast(raw, 8)
        sender.broadcast(servos, 8)
        ahead = (i + 1) / rate - (time.perf_counter() - start)
        if ahead > 0:
            await asyncio.sleep(ahead)
        elif i % 64 == 0:
            await asyncio.sleep(0)
    reached = total / (time.perf_counter() - start)
    deadline = time.monotonic() + 2.0
    while min(got.values()) < total and time.monotonic() < deadline:
        await asyncio.sleep(0.01)
    receiver.process_pending()
    sender.close()
    receiver.close()
    return total, min(got.values()), reached


def dronecan_own_driver(interface: str) -> str:
    from dronecan.driver.python_can import PythonCAN

    ch = channel(interface, 99)
    kwargs = {"bustype": interface, "bitrate": None}
    try:
        driver = PythonCAN(ch.split(":")[0] if interface == "udp_multicast" else ch, **kwargs)
    except Exception as exc:  # the baseline as it is, whatever it raises
        return f"cannot open: {type(exc).__name__}"
    driver.send(0x1040A0A, bytes([0, 0, 0, 0xC0]), extended=True)
    time.sleep(0.3)
    try:
        driver.receive(0.1)  # the writer thread's failure comes back here
        verdict = "sent"
    except Exception as exc:
        verdict = f"fails: {type(exc).__name__} from flush_tx_buffer"
    driver.close()
    return verdict


async def main() -> None:
    baseline, candidate = encode_cost_us(fresh=True), encode_cost_us(fresh=False)
    print(f"encode one set (RawCommand + ArrayCommand, DSDL and frames): baseline (new "
          f"messages) {baseline:.1f} us, candidate (filled in place) {candidate:.1f} us, "
          f"ratio {baseline / candidate:.2f}")  # fmt: skip
    n = 0
    for interface in ("virtual", "udp_multicast"):
        best = 0
        for rate in LADDER:
            n += 1
            sent, decoded, reached = await sustained(interface, rate, n)
            lost = sent - decoded
            print(f"{interface:14} {rate:5d} sets/s asked, {reached:6.0f} reached: "
                  f"{decoded}/{sent} decoded, {lost} lost")  # fmt: skip
            if lost == 0 and reached >= 0.95 * rate:
                best = rate
            else:
                break
        print(f"{interface:14} sustained with none lost: {best} sets/s "
              f"({best / 50:.0f}x the 50 Hz the jets need)")  # fmt: skip
        print(f"{interface:14} baseline, the dronecan package's own python-can driver: "
              f"{dronecan_own_driver(interface)}")  # fmt: skip


if __name__ == "__main__":
    asyncio.run(main())
