"""Why the live tune must stop now: the rules, each a one-line reason, the first one kept.

The manoeuvre stops at once, whatever it is doing, when
- the user presses Ctrl-C (or the process gets SIGTERM);
- the vehicle falls silent: no HEARTBEAT for the link timeout (wall seconds);
- during the manoeuvre, the vehicle leaves GUIDED or disarms (the user, a
  failsafe or another ground station took it: the tune never changes the mode
  while it flies), says a failsafe in a STATUSTEXT ("Failsafe: ...", not
  "Failsafe cleared"), or refuses one of the tune's heading targets.
`Abort` only records the reason and wakes whoever waits; what to do about it
(HOLD, the old gains) is the session's.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable

from autopilot.mode_numbers import GUIDED, MODE_NAMES


class Abort:
    def __init__(self, wake: Callable[[], None] = lambda: None) -> None:
        self.reason: str | None = None
        self.event = asyncio.Event()
        self._wake = wake

    @property
    def set(self) -> bool:
        return self.reason is not None

    def trigger(self, reason: str) -> None:
        """Stop for `reason` (the first one given is kept)."""
        if self.reason is None:
            self.reason = reason
            self.event.set()
            self._wake()


def manoeuvre_refusal(mode: int | None, armed: bool) -> str | None:
    """Why the vehicle's state ends the manoeuvre: it left GUIDED or disarmed."""
    if not armed:
        return "the vehicle disarmed"
    if mode != GUIDED:
        name = MODE_NAMES.get(mode, f"mode {mode}") if mode is not None else "an unknown mode"
        return f"the mode changed to {name} (not by this tune)"
    return None


def text_refusal(text: str) -> str | None:
    """Why a STATUSTEXT of the vehicle ends the manoeuvre: a failsafe, or a refused target."""
    lowered = text.lower()
    if "failsafe" in lowered and "cleared" not in lowered:
        return f"the vehicle said: {text}"
    if "position target refused" in lowered:
        return f"the vehicle refused the heading target: {text}"
    return None
