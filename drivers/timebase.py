"""A source's clock mapped onto the vehicle clock, never trusted blindly.

Every source stamps its samples with its own clock: the simulator's
`time_usec`, a flight controller's time since boot, a GPS's time of fix. The
vehicle sees them as `source_usec + offset`. `SourceClock` keeps that offset
and decides what a time from outside may do:

- Continuity. The source's own time moves on by small steps. A step back or
  forward larger than `jump_usec` (a restarted simulator, a rebooted flight
  controller, a hostile packet stamped an hour ahead) is refused, and counted,
  until `confirm` samples in a row carry on from the new time, each later than
  the one before by at most `jump_usec`;
  then the source is adopted at its new time (re-based so its next sample lands
  at the vehicle's present) and that is said. One stray timestamp can never move
  the vehicle clock.
- The present. A mapped time more than `behind_usec` behind the vehicle clock
  (the vehicle ran on without the source for a while) re-bases at once, since
  the source's own time was continuous: its samples become current again. One
  more than `ahead_usec` ahead of it is refused: the vehicle clock never jumps
  forward by more than that bound.

At the first sample the offset is 0 when `as_is` (SITL: the vehicle's time is
the simulator's, so every figure matches the simulator's truth) and the sample is
near the vehicle's present; otherwise (a source that is not `as_is`, or a
simulator that started long before we listened) the sample maps to the present.
"""

from __future__ import annotations

from dataclasses import dataclass, field

SECOND_USEC = 1_000_000


@dataclass
class SourceClock:
    name: str
    as_is: bool = False
    jump_usec: int = SECOND_USEC
    ahead_usec: int = SECOND_USEC
    behind_usec: int = SECOND_USEC
    confirm: int = 3
    offset_usec: int | None = None
    refused: int = 0
    rebases: int = 0
    events: list[str] = field(default_factory=list)
    _last_usec: int | None = None
    _candidate: tuple[int, int] | None = None  # (last source time of the new run, its length)
    _resuming: bool = False

    def map(self, source_usec: int, now_usec: int) -> int | None:
        """The vehicle time of `source_usec`, or None when the time is refused."""
        if self.offset_usec is None:
            near = abs(source_usec - now_usec) <= self.ahead_usec
            self.offset_usec = 0 if self.as_is and near else now_usec - source_usec
            if self.as_is and not near:
                # A simulator that ran before we listened (real time, started first): its
                # time is taken from here on, shifted to the vehicle's present.
                self.events.append(
                    f"{self.name}: first sample at {source_usec / 1e6:.3f} s of its time; "
                    "followed from the vehicle's present"
                )
            self._last_usec = source_usec
        last = self._last_usec
        assert last is not None
        if abs(source_usec - last) > self.jump_usec:
            return self._jumped(source_usec, last, now_usec)
        self._candidate = None
        self._last_usec = max(last, source_usec)
        mapped = source_usec + self.offset_usec
        if self._resuming:
            self._resuming = False
            if mapped < now_usec:
                self._rebase(source_usec, now_usec, f"{(now_usec - mapped) / 1e6:.2f} s behind")
                return now_usec
        if mapped < now_usec - self.behind_usec:
            self._rebase(source_usec, now_usec, f"{(now_usec - mapped) / 1e6:.1f} s behind")
            return now_usec
        if mapped > now_usec + self.ahead_usec:
            self.refused += 1
            return None
        return mapped

    def expect_resume(self) -> None:
        """The vehicle runs on without the source from now: its next sample, however little
        behind the vehicle's present, re-bases at once (its time was continuous)."""
        self._resuming = True

    def _jumped(self, source_usec: int, last: int, now_usec: int) -> int | None:
        candidate = self._candidate
        # A new time is confirmed only by stamps that move on from it, as a clock's do: the
        # same stamp sent again and again confirms nothing.
        if candidate is not None and 0 < source_usec - candidate[0] <= self.jump_usec:
            candidate = (source_usec, candidate[1] + 1)
        else:
            candidate = (source_usec, 1)
        self._candidate = candidate
        if candidate[1] < self.confirm:
            self.refused += 1
            return None
        step = (source_usec - last) / 1e6
        way = "back" if step < 0 else "forward"
        self._rebase(source_usec, now_usec, f"its time went {way} {abs(step):.1f} s")
        return now_usec

    def _rebase(self, source_usec: int, now_usec: int, why: str) -> None:
        self.offset_usec = now_usec - source_usec
        self._last_usec = source_usec
        self._candidate = None
        self.rebases += 1
        self.events.append(f"{self.name}: {why}; following its time again from now")

    def take_events(self) -> list[str]:
        events, self.events = self.events, []
        return events
