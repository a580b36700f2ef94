"""Jobs on Ray: a local Ray by default, a cluster by address, the same jobs either way.

- No address: a Ray of our own on this machine (`ray.init(address="local")`, never
  someone else's cluster found by chance), with one CPU per job for the in-process
  harness and two for the processes harness (the simulator and the autopilot each
  keep a core busy), `--jobs` of them at once (default: as many as fit).
- `auto`, `HOST:PORT` or `ray://HOST:10001`: that cluster, with this repository
  shipped to its workers by Ray's runtime environment (`working_dir`, caches and
  run folders excluded) and, with `pip`, the project's dependencies installed there.

A job is never lost and never stops the batch: its worker dying, its timeout
(its own deadline, and a hard cancel here a minute later) or its run failing is
its status, and a failed job is run once more (`RETRIES`). Jobs go to the workers
as slots free, so the driver keeps track of what is running and a Ctrl-C cancels
only that.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

from harness.jobs import OK, Job, failed_row, run_job
from harness.sweep import Sweep

ROOT = Path(__file__).resolve().parents[1]
RETRIES = 1
CANCEL_GRACE_S = 60.0  # past a job's own timeout, the driver cancels it
CPUS_PER_JOB = {"inprocess": 1, "processes": 2}
SHIP_EXCLUDES = [
    ".venv/", ".git/", "runs/", "logs/", "**/__pycache__/", ".mypy_cache/", ".ruff_cache/",
    ".pytest_cache/", "*.egg-info/", "docs/images/",
]  # fmt: skip

Row = dict[str, Any]


@dataclass
class Progress:
    """What the progress bar shows, kept by the engine."""

    done: int = 0
    failed: int = 0
    retried: int = 0


def _ray_job(job: Job, sweep: Sweep, harness: str, attempt: int) -> Row:
    return run_job(job, sweep, harness, attempt)


class RayEngine:
    def __init__(
        self,
        harness: str,
        *,
        address: str | None = None,
        jobs: int | None = None,
        pip: bool = False,
        exclude: Sequence[str] = (),
    ) -> None:
        """`exclude`: more paths (relative to the repository) not to ship to a cluster."""
        self.harness = harness
        self.address = address
        self.max_jobs = jobs
        self.pip = pip
        self.exclude = list(exclude)
        self.cpus_per_job = CPUS_PER_JOB[harness]
        self.slots = 0

    def start(self) -> None:
        import ray

        options: dict[str, Any] = {
            "include_dashboard": False,
            "log_to_driver": False,
            "logging_level": "WARNING",
            "configure_logging": True,
        }
        if self.address is None:
            cpus = os.cpu_count() or 1
            slots = self.max_jobs or max(1, cpus // self.cpus_per_job)
            ray.init(address="local", num_cpus=slots * self.cpus_per_job, **options)
        else:
            ray.init(address=self.address, runtime_env=self.runtime_env(), **options)
        total = int(ray.cluster_resources().get("CPU", self.cpus_per_job))
        self.slots = max(1, total // self.cpus_per_job)
        if self.max_jobs is not None:
            self.slots = min(self.slots, self.max_jobs)
        self._remote = ray.remote(_ray_job).options(num_cpus=self.cpus_per_job, max_retries=0)

    def runtime_env(self) -> dict[str, Any]:
        """This repository for the cluster's workers (and with `pip` its dependencies)."""
        env: dict[str, Any] = {
            "working_dir": str(ROOT),
            "excludes": SHIP_EXCLUDES + self.exclude,
            "env_vars": {"PYTHONUNBUFFERED": "1"},
        }
        if self.pip:
            env["pip"] = project_requirements()
        return env

    def stop(self) -> None:
        import ray

        if ray.is_initialized():
            ray.shutdown()

    def run(
        self, jobs: Sequence[Job], sweep: Sweep, on_row: Callable[[Row], None],
        progress: Callable[[Progress], None] | None = None,
    ) -> Progress:  # fmt: skip
        """Run every job, a slot each, handing each final row to `on_row` as it comes."""
        import ray

        state = Progress()
        queue = [(job, 1) for job in reversed(jobs)]
        running: dict[Any, tuple[Job, int, float]] = {}
        hard_limit = sweep.timeout_s + CANCEL_GRACE_S
        try:
            while queue or running:
                while queue and len(running) < self.slots:
                    job, attempt = queue.pop()
                    ref = self._remote.remote(job, sweep, self.harness, attempt)
                    running[ref] = (job, attempt, time.monotonic())
                ready, _ = ray.wait(list(running), num_returns=1, timeout=1.0)
                for ref in ready:
                    job, attempt, _started = running.pop(ref)
                    try:
                        row: Row = ray.get(ref)
                    except ray.exceptions.TaskCancelledError:
                        row = failed_row(job, f"timeout: cancelled after {hard_limit:g} s",
                                         self.harness, attempt)  # fmt: skip
                    except ray.exceptions.RayError as exc:
                        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
                        row = failed_row(job, f"ray: {type(exc).__name__}: {reason}",
                                         self.harness, attempt)  # fmt: skip
                    if row["status"] != OK and attempt <= RETRIES:
                        state.retried += 1
                        queue.append((job, attempt + 1))
                        continue
                    state.done += 1
                    state.failed += row["status"] != OK
                    on_row(row)
                    if progress is not None:
                        progress(state)
                now = time.monotonic()
                for ref, (_job, _attempt, started) in list(running.items()):
                    if now - started > hard_limit:
                        ray.cancel(ref, force=True)
        finally:
            for ref in running:
                ray.cancel(ref, force=True)
        return state


def project_requirements() -> list[str]:
    """The installed project's own dependencies (its extras left out), for `pip`."""
    requires = metadata.requires("jetpilot") or []
    return [r for r in requires if "extra ==" not in r]
