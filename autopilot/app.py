"""The autopilot process: one asyncio TaskGroup around the pure `Vehicle`.

Time. The vehicle clock is the simulator's `time_usec`: each frame of HIL
messages moves it, the samples are fed in time order, and a control tick
runs whenever the clock passes the next deadline (`next += CTRL_TS`, so no
drift). Every reply to the simulator carries the time of the frame's last
HIL_SENSOR, which is what lockstep waits for. Nothing runs before the first
frame (no telemetry either: there is no time yet). If the simulator then falls
silent for `sim_timeout_s` of wall time, the vehicle clock free-runs on the
monotonic clock instead: the sensors go stale, the failsafes act, heartbeats
go on.
A simulator that comes back (its time restarted) is re-based after the
vehicle's time so that time never goes backwards.

Overruns. A tick overruns when its own compute time exceeds CTRL_TS (on a
real boat that is a missed deadline); they are counted, reported once, and
the failsafe makes outputs safe after FS_OVERRUN_N in a row.
"""

from __future__ import annotations

import asyncio
import dataclasses
import json
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TypeVar

from autopilot.clock import MonotonicClock, SteppedClock
from autopilot.config import AutopilotConfig
from autopilot.gcs.server import GcsServer
from autopilot.guidance.events import WaypointReached
from autopilot.links import MavLink
from autopilot.params import Params
from autopilot.tlog import TlogWriter
from autopilot.vehicle import SEVERITY_WARNING, Vehicle
from drivers.hil import HilFrame, decode_frame, encode_actuators
from drivers.links import AdaptiveSpin, UdpLink, let_the_loop_run
from drivers.mavlink import Encoder
from drivers.samples import ActuatorCommand, GpsFix, ImuSample, MagSample, RpmSample

COMPID_AUTOPILOT = 1
WATCHDOG_PERIOD_S = 0.1


@dataclasses.dataclass
class RunStats:
    frames: int = 0
    ticks: int = 0
    overruns: int = 0
    sim_silences: int = 0
    tick_compute_max_s: float = 0.0
    spin_hits: int = 0  # simulator frames caught by polling, without a wake-up


