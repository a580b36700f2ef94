"""The autopilot process: one asyncio TaskGroup around a `VehicleHost`.

The process is the I/O around the vehicle's host (autopilot/host.py: the vehicle,
its control runner, its ground-station server) and nothing more: it opens the
links, the sample sources and the actuator sinks the config names, hands every
batch of samples and every ground station's message to the host, and sends what
it returns.

Time. With the simulator as the sensor source the vehicle clock is the
simulator's `time_usec`: each frame moves it and the ticks due run after the
frame (SITL's figures depend on nothing else). When the simulator falls silent
the clock goes on from the monotonic clock, so the ticks, the heartbeats and the
failsafes carry on: in real time after two control periods of silence, in
lockstep (where the simulator may hold still on purpose: the scenario runner
pauses it) after `sim_timeout_s`. A simulator that comes back, or a new one, is
adopted at the vehicle's present (drivers/timebase.py), never a freeze. With a
flight controller or other hardware as the source, the clock is the monotonic
clock and the tick free-runs every CTRL_TS.
"""

from __future__ import annotations

import asyncio
import dataclasses
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from autopilot.clock import MonotonicClock, SteppedClock
from autopilot.config import AutopilotConfig, SensorSpec
from autopilot.gcs.server import Message
from autopilot.host import VehicleHost
from autopilot.links import MavLink
from autopilot.params import Params
from autopilot.signing import BoatSigning
from autopilot.state import BoatState
from autopilot.tlog import TlogWriter
from autopilot.vehicle import SEVERITY_WARNING
from drivers.fc import FcConnection, FcSource, ServoSink
from drivers.fc.source import BOOKKEEPING as FC_BOOKKEEPING
from drivers.hil_link import HilSink, HilSource
from drivers.links import Link, LinkError, UdpLink, open_link
from drivers.mavlink import Encoder
from drivers.nmea import open_nmea
from drivers.nmea.decode import BOOKKEEPING as NMEA_BOOKKEEPING
from drivers.samples import ImuSample
from drivers.sinks import ActuatorSink
from drivers.sources import MEASUREMENTS, SampleBatch, SampleSource

COMPID_AUTOPILOT = 1
# A source's counters of samples handed over carry the measurement's bare name ("gps").
NOT_REFUSED = frozenset(MEASUREMENTS.values()) | FC_BOOKKEEPING | NMEA_BOOKKEEPING
WATCHDOG_PERIOD_S = 0.1
# In real time the simulator sends a frame every 30 ms; a silence this many control periods
# long means it is gone (or stuck), and the vehicle runs on without it.
REALTIME_SILENT_PERIODS = 2


@dataclass
class Status:
    """What the process saw, beyond the runner's own counters."""

    sim_silences: int = 0
    free_running: bool = False
    exit_reason: str = ""


