"""The jobs of a sweep: one deterministic scenario run each, named by a hash of its inputs.

A job is a base scenario, a seed and a value for every swept name. It runs as a
scenario file of its own, written into a temporary folder that is the job's
alone (with a copy of the boat's config when boat keys are swept) and removed
after it; through the in-process harness it uses no port at all. The same job
always gives the same metrics, so its id (a hash of the scenario file's bytes,
the seed and the values) is what `--resume` looks for among the rows done.

A job's row is its inputs, every key of the scenario JSON (lists and tables as
JSON text), the largest heading step's overshoot and settling as numbers
(`heading_overshoot_pct`, `heading_settle_s`: a guided scenario's), its wall
time, its status ("ok", or the failure's one-line reason), the host it ran on,
how many attempts it took and the harness.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import socket
import tempfile
import time
import tomllib
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import tomli_w

from drivers.tomlconfig import read_toml
from harness.knobs import BOAT, ENVIRONMENT, apply
from harness.run import run_scenario
from harness.sweep import Sweep
from sitl.cli import load_scenario
from sitl.config import DEFAULT_CONFIG_PATH, load_boat_config

# Keys of the scenario JSON that name files of the run: a batch keeps none of them.
FILE_KEYS = ("tlog", "truth_csv")
OK = "ok"


@dataclass(frozen=True)
class Job:
    job_id: str
    scenario: str  # as the sweep file names it
    seed: int
    values: dict[str, float | int]  # every swept name
    sample: int | None  # which random sample (sea state), None without [random]
    # The base scenario's text and its boat file's (when it names one): a job carries its
    # inputs, so a worker on another machine needs none of this machine's files.
    scenario_toml: str = field(repr=False, default="")
    boat_toml: str | None = field(repr=False, default=None)


def expand(sweep: Sweep) -> list[Job]:
    """Every job of the sweep, in a fixed order: scenario, grid point, sample, seed."""
    samples = sweep.sample_points()
    jobs = []
    for name, path in sweep.scenarios:
        text = path.read_text(encoding="utf-8")
        boat = sweep.boat or load_scenario(path).boat  # the sweep's boat before the scenario's
        boat_text = boat.read_text(encoding="utf-8") if boat is not None else None
        digest = hashlib.sha256((text + "\0" + (boat_text or "")).encode()).hexdigest()
        base_seed = tomllib.loads(text).get("seed", 0)
        seeds = (sweep.seeds if isinstance(sweep.seeds, tuple)
                 else tuple(base_seed + k for k in range(sweep.seeds)))  # fmt: skip
        for point in sweep.grid_points():
            for index, sample in enumerate(samples):
                for seed in seeds:
                    values = {**point, **sample}
                    key = json.dumps([digest, seed, sorted(values.items())], default=float)
                    job_id = hashlib.sha256(key.encode()).hexdigest()[:16]
                    jobs.append(Job(job_id, name, seed, values,
                                    index if sweep.random else None, text, boat_text))  # fmt: skip
    return jobs


def materialize(job: Job, sweep: Sweep, folder: Path) -> Path:
    """The job's scenario file in `folder`: the base with the seed and the values set.

    A scenario's [environment] replaces the boat's default one whole, so the swept
    keys go into the scenario's table, or into a copy of the boat's when it has none.
    """
    scenario = tomllib.loads(job.scenario_toml)
    kinds = {sweep.knobs[name].kind for name in job.values}
    boat_path = None
    if BOAT in kinds:
        boat = tomllib.loads(job.boat_toml) if job.boat_toml else read_toml(DEFAULT_CONFIG_PATH)
        apply(sweep.knobs, job.values, {}, {}, boat)  # the boat's keys only, here
        boat_path = folder / "boat.toml"
        boat_path.write_text(tomli_w.dumps(boat), encoding="utf-8")
    elif job.boat_toml is not None:
        boat_path = folder / "boat.toml"
        boat_path.write_text(job.boat_toml, encoding="utf-8")
    environment = scenario.get("environment")
    if ENVIRONMENT in kinds and environment is None:
        environment = dataclasses.asdict(load_boat_config(boat_path).environment)
    # The parameters and the environment (the boat's keys went into its copy above).
    apply(sweep.knobs, job.values, scenario, environment if environment is not None else {}, {})
    scenario["seed"] = job.seed
    if environment is not None:
        scenario["environment"] = environment
    if boat_path is not None:
        scenario["boat"] = str(boat_path)
    out = folder / "scenario.toml"
    out.write_text(tomli_w.dumps(scenario), encoding="utf-8")
    return out


def run_job(job: Job, sweep: Sweep, harness: str, attempt: int = 1) -> dict[str, Any]:
    """Run one job; its row. Never raises for the run's sake: a failure is the status."""
    started = time.perf_counter()
    result: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix=f"jetpilot-job-{job.job_id}-") as tmp:
        try:
            path = materialize(job, sweep, Path(tmp))
            result = run_scenario(path, harness, timeout_s=sweep.timeout_s)
            status = result.get("failure") or OK
        except Exception as exc:  # a bug in a run is this job's failure, not the batch's
            where = traceback.extract_tb(exc.__traceback__)[-1]
            status = (f"error: {type(exc).__name__}: {exc} "
                      f"({Path(where.filename).name}:{where.lineno})")  # fmt: skip
    return row(job, result, status, time.perf_counter() - started, harness, attempt)


def row(
    job: Job, result: dict[str, Any], status: str, wall_s: float, harness: str, attempt: int
) -> dict[str, Any]:
    """The job's row: inputs first, then the scenario JSON, then how it ran."""
    out: dict[str, Any] = {
        "job_id": job.job_id,
        "scenario": job.scenario,
        "seed": job.seed,
        "sample": job.sample,
        **job.values,
    }
    for key, value in result.items():
        if key in FILE_KEYS or key == "failure":
            continue
        out[key] = json.dumps(value) if isinstance(value, dict | list) else value
    out |= heading_step_figures(result.get("heading_steps"))
    out["run_wall_time_s"] = result.get("wall_time_s")
    out["wall_time_s"] = round(wall_s, 3)
    out["status"] = status.splitlines()[0] if status else OK
    out["host"] = socket.gethostname()
    out["attempts"] = attempt
    out["harness"] = harness
    return out


def heading_step_figures(steps: Any) -> dict[str, float | None]:
    """The largest heading step's overshoot [%] and settling [s] as numbers a sweep can rank
    by (a guided scenario's JSON has them per step, inside a list); None without one."""
    sized = [s for s in steps or () if isinstance(s, dict) and s.get("step_deg")]
    if not sized:
        return {}
    largest = max(sized, key=lambda s: abs(s["step_deg"]))
    overshoot = largest.get("overshoot")
    return {
        "heading_overshoot_pct": None if overshoot is None else round(100.0 * overshoot, 2),
        "heading_settle_s": largest.get("settle_s"),
    }


def failed_row(job: Job, reason: str, harness: str, attempt: int) -> dict[str, Any]:
    """The row of a job that did not come back at all (its worker died)."""
    return row(job, {}, reason, math.nan, harness, attempt)
