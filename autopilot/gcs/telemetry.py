"""Which telemetry message is due when, per link: rates, SET_MESSAGE_INTERVAL, data streams.

`StreamSchedule.due(now)` is pure bookkeeping on the injected time: each message
has an interval and a next deadline that advances by whole intervals (no drift);
a link that fell far behind skips the missed sends rather than bursting them.
`Telemetry` pairs the per-link schedules with the builders of `messages.py`,
building each message at most once per tick and keeping `time_boot_ms` from
ever going backwards.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

from pymavlink.dialects.v20 import ardupilotmega as mav

from autopilot.gcs.messages import BUILDERS, MULTI_BUILDERS
from autopilot.gcs.vehicle_api import VehicleSnapshot

# Every default rate divides the fastest, so the messages due fall on the same ticks:
# a tick's snapshot of the vehicle costs more than the messages built from it.
DEFAULT_RATES_HZ: dict[int, float] = {
    mav.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    mav.MAVLINK_MSG_ID_SYS_STATUS: 2.0,
    mav.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    mav.MAVLINK_MSG_ID_GPS_RAW_INT: 2.0,
    mav.MAVLINK_MSG_ID_ATTITUDE: 10.0,
    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
    mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 1.0,
    mav.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    mav.MAVLINK_MSG_ID_VFR_HUD: 5.0,
    mav.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
    mav.MAVLINK_MSG_ID_HOME_POSITION: 1.0,
    mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT: 1.0,
    mav.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT: 2.0,
    mav.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT: 2.0,
    mav.MAVLINK_MSG_ID_PID_TUNING: 10.0,  # only while GCS_PID_MASK selects a loop
    mav.MAVLINK_MSG_ID_ESC_TELEMETRY_1_TO_4: 1.0,  # only once an ESC has reported
}

# REQUEST_DATA_STREAM groups, as ArduPilot Rover assigns our messages to them.
DATA_STREAMS: dict[int, tuple[int, ...]] = {
    mav.MAV_DATA_STREAM_EXTENDED_STATUS: (
        mav.MAVLINK_MSG_ID_SYS_STATUS,
        mav.MAVLINK_MSG_ID_GPS_RAW_INT,
        mav.MAVLINK_MSG_ID_MISSION_CURRENT,
        mav.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT,
        mav.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT,
    ),
    mav.MAV_DATA_STREAM_RC_CHANNELS: (mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,),
    mav.MAV_DATA_STREAM_POSITION: (mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,),
    mav.MAV_DATA_STREAM_EXTRA1: (mav.MAVLINK_MSG_ID_ATTITUDE, mav.MAVLINK_MSG_ID_PID_TUNING),
    mav.MAV_DATA_STREAM_EXTRA2: (mav.MAVLINK_MSG_ID_VFR_HUD,),
    mav.MAV_DATA_STREAM_EXTRA3: (
        mav.MAVLINK_MSG_ID_SYSTEM_TIME,
        mav.MAVLINK_MSG_ID_BATTERY_STATUS,
        mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT,
        mav.MAVLINK_MSG_ID_ESC_TELEMETRY_1_TO_4,
    ),
}


# Deadlines are sums of float intervals; without this slack a message whose interval
# equals the tick period would now and then slip to the next tick on rounding alone.
_SLACK_S = 1e-6


class StreamSchedule:
    """The telemetry timetable of one link. Intervals in seconds; None = disabled.

    `fastest_s` is the shortest interval that is delivered: the period at which
    the shell ticks the server. A faster rate asked for is kept at that, and the
    setters return what is kept, so an acknowledgement says what is delivered.
    """

    def __init__(self, start: float, fastest_s: float = 0.0) -> None:
        self._fastest_s = fastest_s
        self._interval: dict[int, float | None] = {
            msg_id: 1.0 / hz for msg_id, hz in DEFAULT_RATES_HZ.items()
        }
        self._next: dict[int, float] = dict.fromkeys(self._interval, start)
        # The shell asks for next_due after every simulator frame; the timetable changes
        # only when a message is sent or a rate is set, so the answer is kept until then.
        self._next_due: float | None = None

    def streams(self, msg_id: int) -> bool:
        return msg_id in self._interval

    def interval_s(self, msg_id: int) -> float | None:
        return self._interval[msg_id]

    @property
    def fastest_s(self) -> float:
        return self._fastest_s

    def set_interval_us(self, msg_id: int, interval_us: float, now: float) -> float | None:
        """SET_MESSAGE_INTERVAL semantics: -1 disables, 0 restores the default.

        Returns the interval kept, in seconds (None: disabled); the caller checked
        that the message is streamed and that the interval is -1, 0 or positive.
        """
        if msg_id not in self._interval or not (interval_us in (-1, 0) or interval_us > 0):
            raise ValueError(f"message {msg_id}, interval {interval_us} us: not checked")
        self._next_due = None
        if interval_us == -1:
            self._interval[msg_id] = None
        elif interval_us == 0:
            self._set(msg_id, 1.0 / DEFAULT_RATES_HZ[msg_id], now)
        else:
            self._set(msg_id, interval_us * 1e-6, now)
        return self._interval[msg_id]

    def set_stream_rate(self, stream_id: int, rate_hz: int, start: bool, now: float) -> str | None:
        """REQUEST_DATA_STREAM: start at a rate, or stop; a start at rate 0 changes nothing."""
        if stream_id == mav.MAV_DATA_STREAM_ALL:
            msg_ids: Iterable[int] = [m for group in DATA_STREAMS.values() for m in group]
        elif stream_id in DATA_STREAMS:
            msg_ids = DATA_STREAMS[stream_id]
        else:
            return f"data stream {stream_id} has no messages here"
        if start and rate_hz <= 0:
            return None
        self._next_due = None
        for msg_id in msg_ids:
            if start:
                self._set(msg_id, 1.0 / rate_hz, now)
            else:
                self._interval[msg_id] = None
        return None

    def send_now(self, msg_id: int, now: float) -> None:
        """Make a message due at `now` (heartbeat after a mode change); its rate resumes here."""
        self._next[msg_id] = now
        self._next_due = None

    def next_due(self) -> float:
        """When the next enabled message falls due (inf when none is enabled)."""
        if self._next_due is None:
            times = [t for msg_id, t in self._next.items() if self._interval[msg_id] is not None]
            self._next_due = min(times, default=math.inf) - _SLACK_S
        return self._next_due

    def due(self, now: float) -> list[int]:
        """The ids of the messages due at `now`, each at most once, advancing their deadlines."""
        ready = []
        self._next_due = None
        for msg_id, interval in self._interval.items():
            if interval is None or now + _SLACK_S < self._next[msg_id]:
                continue
            ready.append(msg_id)
            next_due = self._next[msg_id] + interval
            self._next[msg_id] = next_due if next_due + _SLACK_S > now else now + interval
        return ready

    def _set(self, msg_id: int, interval: float, now: float) -> None:
        self._next_due = None
        interval = max(interval, self._fastest_s)
        was = self._interval[msg_id]
        self._interval[msg_id] = interval
        if was is None or self._next[msg_id] > now + interval:
            self._next[msg_id] = now


class Telemetry:
    """Per-link schedules plus message building with a monotonic time_boot_ms."""

    def __init__(self, fastest_s: float = 0.0) -> None:
        self._schedules: dict[int, StreamSchedule] = {}
        self._boot_ms = 0
        self._fastest_s = fastest_s

    def add_link(self, link: int, now: float) -> None:
        if link not in self._schedules:
            self._schedules[link] = StreamSchedule(now, self._fastest_s)

    @property
    def links(self) -> list[int]:
        return list(self._schedules)

    def schedule(self, link: int) -> StreamSchedule:
        return self._schedules[link]

    def boot_ms(self, snapshot: VehicleSnapshot) -> int:
        self._boot_ms = max(self._boot_ms, snapshot.time_boot_ms)
        return self._boot_ms

    def build(self, msg_id: int, snapshot: VehicleSnapshot) -> mav.MAVLink_message | None:
        """One streamed message now, or None when it has nothing true to say (home unset);
        of a message sent once per loop (PID_TUNING), the first."""
        built = self.build_all(msg_id, snapshot)
        return built[0] if built else None

    def build_all(self, msg_id: int, snapshot: VehicleSnapshot) -> list[mav.MAVLink_message]:
        """Every instance of a streamed message due now (none when it has nothing to say)."""
        boot_ms = self.boot_ms(snapshot)
        multi = MULTI_BUILDERS.get(msg_id)
        if multi is not None:
            return multi(snapshot, boot_ms)
        builder = BUILDERS.get(msg_id)
        message = None if builder is None else builder(snapshot, boot_ms)
        return [] if message is None else [message]

    def next_due(self) -> float:
        """When the next message of any link falls due (asked after every simulator frame)."""
        dues = [schedule.next_due() for schedule in self._schedules.values()]
        return min(dues) if dues else math.inf

    def due(self, now: float, snapshot: VehicleSnapshot) -> dict[int, list[mav.MAVLink_message]]:
        built: dict[int, list[mav.MAVLink_message]] = {}
        out: dict[int, list[mav.MAVLink_message]] = {}
        for link, schedule in self._schedules.items():
            messages = []
            for msg_id in schedule.due(now):
                if msg_id not in built:
                    built[msg_id] = self.build_all(msg_id, snapshot)
                messages.extend(built[msg_id])
            out[link] = messages
        return out
