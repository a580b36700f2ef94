"""`--rerun`: a log's sensor messages through the vehicle again, as fast as they go.

The re-run is one more host of `autopilot.host.VehicleHost`, the class the live
process drives: it keeps no copy of the vehicle's logic, only the order of work
of the live process, on the log's own clock (a stepped clock, moved by the
samples as the live one was):

- our simulator's frames (autopilot/replay/feed.py tells them apart) go to the
  same `drivers.hil_link.HilSource` and `HilSink` as live, on a link that was
  never opened: the frame's samples are checked and stamped, delivered as one
  batch that drives the clock, the ticks due run, and the sink shapes the
  answer, which the live process sent to the simulator and logged right after
  the frame. The re-run's answer is compared with that logged one; then the
  host's deferred work (telemetry, retries) runs, as `after_delivery` does live;
- a ground station's packets go to `host.receive` at their place in the record
  order, on the link they came in on (the live process handles a station's
  datagram between two simulator frames, and logs each packet as it parses it),
  followed by the heartbeat a mode change sends at once, as live;
- a flight controller's telemetry is decoded by drivers/fc/decode.py (the live
  source's decoders), one IMU message and one GPS message fed (as the live
  source selects them), on the flight controller's own clock (its time since
  boot; a reboot is carried on, never a step back), the ticks due run every
  CTRL_TS between its samples.

What makes a run's outputs what they were, and how the re-run gets it the same:
the parameters and the config the vehicle started with (our logs' start record;
defaults otherwise, said), the samples in their frames and order, the ground
station's packets at their place, and the clock (the samples' own times). A
lockstep log of ours is therefore re-run exactly: every recomputed
HIL_ACTUATOR_CONTROLS equals the logged one (`outputs_max_abs_diff` 0). What the
live process did on the wall clock cannot be: a real-time run whose ticks came
from the monotonic clock while the simulator was silent, an overrun that
tripped the failsafe, a flight controller's log (the ticks ran on the wall
clock between its samples).

What-if runs (`--param`) change the starting parameters and feed the same
inputs: open loop, the commands differ and the boat (which moved as logged)
does not follow them.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from autopilot.clock import SteppedClock
from autopilot.config import AutopilotConfig
from autopilot.host import VehicleHost
from autopilot.params import Params
from autopilot.replay.feed import ANSWER, HIL, SENSOR, STATION, Feed
from autopilot.replay.load import LoadedLog
from autopilot.replay.reader import decode
from autopilot.replay.tracks import (
    SIMULATOR_REFERENCES,
    TRUTH_REFERENCES,
    VEHICLE_REFERENCES,
    References,
    Track,
)
from autopilot.tlog_sidecars import sender_ids
from autopilot.vehicle import SEVERITY_WARNING
from drivers.fc.decode import decode as fc_decode
from drivers.hil import HIL_ACTUATOR_CONTROLS
from drivers.hil_link import HilSink, HilSource
from drivers.links import UdpLink, parse_url
from drivers.mavlink import Encoder, RawPacket
from drivers.samples import GpsFix, ImuSample, MagSample
from drivers.sources import Sample, SampleBatch

COMPID_AUTOPILOT = 1
REBOOT_BACK_USEC = 5_000_000  # a flight controller's time this far back is a reboot
_ANSWER_PAYLOAD = slice(10, -2)  # an unsigned MAVLink 2 packet's payload
_CHANNELS = ("throttle", "nozzle", "bucket")


@dataclass
class Outputs:
    """The logged answers and the re-run's, pair by pair (t on the vehicle clock, µs)."""

    t_usec: list[int] = field(default_factory=list)
    logged: list[tuple[float, float, float]] = field(default_factory=list)
    rerun: list[tuple[float, float, float]] = field(default_factory=list)
    time_mismatches: int = 0  # a logged answer for another frame than the re-run's
    unpaired: int = 0  # logged answers with no frame before them (fallback, last safe value)

    def max_abs_diff(self) -> float | None:
        if not self.t_usec:
            return None
        diff = np.abs(np.asarray(self.logged) - np.asarray(self.rerun))
        return float(diff.max())

    def by_channel(self) -> dict[str, dict[str, float]]:
        """Per channel: the largest and the RMS difference, rerun minus logged."""
        if not self.t_usec:
            return {}
        diff = np.asarray(self.rerun) - np.asarray(self.logged)
        return {
            name: {
                "max_abs": round(float(np.abs(diff[:, i]).max()), 6),
                "rms": round(float(np.sqrt(np.mean(diff[:, i] ** 2))), 6),
            }
            for i, name in enumerate(_CHANNELS)
        }


@dataclass
class RerunResult:
    feed: Feed
    outputs: Outputs
    track: Track
    references: References
    frames: int = 0
    batches: int = 0
    station_messages: int = 0
    ticks: int = 0
    said: list[tuple[int, str]] = field(default_factory=list)  # (vehicle µs, line)
    wall_time_s: float = 0.0
    counters: dict[str, Any] = field(default_factory=dict)


