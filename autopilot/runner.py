"""The control runner: the vehicle, its clock and its tick schedule, with no transport.

Every host drives the vehicle through this one class, the same way: the live
process (samples from a link, time from the simulator or the monotonic clock),
replay (samples and time from a log) and the in-process harness (samples and
time from a simulated world in the same process). None of them keeps a copy of
what happens between a sample arriving and a command leaving.

- `deliver(batch)` feeds a batch of samples, in time order, to the vehicle: each
  to its sensor's handler, from the source the routes name for that measurement.
  A batch with `clock_usec` (a source that drives the clock: the simulator in
  SITL) moves the clock to each sample as it is fed and then to `clock_usec`;
  the ticks that fall due run after the batch, as the control loop would have
  run them at their instants.
- `advance_to(time_usec)` moves the clock and runs the ticks due (a host whose
  clock is the monotonic clock calls it every CTRL_TS).
- Ticks run at `next += CTRL_TS` (no drift). After a long pause of the clock's
  source at most MAX_CATCH_UP_TICKS run back to back; the rest are skipped,
  counted and said once, so no timestamp can hold the process in a catch-up loop.
- A tick's command goes to every sink; `on_tick` hears each tick's events.

Overruns. With `tick_timer` (the host's performance counter) each tick's compute
time is measured against CTRL_TS. They are always counted; only when `lockstep`
is False do they feed the overrun failsafe: in lockstep the vehicle's time waits
for the ticks, so a slow machine misses no deadline, and a run's outcome must not
depend on how loaded the machine was.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from autopilot.clock import SteppedClock
from autopilot.params import Params
from autopilot.vehicle import SEVERITY_WARNING, Vehicle
from drivers.samples import (
    ActuatorCommand,
    BatterySample,
    EscTelemetry,
    GpsFix,
    HeadingSample,
    ImuSample,
    MagSample,
    PressureSample,
    RpmSample,
)
from drivers.sinks import ActuatorSink
from drivers.sources import Sample, SampleBatch, measurement

MAX_CATCH_UP_TICKS = 10
# How far ahead of the clock a sample from a source that does not drive it may be stamped:
# a flight controller's clock mapped onto ours jitters by a few milliseconds.
AHEAD_ALLOWANCE_USEC = 50_000


@dataclass
class RunnerStats:
    batches: int = 0
    ticks: int = 0
    overruns: int = 0
    skipped_ticks: int = 0
    tick_compute_max_s: float = 0.0
    refused: dict[str, int] = field(default_factory=dict)  # "future", "unrouted:gps", ...

    def refuse(self, kind: str) -> None:
        self.refused[kind] = self.refused.get(kind, 0) + 1


@dataclass(slots=True)
class Tick:
    """What one control tick did, for the host (GCS events, logs)."""

    time_usec: int
    command: ActuatorCommand
    events: tuple[object, ...]
    changed: bool  # mode or arming changed: a heartbeat is due at once


class ControlRunner:
    def __init__(
        self,
        vehicle: Vehicle,
        params: Params,
        *,
        lockstep: bool,
        routes: Mapping[str, str] | None = None,
        tick_timer: Callable[[], float] | None = None,
        clock: SteppedClock | None = None,
    ) -> None:
        """`routes` maps a measurement ("gps", "imu", ...) to the one source that may feed
        it; a measurement it does not name is taken from any source."""
        self.vehicle = vehicle
        self.params = params
        self.lockstep = lockstep
        self.routes = dict(routes or {})
        self.clock = clock if clock is not None else SteppedClock()
        self.sinks: list[ActuatorSink] = []
        self.on_tick: list[Callable[[Tick], None]] = []
        self.stats = RunnerStats()
        self._tick_timer = tick_timer
        self._period_usec = round(params["CTRL_TS"] * 1e6)
        self._next_tick_usec: int | None = None
        self._last_overran = False
        self._said: set[str] = set()
        self._handlers: dict[type, Callable[[Sample], None]] = {
            ImuSample: vehicle.on_imu,  # type: ignore[dict-item]
            MagSample: vehicle.on_mag,  # type: ignore[dict-item]
            GpsFix: vehicle.on_gps,  # type: ignore[dict-item]
            RpmSample: vehicle.on_rpm,  # type: ignore[dict-item]
        }
        for sample_type, name in (
            (HeadingSample, "on_heading"),
            (PressureSample, "on_pressure"),
            (BatterySample, "on_battery"),
            (EscTelemetry, "on_esc"),
        ):
            handler = getattr(vehicle, name, None)
            if handler is not None:
                self._handlers[sample_type] = handler
        params.observe(self._on_param)

    def close(self) -> None:
        self.params.unobserve(self._on_param)

    def _on_param(self, name: str, value: float) -> None:
        if name == "CTRL_TS":
            self._period_usec = round(value * 1e6)

    # --- time and samples -------------------------------------------------------------------

    def now_usec(self) -> int:
        return self.clock.now_usec()

    @property
    def period_usec(self) -> int:
        return self._period_usec

    def deliver(self, batch: SampleBatch) -> None:
        self.stats.batches += 1
        clock = self.clock
        drives = batch.clock_usec is not None
        routes = self.routes
        handlers = self._handlers
        for sample in batch.samples:
            if routes:
                kind = measurement(sample)
                if routes.get(kind, batch.source) != batch.source:
                    self.stats.refuse(f"unrouted:{kind}")
                    continue
            if drives:
                if type(sample) is ImuSample or type(sample) is MagSample:
                    clock.advance_to(sample.time_usec)
            elif sample.time_usec > clock.now_usec() + AHEAD_ALLOWANCE_USEC:
                self.stats.refuse("future")
                self._say_once(
                    "future",
                    f"{batch.source}: a sample stamped ahead of the vehicle clock was refused",
                )
                continue
            handler = handlers.get(type(sample))
            if handler is None:
                self.stats.refuse(f"unhandled:{measurement(sample)}")
                continue
            handler(sample)
        if batch.clock_usec is not None:
            self.advance_to(batch.clock_usec)

    @property
    def next_tick_usec(self) -> int | None:
        """The deadline of the next control tick (None before the clock first moved)."""
        return self._next_tick_usec

    def advance_to(self, time_usec: int, early_usec: int = 0) -> None:
        """Move the clock (never back) and run every tick due, at most MAX_CATCH_UP_TICKS.

        `early_usec` lets a host run the next tick up to that long before its deadline,
        right after fresh data (hardware: an IMU sample just arrived), so the command
        leaves as soon after its data as it can. The tick still gets its deadline as its
        time, and the clock moves to it: the control law's period stays CTRL_TS exactly.
        """
        clock = self.clock
        clock.advance_to(time_usec)
        now = clock.now_usec()
        period = self._period_usec
        if self._next_tick_usec is None:
            self._next_tick_usec = now
        if early_usec and now < self._next_tick_usec <= now + early_usec:
            clock.advance_to(self._next_tick_usec)
            now = self._next_tick_usec
        due = (now - self._next_tick_usec) // period + 1
        if due > MAX_CATCH_UP_TICKS:
            skipped = due - MAX_CATCH_UP_TICKS
            self._next_tick_usec += skipped * period
            self.stats.skipped_ticks += skipped
            self._say_once(
                "skipped",
                f"Clock moved {(due * period) / 1e6:.2f} s at once: {skipped} control ticks "
                "skipped",
            )
        while self._next_tick_usec <= now:
            self._tick(self._next_tick_usec)
            self._next_tick_usec += period

    # --- control ------------------------------------------------------------------------------

    def _tick(self, time_usec: int) -> None:
        timer = self._tick_timer
        started = timer() if timer is not None else 0.0
        vehicle = self.vehicle
        command = vehicle.tick(time_usec, self._last_overran and not self.lockstep)
        events = vehicle.take_events()
        changed = vehicle.take_changed()
        armed = vehicle.machine is not None and vehicle.machine.armed
        for sink in self.sinks:
            sink.command(command, armed)
        tick = Tick(time_usec, command, events, changed)
        for listener in self.on_tick:
            listener(tick)
        self.stats.ticks += 1
        if timer is None:
            return
        elapsed = timer() - started
        self.stats.tick_compute_max_s = max(self.stats.tick_compute_max_s, elapsed)
        self._last_overran = elapsed > self._period_usec * 1e-6
        if self._last_overran:
            self.stats.overruns += 1
            self._say_once(
                "overrun",
                f"Control tick overran: {elapsed * 1e3:.1f} ms > {self._period_usec / 1e3:.0f} ms"
                + (" (counted only: lockstep)" if self.lockstep else ""),
            )

    def _say_once(self, kind: str, text: str) -> None:
        if kind not in self._said:
            self._said.add(kind)
            self.vehicle.say(SEVERITY_WARNING, text)
