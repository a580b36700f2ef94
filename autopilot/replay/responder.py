"""Answers a live ground station on behalf of a recorded vehicle, which cannot obey.

A ground station that connects to a replay asks what it asks any vehicle:
parameters, the mission, AUTOPILOT_VERSION, MAVFTP, timesync. Silence makes it
wait, retry and complain (MAVProxy waits 12 s for MAVFTP, QGroundControl says
the parameters are missing), so the responder answers from what the log holds
and refuses what a recording cannot do:

- parameters: the last value the vehicle logged for each, numbered 0..N-1 with a
  fixed count; a PARAM_SET is echoed with the logged value, which is how a
  ground station learns that the set did not take, and a STATUSTEXT says why;
- the mission: the last complete mission the log carried, downloaded the usual
  way; an upload or a clear is refused with MAV_MISSION_DENIED;
- REQUEST_MESSAGE and friends: the vehicle's last logged AUTOPILOT_VERSION or
  HOME_POSITION, else MAV_RESULT_UNSUPPORTED; any other command gets
  MAV_RESULT_DENIED (arming, modes, reboots: a recording cannot);
- MAVFTP gets the NAK the live vehicle sends (no file system), timesync its echo.

Pure: messages in, messages out, time as an argument; the shell sends them.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mav

from autopilot.gcs import ftp
from autopilot.gcs.mission_protocol import encode_item
from autopilot.gcs.wire import char_field, statustext
from autopilot.mission_items import MISSION_TYPE_MISSION, MissionItem
from autopilot.replay.logged import LoggedVehicle
from drivers.mavlink import SPECS_BY_NAME, MAVLinkMessage

READ_ONLY = "replay: a recording, it cannot be changed"  # fits one STATUSTEXT
_REQUEST_MESSAGE = mav.MAV_CMD_REQUEST_MESSAGE
_SENDS_MESSAGE = {
    mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: "AUTOPILOT_VERSION",
    mav.MAV_CMD_GET_HOME_POSITION: "HOME_POSITION",
}
_NAMES_BY_ID = {spec.msgid: name for name, spec in SPECS_BY_NAME.items()}
Handler = Callable[[MAVLinkMessage, float], list[MAVLinkMessage]]


class Responder:
    """One per replay. `handle` returns what to send back (as the vehicle) for one message."""

    def __init__(self, vehicle: LoggedVehicle) -> None:
        self.vehicle = vehicle
        self._param_names = list(vehicle.params)
        self.answered: dict[str, int] = {}
        self.ignored: dict[str, int] = {}
        self._said: set[str] = set()
        self._handlers: dict[str, Handler] = {
            "PARAM_REQUEST_LIST": self._param_list,
            "PARAM_REQUEST_READ": self._param_read,
            "PARAM_SET": self._param_set,
            "MISSION_REQUEST_LIST": self._mission_list,
            "MISSION_REQUEST_INT": self._mission_item,
            "MISSION_REQUEST": self._mission_item,
            "MISSION_COUNT": self._mission_refused,
            "MISSION_CLEAR_ALL": self._mission_refused,
            "MISSION_ITEM_INT": self._mission_refused,
            "MISSION_ITEM": self._mission_refused,
            "COMMAND_LONG": self._command,
            "COMMAND_INT": self._command,
            "FILE_TRANSFER_PROTOCOL": self._ftp,
            "TIMESYNC": self._timesync,
        }

    def handle(self, msg: MAVLinkMessage, now_s: float) -> list[MAVLinkMessage]:
        kind = msg.get_type()
        handler = self._handlers.get(kind)
        if handler is None or not self._for_us(msg):
            self.ignored[kind] = self.ignored.get(kind, 0) + 1
            return []
        self.answered[kind] = self.answered.get(kind, 0) + 1
        return handler(msg, now_s)

    def _for_us(self, msg: MAVLinkMessage) -> bool:
        system = getattr(msg, "target_system", 0)
        component = getattr(msg, "target_component", 0)
        return system in (0, self.vehicle.sysid) and component in (0, self.vehicle.compid)

    def _say_once(self, text: str) -> list[MAVLinkMessage]:
        if text in self._said:
            return []
        self._said.add(text)
        return list(statustext(mav.MAV_SEVERITY_WARNING, text, chunk_id=1))

    # --- parameters ------------------------------------------------------------------------

    def _param_value(self, index: int) -> MAVLinkMessage:
        name = self._param_names[index]
        value, param_type = self.vehicle.params[name]
        return mav.MAVLink_param_value_message(
            name.encode("ascii", errors="replace"),
            value,
            param_type,
            len(self._param_names),
            index,
        )

    def _param_list(self, _msg: MAVLinkMessage, _now: float) -> list[MAVLinkMessage]:
        return [self._param_value(i) for i in range(len(self._param_names))]

    def _param_read(self, msg: MAVLinkMessage, _now: float) -> list[MAVLinkMessage]:
        if msg.param_index >= 0:
            ok = msg.param_index < len(self._param_names)
            return [self._param_value(msg.param_index)] if ok else []
        return self._param_read_by_name(char_field(msg.param_id))

    def _param_set(self, msg: MAVLinkMessage, _now: float) -> list[MAVLinkMessage]:
        """The logged value, unchanged: a ground station sees that the set did not take."""
        return self._param_read_by_name(char_field(msg.param_id)) + self._say_once(READ_ONLY)

    def _param_read_by_name(self, name: str) -> list[MAVLinkMessage]:
        if name not in self.vehicle.params:
            return []
        return [self._param_value(self._param_names.index(name))]

    # --- mission ---------------------------------------------------------------------------

    def _items(self, mission_type: int) -> tuple[MissionItem, ...]:
        mission = self.vehicle.mission
        if mission_type != MISSION_TYPE_MISSION or mission is None:
            return ()
        return mission.items

    def _mission_list(self, msg: MAVLinkMessage, _now: float) -> list[MAVLinkMessage]:
        mission_type = getattr(msg, "mission_type", MISSION_TYPE_MISSION)
        count = len(self._items(mission_type))
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        return [mav.MAVLink_mission_count_message(src[0], src[1], count, mission_type)]

    def _mission_item(self, msg: MAVLinkMessage, _now: float) -> list[MAVLinkMessage]:
        mission_type = getattr(msg, "mission_type", MISSION_TYPE_MISSION)
        items = self._items(mission_type)
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if not 0 <= msg.seq < len(items):
            return [
                mav.MAVLink_mission_ack_message(
                    src[0], src[1], mav.MAV_MISSION_INVALID_SEQUENCE, mission_type
                )
            ]
        return [encode_item(items[msg.seq], src, current=msg.seq == 0)]

    def _mission_refused(self, msg: MAVLinkMessage, _now: float) -> list[MAVLinkMessage]:
        mission_type = getattr(msg, "mission_type", MISSION_TYPE_MISSION)
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        ack = mav.MAVLink_mission_ack_message(src[0], src[1], mav.MAV_MISSION_DENIED, mission_type)
        return [ack, *self._say_once(READ_ONLY)]

    # --- commands --------------------------------------------------------------------------

    def _command(self, msg: MAVLinkMessage, _now: float) -> list[MAVLinkMessage]:
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if msg.command == _REQUEST_MESSAGE:
            wanted = _NAMES_BY_ID.get(int(msg.param1)) if math.isfinite(msg.param1) else None
        else:
            wanted = _SENDS_MESSAGE.get(msg.command)
        if wanted is not None or msg.command == _REQUEST_MESSAGE:
            logged = self.vehicle.latest.get(wanted or "")
            if logged is None:
                return [_ack(msg.command, mav.MAV_RESULT_UNSUPPORTED, src)]
            return [_ack(msg.command, mav.MAV_RESULT_ACCEPTED, src), logged]
        denied = _ack(msg.command, mav.MAV_RESULT_DENIED, src)
        return [denied, *self._say_once(READ_ONLY)]

    def _ftp(self, msg: MAVLinkMessage, _now: float) -> list[MAVLinkMessage]:
        payload = bytes(msg.payload)  # the parser pads it to its full 251 bytes
        return [ftp.reply(payload, (msg.get_srcSystem(), msg.get_srcComponent()))]

    def _timesync(self, msg: MAVLinkMessage, now_s: float) -> list[MAVLinkMessage]:
        if msg.tc1 != 0:
            return []  # an answer to somebody's request, not a request
        return [mav.MAVLink_timesync_message(tc1=round(now_s * 1e9), ts1=msg.ts1)]


def _ack(command: int, result: int, target: tuple[int, int]) -> MAVLinkMessage:
    return mav.MAVLink_command_ack_message(
        command, result, target_system=target[0], target_component=target[1]
    )
