"""What the boat keeps between runs, in its state folder (`--state-dir`, default `state/`).

- `params.json`: the parameters a ground station set (PARAM_SET), by name. Only
  those: a value from the command line, the environment or the config file is
  not stored, so editing the config file still takes effect on the next start
  for every parameter the ground station never touched.
- `mission.json`: the last mission accepted (upload or clear), item 0 the home
  slot as uploaded.
- `signing.json`: the MAVLink signing key and its last timestamp
  (`autopilot/signing.py`).

Every write is atomic and keeps the previous copy (`autopilot/storage.py`);
every read is hostile input: a file that does not parse falls back to its
backup, then to nothing, said in one line; an entry that does not fit (an
unknown name, a value outside the range, a mission item that would be refused
on upload) is left out and said.

Parameters at start, highest first (`startup_values`): the command line
(`--param`, `--sysid`), the environment (`JETPILOT_PARAM_NAME`,
`JETPILOT_SYSID`), the stored values, the config file (`[params]`, `[links]
sysid`), the table's defaults.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from autopilot.mission_items import MissionItem, check_item, check_mission
from autopilot.params import Params, ParamSpec
from autopilot.storage import StateWriter, read_with_backup

PARAMS_FILE = "params.json"
MISSION_FILE = "mission.json"
PARAMS_FORMAT = "jetpilot-params"
MISSION_FORMAT = "jetpilot-mission"
FORMAT_VERSION = 1


@dataclass(frozen=True, slots=True)
class ParamLayers:
    """The sources of the parameters at start, each by name; see `startup_values`."""

    config_file: Mapping[str, float] = field(default_factory=dict)
    stored: Mapping[str, float] = field(default_factory=dict)
    environment: Mapping[str, float] = field(default_factory=dict)
    command_line: Mapping[str, float] = field(default_factory=dict)

    def startup_values(self, *, with_stored: bool = True) -> dict[str, float]:
        """Command line > environment > stored > config file (> the table's defaults,
        which are what a name missing here keeps)."""
        values = dict(self.config_file)
        if with_stored:
            values.update(self.stored)
        values.update(self.environment)
        values.update(self.command_line)
        return values

    def origin(self, name: str) -> str:
        """Where the start value of `name` came from, for messages."""
        for label, layer in (
            ("the command line", self.command_line),
            ("the environment", self.environment),
            ("the stored parameters", self.stored),
            ("the config file", self.config_file),
        ):
            if name in layer:
                return label
        return "the defaults"


def _json_object(data: bytes, expected_format: str) -> dict[str, Any]:
    try:
        document = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"not JSON: {exc}") from None
    if not isinstance(document, dict):
        raise ValueError("not a JSON object")
    if document.get("format") != expected_format:
        raise ValueError(f"format is not {expected_format!r}")
    if document.get("version") != FORMAT_VERSION:
        raise ValueError(f"version {document.get('version')!r}, this build reads {FORMAT_VERSION}")
    return document


def parse_params(data: bytes) -> dict[str, Any]:
    """The stored name -> value table, its structure checked (values are judged later)."""
    table = _json_object(data, PARAMS_FORMAT).get("params")
    if not isinstance(table, dict):
        raise ValueError("no params table")
    return table


def encode_params(values: Mapping[str, float]) -> bytes:
    document = {"format": PARAMS_FORMAT, "version": FORMAT_VERSION, "params": dict(values)}
    return (json.dumps(document, indent=1, sort_keys=True) + "\n").encode("utf-8")


_ITEM_FIELDS = (
    "seq", "command", "frame", "param1", "param2", "param3", "param4",
    "lat_deg", "lon_deg", "alt_m", "autocontinue",
)  # fmt: skip
_INT_FIELDS = {"seq", "command", "frame"}


def encode_mission(items: Sequence[MissionItem]) -> bytes:
    """Items as JSON; NaN (MAVLink's "not set") as null, which JSON can hold."""
    rows = []
    for item in items:
        row: dict[str, Any] = {}
        for name in _ITEM_FIELDS:
            value = getattr(item, name)
            row[name] = None if isinstance(value, float) and math.isnan(value) else value
        rows.append(row)
    document = {"format": MISSION_FORMAT, "version": FORMAT_VERSION, "items": rows}
    return (json.dumps(document, indent=1) + "\n").encode("utf-8")


def parse_mission(data: bytes) -> list[MissionItem]:
    """A stored mission, every item judged as an upload would judge it; ValueError if not."""
    rows = _json_object(data, MISSION_FORMAT).get("items")
    if not isinstance(rows, list):
        raise ValueError("no items list")
    items = [_item(index, row) for index, row in enumerate(rows)]
    for item in items:
        problem = check_item(item)
        if problem is not None:
            raise ValueError(problem.text)
    problem = check_mission(items)
    if problem is not None:
        raise ValueError(problem.text)
    return items


def _item(index: int, row: Any) -> MissionItem:
    """One stored item, each field of its JSON type (NaN stored as null)."""
    if not isinstance(row, dict) or set(row) != set(_ITEM_FIELDS):
        raise ValueError(f"item {index}: not an item ({', '.join(_ITEM_FIELDS)})")
    values: dict[str, Any] = {}
    for name in _ITEM_FIELDS:
        value = row[name]
        if name == "autocontinue":
            if not isinstance(value, bool):
                raise ValueError(f"item {index}: autocontinue is not true/false")
        elif name in _INT_FIELDS:
            if isinstance(value, bool) or not isinstance(value, int):
                raise ValueError(f"item {index}: {name} is not an integer")
        elif value is None:
            value = math.nan
        elif isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"item {index}: {name} is not a number")
        else:
            value = float(value)
        values[name] = value
    return MissionItem(**values)


