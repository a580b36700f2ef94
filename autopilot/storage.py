"""Files that a `kill -9` or a power cut at any instant leaves whole: the old or the new.

`write_atomic(path, data)` never opens `path` for writing. It writes a
temporary file beside it (`NAME.tmp`) and fsyncs it, keeps the current file as
`NAME.bak` (a hard link: the same bytes, no copy, and `NAME` never stops
existing), renames the temporary over `NAME` (one atomic step on every POSIX
file system) and fsyncs the folder so the rename itself is on the disk. At
every instant `NAME` is therefore the complete old file or the complete new
one; a leftover `NAME.tmp` is only ever a half-written copy nobody reads.

`read_with_backup(path, parse)` reads `NAME`, and when it is unreadable or its
contents do not parse, falls back to `NAME.bak`, then to nothing (the caller's
defaults), with one line saying what happened and what is used instead.

`StateWriter` runs the writes on a thread of its own: an fsync costs 2-16 ms
here, which the event loop must not wait for. The newest contents per file
win (a burst of parameter sets is one write), `flush()` waits for what was
submitted, and `close()` flushes on every way out.

The parameter store, the mission store and the signing key store
(`autopilot/state.py`, `autopilot/signing.py`) all write through here.
"""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Generic, TypeVar

T = TypeVar("T")

TEMP_SUFFIX = ".tmp"
BACKUP_SUFFIX = ".bak"


def temp_path(path: Path) -> Path:
    return path.with_name(path.name + TEMP_SUFFIX)


def backup_path(path: Path) -> Path:
    return path.with_name(path.name + BACKUP_SUFFIX)


def write_atomic(path: str | Path, data: bytes, mode: int = 0o644) -> None:
    """Replace `path` by `data` so that any crash leaves the old or the new file, whole.

    The file it replaces is kept as `path.bak`. Raises OSError (disk full, read-only
    folder): the old file is then still there, untouched.
    """
    path = Path(path)
    tmp = temp_path(path)
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, mode)
    try:
        os.fchmod(fd, mode)  # an old .tmp may have other permissions
        view = memoryview(data)
        while view:
            written = os.write(fd, view)
            view = view[written:]
        os.fsync(fd)
    finally:
        os.close(fd)
    if path.exists():
        _keep_backup(path)
    os.replace(tmp, path)
    _fsync_folder(path.parent)


def _keep_backup(path: Path) -> None:
    """`path.bak` becomes the current `path`, which itself stays in place meanwhile."""
    backup = backup_path(path)
    staged = backup.with_name(backup.name + TEMP_SUFFIX)
    with contextlib.suppress(FileNotFoundError):
        staged.unlink()
    try:
        os.link(path, staged)  # the same inode: the old bytes, already on the disk
    except OSError:
        # A file system without hard links (FAT on some SD cards): a copy, made as safely.
        data = path.read_bytes()
        fd = os.open(staged, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        try:
            os.write(fd, data)
            os.fsync(fd)
        finally:
            os.close(fd)
        os.chmod(staged, path.stat().st_mode & 0o777)
    os.replace(staged, backup)


def _fsync_folder(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return  # some systems cannot open a folder; the rename is atomic regardless
    try:
        # A folder that cannot be synced (some filesystems refuse) still has the rename.
        with contextlib.suppress(OSError):
            os.fsync(fd)
    finally:
        os.close(fd)


@dataclass(frozen=True, slots=True)
class Loaded(Generic[T]):
    """What `read_with_backup` found: the value (None: use the defaults), where it came
    from, and the one line to report when it is not the file itself."""

    value: T | None
    source: Path | None
    note: str | None = None


def read_with_backup(path: str | Path, parse: Callable[[bytes], T]) -> Loaded[T]:
    """The parsed file, else its backup, else None, saying in one line which and why.

    `parse` raises ValueError (or a subclass) for contents it refuses. A file that does
    not exist and has no backup is a first start: None and no note.
    """
    path = Path(path)
    backup = backup_path(path)
    problem = _try_read(path, parse)
    if isinstance(problem, Loaded):
        return problem
    if problem is None and not backup.exists():
        return Loaded(None, None)
    fallback = _try_read(backup, parse)
    what = f"{path}: {problem}" if problem is not None else f"{path}: missing"
    if isinstance(fallback, Loaded):
        return Loaded(fallback.value, backup, f"{what}; using the backup {backup.name}")
    if fallback is not None:
        return Loaded(None, None, f"{what}, and the backup {backup.name}: {fallback}; "
                                  "using the defaults")  # fmt: skip
    return Loaded(None, None, f"{what}; using the defaults")


def _try_read(path: Path, parse: Callable[[bytes], T]) -> Loaded[T] | str | None:
    """The loaded file; or why it cannot be used; or None when it does not exist."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return None
    except OSError as exc:
        return f"unreadable ({exc.strerror or exc})"
    try:
        return Loaded(parse(data), path)
    except ValueError as exc:
        return f"corrupt ({exc})"


class StateWriter:
    """Atomic writes on a thread of its own; the newest contents of each file win.

    Errors (a full disk, a folder made read-only) do not stop the thread: each is
    kept as a line for `take_events` (once per file and reason) and the next
    submission of that file tries again.
    """

    def __init__(self) -> None:
        self._pending: dict[Path, tuple[bytes, int]] = {}
        self._cond = threading.Condition()
        self._busy = False
        self._closed = False
        self._events: list[str] = []
        self._said: set[str] = set()
        self.writes = 0
        self._thread = threading.Thread(target=self._run, name="state-writer", daemon=True)
        self._thread.start()

    def submit(self, path: Path, data: bytes, mode: int = 0o644) -> None:
        with self._cond:
            if self._closed:
                raise RuntimeError("StateWriter used after close()")
            self._pending[path] = (data, mode)
            self._cond.notify_all()

    def flush(self, timeout_s: float | None = 10.0) -> bool:
        """Wait until everything submitted so far is on the disk; False on a timeout."""
        with self._cond:
            return self._cond.wait_for(lambda: not self._pending and not self._busy, timeout_s)

    def close(self) -> None:
        """Write what is pending, then stop; idempotent."""
        with self._cond:
            if self._closed:
                return
            self._closed = True
            self._cond.notify_all()
        if self._thread is not threading.current_thread():
            self._thread.join()

    def take_events(self) -> list[str]:
        with self._cond:
            events, self._events = self._events, []
        return events

    def _run(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._pending or self._closed)
                if not self._pending:
                    return  # closed, nothing left
                path, (data, mode) = self._pending.popitem()
                self._busy = True
            try:
                write_atomic(path, data, mode)
                self.writes += 1
            except OSError as exc:
                line = f"{path}: cannot be saved ({exc.strerror or exc}); the previous copy stays"
                with self._cond:
                    if line not in self._said:
                        self._said.add(line)
                        self._events.append(line)
            finally:
                with self._cond:
                    self._busy = False
                    self._cond.notify_all()
