"""Batches: the square through each harness, jobs per minute, Ray's cost per job.

    .venv/bin/python bench/batch.py [--runs N] [--jobs N]

1. The square scenario's realtime factor (simulated seconds per wall second, from
   the first frame) through the two-process harness (`python -m sitl.scenario`'s)
   and the in-process one, best of `--runs` each, side by side with the ratio;
   and each one's wall time per run including its start-up. Goal: 400x in-process.
   Then where an in-process frame's time goes: one more run with a timer around each
   part (the vehicle's core, its telemetry, the HIL decoding and answer, the world,
   the frame's encoding, the answer's decoding, the ground station), in us a frame.
2. Jobs per minute on this machine with one and with two jobs at once: `--jobs`
   square jobs (one seed each) on a local Ray, timed from the first job's start to
   the last one's end (Ray's own start-up apart, printed).
3. Ray's overhead per job: each job run directly in this process and then alone on
   Ray (a warm worker), in pairs so that other work on the machine weighs on both
   alike; the mean difference as a share of a job's wall time. Goal: under 5 %.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
# This folder's can.py would stand in for python-can (and sitl.py for the simulator).
sys.path[:] = [str(ROOT)] + [p for p in sys.path if Path(p or ".").resolve() != ROOT / "bench"]

from autopilot.host import VehicleHost  # noqa: E402
from drivers.hil_link import HilSource  # noqa: E402
from harness.engine import RayEngine  # noqa: E402
from harness.hosted import HostedVehicle  # noqa: E402
from harness.inprocess import InProcessRunner  # noqa: E402
from harness.jobs import expand, run_job  # noqa: E402
from harness.sweep import load_sweep  # noqa: E402
from sitl.cli import load_scenario  # noqa: E402
from sitl.ground_station import GroundStation  # noqa: E402
from sitl.link import FrameEncoder, SimLink  # noqa: E402
from sitl.scenario import Runner  # noqa: E402
from sitl.scenario_plan import load_plan  # noqa: E402
from sitl.world import World  # noqa: E402

SQUARE = ROOT / "configs" / "scenarios" / "square.toml"


def square_through(harness: str, runs: int) -> tuple[list[float], list[float]]:
    """The square's realtime factors and wall times per run (start-up included)."""
    scenario, plan = load_scenario(SQUARE), load_plan(SQUARE)
    factors, walls = [], []
    for _ in range(runs):
        started = time.perf_counter()
        with tempfile.TemporaryDirectory() as tmp:
            runner = (InProcessRunner(SQUARE, scenario, plan) if harness == "inprocess"
                      else Runner(SQUARE, scenario, plan, Path(tmp)))  # fmt: skip
            result = asyncio.run(runner.run())
        walls.append(time.perf_counter() - started)
        assert "failure" not in result, result["failure"]
        factors.append(result["realtime_factor"])
    return factors, walls


# The parts of an in-process frame, each the methods timed for it (a method's time includes
# what it calls: "hil" is the HIL source's whole datagram, less the vehicle and telemetry).
PARTS: dict[str, tuple[tuple[type, str], ...]] = {
    "vehicle": ((VehicleHost, "deliver"),),
    "telemetry": ((HostedVehicle, "after_delivery"),),
    "hil": ((HilSource, "on_datagram"),),
    "world": ((World, "advance"),),
    "encode": ((FrameEncoder, "encode"),),
    "answer": ((SimLink, "take_answer"),),
    "gcs": ((GroundStation, "take"), (InProcessRunner, "_heard"), (HostedVehicle, "serve_gcs")),
}
PART_NAMES = {
    "vehicle": "the vehicle's core (estimator, ticks: modes, guidance, loops, failsafes)",
    "telemetry": "its telemetry (snapshot, messages built and encoded, sent)",
    "hil": "decoding the frame, stamping the samples, encoding the answer",
    "world": "the world (physics, sensors)",
    "encode": "the frame's encoding",
    "answer": "decoding the answer",
    "gcs": "the ground station (decoding the telemetry, observing, its requests)",
    "rest": "the rest (the harness's loop, pauses, the ground station's actions)",
}


def frame_costs() -> tuple[dict[str, float], float]:
    """One in-process square with a timer around each part: us a frame per part, and its
    realtime factor (the timers' own cost, about 0.3 us a call, slows it a little)."""
    spent = dict.fromkeys(PARTS, 0.0)
    originals = []

    def timed(part: str, method: Any) -> Any:
        def run(*args: Any, **kwargs: Any) -> Any:
            started = time.perf_counter()
            try:
                return method(*args, **kwargs)
            finally:
                spent[part] += time.perf_counter() - started

        async def run_async(*args: Any, **kwargs: Any) -> Any:
            started = time.perf_counter()
            try:
                return await method(*args, **kwargs)
            finally:
                spent[part] += time.perf_counter() - started

        return run_async if asyncio.iscoroutinefunction(method) else run

    for part, methods in PARTS.items():
        for cls, name in methods:
            originals.append((cls, name, getattr(cls, name)))
            setattr(cls, name, timed(part, getattr(cls, name)))
    try:
        runner = InProcessRunner(SQUARE, load_scenario(SQUARE), load_plan(SQUARE))
        result = asyncio.run(runner.run())
    finally:
        for cls, name, method in originals:
            setattr(cls, name, method)
    assert runner._simlink is not None
    frames = runner._simlink.stats.frames
    per_frame = {part: seconds / frames * 1e6 for part, seconds in spent.items()}
    per_frame["hil"] -= per_frame["vehicle"] + per_frame["telemetry"]
    total = result["wall_time_s"] / frames * 1e6
    per_frame["rest"] = total - sum(per_frame.values())
    per_frame["total"] = total
    return per_frame, result["realtime_factor"]


