"""A ground station for one vehicle over one link: what the live tune flies the boat with.

It heartbeats once a wall second as a ground station (MAV_TYPE_GCS) with the
system id it is given, which should be the vehicle's SYSID_MYGCS: only that
one's heartbeats keep the vehicle's ground-station failsafe quiet, and with
SYSID_ENFORCE only its commands are taken (autopilot/gcs/server.py, as
ArduPilot). It reads the link, keeps what it learns of the vehicle (the first
autopilot heartbeat on the link names it: mode, armed, its clock from
time_boot_ms) and writes every packet in and out to the session's tlog. With
the boat's signing key (`--signing-key`) it signs what it sends and checks the
signatures of what it hears.

Everything from the link is hostile: each message it uses is checked in
`_take`, one place per message (a name that does not decode, a NaN parameter
value, a mode number out of range are dropped and counted in `dropped`). Every
wait has a deadline; a request that is not answered is sent again a bounded
number of times, then the caller hears `StationError` with one line.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mav

from autopilot.tlog import LinkLog
from drivers.errors import JetpilotError
from drivers.links import Link
from drivers.mavlink import Encoder, MAVLinkMessage, Parser, Signing, real32_decimal, to_message

GCS_COMPID = mav.MAV_COMP_ID_MISSIONPLANNER  # 190, as MAVProxy and the scenario runner
AUTOPILOT_COMPID = 1
HEARTBEAT_PERIOD_S = 1.0
REPLY_TIMEOUT_S = 1.0  # per try, wall seconds
REASON_WAIT_S = 0.3  # for the STATUSTEXT that explains a refusal
TRIES = 3
PARAM_ID_LEN = 16


class StationError(JetpilotError):
    """The vehicle did not answer, or refused: one line for the user."""


@dataclass
class VehicleState:
    """What the vehicle's own messages said last; None until it said it."""

    sysid: int | None = None
    mode: int | None = None
    armed: bool = False
    heard_wall_s: float | None = None  # monotonic time of its last HEARTBEAT
    time_usec: int = 0  # its clock, from time_boot_ms, never going back
    yaw_rad: float | None = None
    position: bool = False  # GLOBAL_POSITION_INT with a position
    prearm_ok: bool = False  # SYS_STATUS's PREARM_CHECK bit


Listener = Callable[[MAVLinkMessage], None]


