"""The in-process harness is faithful: every shipped scenario scores the same through both.

Each scenario of configs/scenarios/ runs through the two-process runner (the real
`python -m sitl` and `python -m autopilot` over UDP, as `python -m sitl.scenario`
starts them) and through the in-process harness, with the same seed, and every
key of the scenario JSON must be equal, except those measured on the wall clock.
So must the simulator's truth, physics step by physics step.

Lean: each runs as a shortened copy. What the plan does after 30 s past arming is
dropped (later guided steps, later faults), the run ends 15 s after the last action
kept (arming, a guided step, a fault's start) and the watch after completion is cut
to 5 s: every kind of ground-station action and every fault still happens, two of
the scenarios still complete their mission, and the whole costs 35 s of simulated
flight per scenario instead of up to 660. The two-process runs go one at a time, in a
thread with an event loop of its own (two lockstep pairs at once on two cores each
run at a fifth of their speed, polling for a peer the other pair keeps off the CPU),
while this thread makes the in-process runs. Cost: 43-48 s here with the load
average at 1-2, nearly all of it the 18 two-process runs (1.2 s of start-up each,
the autopilot's 1.4 s of imports the most of it).

Tolerance: none. The processes have liberties the in-process harness takes away,
and a loaded machine uses them: their ground station is this process, reading
UDP and sending heartbeats when the machine lets it. Held back long enough, it
loses the vehicle's datagrams (the socket overflows: the figures scored from
telemetry lose samples), or its heartbeat reaches the vehicle seconds of vehicle
time late (at 100x, 50 ms) and the GCS failsafe trips where it would not (in
GUIDED), or the simulator, paused, falls silent for the vehicle's watchdog. (Where
a heartbeat's exact frame matters, at a `gcs_link_loss` fault's start and end, the
runner sends it while the world holds still: no liberty there.) Each leaves a trace:
a gap in the vehicle's MAVLink sequence numbers, or failsafe and watchdog lines
that differ from the in-process run's. A two-process run with such a trace (or
one that failed) is not the scenario's reference: it is run again, alone, up to
twice, before the comparison. Nothing else is excused, and a trace that stays
fails the test.
"""

from __future__ import annotations

import asyncio
import tomllib
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pytest
import tomli_w

from harness.inprocess import InProcessRunner
from sitl.cli import load_scenario
from sitl.scenario import Runner
from sitl.scenario_plan import load_plan

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = sorted((ROOT / "configs" / "scenarios").glob("*.toml"))
ACTIONS_WITHIN_S = 30.0
PAST_LAST_ACTION_S = 15.0
HOLD_AFTER_MAX_S = 5.0
WALL_CLOCK_KEYS = {
    "wall_time_s", "realtime_factor", "startup_wall_s", "tlog", "truth_csv", "control_overruns",
    "estimator_counters",
}  # fmt: skip
AT_ONCE = 1
REFERENCE_RETRIES = 2
# A hang guard, not a speed limit: the first test builds every run (45 s, 2-4x that on a
# machine other test suites load).
HANG_S = 400


def shortened(source: Path, folder: Path) -> Path:
    """A copy of the scenario cut short past its last action (see the module doc)."""
    data = tomllib.loads(source.read_text(encoding="utf-8"))
    plan = load_plan(source)
    cutoff = plan.auto_start_s + ACTIONS_WITHIN_S
    data["guided"] = [g for g in data.get("guided", []) if g["at_s"] <= cutoff]
    data["faults"] = [f for f in data.get("faults", []) if f["start_s"] <= cutoff]
    moments = [plan.auto_start_s, *(g["at_s"] for g in data["guided"])]
    moments += [f["start_s"] for f in data["faults"]]
    end = max(moments) + PAST_LAST_ACTION_S
    data["duration_s"] = min(float(data.get("duration_s", end)), end)
    if "hold_after_s" in data:
        data["hold_after_s"] = min(float(data["hold_after_s"]), HOLD_AFTER_MAX_S)
    boat = load_scenario(source).boat
    if boat is not None:
        data["boat"] = str(boat.resolve())
    for key in ("guided", "faults"):
        if not data[key]:
            del data[key]
    path = folder / source.name
    path.write_text(tomli_w.dumps(data), encoding="utf-8")
    return path


