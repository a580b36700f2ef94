"""`--sensors fc`: a flight controller as the sensor head (a `SampleSource`).

Over the shared `FcConnection` it asks for the streams it needs (the IMU with
its compass at `imu_hz`, the GPS at `gps_hz`, pressure, battery, and RPM/ESC
when asked), decodes each packet from the flight controller with
`drivers.fc.decode`, stamps the samples on the vehicle clock through `FcClock`
(TIMESYNC, else the running offset; a reboot or a jump of the flight
controller's clock is noticed and said) and hands them to the runner, one batch
per chunk read from the link.

One IMU feeds the vehicle: `imu_message` (RAW_IMU on ArduPilot, HIGHRES_IMU on
PX4 when "auto"), and its compass. The others are decoded and counted but not
delivered, so two IMUs never interleave in the estimator. Likewise one GPS
(`gps_message`), and for the battery BATTERY_STATUS 0 once one has been seen,
else SYS_STATUS.

Counters (stable keys): a sample kind delivered (`imu`, `mag`, `gps`,
`heading`, `pressure`, `battery`, `rpm`, `esc`); every decoder issue kind
(`imu_range`, `gps_no_fix`, ...); `time_refused` (the clock refused the stamp),
`untimed_before_sync` (a battery or RPM message before any timed one),
`other_system` (telemetry from a system that is not the flight controller),
`not_selected` (a second IMU or GPS), `stale` (the IMU fell silent).
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Sequence

from pymavlink.dialects.v20 import ardupilotmega as mav

from drivers.fc.clock import FcClock
from drivers.fc.connection import MAV_AUTOPILOT_PX4, FcConnection
from drivers.fc.decode import CONDITIONS, decode
from drivers.mavlink import RawPacket, spec, to_message
from drivers.samples import ImuSample
from drivers.sources import Sample, SampleBatch, SampleSink, SourceReport, measurement

TIMESYNC_ID = spec("TIMESYNC").msgid
SUPERVISE_PERIOD_S = 0.1


class FcSource:
    def __init__(self, connection: FcConnection, name: str = "fc") -> None:
        self.name = name
        self.connection = connection.acquire()
        self.settings = connection.settings
        self.clock = FcClock(name, jump_usec=round(self.settings.jump_s * 1e6))
        self.report = SourceReport()
        self._sink: SampleSink | None = None
        self._closed = False
        self._battery_status_seen = False
        self._last_imu_wall: float | None = None
        # The contract's watchdog time: when the last batch was handed over (creation first).
        self.last_sample_wall = time.monotonic()
        self._stale = False
        self._timesyncs_sent: dict[int, int] = {}  # our ts1 (ns) -> vehicle time sent (us)
        self._imu_message = self.settings.imu_message
        s = self.settings
        for message, hz in (
            (s.gps_message, s.gps_hz),
            ("SCALED_PRESSURE", s.pressure_hz),
            ("SYS_STATUS", s.battery_hz),
            ("RPM", s.rpm_hz),
            ("ESC_TELEMETRY_1_TO_4", s.esc_hz),
        ):
            connection.want(message, hz)
        if self._imu_message != "auto":
            connection.want(self._imu_message, s.imu_hz)

    # --- the SampleSource protocol ------------------------------------------------------

    @property
    def counters(self) -> dict[str, int]:
        return self.report.counters

    def take_events(self) -> list[str]:
        return [
            *self.connection.take_events(),
            *self.clock.take_events(),
            *self.report.take_events(),
        ]

    async def run(self, sink: SampleSink) -> None:
        self._sink = sink
        self.connection.listeners.append(self._on_packets)
        try:
            async with asyncio.TaskGroup() as group:
                group.create_task(self.connection.run())
                group.create_task(self._supervise(sink))
        finally:
            if self._on_packets in self.connection.listeners:
                self.connection.listeners.remove(self._on_packets)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self.connection.release()


    # --- receiving ------------------------------------------------------------------------

    def _on_packets(self, packets: Sequence[RawPacket]) -> None:
        sink = self._sink
        if sink is None:
            return
        samples: list[Sample] = []
        connection = self.connection
        for raw in packets:
            if not connection.is_fc(raw):
                if raw.spec.name in _TELEMETRY:
                    self.report.count("other_system")
                continue
            if raw.spec.msgid == TIMESYNC_ID:
                self._timesync(raw, sink.now_usec())
                continue
            self._decode(raw, sink.now_usec(), samples)
        if samples:
            samples.sort(key=lambda s: s.time_usec)
            self.last_sample_wall = time.monotonic()
            sink.deliver(SampleBatch(self.name, samples))

    def _decode(self, raw: RawPacket, now_usec: int, samples: list[Sample]) -> None:
        name = raw.spec.name
        decoded = decode(raw, self.clock.fc_now(now_usec))
        if decoded is None:
            return
        for issue in decoded.issues:
            if issue.kind in CONDITIONS:
                self.report.count(issue.kind)
                self.report.say_once(issue.kind, f"{self.name}: {issue.text}")
            else:
                self.report.refuse(issue.kind, f"{self.name}: refused: {issue.text}")
        if not decoded.samples:
            if name in _UNTIMED and self.clock.fc_now(now_usec) is None:
                self.report.count("untimed_before_sync")
            return
        if not self._selected(name, decoded.instance):
            self.report.count("not_selected")
            return
        for sample in decoded.samples:
            # Untimed messages were dated by fc_now (the FC's time at receipt): mapped alike.
            mapped = self.clock.map(sample.time_usec, now_usec, name)
            if mapped is None:
                self.report.refuse(
                    "time_refused", f"{self.name}: a {name} stamped {sample.time_usec} us was "
                    "refused: the flight controller's clock jumped")  # fmt: skip
                continue
            sample.time_usec = mapped  # a value we made a moment ago, not yet shared
            kind = measurement(sample)
            self.report.count(kind)
            if isinstance(sample, ImuSample):
                self._imu_arrived()
            samples.append(sample)

    def _selected(self, name: str, instance: int) -> bool:
        """Whether this message is the one that feeds its measurement (see the module doc)."""
        if name in _IMUS:
            if self._imu_message == "auto":
                self._choose_imu()
            return name == self._imu_message
        if name in ("GPS_RAW_INT", "GPS2_RAW"):
            return name == self.settings.gps_message
        if name == "BATTERY_STATUS":
            self._battery_status_seen = True
            return instance == 0
        if name == "SYS_STATUS":
            return not self._battery_status_seen
        if name.startswith("SCALED_PRESSURE"):
            return name == "SCALED_PRESSURE"
        return True

    def _choose_imu(self) -> None:
        if not self.connection.fc_sysid:
            return
        px4 = self.connection.autopilot == MAV_AUTOPILOT_PX4
        self._imu_message = "HIGHRES_IMU" if px4 else "RAW_IMU"
        self.connection.want(self._imu_message, self.settings.imu_hz)

    def _imu_arrived(self) -> None:
        self._last_imu_wall = time.monotonic()
        if self._stale:
            self._stale = False
            self.report.events.append(f"{self.name}: IMU arriving again")

    # --- time -----------------------------------------------------------------------------

    def _timesync(self, raw: RawPacket, now_usec: int) -> None:
        msg = to_message(raw)
        if msg.tc1 == 0:
            # The flight controller asks: answer with our time (ArduPilot estimates its lag).
            self.connection.send(mav.MAVLink_timesync_message(now_usec * 1000, msg.ts1))
            return
        sent = self._timesyncs_sent.pop(msg.ts1, None)
        if sent is not None and msg.tc1 > 0:
            self.clock.on_timesync(msg.tc1 // 1000, sent, now_usec)

    async def _supervise(self, sink: SampleSink) -> None:
        """TIMESYNC requests at `timesync_hz`, and the IMU's staleness."""
        settings = self.settings
        if self._imu_message == "auto" and self.connection.fc_sysid:
            self._choose_imu()
        sync_every = (
            max(1, round(1.0 / (settings.timesync_hz * SUPERVISE_PERIOD_S)))
            if settings.timesync_hz > 0 else 0
        )  # fmt: skip
        turns = 0
        deadline = time.monotonic()
        while not self._closed and not self.connection.closed:
            if self._imu_message == "auto":
                self._choose_imu()
            if sync_every and turns % sync_every == 0 and self.connection.fc_sysid:
                now = sink.now_usec()
                ts1 = now * 1000
                self._timesyncs_sent[ts1] = now
                if len(self._timesyncs_sent) > 16:
                    self._timesyncs_sent.pop(next(iter(self._timesyncs_sent)))
                self.connection.send(mav.MAVLink_timesync_message(0, ts1))
            self._check_stale()
            turns += 1
            deadline += SUPERVISE_PERIOD_S
            await asyncio.sleep(max(0.0, deadline - time.monotonic()))

    def _check_stale(self, now: float | None = None) -> None:
        last = self._last_imu_wall
        if last is None or self._stale:
            return
        silent = (time.monotonic() if now is None else now) - last
        if silent > self.settings.stale_s:
            self._stale = True
            self.report.count("stale")
            self.report.events.append(
                f"{self.name}: no IMU from the flight controller for {silent:.1f} s"
            )


# Counters that are bookkeeping, not refused samples (a summary leaves them out).
BOOKKEEPING = CONDITIONS | {"not_selected", "other_system", "untimed_before_sync", "stale"}

_IMUS = frozenset({"RAW_IMU", "SCALED_IMU", "SCALED_IMU2", "SCALED_IMU3", "HIGHRES_IMU"})
_UNTIMED = frozenset(
    {"RPM", "ESC_TELEMETRY_1_TO_4", "ESC_TELEMETRY_5_TO_8", "SYS_STATUS", "BATTERY_STATUS"}
)
_TELEMETRY = _IMUS | _UNTIMED | {"GPS_RAW_INT", "GPS2_RAW", "SCALED_PRESSURE"}
