"""`GcsServer`: the vehicle's side of MAVLink for any number of ground-station links.

Pure: it takes decoded pymavlink messages and the time (`now`, monotonic
seconds) and returns pymavlink messages; the caller packs them with the codec
(sysid SYSID_THISMAV, compid 1) and sends them. Replies go to the link a request
came in on; telemetry, heartbeats, STATUSTEXT from `say`, parameter changes and
MISSION_ITEM_REACHED go to every link. Incoming messages need their header
(`get_srcSystem()`), which every parsed message has.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, TypeAlias

from pymavlink.dialects.v20 import ardupilotmega as mav

from autopilot.gcs import ftp
from autopilot.gcs.commands import Command, CommandHandler
from autopilot.gcs.identity import heartbeat
from autopilot.gcs.mission_protocol import MissionProtocol
from autopilot.gcs.params_protocol import ParamsProtocol
from autopilot.gcs.telemetry import Telemetry
from autopilot.gcs.vehicle_api import VehicleApi, VehicleSnapshot
from autopilot.gcs.wire import COMPID, Reply, addressed_to_us, sender, statustext
from autopilot.mission_items import MissionItem
from autopilot.params import Params

Message: TypeAlias = mav.MAVLink_message
# Incoming messages are dispatched by id, so each handler knows the concrete class.
Incoming: TypeAlias = Any
_GUIDED_ITEM = 2  # MISSION_ITEM current=2: a guided target, not part of an upload


class GcsServer:
    def __init__(
        self,
        vehicle: VehicleApi,
        params: Params,
        *,
        sysid: int | None = None,
        mission_timeout_s: float = 1.0,
        mission_retries: int = 5,
    ) -> None:
        self.sysid = int(params["SYSID_THISMAV"]) if sysid is None else sysid
        self._vehicle = vehicle
        self._telemetry = Telemetry()
        self._params = ParamsProtocol(params)
        self._mission = MissionProtocol(vehicle.set_mission, mission_timeout_s, mission_retries)
        self._commands = CommandHandler(vehicle, self._telemetry, self.sysid)
        self._peers: dict[int, set[tuple[int, int]]] = {}
        self._gcs_heartbeat: dict[int, float] = {}
        self._broadcast: list[Message] = []
        self._changed_params: list[tuple[str, int | None]] = []
        self._handling_link: int | None = None
        self._chunk_id = 0
        self._state: tuple[int, bool, int] | None = None
        self._mission_seq: int | None = None
        params.observe(self._on_param_change)
        self._dispatch: dict[int, Callable[[int, Incoming, float], Reply]] = {
            mav.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: self._param_list,
            mav.MAVLINK_MSG_ID_PARAM_REQUEST_READ: lambda _l, m, _n: self._params.request_read(m),
            mav.MAVLINK_MSG_ID_PARAM_SET: lambda _l, m, _n: self._params.set(m),
            mav.MAVLINK_MSG_ID_MISSION_COUNT: self._mission.on_count,
            mav.MAVLINK_MSG_ID_MISSION_ITEM_INT: self._mission_item,
            mav.MAVLINK_MSG_ID_MISSION_ITEM: self._mission_item,
            mav.MAVLINK_MSG_ID_MISSION_REQUEST_LIST: self._mission_request_list,
            mav.MAVLINK_MSG_ID_MISSION_REQUEST_INT: self._mission_request,
            mav.MAVLINK_MSG_ID_MISSION_REQUEST: self._mission_request,
            mav.MAVLINK_MSG_ID_MISSION_ACK: lambda link, m, _n: self._mission.on_gcs_ack(link, m),
            mav.MAVLINK_MSG_ID_MISSION_CLEAR_ALL: lambda _l, m, _n: self._mission.on_clear_all(m),
            mav.MAVLINK_MSG_ID_MISSION_SET_CURRENT: self._mission_set_current,
            mav.MAVLINK_MSG_ID_COMMAND_LONG: self._command_long,
            mav.MAVLINK_MSG_ID_COMMAND_INT: self._command_int,
            mav.MAVLINK_MSG_ID_SET_MODE: lambda _l, m, _n: self._commands.on_set_mode(m),
            mav.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT: (
                lambda _l, m, _n: self._commands.on_set_position_target(m)
            ),
            mav.MAVLINK_MSG_ID_MANUAL_CONTROL: self._manual_control,
            mav.MAVLINK_MSG_ID_TIMESYNC: self._timesync,
            mav.MAVLINK_MSG_ID_REQUEST_DATA_STREAM: self._request_data_stream,
            mav.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL: self._ftp,
        }

    # Links and peers.

    def add_link(self, link: int, now: float) -> None:
        """Start telemetry on a link (an outbound link streams before anyone speaks)."""
        self._telemetry.add_link(link, now)
        self._peers.setdefault(link, set())

    @property
    def links(self) -> list[int]:
        return self._telemetry.links

    def seconds_since_gcs_heartbeat(self, now: float) -> float | None:
        """Since the newest ground-station HEARTBEAT on any link; None if none was ever heard."""
        if not self._gcs_heartbeat:
            return None
        return now - max(self._gcs_heartbeat.values())

    def last_gcs_heartbeat(self, link: int) -> float | None:
        return self._gcs_heartbeat.get(link)

    @property
    def mission(self) -> list[MissionItem]:
        return self._mission.items

    # Input.

    def on_message(self, link: int, msg: Incoming, now: float) -> list[Message]:
        """Handle one message from `link`; return the replies for that same link."""
        self.add_link(link, now)
        src = sender(msg)
        if src == (self.sysid, COMPID):
            return []  # our own packet echoed back, e.g. by a broadcast UDP link
        out: list[Message] = []
        peers = self._peers[link]
        if src not in peers:
            peers.add(src)
            snapshot = self._vehicle.snapshot()
            out.append(heartbeat(snapshot.custom_mode, snapshot.armed, snapshot.system_status))
        msg_id = msg.get_msgId()
        if msg_id == mav.MAVLINK_MSG_ID_HEARTBEAT:
            if msg.type == mav.MAV_TYPE_GCS:
                self._gcs_heartbeat[link] = now
            return out
        handler = self._dispatch.get(msg_id)
        if handler is None or not addressed_to_us(msg, self.sysid):
            return out
        self._handling_link = link
        try:
            reply = handler(link, msg, now)
        finally:
            self._handling_link = None
        out.extend(reply.messages)
        if reply.reason is not None:
            out.extend(self._text(reply.severity, reply.reason))
        self._note_state(self._vehicle.snapshot(), now)
        return out

    # Output.

    def say(self, severity: int, text: str) -> None:
        """A STATUSTEXT for every link, chunked when longer than 50 characters."""
        self._broadcast.extend(self._text(severity, text))

    def mission_item_reached(self, seq: int) -> None:
        self._broadcast.append(mav.MAVLink_mission_item_reached_message(seq))

    def quiet_until(self) -> float:
        """Until when `tick` would return nothing, if the vehicle's state does not change.

        The shell may skip ticks before this time, unless the vehicle's mode,
        arming, status or current mission item changed (a heartbeat or
        MISSION_CURRENT is then due at once): building a snapshot for nothing is
        the dearest part of a tick.
        """
        if self._broadcast or self._changed_params:
            return -math.inf
        return min(self._telemetry.next_due(), self._mission.next_deadline())

    def tick(self, now: float) -> dict[int, list[Message]]:
        """Everything due at `now`, per link: telemetry, re-requests and broadcasts."""
        snapshot = self._vehicle.snapshot()
        self._note_state(snapshot, now)
        out = self._telemetry.due(now, snapshot)
        retry = self._mission.tick(now)
        if retry is not None:
            link, reply = retry
            out[link].extend(reply.messages)
            if reply.reason is not None:
                out[link].extend(self._text(reply.severity, reply.reason))
        for name, origin in self._changed_params:
            value = self._params.value_message(name)
            for link, messages in out.items():
                if link != origin:
                    messages.append(value)
        self._changed_params.clear()
        for messages in out.values():
            messages.extend(self._broadcast)
        self._broadcast.clear()
        return out

    # Handlers that need more than one protocol object.

    def _param_list(self, _link: int, _msg: Incoming, _now: float) -> Reply:
        return Reply(list(self._params.request_list()))

    def _mission_item(self, link: int, msg: Incoming, now: float) -> Reply:
        if msg.current == _GUIDED_ITEM and not self._mission.uploading:
            return self._commands.on_guided_item(msg)
        return self._mission.on_item(link, msg, now)

    def _mission_request_list(self, _link: int, msg: Incoming, _now: float) -> Reply:
        return self._mission.on_request_list(msg, self._vehicle.snapshot())

    def _mission_request(self, _link: int, msg: Incoming, _now: float) -> Reply:
        return self._mission.on_request(msg, self._vehicle.snapshot())

    def _mission_set_current(self, _link: int, msg: Incoming, _now: float) -> Reply:
        reason = self._vehicle.set_mission_current(msg.seq)
        # ArduPilot answers with MISSION_CURRENT, so the GCS sees what is current now.
        answer = self._telemetry.build(mav.MAVLINK_MSG_ID_MISSION_CURRENT, self._vehicle.snapshot())
        return Reply([] if answer is None else [answer], reason)

    def _command_long(self, link: int, msg: Incoming, now: float) -> Reply:
        return self._commands.handle(link, Command.from_long(msg), self._vehicle.snapshot(), now)

    def _command_int(self, link: int, msg: Incoming, now: float) -> Reply:
        return self._commands.handle(link, Command.from_int(msg), self._vehicle.snapshot(), now)

    def _manual_control(self, _link: int, msg: Incoming, _now: float) -> Reply:
        if msg.target not in (0, self.sysid):
            return Reply()
        self._commands.on_manual_control(msg)
        return Reply()

    def _timesync(self, _link: int, msg: Incoming, now: float) -> Reply:
        if msg.tc1 != 0:
            return Reply()  # an answer to somebody's request, not a request
        return Reply([mav.MAVLink_timesync_message(tc1=round(now * 1e9), ts1=msg.ts1)])

    def _request_data_stream(self, link: int, msg: Incoming, now: float) -> Reply:
        # A stream with no messages here is not an error: MAVProxy asks for every stream.
        self._telemetry.schedule(link).set_stream_rate(
            msg.req_stream_id, msg.req_message_rate, bool(msg.start_stop), now
        )
        return Reply()

    def _ftp(self, _link: int, msg: Incoming, _now: float) -> Reply:
        try:
            return Reply([ftp.reply(msg)])
        except ValueError as err:
            return Reply(reason=f"MAVFTP request refused: {err}")

    # Bookkeeping.

    def _on_param_change(self, name: str, _value: float) -> None:
        self._changed_params.append((name, self._handling_link))

    def _note_state(self, snapshot: VehicleSnapshot, now: float) -> None:
        """Heartbeat at once on every link after a mode, arming or status change;
        MISSION_CURRENT at once when the current item changes."""
        state = (snapshot.custom_mode, snapshot.armed, snapshot.system_status)
        if self._state is not None and state != self._state:
            for link in self.links:
                self._telemetry.schedule(link).send_now(mav.MAVLINK_MSG_ID_HEARTBEAT, now)
        self._state = state
        if self._mission_seq is not None and snapshot.mission_current != self._mission_seq:
            for link in self.links:
                self._telemetry.schedule(link).send_now(mav.MAVLINK_MSG_ID_MISSION_CURRENT, now)
        self._mission_seq = snapshot.mission_current

    def _text(self, severity: int, text: str) -> list[mav.MAVLink_statustext_message]:
        self._chunk_id = self._chunk_id % 65535 + 1
        return statustext(severity, text, self._chunk_id)
