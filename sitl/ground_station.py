"""A minimal ground station over MAVLink 2 for the scenario runner.

It listens where the autopilot sends (`udpin`), follows the vehicle's clock
from `time_boot_ms`, remembers the latest HEARTBEAT and SYS_STATUS, and sends
requests. Everything is `drivers.mavlink`; it waits only with bounded timeouts.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mav

from drivers.links import Link
from drivers.mavlink import Encoder, MAVLinkMessage, Parser

GCS_SYSID, GCS_COMPID = 255, 190
VEHICLE_SYSID = 1
GCS_HEARTBEAT = mav.MAVLink_heartbeat_message(
    mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE, 3
)


class GroundStation:
    def __init__(self, endpoint: Link) -> None:
        """`endpoint`: a listening link (`udpin`: it answers the peer it last heard), or a
        loopback end to a vehicle in the same process (harness/)."""
        self.endpoint = endpoint
        self.encoder = Encoder(GCS_SYSID, GCS_COMPID)
        self.parser = Parser()
        self.time_usec = 0  # the vehicle's time, from time_boot_ms
        self.heartbeat: MAVLinkMessage | None = None
        self.sys_status: MAVLinkMessage | None = None

    def send(self, msg: MAVLinkMessage) -> None:
        self.endpoint.send(self.encoder.encode(msg))

    async def receive(self, timeout_s: float) -> list[MAVLinkMessage]:
        datagram = await self.endpoint.recv(timeout_s)
        return [] if datagram is None else self._read(datagram)

    def take(self) -> list[MAVLinkMessage]:
        """The messages of the datagram waiting, if any, without waiting or yielding to the
        event loop (a vehicle in the same process, stepped by the caller: harness/)."""
        datagram = self.endpoint.recv_nowait()
        return [] if datagram is None else self._read(datagram)

    def _read(self, datagram: bytes) -> list[MAVLinkMessage]:
        messages = self.parser.feed(datagram)
        for msg in messages:
            if msg.get_srcSystem() != VEHICLE_SYSID:
                continue
            boot_ms = getattr(msg, "time_boot_ms", None)
            if boot_ms is not None:
                self.time_usec = max(self.time_usec, int(boot_ms) * 1000)
            kind = msg.get_type()
            if kind == "HEARTBEAT":
                self.heartbeat = msg
            elif kind == "SYS_STATUS":
                self.sys_status = msg
        return messages

    @property
    def armed(self) -> bool:
        hb = self.heartbeat
        return hb is not None and bool(hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def mode(self) -> int | None:
        return None if self.heartbeat is None else int(self.heartbeat.custom_mode)

    @property
    def armable(self) -> bool:
        status = self.sys_status
        return status is not None and bool(
            status.onboard_control_sensors_health & mav.MAV_SYS_STATUS_PREARM_CHECK
        )


def command_long(command: int, *params: float) -> MAVLinkMessage:
    values = (list(params) + [0.0] * 7)[:7]
    return mav.MAVLink_command_long_message(VEHICLE_SYSID, 1, command, 0, *values)


def heading_target(heading_rad: float, speed_mps: float) -> MAVLinkMessage:
    """SET_POSITION_TARGET_GLOBAL_INT with only a velocity: hold this course at this speed."""
    ignore_all_but_velocity = 0b110111000111  # position, acceleration, yaw and yaw rate ignored
    return mav.MAVLink_set_position_target_global_int_message(
        0,
        VEHICLE_SYSID,
        1,
        mav.MAV_FRAME_GLOBAL_INT,
        ignore_all_but_velocity,
        0,
        0,
        0.0,
        speed_mps * math.cos(heading_rad),
        speed_mps * math.sin(heading_rad),
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
    )
