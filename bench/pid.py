"""Nanoseconds per PID update: our two forms against simple-pid, same input, one run.

simple-pid is what a user would otherwise pick. It is given an explicit dt on
each call so that it reads no clock, the fairest comparison to ours. Goal: at
least 3x faster per update than simple-pid.

    .venv/bin/python bench/pid.py [--updates N] [--repeats R]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from simple_pid import PID as SimplePID

from autopilot.control.pid import PositionalPID, VelocityPID

TS = 0.03


def _best_ns(run, pairs: list[tuple[float, float]], repeats: int) -> float:
    """Best-of-`repeats` nanoseconds per sample of run(pairs)."""
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter_ns()
        run(pairs)
        best = min(best, (time.perf_counter_ns() - start) / len(pairs))
    return best


def _ours(pid: PositionalPID | VelocityPID):
    def run(pairs: list[tuple[float, float]]) -> None:
        update = pid.update
        for r, c in pairs:
            update(r, c)

    return run


def _simple(pid: SimplePID):
    # simple-pid takes its setpoint as an attribute and dt as a keyword: its
    # natural call, inlined in the loop so that it pays no wrapper of ours.
    def run(pairs: list[tuple[float, float]]) -> None:
        for r, c in pairs:
            pid.setpoint = r
            pid(c, dt=TS)

    return run


def _empty(pairs: list[tuple[float, float]]) -> None:
    """The loop and its unpacking alone: the overhead every contestant pays."""
    total = 0.0
    for r, _c in pairs:
        total += r


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--updates", type=int, default=200_000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()

    rng = np.random.default_rng(1)
    setpoints = [float(x) for x in np.repeat(rng.uniform(-1, 1, args.updates // 100 + 1), 100)]
    setpoints = setpoints[: args.updates]
    measurements = [float(x) for x in rng.normal(0.0, 0.5, args.updates)]

    positional = PositionalPID(2.0, 1.0, 0.1, TS, output_limits=(-1.0, 1.0))
    velocity = VelocityPID(2.0, 1.0, 0.1, TS, output_limits=(-1.0, 1.0))
    simple = SimplePID(2.0, 1.0, 0.1, setpoint=0.0, sample_time=None, output_limits=(-1.0, 1.0))

    pairs = list(zip(setpoints, measurements, strict=True))
    overhead = _best_ns(_empty, pairs, args.repeats)
    ns = {
        "PositionalPID (eq. 30)": _best_ns(_ours(positional), pairs, args.repeats),
        "VelocityPID (eq. 37)": _best_ns(_ours(velocity), pairs, args.repeats),
        "simple-pid 2.x": _best_ns(_simple(simple), pairs, args.repeats),
    }
    print(f"{args.updates} updates, best of {args.repeats}; loop overhead {overhead:.0f} ns")
    print(f"{'controller':26} {'ns/update':>10} {'net ns':>8}")
    for name, value in ns.items():
        print(f"{name:26} {value:10.0f} {value - overhead:8.0f}")
    base = ns["simple-pid 2.x"]
    for name in ("PositionalPID (eq. 30)", "VelocityPID (eq. 37)"):
        print(
            f"ratio simple-pid / {name}: {base / ns[name]:.2f}x "
            f"(net of loop overhead: {(base - overhead) / (ns[name] - overhead):.2f}x)"
        )


if __name__ == "__main__":
    main()
