"""`python -m sitl.batch SWEEP.toml` (or `python -m harness.batch`): a sweep's jobs on Ray.

    python -m sitl.batch SWEEP.toml [--out DIR] [--address ADDR] [--jobs N] [--resume]
                         [--harness inprocess|processes] [--pip] [--no-report]
    python -m sitl.batch report DIR

The sweep file's format is in docs/sweeps.md (and harness/sweep.py). Rows
go to DIR/results.parquet as the jobs finish (harness/results.py), the summary
to DIR/report.md with its plots (harness/report.py), written at the end and by
`report DIR` at any time.

Exit codes: 0 every job ok; 1 the batch ran to its end but some jobs failed
(their reasons are in the table and the report); 2 a bad sweep file or
argument, or an output folder that cannot be used; 130 interrupted (what had
finished is kept: `--resume` goes on from there).
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from drivers.cli import ArgumentParser, fail
from drivers.errors import JetpilotError
from harness.engine import Progress, RayEngine
from harness.jobs import expand
from harness.report import write_report
from harness.results import BatchFolderError, ResultStore
from harness.run import HARNESSES
from harness.sweep import Sweep, load_sweep

PROG = "python -m sitl.batch"


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(
        prog=PROG,
        description="Run a sweep of scenario runs (seeds, sea states, parameter sets) on "
        "Ray, locally or on a cluster; `report DIR` summarises a batch's folder.",
        epilog=f"{PROG} report DIR: write DIR/report.md and its plots from DIR/results.parquet",
    )
    parser.add_argument("sweep", metavar="SWEEP.toml", help="the sweep file (docs/sweeps.md)")
    parser.add_argument("--out", metavar="DIR",
                        help="the batch's folder: results.parquet, report.md, plots "
                             "(default runs/batches/SWEEP)")  # fmt: skip
    parser.add_argument("--address", metavar="ADDR",
                        help="a Ray cluster: auto (the one started here with `ray start`), "
                             "HOST:PORT, or ray://HOST:10001 (Ray Client); the repository is "
                             "shipped to its workers. Default: a local Ray of the batch's "
                             "own")  # fmt: skip
    parser.add_argument("--jobs", metavar="N", type=int,
                        help="at most N jobs at once (default: one per CPU, two CPUs a job "
                             "for --harness processes)")  # fmt: skip
    parser.add_argument("--resume", action="store_true",
                        help="go on with the batch in --out: the jobs already there are skipped")
    parser.add_argument("--harness", choices=HARNESSES,
                        help="inprocess: the vehicle and the world in one process per job "
                             "(default); processes: the simulator and the autopilot as two "
                             "processes over UDP, as `python -m sitl.scenario` runs "
                             "them")  # fmt: skip
    parser.add_argument("--pip", action="store_true",
                        help="with --address: also install the project's dependencies on the "
                             "cluster's workers (Ray runtime_env pip), for a cluster whose "
                             "image lacks them")  # fmt: skip
    parser.add_argument("--no-report", action="store_true", help="skip the report at the end")
    return parser


def build_report_parser() -> ArgumentParser:
    parser = ArgumentParser(prog=f"{PROG} report",
                            description="Summarise a batch's folder: DIR/report.md and plots.")
    parser.add_argument("out", metavar="DIR", help="a batch's folder (its --out)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args_list = list(sys.argv[1:] if argv is None else argv)
    if args_list[:1] == ["report"]:
        return report_main(args_list[1:])
    args = build_parser().parse_args(args_list)
    if args.jobs is not None and args.jobs < 1:
        fail(PROG, f"--jobs: must be at least 1, got {args.jobs}")
    if args.pip and args.address is None:
        fail(PROG, "--pip: only with --address (a local Ray uses this environment)")
    try:
        sweep = load_sweep(args.sweep)
        jobs = expand(sweep)
    except JetpilotError as exc:
        fail(PROG, str(exc))
    harness = args.harness or sweep.harness
    out = Path(args.out) if args.out else Path("runs") / "batches" / Path(args.sweep).stem
    store = ResultStore(out)
    try:
        store.open(resume=args.resume, batch=_batch_info(sweep, args.sweep, harness, len(jobs)))
    except BatchFolderError as exc:
        fail(PROG, str(exc))
    done = store.done()
    todo = [job for job in jobs if job.job_id not in done]
    skipped = len(jobs) - len(todo)
    print(f"{PROG}: {len(jobs)} jobs ({skipped} done already, {len(todo)} to run) "
          f"through the {harness} harness -> {out}", file=sys.stderr, flush=True)  # fmt: skip
    started = time.monotonic()
    engine = RayEngine(harness, address=args.address, jobs=args.jobs, pip=args.pip,
                       exclude=_inside_repository(out))  # fmt: skip
    state = Progress()
    code = 0
    try:
        if todo:
            state = _run(engine, todo, sweep, store)
    except KeyboardInterrupt:
        code = 130
    except JetpilotError as exc:
        store.close()
        fail(PROG, str(exc))
    except ConnectionError as exc:
        store.close()
        fail(PROG, f"--address {args.address}: {exc}")
    finally:
        engine.stop()
        store.close()
    elapsed = time.monotonic() - started
    if code == 130:
        print(f"{PROG}: interrupted after {elapsed:.0f} s: {state.done} of {len(todo)} jobs "
              f"finished and kept; --resume goes on", file=sys.stderr)  # fmt: skip
        return code
    print(f"{PROG}: {state.done} jobs in {elapsed:.1f} s, {state.failed} failed "
          f"({state.retried} retries)", file=sys.stderr)  # fmt: skip
    if not args.no_report:
        report = write_report(out)
        print(f"{PROG}: report {report}", file=sys.stderr)
    failed = sum(row.get("status") != "ok" for row in store.rows.values())
    return 1 if failed else 0


def _run(engine: RayEngine, todo: list, sweep: Sweep, store: ResultStore) -> Progress:
    from tqdm import tqdm

    engine.start()
    with tqdm(total=len(todo), unit="job", dynamic_ncols=True, file=sys.stderr,
              desc=f"{len(todo)} jobs, {engine.slots} at once") as bar:  # fmt: skip

        def progress(state: Progress) -> None:
            bar.set_postfix(failed=state.failed, retried=state.retried, refresh=False)
            bar.update(state.done - bar.n)

        return engine.run(todo, sweep, store.add, progress)


def _batch_info(sweep: Sweep, path: str, harness: str, jobs: int) -> dict[str, object]:
    return {
        "sweep": str(Path(path).resolve()),
        "description": sweep.description,
        "metric": sweep.metric,
        "higher_is_better": sweep.higher_is_better,
        "report_metrics": list(sweep.report_metrics),
        "boat": str(sweep.boat) if sweep.boat is not None else None,
        "parameters": sweep.parameters,
        "conditions": sweep.conditions,
        "grid": list(sweep.grid),
        "random": list(sweep.random),
        "scenarios": [name for name, _ in sweep.scenarios],
        "jobs": jobs,
        "harness": harness,
    }


def _inside_repository(out: Path) -> list[str]:
    """The output folder, when it is inside the repository: not shipped to a cluster."""
    from harness.engine import ROOT

    try:
        return [str(out.resolve().relative_to(ROOT)) + "/"]
    except ValueError:
        return []


def report_main(argv: Sequence[str]) -> int:
    args = build_report_parser().parse_args(list(argv))
    try:
        path = write_report(Path(args.out))
    except JetpilotError as exc:
        fail(f"{PROG} report", str(exc))
    print(json.dumps({"report": str(path)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
