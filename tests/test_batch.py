"""Batches on Ray: `python -m sitl.batch` over a four-job sweep, as a user runs it.

One sweep, two scenarios (two short legs, and the same legs with a parameter the
autopilot refuses: a job that fails for real) x two seeds: four jobs.

- On a local Ray of its own: four rows; the two failing jobs recorded with their
  reason after two attempts, the two others done; the report and its plots.
- On a Ray cluster (a head started here, reached by `--address`, the repository
  shipped by Ray's runtime environment), one job at a time, killed (SIGKILL) once
  the first row is in: `--resume` runs only the three missing jobs, and the
  finished rows carry the same metrics as the local batch's (the same sweep run
  twice gives the same metrics).
- A bad sweep file: one line, exit code 2, before any Ray starts.

Cost: two Ray start-ups (the local one and the head; the driver of the cluster
runs only connects) and six short in-process runs, about 25 s on an idle machine.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
import pytest

from harness.batch import main
from harness.jobs import expand, run_job
from harness.sweep import load_sweep

ROOT = Path(__file__).resolve().parents[1]
TWO_LEGS = ROOT / "configs" / "scenarios" / "two_legs.toml"
RUN_TIMEOUT_S = 240
# Measured on the wall clock or naming where and how a job ran: not the run's outcome.
HOW_IT_RAN = {
    "wall_time_s", "run_wall_time_s", "realtime_factor", "startup_wall_s", "control_overruns",
    "host", "attempts", "harness",
}  # fmt: skip


@pytest.fixture(scope="module")
def sweep(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("sweep")
    refused = TWO_LEGS.read_text(encoding="utf-8") + "\n[params]\nWP_RADIUS = -5.0\n"
    (folder / "refused.toml").write_text(refused, encoding="utf-8")
    path = folder / "sweep.toml"
    path.write_text(
        f'scenarios = ["{TWO_LEGS}", "refused.toml"]\n'
        "seeds = 2\n"
        'metric = "cross_track_rms_m"\n'
        "timeout_s = 120\n",
        encoding="utf-8",
    )
    return path


def batch(*args: str, wait: bool = True) -> subprocess.Popen[str]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "sitl.batch", *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    if wait:
        proc.wait(RUN_TIMEOUT_S)
    return proc


def rows(folder: Path) -> dict[str, dict[str, Any]]:
    return {row["job_id"]: row for row in pq.read_table(folder / "results.parquet").to_pylist()}


def outcome(row: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in row.items() if k not in HOW_IT_RAN}


def descendants(pid: int) -> list[int]:
    """Every process below `pid` now (Ray's daemons outlive a killed driver)."""
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        children.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    out, todo = [], [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            out.append(child)
            todo.append(child)
    return out


@pytest.fixture(scope="module")
def local(sweep: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, int, str]:
    out = tmp_path_factory.mktemp("local")
    proc = batch(str(sweep), "--out", str(out))
    assert proc.stderr is not None
    return out, proc.returncode, proc.stderr.read()


@pytest.fixture(scope="module")
def head() -> Iterator[str]:
    """A Ray head on this machine: a driver that started Ray and waits on its stdin."""
    script = (
        "import sys, ray\n"
        "ctx = ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)\n"
        "print(ctx.address_info['gcs_address'], flush=True)\n"
        "sys.stdin.read()\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", script], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                            start_new_session=True)  # fmt: skip
    assert proc.stdout is not None and proc.stdin is not None
    try:
        address = proc.stdout.readline().strip()
        assert address, "the Ray head did not start"
        yield address
    finally:
        below = descendants(proc.pid)
        proc.stdin.close()
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()
        _kill(below)


def _kill(pids: list[int]) -> None:
    for pid in pids:
        with contextlib.suppress(ProcessLookupError):  # gone with its parent already
            os.kill(pid, signal.SIGKILL)


def test_four_jobs_on_a_local_ray_give_four_rows_with_the_contracts_columns(
    local: tuple[Path, int, str],
) -> None:
    out, code, stderr = local
    table = pq.read_table(out / "results.parquet")
    assert table.num_rows == 4, stderr
    for column in ("job_id", "scenario", "seed", "wall_time_s", "status", "host",
                   "cross_track_rms_m", "mission_complete", "sim_time_s"):  # fmt: skip
        assert column in table.column_names, column
    assert len(set(table.column("job_id").to_pylist())) == 4
    assert sorted(table.column("seed").to_pylist()) == [11, 11, 12, 12]
    assert code == 1  # some jobs failed: the batch still ran to its end


def test_a_failing_job_is_recorded_retried_once_and_does_not_stop_the_others(
    local: tuple[Path, int, str],
) -> None:
    out, _, stderr = local
    by_scenario: dict[str, list[dict[str, Any]]] = {}
    for row in rows(out).values():
        by_scenario.setdefault(Path(row["scenario"]).name, []).append(row)
    for row in by_scenario["refused.toml"]:
        assert "WP_RADIUS" in row["status"] and row["attempts"] == 2, row["status"]
    for row in by_scenario["two_legs.toml"]:
        assert row["status"] == "ok" and row["attempts"] == 1
        assert row["mission_complete"] is True
    assert "2 failed (2 retries)" in stderr


def test_the_batch_ends_with_its_report_and_plots(local: tuple[Path, int, str]) -> None:
    out, _, _ = local
    report = (out / "report.md").read_text(encoding="utf-8")
    assert "## Best set" in report and "## Failures" in report
    assert "| 2 |" in report  # the failures' reason counted
    assert (out / "pareto.png").stat().st_size > 0


def test_resume_after_a_kill_runs_only_the_missing_jobs_with_the_same_metrics(
    sweep: Path, local: tuple[Path, int, str], head: str, tmp_path: Path
) -> None:
    out = tmp_path / "cluster"
    args = [str(sweep), "--out", str(out), "--address", head, "--no-report"]
    proc = batch(*args, "--jobs", "1", wait=False)
    journal = out / "journal.jsonl"
    deadline = time.monotonic() + RUN_TIMEOUT_S
    while not (journal.exists() and journal.read_text().count("\n") >= 1):
        assert proc.poll() is None, proc.communicate()[1]
        assert time.monotonic() < deadline, "no job finished"
        time.sleep(0.05)
    below = descendants(proc.pid)
    proc.kill()
    proc.wait(30)
    _kill(below)
    first = [json.loads(line) for line in journal.read_text().splitlines()]
    assert 1 <= len(first) < 4

    again = batch(*args, "--resume")
    assert again.stderr is not None
    stderr = again.stderr.read()
    assert f"({len(first)} done already, {4 - len(first)} to run)" in stderr, stderr
    finished = rows(out)
    assert len(finished) == 4
    for row in first:  # what finished before the kill was kept, not run again
        assert finished[row["job_id"]]["wall_time_s"] == row["wall_time_s"]
    reference = rows(local[0])
    assert {k: outcome(v) for k, v in finished.items()} == {
        k: outcome(v) for k, v in reference.items()
    }


@pytest.mark.parametrize(
    "content, message",
    [
        ("bogus = 1\n", "bogus: unknown key"),
        ("[grid]\nHDG_KQ = [1.0]\n", "grid.HDG_KQ: unknown name"),
        ("[grid]\nHDG_KP = [2.0, -1.0]\n", "grid.HDG_KP: HDG_KP: -1 outside"),
        ("[random]\nsamples = 2\nwind_speed_mps = { min = 4.0, max = 1.0 }\n",
         "random.wind_speed_mps: min 4.0 is above max 1.0"),
        ("[random]\nsamples = 2\nwave_height_m = { min = 0.0, max = 9.0 }\n",
         "random.wave_height_m.max: must be <= 2.0"),
        ("[random]\nsamples = 2\ngps.noise_m = { min = -1.0, max = 1.0 }\n",
         "random.gps.noise_m.min: must be >= 0.0"),
        ('boat = "nowhere.toml"\n', "boat: nowhere.toml: no such file"),
        ("boat = 3\n", "boat: must be a boat config file"),
        ('boat = "bad_boat.toml"\n', "bad_boat.toml: hull.mass_kg: must be > 0.0"),
        ("[[sets]]\nHDG_KP = 3.0\n[[sets]]\nHDG_KD = 0.3\n",
         "sets[1]: names HDG_KD, not the first set's HDG_KP"),
        ("[[sets]]\nwind_speed_mps = 3.0\n", "sets[0].wind_speed_mps: only autopilot parameters"),
        ("[[sets]]\nHDG_KP = 99.0\n", "sets[0].HDG_KP: HDG_KP: 99 outside"),
        ("[[sets]]\nHDG_KP = 2.0\n[[sets]]\nHDG_KP = 2.0\n", "sets[1]: the same set as sets[0]"),
        ("[[sets]]\nHDG_KP = 2.0\n[grid]\nHDG_KP = [3.0]\n", "grid.HDG_KP: already in [[sets]]"),
        ('report_metrics = ["nope"]\n', "report_metrics: must be a list"),
    ],
)  # fmt: skip
def test_a_bad_sweep_file_is_one_line_and_exit_code_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], content: str, message: str
) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(f'scenarios = ["{TWO_LEGS}"]\nmetric = "cross_track_rms_m"\n' + content)
    (tmp_path / "bad_boat.toml").write_text("[hull]\nmass_kg = -1.0\n")
    with pytest.raises(SystemExit) as exit_info:
        main([str(path), "--out", str(tmp_path / "out")])
    assert exit_info.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], lines
    assert not (tmp_path / "out").exists()


