"""The simulator's UDP link: frames of HIL messages out, HIL_ACTUATOR_CONTROLS in.

Two ways to pace it (docs/simulator-link.md):
- lockstep: send a frame, wait for the answer to its last HIL_SENSOR, step on.
  A lost datagram is resent after `retry_s`; a peer silent for `peer_timeout_s`
  ends the run with `PeerSilent`. Until the peer has answered once the first
  frame is resent for up to `startup_timeout_s` (the autopilot may start later).
- real time (x speedup): frames on a drift-free schedule, each stepped with the
  latest command heard.

In lockstep the answer is first waited for by polling the socket for up to
`spin_s` (`drivers.links.AdaptiveSpin`): the peer answers sooner than the kernel
wakes a sleeping process. Work the peer need not wait for (the truth CSV) runs
after the frame has gone, while the peer computes its answer.

The world is stepped only here, so the run is the world's pure transition fed
by the commands received; the same seed and the same answers give the same run.
"""

from __future__ import annotations

import asyncio
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol, TextIO

from drivers.hil import (
    HIL_ACTUATOR_CONTROLS,
    SIMULATOR_COMPID,
    decode_actuators,
    encode_battery,
    encode_gps,
    encode_rpm,
    encode_sensor,
    encode_truth,
)
from drivers.links import AdaptiveSpin, UdpLink, let_the_loop_run
from drivers.mavlink import Encoder, Parser
from drivers.samples import ActuatorCommand, MagSample


class SimulatedWorld(Protocol):
    """What the link needs of sitl.world.World."""

    @property
    def time_usec(self) -> int: ...

    def advance(self, command: ActuatorCommand, duration_usec: int, on_step: Any = None) -> Any: ...

    @property
    def state(self) -> Any: ...

    def esc_reading(self) -> tuple[float, float]: ...


@dataclass(frozen=True)
class LinkOptions:
    frame_usec: int = 30_000
    lockstep: bool = True
    speedup: float = 1.0
    duration_s: float | None = None
    retry_s: float = 0.075
    peer_timeout_s: float = 5.0
    startup_timeout_s: float = 60.0
    sysid: int = 1
    compid: int = SIMULATOR_COMPID
    pause_at_s: tuple[float, ...] = ()  # lockstep: hold still at each until resume() (SIGUSR1)
    spin_s: float = 0.002  # lockstep: poll this long for the answer before sleeping; 0: never


class BusActuators(Protocol):
    """Where the jets' commands come from instead of the answer's values (sitl.can_nodes)."""

    async def lockstep_command(self, time_usec: int) -> ActuatorCommand: ...

    def realtime_command(self, time_usec: int) -> ActuatorCommand: ...

    def after_frame(self, frame: Any, voltage_v: float, esc_current_a: float) -> None: ...


class PeerSilent(Exception):
    """The autopilot stopped answering in lockstep; the message is one line."""


@dataclass
class LinkStats:
    frames: int = 0
    sim_time_s: float = 0.0
    wall_time_s: float = 0.0
    retries: int = 0
    startup_resends: int = 0
    bad_packets: int = 0
    stale_answers: int = 0
    overruns: int = 0
    spin_hits: int = 0  # lockstep answers caught by polling, without a wake-up

    @property
    def realtime_factor(self) -> float:
        return self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else 0.0

    def summary(self) -> str:
        return (
            f"sitl: frames={self.frames} sim_time_s={self.sim_time_s:.3f} "
            f"wall_time_s={self.wall_time_s:.3f} realtime_factor={self.realtime_factor:.1f} "
            f"retries={self.retries} bad_packets={self.bad_packets} spin_hits={self.spin_hits}"
        )


class FrameEncoder:
    """A world Frame as one datagram: HIL_SENSOR per IMU sample, then GPS, RPM, truth."""

    def __init__(self, sysid: int, compid: int) -> None:
        self.encoder = Encoder(sysid, compid)

    def encode(self, frame: Any) -> bytes:
        enc = self.encoder
        mags: dict[int, MagSample] = {m.time_usec: m for m in frame.mag}
        parts = [encode_sensor(enc, imu, mags.get(imu.time_usec)) for imu in frame.imu]
        parts += [encode_gps(enc, fix) for fix in frame.gps]
        parts += [encode_rpm(enc, rpm) for rpm in frame.rpm]
        parts += [encode_battery(enc, sample) for sample in frame.battery]
        parts.append(encode_truth(enc, frame.truth))
        return b"".join(parts)


