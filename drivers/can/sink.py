"""`DroneCanSink`: the jets' ESC and servos commanded over DroneCAN.

One command set is `uavcan.equipment.esc.RawCommand` (both jets: the same
throttle in both configured slots, 0..8191) and
`uavcan.equipment.actuator.ArrayCommand` (the nozzle and the bucket, in the
servos' units; see `drivers.can.settings`). The safety rules are those of every
sink (`GuardedSink`): disarmed is RawCommand zeros and the servos at trim; the
tick stopped for `stale_s` sends the safe set from `run`; `close()` sends it last.

When sets go out:
- `run` streams the current set at `rate_hz` (50 Hz), drift-free, as ESCs want:
  most stop their motor after a few hundred milliseconds without a command; a
  turn of the stream is skipped when a tick's set went out less than a period
  ago, so the bus sees a set at least every period and about `rate_hz` of them
  while the ticks are slower than that;
- a tick's new set goes out at once, so it does not wait up to a period, but
  never faster than the bus's budget: on a bus with a bitrate our sets may take
  at most `BUS_SHARE` of its frames (`max_sets_per_s`); a set the budget holds
  back is the one the stream sends next (the newest value wins);
- a frame the bus does not take (its transmit queue full) is dropped and
  counted, never waited for.
The commands go at priority `settings.priority` (8, high), so on a real bus a
flood of lower-priority traffic loses arbitration to them.

`sync_mark(t)` is the lockstep tie (`drivers.can.sync`): the newest set if it
has not gone out yet, then the mark.
"""

from __future__ import annotations

import asyncio
import time
from typing import Any

import dronecan

from drivers.can.node import HEALTH_WARNING, MODE_OPERATIONAL, PRIORITY_LOWEST, CanNode
from drivers.can.settings import RAW_MAX, DroneCanSettings
from drivers.can.sync import sync_mark
from drivers.samples import ActuatorCommand
from drivers.sinks import GuardedSink, OutputLimits

RawCommand = dronecan.uavcan.equipment.esc.RawCommand
ArrayCommand = dronecan.uavcan.equipment.actuator.ArrayCommand
ActuatorCmd = dronecan.uavcan.equipment.actuator.Command
BUS_SHARE = 0.25  # at most this fraction of a real bus's frames are our command sets
FRAME_BITS = 160  # an extended frame of 8 bytes with worst-case bit stuffing and spacing
FRAMES_PER_SET = 3  # RawCommand 1 frame, ArrayCommand of two servos 2 frames
STREAM_SKIP = 0.9  # the stream skips its turn when a tick's set went out this much of a period ago
NO_BITRATE_INTERFACES = ("virtual", "udp_multicast")


def max_sets_per_s(settings: DroneCanSettings) -> float:
    """How many command sets a second the bus budget allows (inf on buses without one)."""
    if settings.interface in NO_BITRATE_INTERFACES:
        return float("inf")
    return settings.bitrate * BUS_SHARE / (FRAME_BITS * FRAMES_PER_SET)


def fresh_messages(settings: DroneCanSettings) -> tuple[Any, Any]:
    """A RawCommand of zeros in the jets' slots and an ArrayCommand of both servos at trim."""
    raw = RawCommand(cmd=[0] * (max(settings.esc_indices) + 1))
    kind = settings.command_type
    servos = ArrayCommand(commands=[
        ActuatorCmd(actuator_id=settings.nozzle_actuator_id, command_type=kind,
                    command_value=settings.nozzle_value(0.0)),
        ActuatorCmd(actuator_id=settings.bucket_actuator_id, command_type=kind,
                    command_value=settings.bucket_value(0.0)),
    ])  # fmt: skip
    return raw, servos


