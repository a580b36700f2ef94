"""COMMAND_LONG / COMMAND_INT dispatch and the other request messages a GCS sends.

Every command gets a COMMAND_ACK (UNSUPPORTED when unknown); a DENIED or FAILED
one carries its reason as a STATUSTEXT. The requests arrive checked
(`inbound_commands.py` checks every parameter per command), so the handlers
here only decide; requests reach the vehicle only through `VehicleApi`, and the
vehicle's refusal text becomes the reason.
"""

from __future__ import annotations

from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mav

from autopilot.gcs.host_api import StorageApi
from autopilot.gcs.identity import autopilot_version, banner
from autopilot.gcs.inbound import ManualControl, PositionTarget
from autopilot.gcs.inbound_commands import ARM_FORCE_CODES, Command, SetMode
from autopilot.gcs.inbound_mission import GuidedTarget
from autopilot.gcs.telemetry import Telemetry
from autopilot.gcs.vehicle_api import VehicleApi, VehicleSnapshot
from autopilot.gcs.wire import Reply, statustext
from autopilot.mode_numbers import RTL

__all__ = ["ARM_FORCE_CODES", "Command", "CommandHandler"]


Handler = Callable[["CommandHandler", int, Command, VehicleSnapshot, float], Reply]


class CommandHandler:
    """Runs commands against the vehicle; `link` is where the command came in."""

    def __init__(
        self,
        vehicle: VehicleApi,
        telemetry: Telemetry,
        sysid: int,
        storage: StorageApi | None = None,
    ) -> None:
        self._vehicle = vehicle
        self._telemetry = telemetry
        self._storage = storage
        self.sysid = sysid  # follows SYSID_THISMAV (AUTOPILOT_VERSION's uid)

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
        # param1 carries the custom-mode flag and param2 a Rover mode: both checked.
        return self._outcome(cmd, self._vehicle.set_mode(int(cmd.params[1])))

    def _change_speed(self, _link: int, cmd: Command, _s: VehicleSnapshot, _now: float) -> Reply:
        speed = cmd.params[1]
        if speed == -1.0:
            return self.ack(cmd, mav.MAV_RESULT_ACCEPTED)  # -1 means "no change"
        return self._outcome(cmd, self._vehicle.change_speed(speed))

    def _set_home(self, _link: int, cmd: Command, _s: VehicleSnapshot, _now: float) -> Reply:
        if cmd.params[0] == 1.0:
            return self._outcome(cmd, self._vehicle.set_home(None, None))
        return self._outcome(cmd, self._vehicle.set_home(cmd.lat_deg, cmd.lon_deg))

    def _reposition(self, _link: int, cmd: Command, _s: VehicleSnapshot, _now: float) -> Reply:
        assert cmd.lat_deg is not None and cmd.lon_deg is not None  # checked: it needs one
        speed = cmd.params[0]
        wanted = speed if speed > 0.0 else None  # NaN, -1 and 0 keep the current speed
        return self._outcome(cmd, self._vehicle.reposition(cmd.lat_deg, cmd.lon_deg, wanted))

    def _mission_current(self, _link: int, cmd: Command, _s: VehicleSnapshot, _now: float) -> Reply:
        return self._outcome(cmd, self._vehicle.set_mission_current(int(cmd.params[0])))

    def _reboot(self, _link: int, cmd: Command, s: VehicleSnapshot, _now: float) -> Reply:
        if cmd.params[0] != 1.0:
            return self.ack(cmd, mav.MAV_RESULT_DENIED, "only an autopilot reboot (param1 1)")
        if s.armed:
            return self.ack(cmd, mav.MAV_RESULT_DENIED, "reboot refused: disarm first")
        reason = self._vehicle.reboot()
        if reason is None and self._storage is not None:
            changed = self._storage.after_reboot()
            if changed:
                reply = self.ack(cmd, mav.MAV_RESULT_ACCEPTED)
                reply.reason = f"Rebooted: {len(changed)} parameter(s) back to their start values"
                reply.severity = mav.MAV_SEVERITY_INFO
                return reply
        return self._outcome(cmd, reason)

    def _storage_command(self, _link: int, cmd: Command, _s: VehicleSnapshot, _now: float) -> Reply:
        """PREFLIGHT_STORAGE as ArduPilot answers it (GCS_Common.cpp): param1 2 or 3
        (PARAM_RESET_FACTORY_DEFAULT, PARAM_RESET_ALL_DEFAULT) forgets the stored parameters
        and says "All parameters reset, reboot board"; anything else is DENIED, since every
        parameter set is stored at once and nothing else is kept to read back or write."""
        if int(cmd.params[0]) not in (2, 3):
            return self.ack(
                cmd,
                mav.MAV_RESULT_DENIED,
                "PREFLIGHT_STORAGE: parameters are stored on every set; only a reset "
                "(param1 2 or 3) is taken",
            )
        if self._storage is None:
            return self.ack(cmd, mav.MAV_RESULT_DENIED, "PREFLIGHT_STORAGE: no state folder")
        reason = self._storage.reset_params()
        if reason is not None:
            return self.ack(cmd, mav.MAV_RESULT_FAILED, reason)
        reply = self.ack(cmd, mav.MAV_RESULT_ACCEPTED)
        reply.reason = "All parameters reset, reboot board"
        return reply

    def _send_banner(self, _link: int, cmd: Command, _s: VehicleSnapshot, _now: float) -> Reply:
        """MAV_CMD_DO_SEND_BANNER: the version banner (Mission Planner asks at connect)."""
        reply = self.ack(cmd, mav.MAV_RESULT_ACCEPTED)
        for line in banner():
            reply.messages.extend(statustext(mav.MAV_SEVERITY_INFO, line, 0))
        return reply

    def _mission_start(self, _link: int, cmd: Command, _s: VehicleSnapshot, _now: float) -> Reply:
        return self._outcome(cmd, self._vehicle.start_mission())

    def _arm(self, _link: int, cmd: Command, _s: VehicleSnapshot, _now: float) -> Reply:
        force = cmd.params[1] in ARM_FORCE_CODES
        reason = self._vehicle.arm(cmd.params[0] == 1.0, force)
        if reason is not None:
            return self.ack(cmd, mav.MAV_RESULT_DENIED, reason)
        return self.ack(cmd, mav.MAV_RESULT_ACCEPTED)

    def _get_home(self, _link: int, cmd: Command, s: VehicleSnapshot, _now: float) -> Reply:
        return self._send_message(cmd, mav.MAVLINK_MSG_ID_HOME_POSITION, s)

    def _get_interval(self, link: int, cmd: Command, _s: VehicleSnapshot, _now: float) -> Reply:
        msg_id = int(cmd.params[0])
        schedule = self._telemetry.schedule(link)
        if not schedule.streams(msg_id):
            return self.ack(cmd, mav.MAV_RESULT_UNSUPPORTED)
        reply = self.ack(cmd, mav.MAV_RESULT_ACCEPTED)
        reply.messages.append(_interval_message(msg_id, schedule.interval_s(msg_id)))
        return reply

    def _set_interval(self, link: int, cmd: Command, _s: VehicleSnapshot, now: float) -> Reply:
        """Keep the rate asked for, or the fastest delivered; the answer says which.

        The ACK is followed by MESSAGE_INTERVAL with the interval kept, and a
        rate above what the link is ticked at is said (once per message id).
        """
        msg_id, asked_us = int(cmd.params[0]), cmd.params[1]
        schedule = self._telemetry.schedule(link)
        if not schedule.streams(msg_id):
            # A message we never send is UNSUPPORTED; MAVSDK asks for many on connect.
            return self.ack(cmd, mav.MAV_RESULT_UNSUPPORTED)
        kept = schedule.set_interval_us(msg_id, asked_us, now)
        reply = self.ack(cmd, mav.MAV_RESULT_ACCEPTED)
        message = _interval_message(msg_id, kept)
        reply.messages.append(message)
        if asked_us > 0 and message.interval_us > asked_us:
            reply.reason = (
                f"message {msg_id}: every {message.interval_us} us at most, "
                f"not {asked_us:g} us (the link is served every {schedule.fastest_s * 1e3:g} ms)"
            )
            reply.severity = mav.MAV_SEVERITY_INFO
            reply.once = f"interval:{msg_id}"
        return reply

    def _request_message(self, _link: int, cmd: Command, s: VehicleSnapshot, _now: float) -> Reply:
        return self._send_message(cmd, int(cmd.params[0]), s)

    def _capabilities(self, _link: int, cmd: Command, s: VehicleSnapshot, _now: float) -> Reply:
        return self._send_message(cmd, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION, s)

    def _send_message(self, cmd: Command, msg_id: int, s: VehicleSnapshot) -> Reply:
        if msg_id == mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            message: mav.MAVLink_message | None = autopilot_version(self.sysid)
        elif msg_id == mav.MAVLINK_MSG_ID_HOME_POSITION and not s.home_set:
            # As ArduPilot answers a request before home is set (the stream says "unknown").
            return self.ack(cmd, mav.MAV_RESULT_FAILED, "home position: not set yet")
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

    def on_set_mode(self, request: SetMode) -> Reply:
        """SET_MODE (11); ArduPilot answers it with a COMMAND_ACK for command 11."""
        cmd = set_mode_command(request.src)
        return self._outcome(cmd, self._vehicle.set_mode(request.custom_mode))

    def on_set_position_target(self, target: PositionTarget) -> Reply:
        if target.lat_deg is not None and target.lon_deg is not None:
            reason = self._vehicle.reposition(target.lat_deg, target.lon_deg, target.speed_mps)
        else:
            assert target.yaw_rad is not None and target.speed_mps is not None
            reason = self._vehicle.set_guided_heading(target.yaw_rad, target.speed_mps)
        return Reply(reason=None if reason is None else f"position target refused: {reason}")

    def on_manual_control(self, stick: ManualControl) -> None:
        self._vehicle.manual_control(stick.x, stick.y, stick.z, stick.r, stick.buttons)

    def on_guided_item(self, target: GuidedTarget) -> Reply:
        """MISSION_ITEM(_INT) with current=2: the legacy guided go-to MAVProxy's `guided` sends."""
        reason = self._vehicle.reposition(target.lat_deg, target.lon_deg, None)
        result = mav.MAV_MISSION_ACCEPTED if reason is None else mav.MAV_MISSION_ERROR
        src = target.src
        ack = mav.MAVLink_mission_ack_message(src[0], src[1], result, target.mission_type)
        return Reply([ack], None if reason is None else f"guided target refused: {reason}")


def set_mode_command(src: tuple[int, int]) -> Command:
    """SET_MODE as the command its COMMAND_ACK answers (ArduPilot acks it as command 11)."""
    return Command(mav.MAVLINK_MSG_ID_SET_MODE, (0.0, 0.0, 0.0, 0.0), None, None, 0.0, src)


def _interval_message(msg_id: int, interval_s: float | None) -> mav.MAVLink_message:
    interval_us = -1 if interval_s is None else round(interval_s * 1e6)
    return mav.MAVLink_message_interval_message(msg_id, interval_us)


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
    mav.MAV_CMD_PREFLIGHT_STORAGE: CommandHandler._storage_command,
    mav.MAV_CMD_DO_SEND_BANNER: CommandHandler._send_banner,
}