class Rerun:
    def __init__(
        self,
        log: LoadedLog,
        feed: Feed,
        config: AutopilotConfig,
        params: Params,
        progress: Callable[[int], None] | None = None,
    ) -> None:
        """`progress(records)` is called every 4096 records and once at the end."""
        self.log = log
        self.feed = feed
        self.config = config
        self.params = params
        self.progress = progress
        self.clock = SteppedClock()
        self.host = VehicleHost(config, params, clock=self.clock, on_say=self._heard)
        for index in sorted({0, *feed.stations}):
            self.host.add_gcs_link(index)
        self.result = RerunResult(feed, Outputs(), Track(), References())
        self._sysid = int(params["SYSID_THISMAV"])
        self._answer: bytes | None = None  # the re-run's answer to the last frame
        self._answer_usec = 0
        self._hil: HilSource | None = None
        self._sink: HilSink | None = None
        if feed.kind == HIL:
            self._open_hil()
        self._fc = _FcTime()
        self._nav_samples = -1

    def _open_hil(self) -> None:
        # The live process's source and sink, on a link never opened: the answers go nowhere.
        link = UdpLink(parse_url("udpin:127.0.0.1:0"))
        encoder = Encoder(self._sysid, COMPID_AUTOPILOT)
        self._sink = HilSink(link, encoder, lockstep=self.config.links.lockstep, tap=self._tap)
        self._hil = HilSource(link, self._sink, tap=self._tap)
        self.host.runner.sinks.append(self._sink)
        links = self.config.links
        if links.actuators == "dronecan" and links.lockstep:
            self.host.runner.routes.setdefault("rpm", "hil")  # as autopilot/app.py does

    # --- the pass -----------------------------------------------------------------------------

    def run(self) -> RerunResult:
        started = time.perf_counter()
        roles = self.feed.roles.tolist()
        station_link = self.feed.station_link.tolist()
        references = self.result.references
        take = _reference_records(self.log, self.feed).tolist()
        frame: list[bytes] = []
        station: list[object] = []
        station_at = -1
        records = len(roles)
        hil = self.feed.kind == HIL
        for k, (_stamp, raw) in enumerate(self.log.index.reader):
            if k >= records:
                break  # the file grew since it was indexed
            role = roles[k]
            if hil and role == SENSOR:
                frame.append(raw.buf)
                if take[k]:
                    references.take(raw, self.clock.now_usec())
                continue
            if frame:
                self._frame(b"".join(frame))
                frame = []
            if role == STATION:
                if station and station_link[k] != station_at:
                    self._station(station_at, station)
                    station = []
                station.append(decode(raw))
                station_at = station_link[k]
                continue
            if station:
                self._station(station_at, station)
                station = []
            if role == ANSWER:
                self._compare(raw)
            elif role == SENSOR:
                self._fc_packet(raw)
            if take[k]:
                references.take(raw, self.clock.now_usec(), self._fc.offset_usec)
            if self.progress is not None and not k & 4095:
                self.progress(k)
        if frame:
            self._frame(b"".join(frame))
        if station:
            self._station(station_at, station)
        if self.progress is not None:
            self.progress(records)
        result = self.result
        result.ticks = self.host.runner.stats.ticks
        result.wall_time_s = time.perf_counter() - started
        result.counters = {
            "runner_refusals": dict(self.host.runner.stats.refused),
            "estimator": dict(self.host.vehicle.estimator.counters),
            "rejected_samples": dict(self.host.vehicle.rejected),
            "source": {} if self._hil is None else dict(self._hil.counters),
        }
        self.host.close()
        return result

    # --- our simulator's frames ----------------------------------------------------------------

    def _frame(self, datagram: bytes) -> None:
        assert self._hil is not None
        self._answer = None
        self._hil.on_datagram(datagram, self)
        self.result.frames += 1

    def _tap(self, packets: Sequence[bytes]) -> None:
        """What the live process logged; the re-run keeps only its own answer."""
        if len(packets) == 1 and sender_ids(packets[0]) == (self._sysid, COMPID_AUTOPILOT):
            self._answer = packets[0]

    def now_usec(self) -> int:
        return self.host.now_usec()

    def deliver(self, batch: SampleBatch) -> None:
        self.result.batches += 1
        self.host.deliver(batch)

    def after_delivery(self) -> None:
        """The live process's deferred work after a frame: the lines, the telemetry."""
        host = self.host
        if host.due():
            self._drain_events()
        host.outgoing()  # built as live (its schedule is state), sent nowhere
        self._track()

    def _compare(self, raw: RawPacket) -> None:
        outputs = self.result.outputs
        mine = self._answer
        if mine is None:
            outputs.unpaired += 1
            return
        self._answer = None
        logged = HIL_ACTUATOR_CONTROLS.payload.unpack(raw.payload)
        ours = HIL_ACTUATOR_CONTROLS.payload.unpack(_payload(mine))
        if logged[0] != ours[0]:
            outputs.time_mismatches += 1
        outputs.t_usec.append(int(ours[0]))
        outputs.logged.append((logged[2], logged[3], logged[4]))
        outputs.rerun.append((ours[2], ours[3], ours[4]))

    # --- a ground station's packets ------------------------------------------------------------

    def _station(self, index: int, messages: list[object]) -> None:
        host = self.host
        host.receive(index, messages)
        host.gcs.take_notes()
        self.result.station_messages += len(messages)
        if host.changed_by_request():
            self._drain_events()
            host.outgoing(force=True)
        else:
            host.flush_messages()

    def _drain_events(self) -> None:
        owners: list[Any] = [o for o in (self._hil, self._sink) if o is not None]
        for owner in owners:
            for line in owner.take_events():
                self.host.say(SEVERITY_WARNING, line)

    def _heard(self, time_usec: int, _severity: int, text: str) -> None:
        self.result.said.append((time_usec, text))

    # --- a flight controller's telemetry ---------------------------------------------------

    def _fc_packet(self, raw: RawPacket) -> None:
        feed = self.feed
        name = raw.spec.name
        if (raw.sysid, raw.compid) != feed.fc_source:
            return
        if name in ("RAW_IMU", "SCALED_IMU", "SCALED_IMU2", "SCALED_IMU3", "HIGHRES_IMU"):
            if name != feed.imu_message:
                return
        elif name in ("GPS_RAW_INT", "GPS2_RAW") and name != feed.gps_message:
            return
        fc = self._fc
        decoded = fc_decode(raw, fc.high_usec)
        if decoded is None or not decoded.samples:
            return
        samples: list[Sample] = []
        for sample in decoded.samples:
            sample.time_usec = fc.to_vehicle(sample.time_usec)
            samples.append(sample)
        samples.sort(key=lambda s: s.time_usec)
        latest = samples[-1].time_usec
        runner = self.host.runner
        # Ticks due before these samples run first; one at their very time runs after them,
        # as live (where the samples arrive, are fed, and then the clock catches up).
        runner.advance_to(max(latest - 1, self.clock.now_usec()))
        self.deliver(SampleBatch("fc", samples))
        runner.advance_to(latest)
        host = self.host
        if host.due():
            self._drain_events()
        host.outgoing()
        if any(type(s) in (ImuSample, GpsFix, MagSample) for s in samples):
            self._track()

    # --- the estimate, for the comparisons ------------------------------------------------------

    def _track(self) -> None:
        estimator = self.host.vehicle.estimator
        if estimator.origin is None:
            return
        nav = estimator.nav_state()
        track = self.result.track
        if track.origin is None:
            track.origin = estimator.origin
        if track.t_usec and track.t_usec[-1] == nav.time_usec:
            return
        track.append(nav)