def _processes(path: Path, work: Path) -> tuple[dict[str, Any], int]:
    """The two-process run's JSON, and how many of the vehicle's packets it lost.

    Each runs in a thread of its own with an event loop of its own: no other run's
    work here (another's scoring, an in-process run) holds its ground station back
    for longer than Python's switch interval (5 ms, 0.5 s of vehicle time at 100x).
    """
    work.mkdir(parents=True)
    runner = Runner(path, load_scenario(path), load_plan(path), work)
    return asyncio.run(runner.run()), runner.observed.lost_packets


def failsafe_lines(work: Path) -> list[str]:
    """The vehicle's failsafe and watchdog lines, with their vehicle times."""
    text = (work / "autopilot.out").read_text(encoding="utf-8", errors="replace")
    return [line for line in text.splitlines() if "Failsafe" in line or "silent" in line]


def disturbed(two: dict[str, Any], lost: int, reference: Path, inprocess: Path) -> str | None:
    """Why the two-process run is no reference (the machine held it back), or None."""
    if "failure" in two:
        return f"it failed ({two['failure']})"
    if lost:
        return f"its ground station lost {lost} of the vehicle's packets"
    if failsafe_lines(reference) != failsafe_lines(inprocess):
        return "its failsafe lines differ"
    return None


def _both_ways(paths: list[Path], folder: Path) -> dict[str, tuple[dict, dict]]:
    with ThreadPoolExecutor(AT_ONCE) as pool:
        references = [pool.submit(_processes, p, folder / "processes" / p.stem) for p in paths]
        # Meanwhile, here: the in-process runs (the two-process ones mostly wait on theirs).
        inprocess = [asyncio.run(InProcessRunner(p, load_scenario(p), load_plan(p),
                                                 folder / "inprocess" / p.stem).run())
                     for p in paths]  # fmt: skip
        by_processes = [f.result() for f in references]
    out = {}
    for path, one, (two, lost) in zip(paths, inprocess, by_processes, strict=True):
        reference = folder / "processes" / path.stem
        for again in range(REFERENCE_RETRIES):
            reason = disturbed(two, lost, reference, folder / "inprocess" / path.stem)
            if reason is None:
                break
            print(f"{path.stem}: the two-process reference was held back: {reason}; again")
            reference = folder / f"processes-again-{again}" / path.stem
            two, lost = _processes(path, reference)
        out[path.stem] = (one, two)
    return out


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[dict, dict]]:
    folder = tmp_path_factory.mktemp("faithful")
    paths = [shortened(source, folder) for source in SCENARIOS]
    return _both_ways(paths, folder)


@pytest.mark.timeout(HANG_S)
@pytest.mark.parametrize("name", [p.stem for p in SCENARIOS])
def test_the_same_scenario_and_seed_score_the_same_through_both_harnesses(
    runs: dict[str, tuple[dict, dict]], name: str
) -> None:
    inprocess, processes = runs[name]
    assert "failure" not in processes, processes["failure"]
    assert "failure" not in inprocess, inprocess["failure"]
    one = {k: v for k, v in inprocess.items() if k not in WALL_CLOCK_KEYS}
    two = {k: v for k, v in processes.items() if k not in WALL_CLOCK_KEYS}
    assert one == two
    # The processes stop a few frames after the end the runner scores to; up to the end
    # of the shorter truth, every physics step is the same.
    rows_one = Path(inprocess["truth_csv"]).read_text().splitlines()
    rows_two = Path(processes["truth_csv"]).read_text().splitlines()
    common = min(len(rows_one), len(rows_two))
    assert int(rows_one[common - 1].split(",")[0]) >= inprocess["sim_time_s"] * 1e6
    assert rows_one[:common] == rows_two[:common]


def test_some_shortened_scenarios_still_complete_their_mission(
    runs: dict[str, tuple[dict, dict]],
) -> None:
    completed = [name for name, (one, _) in runs.items() if one["mission_complete"]]
    assert len(completed) >= 2, completed
