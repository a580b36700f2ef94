"""COMMAND_LONG, COMMAND_INT and SET_MODE checked into a `Command`, each parameter per command.

`RULES` says, for every command the vehicle runs, what each of param1..param4
and the position must be; a command not in it is answered UNSUPPORTED by the
handler and never looked at further. A parameter a command does not use may be
NaN (MAVLink's "not set") or any finite number, never an infinity. The
handlers of `commands.py` then read only values that are in range.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

from autopilot.gcs.fields import Bad, one_of, real, sint, uint, whole
from autopilot.gcs.wire import sender
from autopilot.mission_items import GLOBAL_FRAMES, MAX_SEQ, MAX_SPEED_MPS
from autopilot.mode_numbers import MODE_NAMES, NOT_FLOWN, refusal_of_mode

_DEG_E7 = 1e7
INT32_MAX = 2**31 - 1
MSG_ID_MAX = 2**24 - 1  # MAVLink 2 message ids are 24 bits
ARM_FORCE_CODES = (2989.0, 21196.0)
# Commands that only read: SYSID_ENFORCE lets any system send these.
READ_ONLY_COMMANDS = frozenset(
    {
        mav.MAV_CMD_GET_HOME_POSITION,
        mav.MAV_CMD_GET_MESSAGE_INTERVAL,
        mav.MAV_CMD_REQUEST_MESSAGE,
        mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
        mav.MAV_CMD_DO_SEND_BANNER,
    }
)


@dataclass(frozen=True, slots=True)
class Command:
    """COMMAND_LONG and COMMAND_INT as one checked value; lat/lon in degrees (None when unset).

    `params` are param1..param4 as sent (NaN where the command leaves one unset).
    """

    command: int
    params: tuple[float, float, float, float]
    lat_deg: float | None
    lon_deg: float | None
    alt: float
    target: tuple[int, int]  # who asked, where the ACK is addressed


# A rule checks one parameter (its value, its name "param1".."param4") and may raise Bad.
Rule = Callable[[float, str], None]


def unused(value: float, field: str) -> None:
    real(value, field, nan=True)


def whole_in(lo: int, hi: int) -> Rule:
    def rule(value: float, field: str) -> None:
        whole(value, field, lo, hi)

    return rule


def either(*allowed: float) -> Rule:
    def rule(value: float, field: str) -> None:
        one_of(value, field, allowed)

    return rule


def custom_mode_flag(value: float, field: str) -> None:
    base_mode = whole(value, field, 0, 255)
    if not base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        raise Bad(
            field, "value", "only custom (Rover) modes: set MAV_MODE_FLAG_CUSTOM_MODE_ENABLED"
        )


def rover_mode(value: float, field: str) -> None:
    mode = real(value, field)
    if mode not in MODE_NAMES:
        raise Bad(field, "not_flown" if mode in NOT_FLOWN else "value", refusal_of_mode(mode))


def change_speed(value: float, field: str) -> None:
    speed = real(value, field, unit="m/s")
    if not (speed == -1.0 or 0.0 < speed <= MAX_SPEED_MPS):
        raise Bad(field, "range", f"speed {speed:g} m/s outside (0, {MAX_SPEED_MPS:g}] (or -1)")


def reposition_speed(value: float, field: str) -> None:
    speed = real(value, field, nan=True, unit="m/s")
    # NaN, -1 and 0 keep the current speed (MAVLink's "default").
    if not (math.isnan(speed) or speed in (-1.0, 0.0) or 0.0 < speed <= MAX_SPEED_MPS):
        raise Bad(field, "range", f"speed {speed:g} m/s outside (0, {MAX_SPEED_MPS:g}]")


def message_interval(value: float, field: str) -> None:
    interval = real(value, field, unit="us")
    if not (interval in (-1.0, 0.0) or 0.0 < interval <= INT32_MAX):
        raise Bad(field, "range", f"interval {interval:g} us is not -1, 0 or 1..{INT32_MAX}")


@dataclass(frozen=True, slots=True)
class CommandRule:
    params: tuple[Rule, Rule, Rule, Rule] = (unused, unused, unused, unused)
    position: bool = False  # needs a position (param5/6, or x/y)
    position_if: Callable[[tuple[float, ...]], bool] | None = None  # needed when this holds


RULES: dict[int, CommandRule] = {
    mav.MAV_CMD_NAV_RETURN_TO_LAUNCH: CommandRule(),
    mav.MAV_CMD_DO_SET_MODE: CommandRule((custom_mode_flag, rover_mode, unused, unused)),
    mav.MAV_CMD_DO_CHANGE_SPEED: CommandRule((unused, change_speed, unused, unused)),
    # param1 1: home here; 0: at the position given.
    mav.MAV_CMD_DO_SET_HOME: CommandRule(
        (either(0.0, 1.0), unused, unused, unused), position_if=lambda p: p[0] == 0.0
    ),
    mav.MAV_CMD_DO_REPOSITION: CommandRule(
        (reposition_speed, unused, unused, unused), position=True
    ),
    mav.MAV_CMD_DO_SET_MISSION_CURRENT: CommandRule((whole_in(0, MAX_SEQ), unused, unused, unused)),
    mav.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: CommandRule((whole_in(0, 3), unused, unused, unused)),
    mav.MAV_CMD_MISSION_START: CommandRule(),
    mav.MAV_CMD_COMPONENT_ARM_DISARM: CommandRule((either(0.0, 1.0), unused, unused, unused)),
    mav.MAV_CMD_GET_HOME_POSITION: CommandRule(),
    mav.MAV_CMD_GET_MESSAGE_INTERVAL: CommandRule(
        (whole_in(0, MSG_ID_MAX), unused, unused, unused)
    ),
    mav.MAV_CMD_SET_MESSAGE_INTERVAL: CommandRule(
        (whole_in(0, MSG_ID_MAX), message_interval, unused, unused)
    ),
    mav.MAV_CMD_REQUEST_MESSAGE: CommandRule((whole_in(0, MSG_ID_MAX), unused, unused, unused)),
    mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: CommandRule(),
    # param1 the parameter storage action (ArduPilot takes only 2 and 3, a reset); param2
    # (the mission's) and the rest are not read.
    mav.MAV_CMD_PREFLIGHT_STORAGE: CommandRule((whole_in(0, 255), unused, unused, unused)),
    mav.MAV_CMD_DO_SEND_BANNER: CommandRule(),
}


_PARAM_FIELDS = ("param1", "param2", "param3", "param4")


def _params(msg: Any) -> tuple[float, float, float, float]:
    """param1..param4: numbers, NaN allowed (not set), never an infinity."""
    p1, p2, p3, p4 = (real(getattr(msg, f, None), f, nan=True) for f in _PARAM_FIELDS)
    return p1, p2, p3, p4


def _check_params(rule: CommandRule, params: tuple[float, ...]) -> None:
    for index, (check, value) in enumerate(zip(rule.params, params, strict=True)):
        check(value, f"param{index + 1}")


def _position(lat: float, lon: float, lat_field: str, lon_field: str) -> tuple[float, float]:
    real(lat, lat_field, -90.0, 90.0, unit="deg")
    real(lon, lon_field, -180.0, 180.0, unit="deg")
    if lat == 0.0 and lon == 0.0:
        raise Bad(lat_field, "unset", "position 0, 0 (unset)")
    return lat, lon


def _needs_position(rule: CommandRule, params: tuple[float, ...]) -> bool:
    return rule.position or (rule.position_if is not None and rule.position_if(params))


def _unsupported(command: int, msg: Any) -> Command:
    # Answered UNSUPPORTED without reading a parameter: none of them is used.
    nan = math.nan
    return Command(command, (nan, nan, nan, nan), None, None, nan, sender(msg))


def check_command_long(msg: Any, _ctx: Any) -> Command:
    command = uint(msg, "command", 16)
    uint(msg, "confirmation", 8)
    rule = RULES.get(command)
    if rule is None:
        return _unsupported(command, msg)
    params = _params(msg)
    _check_params(rule, params)
    p5, p6, p7 = (real(getattr(msg, f, None), f, nan=True) for f in ("param5", "param6", "param7"))
    lat = lon = None
    if _needs_position(rule, params):
        lat, lon = _position(p5, p6, "param5", "param6")
    return Command(command, params, lat, lon, p7, sender(msg))


def check_command_int(msg: Any, _ctx: Any) -> Command:
    command = uint(msg, "command", 16)
    frame = uint(msg, "frame", 8)
    uint(msg, "current", 8)
    uint(msg, "autocontinue", 8)
    rule = RULES.get(command)
    if rule is None:
        return _unsupported(command, msg)
    params = _params(msg)
    _check_params(rule, params)
    x, y = sint(msg, "x", 32), sint(msg, "y", 32)
    z = real(getattr(msg, "z", None), "z", nan=True)
    lat = lon = None
    if _needs_position(rule, params):
        if frame not in GLOBAL_FRAMES:
            raise Bad("frame", "value", f"frame {frame} has no latitude/longitude")
        if x == INT32_MAX:  # COMMAND_INT's "no position" outside global frames
            raise Bad("x", "unset", "no position given")
        lat, lon = _position(x / _DEG_E7, y / _DEG_E7, "x", "y")
    return Command(command, params, lat, lon, z, sender(msg))


@dataclass(frozen=True, slots=True)
class SetMode:
    """SET_MODE (11): a Rover custom mode."""

    src: tuple[int, int]
    custom_mode: int


def check_set_mode(msg: Any, _ctx: Any) -> SetMode:
    uint(msg, "target_system", 8)
    base_mode = uint(msg, "base_mode", 8)
    if not base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        raise Bad("base_mode", "value", "only custom (Rover) modes")
    custom_mode = uint(msg, "custom_mode", 32)
    if custom_mode not in MODE_NAMES:
        kind = "not_flown" if custom_mode in NOT_FLOWN else "value"
        raise Bad("custom_mode", kind, refusal_of_mode(custom_mode))
    return SetMode(sender(msg), custom_mode)
