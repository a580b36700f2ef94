"""Telemetry logs: every MAVLink packet in and out of every link, as a .tlog.

The format is MAVProxy's: for each packet an 8-byte big-endian count of
microseconds since the Unix epoch, then the raw packet. pymavlink's
`mavlogdump.py` and `mavutil.mavlink_connection(path)` read it.

Time stamps are the vehicle clock's, on a Unix base taken once when the log
opens: in lockstep a log therefore spans simulated time, and replaying it
reproduces the run's timing rather than the speed of the machine it ran on.
"""

from __future__ import annotations

import struct
import time
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType

from autopilot.clock import Clock

_STAMP = struct.Struct(">Q")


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

    def write(self, packet: bytes) -> None:
        self._file.write(_STAMP.pack(self._base + self._clock.now_usec()) + packet)
        self.packets += 1

    def write_all(self, packets: Sequence[bytes]) -> None:
        """Packets that arrived together (one datagram): one time stamp, one buffered write."""
        stamp = _STAMP.pack(self._base + self._clock.now_usec())
        self._file.write(b"".join([stamp + packet for packet in packets]))
        self.packets += len(packets)

    def flush(self) -> None:
        if not self._file.closed:
            self._file.flush()

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
