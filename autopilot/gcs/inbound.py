"""The ground-station edge: every message `GcsServer` handles, checked into a small value.

`CHECKERS` holds one checker per message id. A checker reads every field of
the parsed pymavlink message (type, NaN, infinities, range, enumerations) and
returns a frozen value whose fields are in range, or raises `fields.Bad` for
the first bad one; `check()` turns that into a `Refusal`. Handlers see only the
values, never a pymavlink message, so the numbers a handler uses have been
looked at exactly once, here. The server refuses to start with a handler that
has no checker, and tests/test_gcs_hostile.py drives every id in the table
with extreme values in every field.

Commands and the mission messages have their own modules (`inbound_commands`,
`inbound_mission`); this one holds the others and the table.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

from autopilot.gcs import inbound_commands as commands
from autopilot.gcs import inbound_mission as mission
from autopilot.gcs.fields import Bad, Refusal, chars, checked, payload, real, sint, uint
from autopilot.gcs.wire import sender
from autopilot.mission_items import GLOBAL_FRAMES, MAX_SPEED_MPS
from autopilot.params import Params

Src = tuple[int, int]
REAL32 = mav.MAV_PARAM_TYPE_REAL32
_DEG_E7 = 1e7
UNUSED_AXIS = 32767  # MANUAL_CONTROL: INT16_MAX marks an axis the sender does not use
AXIS_FULL = 1000
FTP_PAYLOAD_LEN = 251

# SET_POSITION_TARGET type_mask bits that mark a field as ignored.
IGNORE_POSITION = 0b111
IGNORE_VELOCITY = 0b111000
IGNORE_YAW = 1 << 10


@dataclass(frozen=True, slots=True)
class Heartbeat:
    src: Src
    mav_type: int
    signed: bool = False  # whether its packet carried a signature the link checked


@dataclass(frozen=True, slots=True)
class ParamRequestList:
    src: Src


@dataclass(frozen=True, slots=True)
class ParamRequestRead:
    src: Src
    name: str  # a parameter of the table, whether asked by name or by index


@dataclass(frozen=True, slots=True)
class ParamSet:
    src: Src
    name: str
    value: float  # a value the parameter's spec accepts


@dataclass(frozen=True, slots=True)
class PositionTarget:
    """SET_POSITION_TARGET_GLOBAL_INT: a go-to (lat/lon, maybe a speed), a heading and speed
    (from a velocity vector), or a heading alone."""

    src: Src
    lat_deg: float | None
    lon_deg: float | None
    speed_mps: float | None
    yaw_rad: float | None


@dataclass(frozen=True, slots=True)
class ManualControl:
    """Axes scaled to -1..1 (0 where the sender marks an axis unused)."""

    src: Src
    target: int
    x: float
    y: float
    z: float
    r: float
    buttons: int


@dataclass(frozen=True, slots=True)
class RcOverride:
    """RC_CHANNELS_OVERRIDE: channels 1..8 as a pulse width, None (leave it) or 0 (release).

    Channels 9..18 are checked too but not used here."""

    src: Src
    channels: tuple[int | None, ...]


@dataclass(frozen=True, slots=True)
class SetupSigning:
    """SETUP_SIGNING: a 32-byte key (all zeros with timestamp 0: signing off)."""

    src: Src
    secret_key: bytes
    initial_timestamp: int


@dataclass(frozen=True, slots=True)
class Timesync:
    src: Src
    tc1: int
    ts1: int


@dataclass(frozen=True, slots=True)
class DataStreamRequest:
    src: Src
    stream_id: int
    rate_hz: int
    start: bool


@dataclass(frozen=True, slots=True)
class FtpRequest:
    src: Src
    payload: bytes


def _targets(msg: Any) -> None:
    uint(msg, "target_system", 8)
    uint(msg, "target_component", 8)


def check_heartbeat(msg: Any, _params: Params) -> Heartbeat:
    kind = uint(msg, "type", 8)
    for field in ("autopilot", "base_mode", "system_status", "mavlink_version"):
        uint(msg, field, 8)
    uint(msg, "custom_mode", 32)
    return Heartbeat(sender(msg), kind, getattr(msg, "_signed", False) is True)


def check_param_request_list(msg: Any, _params: Params) -> ParamRequestList:
    _targets(msg)
    return ParamRequestList(sender(msg))


def check_param_request_read(msg: Any, params: Params) -> ParamRequestRead:
    _targets(msg)
    index = sint(msg, "param_index", 16)
    names = params.names
    if index >= 0:
        if index >= len(names):
            raise Bad(
                "param_index",
                "range",
                f"param index {index} out of range 0..{len(names) - 1}",
                prefix="",
            )
        return ParamRequestRead(sender(msg), names[index])
    if index != -1:
        raise Bad("param_index", "range", f"param index {index} is not -1 or 0..{len(names) - 1}")
    return ParamRequestRead(sender(msg), _known_name(msg, params))


def _known_name(msg: Any, params: Params) -> str:
    name = chars(msg, "param_id", 16)
    if name not in params:
        raise Bad("param_id", "unknown", f"{name}: no such parameter", prefix="")
    return name


def check_param_set(msg: Any, params: Params) -> ParamSet:
    _targets(msg)
    name = _known_name(msg, params)
    param_type = uint(msg, "param_type", 8)
    if param_type not in (REAL32, 0):
        # 0 is what some tools send; every other type would be a different encoding.
        text = f"{name}: param_type {param_type} refused, send REAL32 (9)"
        raise Bad(name, "param_type", text, prefix="")
    value = getattr(msg, "param_value", None)
    spec = params.spec(name)
    real(value, name, prefix="")  # type, NaN, infinities; the spec says the rest
    reason = spec.check(float(value))  # type: ignore[arg-type]
    if reason is not None:
        kind = "range" if not spec.lo <= value <= spec.hi else "fraction"  # type: ignore[operator]
        raise Bad(name, kind, reason, prefix="")
    return ParamSet(sender(msg), name, float(value))  # type: ignore[arg-type]


def check_position_target(msg: Any, _params: Params) -> PositionTarget:
    uint(msg, "time_boot_ms", 32)
    _targets(msg)
    frame = uint(msg, "coordinate_frame", 8)
    mask = uint(msg, "type_mask", 16)
    lat_int, lon_int = sint(msg, "lat_int", 32), sint(msg, "lon_int", 32)
    floats = {f: real(getattr(msg, f, None), f, nan=True) for f in _TARGET_FLOATS}
    if not mask & IGNORE_POSITION:
        if frame not in GLOBAL_FRAMES:
            raise Bad("coordinate_frame", "value", f"frame {frame} has no latitude/longitude")
        lat = real(lat_int / _DEG_E7, "lat_int", -90.0, 90.0, unit="deg")
        lon = real(lon_int / _DEG_E7, "lon_int", -180.0, 180.0, unit="deg")
        if lat == 0.0 and lon == 0.0:
            raise Bad("lat_int", "unset", "position 0, 0 (unset)")
        speed = None
        if not mask & IGNORE_VELOCITY:
            speed = _speed(floats) or None  # a zero velocity keeps the current speed
        return PositionTarget(sender(msg), lat, lon, speed, None)
    if not mask & IGNORE_VELOCITY:
        # A velocity vector is a heading (its direction, NED) and a speed.
        speed = _speed(floats)
        yaw = math.atan2(floats["vy"], floats["vx"])
        return PositionTarget(sender(msg), None, None, speed, yaw)
    if not mask & IGNORE_YAW:
        yaw = real(floats["yaw"], "yaw", -math.tau, math.tau, unit="rad")
        return PositionTarget(sender(msg), None, None, 0.0, yaw)
    raise Bad("type_mask", "value", f"type_mask 0x{mask:04x}: no position, velocity or yaw in it")


_TARGET_FLOATS = ("alt", "vx", "vy", "vz", "afx", "afy", "afz", "yaw", "yaw_rate")


def _speed(floats: dict[str, float]) -> float:
    vx = real(floats["vx"], "vx", unit="m/s")
    vy = real(floats["vy"], "vy", unit="m/s")
    return real(math.hypot(vx, vy), "vx", 0.0, MAX_SPEED_MPS, unit="m/s")


def _axis(msg: Any, field: str) -> float:
    value = sint(msg, field, 16)
    if value == UNUSED_AXIS:
        return 0.0
    if not -AXIS_FULL <= value <= AXIS_FULL:
        raise Bad(field, "range", f"{field} {value} outside -{AXIS_FULL}..{AXIS_FULL}")
    return value / AXIS_FULL


def check_manual_control(msg: Any, _params: Params) -> ManualControl:
    target = uint(msg, "target", 8)
    x, y, z, r = (_axis(msg, field) for field in ("x", "y", "z", "r"))
    buttons = uint(msg, "buttons", 16)
    # The extensions are not used, but a message is either checked whole or refused.
    for field in ("buttons2",):
        uint(msg, field, 16)
    uint(msg, "enabled_extensions", 8)
    for field in ("s", "t", "aux1", "aux2", "aux3", "aux4", "aux5", "aux6"):
        sint(msg, field, 16)
    return ManualControl(sender(msg), target, x, y, z, r, buttons)


RC_PWM_VALID = (800, 2200)  # ArduPilot's RC_MIN_LIMIT_PWM .. RC_MAX_LIMIT_PWM
RC_IGNORE = 0xFFFF
RC_RELEASE_HIGH = 0xFFFE  # channels 9..18: UINT16_MAX - 1 releases, 0 is "ignore"
RC_LOW_CHANNELS = 8


def check_rc_override(msg: Any, _params: Params) -> RcOverride:
    _targets(msg)
    lo, hi = RC_PWM_VALID
    channels: list[int | None] = []
    for channel in range(1, 19):
        field = f"chan{channel}_raw"
        value = uint(msg, field, 16)
        if channel <= RC_LOW_CHANNELS:
            if value == RC_IGNORE:
                channels.append(None)
                continue
            if value == 0:
                channels.append(0)  # released back to the radio
                continue
        elif value in (0, RC_IGNORE, RC_RELEASE_HIGH):
            continue
        if not lo <= value <= hi:
            sentinels = "0 releases, 65535 ignores" if channel <= RC_LOW_CHANNELS else (
                "0 and 65535 ignore, 65534 releases"
            )
            raise Bad(field, "range", f"{field} {value} outside {lo}..{hi} ({sentinels})")
        if channel <= RC_LOW_CHANNELS:
            channels.append(value)
    return RcOverride(sender(msg), tuple(channels))


SIGNING_KEY_LEN = 32


def check_setup_signing(msg: Any, _params: Params) -> SetupSigning:
    _targets(msg)
    key = payload(msg, "secret_key", SIGNING_KEY_LEN)
    timestamp = uint(msg, "initial_timestamp", 64)
    return SetupSigning(sender(msg), key, timestamp)


def check_timesync(msg: Any, _params: Params) -> Timesync:
    return Timesync(sender(msg), sint(msg, "tc1", 64), sint(msg, "ts1", 64))


def check_request_data_stream(msg: Any, _params: Params) -> DataStreamRequest:
    _targets(msg)
    stream_id = uint(msg, "req_stream_id", 8)
    rate_hz = uint(msg, "req_message_rate", 16)
    start = uint(msg, "start_stop", 8)
    if start > 1:
        raise Bad("start_stop", "value", f"start_stop {start} is not 0 or 1")
    return DataStreamRequest(sender(msg), stream_id, rate_hz, bool(start))


def check_ftp(msg: Any, _params: Params) -> FtpRequest:
    uint(msg, "target_network", 8)
    _targets(msg)
    return FtpRequest(sender(msg), payload(msg, "payload", FTP_PAYLOAD_LEN))


Checker = Callable[[Any, Params], object]

CHECKERS: dict[int, Checker] = {
    mav.MAVLINK_MSG_ID_HEARTBEAT: check_heartbeat,
    mav.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: check_param_request_list,
    mav.MAVLINK_MSG_ID_PARAM_REQUEST_READ: check_param_request_read,
    mav.MAVLINK_MSG_ID_PARAM_SET: check_param_set,
    mav.MAVLINK_MSG_ID_MISSION_COUNT: mission.check_count,
    mav.MAVLINK_MSG_ID_MISSION_ITEM_INT: mission.check_item_int,
    mav.MAVLINK_MSG_ID_MISSION_ITEM: mission.check_item_legacy,
    mav.MAVLINK_MSG_ID_MISSION_REQUEST_LIST: mission.check_request_list,
    mav.MAVLINK_MSG_ID_MISSION_REQUEST_INT: mission.check_request,
    mav.MAVLINK_MSG_ID_MISSION_REQUEST: mission.check_request,
    mav.MAVLINK_MSG_ID_MISSION_ACK: mission.check_ack,
    mav.MAVLINK_MSG_ID_MISSION_CLEAR_ALL: mission.check_clear_all,
    mav.MAVLINK_MSG_ID_MISSION_SET_CURRENT: mission.check_set_current,
    mav.MAVLINK_MSG_ID_COMMAND_LONG: commands.check_command_long,
    mav.MAVLINK_MSG_ID_COMMAND_INT: commands.check_command_int,
    mav.MAVLINK_MSG_ID_SET_MODE: commands.check_set_mode,
    mav.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT: check_position_target,
    mav.MAVLINK_MSG_ID_MANUAL_CONTROL: check_manual_control,
    mav.MAVLINK_MSG_ID_RC_CHANNELS_OVERRIDE: check_rc_override,
    mav.MAVLINK_MSG_ID_SETUP_SIGNING: check_setup_signing,
    mav.MAVLINK_MSG_ID_TIMESYNC: check_timesync,
    mav.MAVLINK_MSG_ID_REQUEST_DATA_STREAM: check_request_data_stream,
    mav.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL: check_ftp,
}


def check(msg: Any, params: Params) -> object | Refusal:
    """The checked value of a message whose id is in CHECKERS, or its refusal."""
    checker = CHECKERS[msg.get_msgId()]
    return checked(msg.get_type(), lambda: checker(msg, params))
