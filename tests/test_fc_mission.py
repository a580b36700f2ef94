"""The flight-controller path end to end, in real time, with the real processes.

- A two-leg mission (configs/scenarios/two_legs.toml) flown through the simulator as a
  flight controller on a pseudo-terminal, the autopilot on its serial side with
  `--sensors fc --actuators servo`: every waypoint, and a cross-track RMS within 1.5x of
  the same scenario flown in lockstep over HIL, both scored from the truth alone
  (`sitl.fc_run.track_metrics`). About 40 s: 25 s of real-time flight, 15 s of HIL.
- The cable pulled and put back under a running autopilot: said once each way, the
  failsafe acting in between, the streams back after. About 12 s.
"""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys
from pathlib import Path

from fc_peer import until

from drivers.links.pty import PtyLink
from sitl.config import load_boat_config
from sitl.fc import FlightController
from sitl.fc_run import Chain, fly, track_metrics
from sitl.launch import Process
from sitl.world import Home, World

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "configs" / "scenarios" / "two_legs.toml"
WAYPOINTS = [(20.0, 0.0), (20.0, 20.0)]


def test_a_two_leg_mission_flown_through_the_flight_controller_path(tmp_path: Path) -> None:
    hil_dir = tmp_path / "hil"
    hil = subprocess.run(
        [sys.executable, "-m", "sitl.scenario", str(SCENARIO), "--json", "--work-dir",
         str(hil_dir)], cwd=ROOT, capture_output=True, text=True, timeout=180, check=True,
    )  # fmt: skip
    hil_json = json.loads(hil.stdout)
    assert hil_json["mission_complete"]
    hil_metrics = track_metrics(hil_dir / "truth.csv", WAYPOINTS, 2.0)
    result = asyncio.run(fly(Chain(tmp_path / "fc", [], SCENARIO), SCENARIO))
    figures = (f"FC path {result['cross_track_rms_m']} m (max {result['cross_track_max_m']}), "
               f"HIL {hil_metrics['cross_track_rms_m']} m (max "
               f"{hil_metrics['cross_track_max_m']}; its scenario JSON "
               f"{hil_json['cross_track_rms_m']} m)")  # fmt: skip
    print(figures)
    assert "failure" not in result, result
    assert result["mission_complete"] and result["waypoints_reached"] == 2, result
    assert result["cross_track_rms_m"] <= 1.5 * hil_metrics["cross_track_rms_m"], figures
    assert result["exit_codes"] == [0, 0]


def test_the_cable_pulled_and_put_back_under_a_running_autopilot(tmp_path: Path) -> None:
    tty, out = tmp_path / "ttyFC", tmp_path / "autopilot.out"

    async def scenario() -> str:
        world = World(load_boat_config(None), Home(37.9838, 23.7275), 3)
        link = await PtyLink.open(f"pty:{tty}")
        fc = FlightController(world, link)
        task = asyncio.ensure_future(fc.run())
        autopilot = Process("autopilot", [
            "-m", "autopilot", "--sensors", "fc", "--fc", f"{tty}:115200", "--actuators",
            "servo", "--log-dir", str(tmp_path / "logs"), "--gcs", "udpout:127.0.0.1:9"], out)
        try:
            # Running: home set (the failsafes run from then on), the IMU streaming a while.
            await until(lambda: "RAW_IMU" in fc.streams and "Home set" in _read(out), 30.0)
            sent = fc.stats.sent
            await until(lambda: fc.stats.sent > sent + 50 and fc.stats.overrides > 20)
            fc.stop()
            link.close()  # the cable is out: the data stops, the device vanishes
            await task
            await until(lambda: "device lost" in _read(out), 10.0)
            await until(lambda: "IMU silent" in _read(out), 10.0)
            link = await PtyLink.open(f"pty:{tty}")  # plugged back in: a fresh boot
            fc = FlightController(world, link)
            task = asyncio.ensure_future(fc.run())
            await until(lambda: "device back" in _read(out), 10.0)
            overrides = fc.stats.overrides
            await until(lambda: fc.stats.overrides > overrides + 20, 10.0)
            await until(lambda: "IMU data back" in _read(out), 10.0)
            assert autopilot.returncode is None  # no crash
        finally:
            code = autopilot.stop()
            fc.stop()
            await asyncio.gather(task, return_exceptions=True)
            link.close()
        assert code == 0
        return _read(out)

    text = asyncio.run(asyncio.wait_for(scenario(), 90.0))
    assert text.count("device lost") == 1 and text.count("device back") == 1, text
    lost, back = text.index("device lost"), text.index("device back")
    assert lost < text.index("Failsafe: IMU silent") < back  # the failsafe acted while out
    assert text.index("rebooted") > text.index("device back")  # a fresh boot, noticed
    assert "Traceback" not in text


def _read(path: Path) -> str:
    return path.read_text(encoding="utf-8", errors="replace") if path.exists() else ""

