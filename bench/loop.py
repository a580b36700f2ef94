"""The autopilot's control cycle and the scenario runner's speed.

1. Compute time of one control cycle, in-process: the estimator updates of one
   30 ms frame (3 IMU, the magnetometer, GPS when due), modes, guidance, both
   loops, the failsafes and the encoding of HIL_ACTUATOR_CONTROLS, flying the
   square mission on the simulator's physics (`sitl.world.World`, which is not
   timed). Printed as p50 and p99 in microseconds, and p99 over the 1 ms budget.
2. The square scenario (`python -m sitl.scenario configs/scenarios/square.toml`)
   end to end: its real-time factor from the first frame to the end, against the
   goal of 100x, and the process start-up before it.

    .venv/bin/python bench/loop.py [--seconds S] [--no-scenario]
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# bench/sitl.py would shadow the sitl package: the repository comes first.
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from autopilot.config import load_config  # noqa: E402
from autopilot.mission_items import NAV_WAYPOINT, MissionItem  # noqa: E402
from autopilot.modes import AUTO  # noqa: E402
from autopilot.params import Params  # noqa: E402
from autopilot.vehicle import Vehicle  # noqa: E402
from drivers.geo import LocalFrame  # noqa: E402
from drivers.hil import encode_actuators  # noqa: E402
from drivers.mavlink import Encoder  # noqa: E402
from drivers.samples import ActuatorCommand  # noqa: E402
from sitl.config import EnvironmentConfig, load_boat_config  # noqa: E402
from sitl.world import Home, World  # noqa: E402

HOME = Home(37.9838, 23.7275, 0.0)
BUDGET_US = 1000.0
GOAL_REALTIME = 100.0


def square_mission() -> list[MissionItem]:
    frame = LocalFrame(HOME.lat_deg, HOME.lon_deg)
    items = [MissionItem(0, NAV_WAYPOINT, 0, 0, 0, 0, 0, HOME.lat_deg, HOME.lon_deg, 0)]
    for seq, (n, e) in enumerate([(60, 0), (60, 60), (0, 60), (0, 0)], start=1):
        lat, lon, _ = frame.to_geodetic(n, e)
        items.append(MissionItem(seq, NAV_WAYPOINT, 3, 0, 0, 0, 0, lat, lon, 0))
    return items


def control_cycles(seconds: float) -> np.ndarray:
    """Microseconds per control cycle over `seconds` of simulated flight."""
    config = load_config()
    params = Params(overrides=dict(config.params))
    vehicle = Vehicle(params, config.estimator)
    world = World(
        load_boat_config(),
        HOME,
        seed=3,
        environment=EnvironmentConfig(current_speed_mps=0.3, current_towards_deg=90.0),
    )
    encoder = Encoder(1, 1)
    frame_usec = round(params["CTRL_TS"] * 1e6)
    command = ActuatorCommand(0, 0.0, 0.0, 0.0)
    timings: list[float] = []
    engaged = False
    vehicle.set_mission(square_mission())
    for _ in range(math.ceil(seconds / params["CTRL_TS"])):
        frame = world.advance(command, frame_usec)
        mags = {m.time_usec: m for m in frame.mag}
        started = time.perf_counter()
        for imu in frame.imu:
            vehicle.on_imu(imu)
            mag = mags.get(imu.time_usec)
            if mag is not None:
                vehicle.on_mag(mag)
        for fix in frame.gps:
            vehicle.on_gps(fix)
        for rpm in frame.rpm:
            vehicle.on_rpm(rpm)
        command = vehicle.tick(frame.time_usec)
        encode_actuators(encoder, command)
        elapsed = time.perf_counter() - started
        if engaged:
            timings.append(elapsed * 1e6)
        elif frame.time_usec > 15_000_000:
            if vehicle.arm(True, False) is None and vehicle.set_mode(AUTO) is None:
                engaged = True
            vehicle.drain_messages()
    return np.asarray(timings)


def scenario_realtime() -> dict[str, object]:
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "sitl.scenario",
            str(ROOT / "configs/scenarios/square.toml"),
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=ROOT,
    )
    if proc.returncode != 0:
        raise SystemExit(f"scenario failed: {proc.stderr.strip() or proc.stdout.strip()}")
    result: dict[str, object] = json.loads(proc.stdout)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=120.0, help="simulated flight to time")
    parser.add_argument("--no-scenario", action="store_true", help="skip the end-to-end run")
    args = parser.parse_args()
    cycles = control_cycles(args.seconds)
    p50, p99, worst = np.percentile(cycles, 50), np.percentile(cycles, 99), cycles.max()
    print(
        f"control cycle over {cycles.size} ticks in AUTO: p50 {p50:.0f} µs, "
        f"p99 {p99:.0f} µs, max {worst:.0f} µs"
    )
    print(f"ratio p99 / budget ({BUDGET_US:.0f} µs): {p99 / BUDGET_US:.3f} (goal < 1)")
    if not args.no_scenario:
        result = scenario_realtime()
        factor = float(result["realtime_factor"])  # type: ignore[arg-type]
        print(
            f"square scenario: {result['sim_time_s']} s simulated in {result['wall_time_s']} s "
            f"wall: {factor:.1f}x real time (after {result['startup_wall_s']} s of process "
            f"start-up); waypoints {result['waypoints_reached']}/"
            f"{result['waypoints_total']}, cross-track RMS {result['cross_track_rms_m']} m"
        )
        print(f"ratio real-time factor / goal ({GOAL_REALTIME:.0f}x): {factor / GOAL_REALTIME:.2f}")


if __name__ == "__main__":
    main()
