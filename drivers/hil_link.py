"""The simulator as a sample source and an actuator sink: HIL frames in, HIL answers out.

`HilSource` reads the simulator's datagrams (docs/simulator-link.md): each is a
frame of HIL_SENSOR samples with HIL_GPS, RPM and BATTERY_STATUS when due. It
checks every value (drivers/hil.py) and every time (SourceClock: one stamp far from the stream
cannot move the vehicle clock; a restarted simulator is recognised and adopted
at the vehicle's present), hands the samples to the runner as one batch that
drives the clock to the frame's last HIL_SENSOR, and then answers the frame
with `HilSink`'s latest command, stamped with that HIL_SENSOR's own time, which
is what the simulator waits for in lockstep. It answers even a frame whose
samples were refused: the simulator asked.

The answer leaves before anything the simulator need not wait for: the packets
go to the log and the host's deferred work (telemetry) runs after it.

`HilSink` holds the command each tick shapes. In real time it also falls back to
the safe value by itself when ticks stop (GuardedSink); in lockstep it does not,
since the simulator holds still without answers and there is nothing to make safe.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from typing import TypeVar

from drivers.hil import HilFrame, decode_frame, encode_actuators
from drivers.links import AdaptiveSpin, Link, UdpLink, let_the_loop_run
from drivers.mavlink import Encoder, Parser
from drivers.samples import ActuatorCommand, BatterySample, GpsFix, ImuSample, MagSample, RpmSample
from drivers.sinks import GuardedSink, OutputLimits
from drivers.sources import Sample, SampleBatch, SampleSink, SourceReport
from drivers.timebase import SourceClock

Tap = Callable[[Sequence[bytes]], None]
_S = TypeVar("_S", ImuSample, MagSample, GpsFix, RpmSample, BatterySample)
JUMP_USEC = 250_000


class HilSink(GuardedSink):
    def __init__(
        self,
        link: Link,
        encoder: Encoder,
        *,
        lockstep: bool,
        limits: OutputLimits | None = None,
        tap: Tap | None = None,
    ) -> None:
        super().__init__("hil", limits)
        self.send_on_tick = False
        self.link = link
        self.encoder = encoder
        self.lockstep = lockstep
        self.tap = tap
        self.answered_usec = 0  # the simulator time of the last frame answered

    def answer(self, time_usec: int) -> bytes:
        """The answer to the frame whose last HIL_SENSOR is at `time_usec`, sent now."""
        command = self.current
        reply = encode_actuators(
            self.encoder,
            ActuatorCommand(time_usec, command.throttle, command.nozzle, command.bucket),
        )
        self.answered_usec = time_usec
        if self.link.up:
            self.link.send(reply)
        return reply

    def _send(self, command: ActuatorCommand) -> None:
        """Only the fallback and the last safe value come here: ticks are answered per frame."""
        reply = self.answer(self.answered_usec)
        if self.tap is not None:
            self.tap([reply])

    def _why_stale(self, now: float | None = None) -> str | None:
        return None if self.lockstep else super()._why_stale(now)


class HilSource:
    """The simulator's frames as samples, answered through `sink` (see the module doc)."""

    name = "hil"

    def __init__(
        self,
        link: UdpLink,
        sink: HilSink,
        *,
        spin_s: float = 0.0,
        watch: Sequence[Link] = (),
        tap: Tap | None = None,
    ) -> None:
        self.link = link
        self.sink = sink
        self.parser = Parser()
        # Frames are 30 ms apart and the simulator's time never skips: a step of a quarter
        # second is a hostile or broken stamp, refused until the stream confirms it.
        self.clock = SourceClock("Simulator", as_is=True, jump_usec=JUMP_USEC)
        self.report = SourceReport()
        self.frames = 0
        self.spin_hits = 0
        self.last_sample_wall = time.monotonic()
        self._spin = AdaptiveSpin(spin_s)
        self._watch = list(watch)
        self._tap = tap
        self._closed = False
        # Called with the frame's time right before each answer: a DroneCAN sink marks the
        # bus there, so the simulator knows which commands the answer follows (drivers/can).
        self.before_answer: list[Callable[[int], None]] = []

    @property
    def counters(self) -> dict[str, int]:
        return self.report.counters

    def take_events(self) -> list[str]:
        return [*self.report.take_events(), *self.clock.take_events()]

    def close(self) -> None:
        self._closed = True
        self.link.interrupt()

    async def run(self, sink: SampleSink) -> None:
        spin, link = self._spin, self.link
        clock = time.perf_counter
        answered = clock()
        while not self._closed:
            datagram = spin.poll(link, self._watch)
            if datagram is None and spin.interrupted:
                await let_the_loop_run()
                continue
            if datagram is None:
                datagram = await link.recv()
                if datagram is None:
                    return
                spin.answered_after(clock() - answered)
            else:
                self.spin_hits += 1
            self.on_datagram(datagram, sink)
            answered = clock()
            if spin.loop_due():
                # Frames caught by polling keep the loop waiting: the watchdog, the signals
                # and the ground stations get their turn.
                await let_the_loop_run()

    def _stamped(self, frame: HilFrame, now: int) -> tuple[list[Sample], int | None]:
        """The frame's samples on the vehicle clock, and the time it brings the clock to.

        Each HIL_SENSOR's time is checked by the SourceClock; a refused one takes its IMU
        and magnetometer samples with it, and the GPS and RPM of a frame whose last
        HIL_SENSOR was refused go too (they carry that sample's time), and so do the
        battery monitor's readings.
        """
        samples: list[Sample] = []
        mapper = self.clock
        refused = 0
        last: int | None = None
        for sensor in frame.sensors:
            t = mapper.map(sensor.time_usec, now)
            last = t
            if t is None:
                refused += 1
                continue
            offset = t - sensor.time_usec
            if sensor.imu is not None:
                samples.append(_restamped(sensor.imu, offset))
            if sensor.mag is not None:
                samples.append(_restamped(sensor.mag, offset))
            now = max(now, t)
        if refused:
            self.report.refuse(
                "time",
                f"Simulator: HIL_SENSOR at {frame.sensors[-1].time_usec} us refused: too far "
                "from the vehicle clock",
            )
            self.report.count("time", refused - 1)
        if last is None:
            return samples, None
        offset = last - frame.sensors[-1].time_usec
        samples += [_restamped(fix, offset) for fix in frame.gps]
        samples += [_restamped(rpm, offset) for rpm in frame.rpm]
        samples += [_restamped(battery, offset) for battery in frame.battery]
        return samples, last

    def on_datagram(self, datagram: bytes, sink: SampleSink) -> None:
        """One simulator datagram: samples to `sink`, then the answer, then the log."""
        packets = self.parser.feed_raw(datagram)
        frame = decode_frame(packets, truth=False)
        report = self.report
        for issue in frame.issues:
            # A sample the decoder refused (NaN, missing fields) never reaches the filter.
            report.refuse(issue.kind, f"Simulator: {issue.text}")
        last_sensor = frame.last_sensor_usec
        tap = self._tap
        if last_sensor is None:
            if tap is not None:
                tap([raw.buf for raw in packets])
            return
        self.last_sample_wall = time.monotonic()
        self.frames += 1
        samples, clock_usec = self._stamped(frame, sink.now_usec())
        try:
            sink.deliver(SampleBatch(self.name, samples, clock_usec))
        except BaseException:
            if tap is not None:
                tap([raw.buf for raw in packets])  # the frame that broke it belongs in the log
            raise
        for hook in self.before_answer:
            hook(last_sensor)
        reply = self.sink.answer(last_sensor)
        if tap is not None:
            tap([raw.buf for raw in packets])
            tap([reply])
        after = getattr(sink, "after_delivery", None)
        if after is not None:
            after()


def _restamped(sample: _S, offset: int) -> _S:
    return dataclasses.replace(sample, time_usec=sample.time_usec + offset) if offset else sample
