"""Links and the flight-controller path: messages per second, and the latency a sample sees.

1. Throughput: 20,000 RAW_IMU packets (41 bytes each) from one end of a link to the
   other, parsed as a stream, as fast as the link takes them (the sender waits while
   the link refuses, or while 256 are in flight): an in-process loopback (the
   baseline), a pseudo-terminal read as a serial port (pyserial-asyncio-fast, the
   FC's cable here), and TCP on 127.0.0.1.
   Printed as messages per second and each against the loopback.
2. The FC path's added latency: the simulator as a flight controller (`python -m sitl
   --as-fc`, a process) on a pty; the autopilot (`autopilot.app.Autopilot`, in this
   process, so it can be timed) with `--sensors fc --actuators servo` on the serial
   side. For each RC_CHANNELS_OVERRIDE a control tick sent, the age of the newest RAW_IMU
   it was computed from (the sample that caused it), plus the pty's one-way transit
   measured in part 1 twice (the sample's way in and the override's way out). p50 and
   p99 at CTRL_TS 0.03 (the default: ticks every 30 ms, samples every 20 ms) and 0.02 (a
   tick per sample), each with the ticks on their plain grid (the baseline,
   `[links] tick_with_imu = false`) and with each tick run right after its IMU sample
   (the default), against the goal of p99 under 20 ms.

    .venv/bin/python bench/links.py [--messages N] [--seconds S]
"""

from __future__ import annotations

import argparse
import asyncio
import bisect
import subprocess
import sys
import tempfile
import time
from collections.abc import Awaitable, Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # bench/sitl.py would shadow the sitl package

import numpy as np  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402

from autopilot.app import Autopilot  # noqa: E402
from autopilot.config import load_config  # noqa: E402
from autopilot.params import Params  # noqa: E402
from drivers.links import Link, LoopbackLink  # noqa: E402
from drivers.links.pty import PtyLink  # noqa: E402
from drivers.links.serial import SerialLink  # noqa: E402
from drivers.links.tcp import TcpClientLink, TcpServerLink  # noqa: E402
from drivers.mavlink import Encoder, Parser, RawPacket  # noqa: E402

GOAL_P99_MS = 20.0
WINDOW = 256  # packets in flight at most, sender to parser
RAW_IMU = mav.MAVLink_raw_imu_message(1, 10, 20, -1000, 1, 2, 3, 300, 0, 400, 0, 4500)


async def _loopback(tmp: Path) -> tuple[Link, Link]:
    return LoopbackLink.pair("bench")


async def _pty(tmp: Path) -> tuple[Link, Link]:
    far = await PtyLink.open(f"pty:{tmp / 'ttyBench'}")
    return far, await SerialLink.open(f"{tmp / 'ttyBench'}:115200")


async def _tcp(tmp: Path) -> tuple[Link, Link]:
    server = await TcpServerLink.open("tcpin:127.0.0.1:0")
    client = await TcpClientLink.open(f"tcp:127.0.0.1:{server.local_address[1]}")
    while not server.peers or not client.up:
        await asyncio.sleep(0.001)
    return client, server


async def throughput(
    make: Callable[[Path], Awaitable[tuple[Link, Link]]], count: int
) -> tuple[float, float]:
    """(messages per second, median one-way transit in ms of single messages)."""
    with tempfile.TemporaryDirectory() as tmp:
        sender, receiver = await make(Path(tmp))
        packet = Encoder(1, 1).encode(RAW_IMU)
        parser = Parser(stream=receiver.stream)
        got = 0

        async def receive(until: int) -> None:
            nonlocal got
            while got < until:
                chunk = await receiver.recv(5.0)
                if chunk is None:
                    raise RuntimeError("the link went quiet")
                got += len(parser.feed_raw(chunk))

        reader = asyncio.ensure_future(receive(count))
        started = time.perf_counter()
        for sent in range(count):
            # A window of packets in flight: a receiving queue is bounded and drops past it.
            while sent - got > WINDOW or not sender.send(packet):
                await asyncio.sleep(0)
        await reader
        rate = count / (time.perf_counter() - started)
        transits = []
        for _ in range(200):  # one at a time: the transit of a lone packet
            target = got + 1
            sent_at = time.perf_counter()
            sender.send(packet)
            await receive(target)
            transits.append(time.perf_counter() - sent_at)
        sender.close()
        receiver.close()
        return rate, float(np.median(transits)) * 1e3


