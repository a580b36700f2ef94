"""The actuator-sink seam: whatever delivers an `ActuatorCommand` to the jets.

A sink (HIL_ACTUATOR_CONTROLS to the simulator, a flight controller's servo
outputs, DroneCAN ESC and servo commands) maps the command's one meaning
(throttle 0..1, nozzle -1..1, bucket 0..1; see `drivers.samples`) onto its
hardware and keeps the output safe on its own. The contract, the same for every
sink and checked on each by `tests/test_sink_contract.py`:

- `command(cmd, armed)` after every control tick. Disarmed means the safe value:
  motor at zero and the servos at trim, whatever `cmd` says.
- Slew limits per output (`OutputLimits`), in the command's own time (its
  `time_usec`), so lockstep runs stay deterministic; a move to the safe value is
  never slowed down.
- If `command` is not called for `stale_s` (the control tick stopped), or the
  sensor source it watches has been silent that long, the sink sends the safe
  value by itself, from its own task (`run`, which looks every `stale_s / 8`),
  and every value after it is the safe one until both are back; it says so once
  each time. So the jets are safe within `stale_s` plus one look of either
  failure, whatever the vehicle's own failsafes do.
- `close()` sends the safe value last, on every way out (Ctrl-C, SIGTERM, an
  exception in the process).

`GuardedSink` does all of that once; a sink subclasses it and writes `_send`.
"""

from __future__ import annotations

import abc
import asyncio
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from drivers.samples import ActuatorCommand

# The jets must be safe within 0.5 s of the tick or the sensors stopping: this, plus one
# look of `run` (an eighth of it), stays inside that.
STALE_S = 0.4


class ActuatorSink(Protocol):
    name: str

    def command(self, command: ActuatorCommand, armed: bool) -> None: ...

    async def run(self) -> None: ...

    def close(self) -> None: ...

    def take_events(self) -> list[str]: ...


@dataclass(frozen=True, slots=True)
class OutputLimits:
    """How fast each output may move, in full ranges per second (inf: as fast as asked).

    Throttle is limited only going up: cutting the motor is never slowed down.
    """

    throttle_up_per_s: float = math.inf
    nozzle_per_s: float = math.inf
    bucket_per_s: float = math.inf
    stale_s: float = STALE_S

    def __post_init__(self) -> None:
        for name in ("throttle_up_per_s", "nozzle_per_s", "bucket_per_s", "stale_s"):
            value = getattr(self, name)
            if not value > 0.0:
                raise ValueError(f"{name} must be > 0, got {value}")


def safe_command(time_usec: int) -> ActuatorCommand:
    """Motor at zero, nozzle centred, bucket up: what every sink falls back to."""
    return ActuatorCommand(time_usec, 0.0, 0.0, 0.0)


def is_safe(command: ActuatorCommand) -> bool:
    return command.throttle == 0.0 and command.nozzle == 0.0 and command.bucket == 0.0


class OutputGuard:
    """Disarm, slew and range rules on commands; pure (time is the command's own)."""

    def __init__(self, limits: OutputLimits | None = None) -> None:
        self.limits = limits or OutputLimits()
        self.last: ActuatorCommand | None = None

    def shape(self, command: ActuatorCommand, armed: bool) -> ActuatorCommand:
        if not armed:
            shaped = safe_command(command.time_usec)
        else:
            shaped = _clamped(command)
            last = self.last
            if last is not None:
                dt = max(0.0, (command.time_usec - last.time_usec) * 1e-6)
                limits = self.limits
                throttle = shaped.throttle
                if throttle > last.throttle:
                    throttle = min(throttle, last.throttle + limits.throttle_up_per_s * dt)
                shaped = ActuatorCommand(
                    command.time_usec,
                    throttle,
                    _slew(last.nozzle, shaped.nozzle, limits.nozzle_per_s * dt),
                    _slew(last.bucket, shaped.bucket, limits.bucket_per_s * dt),
                )
        self.last = shaped
        return shaped

    def safe(self) -> ActuatorCommand:
        shaped = safe_command(self.last.time_usec if self.last is not None else 0)
        self.last = shaped
        return shaped


