"""How fast the simulator runs: physics alone, frame encoding, and the lockstep UDP link.

    .venv/bin/python bench/sitl.py [--sim-seconds S]

Prints simulated seconds per wall-clock second (the realtime factor) for
`World.advance` alone (best of 5) and for `python -m sitl --lockstep` against a
minimal peer in this process (the simulator runs in its own), answering every
frame with the fast codec (best of 3, all three printed): it checks and splits the
packets and reads only the time to answer. Goals: physics >= 2000x,
lockstep >= 200x. The goal's peer sleeps in recvfrom between frames; the same peer
polling its socket instead, as the autopilot does, shows what the kernel's wake-up
of a sleeping process costs.
"""

from __future__ import annotations

import argparse
import os
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from drivers.hil import HIL_SENSOR, encode_actuators  # noqa: E402
from drivers.mavlink import Encoder, Parser  # noqa: E402
from drivers.samples import ActuatorCommand  # noqa: E402
from sitl.cli import DEFAULT_HOME  # noqa: E402
from sitl.config import load_boat_config  # noqa: E402
from sitl.link import FrameEncoder  # noqa: E402
from sitl.world import World  # noqa: E402


def bench_physics(sim_seconds: float, repeats: int = 5) -> tuple[float, float, float]:
    """Best of `repeats` runs of World.advance (frames not kept, as in a real run): the
    realtime factor and the microseconds a frame; and the cost of encoding a frame."""
    config = load_boat_config()
    command = ActuatorCommand(0, 0.6, 0.3, 0.0)
    frames = round(sim_seconds / config.sim.frame_period_s)
    # The first frame of a process loads (or, with a cold cache, compiles) numba's code.
    World(config, DEFAULT_HOME, seed=1).advance(command, config.frame_period_usec)
    best = float("inf")
    for _ in range(repeats):
        world = World(config, DEFAULT_HOME, seed=1)
        advance, period = world.advance, config.frame_period_usec
        t0 = time.perf_counter()
        for _ in range(frames):
            advance(command, period)
        best = min(best, time.perf_counter() - t0)
    world = World(config, DEFAULT_HOME, seed=1)
    sample = [world.advance(command, config.frame_period_usec) for _ in range(200)]
    encoder = FrameEncoder(1, 1)
    t0 = time.perf_counter()
    for frame in sample:
        encoder.encode(frame)
    encode_us = (time.perf_counter() - t0) / len(sample) * 1e6
    return frames * config.sim.frame_period_s / best, best / frames * 1e6, encode_us


_TIME_USEC = struct.Struct("<Q")


def _poll_recvfrom(sock: socket.socket, timeout_s: float) -> tuple[bytes, Any]:
    """recvfrom without sleeping: the peer spins on a non-blocking socket."""
    deadline = time.perf_counter() + timeout_s
    while True:
        try:
            return sock.recvfrom(65536)
        except BlockingIOError:
            if time.perf_counter() > deadline:
                raise TimeoutError from None


def bench_lockstep(sim_seconds: float, polling_peer: bool = False) -> tuple[float, float, str]:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(10.0)
    if polling_peer:
        sock.setblocking(False)
    port = sock.getsockname()[1]
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sitl",
            "--lockstep",
            "--duration",
            str(sim_seconds),
            "--connect",
            f"udpout:127.0.0.1:{port}",
        ],
        cwd=ROOT,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    parser, encoder = Parser(), Encoder(1, 191)
    sensor_id = HIL_SENSOR.msgid
    frames = 0
    expected = round(sim_seconds / load_boat_config().sim.frame_period_s)
    started = None
    try:
        while frames < expected:
            try:
                data, addr = _poll_recvfrom(sock, 10.0) if polling_peer else sock.recvfrom(65536)
            except TimeoutError:
                break
            if started is None:
                started = time.perf_counter()
            # Minimal: the packets checked and split, then only the time the answer needs,
            # that of the last HIL_SENSOR (time_usec leads its payload).
            sensors = [raw.payload for raw in parser.feed_raw(data) if raw.spec.msgid == sensor_id]
            if not sensors:
                continue
            (t,) = _TIME_USEC.unpack_from(sensors[-1])
            sock.sendto(encode_actuators(encoder, ActuatorCommand(t, 0.6, 0.3, 0.0)), addr)
            frames += 1
        wall = time.perf_counter() - (started or time.perf_counter())
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
        sock.close()
    line = next((ln for ln in out.splitlines() if ln.startswith("sitl: frames=")), err.strip())
    return sim_seconds / wall, wall / max(frames, 1) * 1e6, line


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim-seconds", type=float, default=60.0, help="simulated time per figure")
    args = ap.parse_args()
    physics, frame_us, encode_us = bench_physics(args.sim_seconds)
    print(
        f"physics   World.advance alone:     {physics:8.0f}x real time (goal 2000x, "
        f"ratio {physics / 2000:.2f}), {frame_us:.1f} us per frame"
    )
    print(f"encode    one frame to a datagram: {encode_us:8.1f} us")
    # Best of 3: the round trip is mostly the kernel waking two processes, which
    # whatever else the machine does at the moment slows down.
    runs = [bench_lockstep(args.sim_seconds) for _ in range(3)]
    lockstep, per_frame_us, line = max(runs)
    print(
        f"lockstep  python -m sitl over UDP: {lockstep:8.0f}x real time, best of 3 (goal 200x, "
        f"ratio {lockstep / 200:.2f}), {per_frame_us:.0f} us per frame; "
        f"all: {', '.join(f'{r[0]:.0f}x' for r in runs)}"
    )
    print(f"          simulator's own summary: {line}")
    polled = [bench_lockstep(args.sim_seconds, polling_peer=True) for _ in range(3)]
    polled_rtf, polled_frame_us, _ = max(polled)
    print(
        f"          the same peer polling, not sleeping: {polled_rtf:.0f}x real time, best "
        f"of 3, {polled_frame_us:.0f} us per frame: its wake-up took "
        f"{per_frame_us - polled_frame_us:.0f} us of each frame"
    )


if __name__ == "__main__":
    main()