async def fc_path_latency(seconds: float, ctrl_ts: float, with_imu: bool) -> np.ndarray:
    """Milliseconds from each RAW_IMU's arrival to the first tick's override after it."""
    with tempfile.TemporaryDirectory() as tmp:
        tty = Path(tmp) / "ttyFC"
        sim = subprocess.Popen([sys.executable, "-m", "sitl", "--as-fc", "--connect",
                                f"pty:{tty}"], cwd=ROOT, stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)  # fmt: skip
        try:
            while not tty.exists():
                await asyncio.sleep(0.02)
            config = load_config(overrides={"sensors": "fc", "actuators": "servo",
                                            "fc": f"{tty}:115200", "tick_with_imu": with_imu,
                                            "gcs": ["udpout:127.0.0.1:9"]})  # fmt: skip
            params = Params(overrides={**config.params, "CTRL_TS": ctrl_ts})
            autopilot = Autopilot(config, params, Path(tmp))
            await autopilot.open()
            assert autopilot.fc is not None
            arrivals: list[float] = []
            ticks: list[float] = []

            def on_packets(packets: list[RawPacket]) -> None:
                now = time.perf_counter()
                arrivals.extend(now for p in packets if p.spec.name == "RAW_IMU")

            autopilot.fc.listeners.insert(0, on_packets)  # before the source: on arrival
            (servo,) = autopilot.sinks
            command = servo.command

            def timed(cmd: object, armed: bool) -> None:
                command(cmd, armed)  # type: ignore[arg-type]
                ticks.append(time.perf_counter())  # the override is on the wire now

            servo.command = timed  # type: ignore[method-assign]
            stop = asyncio.Event()
            running = asyncio.ensure_future(autopilot.run(stop))
            await asyncio.sleep(2.0)  # connected, streams asked for and flowing
            first = len(arrivals)
            await asyncio.sleep(seconds)
            stop.set()
            await running
        finally:
            sim.terminate()
            sim.wait(10)
        # Each command is caused by the newest sample it was computed from: its latency is
        # that sample's age when the command left.
        latencies = []
        start = arrivals[first] if first < len(arrivals) else float("inf")
        for tick in ticks:
            i = bisect.bisect_right(arrivals, tick) - 1
            if tick >= start and i >= 0:
                latencies.append((tick - arrivals[i]) * 1e3)
        return np.array(latencies)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--messages", type=int, default=20_000)
    parser.add_argument("--seconds", type=float, default=10.0)
    args = parser.parse_args()
    rates: dict[str, tuple[float, float]] = {}
    for name, make in (("loopback", _loopback), ("pty serial", _pty), ("tcp", _tcp)):
        rates[name] = asyncio.run(throughput(make, args.messages))
    base = rates["loopback"][0]
    print(f"throughput, {args.messages} RAW_IMU packets of {len(Encoder(1, 1).encode(RAW_IMU))} "
          "bytes:")  # fmt: skip
    for name, (rate, transit) in rates.items():
        print(f"  {name:10s} {rate:9.0f} msg/s  ({rate / base:5.2f} x loopback)  "
              f"one packet's transit {transit:.3f} ms")  # fmt: skip
    transit_ms = rates["pty serial"][1]
    print(f"FC path latency over a pty, {args.seconds:g} s (IMU at 50 Hz; + 2 x {transit_ms:.3f} "
          "ms of pty transit):")  # fmt: skip
    for ctrl_ts in (0.03, 0.02):
        p99s = {}
        for with_imu in (False, True):
            ms = asyncio.run(fc_path_latency(args.seconds, ctrl_ts, with_imu)) + 2 * transit_ms
            p50, p99 = np.percentile(ms, [50, 99])
            p99s[with_imu] = p99
            how = "run with its IMU sample" if with_imu else "on the plain grid      "
            verdict = "meets" if p99 < GOAL_P99_MS else "misses"
            print(f"  CTRL_TS {ctrl_ts:.2f} s, ticks {how}: p50 {p50:6.2f} ms  p99 {p99:6.2f} "
                  f"ms  ({len(ms)} commands; {verdict} p99 < {GOAL_P99_MS:g} ms)")  # fmt: skip
        print(f"  CTRL_TS {ctrl_ts:.2f} s: p99 with the IMU / on the grid: "
              f"{p99s[True] / p99s[False]:.2f}")


if __name__ == "__main__":
    main()