def test_the_command_users_type_says_a_bad_sweep_in_one_line(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text('scenarios = ["nowhere.toml"]\nmetric = "cross_track_rms_m"\n')
    proc = batch(str(path))
    assert proc.stderr is not None
    lines = proc.stderr.read().strip().splitlines()
    assert proc.returncode == 2
    assert len(lines) == 1 and "nowhere.toml: no such file" in lines[0], lines


def test_a_sweep_with_a_boat_flies_that_boat(tmp_path: Path) -> None:
    """The heading step as a one-job sweep with the light boat, in one with the default
    boat: the light boat overshoots its turn with the default gains (README, "Two more
    boats": 12 % against 2.5 %), so its job's metrics are its own. Each set of [[sets]]
    is a job of its own. Cost: three in-process heading steps, about 6 s."""
    step = ROOT / "configs" / "scenarios" / "heading_step.toml"
    plain = tmp_path / "plain.toml"
    plain.write_text(f'scenarios = ["{step}"]\nmetric = "heading_overshoot_pct"\n')
    light = tmp_path / "light.toml"
    light.write_text(f'scenarios = ["{step}"]\nmetric = "heading_overshoot_pct"\n'
                     'boat = "boats/light.toml"\n'  # found in configs/
                     "[[sets]]\nHDG_KP = 3.0\n[[sets]]\nHDG_KP = 1.4\nHDG_KD = 2.2\n"
                     .replace("HDG_KP = 3.0", "HDG_KP = 3.0\nHDG_KD = 0.3"))  # fmt: skip
    base = load_sweep(plain)
    sweep = load_sweep(light)
    assert base.boat is None and sweep.boat == ROOT / "configs" / "boats" / "light.toml"
    (default_job,) = expand(base)
    jobs = expand(sweep)
    assert [job.values for job in jobs] == [
        {"HDG_KP": 3.0, "HDG_KD": 0.3}, {"HDG_KP": 1.4, "HDG_KD": 2.2}
    ]
    assert jobs[0].boat_toml == sweep.boat.read_text(encoding="utf-8")
    assert jobs[0].job_id != default_job.job_id  # another boat: another job
    default_row = run_job(default_job, base, "inprocess")
    light_row = run_job(jobs[0], sweep, "inprocess")
    assert default_row["status"] == light_row["status"] == "ok"
    assert default_row["heading_overshoot_pct"] < 5.0 < 10.0 < light_row["heading_overshoot_pct"]
    tuned_row = run_job(jobs[1], sweep, "inprocess")
    assert tuned_row["heading_overshoot_pct"] < light_row["heading_overshoot_pct"]


def test_sitl_batch_imports_nothing_of_the_autopilot() -> None:
    code = (
        "import sys, sitl, sitl.batch, sitl.scenario\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('autopilot', 'harness')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60, cwd=ROOT, check=True).stdout  # fmt: skip
    assert out.strip() == "[]"
