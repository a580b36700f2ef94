"""What a scenario file asks the ground station to do, beyond the simulator's keys.

`sitl.cli.load_scenario` reads what the simulator needs (seed, duration,
home, environment, faults). This module reads the rest, which the scenario
runner acts on as a ground station:

```toml
auto_start_s = 15.0         # arm and engage at this simulated time (default 15)
hold_after_s = 60.0         # after the mission completes, keep watching this long
[params]                    # autopilot parameters for this run
MIS_DONE_BEHAVE = 1
[[mission]]                 # waypoints, metres from home (docs/scenarios.md)
north_m = 60.0
east_m = 0.0
speed_mps = 1.5
[[guided]]                  # or: GUIDED heading holds at given times
at_s = 15.0
heading_deg = 90.0
speed_mps = 1.5
```
A scenario has a mission or guided steps (or both: the steps then interrupt
the mission in GUIDED).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

from drivers.geo import LocalFrame
from drivers.mavlink import MAVLinkMessage
from drivers.tomlconfig import ConfigError, read_toml
from sitl.world import Home

VEHICLE_SYSID = 1
TOP_LEVEL_KEYS = {
    "seed", "duration_s", "home", "environment", "faults", "battery",
    "mission", "guided", "params", "auto_start_s", "hold_after_s", "boat",
}  # fmt: skip
DEFAULT_AUTO_START_S = 15.0
# The mission goes up while the world holds still here: the autopilot's request
# timeouts run on simulated time, which would race a wall-clock ground station.
UPLOAD_AT_S = 0.3


@dataclass(frozen=True)
class Waypoint:
    north_m: float
    east_m: float
    speed_mps: float | None


@dataclass(frozen=True)
class GuidedStep:
    at_s: float
    heading_deg: float
    speed_mps: float


@dataclass(frozen=True)
class Plan:
    waypoints: tuple[Waypoint, ...]
    guided: tuple[GuidedStep, ...]
    params: tuple[tuple[str, float], ...]
    auto_start_s: float
    hold_after_s: float

    @property
    def pause_times_s(self) -> tuple[float, ...]:
        """When the simulator holds still for the ground station to act."""
        times = {self.auto_start_s, *(step.at_s for step in self.guided)}
        if self.waypoints:
            times.add(UPLOAD_AT_S)
        return tuple(sorted(times))


def _number(value: Any, where: str, lo: float = -math.inf, hi: float = math.inf) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"{where}: must be a number, got {value!r}")
    if not lo <= value <= hi:
        raise ConfigError(f"{where}: must be in [{lo:g}, {hi:g}], got {value}")
    return float(value)


def _tables(data: dict[str, Any], key: str, path: Path) -> list[dict[str, Any]]:
    entries = data.get(key, [])
    if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
        raise ConfigError(f"{path}: {key}: must be an array of tables ([[{key}]])")
    return entries


def _only(entry: dict[str, Any], keys: set[str], where: str) -> None:
    unknown = sorted(set(entry) - keys)
    if unknown:
        raise ConfigError(f"{where}.{unknown[0]}: unknown key")


def load_plan(path: str | Path) -> Plan:
    path = Path(path)
    data = read_toml(path)
    unknown = sorted(set(data) - TOP_LEVEL_KEYS)
    if unknown:
        raise ConfigError(f"{path}: {unknown[0]}: unknown key")
    waypoints = []
    for i, entry in enumerate(_tables(data, "mission", path)):
        where = f"{path}: mission[{i}]"
        _only(entry, {"north_m", "east_m", "speed_mps"}, where)
        for key in ("north_m", "east_m"):
            if key not in entry:
                raise ConfigError(f"{where}.{key}: missing")
        speed = entry.get("speed_mps")
        waypoints.append(
            Waypoint(
                _number(entry["north_m"], f"{where}.north_m", -10_000, 10_000),
                _number(entry["east_m"], f"{where}.east_m", -10_000, 10_000),
                None if speed is None else _number(speed, f"{where}.speed_mps", 0.05, 10.0),
            )
        )
    guided = []
    for i, entry in enumerate(_tables(data, "guided", path)):
        where = f"{path}: guided[{i}]"
        _only(entry, {"at_s", "heading_deg", "speed_mps"}, where)
        for key in ("at_s", "heading_deg", "speed_mps"):
            if key not in entry:
                raise ConfigError(f"{where}.{key}: missing")
        guided.append(
            GuidedStep(
                _number(entry["at_s"], f"{where}.at_s", 0.0),
                _number(entry["heading_deg"], f"{where}.heading_deg", -360.0, 360.0),
                _number(entry["speed_mps"], f"{where}.speed_mps", 0.0, 10.0),
            )
        )
    if not waypoints and not guided:
        raise ConfigError(f"{path}: needs [[mission]] waypoints or [[guided]] steps")
    params_table = data.get("params", {})
    if not isinstance(params_table, dict):
        raise ConfigError(f"{path}: params: must be a table of NAME = value")
    params = tuple(
        (str(name), _number(value, f"{path}: params.{name}"))
        for name, value in params_table.items()
    )
    auto_start = _number(
        data.get("auto_start_s", DEFAULT_AUTO_START_S), f"{path}: auto_start_s", 1.0
    )
    if any(step.at_s < auto_start for step in guided):
        raise ConfigError(f"{path}: guided: every at_s must be >= auto_start_s ({auto_start:g})")
    hold_after = _number(data.get("hold_after_s", 0.0), f"{path}: hold_after_s", 0.0)
    return Plan(
        tuple(waypoints),
        tuple(sorted(guided, key=lambda g: g.at_s)),
        params,
        auto_start,
        hold_after,
    )


def mission_items(home: Home, waypoints: Sequence[Waypoint]) -> list[MAVLinkMessage]:
    """MISSION_ITEM_INTs: home at 0 (ArduPilot's rule), a DO_CHANGE_SPEED before a leg's speed."""
    frame = LocalFrame(home.lat_deg, home.lon_deg)
    items: list[MAVLinkMessage] = []

    def add(
        command: int, mav_frame: int, params: tuple[float, ...], lat: float, lon: float
    ) -> None:
        items.append(
            mav.MAVLink_mission_item_int_message(
                VEHICLE_SYSID,
                1,
                len(items),
                mav_frame,
                command,
                0,
                1,
                *params,
                round(lat * 1e7),
                round(lon * 1e7),
                0.0,
                mav.MAV_MISSION_TYPE_MISSION,
            )
        )

    add(mav.MAV_CMD_NAV_WAYPOINT, mav.MAV_FRAME_GLOBAL, (0, 0, 0, 0), home.lat_deg, home.lon_deg)
    for wp in waypoints:
        if wp.speed_mps is not None:
            add(mav.MAV_CMD_DO_CHANGE_SPEED, mav.MAV_FRAME_MISSION, (1, wp.speed_mps, -1, 0), 0, 0)
        lat, lon, _ = frame.to_geodetic(wp.north_m, wp.east_m)
        add(mav.MAV_CMD_NAV_WAYPOINT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, (0, 0, 0, 0), lat, lon)
    return items