def square_sweep(folder: Path, jobs: int) -> Path:
    path = folder / "square_seeds.toml"
    path.write_text(f'scenarios = ["{SQUARE}"]\nseeds = {jobs}\nmetric = "cross_track_rms_m"\n')
    return path


def on_ray(jobs: list[Any], sweep: Any, at_once: int) -> tuple[float, float, list[dict]]:
    """(Ray's start-up s, the jobs' span s from the first start to the last end, rows)."""
    engine = RayEngine("inprocess", jobs=at_once)
    t0 = time.perf_counter()
    engine.start()
    # One job first, not timed: each worker loads the project's modules and numba's cache.
    engine.run(jobs[:at_once], sweep, lambda row: None)
    startup = time.perf_counter() - t0
    rows: list[dict] = []
    t1 = time.perf_counter()
    engine.run(jobs, sweep, rows.append)
    span = time.perf_counter() - t1
    engine.stop()
    return startup, span, rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3, help="square runs per harness (best of)")
    ap.add_argument("--jobs", type=int, default=8, help="square jobs per Ray figure")
    args = ap.parse_args()
    print(f"bench/batch.py on {os.cpu_count()} CPUs; load average {os.getloadavg()[0]:.1f}")

    two, two_wall = square_through("processes", args.runs)
    one, one_wall = square_through("inprocess", args.runs)
    print(f"square, two processes over UDP: {max(two):6.1f}x real time (runs: "
          f"{', '.join(f'{f:.0f}' for f in two)}), {min(two_wall):.2f} s a run with start-up")
    print(f"square, in one process:        {max(one):6.1f}x real time (runs: "
          f"{', '.join(f'{f:.0f}' for f in one)}), {min(one_wall):.2f} s a run with start-up "
          f"(goal 400x)")
    print(f"in-process / two processes: {max(one) / max(two):.2f}x the rate, "
          f"{min(two_wall) / min(one_wall):.2f}x the runs per wall second")
    costs, timed_factor = frame_costs()
    print(f"an in-process frame, {costs['total']:.0f} us (a timed run, {timed_factor:.0f}x; "
          f"400x is {30_000 / 400:.0f} us):")
    for part, name in PART_NAMES.items():
        print(f"  {costs[part]:6.1f} us  {name}")

    with tempfile.TemporaryDirectory() as tmp:
        sweep = load_sweep(square_sweep(Path(tmp), args.jobs))
    jobs = expand(sweep)
    for at_once in (1, 2):
        startup, span, rows = on_ray(jobs, sweep, at_once)
        assert all(r["status"] == "ok" for r in rows), [r["status"] for r in rows]
        print(f"Ray, {at_once} job(s) at once: {len(rows) / span * 60:5.1f} square jobs/min "
              f"({span / len(rows):.2f} s a job; Ray's start-up and the workers' first job, "
              f"{startup:.1f} s, apart)")  # fmt: skip
    overhead(jobs, sweep)


def overhead(jobs: list[Any], sweep: Any) -> None:
    """Each job run directly here, then the same job alone on Ray: paired, so that the
    machine's load (other work on it) weighs on both alike."""
    engine = RayEngine("inprocess", jobs=1)
    engine.start()
    engine.run(jobs[:1], sweep, lambda row: None)  # the worker's first job: its imports
    run_job(jobs[0], sweep, "inprocess")  # and this process's
    direct, ray = [], []
    for job in jobs:
        t = time.perf_counter()
        assert run_job(job, sweep, "inprocess")["status"] == "ok"
        direct.append(time.perf_counter() - t)
        t = time.perf_counter()
        engine.run([job], sweep, lambda row: None)
        ray.append(time.perf_counter() - t)
    engine.stop()
    extra = [r - d for r, d in zip(ray, direct, strict=True)]
    per_job = statistics.fmean(direct)
    print(f"a square job: {per_job:.2f} s run directly, {statistics.fmean(ray):.2f} s on Ray "
          f"(means of {len(jobs)} pairs)")
    print(f"Ray's overhead per job: {statistics.fmean(extra) * 1e3:+.0f} ms "
          f"(median {statistics.median(extra) * 1e3:+.0f} ms), "
          f"{statistics.fmean(extra) / per_job:+.1%} of a job's wall time (goal < 5 %)")

if __name__ == "__main__":
    main()
