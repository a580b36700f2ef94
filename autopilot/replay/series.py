"""Time series out of a log, checked and in SI units, for reports (and the re-run's checks).

Each `Series` is one message type's fields over the log's timeline, with the
values MAVLink marks unknown (UINT16_MAX, a position of 0, 0, a fix below 2D)
and anything non-finite turned into NaN, so a plot shows a gap rather than a
spike. Only the vehicle's own messages are taken (a ground station's are not
the vehicle's state); sensor messages (RPM, HIL_GPS) also from our simulator's
component, and ground truth (SIMSTATE, HIL_STATE_QUATERNION) from whichever
non-ground-station source sent it.

Positions go into a local north-east frame around home (the vehicle's
HOME_POSITION, else the mission's item 0, else the first position), with
pymap3d's exact geodetic2ned on whole arrays.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from operator import attrgetter

import numpy as np
import pymap3d

from autopilot.mission_items import (
    DO_CHANGE_SPEED,
    GLOBAL_FRAMES,
    NAV_RETURN_TO_LAUNCH,
    NAV_WAYPOINT,
    MissionItem,
)
from autopilot.replay.index import LogIndex
from autopilot.replay.logged import LOGGED_TYPES, LoggedVehicle
from autopilot.replay.origins import Origins
from autopilot.replay.timeline import Timeline
from drivers.mavlink import MAVLinkMessage

TELEMETRY_TYPES = (
    "GLOBAL_POSITION_INT",
    "GPS_RAW_INT",
    "HIL_GPS",
    "ATTITUDE",
    "VFR_HUD",
    "HIL_ACTUATOR_CONTROLS",
    "SERVO_OUTPUT_RAW",
    "RPM",
    "EKF_STATUS_REPORT",
    "ESTIMATOR_STATUS",
    "GLOBAL_POSITION_INT_COV",
    "NAV_CONTROLLER_OUTPUT",
    "PID_TUNING",
    "MISSION_CURRENT",
    "MISSION_ITEM_REACHED",
)
TRUTH_TYPES = ("SIMSTATE", "HIL_STATE_QUATERNION")
# Measurements the vehicle reports, or our simulator sends it (its own component since 2026).
SENSOR_TYPES = ("RPM", "HIL_GPS")
REPORT_TYPES = tuple(dict.fromkeys(LOGGED_TYPES + TELEMETRY_TYPES + TRUTH_TYPES))
UINT16_UNKNOWN = 65535
_NAV_COMMANDS_END = 100  # MAV_CMD_NAV_* are numbered 16..95


@dataclass(frozen=True)
class Series:
    """One message type's fields over time; `t_s` on the log's timeline."""

    name: str
    t_s: np.ndarray
    values: dict[str, np.ndarray]

    def __len__(self) -> int:
        return len(self.t_s)

    def __getitem__(self, key: str) -> np.ndarray:
        return self.values[key]

    def has(self, key: str) -> bool:
        """Whether `key` holds at least one finite value."""
        column = self.values.get(key)
        return column is not None and bool(np.isfinite(column).any())


@dataclass
class LogSeries:
    """Everything a report draws, from one log."""

    series: dict[str, Series]
    origin: tuple[float, float] | None  # lat, lon of the local frame's origin
    origin_from: str  # which message the origin came from
    mission_ne: np.ndarray  # (n, 2) north, east of the mission's positional items
    mission_seqs: list[int]
    mission_speed_mps: dict[int, float]  # speed in force when heading for seq

    def get(self, name: str) -> Series | None:
        s = self.series.get(name)
        return s if s is not None and len(s) else None


def _column(messages: list[MAVLinkMessage], read: Callable[[MAVLinkMessage], float]) -> np.ndarray:
    return np.asarray([read(m) for m in messages], dtype=np.float64)


def _finite(column: np.ndarray) -> np.ndarray:
    column = column.copy()
    column[~np.isfinite(column)] = np.nan
    return column


def _unknown_to_nan(column: np.ndarray, unknown: float) -> np.ndarray:
    column = column.copy()
    column[column == unknown] = np.nan
    return column


def _lat_lon(lat_e7: np.ndarray, lon_e7: np.ndarray, ok: np.ndarray) -> tuple[np.ndarray, ...]:
    lat, lon = lat_e7 / 1e7, lon_e7 / 1e7
    bad = ~ok | ((lat == 0) & (lon == 0)) | (np.abs(lat) > 90) | (np.abs(lon) > 180)
    lat, lon = lat.copy(), lon.copy()
    lat[bad] = np.nan
    lon[bad] = np.nan
    return lat, lon


def _yaw_from_quaternion(q: Iterable[float]) -> float:
    w, x, y, z = (float(v) for v in q)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _extractors() -> dict[str, Callable[[list[MAVLinkMessage]], dict[str, np.ndarray]]]:
    def gpi(ms: list[MAVLinkMessage]) -> dict[str, np.ndarray]:
        lat, lon = _lat_lon(
            _column(ms, lambda m: m.lat), _column(ms, lambda m: m.lon), np.ones(len(ms), bool)
        )
        vn = _column(ms, lambda m: m.vx) / 100.0
        ve = _column(ms, lambda m: m.vy) / 100.0
        hdg = _unknown_to_nan(_column(ms, lambda m: m.hdg), UINT16_UNKNOWN) / 100.0
        return {"lat_deg": lat, "lon_deg": lon, "speed_mps": np.hypot(vn, ve), "heading_deg": hdg}

    def gps(ms: list[MAVLinkMessage]) -> dict[str, np.ndarray]:
        fix = _column(ms, lambda m: m.fix_type)
        lat, lon = _lat_lon(_column(ms, lambda m: m.lat), _column(ms, lambda m: m.lon), fix >= 2)
        vel = _unknown_to_nan(_column(ms, lambda m: m.vel), UINT16_UNKNOWN) / 100.0
        cog = _unknown_to_nan(_column(ms, lambda m: m.cog), UINT16_UNKNOWN) / 100.0
        eph = _unknown_to_nan(_column(ms, lambda m: m.eph), UINT16_UNKNOWN) / 100.0
        vel[fix < 2] = np.nan
        return {"lat_deg": lat, "lon_deg": lon, "speed_mps": vel, "course_deg": cog, "eph_m": eph}

    def attitude(ms: list[MAVLinkMessage]) -> dict[str, np.ndarray]:
        yaw = _finite(_column(ms, lambda m: m.yaw))
        return {"heading_deg": np.degrees(yaw) % 360.0}

    def vfr(ms: list[MAVLinkMessage]) -> dict[str, np.ndarray]:
        return {
            "groundspeed_mps": _finite(_column(ms, lambda m: m.groundspeed)),
            "throttle_pct": _column(ms, lambda m: m.throttle),
        }

    def actuators(ms: list[MAVLinkMessage]) -> dict[str, np.ndarray]:
        controls = _finite(np.asarray([m.controls[:3] for m in ms], dtype=np.float64))
        return {name: controls[:, i] for i, name in enumerate(("throttle", "nozzle", "bucket"))}

    def servos(ms: list[MAVLinkMessage]) -> dict[str, np.ndarray]:
        return {
            f"servo{i}_us": _unknown_to_nan(_column(ms, attrgetter(f"servo{i}_raw")), 0)
            for i in range(1, 9)
        }

    def rpm(ms: list[MAVLinkMessage]) -> dict[str, np.ndarray]:
        return {
            "rpm1": _finite(_column(ms, lambda m: m.rpm1)),
            "rpm2": _finite(_column(ms, lambda m: m.rpm2)),
        }

    def ekf(ms: list[MAVLinkMessage]) -> dict[str, np.ndarray]:
        return {
            "velocity": _finite(_column(ms, lambda m: m.velocity_variance)),
            "position": _finite(_column(ms, lambda m: m.pos_horiz_variance)),
            "compass": _finite(_column(ms, lambda m: m.compass_variance)),
        }

    def estimator_status(ms: list[MAVLinkMessage]) -> dict[str, np.ndarray]:
        return {"pos_horiz_std_m": _finite(_column(ms, lambda m: m.pos_horiz_accuracy))}

    def gpi_cov(ms: list[MAVLinkMessage]) -> dict[str, np.ndarray]:
        var = _column(ms, lambda m: max(m.covariance[0], m.covariance[7]))
        var[~np.isfinite(var) | (var < 0)] = np.nan
        return {"pos_horiz_std_m": np.sqrt(var)}

    def nav(ms: list[MAVLinkMessage]) -> dict[str, np.ndarray]:
        return {
            "nav_bearing_deg": _column(ms, lambda m: m.nav_bearing) % 360.0,
            "target_bearing_deg": _column(ms, lambda m: m.target_bearing) % 360.0,
            "xtrack_error_m": _finite(_column(ms, lambda m: m.xtrack_error)),
        }

    def pid(ms: list[MAVLinkMessage]) -> dict[str, np.ndarray]:
        out = {"axis": _column(ms, lambda m: m.axis)}
        for key in ("desired", "achieved", "FF", "P", "I", "D"):
            out[key] = _finite(_column(ms, attrgetter(key)))
        return out

    def seq(ms: list[MAVLinkMessage]) -> dict[str, np.ndarray]:
        return {"seq": _column(ms, lambda m: m.seq)}

    def simstate(ms: list[MAVLinkMessage]) -> dict[str, np.ndarray]:
        lat, lon = _lat_lon(
            _column(ms, lambda m: m.lat), _column(ms, lambda m: m.lng), np.ones(len(ms), bool)
        )
        yaw = _finite(_column(ms, lambda m: m.yaw))
        return {"lat_deg": lat, "lon_deg": lon, "heading_deg": np.degrees(yaw) % 360.0}

    def hil_state(ms: list[MAVLinkMessage]) -> dict[str, np.ndarray]:
        lat, lon = _lat_lon(
            _column(ms, lambda m: m.lat), _column(ms, lambda m: m.lon), np.ones(len(ms), bool)
        )
        yaw = _finite(_column(ms, lambda m: _yaw_from_quaternion(m.attitude_quaternion)))
        speed = np.hypot(_column(ms, lambda m: m.vx), _column(ms, lambda m: m.vy)) / 100.0
        return {
            "lat_deg": lat,
            "lon_deg": lon,
            "heading_deg": np.degrees(yaw) % 360.0,
            "speed_mps": speed,
        }

    return {
        "GLOBAL_POSITION_INT": gpi,
        "GPS_RAW_INT": gps,
        "HIL_GPS": gps,
        "ATTITUDE": attitude,
        "VFR_HUD": vfr,
        "HIL_ACTUATOR_CONTROLS": actuators,
        "SERVO_OUTPUT_RAW": servos,
        "RPM": rpm,
        "EKF_STATUS_REPORT": ekf,
        "ESTIMATOR_STATUS": estimator_status,
        "GLOBAL_POSITION_INT_COV": gpi_cov,
        "NAV_CONTROLLER_OUTPUT": nav,
        "PID_TUNING": pid,
        "MISSION_CURRENT": seq,
        "MISSION_ITEM_REACHED": seq,
        "SIMSTATE": simstate,
        "HIL_STATE_QUATERNION": hil_state,
    }


_EXTRACTORS = _extractors()


def extract(
    index: LogIndex, origins: Origins, timeline: Timeline, vehicle: LoggedVehicle
) -> LogSeries:
    """Series of every type in REPORT_TYPES the log has (index it with those decoded)."""
    t = timeline.t_s
    own = vehicle.sysid << 8 | vehicle.compid
    stations = set(origins.ground_stations)
    sensors = {own, *origins.simulators}
    series: dict[str, Series] = {}
    for name, extractor in _EXTRACTORS.items():
        if name in TRUTH_TYPES:
            pairs = [(k, m) for k, m in index.of(name) if _source(m) not in stations]
        elif name in SENSOR_TYPES:
            pairs = [(k, m) for k, m in index.of(name) if _source(m) in sensors]
        else:
            pairs = [(k, m) for k, m in index.of(name) if _source(m) == own]
        if not pairs:
            continue
        records = np.asarray([k for k, _m in pairs], dtype=np.int64)
        series[name] = Series(name, t[records], extractor([m for _k, m in pairs]))
    out = LogSeries(series, None, "", np.zeros((0, 2)), [], {})
    _place(out, vehicle)
    return out


def _place_of(item: MissionItem) -> tuple[float, float]:
    return item.lat_deg, item.lon_deg


def _source(msg: MAVLinkMessage) -> int:
    return int(msg.get_srcSystem()) << 8 | int(msg.get_srcComponent())


def _place(out: LogSeries, vehicle: LoggedVehicle) -> None:
    """Choose the local frame's origin and put every position and the mission in it."""
    mission = vehicle.mission
    if vehicle.home is not None:
        out.origin, out.origin_from = vehicle.home, "HOME_POSITION"
    elif mission is not None and mission.items and _valid(*_place_of(mission.items[0])):
        out.origin, out.origin_from = _place_of(mission.items[0]), "mission item 0"
    else:
        for name in ("GLOBAL_POSITION_INT", "GPS_RAW_INT", "HIL_GPS", *TRUTH_TYPES):
            s = out.get(name)
            if s is not None and s.has("lat_deg"):
                first = int(np.flatnonzero(np.isfinite(s["lat_deg"]))[0])
                out.origin = (float(s["lat_deg"][first]), float(s["lon_deg"][first]))
                out.origin_from = f"the first {name}"
                break
    if out.origin is None:
        return  # no position in this log: the track says so
    lat0, lon0 = out.origin
    for s in out.series.values():
        if "lat_deg" in s.values:
            n, e, _d = pymap3d.geodetic2ned(s["lat_deg"], s["lon_deg"], 0.0, lat0, lon0, 0.0)
            s.values["north_m"], s.values["east_m"] = np.asarray(n), np.asarray(e)
    if mission is None:
        return
    speed = math.nan
    ne: list[tuple[float, float]] = []
    for item in mission.items:
        if item.command == DO_CHANGE_SPEED and math.isfinite(item.param2) and item.param2 > 0:
            speed = float(item.param2)
        if item.seq == 0 or not _positional(item):
            continue
        n, e, _d = pymap3d.geodetic2ned(item.lat_deg, item.lon_deg, 0.0, lat0, lon0, 0.0)
        ne.append((float(n), float(e)))
        out.mission_seqs.append(item.seq)
        out.mission_speed_mps[item.seq] = speed
    out.mission_ne = np.asarray(ne, dtype=np.float64).reshape(-1, 2)


def _valid(lat: float, lon: float) -> bool:
    in_range = math.isfinite(lat) and math.isfinite(lon) and abs(lat) <= 90 and abs(lon) <= 180
    return in_range and (lat, lon) != (0.0, 0.0)


def _positional(item: MissionItem) -> bool:
    """A navigation item with a place (MAV_CMD_NAV_* below 100, not return-to-launch)."""
    nav = NAV_WAYPOINT <= item.command < _NAV_COMMANDS_END and item.command != NAV_RETURN_TO_LAUNCH
    return nav and item.frame in GLOBAL_FRAMES and _valid(item.lat_deg, item.lon_deg)
