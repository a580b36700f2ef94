"""One scenario run through either harness, to the scenario JSON.

- `inprocess` (the default for batches): the vehicle and the world stepped together
  in this process (harness/inprocess.py); no ports, no child processes, about a
  second less start-up per run, and the same metrics (tests/test_harness_faithful.py).
- `processes`: the scenario runner of `python -m sitl.scenario`, the simulator and
  the autopilot as two processes over UDP, exactly as a user starts them.
"""

from __future__ import annotations

import asyncio
import contextlib
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from harness.inprocess import InProcessRunner
from sitl.cli import load_scenario
from sitl.scenario import Runner
from sitl.scenario_plan import load_plan

HARNESSES = ("inprocess", "processes")


def run_scenario(
    path: str | Path,
    harness: str = "inprocess",
    *,
    work_dir: Path | None = None,
    params: Sequence[str] = (),
    boat: Path | None = None,
    timeout_s: float | None = None,
) -> dict[str, Any]:
    """Fly the scenario at `path`; its JSON (with "failure" when the run failed).

    `work_dir` keeps the run's files (truth CSV, tlog, outputs); without it the
    in-process harness writes none and the processes' go to a temporary folder
    that is removed. `params` are extra `NAME=VALUE` autopilot parameters, `boat`
    the simulated boat's config over the scenario's (`--boat`).
    `timeout_s` fails a run still going after that long on the wall clock. A bad
    scenario file raises ConfigError (one line).
    """
    path = Path(path)
    scenario, plan = load_scenario(path), load_plan(path)
    if harness == "inprocess":
        runner = InProcessRunner(
            path, scenario, plan, work_dir, params, boat=boat, wall_timeout_s=timeout_s
        )
        return asyncio.run(runner.run())
    if harness != "processes":
        raise ValueError(f"harness must be one of {HARNESSES}, got {harness!r}")
    with contextlib.ExitStack() as stack:
        folder = work_dir
        if folder is None:
            folder = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="jetpilot-")))
        folder.mkdir(parents=True, exist_ok=True)
        result = asyncio.run(
            _processes(Runner(path, scenario, plan, folder, params, None, boat), timeout_s)
        )
    if work_dir is None:
        result["tlog"] = result["truth_csv"] = None  # they were in the folder just removed
    return result


async def _processes(runner: Runner, timeout_s: float | None) -> dict[str, Any]:
    """The two-process run, stopped (both processes with it) after `timeout_s`."""
    try:
        return await asyncio.wait_for(runner.run(), timeout_s)
    except TimeoutError:
        return {"failure": f"timeout: still running after {timeout_s:g} s"}
