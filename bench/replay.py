"""Messages per second read from a tlog: our reader against pymavlink's, same file, one run.

pymavlink's way is what a user would otherwise write:
`mavutil.mavlink_connection(path)` and `recv_msg()` until None, which frames,
checks and decodes every message into an object. Ours is timed twice: decoding
every message too (the like-for-like figure, goal: at least 2x pymavlink's),
and lazily, decoding only the six message types a report or a re-run asks for
(what replay actually does). Best of `--repeats` runs each.

    .venv/bin/python bench/replay.py [LOG ...] [--repeats R]

Without a LOG it reads ../shared/data/logs/uavlogviewer_flight_logs.tlog and
car_rl_mav.tlog when they are there, else a log it makes with the scenario runner.

Then the re-run's speed (`--rerun`: every sensor message through the vehicle
again): the whole of it, reading and indexing the log included, on car_rl_mav.tlog
(goal: under 10 s for its 829 s) and on a log of our own made by the scenario
runner (its 30 ms frames, each one answered and compared), best of `--repeats`.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from pymavlink import mavutil

from autopilot.replay.reader import TlogReader, decode, message_ids

ROOT = Path(__file__).resolve().parent.parent
# ../shared/data/logs beside the checkout (or beside the folder of worktrees it sits in).
SHARED_LOGS = next(
    (
        p / "shared" / "data" / "logs"
        for p in ROOT.parents
        if (p / "shared" / "data" / "logs").is_dir()
    ),
    ROOT.parent / "shared" / "data" / "logs",
)
FOREIGN = ("uavlogviewer_flight_logs.tlog", "car_rl_mav.tlog")
LAZY_TYPES = ("GLOBAL_POSITION_INT", "GPS_RAW_INT", "ATTITUDE", "RAW_IMU", "HEARTBEAT", "RPM")


def pymavlink_read(path: Path) -> int:
    conn = mavutil.mavlink_connection(str(path))
    n = 0
    try:
        while conn.recv_msg() is not None:
            n += 1
    finally:
        conn.close()
    return n


def ours_all(path: Path) -> int:
    n = 0
    for _stamp, raw in TlogReader(path):
        decode(raw)
        n += 1
    return n


def ours_lazy(path: Path) -> int:
    wanted = message_ids(LAZY_TYPES)
    n = 0
    for _stamp, raw in TlogReader(path):
        if raw.spec.msgid in wanted:
            decode(raw)
        n += 1
    return n


def best_rate(read: Callable[[Path], int], path: Path, repeats: int) -> tuple[int, float]:
    """(messages, best messages per second) over `repeats` runs."""
    best = 0.0
    count = 0
    for _ in range(repeats):
        start = time.perf_counter()
        count = read(path)
        best = max(best, count / (time.perf_counter() - start))
    return count, best


def our_scenario_log(work: Path) -> Path:
    subprocess.run(
        [
            sys.executable,
            "-m",
            "sitl.scenario",
            "configs/scenarios/square.toml",
            "--json",
            "--work-dir",
            str(work),
        ],
        cwd=ROOT,
        check=True,
        capture_output=True,
    )
    return next((work / "logs").glob("*.tlog"))


def rerun_time(path: Path) -> tuple[float, float, dict[str, object]]:
    """(wall seconds, log seconds, the re-run's counts) of the whole re-run of `path`."""
    from autopilot.replay.load import load
    from autopilot.replay.whatif import rerun

    start = time.perf_counter()
    log = load(path)
    summary = rerun(log, quiet=True)
    wall = time.perf_counter() - start
    return wall, log.timeline.duration_s, summary["rerun"]


def print_reruns(paths: list[Path], repeats: int) -> None:
    print(f"\n{'re-run':34} {'log s':>7} {'wall s':>7} {'x real time':>11} {'frames/batches':>15}")
    for path in paths:
        best = min((rerun_time(path) for _ in range(repeats)), key=lambda r: r[0])
        wall, log_s, counts = best
        units = counts["frames"] or counts["sample_batches"]
        print(f"{path.name[:34]:34} {log_s:>7.1f} {wall:>7.2f} {log_s / wall:>10.0f}x {units:>15,}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("logs", nargs="*", type=Path, metavar="LOG")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        logs = list(args.logs) or [SHARED_LOGS / n for n in FOREIGN if (SHARED_LOGS / n).exists()]
        if not logs:
            logs = [our_scenario_log(Path(tmp))]
        print(
            f"{'log':34} {'messages':>9} {'pymavlink/s':>12} {'ours, all/s':>12} {'ratio':>6}"
            f" {'ours, lazy/s':>13} {'ratio':>6}"
        )
        for path in logs:
            # pymavlink counts its BAD_DATA and UNKNOWN_* too; the rates are per message read.
            theirs_n, theirs = best_rate(pymavlink_read, path, args.repeats)
            ours_n, all_rate = best_rate(ours_all, path, args.repeats)
            _, lazy_rate = best_rate(ours_lazy, path, args.repeats)
            print(
                f"{path.name[:34]:34} {ours_n:>9,} {theirs:>12,.0f} {all_rate:>12,.0f}"
                f" {all_rate / theirs:>5.1f}x {lazy_rate:>13,.0f} {lazy_rate / theirs:>5.1f}x"
            )
            if theirs_n != ours_n:
                print(f"{'':34} (pymavlink returned {theirs_n:,} messages, BAD_DATA included)")
        car = SHARED_LOGS / "car_rl_mav.tlog"
        reruns = [car] if car.exists() and not args.logs else []
        reruns.append(our_scenario_log(Path(tmp) / "own"))
        print_reruns(reruns, args.repeats)


if __name__ == "__main__":
    main()
