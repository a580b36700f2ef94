"""DroneCAN across real processes on python-can's udp_multicast interface.

- our node in this process, `python -m drivers.can monitor` in another: it lists the
  node (name, health, uptime) and the command rates (about 4 s);
- the tools' errors are one line with exit 2 (about 1 s);
- the square mission flown end to end with both processes `--actuators dronecan` on
  udp_multicast, twice, against the HIL run (70-120 s here: the bus round trip per
  frame makes the run ~8x real time instead of ~60x).

Each test has a multicast port of its own (the group's port is the channel's
`:PORT`), so test runs of several people on one machine do not hear each other.
"""

from __future__ import annotations

import asyncio
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from drivers.can import DroneCanSettings, open_dronecan
from drivers.samples import ActuatorCommand

ROOT = Path(__file__).resolve().parents[1]
GROUP = "239.74.163.2"
ENV = dict(os.environ, PYTHONPATH=str(ROOT))


def multicast_channel() -> str:
    """A port no one else uses now (a bound UDP port's number, released)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("", 0))
        port = sock.getsockname()[1]
    return f"{GROUP}:{port}"


@pytest.mark.timeout(60)
def test_the_monitor_in_another_process_lists_our_node_and_its_rates() -> None:
    ch = multicast_channel()
    settings = DroneCanSettings(interface="udp_multicast", channel=ch, node_id=21)
    sink, source = open_dronecan(settings)
    monitor = subprocess.Popen(
        [sys.executable, "-m", "drivers.can", "monitor", "--can-interface", "udp_multicast",
         "--can-channel", ch, "--duration", "3", "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT, env=ENV,
    )  # fmt: skip

    async def main() -> None:
        runner = asyncio.ensure_future(sink.run())
        deadline = time.monotonic() + 30
        while monitor.poll() is None and time.monotonic() < deadline:
            sink.command(ActuatorCommand(0, 0.0, 0.0, 0.0), False)
            await asyncio.sleep(0.1)
        runner.cancel()

    try:
        asyncio.run(main())
        out, err = monitor.communicate(timeout=10)
    finally:
        sink.close()
        source.close()
        if monitor.poll() is None:
            monitor.kill()
    assert monitor.returncode == 0, err
    seen = json.loads(out)
    nodes = {n["node_id"]: n for n in seen["nodes"]}
    ours = nodes[21]
    assert ours["name"] == "org.jetpilot.autopilot"
    assert ours["mode"] == "OPERATIONAL" and ours["health"] in ("OK", "WARNING")
    assert ours["uptime_s"] >= 1
    rates = ours["rates_hz"]
    assert 40 <= rates["uavcan.equipment.esc.RawCommand"] <= 60
    assert 40 <= rates["uavcan.equipment.actuator.ArrayCommand"] <= 60
    assert 0.5 <= rates["uavcan.protocol.NodeStatus"] <= 1.5


@pytest.mark.timeout(60)
@pytest.mark.parametrize(
    ("args", "reason"),
    [
        (["monitor", "--can-interface", "nope", "--can-channel", "x", "--duration", "1"],
         "unknown CAN interface 'nope'"),
        (["esc-test", "--can-interface", "socketcan", "--can-channel", "can-missing-7",
          "--countdown", "0"], "cannot open CAN bus socketcan:can-missing-7"),
        (["esc-test", "--can-interface", "virtual", "--can-channel", "x", "--throttle", "0.9"],
         "--throttle: at most 0.3"),
        (["monitor", "--can-interface", "virtual"], "--can-channel"),
    ],
)  # fmt: skip
def test_the_tools_say_a_users_mistake_in_one_line_with_exit_2(
    args: list[str], reason: str
) -> None:
    proc = subprocess.run([sys.executable, "-m", "drivers.can", *args], capture_output=True,
                          text=True, timeout=30, cwd=ROOT, env=ENV)  # fmt: skip
    assert proc.returncode == 2
    assert reason in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr


def run_square(work_dir: Path, can_channel: str | None) -> dict[str, Any]:
    extra = ["--can-channel", can_channel] if can_channel else []
    proc = subprocess.run(
        [sys.executable, "-m", "sitl.scenario", str(ROOT / "configs/scenarios/square.toml"),
         "--json", "--work-dir", str(work_dir), *extra],
        capture_output=True, text=True, timeout=280, cwd=ROOT, env=ENV,
    )  # fmt: skip
    assert proc.returncode == 0, f"{proc.stdout[-500:]} {proc.stderr[-2000:]}"
    result: dict[str, Any] = json.loads(proc.stdout)
    return result


@pytest.mark.timeout(600)
def test_the_square_over_can_matches_the_hil_run_and_is_deterministic(tmp_path: Path) -> None:
    hil = run_square(tmp_path / "hil", None)
    first = run_square(tmp_path / "can1", multicast_channel())
    second = run_square(tmp_path / "can2", multicast_channel())
    for run in (first, second):
        assert run["mission_complete"] and run["waypoints_reached"] == run["waypoints_total"]
        # The bus quantises the commands (RawCommand int14, ArrayCommand float16).
        assert abs(run["cross_track_rms_m"] - hil["cross_track_rms_m"]) <= 0.2, (run, hil)
    rows_a = Path(first["truth_csv"]).read_text().splitlines()
    rows_b = Path(second["truth_csv"]).read_text().splitlines()
    common = min(len(rows_a), len(rows_b))
    assert int(rows_a[common - 1].split(",")[0]) >= first["sim_time_s"] * 1e6
    assert rows_a[:common] == rows_b[:common], "the truth differs between two runs over CAN"
    sitl_out = (tmp_path / "can1" / "sitl.out").read_text()
    assert "no sync mark" not in sitl_out and "motor stopped" not in sitl_out, sitl_out[-2000:]