class SimLink:
    """Runs a world against a peer over a UDP endpoint until done, stopped or failed."""

    def __init__(
        self,
        world: SimulatedWorld,
        endpoint: UdpLink,
        options: LinkOptions,
        on_step: Callable[[Any], None] | None = None,
        log: TextIO | None = None,
        after_send: Callable[[], None] | None = None,
        actuators: BusActuators | None = None,
    ) -> None:
        """`on_step` sees every physics step's state; `after_send` runs once each frame
        is on its way, for work the peer need not wait for. With `actuators` (a CAN bus)
        the answers only pace the world: the values come from the bus."""
        self.world = world
        self.endpoint = endpoint
        self.options = options
        self.on_step = on_step
        self.after_send = after_send
        self.actuators = actuators
        self._answer_usec: int | None = None  # the time of the last answer matched
        self._spin = AdaptiveSpin(options.spin_s)
        self.stats = LinkStats()
        self.command = ActuatorCommand(0, 0.0, 0.0, 0.0)
        self._frames = FrameEncoder(options.sysid, options.compid)
        self._parser = Parser()
        self._log = log if log is not None else sys.stderr
        self._reported: set[str] = set()
        self._stop = asyncio.Event()
        self._answered = False
        self._last_answer = 0.0
        self._resume = asyncio.Event()
        self._pauses = sorted(round(t * 1e6) for t in options.pause_at_s)
        duration = options.duration_s  # asked before every frame: worked out once
        self._end_usec = None if duration is None else round(duration * 1e6)
        self.pauses_done = 0

    def stop(self) -> None:
        """Finish now: the frame in flight is abandoned (signal handlers call this)."""
        self._stop.set()
        self.endpoint.interrupt()

    def resume(self) -> None:
        """Go on after a pause of `pause_at_s` (SIGUSR1 calls this)."""
        self._resume.set()

    def pause_due(self) -> bool:
        """Whether the world has reached its next time of `pause_at_s` (each counts once):
        it then holds still until resumed, so that a ground station can act at an exact
        simulated time and the run does not depend on the machine's speed."""
        if self.pauses_done >= len(self._pauses):
            return False
        if self.world.time_usec < self._pauses[self.pauses_done]:
            return False
        self.pauses_done += 1
        return True

    async def _pause_if_due(self, loop: asyncio.AbstractEventLoop) -> None:
        """Hold the world still at each time of `pause_at_s` until `resume()`."""
        if not self.pause_due():
            return
        print(f"sitl: paused at {self.world.time_usec * 1e-6:.3f} s", file=self._log, flush=True)
        stop = asyncio.ensure_future(self._stop.wait())
        resume = asyncio.ensure_future(self._resume.wait())
        await asyncio.wait({stop, resume}, return_when=asyncio.FIRST_COMPLETED)
        stop.cancel()
        resume.cancel()
        self._resume.clear()
        self._last_answer = loop.time()  # the pause is not the peer's silence

    async def run(self) -> LinkStats:
        loop = asyncio.get_running_loop()
        started = loop.time()
        wall_start = time.perf_counter()
        try:
            if self.options.lockstep:
                await self._run_lockstep(loop)
            else:
                await self._run_realtime(loop, started)
        finally:
            self.stats.wall_time_s = time.perf_counter() - wall_start
            self.stats.bad_packets = self._parser.stats.bad_total
        return self.stats

    # ------------------------------------------------------------ pacing

    def done(self) -> bool:
        """Whether the run is over: stopped, or the world at `duration_s`."""
        if self._stop.is_set():
            return True
        return self._end_usec is not None and self.world.time_usec >= self._end_usec

    def step_frame(self) -> tuple[bytes, int]:
        """Step the world one frame under the latest command: the frame's datagram and the
        time its answer must carry. The pacing loops call it; so does a peer in the same
        process (harness/), which hands the answer to `take_answer`."""
        frame = self.world.advance(self.command, self.options.frame_usec, self.on_step)
        if self.actuators is not None and frame.rpm:
            self.actuators.after_frame(frame, *self.world.esc_reading())
        self.stats.frames += 1
        self.stats.sim_time_s = frame.time_usec * 1e-6
        last_sensor = frame.imu[-1].time_usec if frame.imu else frame.time_usec
        return self._frames.encode(frame), last_sensor

    async def _run_lockstep(self, loop: asyncio.AbstractEventLoop) -> None:
        """Send a frame, wait for its answer; resend after `retry_s`, give up after the timeouts.

        Every wait is bounded by absolute deadlines, whatever else arrives meanwhile:
        only an answer to the frame in flight counts as the peer being alive.
        """
        opts = self.options
        spin, endpoint, after_send = self._spin, self.endpoint, self.after_send
        while not self.done():
            await self._pause_if_due(loop)
            if self._stop.is_set():
                return
            if self.actuators is not None and self._answer_usec is not None:
                self.command = await self.actuators.lockstep_command(self._answer_usec)
            datagram, expected = self.step_frame()
            endpoint.send(datagram)
            first_sent = sent = loop.time()
            if after_send is not None:
                after_send()
            data = spin.poll(endpoint)
            if data is not None and self.take_answer(data, expected, loop.time()):
                self.stats.spin_hits += 1
                if spin.loop_due():
                    # The loop has not run while the answers came by polling: signals
                    # and the other tasks get their turn.
                    await let_the_loop_run()
                continue
            while True:
                data = await endpoint.recv(max(0.0, sent + opts.retry_s - loop.time()))
                now = loop.time()
                if data is not None and self.take_answer(data, expected, now):
                    spin.answered_after(now - first_sent)
                    break
                if self._stop.is_set():
                    return
                if now < sent + opts.retry_s:
                    continue  # something else arrived: keep waiting for this frame's answer
                if self._answered:
                    if now - self._last_answer > opts.peer_timeout_s:
                        raise PeerSilent(
                            f"sitl: peer {self.endpoint.peer} silent for "
                            f"{now - self._last_answer:.1f} s in lockstep "
                            f"(waiting for time_usec {expected})"
                        )
                    self.stats.retries += 1
                else:
                    if now - first_sent > opts.startup_timeout_s:
                        raise PeerSilent(
                            f"sitl: no answer from {self.endpoint.url} "
                            f"in {opts.startup_timeout_s:g} s"
                        )
                    self.stats.startup_resends += 1
                endpoint.send(datagram)
                sent = now

    async def _run_realtime(self, loop: asyncio.AbstractEventLoop, started: float) -> None:
        opts = self.options
        period = opts.frame_usec * 1e-6 / opts.speedup
        deadline = started
        while not self.done():
            if self.actuators is not None:
                self.command = self.actuators.realtime_command(self.world.time_usec)
            datagram, _ = self.step_frame()
            if self.stats.frames == 1:
                # The schedule starts with the first frame: that step may have loaded or
                # compiled the world's numba code, seconds on a cold cache.
                deadline = loop.time()
            self.endpoint.send(datagram)
            if self.after_send is not None:
                self.after_send()
            deadline += period
            while True:
                remaining = deadline - loop.time()
                if remaining <= 0.0:
                    break
                data = await self.endpoint.recv(remaining)
                if self._stop.is_set():
                    return
                if data is not None:
                    self.take_answer(data, None, loop.time())
            if loop.time() - deadline > period:
                self.stats.overruns += 1
            if self._answered and loop.time() - self._last_answer > opts.peer_timeout_s:
                self._report_once(
                    "peer_silent",
                    f"sitl: peer silent for over {opts.peer_timeout_s:g} s, "
                    "holding the jets at neutral",
                )
                self.command = ActuatorCommand(self.world.time_usec, 0.0, 0.0, 0.0)

    # ------------------------------------------------------------ input

    def take_answer(self, data: bytes, expected: int | None, now: float = 0.0) -> bool:
        """Use the datagram's actuator answers; True if one answers time `expected`
        (None: real time, the newest answer wins). `now` is the loop's time, for the
        peer-silence timeouts."""
        parser = self._parser
        bad_before = dict(parser.stats.bad)
        matched = False
        for raw in parser.feed_raw(data):
            if raw.spec.msgid != HIL_ACTUATOR_CONTROLS.msgid:
                continue
            decoded = decode_actuators(raw, self.command)
            for issue in decoded.issues:
                self._report_once(issue.kind, f"sitl: bad actuator input: {issue.text}")
            t = decoded.command.time_usec
            if expected is None:
                # Real time: the newest answer wins; a late or duplicated one is ignored.
                if self.command.time_usec <= t <= self.world.time_usec:
                    self.command = decoded.command
                    self._answered = True
                    self._last_answer = now
                else:
                    self.stats.stale_answers += 1
            elif t == expected:
                self.command = decoded.command
                self._answer_usec = t
                self._answered = True
                self._last_answer = now
                matched = True
            else:
                self.stats.stale_answers += 1
        for kind, count in parser.stats.bad.items():
            if count != bad_before.get(kind, 0):
                self._report_once(kind, f"sitl: dropped packet: {parser.stats.last_reason[kind]}")
        return matched

    def _report_once(self, kind: str, line: str) -> None:
        if kind not in self._reported:
            self._reported.add(kind)
            print(line, file=self._log, flush=True)