class Autopilot:
    def __init__(self, config: AutopilotConfig, params: Params, log_dir: Path) -> None:
        self.config = config
        self.params = params
        self.clock = SteppedClock()
        self.vehicle = Vehicle(params, config.estimator)
        self.sysid = int(params["SYSID_THISMAV"])
        self.gcs = GcsServer(self.vehicle, params, sysid=self.sysid)
        self.encoder = Encoder(self.sysid, COMPID_AUTOPILOT)
        self.sim_encoder = Encoder(self.sysid, COMPID_AUTOPILOT)
        stamp = time.strftime("%Y%m%d-%H%M%S")
        self.log_dir = log_dir
        # The pid keeps two autopilots started in one second with one log dir apart.
        self.tlog = TlogWriter(log_dir / f"jetpilot-{stamp}-{os.getpid()}.tlog", self.clock)
        self.stats = RunStats()
        self.gcs_links: list[MavLink] = []
        self.sim_link: MavLink | None = None
        self._period_usec = round(params["CTRL_TS"] * 1e6)
        self._next_tick_usec: int | None = None
        self._last_overran = False
        self._said_overrun = False
        self._said_issue: set[str] = set()
        self._last_frame_wall = time.monotonic()
        self._free_running = False
        self._said_waiting = False
        self._wall = MonotonicClock()
        self._free_run_from_usec = 0
        self._sim_offset_usec = 0
        self._state_changed = True  # the vehicle changed since the last GCS tick
        params.observe(self._on_param)

    def _on_param(self, name: str, value: float) -> None:
        if name == "CTRL_TS":
            self._period_usec = round(value * 1e6)

    # --- lifecycle ----------------------------------------------------------------------------

    async def open(self, sim_url: str | None, gcs_urls: Sequence[str]) -> None:
        """Bind every socket first, so a port in use fails before anything runs."""
        for index, url in enumerate(gcs_urls):
            endpoint = await UdpLink.open(url)
            link = MavLink(f"gcs{index}", endpoint, self.encoder, self.tlog.write)
            self.gcs_links.append(link)
            self.gcs.add_link(index, self._now_s())
        if sim_url is not None:
            endpoint = await UdpLink.open(sim_url)
            self.sim_link = MavLink(
                "sim", endpoint, self.sim_encoder, self.tlog.write, self.tlog.write_all
            )

    async def run(self, stop: asyncio.Event) -> None:
        try:
            async with asyncio.TaskGroup() as group:
                tasks = [
                    group.create_task(self._gcs_rx(i, link))
                    for i, link in enumerate(self.gcs_links)
                ]
                if self.sim_link is not None:
                    tasks.append(group.create_task(self._sim_rx(self.sim_link)))
                tasks.append(group.create_task(self._watchdog()))
                await stop.wait()
                for task in tasks:
                    task.cancel()
        finally:
            self.close()

    def close(self) -> None:
        for link in self.gcs_links:
            link.close()
        if self.sim_link is not None:
            self.sim_link.close()
        self.tlog.close()

    def summary(self) -> dict[str, object]:
        return {
            "frames": self.stats.frames,
            "control_ticks": self.stats.ticks,
            "control_overruns": self.stats.overruns,
            "tick_compute_max_ms": round(self.stats.tick_compute_max_s * 1e3, 3),
            "sim_silences": self.stats.sim_silences,
            "sim_spin_hits": self.stats.spin_hits,
            "rejected_samples": dict(self.vehicle.rejected),
            "estimator_counters": dict(self.vehicle.estimator.counters),
            "bad_packets": {
                link.name: dict(link.parser.stats.bad)
                for link in [*self.gcs_links, *([self.sim_link] if self.sim_link else [])]
            },
            "sim_time_s": self.clock.now_usec() / 1e6,
            "tlog": str(self.tlog.path),
        }

    def write_summary(self) -> Path:
        path = self.log_dir / "summary.json"
        path.write_text(json.dumps(self.summary(), indent=1) + "\n", encoding="utf-8")
        return path

    # --- the simulator link -----------------------------------------------------------------

    async def _sim_rx(self, link: MavLink) -> None:
        spin = AdaptiveSpin(self.config.links.sim_spin_us * 1e-6)
        endpoint = link.endpoint
        # A ground station's datagram cuts a spin short: its command takes effect before
        # the next frame, as it would if the loop had been waiting.
        ground_stations = [gcs.endpoint for gcs in self.gcs_links]
        clock = time.perf_counter
        answered = clock()
        while True:
            datagram = spin.poll(endpoint, ground_stations)
            if datagram is None and spin.interrupted:
                await let_the_loop_run()
                continue
            if datagram is None:
                datagram = await endpoint.recv()
                if datagram is None:
                    return
                spin.answered_after(clock() - answered)
            else:
                self.stats.spin_hits += 1
            self._on_sim_datagram(link, datagram)
            answered = clock()
            if spin.loop_due():
                # Frames caught by polling keep the loop waiting: the watchdog and the
                # signals get their turn.
                await let_the_loop_run()

    def _on_sim_datagram(self, link: MavLink, datagram: bytes) -> None:
        packets = link.decode_raw(datagram)
        frame = decode_frame(packets, truth=False)
        for issue in frame.issues:
            # A sample the decoder refused (NaN, missing fields) never reaches the filter.
            sensor = issue.kind.split("_", 1)[0]
            self.vehicle.rejected[sensor] = self.vehicle.rejected.get(sensor, 0) + 1
            self._say_once(f"hil:{issue.kind}", f"Simulator: {issue.text}")
        last_sensor = frame.last_sensor_usec
        if last_sensor is None:
            link.log_received(packets)
            return
        if self._free_running:
            self._resume_from_free_run(frame)
        self._last_frame_wall = time.monotonic()
        self.stats.frames += 1
        try:
            self._feed(frame)
            self._run_due_ticks()
        except BaseException:
            link.log_received(packets)  # the frame that broke it belongs in the log
            raise
        command = self.vehicle.command
        reply = ActuatorCommand(last_sensor, command.throttle, command.nozzle, command.bucket)
        link.answer(packets, encode_actuators(self.sim_encoder, reply))
        # Everything from here on overlaps the simulator computing the next frame.
        self._flush_vehicle_messages()
        if self._state_changed or self._now_s() >= self.gcs.quiet_until():
            self._gcs_tick()

    def _feed(self, frame: HilFrame) -> None:
        """Samples in time order: each HIL_SENSOR's IMU and magnetometer, then GPS and RPM."""
        offset = self._sim_offset_usec
        vehicle = self.vehicle
        clock = self.clock
        for sensor in frame.sensors:
            clock.advance_to(sensor.time_usec + offset)
            if sensor.imu is not None:
                vehicle.on_imu(_shifted(sensor.imu, offset))
            if sensor.mag is not None:
                vehicle.on_mag(_shifted(sensor.mag, offset))
        for fix in frame.gps:
            vehicle.on_gps(_shifted(fix, offset))
        for rpm in frame.rpm:
            vehicle.on_rpm(_shifted(rpm, offset))

    def _resume_from_free_run(self, frame: HilFrame) -> None:
        first = frame.sensors[0].time_usec
        self._sim_offset_usec = max(0, self.clock.now_usec() + self._period_usec - first)
        self._free_running = False
        self.vehicle.say(SEVERITY_WARNING, "Simulator back: following its time again")

    # --- control ------------------------------------------------------------------------------

    def _run_due_ticks(self) -> None:
        now = self.clock.now_usec()
        if self._next_tick_usec is None:
            self._next_tick_usec = now
        while self._next_tick_usec <= now:
            self._tick(self._next_tick_usec)
            self._next_tick_usec += self._period_usec

    def _tick(self, time_usec: int) -> None:
        started = time.perf_counter()
        self.vehicle.tick(time_usec, self._last_overran)
        events = self.vehicle.take_events()
        self._state_changed |= self.vehicle.take_changed() or bool(events)
        for event in events:
            if isinstance(event, WaypointReached):
                self.gcs.mission_item_reached(event.seq)
        self._flush_vehicle_messages()
        elapsed = time.perf_counter() - started
        self.stats.ticks += 1
        self.stats.tick_compute_max_s = max(self.stats.tick_compute_max_s, elapsed)
        self._last_overran = elapsed > self._period_usec * 1e-6
        if self._last_overran:
            self.stats.overruns += 1
            if not self._said_overrun:
                self._said_overrun = True
                self._say(
                    SEVERITY_WARNING,
                    f"Control tick overran: {elapsed * 1e3:.1f} ms"
                    f" > {self._period_usec / 1e3:.0f} ms",
                )

    async def _watchdog(self) -> None:
        """Wall-clock supervision: report a silent simulator and free-run without it."""
        timeout = self.config.links.sim_timeout_s
        while True:
            await asyncio.sleep(WATCHDOG_PERIOD_S)
            if self.sim_link is None:
                continue
            silent = time.monotonic() - self._last_frame_wall
            if silent < timeout:
                continue
            if self.stats.frames == 0:
                # Before the first frame there is no simulated time to follow; running
                # ahead of it would offset every later sample from the simulator's clock.
                if not self._said_waiting:
                    self._said_waiting = True
                    print(
                        f"python -m autopilot: waiting for the simulator's first frame on "
                        f"{self.sim_link.endpoint.url}",
                        file=sys.stderr,
                        flush=True,
                    )
                continue
            if not self._free_running:
                self._free_running = True
                self.stats.sim_silences += 1
                self._free_run_from_usec = self.clock.now_usec() - self._wall.now_usec()
                self.vehicle.say(
                    SEVERITY_WARNING,
                    f"Simulator silent for {silent:.1f} s: running on the monotonic clock",
                )
            self.clock.advance_to(self._free_run_from_usec + self._wall.now_usec())
            self._run_due_ticks()
            self._gcs_tick()

    # --- ground stations -------------------------------------------------------------------

    def _now_s(self) -> float:
        return self.clock.now_usec() / 1e6

    async def _gcs_rx(self, index: int, link: MavLink) -> None:
        while True:
            datagram = await link.endpoint.recv()
            if datagram is None:
                return
            now = self._now_s()
            for msg in link.decode(datagram):
                if msg.get_msgId() == 0 and getattr(msg, "type", None) == 6:  # a GCS heartbeat
                    self.vehicle.failsafes.note_gcs_heartbeat(self.clock.now_usec())
                for reply in self.gcs.on_message(index, msg, now):
                    link.send(reply)
            if self.vehicle.take_changed():
                # Mode or arming changed by this request: the heartbeat goes out now,
                # even while the simulator holds still.
                self._gcs_tick()
            else:
                self._flush_vehicle_messages()

    def _flush_vehicle_messages(self) -> None:
        for message in self.vehicle.drain_messages():
            self._say(message.severity, message.text)

    def _say(self, severity: int, text: str) -> None:
        """A STATUSTEXT to every ground station, and the same line on stderr, on vehicle time."""
        print(f"[{self.clock.now_usec() / 1e6:9.3f} s] {text}", file=sys.stderr, flush=True)
        self.gcs.say(severity, text)

    def _gcs_tick(self) -> None:
        self._state_changed = False
        self._flush_vehicle_messages()
        for index, messages in self.gcs.tick(self._now_s()).items():
            if messages:
                self.gcs_links[index].send_all(messages)

    def _say_once(self, kind: str, text: str) -> None:
        if kind not in self._said_issue:
            self._said_issue.add(kind)
            self._say(SEVERITY_WARNING, text)


_Sample = TypeVar("_Sample", ImuSample, MagSample, GpsFix, RpmSample)


def _shifted(sample: _Sample, offset: int) -> _Sample:
    return dataclasses.replace(sample, time_usec=sample.time_usec + offset) if offset else sample
