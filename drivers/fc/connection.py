"""The companion's one MAVLink connection to its flight controller, shared by source and sink.

A flight controller is one peer on one link (a serial cable, a UDP or TCP
bridge). The sensor source (`FcSource`) and the servo sink (`ServoSink`) both
talk to it; they share this connection so that there is one parser per byte
stream (a packet cut across two reads is kept for the next), one sequence
counter for what we send, one set of stream requests, and one reader.

- Identity. We speak as `settings.sysid`/`compid` (default 255/191: a ground
  station's sysid, which is what ArduPilot's SYSID_MYGCS expects for RC
  overrides, and MAV_COMP_ID_ONBOARD_COMPUTER), and send a heartbeat as an
  onboard controller at 1 Hz, so that a flight controller on a UDP link learns
  our address and its ground-station failsafe sees us. The flight controller is
  the first system whose heartbeat says it is an autopilot (or `fc_sysid`);
  `is_fc(packet)` tells its packets from a radio's or a ground station's.
- Streams. `want(message, hz)` asks for a message at a rate with
  SET_MESSAGE_INTERVAL. Every `request_timeout_s` each wanted message's arrivals
  are counted; one that comes at less than half its rate is asked for again, and
  once the flight controller has refused SET_MESSAGE_INTERVAL (or never
  acknowledged it) also with REQUEST_DATA_STREAM for its stream group, as old
  ArduPilot firmware wants. That also brings the streams back after the flight
  controller rebooted (it forgets them) or the cable came back.
- `run()` reads until `close()`; whoever calls it first is the reader, later
  calls wait for the end. Listeners get each chunk's packets, in order.
- `acquire()`/`release()`: the source and the sink each hold the connection;
  the link closes when the last lets go, so the sink's last safe value always
  leaves before the link closes, whichever closes first.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mav

from drivers.fc.settings import FcSettings
from drivers.links import Link
from drivers.mavlink import Encoder, MAVLinkMessage, Parser, RawPacket, spec, to_message

Listener = Callable[[Sequence[RawPacket]], None]
Tap = Callable[[Sequence[bytes]], None]

HEARTBEAT_ID = spec("HEARTBEAT").msgid
COMMAND_ACK_ID = spec("COMMAND_ACK").msgid
MAV_TYPE_GCS = 6
MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_AUTOPILOT_INVALID = 8
MAV_AUTOPILOT_PX4 = 12
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_RESULT_ACCEPTED = 0
HEARTBEAT_PERIOD_S = 1.0
ASKS_BEFORE_WARNING = 3

# REQUEST_DATA_STREAM groups, as ArduPilot's GCS_MAVLink streams (Rover's GCS_Mavlink.cpp).
STREAM_OF_MESSAGE = {
    "RAW_IMU": mav.MAV_DATA_STREAM_RAW_SENSORS,
    "SCALED_IMU2": mav.MAV_DATA_STREAM_RAW_SENSORS,
    "SCALED_IMU3": mav.MAV_DATA_STREAM_RAW_SENSORS,
    "SCALED_PRESSURE": mav.MAV_DATA_STREAM_RAW_SENSORS,
    "GPS_RAW_INT": mav.MAV_DATA_STREAM_EXTENDED_STATUS,
    "GPS2_RAW": mav.MAV_DATA_STREAM_EXTENDED_STATUS,
    "SYS_STATUS": mav.MAV_DATA_STREAM_EXTENDED_STATUS,
    "SERVO_OUTPUT_RAW": mav.MAV_DATA_STREAM_RC_CHANNELS,
    "RPM": mav.MAV_DATA_STREAM_EXTRA3,
    "BATTERY_STATUS": mav.MAV_DATA_STREAM_EXTRA3,
    "ESC_TELEMETRY_1_TO_4": mav.MAV_DATA_STREAM_EXTRA3,
}


@dataclass
class StreamWant:
    message: str
    msgid: int
    hz: float
    arrived: int = 0  # since the last check
    asks: int = 0  # requests in a row that did not bring it
    said_missing: bool = False


def _came_back(line: str) -> bool:
    """Whether a link's event says its peer is there again (drivers/links' wording)."""
    return line.endswith((": device back", ": connected")) or (
        line.endswith(" connected") and not line.endswith("disconnected")
    )


class FcConnection:
    def __init__(self, link: Link, settings: FcSettings, tap: Tap | None = None) -> None:
        self.link = link
        self.settings = settings
        self.encoder = Encoder(settings.sysid, settings.compid)
        self.parser = Parser(stream=link.stream)
        self.tap = tap  # sees every packet in and out, for the tlog
        self.listeners: list[Listener] = []
        self.events: list[str] = []
        self.fc_sysid = settings.fc_sysid  # 0 until the flight controller's heartbeat
        self.fc_compid = 1
        self.autopilot = MAV_AUTOPILOT_INVALID
        self.last_heartbeat: MAVLinkMessage | None = None
        self.heartbeats = 0
        self.wants: dict[str, StreamWant] = {}
        self.legacy_streams = False  # the FC refused SET_MESSAGE_INTERVAL (or never acked it)
        self._interval_acks = 0
        self._interval_asks = 0
        self._first_ask_at: float | None = None
        self._users = 0
        self._closed = asyncio.Event()
        self._reading = False
        self._bad_seen: dict[str, int] = {}

    # --- lifecycle --------------------------------------------------------------------------

    def acquire(self) -> FcConnection:
        self._users += 1
        return self

    def release(self) -> None:
        self._users -= 1
        if self._users <= 0:
            self.close()

    def close(self) -> None:
        if not self.link.closed:
            self.link.close()
        self._closed.set()

    @property
    def closed(self) -> bool:
        return self.link.closed

    async def run(self) -> None:
        """Read, heartbeat and keep the streams asked for, until closed (see the module doc)."""
        if self._reading:
            await self._closed.wait()
            return
        self._reading = True
        try:
            async with asyncio.TaskGroup() as group:
                reader = group.create_task(self._read())
                keeper = group.create_task(self._keep())
                await self._closed.wait()
                reader.cancel()
                keeper.cancel()
        finally:
            self._closed.set()

    async def _read(self) -> None:
        link = self.link
        while not link.closed:
            chunk = await link.recv(0.1)  # also how soon a lost device is said
            self._take_link_events()
            if chunk is None:
                continue
            packets = self.parser.feed_raw(chunk)
            self._note_bad()
            if not packets:
                continue
            if self.tap is not None:
                self.tap([raw.buf for raw in packets])
            for raw in packets:
                self._observe(raw)
            for listener in tuple(self.listeners):
                listener(packets)

    async def _keep(self) -> None:
        """Heartbeats at 1 Hz; the stream check every `request_timeout_s`."""
        check_every = max(1, round(self.settings.request_timeout_s / HEARTBEAT_PERIOD_S))
        beats = 0
        deadline = time.monotonic()
        while not self.link.closed:
            self.send(mav.MAVLink_heartbeat_message(
                MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE, 3))
            if beats % check_every == 0:
                self.check_streams()
            beats += 1
            deadline += HEARTBEAT_PERIOD_S
            await asyncio.sleep(max(0.0, deadline - time.monotonic()))

    # --- sending ----------------------------------------------------------------------------

    def send(self, msg: MAVLinkMessage) -> bool:
        """Encode and send; False when the link is down, full or closed (never raises)."""
        if self.link.closed:
            return False
        data = self.encoder.encode(msg)
        if self.tap is not None:
            self.tap([data])
        return self.link.send(data)

    @property
    def target(self) -> tuple[int, int]:
        """(sysid, compid) to address the flight controller (0, 0 before its heartbeat)."""
        return (self.fc_sysid, self.fc_compid) if self.fc_sysid else (0, 0)

    def command_long(self, command: int, *params: float) -> bool:
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        return self.send(mav.MAVLink_command_long_message(*self.target, command, 0, *p))

    # --- streams ------------------------------------------------------------------------------

    def want(self, message: str, hz: float) -> None:
        """Ask for `message` at `hz` (0: do not ask); the faster of two wants wins."""
        if hz <= 0.0:
            return
        current = self.wants.get(message)
        if current is None or hz > current.hz:
            self.wants[message] = StreamWant(message, spec(message).msgid, hz)
            if self.fc_sysid:
                self._ask(self.wants[message])

    def check_streams(self) -> None:
        """Re-ask for every wanted message that arrives at less than half its rate."""
        if not self.fc_sysid:
            return  # nobody to ask yet: the flight controller's heartbeat names it
        window = self.settings.request_timeout_s
        first_ask = self._first_ask_at
        unacked = first_ask is not None and time.monotonic() - first_ask >= window
        if unacked and not self._interval_acks and not self.legacy_streams:
            self.legacy_streams = True
            self._say("SET_MESSAGE_INTERVAL not acknowledged: asking with REQUEST_DATA_STREAM too")
        for want in self.wants.values():
            if want.arrived >= 0.5 * want.hz * window:
                if want.said_missing:
                    want.said_missing = False
                    self._say(f"{want.message} arriving again")
                want.asks = 0
            else:
                want.asks += 1
                if want.asks >= ASKS_BEFORE_WARNING and not want.said_missing:
                    want.said_missing = True
                    self._say(
                        f"{want.message} not arriving at {want.hz:g} Hz after {want.asks} requests "
                        f"({want.arrived} in {window:g} s): check the flight controller's stream "
                        "rates (SRn_*, MAVn_OPTIONS) and the link's baud rate"
                    )
                self._ask(want)
            want.arrived = 0

    def _ask(self, want: StreamWant) -> None:
        self._interval_asks += 1
        if self._first_ask_at is None:
            self._first_ask_at = time.monotonic()
        self.command_long(MAV_CMD_SET_MESSAGE_INTERVAL, want.msgid, round(1e6 / want.hz))
        if self.legacy_streams and want.message in STREAM_OF_MESSAGE:
            self.send(mav.MAVLink_request_data_stream_message(
                *self.target, STREAM_OF_MESSAGE[want.message], max(1, round(want.hz)), 1))

    # --- receiving ----------------------------------------------------------------------------

    def is_fc(self, raw: RawPacket) -> bool:
        return raw.sysid == self.fc_sysid and raw.compid == self.fc_compid

    def _observe(self, raw: RawPacket) -> None:
        msgid = raw.spec.msgid
        if msgid == HEARTBEAT_ID:
            self._heartbeat(raw)
        if not self.is_fc(raw):
            return
        if msgid == COMMAND_ACK_ID:
            ack = to_message(raw)
            if ack.command == MAV_CMD_SET_MESSAGE_INTERVAL:
                self._interval_acks += 1
                if ack.result != MAV_RESULT_ACCEPTED and not self.legacy_streams:
                    self.legacy_streams = True
                    self._say("SET_MESSAGE_INTERVAL refused: asking with REQUEST_DATA_STREAM")
        want = self.wants.get(raw.spec.name)
        if want is not None:
            want.arrived += 1

    def _heartbeat(self, raw: RawPacket) -> None:
        beat = to_message(raw)
        if beat.type == MAV_TYPE_GCS or beat.autopilot == MAV_AUTOPILOT_INVALID:
            return  # a ground station, a radio, a companion: not the flight controller
        if not self.fc_sysid:
            self.fc_sysid, self.fc_compid = raw.sysid, raw.compid
            name = "PX4" if beat.autopilot == MAV_AUTOPILOT_PX4 else (
                "ArduPilot" if beat.autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA
                else f"autopilot {beat.autopilot}")  # fmt: skip
            self._say(f"flight controller found: {name}, system {raw.sysid} component "
                      f"{raw.compid}, MAV_TYPE {beat.type}")  # fmt: skip
            for want in self.wants.values():
                self._ask(want)
        elif raw.sysid != self.fc_sysid or raw.compid != self.fc_compid:
            return
        self.autopilot = beat.autopilot
        self.last_heartbeat = beat
        self.heartbeats += 1

    def _take_link_events(self) -> None:
        for line in self.link.take_events():
            self.events.append(line)
            if _came_back(line):
                # A cable back, maybe a rebooted flight controller: ask for everything again.
                for want in self.wants.values():
                    want.asks = 0
                self.check_streams()

    def _note_bad(self) -> None:
        stats = self.parser.stats
        for kind, count in stats.bad.items():
            if kind not in self._bad_seen:
                self._say(f"dropped bytes: {stats.last_reason[kind]}")
            self._bad_seen[kind] = count

    def _say(self, line: str) -> None:
        self.events.append(f"fc {self.link.url}: {line}")

    def take_events(self) -> list[str]:
        events, self.events = self.events, []
        return events
