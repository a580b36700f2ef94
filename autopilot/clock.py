"""One clock interface for the whole autopilot, injected everywhere.

On a real boat time is the monotonic clock. In lockstep with the simulator it
is the simulator's `time_usec`: the vehicle's time moves only when a frame
arrives, so a test or a 100x run sees exactly what a real-time run would.
In replay it is the log's time. Nothing past the shell reads the wall clock.
"""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    def now_usec(self) -> int:
        """Microseconds on this clock's time base; never goes backwards."""
        ...


class MonotonicClock:
    """The host's monotonic clock, from zero at construction (a real boat)."""

    def __init__(self) -> None:
        self._start_ns = time.monotonic_ns()

    def now_usec(self) -> int:
        return (time.monotonic_ns() - self._start_ns) // 1000


class SteppedClock:
    """A clock moved by its owner: the simulator's frames, a log, or a test.

    `advance_to` ignores times in the past, so a duplicated or reordered packet
    cannot move time backwards.
    """

    def __init__(self, start_usec: int = 0) -> None:
        self._now = start_usec

    def now_usec(self) -> int:
        return self._now

    def advance_to(self, time_usec: int) -> None:
        if time_usec > self._now:
            self._now = time_usec

    def advance_by(self, delta_usec: int) -> None:
        if delta_usec < 0:
            raise ValueError(f"a clock cannot step backwards ({delta_usec} µs)")
        self._now += delta_usec
