"""The flight controller's boot clock mapped onto the vehicle clock.

A flight controller stamps its samples with its time since boot. The vehicle
sees them at `fc_usec + offset`, with the offset estimated two ways:

- TIMESYNC round trips (when the flight controller answers them): we send our
  time, it answers with its own; the offset is the middle of the round trip
  minus its time. Of the answers in the last `WINDOW_S` the one with the
  shortest round trip wins (its error is at most half that round trip), and
  one with a round trip over `MAX_RTT_USEC` is not used at all.
- Otherwise a running offset: each sample arrives after it was taken, so
  `receipt - fc_usec` is an upper bound of the offset and the smallest over the
  last `WINDOW_S` is the estimate (the least-delayed sample; the window lets it
  follow the two crystals' drift).

Either way a mapped time is never later than its receipt (a sample cannot be
stamped after it arrived), and `drivers.timebase.SourceClock` polices the
flight controller's own time: a step past `jump_usec` is refused until it is
confirmed, then adopted and said. A reboot is also seen sooner, and however
short the uptime was: one message's time going back by more than
`REBOOT_BACK_USEC` against that message's previous time (a time since boot
never goes back otherwise) starts the mapping afresh at the vehicle's present,
and says so. After either, both estimates start again from the new time, so
answers from before and after a reboot are never mixed.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

from drivers.timebase import SourceClock

WINDOW_S = 10.0
MAX_RTT_USEC = 50_000
REBOOT_BACK_USEC = 100_000


@dataclass
class FcClock:
    name: str = "fc"
    jump_usec: int = 1_000_000
    clock: SourceClock = field(init=False)
    timesync_offset_usec: int | None = None
    best_rtt_usec: int | None = None
    reboots: int = 0
    events: list[str] = field(default_factory=list)
    _lags: deque[tuple[int, int]] = field(default_factory=deque)  # (receipt, receipt - fc)
    _syncs: deque[tuple[int, int, int]] = field(default_factory=deque)  # (receipt, rtt, offset)
    _rebases_seen: int = 0
    _last_fc_usec: int | None = None
    _last_by_stream: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.clock = self._new_clock()

    def _new_clock(self) -> SourceClock:
        return SourceClock(
            self.name, jump_usec=self.jump_usec, ahead_usec=self.jump_usec,
            behind_usec=self.jump_usec,
        )  # fmt: skip

    @property
    def synchronised(self) -> bool:
        return self.clock.offset_usec is not None

    def fc_now(self, now_usec: int) -> int | None:
        """The flight controller's time now, for messages that carry none."""
        offset = self.clock.offset_usec
        return None if offset is None else now_usec - offset

    def on_timesync(self, fc_usec: int, sent_usec: int, received_usec: int) -> None:
        """An answer to our TIMESYNC sent at `sent_usec` (vehicle time), received now."""
        rtt = received_usec - sent_usec
        if not 0 <= rtt <= MAX_RTT_USEC:
            return
        offset = (sent_usec + received_usec) // 2 - fc_usec
        syncs = self._syncs
        syncs.append((received_usec, rtt, offset))
        while syncs and syncs[0][0] < received_usec - WINDOW_S * 1e6:
            syncs.popleft()
        best = min(syncs, key=lambda s: s[1])
        self.best_rtt_usec, self.timesync_offset_usec = best[1], best[2]

    def map(self, fc_usec: int, now_usec: int, stream: str = "") -> int | None:
        """The vehicle time of a sample stamped `fc_usec` received at `now_usec`, or None.

        `stream` names the message the time came from, for the reboot check."""
        if stream:
            previous = self._last_by_stream.get(stream)
            self._last_by_stream[stream] = fc_usec
            if previous is not None and fc_usec < previous - REBOOT_BACK_USEC:
                self._rebooted(previous, fc_usec)
        lags = self._lags
        lags.append((now_usec, now_usec - fc_usec))
        while lags[0][0] < now_usec - WINDOW_S * 1e6:
            lags.popleft()
        clock = self.clock
        if clock.offset_usec is not None:
            estimate = self.timesync_offset_usec
            if estimate is None:
                estimate = min(lag for _t, lag in lags)
            clock.offset_usec = estimate
        mapped = clock.map(fc_usec, now_usec)
        if clock.rebases != self._rebases_seen:
            self._rebased(fc_usec, now_usec)
        if mapped is None:
            return None
        self._last_fc_usec = fc_usec
        return min(mapped, now_usec)

    def _rebooted(self, previous: int, fc_usec: int) -> None:
        self.reboots += 1
        self.events.append(
            f"{self.name}: the flight controller rebooted (its time since boot went from "
            f"{previous / 1e6:.1f} s to {fc_usec / 1e6:.1f} s); following its new time from now"
        )
        self.clock = self._new_clock()
        self._rebases_seen = 0
        self._last_by_stream.clear()
        self._lags.clear()
        self._syncs.clear()
        self.timesync_offset_usec = None
        self.best_rtt_usec = None

    def _rebased(self, fc_usec: int, now_usec: int) -> None:
        self._rebases_seen = self.clock.rebases
        last = self._last_fc_usec
        if last is not None and fc_usec < last:
            self.reboots += 1
            self.events.append(
                f"{self.name}: the flight controller rebooted (its time since boot went from "
                f"{last / 1e6:.1f} s to {fc_usec / 1e6:.1f} s)"
            )
        self._lags.clear()
        self._lags.append((now_usec, now_usec - fc_usec))
        self._syncs.clear()
        self.timesync_offset_usec = None
        self.best_rtt_usec = None

    def take_events(self) -> list[str]:
        events = [*self.clock.take_events(), *self.events]
        self.events = []
        return events
