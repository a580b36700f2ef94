"""A batch's folder: the rows of the jobs done, kept so that nothing done is ever lost.

- `journal.jsonl`: one JSON line per finished job, appended and flushed to the
  operating system as each job finishes: a crash, a Ctrl-C or a `kill -9` of the
  batch loses nothing that finished (a line cut short by the kill is ignored).
- `results.parquet`: the same rows as a table (pyarrow), rewritten whole (to a
  temporary file, then renamed: never half written) at most every
  `REWRITE_PERIOD_S` while jobs finish and once at the end, so it is current when
  the batch ends however it ends, and at most that stale while it runs.
- `batch.json`: what the report needs of the sweep (the metric, the swept names).

A row that comes again for the same job (a batch resumed by hand over rows it
had) replaces the older one: the table has one row per job.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import math
import os
import time
from collections.abc import Iterable
from pathlib import Path
from typing import IO, Any

import pyarrow as pa
import pyarrow.parquet as pq

from drivers.errors import JetpilotError

JOURNAL, RESULTS, BATCH, LOCK = "journal.jsonl", "results.parquet", "batch.json", ".lock"
REWRITE_PERIOD_S = 1.0


class BatchFolderError(JetpilotError):
    """The output folder cannot be used as asked (in use, or holding another batch)."""


class ResultStore:
    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.rows: dict[str, dict[str, Any]] = {}
        self._journal: IO[str] | None = None
        self._lock: IO[str] | None = None
        self._written_at = 0.0
        self._dirty = False

    # --- opening --------------------------------------------------------------------------------

    def open(self, *, resume: bool, batch: dict[str, Any]) -> None:
        """Take the folder for this batch: locked against a second batch in it; the rows
        already there read back with `resume`, refused without it."""
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            self._lock = (self.folder / LOCK).open("w")
        except OSError as exc:
            raise BatchFolderError(f"--out {self.folder}: {exc.strerror}") from None
        try:
            fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise BatchFolderError(f"--out {self.folder}: another batch is running in it") from None
        self.rows = read_rows(self.folder)
        if self.rows and not resume:
            raise BatchFolderError(
                f"--out {self.folder}: holds {len(self.rows)} rows of a batch already; "
                "--resume to go on with it, or another --out"
            )
        (self.folder / BATCH).write_text(json.dumps(batch, indent=1) + "\n", encoding="utf-8")
        self._journal = (self.folder / JOURNAL).open("a", encoding="utf-8")

    def close(self) -> None:
        """The table brought up to date, the journal and the lock let go; once."""
        if self._journal is not None:
            self.write_table()
            self._journal.close()
            self._journal = None
        if self._lock is not None:
            self._lock.close()
            self._lock = None

    def __enter__(self) -> ResultStore:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    # --- rows -----------------------------------------------------------------------------------

    def done(self) -> set[str]:
        return set(self.rows)

    def add(self, row: dict[str, Any]) -> None:
        """A finished job's row: journalled at once, in the table within REWRITE_PERIOD_S."""
        assert self._journal is not None, "add() before open()"
        self._journal.write(json.dumps(row, allow_nan=True) + "\n")
        self._journal.flush()
        self.rows[row["job_id"]] = row
        self._dirty = True
        if time.monotonic() - self._written_at >= REWRITE_PERIOD_S:
            self.write_table()

    def write_table(self) -> None:
        if not self._dirty and (self.folder / RESULTS).exists():
            return
        write_table(self.folder / RESULTS, self.rows.values())
        self._written_at = time.monotonic()
        self._dirty = False


def read_rows(folder: Path) -> dict[str, dict[str, Any]]:
    """Every job's latest row in the folder: the journal's, else the table's."""
    rows: dict[str, dict[str, Any]] = {}
    table = folder / RESULTS
    if table.exists():
        for row in pq.read_table(table).to_pylist():
            rows[row["job_id"]] = row
    journal = folder / JOURNAL
    if journal.exists():
        with journal.open(encoding="utf-8") as f:
            for line in f:
                with contextlib.suppress(json.JSONDecodeError):  # the line a kill cut short
                    row = json.loads(line)
                    if isinstance(row, dict) and "job_id" in row:
                        rows[row["job_id"]] = row
    return rows


def write_table(path: Path, rows: Iterable[dict[str, Any]]) -> None:
    """The rows as one Parquet table, columns in the order they first appear; atomically."""
    rows = list(rows)
    names: dict[str, None] = {}
    for row in rows:
        names.update(dict.fromkeys(row))
    columns = {name: _column([row.get(name) for row in rows]) for name in names}
    table = pa.table(columns) if columns else pa.table({"job_id": pa.array([], pa.string())})
    tmp = path.with_suffix(".parquet.tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)


def _column(values: list[Any]) -> pa.Array:
    """One column, its type from all its values (a float among ints makes it double; a
    metric missing from failed jobs is null there)."""
    if any(isinstance(v, float) for v in values) and all(
        v is None or (isinstance(v, int | float) and not isinstance(v, bool)) for v in values
    ):
        return pa.array([None if v is None else float(v) for v in values], pa.float64())
    try:
        return pa.array(values)
    except (pa.ArrowInvalid, pa.ArrowTypeError):
        # Mixed kinds (a number in one row, a text in another): kept as text, losslessly.
        return pa.array([None if v is None else json.dumps(v) for v in values], pa.string())


def load_batch(folder: Path) -> dict[str, Any]:
    path = folder / BATCH
    if not path.exists():
        raise BatchFolderError(f"{folder}: no {BATCH}: not a batch's folder")
    data: dict[str, Any] = json.loads(path.read_text(encoding="utf-8"))
    return data


def nan_to_none(value: Any) -> Any:
    return None if isinstance(value, float) and math.isnan(value) else value
