"""The re-run as the command line drives it: as logged, and what if the parameters differed.

`rerun(log, changes)` re-runs the log as it was (autopilot/replay/rerun.py) and,
with changes, a second time from the changed parameters on the same inputs:
open loop, so it tells how the commands would have differed, not where the boat
would have gone. `refly` (autopilot/replay/refly.py) answers that, closed loop.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from tqdm import tqdm

from autopilot.replay.feed import plan
from autopilot.replay.load import LoadedLog
from autopilot.replay.rerun import Rerun, RerunResult
from autopilot.replay.rerun_summary import print_rerun, rerun_summary
from autopilot.replay.setup import Setup, setup

PROGRESS_AFTER_S = 2.0


def run_once(
    log: LoadedLog, how: Setup, changes: Sequence[tuple[str, float]] = (), label: str = "re-run"
) -> RerunResult:
    feed = plan(log)
    records = len(log.index)
    # disable=None: no bar unless stderr is a terminal (scripts and CI see none).
    with tqdm(
        total=records, desc=label, unit="rec", delay=PROGRESS_AFTER_S, leave=False, disable=None
    ) as bar:
        rerun = Rerun(
            log, feed, how.config, how.make_params(changes), lambda k: bar.update(k - bar.n)
        )
        return rerun.run()


def rerun(
    log: LoadedLog, changes: Sequence[tuple[str, float]] = (), quiet: bool = False
) -> dict[str, Any]:
    """The re-run's summary keys (and `what_if` with changes); printed unless `quiet`."""
    feed = plan(log)  # LogError first when there is nothing to re-run
    how = setup(log, feed)
    as_logged = run_once(log, how)
    what_if = run_once(log, how, changes, "what-if") if changes else None
    summary = rerun_summary(log, how, as_logged, what_if, dict(changes))
    if not quiet:
        print_rerun(summary)
    return summary


def refly(
    log: LoadedLog,
    changes: Sequence[tuple[str, float]],
    work_dir: str | Path | None,
    quiet: bool = False,
) -> dict[str, Any]:
    from autopilot.replay.refly import refly_log

    result = refly_log(log, changes, work_dir, progress=None if quiet else _say)
    if not quiet:
        from autopilot.replay.refly import print_refly

        print_refly(result)
    return result


def _say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)