def checked_params(
    table: Mapping[str, Any], specs: Iterable[ParamSpec], where: str
) -> tuple[dict[str, float], list[str]]:
    """The entries a parameter of the table accepts; a line for each one left out."""
    by_name = {spec.name: spec for spec in specs}
    values: dict[str, float] = {}
    notes: list[str] = []
    for name, value in table.items():
        spec = by_name.get(name)
        if spec is None:
            notes.append(f"{where}: {name!r} is not a parameter of this build; left out")
            continue
        if isinstance(value, bool) or not isinstance(value, int | float):
            notes.append(f"{where}: {name} = {value!r} is not a number; left out")
            continue
        reason = spec.check(float(value))
        if reason is not None:
            notes.append(f"{where}: {reason}; left out")
            continue
        values[name] = float(value)
    return values, notes


class StateDir:
    """The state folder: reads at start, writes (atomic, on the writer's thread) after.

    The folder is made on the first write, so a run that changes nothing leaves
    nothing behind.
    """

    def __init__(self, path: str | Path, writer: StateWriter | None = None) -> None:
        self.path = Path(path)
        self._writer = writer if writer is not None else StateWriter()
        self._made = False
        self.notes: list[str] = []  # one line per problem met while reading

    @property
    def writer(self) -> StateWriter:
        return self._writer

    def file(self, name: str) -> Path:
        return self.path / name

    def load_params(self, specs: Iterable[ParamSpec]) -> dict[str, float]:
        path = self.file(PARAMS_FILE)
        loaded = read_with_backup(path, parse_params)
        if loaded.note is not None:
            self.notes.append(loaded.note)
        if loaded.value is None:
            return {}
        where = str(loaded.source)
        values, notes = checked_params(loaded.value, specs, where)
        self.notes.extend(notes)
        return values

    def load_mission(self) -> list[MissionItem]:
        loaded = read_with_backup(self.file(MISSION_FILE), parse_mission)
        if loaded.note is not None:
            self.notes.append(loaded.note)
        return loaded.value or []

    def save(self, name: str, data: bytes, mode: int = 0o644) -> None:
        if not self._made:
            self.path.mkdir(parents=True, exist_ok=True)
            self._made = True
        self._writer.submit(self.file(name), data, mode)

    def save_params(self, values: Mapping[str, float]) -> None:
        self.save(PARAMS_FILE, encode_params(values))

    def save_mission(self, items: Sequence[MissionItem]) -> None:
        self.save(MISSION_FILE, encode_mission(items))

    def take_notes(self) -> list[str]:
        notes, self.notes = self.notes, []
        return notes + self._writer.take_events()

    def close(self) -> None:
        self._writer.close()


class ParamStore:
    """Keeps the ground station's parameter writes in the state folder.

    It observes the live table: every change after start is a ground station's
    (PARAM_SET is the only writer once running) and is stored. `reset()` is
    PREFLIGHT_STORAGE's reset to defaults: the store is emptied at once, the live
    values stay until the next (soft) reboot, as ArduPilot's "reboot board".
    """

    def __init__(self, state: StateDir, params: Params, layers: ParamLayers) -> None:
        self._state = state
        self._params = params
        self.layers = layers
        self.values: dict[str, float] = dict(layers.stored)
        self._quiet = False
        params.observe(self._on_change)

    def _on_change(self, name: str, value: float) -> None:
        if self._quiet:
            return
        self.values[name] = value
        self._state.save_params(self.values)

    def reset(self) -> None:
        self.values = {}
        self._state.save_params(self.values)

    def reload(self) -> list[str]:
        """The values a start would give now (after a reset: without the stored ones),
        applied to the live table without storing them. Returns the names changed."""
        layers = ParamLayers(
            self.layers.config_file, dict(self.values), self.layers.environment,
            self.layers.command_line,
        )  # fmt: skip
        wanted = layers.startup_values()
        changed = []
        self._quiet = True
        try:
            for name in self._params.names:
                value = wanted.get(name, self._params.spec(name).default)
                if self._params[name] != value and self._params.set(name, value) is None:
                    changed.append(name)
        finally:
            self._quiet = False
        self.layers = layers
        return changed

    def close(self) -> None:
        self._params.unobserve(self._on_change)


class BoatState:
    """The StorageApi of the ground-station server: parameters and mission in the state folder."""

    def __init__(self, state: StateDir, params: ParamStore) -> None:
        self.dir = state
        self.params = params

    def reset_params(self) -> str | None:
        self.params.reset()
        return None

    def after_reboot(self) -> list[str]:
        return self.params.reload()

    def mission_stored(self, items: list[MissionItem]) -> None:
        self.dir.save_mission(items)

    def take_notes(self) -> list[str]:
        return self.dir.take_notes()

    def close(self) -> None:
        self.params.close()
        self.dir.close()
