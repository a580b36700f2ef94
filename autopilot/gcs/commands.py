"""COMMAND_LONG / COMMAND_INT dispatch and the other request messages a GCS sends.

Every command gets a COMMAND_ACK (UNSUPPORTED when unknown); a DENIED or FAILED
one carries its reason as a STATUSTEXT. Requests reach the vehicle only through
`VehicleApi`; the vehicle's refusal text becomes the reason.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mav

from autopilot.gcs.identity import autopilot_version
from autopilot.gcs.telemetry import Telemetry
from autopilot.gcs.vehicle_api import VehicleApi, VehicleSnapshot
from autopilot.gcs.wire import Reply, sender
from autopilot.mode_numbers import MODE_NAMES, RTL

ARM_FORCE_CODES = (2989.0, 21196.0)
_DEG_E7 = 1e7

# SET_POSITION_TARGET type_mask bits that mark a field as ignored.
_IGNORE_POSITION = 0b111
_IGNORE_VELOCITY = 0b111000
_IGNORE_YAW = 1 << 10


@dataclass(frozen=True, slots=True)
class Command:
    """COMMAND_LONG and COMMAND_INT as one value; lat/lon in degrees (None when unset)."""

    command: int
    params: tuple[float, float, float, float]  # param1..param4
    lat_deg: float | None
    lon_deg: float | None
    alt: float
    target: tuple[int, int]  # who asked, where the ACK is addressed

    @staticmethod
    def from_long(msg: mav.MAVLink_command_long_message) -> Command:
        lat = msg.param5 if math.isfinite(msg.param5) else None
        lon = msg.param6 if math.isfinite(msg.param6) else None
        params = (msg.param1, msg.param2, msg.param3, msg.param4)
        return Command(msg.command, params, lat, lon, msg.param7, sender(msg))

    @staticmethod
    def from_int(msg: mav.MAVLink_command_int_message) -> Command:
        # COMMAND_INT marks "no position" with x = y = 0 in a global frame (INT32_MAX elsewhere).
        unset = (msg.x == 0 and msg.y == 0) or msg.x == 2**31 - 1
        lat = None if unset else msg.x / _DEG_E7
        lon = None if unset else msg.y / _DEG_E7
        params = (msg.param1, msg.param2, msg.param3, msg.param4)
        return Command(msg.command, params, lat, lon, msg.z, sender(msg))


def valid_position(lat: float | None, lon: float | None) -> str | None:
    if lat is None or lon is None:
        return "no position given"
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        return f"position {lat:g}, {lon:g} out of range"
    if lat == 0.0 and lon == 0.0:
        return "position 0, 0 (unset)"
    return None


def whole_number(value: float) -> int | None:
    """A float command parameter as an int, or None when it is not a finite whole number.

    Parameters arrive from outside as any float, NaN and infinities included.
    """
    return int(value) if math.isfinite(value) and value == int(value) else None


Handler = Callable[["CommandHandler", int, Command, VehicleSnapshot, float], Reply]


class CommandHandler:
    """Runs commands against the vehicle; `link` is where the command came in."""

    def __init__(self, vehicle: VehicleApi, telemetry: Telemetry, sysid: int) -> None:
        self._vehicle = vehicle
        self._telemetry = telemetry
        self._sysid = sysid

    def handle(self, link: int, cmd: Command, snapshot: VehicleSnapshot, now: float) -> Reply:
        handler = _HANDLERS.get(cmd.command)
        if handler is None:
            return self.ack(cmd, mav.MAV_RESULT_UNSUPPORTED)
        return handler(self, link, cmd, snapshot, now)

    @staticmethod
    def ack(cmd: Command, result: int, reason: str | None = None, param2: int = 0) -> Reply:
        ack = mav.MAVLink_command_ack_message(
            command=cmd.command,
            result=result,
            progress=0,
            result_param2=param2,
            target_system=cmd.target[0],
            target_component=cmd.target[1],
        )
        return Reply([ack], reason)

    def _outcome(self, cmd: Command, reason: str | None) -> Reply:
        if reason is None:
            return self.ack(cmd, mav.MAV_RESULT_ACCEPTED)
        return self.ack(cmd, mav.MAV_RESULT_DENIED, reason)

    # The commands, in MAV_CMD order.

    def _rtl(self, _link: int, cmd: Command, _s: VehicleSnapshot, _now: float) -> Reply:
        return self._outcome(cmd, self._vehicle.set_mode(RTL))

    def _set_mode(self, _link: int, cmd: Command, _s: VehicleSnapshot, _now: float) -> Reply:
        base_mode, custom = whole_number(cmd.params[0]), cmd.params[1]
        if base_mode is None or not base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return self.ack(cmd, mav.MAV_RESULT_DENIED, "set mode: only custom (Rover) modes")
        return self._outcome(cmd, self.set_mode(custom))

    def set_mode(self, custom_mode: float) -> str | None:
        mode = whole_number(custom_mode)
        if mode is None or mode not in MODE_NAMES:
            return f"mode {custom_mode:g} is not a Rover mode"
        return self._vehicle.set_mode(mode)

    def _change_speed(self, _link: int, cmd: Command, _s: VehicleSnapshot, _now: float) -> Reply:
        speed = cmd.params[1]
        if speed == -1.0:
            return self.ack(cmd, mav.MAV_RESULT_ACCEPTED)  # -1 means "no change"
        if not (math.isfinite(speed) and speed > 0.0):
            return self.ack(cmd, mav.MAV_RESULT_DENIED, f"speed {speed:g} m/s must be > 0")
        return self._outcome(cmd, self._vehicle.change_speed(speed))

    def _set_home(self, _link: int, cmd: Command, _s: VehicleSnapshot, _now: float) -> Reply:
        if cmd.params[0] == 1.0:
            return self._outcome(cmd, self._vehicle.set_home(None, None))
        reason = valid_position(cmd.lat_deg, cmd.lon_deg)
        if reason is not None:
            return self.ack(cmd, mav.MAV_RESULT_DENIED, f"set home: {reason}")
        return self._outcome(cmd, self._vehicle.set_home(cmd.lat_deg, cmd.lon_deg))

    def _reposition(self, _link: int, cmd: Command, _s: VehicleSnapshot, _now: float) -> Reply:
        reason = valid_position(cmd.lat_deg, cmd.lon_deg)
        if reason is not None:
            return self.ack(cmd, mav.MAV_RESULT_DENIED, f"reposition: {reason}")
        assert cmd.lat_deg is not None and cmd.lon_deg is not None
        speed = cmd.params[0]
        wanted = speed if math.isfinite(speed) and speed > 0.0 else None
        return self._outcome(cmd, self._vehicle.reposition(cmd.lat_deg, cmd.lon_deg, wanted))

    def _mission_current(self, _link: int, cmd: Command, _s: VehicleSnapshot, _now: float) -> Reply:
        seq = cmd.params[0]
        if not (math.isfinite(seq) and seq >= 0 and seq == int(seq)):
            return self.ack(cmd, mav.MAV_RESULT_DENIED, f"mission item {seq:g} is not a seq")
        return self._outcome(cmd, self._vehicle.set_mission_current(int(seq)))

    def _reboot(self, _link: int, cmd: Command, s: VehicleSnapshot, _now: float) -> Reply:
        if cmd.params[0] != 1.0:
            return self.ack(cmd, mav.MAV_RESULT_DENIED, "only an autopilot reboot (param1 1)")
        if s.armed:
            return self.ack(cmd, mav.MAV_RESULT_DENIED, "reboot refused: disarm first")
        return self._outcome(cmd, self._vehicle.reboot())

    def _mission_start(self, _link: int, cmd: Command, _s: VehicleSnapshot, _now: float) -> Reply:
        return self._outcome(cmd, self._vehicle.start_mission())

    def _arm(self, _link: int, cmd: Command, _s: VehicleSnapshot, _now: float) -> Reply:
        wanted = cmd.params[0]
        if wanted not in (0.0, 1.0):
            return self.ack(cmd, mav.MAV_RESULT_DENIED, f"arm: param1 {wanted:g} is not 0 or 1")
        force = cmd.params[1] in ARM_FORCE_CODES
        reason = self._vehicle.arm(wanted == 1.0, force)
        if reason is not None:
            return self.ack(cmd, mav.MAV_RESULT_DENIED, reason)
        return self.ack(cmd, mav.MAV_RESULT_ACCEPTED)

    def _get_home(self, _link: int, cmd: Command, s: VehicleSnapshot, _now: float) -> Reply:
        return self._send_message(cmd, mav.MAVLINK_MSG_ID_HOME_POSITION, s)

    def _get_interval(self, link: int, cmd: Command, _s: VehicleSnapshot, _now: float) -> Reply:
        msg_id = whole_number(cmd.params[0])
        schedule = self._telemetry.schedule(link)
        if msg_id is None or not schedule.streams(msg_id):
            return self.ack(cmd, mav.MAV_RESULT_UNSUPPORTED)
        interval = schedule.interval_s(msg_id)
        interval_us = -1 if interval is None else round(interval * 1e6)
        reply = self.ack(cmd, mav.MAV_RESULT_ACCEPTED)
        reply.messages.append(mav.MAVLink_message_interval_message(msg_id, interval_us))
        return reply

    def _set_interval(self, link: int, cmd: Command, _s: VehicleSnapshot, now: float) -> Reply:
        msg_id, interval_us = whole_number(cmd.params[0]), cmd.params[1]
        schedule = self._telemetry.schedule(link)
        if msg_id is None or schedule.set_interval_us(msg_id, interval_us, now) is not None:
            # A message we never send is UNSUPPORTED; MAVSDK asks for many on connect.
            return self.ack(cmd, mav.MAV_RESULT_UNSUPPORTED)
        return self.ack(cmd, mav.MAV_RESULT_ACCEPTED)

    def _request_message(self, _link: int, cmd: Command, s: VehicleSnapshot, _now: float) -> Reply:
        msg_id = whole_number(cmd.params[0])
        if msg_id is None:
            return self.ack(
                cmd, mav.MAV_RESULT_DENIED, f"param1 {cmd.params[0]:g} is not a message id"
            )
        return self._send_message(cmd, msg_id, s)

    def _capabilities(self, _link: int, cmd: Command, s: VehicleSnapshot, _now: float) -> Reply:
        return self._send_message(cmd, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION, s)

    def _send_message(self, cmd: Command, msg_id: int, s: VehicleSnapshot) -> Reply:
        if msg_id == mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            message: mav.MAVLink_message | None = autopilot_version(self._sysid)
        elif msg_id in _KNOWN_STREAMED:
            message = self._telemetry.build(msg_id, s)
            if message is None:
                return self.ack(cmd, mav.MAV_RESULT_FAILED, f"message {msg_id}: not available yet")
        else:
            return self.ack(cmd, mav.MAV_RESULT_UNSUPPORTED)
        reply = self.ack(cmd, mav.MAV_RESULT_ACCEPTED)
        reply.messages.append(message)
        return reply

    # Messages that are requests but not commands.

    def on_set_mode(self, msg: mav.MAVLink_set_mode_message) -> Reply:
        """SET_MODE (11); ArduPilot answers it with a COMMAND_ACK for command 11."""
        cmd = Command(
            mav.MAVLINK_MSG_ID_SET_MODE, (0.0, 0.0, 0.0, 0.0), None, None, 0.0, sender(msg)
        )
        if not msg.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return self.ack(cmd, mav.MAV_RESULT_DENIED, "set mode: only custom (Rover) modes")
        return self._outcome(cmd, self.set_mode(msg.custom_mode))

    def on_set_position_target(
        self, msg: mav.MAVLink_set_position_target_global_int_message
    ) -> Reply:
        mask = msg.type_mask
        if not mask & _IGNORE_POSITION:
            lat, lon = msg.lat_int / _DEG_E7, msg.lon_int / _DEG_E7
            reason = valid_position(lat, lon)
            if reason is None:
                speed = None
                if not mask & _IGNORE_VELOCITY and math.hypot(msg.vx, msg.vy) > 0.0:
                    speed = math.hypot(msg.vx, msg.vy)
                reason = self._vehicle.reposition(lat, lon, speed)
        elif not mask & _IGNORE_VELOCITY:
            # A velocity vector is a heading (its direction, NED) and a speed.
            reason = self._vehicle.set_guided_heading(
                math.atan2(msg.vy, msg.vx), math.hypot(msg.vx, msg.vy)
            )
        elif not mask & _IGNORE_YAW:
            reason = self._vehicle.set_guided_heading(msg.yaw, 0.0)
        else:
            reason = "no position, velocity or yaw in it"
        return Reply(reason=None if reason is None else f"position target refused: {reason}")

    def on_manual_control(self, msg: mav.MAVLink_manual_control_message) -> None:
        def axis(value: int) -> float:
            # INT16_MAX marks an axis the sender does not use.
            return 0.0 if value == 32767 else max(-1.0, min(1.0, value / 1000.0))

        self._vehicle.manual_control(
            axis(msg.x), axis(msg.y), axis(msg.z), axis(msg.r), msg.buttons
        )

    def on_guided_item(self, msg: mav.MAVLink_message) -> Reply:
        """MISSION_ITEM(_INT) with current=2: the legacy guided go-to MAVProxy's `guided` sends."""
        scale = _DEG_E7 if isinstance(msg, mav.MAVLink_mission_item_int_message) else 1.0
        lat, lon = msg.x / scale, msg.y / scale
        reason = valid_position(lat, lon)
        if reason is None:
            reason = self._vehicle.reposition(lat, lon, None)
        result = mav.MAV_MISSION_ACCEPTED if reason is None else mav.MAV_MISSION_ERROR
        src = sender(msg)
        ack = mav.MAVLink_mission_ack_message(src[0], src[1], result, msg.mission_type)
        return Reply([ack], None if reason is None else f"guided target refused: {reason}")


