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

import json
import struct
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING

from autopilot.clock import Clock
from autopilot.tlog_sidecars import (
    LINKS_MAGIC,
    SENT,
    UNKNOWN_LINK,
    Ids,
    LinkInfo,
    links_path,
    sender_ids,
    start_path,
    start_record,
)

if TYPE_CHECKING:
    from autopilot.config import AutopilotConfig
    from autopilot.params import Params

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
        self.links_path = links_path(self.path)
        self._links = self.links_path.open("xb", buffering=1 << 14)
        self._links.write(LINKS_MAGIC)
        self._link_table: list[LinkInfo] = []
        self.start_path: Path | None = None
        self.packets = 0
        self.flushes = 0
        self._lock = threading.Lock()  # a flush on the thread against close()
        self._stop = threading.Event()
        self._flusher = threading.Thread(target=self._flush_loop, name="tlog-flush", daemon=True)
        self._flusher.start()

    @property
    def unix_base_usec(self) -> int:
        return self._base

    def write(self, packet: bytes) -> None:
        """One packet of no named link (the `.links` sidecar says "unknown")."""
        self.write_all((packet,))

    def write_all(self, packets: Sequence[bytes]) -> None:
        """Packets that arrived together (one datagram): one time stamp, one buffered write."""
        self._append(packets, UNKNOWN_LINK, None)

    def link(self, name: str, url: str, ours: Callable[[], Ids]) -> LinkLog:
        """The log as link `name` writes it: its packets marked with the link and the way
        they went. `ours()` is the (sysid, compid) we send as on that link, now: a packet
        from those ids went out, any other came in."""
        number = len(self._link_table)
        if number >= UNKNOWN_LINK:
            raise ValueError(f"at most {UNKNOWN_LINK} links in one log")
        self._link_table.append(LinkInfo(number, name, url))
        return LinkLog(self, number, ours)

    def write_start(self, config: AutopilotConfig, params: Params) -> Path:
        """`NAME.start.json`: the parameters, the config and the links the run starts with."""
        record = start_record(config, params, self._base, self._link_table, self.path.name)
        path = start_path(self.path)
        path.write_text(json.dumps(record, indent=1) + "\n", encoding="utf-8")
        self.start_path = path
        return path

    def _append(self, packets: Sequence[bytes], link: int, ours: Ids | None) -> None:
        stamp = _STAMP.pack(self._base + self._clock.now_usec())
        self._file.write(b"".join([stamp + packet for packet in packets]))
        marks = bytearray()
        for packet in packets:
            sent = ours is not None and sender_ids(packet) == ours
            marks += bytes((link | SENT if sent else link, packet[-1]))
        self._links.write(marks)
        self.packets += len(packets)

    def flush(self) -> None:
        with self._lock:
            if not self._file.closed:
                # Each file also flushes when its buffer fills: after a kill the two may end
                # at different records, and the reader takes what both hold.
                self._links.flush()
                self._file.flush()
                self.flushes += 1

    def close(self) -> None:
        """Flush and close, once; safe to call again."""
        self._stop.set()
        if self._flusher.is_alive() and self._flusher is not threading.current_thread():
            self._flusher.join()
        with self._lock:
            if not self._file.closed:
                self._links.close()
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


class LinkLog:
    """One link's view of the log: what it writes is marked with it (see `TlogWriter.link`).

    Callable with a datagram's packets (a tap of drivers/hil_link.py and drivers/fc), and
    `write` takes one packet (autopilot/links.py's log sink).
    """

    def __init__(self, writer: TlogWriter, number: int, ours: Callable[[], Ids]) -> None:
        self.number = number
        self._writer = writer
        self._ours = ours

    def write(self, packet: bytes) -> None:
        self._writer._append((packet,), self.number, self._ours())

    def __call__(self, packets: Sequence[bytes]) -> None:
        self._writer._append(packets, self.number, self._ours())
