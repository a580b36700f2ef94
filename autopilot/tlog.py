"""Telemetry logs: every MAVLink packet in and out of every link, as a .tlog.

The format is MAVProxy's: for each packet an 8-byte big-endian count of
microseconds since the Unix epoch, then the raw packet. pymavlink's
`mavlogdump.py` and `mavutil.mavlink_connection(path)` read it.

Time stamps are the vehicle clock's, on a Unix base taken once when the log
opens: in lockstep a log therefore spans simulated time, and replaying it
reproduces the run's timing rather than the speed of the machine it ran on.

A log is worth most after a crash, so what is written reaches the file (the
operating system's cache, which outlives the process) within FLUSH_PERIOD_S of
wall time, whatever the process does next: a small thread flushes the buffer on
that schedule, even while the event loop is stuck, and `close()` flushes the
rest on every way out. A `kill -9` therefore loses at most FLUSH_PERIOD_S. The
writes themselves stay one buffered call per datagram (the buffer's own lock
makes the flush from the other thread safe).
"""

from __future__ import annotations

import struct
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType

from autopilot.clock import Clock

_STAMP = struct.Struct(">Q")
FLUSH_PERIOD_S = 0.5  # wall seconds; the issue allows a second


class TlogWriter:
    def __init__(self, path: str | Path, clock: Clock, unix_base_usec: int | None = None) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._clock = clock
        if unix_base_usec is None:
            unix_base_usec = time.time_ns() // 1000 - clock.now_usec()
        self._base = unix_base_usec
        self._file = self.path.open("xb", buffering=1 << 16)  # never over another run's log
        self.packets = 0
        self.flushes = 0
        self._lock = threading.Lock()  # a flush on the thread against close()
        self._stop = threading.Event()
        self._flusher = threading.Thread(target=self._flush_loop, name="tlog-flush", daemon=True)
        self._flusher.start()

    def write(self, packet: bytes) -> None:
        self._file.write(_STAMP.pack(self._base + self._clock.now_usec()) + packet)
        self.packets += 1

    def write_all(self, packets: Sequence[bytes]) -> None:
        """Packets that arrived together (one datagram): one time stamp, one buffered write."""
        stamp = _STAMP.pack(self._base + self._clock.now_usec())
        self._file.write(b"".join([stamp + packet for packet in packets]))
        self.packets += len(packets)

    def flush(self) -> None:
        with self._lock:
            if not self._file.closed:
                self._file.flush()
                self.flushes += 1

    def close(self) -> None:
        """Flush and close, once; safe to call again."""
        self._stop.set()
        if self._flusher.is_alive() and self._flusher is not threading.current_thread():
            self._flusher.join()
        with self._lock:
            if not self._file.closed:
                self._file.close()

    def _flush_loop(self) -> None:
        while not self._stop.wait(FLUSH_PERIOD_S):
            self.flush()

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
