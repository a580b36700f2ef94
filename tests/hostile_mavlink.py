"""Hostile but well-formed MAVLink messages: extreme values in every field of any message type.

Built from pymavlink's own description of each message (field names, wire
types, array lengths), so a message type added to the ground-station dispatch
is covered the day it is added. Each field draws from its type's extremes (NaN,
±inf, 0, -0, the type's minimum and maximum, the largest and smallest float32,
huge and negative times) or, often enough for the message to reach deeper than
its first check, from values that are plausible for that field name (our
target, a known command, a parameter name, a position near home).

`VALID` holds one well-formed message per handled id (and per command), so a
sweep can set one field at a time to each extreme and be sure the checker
reaches that field. Front ends over the same tables: `sweep` (every field at
every extreme, one at a time), `hostile_strategy` (several fields at once, for
hypothesis) and `random_message` (a seeded `random.Random`, for the fuzz of the
real process).
"""

from __future__ import annotations

import math
import random
from typing import Any

from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mav

from autopilot.gcs.inbound_commands import RULES
from autopilot.mode_numbers import MODE_NAMES
from autopilot.params import PARAMETERS

FLT_MAX = 3.4028234663852886e38
FLT_TINY = 1.401298464324817e-45  # the smallest float32 above zero
HOME_E7 = (379838000, 237275000)