_KNOWN_STREAMED = {
    mav.MAVLINK_MSG_ID_HEARTBEAT,
    mav.MAVLINK_MSG_ID_SYS_STATUS,
    mav.MAVLINK_MSG_ID_SYSTEM_TIME,
    mav.MAVLINK_MSG_ID_GPS_RAW_INT,
    mav.MAVLINK_MSG_ID_ATTITUDE,
    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,
    mav.MAVLINK_MSG_ID_MISSION_CURRENT,
    mav.MAVLINK_MSG_ID_VFR_HUD,
    mav.MAVLINK_MSG_ID_BATTERY_STATUS,
    mav.MAVLINK_MSG_ID_HOME_POSITION,
    mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT,
}

_HANDLERS: dict[int, Handler] = {
    mav.MAV_CMD_NAV_RETURN_TO_LAUNCH: CommandHandler._rtl,
    mav.MAV_CMD_DO_SET_MODE: CommandHandler._set_mode,
    mav.MAV_CMD_DO_CHANGE_SPEED: CommandHandler._change_speed,
    mav.MAV_CMD_DO_SET_HOME: CommandHandler._set_home,
    mav.MAV_CMD_DO_REPOSITION: CommandHandler._reposition,
    mav.MAV_CMD_DO_SET_MISSION_CURRENT: CommandHandler._mission_current,
    mav.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: CommandHandler._reboot,
    mav.MAV_CMD_MISSION_START: CommandHandler._mission_start,
    mav.MAV_CMD_COMPONENT_ARM_DISARM: CommandHandler._arm,
    mav.MAV_CMD_GET_HOME_POSITION: CommandHandler._get_home,
    mav.MAV_CMD_GET_MESSAGE_INTERVAL: CommandHandler._get_interval,
    mav.MAV_CMD_SET_MESSAGE_INTERVAL: CommandHandler._set_interval,
    mav.MAV_CMD_REQUEST_MESSAGE: CommandHandler._request_message,
    mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: CommandHandler._capabilities,
}
