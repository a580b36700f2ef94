"""Cost of the estimator's calls: microseconds per on_imu, on_mag, on_gps and nav_state.

Feeds a boat circling at 1.5 m/s with noisy sensors (IMU 100 Hz, magnetometer
50 Hz, GPS 5 Hz) and times each call. Prints median and p99 per call, and the
worst 10 ms cycle (IMU + magnetometer + GPS + nav_state) against the 1 ms
control-cycle budget.

    .venv/bin/python bench/estimator.py [--seconds 120]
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
BUDGET_US = 1000.0


def _timed(into: list[float], call: Callable[[], object]) -> float:
    start = time.perf_counter_ns()
    call()
    elapsed = (time.perf_counter_ns() - start) / 1000.0
    into.append(elapsed)
    return elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=120.0, help="simulated seconds to feed")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    origin = LocalFrame(37.9838, 23.7275)
    est = Estimator(EstimatorConfig(), origin)
    speed, rate = 1.5, 0.1
    costs: dict[str, list[float]] = {"on_imu": [], "on_mag": [], "on_gps": [], "nav_state": []}
    cycles: list[float] = []
    n = round(args.seconds * 100)
    for i in range(n):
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
        cycle = _timed(costs["on_imu"], partial(est.on_imu, imu))
        if i % 2 == 0:
            cycle += _timed(costs["on_mag"], partial(est.on_mag, mag))
        if i % 20 == 0:
            cycle += _timed(costs["on_gps"], partial(est.on_gps, gps))
        cycles.append(cycle + _timed(costs["nav_state"], est.nav_state))
    for name, values in costs.items():
        a = np.array(values[10:])  # the first calls warm caches up
        print(f"{name:10s} median {np.median(a):6.1f} us   p99 {np.percentile(a, 99):6.1f} us"
              f"   calls {len(a)}")  # fmt: skip
    c = np.array(cycles[10:])
    print(f"cycle      median {np.median(c):6.1f} us   p99 {np.percentile(c, 99):6.1f} us"
          f"   max {c.max():6.1f} us")  # fmt: skip
    print(f"p99 cycle / 1 ms budget: {np.percentile(c, 99) / BUDGET_US:.3f}")
    print(f"counters: {est.counters}")


if __name__ == "__main__":
    main()