def _clamped(c: ActuatorCommand) -> ActuatorCommand:
    """Inside the ranges; a NaN is a bug upstream, but it must not reach a motor."""

    def clamp(x: float, lo: float, hi: float) -> float:
        return min(max(x, lo), hi) if math.isfinite(x) else 0.0

    return ActuatorCommand(
        c.time_usec, clamp(c.throttle, 0.0, 1.0), clamp(c.nozzle, -1.0, 1.0), clamp(c.bucket, 0, 1)
    )


def _slew(current: float, target: float, max_step: float) -> float:
    if target > current + max_step:
        return current + max_step
    if target < current - max_step:
        return current - max_step
    return target


class GuardedSink(abc.ABC):
    """A sink with the contract's safety done once: subclasses send, this decides what.

    `resend_hz` is how often `run` sends the current value again when no tick did
    (a flight controller's RC override and a DroneCAN ESC both want a steady stream;
    0 sends only on ticks and on the stale fallback). A sink whose wire has a schedule
    of its own (`send_on_tick` False: the simulator's lockstep answers) only shapes the
    command on a tick and leaves the sending to that schedule; the fallback and the last
    safe value still go out from here.
    """

    send_on_tick = True

    def __init__(self, name: str, limits: OutputLimits | None = None, resend_hz: float = 0.0):
        self.name = name
        self.guard = OutputGuard(limits)
        self.resend_hz = resend_hz
        self.events: list[str] = []
        self.sent = 0
        self.current: ActuatorCommand = safe_command(0)
        self._last_tick = time.monotonic()
        self._stale_said = False
        self._closed = False
        self._source_silence: Callable[[], float] | None = None

    def watch_source(self, seconds_since_sample: Callable[[], float]) -> None:
        """Also fall back to safe values while the sensor source has been silent past
        `stale_s` (`seconds_since_sample` on the monotonic clock)."""
        self._source_silence = seconds_since_sample

    @abc.abstractmethod
    def _send(self, command: ActuatorCommand) -> None:
        """Put `command` (already shaped) on the wire."""

    def _close(self) -> None:  # noqa: B027 - optional for subclasses
        """Release what the sink holds, after the last safe value went out."""

    def command(self, command: ActuatorCommand, armed: bool) -> None:
        if self._closed:
            return
        self._last_tick = time.monotonic()
        why = self._why_stale()
        if why is not None:
            self._fall_back(why)  # the sensors are silent: ticks do not count
            return
        if self._stale_said:
            self._stale_said = False
            self.events.append(f"{self.name}: outputs follow the control ticks again")
        self.current = self.guard.shape(command, armed)
        if self.send_on_tick:
            self._deliver(self.current)

    def stale(self, now: float | None = None) -> bool:
        """Whether the outputs are held safe now (no tick, or no sensor data, past stale_s)."""
        return self._why_stale(now) is not None

    def _why_stale(self, now: float | None = None) -> str | None:
        limit = self.guard.limits.stale_s
        now = time.monotonic() if now is None else now
        if now - self._last_tick > limit:
            return f"no control tick for {now - self._last_tick:.1f} s"
        watch = self._source_silence
        if watch is not None and (silent := watch()) > limit:
            return f"no sensor data for {silent:.1f} s"
        return None

    def check(self, now: float | None = None) -> None:
        """The periodic duty of `run`, callable on its own (tests step it)."""
        if self._closed:
            return
        why = self._why_stale(now)
        if why is not None:
            self._fall_back(why)
        elif self.resend_hz > 0.0:
            self._deliver(self.current)

    def _fall_back(self, why: str) -> None:
        if not self._stale_said:
            self._stale_said = True
            self.events.append(f"{self.name}: {why}; safe outputs")
        self.current = self.guard.safe()
        self._deliver(self.current)

    async def run(self) -> None:
        period = 1.0 / self.resend_hz if self.resend_hz > 0.0 else self.guard.limits.stale_s / 8.0
        deadline = time.monotonic()
        while not self._closed:
            deadline += period
            await asyncio.sleep(max(0.0, deadline - time.monotonic()))
            if time.monotonic() - deadline > period:
                deadline = time.monotonic()  # overslept (a paused process): no burst after
            self.check()

    def close(self) -> None:
        if self._closed:
            return
        self.current = self.guard.safe()
        self._deliver(self.current)
        self._closed = True
        self._close()

    @property
    def closed(self) -> bool:
        return self._closed

    def take_events(self) -> list[str]:
        events, self.events = self.events, []
        return events

    def _deliver(self, command: ActuatorCommand) -> None:
        self._send(command)
        self.sent += 1