def _reference_records(log: LoadedLog, feed: Feed) -> np.ndarray:
    """The records the comparisons take (autopilot/replay/tracks.py): the vehicle's own
    position, heading and GPS (once: not a second link's copy), the truth, and our
    simulator's fixes and truth from its frames."""
    index, origins = log.index, log.origins
    msgids = index.msgids
    not_station = feed.roles != STATION
    vehicle = np.isin(msgids, list(VEHICLE_REFERENCES)) & ~origins.other_links & not_station
    if origins.vehicle is not None:
        vehicle &= index.sources == origins.vehicle
    truth = np.isin(msgids, list(TRUTH_REFERENCES)) & not_station
    simulator = (feed.roles == SENSOR) & np.isin(msgids, list(SIMULATOR_REFERENCES))
    return vehicle | truth | simulator


class _FcTime:
    """A flight controller's time since boot as the re-run's clock: carried across reboots."""

    def __init__(self) -> None:
        self.offset_usec = 0
        self.high_usec: int | None = None  # the latest time seen, on the FC's clock

    def to_vehicle(self, fc_usec: int) -> int:
        high = self.high_usec
        if high is None or fc_usec > high:
            self.high_usec = fc_usec
        elif fc_usec < high - REBOOT_BACK_USEC:
            self.offset_usec += high - fc_usec  # rebooted: time goes on from where it was
            self.high_usec = fc_usec
        return fc_usec + self.offset_usec


def _payload(packet: bytes) -> bytes:
    return packet[_ANSWER_PAYLOAD].ljust(HIL_ACTUATOR_CONTROLS.payload.size, b"\0")


def finite_or_none(value: float | None, digits: int = 6) -> float | None:
    if value is None or not math.isfinite(value):
        return None
    return round(value, digits)