FLOAT_EXTREMES = (
    math.nan, math.inf, -math.inf, 0.0, -0.0, 1.0, -1.0, FLT_MAX, -FLT_MAX, FLT_TINY,
    -FLT_TINY, 1e9, -1e9, 4294967296.0, -4294967296.0, 0.5, 2.0,
)  # fmt: skip
INT_RANGES = {
    "int8_t": (-(2**7), 2**7 - 1),
    "uint8_t": (0, 2**8 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
    "uint64_t": (0, 2**64 - 1),
}
PARAM_NAMES = [spec.name.encode() for spec in PARAMETERS]
COMMANDS = [*RULES, 31000, 0, 65535]

# Values that let a message past its first field, by field name.
PLAUSIBLE: dict[str, list[Any]] = {
    "target_system": [0, 1, 1, 1, 2],
    "target_component": [0, 1, 1, 1, 190],
    "target": [0, 1, 1],
    "target_network": [0],
    "command": COMMANDS,
    "param_id": [*PARAM_NAMES, b"", b"NOT_A_PARAM", b"\xff" * 16, b"WP_SPEED\x00\xff"],
    "param_type": [9, 9, 9, 0, 1, 10, 255],
    "param_value": [0.0, 1.0, 2.0, 0.5, 5.0, 10.0, 255.0, 1.5],
    "param_index": [-1, 0, 1, 40, 1000, -2, 32767, -32768],
    "mission_type": [0, 0, 0, 1, 2, 255, 7],
    "seq": [0, 1, 2, 3, 4, 65535],
    "count": [0, 1, 2, 3, 4, 1000, 1001, 65535],
    "frame": [0, 2, 3, 5, 6, 10, 11, 1, 21, 99, 255],
    "coordinate_frame": [0, 3, 5, 6, 11, 1, 255],
    "current": [0, 1, 2, 3, 255],
    "autocontinue": [0, 1, 2],
    "custom_mode": [*MODE_NAMES, 2, 99, 2**32 - 1],
    "base_mode": [1, 0, 129, 255, 217],
    "type": [6, 1, 11, 0, 255],
    "type_mask": [0b110111111000, 0b110111000111, 0b100111111111, 0xFFFF, 0, 0b110111000000],
    "x": [HOME_E7[0], HOME_E7[0] + 9000, 0, 2**31 - 1, -(2**31), 900000000, 37.98, 95.0],
    "y": [HOME_E7[1], HOME_E7[1] - 9000, 0, 2**31 - 1, -(2**31), 1800000001, 23.72, -190.0],
    "lat_int": [HOME_E7[0], 0, 2**31 - 1, -(2**31), 900000001],
    "lon_int": [HOME_E7[1], 0, 2**31 - 1, -(2**31), -1800000001],
    "param1": [0.0, 1.0, 2.0, 21196.0, 2989.0, 33.0, 148.0, -1.0, 1.5, 65536.0],
    "param2": [0.0, 1.0, 4.0, 10.0, 15.0, 2.0, 5000.0, -1.0, 1e7, 2.5],
    "param5": [37.98, 0.0, 91.0, -1e30],
    "param6": [23.72, 0.0, 181.0, 1e30],
    "req_stream_id": [0, 1, 2, 6, 10, 12, 255],
    "req_message_rate": [0, 1, 10, 50, 1000, 65535],
    "start_stop": [0, 1, 2],
    "tc1": [0, 1, -1, 2**63 - 1, -(2**63)],
    "ts1": [0, 1, -1, 2**63 - 1, -(2**63)],
    "time_boot_ms": [0, 2**32 - 1, 1000],
    "vx": [1.0, 0.0, 5.0, 11.0, -3.0],
    "vy": [0.5, 0.0, -2.0],
    "yaw": [0.0, 1.0, -3.0, 7.0, 100.0],
}


def _field_kinds(msg_class: type[Any]) -> list[tuple[str, str, int]]:
    """(name, wire type, array length) for every constructor argument, in XML order."""
    out = []
    for name, kind in zip(msg_class.fieldnames, msg_class.fieldtypes, strict=True):
        length = msg_class.array_lengths[msg_class.ordered_fieldnames.index(name)]
        out.append((name, kind, length))
    return out


def _fits(kind: str, length: int, value: Any) -> bool:
    """Whether `value` packs into the field (the test sends well-formed packets)."""
    if kind == "char":
        return isinstance(value, bytes) and len(value) <= max(length, 1)
    if kind in ("float", "double"):
        return isinstance(value, float) and (not math.isfinite(value) or abs(value) <= FLT_MAX)
    lo, hi = INT_RANGES[kind]
    return isinstance(value, int) and lo <= value <= hi


def _scalar_strategy(kind: str, length: int) -> st.SearchStrategy[Any]:
    if kind == "char":
        return st.binary(max_size=length) | st.sampled_from(PARAM_NAMES)
    if kind in ("float", "double"):
        return st.sampled_from(FLOAT_EXTREMES) | st.floats(width=32)
    lo, hi = INT_RANGES[kind]
    edges = sorted({lo, hi, 0, 1, lo + 1, hi - 1} | ({-1} if lo < 0 else set()))
    return st.sampled_from(edges) | st.integers(lo, hi)


def _field_strategy(name: str, kind: str, length: int) -> st.SearchStrategy[Any]:
    extreme = _scalar_strategy(kind, length)
    if kind != "char" and length > 1:
        return st.lists(extreme, min_size=length, max_size=length)
    plausible = [v for v in PLAUSIBLE.get(name, []) if _fits(kind, length, v)]
    if plausible:
        return st.sampled_from(plausible) | extreme
    return extreme


@st.composite
def message_strategy(draw: st.DrawFn, msg_id: int, fixed: dict[str, Any] | None = None) -> Any:
    """One message of id `msg_id`, each field extreme or plausible (or as `fixed` says)."""
    msg_class = mav.mavlink_map[msg_id]
    fixed = fixed or {}
    kwargs = {
        name: fixed[name] if name in fixed else draw(_field_strategy(name, kind, length), name)
        for name, kind, length in _field_kinds(msg_class)
    }
    return msg_class(**kwargs)


def random_message(rng: random.Random, msg_id: int) -> Any:
    """The same tables, drawn by a seeded generator (for the fuzz of the process)."""
    msg_class = mav.mavlink_map[msg_id]
    kwargs = {}
    for name, kind, length in _field_kinds(msg_class):
        kwargs[name] = _random_field(rng, name, kind, length)
    return msg_class(**kwargs)


def _random_field(rng: random.Random, name: str, kind: str, length: int) -> Any:
    if kind != "char" and length > 1:
        return [_random_scalar(rng, kind, 0) for _ in range(length)]
    plausible = [v for v in PLAUSIBLE.get(name, []) if _fits(kind, length, v)]
    if plausible and rng.random() < 0.6:
        return rng.choice(plausible)
    return _random_scalar(rng, kind, length)


def _random_scalar(rng: random.Random, kind: str, length: int) -> Any:
    if kind == "char":
        if rng.random() < 0.5:
            return rng.choice(PARAM_NAMES)
        return bytes(rng.randrange(256) for _ in range(rng.randrange(length + 1)))
    if kind in ("float", "double"):
        if rng.random() < 0.7:
            return rng.choice(FLOAT_EXTREMES)
        return rng.uniform(-1e6, 1e6)
    lo, hi = INT_RANGES[kind]
    if rng.random() < 0.5:
        return rng.choice([lo, hi, 0, 1, max(lo, -1)])
    return rng.randint(lo, hi)


def extremes(kind: str, length: int) -> list[Any]:
    """The values that break things: per wire type, and whole arrays of them."""
    if kind == "char":
        return [b"", b"\xff" * length, b"A" * length, b"\x00" * length, b" ", b"WP_SPEED\x00X"]
    if kind not in ("float", "double"):
        lo, hi = INT_RANGES[kind]
        scalar: list[Any] = sorted({lo, hi, 0, 1, lo + 1, hi - 1} | ({-1} if lo < 0 else set()))
    else:
        scalar = list(FLOAT_EXTREMES)
    if length > 1:
        return [[value] * length for value in scalar[:4]]
    return scalar


_HOME_DEG = (HOME_E7[0] / 1e7, HOME_E7[1] / 1e7)
_ITEM = {
    "target_system": 1, "target_component": 1, "seq": 1, "frame": 6, "command": 16,
    "current": 0, "autocontinue": 1, "param1": 0.0, "param2": 0.0, "param3": 0.0,
    "param4": 0.0, "x": HOME_E7[0] + 3600, "y": HOME_E7[1], "z": 0.0, "mission_type": 0,
}  # fmt: skip

# A well-formed message for every id the server handles: what each sweep starts from.
VALID: dict[int, dict[str, Any]] = {
    mav.MAVLINK_MSG_ID_HEARTBEAT: {
        "type": 6, "autopilot": 8, "base_mode": 0, "custom_mode": 0, "system_status": 4,
        "mavlink_version": 3,
    },
    mav.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: {"target_system": 1, "target_component": 1},
    mav.MAVLINK_MSG_ID_PARAM_REQUEST_READ: {
        "target_system": 1, "target_component": 1, "param_id": b"WP_SPEED", "param_index": -1,
    },
    mav.MAVLINK_MSG_ID_PARAM_SET: {
        "target_system": 1, "target_component": 1, "param_id": b"WP_SPEED",
        "param_value": 2.0, "param_type": 9,
    },
    mav.MAVLINK_MSG_ID_MISSION_COUNT: {
        "target_system": 1, "target_component": 1, "count": 3, "mission_type": 0,
    },
    mav.MAVLINK_MSG_ID_MISSION_ITEM_INT: _ITEM,
    mav.MAVLINK_MSG_ID_MISSION_ITEM: {
        **_ITEM, "x": _HOME_DEG[0] + 0.00036, "y": _HOME_DEG[1], "frame": 3,
    },
    mav.MAVLINK_MSG_ID_MISSION_REQUEST_LIST: {
        "target_system": 1, "target_component": 1, "mission_type": 0,
    },
    mav.MAVLINK_MSG_ID_MISSION_REQUEST_INT: {
        "target_system": 1, "target_component": 1, "seq": 1, "mission_type": 0,
    },
    mav.MAVLINK_MSG_ID_MISSION_REQUEST: {
        "target_system": 1, "target_component": 1, "seq": 1, "mission_type": 0,
    },
    mav.MAVLINK_MSG_ID_MISSION_ACK: {
        "target_system": 1, "target_component": 1, "type": 0, "mission_type": 0,
    },
    mav.MAVLINK_MSG_ID_MISSION_CLEAR_ALL: {
        "target_system": 1, "target_component": 1, "mission_type": 0,
    },
    mav.MAVLINK_MSG_ID_MISSION_SET_CURRENT: {"target_system": 1, "target_component": 1, "seq": 1},
    mav.MAVLINK_MSG_ID_COMMAND_LONG: {
        "target_system": 1, "target_component": 1, "command": 410, "confirmation": 0,
        "param1": 0.0, "param2": 0.0, "param3": 0.0, "param4": 0.0, "param5": 0.0,
        "param6": 0.0, "param7": 0.0,
    },
    mav.MAVLINK_MSG_ID_COMMAND_INT: {
        "target_system": 1, "target_component": 1, "frame": 6, "command": 410, "current": 0,
        "autocontinue": 0, "param1": 0.0, "param2": 0.0, "param3": 0.0, "param4": 0.0,
        "x": HOME_E7[0] + 3600, "y": HOME_E7[1], "z": 0.0,
    },
    mav.MAVLINK_MSG_ID_SET_MODE: {"target_system": 1, "base_mode": 1, "custom_mode": 4},
    mav.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT: {
        "time_boot_ms": 0, "target_system": 1, "target_component": 1, "coordinate_frame": 6,
        "type_mask": 0b110111111000, "lat_int": HOME_E7[0] + 3600, "lon_int": HOME_E7[1],
        "alt": 0.0, "vx": 0.0, "vy": 0.0, "vz": 0.0, "afx": 0.0, "afy": 0.0, "afz": 0.0,
        "yaw": 0.0, "yaw_rate": 0.0,
    },
    mav.MAVLINK_MSG_ID_MANUAL_CONTROL: {
        "target": 1, "x": 0, "y": 0, "z": 500, "r": 0, "buttons": 0, "buttons2": 0,
        "enabled_extensions": 0, "s": 0, "t": 0, "aux1": 0, "aux2": 0, "aux3": 0, "aux4": 0,
        "aux5": 0, "aux6": 0,
    },
    mav.MAVLINK_MSG_ID_RC_CHANNELS_OVERRIDE: {
        "target_system": 1, "target_component": 1,
        **{f"chan{c}_raw": 1500 for c in range(1, 9)},
        **{f"chan{c}_raw": 0 for c in range(9, 19)},
    },
    mav.MAVLINK_MSG_ID_SETUP_SIGNING: {
        "target_system": 1, "target_component": 1, "secret_key": [7] * 32,
        "initial_timestamp": 1000,
    },
    mav.MAVLINK_MSG_ID_TIMESYNC: {"tc1": 0, "ts1": 123456789},
    mav.MAVLINK_MSG_ID_REQUEST_DATA_STREAM: {
        "target_system": 1, "target_component": 1, "req_stream_id": 0, "req_message_rate": 4,
        "start_stop": 1,
    },
    mav.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL: {
        "target_network": 0, "target_system": 1, "target_component": 1, "payload": [0] * 251,
    },
}  # fmt: skip

# param1..param4 and the position (param5/6 or x/y) that each command accepts.
_P = (0.0, 0.0, 0.0, 0.0)
VALID_COMMAND_PARAMS: dict[int, tuple[float, ...]] = {
    mav.MAV_CMD_NAV_RETURN_TO_LAUNCH: _P,
    mav.MAV_CMD_DO_SET_MODE: (1.0, 4.0, 0.0, 0.0),
    mav.MAV_CMD_DO_CHANGE_SPEED: (1.0, 2.0, -1.0, 0.0),
    mav.MAV_CMD_DO_SET_HOME: _P,
    mav.MAV_CMD_DO_REPOSITION: (1.5, 0.0, 0.0, math.nan),
    mav.MAV_CMD_DO_SET_MISSION_CURRENT: (1.0, 0.0, 0.0, 0.0),
    mav.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: (1.0, 0.0, 0.0, 0.0),
    mav.MAV_CMD_MISSION_START: _P,
    mav.MAV_CMD_COMPONENT_ARM_DISARM: (1.0, 0.0, 0.0, 0.0),
    mav.MAV_CMD_GET_HOME_POSITION: _P,
    mav.MAV_CMD_GET_MESSAGE_INTERVAL: (30.0, 0.0, 0.0, 0.0),
    mav.MAV_CMD_SET_MESSAGE_INTERVAL: (30.0, 100_000.0, 0.0, 0.0),
    mav.MAV_CMD_REQUEST_MESSAGE: (148.0, 0.0, 0.0, 0.0),
    mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: (1.0, 0.0, 0.0, 0.0),
    mav.MAV_CMD_PREFLIGHT_STORAGE: (2.0, 0.0, 0.0, 0.0),
    mav.MAV_CMD_DO_SEND_BANNER: _P,
}


def valid_fields(msg_id: int, command: int | None = None) -> dict[str, Any]:
    """The well-formed message of `msg_id` (and of `command`, for COMMAND_LONG/INT)."""
    fields = dict(VALID[msg_id])
    if command is not None:
        fields["command"] = command
        params = VALID_COMMAND_PARAMS[command]
        fields.update({f"param{i + 1}": value for i, value in enumerate(params)})
        if "param5" in fields:
            fields.update(param5=_HOME_DEG[0] + 0.00036, param6=_HOME_DEG[1])
    return fields


def sweep(msg_id: int, base: dict[str, Any]) -> list[Any]:
    """The valid message, then each field (but `command`) at each of its extremes in turn."""
    msg_class = mav.mavlink_map[msg_id]
    out = [msg_class(**base)]
    for name, kind, length in _field_kinds(msg_class):
        if name == "command":
            continue
        for value in extremes(kind, length):
            out.append(msg_class(**{**base, name: value}))
    return out


@st.composite
def hostile_strategy(draw: st.DrawFn, msg_id: int, base: dict[str, Any]) -> Any:
    """The valid message with several fields at once set to extremes."""
    msg_class = mav.mavlink_map[msg_id]
    kinds = {name: (kind, length) for name, kind, length in _field_kinds(msg_class)}
    names = sorted(set(kinds) - {"command"})
    chosen = draw(st.lists(st.sampled_from(names), min_size=1, max_size=4, unique=True))
    fields = dict(base)
    for name in chosen:
        fields[name] = draw(st.sampled_from(extremes(*kinds[name])), label=name)
    return msg_class(**fields)
