"""`python -m sitl --as-fc` as a process on a pseudo-terminal: a companion (our FcSource and
ServoSink over a serial link) asks for its streams and drives its jets with RC overrides.
About 5 s (the simulator's start, then 3 s of real time)."""

from __future__ import annotations

import asyncio
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from fc_peer import RecordingSink, until

from drivers.fc import FcSettings, ServoSettings, open_fc
from drivers.samples import ActuatorCommand, GpsFix, ImuSample
from drivers.tomlconfig import read_toml

ROOT = Path(__file__).resolve().parents[1]
NOZZLE_MAX_RAD = math.radians(read_toml(ROOT / "configs" / "boat.toml")["nozzle"]["max_angle_deg"])


def test_the_simulator_plays_a_flight_controller_over_a_pty(tmp_path: Path) -> None:
    tty, truth = tmp_path / "ttyFC", tmp_path / "truth.csv"
    sim = subprocess.Popen(
        [sys.executable, "-m", "sitl", "--as-fc", "--connect", f"pty:{tty}", "--duration", "30",
         "--truth", str(truth)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 30.0
        while not tty.exists():
            assert sim.poll() is None, sim.communicate()
            assert time.monotonic() < deadline, "no pty"
            time.sleep(0.05)
        events = asyncio.run(asyncio.wait_for(_companion(tty), 30.0))
    finally:
        sim.send_signal(signal.SIGINT)
        out, err = sim.communicate(timeout=20)
    assert sim.returncode == 0, err
    assert any("flight controller found: ArduPilot" in e for e in events)
    summary = out.strip().splitlines()[-1]
    fields = dict(part.split("=") for part in summary.split()[2:])
    assert int(fields["overrides"]) >= 40 and int(fields["overrides_refused"]) == 0
    rows = np.genfromtxt(truth, delimiter=",", names=True)
    driven = rows[np.abs(rows["nozzle_rad"] - 0.5 * NOZZLE_MAX_RAD) < 0.01]  # nozzle 0.5
    assert (driven["time_usec"][-1] - driven["time_usec"][0]) / 1e6 > 1.5
    assert driven["rpm"][-1] > 1000.0  # the motor at 0.6 spins the jet
    assert np.allclose(driven["bucket"], 0.0)
    assert rows["nozzle_rad"][-1] == 0.0  # after the companion's last, safe value


async def _companion(tty: Path) -> list[str]:
    source, servo = await open_fc(f"{tty}:115200", FcSettings(), ServoSettings())
    assert source is not None and servo is not None
    sink = RecordingSink()
    tasks = [asyncio.ensure_future(source.run(sink)), asyncio.ensure_future(servo.run())]
    try:
        await until(lambda: len(sink.samples(GpsFix)) >= 3, 10.0)
        assert len(sink.samples(ImuSample)) >= 10  # 50 Hz against GPS at 5 Hz
        started = time.monotonic()
        while time.monotonic() - started < 2.0:
            servo.command(ActuatorCommand(sink.now_usec(), 0.6, 0.5, 0.0), True)
            await asyncio.sleep(0.03)
        outputs: list[tuple[int, int]] = []
        source.connection.listeners.append(lambda packets: outputs.extend(
            (p.spec.unpack_args(p.payload)[2], p.spec.unpack_args(p.payload)[4])
            for p in packets if p.spec.name == "SERVO_OUTPUT_RAW"))  # fmt: skip
        tasks[1].cancel()
        servo.close()  # the last thing sent: the safe value, which the outputs then read
        await until(lambda: bool(outputs) and outputs[-1] == (1500, 1000), 5.0)
        settled = len(outputs) + 5  # half a second more: the nozzle servo travels back
        await until(lambda: len(outputs) >= settled, 5.0)
        return source.take_events()
    finally:
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        servo.close()
        source.close()