class Autopilot:
    def __init__(
        self,
        config: AutopilotConfig,
        params: Params,
        log_dir: Path,
        *,
        state: BoatState | None = None,
        signing: BoatSigning | None = None,
    ) -> None:
        """`state`: the state folder (parameters, mission); `signing`: the links' signing."""
        self.config = config
        self.params = params
        self.state = state
        self.signing = signing
        self.clock = SteppedClock()
        self.host = VehicleHost(
            config,
            params,
            clock=self.clock,
            tick_timer=time.perf_counter,
            on_say=self._print,
            storage=state,
            signing=signing,
        )
        self.vehicle = self.host.vehicle
        self.runner = self.host.runner
        self.gcs = self.host.gcs
        self.sysid = int(params["SYSID_THISMAV"])
        # One encoder per ground-station link (each signs, or not, on its own), one for the sim.
        self.sim_encoder = Encoder(self.sysid, COMPID_AUTOPILOT)
        self.encoders = [self.sim_encoder]
        stamp = time.strftime("%Y%m%d-%H%M%S")
        self.log_dir = log_dir
        # The pid keeps two autopilots started in one second with one log dir apart.
        self.tlog = TlogWriter(log_dir / f"jetpilot-{stamp}-{os.getpid()}.tlog", self.clock)
        self.status = Status()
        self.gcs_links: list[MavLink] = []
        self.sources: list[SampleSource] = []
        self.sinks: list[ActuatorSink] = []
        self.hil: HilSource | None = None
        self.fc: FcConnection | None = None  # shared by the fc source and the servo sink
        self.fc_source: FcSource | None = None
        self._links: list[Link] = []
        self._said_waiting = False
        self._wall = MonotonicClock()
        self._free_run_from_usec = 0
        self._last_imu_usec: int | None = None  # hardware: the newest IMU sample's stamp
        self._closed = False
        params.observe(self._on_param)

    def _on_param(self, name: str, value: float) -> None:
        if name == "SYSID_THISMAV" and int(value) != self.sysid:
            # Every packet from now on carries the new id, on every link.
            self.sysid = int(value)
            for encoder in self.encoders:
                encoder.set_sysid(self.sysid)

    # --- lifecycle ----------------------------------------------------------------------------

    async def open(self) -> None:
        """Open every link first, so a port in use or a missing device fails before anything
        runs (LinkError, one line)."""
        links = self.config.links
        for index, url in enumerate(links.gcs):
            link = await self._open_link(url)
            budget = links.gcs_bytes_per_s or None
            encoder = Encoder(self.sysid, COMPID_AUTOPILOT)
            self.encoders.append(encoder)
            log = self.tlog.link(f"gcs{index}", url, self._our_ids)
            mavlink = MavLink(f"gcs{index}", link, encoder, log.write, budget)
            self.gcs_links.append(mavlink)
            if self.signing is not None:
                self.signing.attach(index, mavlink)
            self.host.add_gcs_link(index)
        for spec in self.config.sensors:
            await self._open_source(spec)
        if links.actuators == "hil" and self.hil is None:
            raise LinkError(
                "--actuators hil: needs the simulator as a sensor source (--sensors hil)"
            )
        if links.actuators == "dronecan":
            self._open_dronecan()
        if links.actuators == "servo":
            await self._open_servo()
        if self.signing is not None and self.signing.configured:
            print(f"python -m autopilot: {self.signing.describe()}", file=sys.stderr, flush=True)
        # What the run starts with, beside the tlog, for a replay's re-run (autopilot/tlog.py).
        self.tlog.write_start(self.config, self.params)

    def _our_ids(self) -> tuple[int, int]:
        """Who we are on the simulator's and the ground stations' links (for the tlog)."""
        return self.sysid, COMPID_AUTOPILOT

    def _open_dronecan(self) -> None:
        """The ESCs and servos on CAN, and the ESCs' status as a source.

        In SITL lockstep each frame's answer is preceded by a sync mark on the bus (see
        drivers/can/sync.py), and the RPM the vehicle uses comes from the frames (the
        bus's esc.Status arrive at times no frame fixes, which would make the run depend
        on the machine); elsewhere the RPM comes from the ESCs.
        """
        from drivers.can import open_dronecan  # the bus's libraries load only when used

        hil = self.hil
        lockstep_sim = hil is not None and self.config.links.lockstep
        settings = dataclasses.replace(self.config.dronecan, sync_marks=lockstep_sim)
        sink, source = open_dronecan(settings)
        self.sinks.append(sink)
        self.runner.sinks.append(sink)
        self.sources.append(source)
        self.runner.routes.setdefault("rpm", "hil" if lockstep_sim else source.name)
        if hil is not None and lockstep_sim:
            hil.before_answer.append(sink.sync_mark)

    async def _open_link(self, url: str) -> Link:
        link = await open_link(url)
        self._links.append(link)
        return link

    async def _fc_connection(self) -> FcConnection:
        """The one connection to the flight controller, opened by whichever needs it first."""
        if self.fc is None:
            url, settings = self.config.links.fc, self.config.fc
            link = await self._open_link(url)
            tap = self.tlog.link("fc", url, lambda: (settings.sysid, settings.compid))
            self.fc = FcConnection(link, settings, tap=tap)
        return self.fc

    async def _open_servo(self) -> None:
        sink = ServoSink(await self._fc_connection(), self.config.servo)
        watched = self.fc_source or (self.sources[0] if self.sources else None)
        if watched is not None:
            sink.watch_source(lambda: time.monotonic() - watched.last_sample_wall)
        self.sinks.append(sink)
        self.runner.sinks.append(sink)

    async def _open_source(self, spec: SensorSpec) -> None:
        if spec.kind == "fc":
            self.fc_source = FcSource(await self._fc_connection())
            self.sources.append(self.fc_source)
            return
        if spec.kind == "nmea":
            nmea = await open_nmea(spec.url, self.config.nmea)
            if nmea.link is not None:
                self._links.append(nmea.link)
            self.sources.append(nmea)
            return
        links = self.config.links
        link = await self._open_link(links.sim)
        if not isinstance(link, UdpLink):
            raise LinkError(f"--sim {links.sim}: the simulator speaks UDP (udpin: or udpout:)")
        tap = self.tlog.link("sim", links.sim, self._our_ids)
        sink = HilSink(link, self.sim_encoder, lockstep=links.lockstep, tap=tap)
        self.hil = HilSource(
            link,
            sink,
            spin_s=links.sim_spin_us * 1e-6,
            watch=[gcs.link for gcs in self.gcs_links],
            tap=tap,
        )
        hil = self.hil
        sink.watch_source(lambda: time.monotonic() - hil.last_sample_wall)
        self.sources.append(hil)
        self.sinks.append(sink)
        self.runner.sinks.append(sink)

    async def run(self, stop: asyncio.Event) -> None:
        loop = asyncio.get_running_loop()
        loop.set_exception_handler(self._loop_exception)
        try:
            async with asyncio.TaskGroup() as group:
                tasks = [
                    group.create_task(self._gcs_rx(i, link))
                    for i, link in enumerate(self.gcs_links)
                ]
                tasks += [group.create_task(source.run(self)) for source in self.sources]
                tasks += [group.create_task(sink.run()) for sink in self.sinks]
                keeper = self._clock_keeper() if self.hil is not None else self._free_run()
                tasks.append(group.create_task(keeper))
                await stop.wait()
                for task in tasks:
                    task.cancel()
        finally:
            self.close()

    def close(self) -> None:
        """Safe outputs first, then the links, then the log; once, on every way out."""
        if self._closed:
            return
        self._closed = True
        for sink in self.sinks:
            sink.close()
        for source in self.sources:
            source.close()
        for link in self._links:
            link.close()
        self.host.close()
        if self.signing is not None:
            self.signing.close()
        if self.state is not None:
            self.state.close()  # after signing: its last timestamp goes through the writer
        self.tlog.close()

    def summary(self) -> dict[str, object]:
        stats = self.runner.stats
        hil = self.hil
        rejected = dict(self.vehicle.rejected)
        for source in self.sources:
            for kind, count in source.counters.items():
                if kind in NOT_REFUSED:
                    continue  # samples handed over, or bookkeeping (no GPS fix yet)
                # Decode refusals by sensor ("imu_nonfinite" counts against the IMU).
                sensor = kind.split("_", 1)[0]
                rejected[sensor] = rejected.get(sensor, 0) + count
        return {
            "frames": hil.frames if hil is not None else 0,
            "control_ticks": stats.ticks,
            "control_overruns": stats.overruns,
            "skipped_ticks": stats.skipped_ticks,
            "tick_compute_max_ms": round(stats.tick_compute_max_s * 1e3, 3),
            "sim_silences": self.status.sim_silences,
            "sim_spin_hits": hil.spin_hits if hil is not None else 0,
            "rejected_samples": rejected,
            "runner_refusals": dict(stats.refused),
            "source_counters": {source.name: dict(source.counters) for source in self.sources},
            "estimator_counters": dict(self.vehicle.estimator.counters),
            "gcs_refusals": self.gcs.refusals,
            "bad_packets": {
                **{link.name: link.bad_packets for link in self.gcs_links},
                **({"sim": dict(hil.parser.stats.bad)} if hil is not None else {}),
            },
            "telemetry_dropped": {link.name: dict(link.dropped) for link in self.gcs_links},
            "sim_time_s": self.clock.now_usec() / 1e6,
            "tlog": str(self.tlog.path),
            "exit_reason": self.status.exit_reason,
        }

    @property
    def summary_path(self) -> Path:
        """Named like the tlog, so runs sharing a log folder keep their own summaries."""
        return self.tlog.path.with_suffix(".summary.json")

    def write_summary(self) -> Path:
        path = self.summary_path
        path.write_text(json.dumps(self.summary(), indent=1) + "\n", encoding="utf-8")
        return path

    # --- samples and ticks (the runner's host) --------------------------------------------------

    def now_usec(self) -> int:
        """The vehicle clock, to stamp samples on: the simulator's time, or on hardware the
        monotonic clock itself (the runner's catches up with it after each batch)."""
        return self.runner.now_usec() if self.hil is not None else self._wall.now_usec()

    def _note_wall(self) -> None:
        """Outside lockstep the ground-station failsafe also counts wall time (a live station
        beats once a wall second however fast the simulation runs): autopilot/failsafe.py."""
        if not self.config.links.lockstep:
            self.vehicle.set_wall_time(time.monotonic())

    def deliver(self, batch: SampleBatch) -> None:
        self._note_wall()
        if self.status.free_running and batch.clock_usec is not None:
            self.status.free_running = False
            self.vehicle.say(SEVERITY_WARNING, "Simulator back: following its time again")
        self.runner.deliver(batch)
        if self.hil is None:
            # Hardware: the clock is the monotonic clock; the ticks due run right after the
            # samples that arrived, so a command leaves as soon after its data as it can.
            self.runner.advance_to(self._wall.now_usec(), self._early_usec(batch))

    def _ticks_follow_imu(self, period_s: float) -> bool:
        """[links] tick_with_imu and an IMU sample within the last two periods."""
        if not self.config.links.tick_with_imu or self._last_imu_usec is None:
            return False
        return self._wall.now_usec() - self._last_imu_usec < 2 * period_s * 1e6

    def _early_usec(self, batch: SampleBatch) -> int:
        """How early a tick may run with this batch's IMU sample ([links] tick_with_imu).

        A tick due before the next IMU sample is expected (one IMU interval from now) would
        be computed from this sample anyway; run it now instead of at its deadline, so the
        command leaves with its data, not up to an IMU interval later. The interval is the
        last one seen, at most a control period; 0 (ticks on their grid) without one.
        """
        if not self.config.links.tick_with_imu:
            return 0
        newest = max((s.time_usec for s in batch.samples if isinstance(s, ImuSample)), default=None)
        if newest is None:
            return 0
        previous, self._last_imu_usec = self._last_imu_usec, newest
        if previous is None:
            return 0
        interval = newest - previous
        return interval if 0 < interval <= self.runner.period_usec else 0

    def after_delivery(self) -> None:
        """Work a source's peer need not wait for: it runs after the source has answered."""
        if self.host.due():
            self._drain_events()  # the links', sources' and sinks' lines go out with it
        self._send_outgoing(self.host.outgoing())

    async def _free_run(self) -> None:
        """Hardware: the vehicle clock is the monotonic clock and the tick runs every CTRL_TS,
        on absolute deadlines (`next += CTRL_TS`, no drift); a deadline missed by more than a
        period (the process was stopped) restarts the schedule rather than bursting."""
        wall = self._wall
        deadline = time.monotonic()
        while True:
            period = self.runner.period_usec * 1e-6
            deadline += period
            delay = deadline - time.monotonic()
            if delay < -period:
                deadline = time.monotonic()
            if self._ticks_follow_imu(period):
                # The IMU's arrivals run the ticks (`deliver`); this timer is the fallback,
                # half a period late, so a sample arriving just after a deadline is not
                # beaten to its tick by the timer with the sample before it.
                delay += 0.5 * period
            await asyncio.sleep(max(0.0, delay))
            self._note_wall()
            self.runner.advance_to(wall.now_usec())
            self.after_delivery()

    async def _clock_keeper(self) -> None:
        """With the simulator driving the clock: run on without it while it is silent."""
        hil = self.hil
        assert hil is not None
        while True:
            await asyncio.sleep(self._keeper_period_s())
            silent = time.monotonic() - hil.last_sample_wall
            if silent < self._silence_limit_s():
                continue
            if hil.frames == 0:
                # Before the first frame there is no simulated time to follow; running
                # ahead of it would offset every later sample from the simulator's clock.
                if not self._said_waiting:
                    self._said_waiting = True
                    print(
                        f"python -m autopilot: waiting for the simulator's first frame on "
                        f"{hil.link.url}",
                        file=sys.stderr,
                        flush=True,
                    )
                continue
            if not self.status.free_running:
                self.status.free_running = True
                self.status.sim_silences += 1
                self._free_run_from_usec = self.clock.now_usec() - self._wall.now_usec()
                hil.clock.expect_resume()
                self.vehicle.say(
                    SEVERITY_WARNING,
                    f"Simulator silent for {silent:.2f} s: running on the monotonic clock",
                )
            self._note_wall()
            self.runner.advance_to(self._free_run_from_usec + self._wall.now_usec())
            self._gcs_tick()

    def _silence_limit_s(self) -> float:
        if self.config.links.lockstep:
            return self.config.links.sim_timeout_s
        return REALTIME_SILENT_PERIODS * self.runner.period_usec * 1e-6

    def _keeper_period_s(self) -> float:
        if self.config.links.lockstep:
            return WATCHDOG_PERIOD_S
        return min(WATCHDOG_PERIOD_S, self.runner.period_usec * 1e-6 / 2)

    # --- ground stations -------------------------------------------------------------------

    def _now_s(self) -> float:
        return self.clock.now_usec() / 1e6

    async def _gcs_rx(self, index: int, link: MavLink) -> None:
        host = self.host
        while True:
            received = await link.receive()
            if received is None:
                return
            messages, _peer = received
            self._note_wall()
            replies = host.receive(index, messages)
            if replies:
                link.send_all(replies)  # one datagram for a datagram's worth of answers
            for note in self.gcs.take_notes():
                print(f"python -m autopilot: {note}", file=sys.stderr, flush=True)
            if host.changed_by_request():
                # Mode or arming changed by this request: the heartbeat goes out now,
                # even while the simulator holds still.
                self._gcs_tick()
            else:
                host.flush_messages()

    def _drain_events(self) -> None:
        """One-line reports of the links, sources and sinks, to the ground stations too."""
        owners: list[MavLink | SampleSource | ActuatorSink] = [
            *self.gcs_links,
            *self.sources,
            *self.sinks,
        ]
        for owner in owners:
            for line in owner.take_events():
                self.host.say(SEVERITY_WARNING, line)
        if self.signing is not None:
            self.signing.tick()
            for line in self.signing.take_events():
                self.host.say(SEVERITY_WARNING, line)
        if self.state is not None:
            for line in self.state.take_notes():
                self.host.say(SEVERITY_WARNING, line)

    def _print(self, time_usec: int, _severity: int, text: str) -> None:
        """Every line the vehicle says, on stderr too, on vehicle time."""
        print(f"[{time_usec / 1e6:9.3f} s] {text}", file=sys.stderr, flush=True)

    def _gcs_tick(self) -> None:
        self._drain_events()
        self._send_outgoing(self.host.outgoing(force=True))

    def _send_outgoing(self, outgoing: dict[int, list[Message]]) -> None:
        for index, messages in outgoing.items():
            if messages:
                self.gcs_links[index].send_all(messages)

    def _loop_exception(self, loop: asyncio.AbstractEventLoop, context: dict[str, object]) -> None:
        """A transport's failure (a serial write to an unplugged device) as one line: the
        link itself says it lost the device and reopens it."""
        exc = context.get("exception")
        reason = f"{type(exc).__name__}: {exc}" if exc is not None else context.get("message")
        print(f"python -m autopilot: {reason}", file=sys.stderr, flush=True)