class Station:
    def __init__(
        self,
        link: Link,
        sysid: int,
        log: LinkLog | None = None,
        note: Callable[[str], None] = lambda line: None,
        signing: Signing | None = None,
    ) -> None:
        self.link = link
        self.encoder = Encoder(sysid, GCS_COMPID)
        # With the boat's key every packet is signed (its timestamp follows the wall clock,
        # so the vehicle, which takes a new stream up to a minute behind its own, takes it);
        # the vehicle's signed packets are checked, its unsigned ones taken (it signs only on
        # the links it requires signing on, as ArduPilot).
        self.signing = signing
        self.encoder.sign_with(signing)
        self.parsers: dict[object, Parser] = {}  # one per peer: a stream's tail is its own
        self.log = log
        self.note = note  # a line for the user, once per kind of bad input
        self.vehicle = VehicleState()
        self.dropped: dict[str, int] = {}  # messages refused by `_take`, by reason
        self.other_vehicles: set[int] = set()
        self.texts_heard = 0  # STATUSTEXTs of the vehicle so far
        self.last_text = ""
        self.beating = True  # cleared to let the vehicle's ground-station failsafe act
        self._listeners: list[Listener] = []
        self._waiters: set[asyncio.Event] = set()  # of `wait_until`, set on every message

    # --- the tasks --------------------------------------------------------------------------

    async def read_forever(self) -> None:
        while not self.link.closed:
            got = await self.link.recv_from(0.5)
            if got is None:
                continue
            data, peer = got
            parser = self.parsers.get(peer)
            if parser is None:
                parser = self.parsers[peer] = Parser(stream=self.link.stream, signing=self.signing)
            for raw in parser.feed_raw(data):
                if self.log is not None:
                    self.log.write(raw.buf)
                self._take(to_message(raw))

    async def heartbeat_forever(self) -> None:
        beat = mav.MAVLink_heartbeat_message(
            mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE, 3
        )
        next_beat = time.monotonic()
        while not self.link.closed:
            if self.beating:
                self.send(beat)
            next_beat += HEARTBEAT_PERIOD_S
            await asyncio.sleep(max(0.0, next_beat - time.monotonic()))

    # --- sending and waiting ----------------------------------------------------------------

    def send(self, msg: MAVLinkMessage) -> None:
        if self.signing is not None:
            self.signing.advance_to_unix(time.time())
        packet = self.encoder.encode(msg)
        if self.log is not None:
            self.log.write(packet)
        self.link.send(packet)

    @property
    def target(self) -> int:
        if self.vehicle.sysid is None:
            raise StationError("no vehicle heard on the link yet")
        return self.vehicle.sysid

    def wake(self) -> None:
        """Let every `wait_until` look at its condition again now (an abort)."""
        for heard in self._waiters:
            heard.set()

    def listen(self, listener: Listener) -> Callable[[], None]:
        """Call `listener` with every message of the vehicle; returns the way to stop."""
        self._listeners.append(listener)
        return lambda: self._listeners.remove(listener)

    async def wait_for(
        self, predicate: Callable[[MAVLinkMessage], bool], timeout_s: float
    ) -> MAVLinkMessage | None:
        """The first message of the vehicle from now on that satisfies `predicate`."""
        loop = asyncio.get_running_loop()
        found: asyncio.Future[MAVLinkMessage] = loop.create_future()

        def check(msg: MAVLinkMessage) -> None:
            if not found.done() and predicate(msg):
                found.set_result(msg)

        stop = self.listen(check)
        try:
            return await asyncio.wait_for(found, timeout_s)
        except TimeoutError:
            return None
        finally:
            stop()

    async def wait_until(self, condition: Callable[[], bool], timeout_s: float) -> bool:
        """Until `condition()` holds, looked at after every message of the vehicle."""
        deadline = time.monotonic() + timeout_s
        heard = asyncio.Event()
        self._waiters.add(heard)
        try:
            while True:
                heard.clear()  # before the look, so that a wake in between is not lost
                if condition():
                    return True
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(heard.wait(), left)
        finally:
            self._waiters.discard(heard)

    async def command(self, command: int, *params: float, what: str) -> None:
        """COMMAND_LONG until its COMMAND_ACK; StationError unless ACCEPTED."""
        values = (list(params) + [0.0] * 7)[:7]
        said = self.texts_heard
        for confirmation in range(TRIES):
            self.send(
                mav.MAVLink_command_long_message(
                    self.target, AUTOPILOT_COMPID, command, confirmation, *values
                )
            )
            ack = await self.wait_for(lambda m: self._our_ack(m, command), REPLY_TIMEOUT_S)
            if ack is None:
                continue
            if ack.result == mav.MAV_RESULT_ACCEPTED:
                return
            reason = await self._reason_since(said) or _result_name(ack.result)
            raise StationError(f"{what} refused: {reason}")
        raise StationError(f"{what}: no COMMAND_ACK in {TRIES} tries of {REPLY_TIMEOUT_S:g} s")

    def _our_ack(self, msg: MAVLinkMessage, command: int) -> bool:
        """A COMMAND_ACK of `command` for us (target 0: a vehicle that does not say whom)."""
        return (
            msg.get_type() == "COMMAND_ACK"
            and msg.command == command
            and msg.target_system in (0, self.encoder.sysid)
        )

    async def _reason_since(self, said: int) -> str | None:
        """The vehicle's newest STATUSTEXT since `texts_heard` was `said`: a refusal's reason
        (autopilot/gcs says it right after the answer; waited for a moment if not yet)."""
        if self.texts_heard == said:
            await self.wait_for(lambda m: m.get_type() == "STATUSTEXT", REASON_WAIT_S)
        return self.last_text if self.texts_heard > said else None

    async def read_param(self, name: str) -> float:
        request = mav.MAVLink_param_request_read_message(
            self.target, AUTOPILOT_COMPID, name.encode(), -1
        )
        for _ in range(TRIES):
            self.send(request)
            value = await self.wait_for(lambda m: _param_of(m) == name, REPLY_TIMEOUT_S)
            if value is not None:
                return real32_decimal(float(value.param_value))
        raise StationError(f"{name}: no PARAM_VALUE in {TRIES} tries of {REPLY_TIMEOUT_S:g} s")

    async def set_param(self, name: str, value: float) -> None:
        """PARAM_SET, verified by its PARAM_VALUE echo (the value the vehicle stored)."""
        request = mav.MAVLink_param_set_message(
            self.target, AUTOPILOT_COMPID, name.encode(), value, mav.MAV_PARAM_TYPE_REAL32
        )
        said = self.texts_heard
        for _ in range(TRIES):
            self.send(request)
            echo = await self.wait_for(lambda m: _param_of(m) == name, REPLY_TIMEOUT_S)
            if echo is None:
                continue
            if not _same_real32(echo.param_value, value):
                reason = await self._reason_since(said) or "the vehicle kept another value"
                raise StationError(
                    f"{name}={value:g} not stored (the vehicle has {echo.param_value:g}): {reason}"
                )
            return
        raise StationError(f"{name}={value:g}: no PARAM_VALUE echo in {TRIES} tries")

    def set_interval(self, msg_id: int, interval_us: float) -> None:
        """SET_MESSAGE_INTERVAL, unacknowledged (-1 stops, 0 restores the default)."""
        self.send(
            mav.MAVLink_command_long_message(
                self.target, AUTOPILOT_COMPID, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                msg_id, interval_us, 0, 0, 0, 0, 0,
            )
        )  # fmt: skip

    # --- what the vehicle says, checked -------------------------------------------------------

    def _drop(self, reason: str) -> None:
        if reason not in self.dropped:
            self.note(f"from the vehicle: {reason}: dropped (and counted from now on)")
        self.dropped[reason] = self.dropped.get(reason, 0) + 1

    @property
    def damaged(self) -> int:
        """Packets the parsers dropped (bad CRC, truncated, unknown...)."""
        return sum(p.stats.bad_total for p in self.parsers.values())

    def _take(self, msg: MAVLinkMessage) -> None:
        src = msg.get_srcSystem()
        kind = msg.get_type()
        v = self.vehicle
        if kind == "HEARTBEAT":
            if msg.type == mav.MAV_TYPE_GCS or msg.autopilot == mav.MAV_AUTOPILOT_INVALID:
                return  # another ground station, or a component that is no autopilot
            if msg.get_srcComponent() != AUTOPILOT_COMPID:
                return
            if v.sysid is None:
                v.sysid = src
            elif src != v.sysid:
                if src not in self.other_vehicles:
                    self.note(f"another vehicle on the link, system {src}: ignored")
                self.other_vehicles.add(src)
                return
            if not msg.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                self._drop("heartbeat without a custom mode")
                return
            v.mode = int(msg.custom_mode)
            v.armed = bool(msg.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
            v.heard_wall_s = time.monotonic()
        elif src != v.sysid:
            return
        boot_ms = getattr(msg, "time_boot_ms", None)
        if boot_ms is not None:
            v.time_usec = max(v.time_usec, int(boot_ms) * 1000)
        if kind == "STATUSTEXT":
            text = _text(msg.text)
            if text:
                self.texts_heard += 1
                self.last_text = text
        elif kind == "PARAM_VALUE":
            if _param_of(msg) is None or not math.isfinite(msg.param_value):
                self._drop("PARAM_VALUE with a bad name or value")
                return
        elif kind == "ATTITUDE":
            if not math.isfinite(msg.yaw):
                self._drop("ATTITUDE with a non-finite yaw")
                return
            v.yaw_rad = float(msg.yaw)
        elif kind == "GLOBAL_POSITION_INT":
            v.position = msg.lat != 0 or msg.lon != 0
        elif kind == "SYS_STATUS":
            v.prearm_ok = bool(msg.onboard_control_sensors_health & mav.MAV_SYS_STATUS_PREARM_CHECK)
        for listener in list(self._listeners):
            listener(msg)
        self.wake()


def _text(value: object) -> str:
    """A STATUSTEXT's text as a line (pymavlink gives str, or bytes it could not decode)."""
    if isinstance(value, bytes):
        value = value.decode("utf-8", "replace")
    return str(value).split("\x00", 1)[0].strip()


def _param_of(msg: MAVLinkMessage) -> str | None:
    """The name a PARAM_VALUE carries, None for anything else or a name that is no name."""
    if msg.get_type() != "PARAM_VALUE":
        return None
    name = _text(msg.param_id)
    if not name or len(name) > PARAM_ID_LEN or not name.isprintable():
        return None
    return name


def _same_real32(a: float, b: float) -> bool:
    """Whether two values are one float32 (a PARAM_VALUE carries a float32)."""
    return math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-9)


def _result_name(result: int) -> str:
    entry = mav.enums["MAV_RESULT"].get(result)
    return entry.name if entry is not None else f"result {result}"