class DroneCanSink(GuardedSink):
    def __init__(
        self,
        node: CanNode,
        settings: DroneCanSettings,
        limits: OutputLimits | None = None,
    ) -> None:
        super().__init__("dronecan", limits, resend_hz=settings.rate_hz)
        self.node = node
        self.settings = settings
        self.sets_sent = 0
        self.sets_held = 0  # prompt sets the bus budget held back for the stream
        self.sets_failed = 0  # sets the bus did not take whole
        self.marks_sent = 0
        self.last_raw: list[int] = []
        self._clock = time.monotonic
        self._min_interval_s = 1.0 / max_sets_per_s(settings)
        self._last_send = -float("inf")
        self._unsent = False
        self._stale_flagged = False
        self._period_s = 1.0 / settings.rate_hz
        self._in_tick = False
        self._raw, self._servos = fresh_messages(settings)

    # --- what goes on the wire -------------------------------------------------------------

    def encode(self, command: ActuatorCommand) -> tuple[Any, Any]:
        """The (RawCommand, ArrayCommand) for a shaped command.

        The two messages are the sink's own, filled in place (building a dronecan
        message costs about twice as much as packing it; bench/can.py): they hold
        until the next call."""
        s = self.settings
        raw = round(min(max(command.throttle, 0.0), 1.0) * RAW_MAX)
        cmd = self._raw.cmd
        for slot in s.esc_indices:
            cmd[slot] = raw
        nozzle, bucket = self._servos.commands
        nozzle.command_value = s.nozzle_value(command.nozzle)
        bucket.command_value = s.bucket_value(command.bucket)
        return self._raw, self._servos

    def _send(self, command: ActuatorCommand) -> None:
        """GuardedSink's delivery: a tick's set (budgeted), the stream, the stale fallback
        or the last one on close (never held back)."""
        now = self._clock()
        if self._in_tick and now - self._last_send < self._min_interval_s:
            self._unsent = True
            self.sets_held += 1
            return
        self._put(command, now)

    def _put(self, command: ActuatorCommand, now: float) -> None:
        raw, servos = self.encode(command)
        priority = self.settings.priority
        ok = self.node.broadcast(raw, priority)
        ok = self.node.broadcast(servos, priority) and ok
        self._last_send = now
        self._unsent = False
        self.last_raw = list(raw.cmd)
        if ok:
            self.sets_sent += 1
        else:
            self.sets_failed += 1

    def command(self, command: ActuatorCommand, armed: bool) -> None:
        if self._closed:
            return
        self.node.mode = MODE_OPERATIONAL
        self._in_tick = True
        try:
            super().command(command, armed)
        finally:
            self._in_tick = False
        self._stale_health(False)

    def check(self, now: float | None = None) -> None:
        """The stream: the current set, unless a tick's set went out within the period."""
        fresh = self._clock() - self._last_send < STREAM_SKIP * self._period_s
        if fresh and not self._unsent and not self._closed and not self.stale(now):
            return
        super().check(now)
        self._stale_health(self._stale_said)

    def _stale_health(self, stale: bool) -> None:
        if stale != self._stale_flagged:
            self._stale_flagged = stale
            self.node.set_condition("control tick stale", HEALTH_WARNING, stale)

    def sync_mark(self, time_usec: int) -> None:
        """Lockstep: the newest set if the budget held it, then the mark of answer `time_usec`."""
        if self._closed:
            return
        if self._unsent:
            self._put(self.current, self._clock())
        if self.node.broadcast(sync_mark(time_usec), PRIORITY_LOWEST):
            self.marks_sent += 1

    # --- lifecycle -------------------------------------------------------------------------

    async def run(self) -> None:
        """The command stream and the node's NodeStatus, until `close()`."""
        status = asyncio.ensure_future(self.node.run())
        try:
            await super().run()
        finally:
            status.cancel()

    def _close(self) -> None:
        self.node.close()

    def take_events(self) -> list[str]:
        return super().take_events() + self.node.take_events()

    @property
    def counters(self) -> dict[str, int]:
        out = {"sets_sent": self.sets_sent, "sets_held": self.sets_held,
               "sets_failed": self.sets_failed, "marks_sent": self.marks_sent,
               "frames_dropped_tx": self.node.bus.stats.dropped_tx}  # fmt: skip
        out.update(self.node.report.counters)
        return out
