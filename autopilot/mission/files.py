"""Mission files: QGroundControl's and Mission Planner's "QGC WPL 110" text, and QGC's `.plan`.

Both hold the mission as the vehicle does, item 0 being home (ArduPilot's
convention); a `.plan` keeps home apart (`plannedHomePosition`) and numbers its
items from 1, which are the same sequence numbers.

A file is outside input: every line, field and number is checked here, and a
file that cannot be flown as written is refused with one line that names the
file, the line or item, and what is wrong (`MissionFileError`). What the vehicle
thinks of a well-formed mission (a command it does not fly) is the vehicle's to
say, on upload.

Written files, precision and the round trip. The wire carries the parameters as
32-bit floats and global positions as integers of 1e-7 degree. A file is written
in Mission Planner's layout (tab-separated; parameters and positions with 8
decimals, altitude with 6), each float32 parameter written as the shortest
decimal that reads back to the same float32 (0.3, not 0.30000001): so a file
this tool wrote, or any file whose numbers fit the wire (7 decimals of a degree,
about 7 significant digits of a parameter), comes back from the vehicle byte for
byte. The `current` column is written 1 for home and 0 elsewhere, as both ground
stations write it; on upload it is not sent (the vehicle keeps its own current
item). pymavlink's `mavwp` reads WPL but writes 6 decimals of a degree (11 cm),
so it cannot give the round trip back, and it checks no value.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from autopilot.mission_items import GLOBAL_FRAMES, MAX_SEQ, MissionItem
from drivers.errors import JetpilotError

WPL_HEADER = "QGC WPL 110"
MAX_FILE_BYTES = 16 << 20  # far more than 65,536 items take
DO_JUMP = 177
MAV_TYPE_SURFACE_BOAT = 11
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_FRAME_GLOBAL = 0
# QGroundControl's AltitudeMode of a SimpleItem, by the item's frame.
_ALTITUDE_MODE = {0: 2, 3: 1, 10: 4}  # AMSL, relative, terrain frame
PLAN_CRUISE_SPEED_MPS = 1.5  # WP_SPEED's default: QGroundControl plans with it


class MissionFileError(JetpilotError, ValueError):
    """A mission file that cannot be read or written; the message is one line."""


# --- reading ----------------------------------------------------------------------------------


def read_mission(path: str | Path) -> list[MissionItem]:
    """The items of a WPL or `.plan` file (chosen by its content), item 0 home."""
    p = Path(path)
    text = _read_text(p)
    if text.lstrip().startswith("{"):
        return parse_plan(text, str(p))
    return parse_wpl(text, str(p))


def _read_text(p: Path) -> str:
    try:
        with p.open("rb") as f:
            data = f.read(MAX_FILE_BYTES + 1)
    except FileNotFoundError:
        raise MissionFileError(f"{p}: no such file") from None
    except IsADirectoryError:
        raise MissionFileError(f"{p}: is a folder, not a mission file") from None
    except OSError as exc:
        raise MissionFileError(f"{p}: cannot read: {exc.strerror}") from None
    if len(data) > MAX_FILE_BYTES:
        raise MissionFileError(f"{p}: larger than {MAX_FILE_BYTES >> 20} MiB: not a mission")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise MissionFileError(f"{p}: not UTF-8 text (byte {exc.start})") from None


def parse_wpl(text: str, where: str = "mission") -> list[MissionItem]:
    lines = text.splitlines()
    if not lines or lines[0].strip() != WPL_HEADER:
        first = lines[0].strip()[:40] if lines else ""
        raise MissionFileError(
            f"{where}: line 1: expected {WPL_HEADER!r} (or a QGroundControl .plan), got {first!r}"
        )
    items: list[MissionItem] = []
    for number, line in enumerate(lines[1:], start=2):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        fields = line.split()
        at = f"{where}: line {number}"
        if len(fields) != 12:
            raise MissionFileError(f"{at}: {len(fields)} fields, a WPL 110 item has 12")
        seq = _int(fields[0], at, "seq", 0, MAX_SEQ)
        _int(fields[1], at, "current", 0, 1)
        frame = _int(fields[2], at, "frame", 0, 255)
        command = _int(fields[3], at, "command", 0, 65535)
        params = [_float(fields[4 + k], at, f"param{k + 1}") for k in range(7)]
        autocontinue = _int(fields[11], at, "autocontinue", 0, 1)
        if seq != len(items):
            raise MissionFileError(f"{at}: seq {seq}, expected {len(items)} (in order from 0)")
        items.append(_item(seq, frame, command, params, bool(autocontinue), at))
    if not items:
        raise MissionFileError(f"{where}: no items (not even home, item 0)")
    return items


def parse_plan(text: str, where: str = "mission") -> list[MissionItem]:
    try:
        plan = json.loads(text)
    except json.JSONDecodeError as exc:
        raise MissionFileError(f"{where}: invalid JSON at line {exc.lineno}: {exc.msg}") from None
    except RecursionError:
        raise MissionFileError(f"{where}: invalid JSON: nested too deeply") from None
    if not isinstance(plan, dict) or plan.get("fileType") != "Plan":
        raise MissionFileError(f'{where}: not a QGroundControl plan (no "fileType": "Plan")')
    mission = plan.get("mission")
    if not isinstance(mission, dict):
        raise MissionFileError(f'{where}: "mission": must be an object')
    home = mission.get("plannedHomePosition")
    if not (isinstance(home, list) and len(home) == 3 and all(_is_number(v) for v in home)):
        raise MissionFileError(f'{where}: "plannedHomePosition": must be [lat, lon, alt]')
    entries = mission.get("items")
    if not isinstance(entries, list):
        raise MissionFileError(f'{where}: "mission.items": must be a list')
    raw: list[tuple[int, int, int, list[float], bool, Any]] = []
    jump_ids: dict[int, int] = {}
    for seq, entry in enumerate(entries, start=1):
        at = f"{where}: item {seq}"
        if not isinstance(entry, dict):
            raise MissionFileError(f"{at}: must be an object")
        kind = entry.get("type")
        if kind != "SimpleItem":
            complex_type = entry.get("complexItemType", kind)
            raise MissionFileError(
                f"{at}: a {complex_type!s} item cannot be uploaded as it is; only SimpleItem "
                "(convert it to waypoints in QGroundControl first)"
            )
        command = _json_int(entry.get("command"), at, "command", 0, 65535)
        frame = _json_int(entry.get("frame"), at, "frame", 0, 255)
        params_in = entry.get("params")
        if not (isinstance(params_in, list) and len(params_in) == 7):
            raise MissionFileError(f'{at}: "params": must be a list of 7 numbers or null')
        params = []
        for k, value in enumerate(params_in):
            if value is None:
                params.append(math.nan)  # QGroundControl writes NaN ("not set") as null
            elif _is_number(value):
                params.append(float(value))
            else:
                raise MissionFileError(f"{at}: param{k + 1}: {value!r} is not a number")
        auto = entry.get("autoContinue", True)
        if not isinstance(auto, bool):
            raise MissionFileError(f'{at}: "autoContinue": must be true or false')
        jump_id = entry.get("doJumpId", seq)
        if _is_number(jump_id) and jump_id == int(jump_id):
            jump_ids[int(jump_id)] = seq
        raw.append((seq, frame, command, params, auto, at))
    items = [_item(0, MAV_FRAME_GLOBAL, 16, [0.0, 0.0, 0.0, 0.0, *map(float, home)], True,
                   f"{where}: plannedHomePosition")]  # fmt: skip
    for seq, frame, command, params, auto, at in raw:
        if command == DO_JUMP and _is_number(params[0]):
            # A .plan's jump names its target's doJumpId; the vehicle wants the target's seq.
            target = jump_ids.get(int(params[0])) if params[0] == int(params[0]) else None
            if target is None:
                raise MissionFileError(f"{at}: DO_JUMP to doJumpId {params[0]:g}: no such item")
            params[0] = float(target)
        items.append(_item(seq, frame, command, params, auto, at))
    return items


def _item(
    seq: int, frame: int, command: int, params: list[float], auto: bool, at: str
) -> MissionItem:
    p1, p2, p3, p4, x, y, z = params
    for value, name in ((p1, "param1"), (p2, "param2"), (p3, "param3"), (p4, "param4"),
                        (z, "altitude")):  # fmt: skip
        if math.isinf(value) or abs(value) > 3.4e38:
            raise MissionFileError(f"{at}: {name} {value:g} does not fit a float32")
    if frame in GLOBAL_FRAMES:
        if not (math.isfinite(x) and -90.0 <= x <= 90.0):
            raise MissionFileError(f"{at}: latitude {x:g} outside -90..90")
        if not (math.isfinite(y) and -180.0 <= y <= 180.0):
            raise MissionFileError(f"{at}: longitude {y:g} outside -180..180")
    else:
        for value, name in ((x, "x"), (y, "y")):
            if not (math.isfinite(value) and value == int(value) and abs(value) < 2**31):
                raise MissionFileError(
                    f"{at}: {name} {value:g}: frame {frame} carries a whole int32 there"
                )
    return MissionItem(seq, command, frame, p1, p2, p3, p4, x, y, z, auto)


def _int(text: str, at: str, name: str, lo: int, hi: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise MissionFileError(f"{at}: {name} {text!r} is not a whole number") from None
    if not lo <= value <= hi:
        raise MissionFileError(f"{at}: {name} {value} outside {lo}..{hi}")
    return value


def _float(text: str, at: str, name: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise MissionFileError(f"{at}: {name} {text!r} is not a number") from None


def _json_int(value: Any, at: str, name: str, lo: int, hi: int) -> int:
    if not (_is_number(value) and value == int(value) and lo <= value <= hi):
        raise MissionFileError(f'{at}: "{name}": {value!r} is not a whole number {lo}..{hi}')
    return int(value)


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


# --- writing ----------------------------------------------------------------------------------


def write_mission(path: str | Path, items: Sequence[MissionItem]) -> str:
    """Write `items` (item 0 home) as a `.plan` when the name ends so, else as WPL; atomic.

    Returns the format written ("plan" or "wpl").
    """
    p = Path(path)
    kind = "plan" if p.suffix.lower() == ".plan" else "wpl"
    text = format_plan(items) if kind == "plan" else format_wpl(items)
    _write_atomic(p, text)
    return kind


def format_wpl(items: Sequence[MissionItem]) -> str:
    lines = [WPL_HEADER]
    for item in items:
        # Degrees to 1e-7 (the wire's), or a frame's whole numbers: 8 decimals hold both.
        x, y = f"{item.lat_deg:.8f}", f"{item.lon_deg:.8f}"
        lines.append("\t".join((
            str(item.seq), "1" if item.seq == 0 else "0", str(item.frame), str(item.command),
            *(_param(v) for v in (item.param1, item.param2, item.param3, item.param4)),
            x, y, _param(item.alt_m, decimals=6), "1" if item.autocontinue else "0",
        )))  # fmt: skip
    return "\n".join(lines) + "\n"


def format_plan(items: Sequence[MissionItem]) -> str:
    if not items:
        raise MissionFileError("a mission to write needs home, item 0")
    home = items[0]
    entries = []
    for item in items[1:]:
        params = [_plan_number(v) for v in (item.param1, item.param2, item.param3, item.param4)]
        if item.frame in GLOBAL_FRAMES:
            params += [item.lat_deg, item.lon_deg, _plan_number(item.alt_m)]
        else:
            params += [int(item.lat_deg), int(item.lon_deg), _plan_number(item.alt_m)]
        entry: dict[str, Any] = {
            "autoContinue": item.autocontinue,
            "command": item.command,
            "doJumpId": item.seq,  # = seq: a jump's target keeps its number
            "frame": item.frame,
            "params": params,
            "type": "SimpleItem",
        }
        if item.frame in _ALTITUDE_MODE:
            entry |= {"AMSLAltAboveTerrain": None, "Altitude": _plan_number(item.alt_m),
                      "AltitudeMode": _ALTITUDE_MODE[item.frame]}  # fmt: skip
        entries.append(dict(sorted(entry.items())))
    plan = {
        "fileType": "Plan",
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "groundStation": "jetpilot",
        "mission": {
            "cruiseSpeed": PLAN_CRUISE_SPEED_MPS,
            "firmwareType": MAV_AUTOPILOT_ARDUPILOTMEGA,
            "globalPlanAltitudeMode": 1,
            "hoverSpeed": PLAN_CRUISE_SPEED_MPS,
            "items": entries,
            "plannedHomePosition": [home.lat_deg, home.lon_deg, _plan_number(home.alt_m)],
            "vehicleType": MAV_TYPE_SURFACE_BOAT,
            "version": 2,
        },
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }
    return json.dumps(plan, indent=4, allow_nan=False) + "\n"


def _param(value: float, decimals: int = 8) -> str:
    """A float32 of the wire as its shortest decimal, in the file's fixed layout."""
    if math.isnan(value):
        return "nan"
    shortest = float(np.format_float_positional(np.float32(value), unique=True, trim="-"))
    return f"{shortest:.{decimals}f}"


def _plan_number(value: float) -> float | None:
    """A float32 parameter as JSON: its shortest decimal; NaN as null, as QGroundControl."""
    if math.isnan(value):
        return None
    number = float(np.format_float_positional(np.float32(value), unique=True, trim="-"))
    return int(number) if number == int(number) else number


def _write_atomic(path: Path, text: str) -> None:
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise MissionFileError(f"{path}: folder {folder} does not exist")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=folder)
        try:
            with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as f:
                f.write(text)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    except OSError as exc:
        raise MissionFileError(f"{path}: cannot write: {exc.strerror}") from None
