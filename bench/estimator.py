"""Cost of the estimator's calls: microseconds per on_imu, on_mag, on_gps, nav_state, health.

Feeds a boat circling at 1.5 m/s with noisy sensors (IMU 100 Hz, magnetometer
50 Hz, GPS 5 Hz) in 30 ms frames, as the autopilot sees them in lockstep with
the simulator: each frame brings 3 IMU samples (with the magnetometer on every
other one and a fix on every 20th), then one control tick reads nav_state and
health. Prints median and p99 per call, and the cost of a whole frame,
measured and as the sum of medians (3 on_imu + 1.5 on_mag + 0.15 on_gps
+ nav_state + health), against the estimator's 35 us share of the frame.
The host is shared, so the feed is repeated and the run with the cheapest
median frame is shown, with the spread over runs.

    .venv/bin/python bench/estimator.py [--seconds 120] [--runs 3]
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable
from functools import partial

import numpy as np

from autopilot.estimation import Estimator, EstimatorConfig
from drivers.geo import LocalFrame
from drivers.samples import GpsFix, ImuSample, MagSample

G = 9.80665
FRAME_BUDGET_US = 35.0  # the estimator's share of the autopilot's ~100 us per 30 ms frame
FRAME_CALLS = {"on_imu": 3.0, "on_mag": 1.5, "on_gps": 0.15, "nav_state": 1.0, "health": 1.0}
WARM_UP_FRAMES = 10  # the first calls warm caches up


def _timed(into: list[float], call: Callable[[], object]) -> float:
    start = time.perf_counter_ns()
    call()
    elapsed = (time.perf_counter_ns() - start) / 1000.0
    into.append(elapsed)
    return elapsed


def feed(seconds: float) -> tuple[dict[str, np.ndarray], np.ndarray, Estimator]:
    """Per-call costs and per-frame costs (us) of one run."""
    rng = np.random.default_rng(0)
    origin = LocalFrame(37.9838, 23.7275)
    est = Estimator(EstimatorConfig(), origin)
    speed, rate = 1.5, 0.1
    costs: dict[str, list[float]] = {name: [] for name in FRAME_CALLS}
    frames: list[float] = []
    frame = 0.0
    for i in range(round(seconds * 100)):
        t = i * 0.01
        t_usec = 1_000_000 + i * 10_000
        yaw = rate * t
        accel = (rng.normal(0, 0.03), speed * rate + rng.normal(0, 0.03), -G + rng.normal(0, 0.03))
        imu = ImuSample(t_usec, accel, (rng.normal(0, 0.003), rng.normal(0, 0.003), rate + 0.01))
        mag = MagSample(t_usec, (0.25 * math.cos(yaw), -0.25 * math.sin(yaw), 0.4))
        radius = speed / rate
        north, east = radius * math.sin(yaw), radius * (1 - math.cos(yaw))
        lat, lon, _ = origin.to_geodetic(north + rng.normal(0, 1.0), east + rng.normal(0, 1.0))
        gps = GpsFix(t_usec, lat, lon, 0.0, speed * math.cos(yaw), speed * math.sin(yaw), 0.0,
                     1.5, 3.0, 3, 10)  # fmt: skip
        frame += _timed(costs["on_imu"], partial(est.on_imu, imu))
        if i % 2 == 0:
            frame += _timed(costs["on_mag"], partial(est.on_mag, mag))
        if i % 20 == 0:
            frame += _timed(costs["on_gps"], partial(est.on_gps, gps))
        if i % 3 == 2:  # the frame's control tick and telemetry snapshot
            frame += _timed(costs["nav_state"], est.nav_state)
            frame += _timed(costs["health"], partial(est.health, t_usec))
            frames.append(frame)
            frame = 0.0
    skip = {name: round(WARM_UP_FRAMES * k) for name, k in FRAME_CALLS.items()}
    arrays = {name: np.array(values[skip[name] :]) for name, values in costs.items()}
    return arrays, np.array(frames[WARM_UP_FRAMES:]), est


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=120.0, help="simulated seconds to feed")
    parser.add_argument("--runs", type=int, default=3, help="repeat the feed, show the cheapest")
    args = parser.parse_args()
    runs = [feed(args.seconds) for _ in range(max(1, args.runs))]
    medians = [float(np.median(frames)) for _, frames, _ in runs]
    costs, frames, est = runs[int(np.argmin(medians))]
    for name, a in costs.items():
        print(f"{name:10s} median {np.median(a):6.1f} us   p99 {np.percentile(a, 99):6.1f} us"
              f"   calls {len(a)}")  # fmt: skip
    summed = sum(k * float(np.median(costs[name])) for name, k in FRAME_CALLS.items())
    print(f"frame      median {np.median(frames):6.1f} us   p99 {np.percentile(frames, 99):6.1f} us"
          f"   mean {frames.mean():6.1f} us   (runs' medians {min(medians):.1f}"
          f"..{max(medians):.1f} us)")  # fmt: skip
    print(f"frame as the sum of call medians: {summed:6.1f} us")
    print(f"median frame / {FRAME_BUDGET_US:g} us share: {np.median(frames) / FRAME_BUDGET_US:.2f}")
    print(f"counters: {est.counters}")


if __name__ == "__main__":
    main()
