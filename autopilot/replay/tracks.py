"""Positions and headings over time, and how two of them are compared.

A re-run keeps its estimate as a `Track` (one point per frame or sensor batch,
on the vehicle clock) and gathers from the same pass the log's own `References`:
the position and heading the vehicle reported (GLOBAL_POSITION_INT, ATTITUDE:
ArduPilot's EKF3 in its logs, our live estimate in ours), its raw GPS fixes
(GPS_RAW_INT, 3D and better), and the simulator's truth where a log has one
(SIMSTATE, which carries no time and is dated when it passes; our simulator's
HIL_STATE_QUATERNION).

The comparison method, one for every pair: at each time of the reference series
where every series compared with it has a value (our estimate, the raw GPS and,
against the truth, the log's estimate: all are judged on the same instants), the
other series is interpolated linearly between its two samples around that time
(headings unwrapped first), and compared only where both of those samples are
within `MAX_BRACKET_S` of it; the log's estimate is a reference only while its own
EKF_STATUS_REPORT says it is one (see `References._log_valid`); the horizontal
distance and the heading difference (wrapped to +-180 deg) give the RMS, the median
and the
largest. Our estimate and the raw GPS are held to the log's estimate by this
same method, so the two figures say which of them is closer to it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from autopilot.types import NavState
from drivers.fc.decode import fields_of
from drivers.geo import LocalFrame
from drivers.hil import euler_from_quaternion
from drivers.mavlink import SPECS_BY_NAME, RawPacket

MAX_BRACKET_S = 1.0
GPS_MIN_FIX = 3  # 3D fixes and better (DGPS, RTK): what the estimator itself accepts
# EKF_STATUS_REPORT flags (MAVLink's ESTIMATOR_STATUS_FLAGS).
EKF_ATTITUDE = 1
EKF_POS_HORIZ_ABS = 16
EKF_CONST_POS_MODE = 128


@dataclass
class Track:
    """Our estimate over the re-run, in the estimator's own local frame."""

    origin: LocalFrame | None = None
    t_usec: list[int] = field(default_factory=list)
    north_m: list[float] = field(default_factory=list)
    east_m: list[float] = field(default_factory=list)
    yaw_rad: list[float] = field(default_factory=list)
    position_std_m: list[float] = field(default_factory=list)

    def append(self, nav: NavState) -> None:
        self.t_usec.append(nav.time_usec)
        self.north_m.append(nav.north_m)
        self.east_m.append(nav.east_m)
        self.yaw_rad.append(nav.yaw_rad)
        self.position_std_m.append(nav.position_std_m)


@dataclass
class Series2D:
    """Positions (lat, lon) or headings over time, as gathered."""

    t_usec: list[int] = field(default_factory=list)
    a: list[float] = field(default_factory=list)  # lat_deg, or yaw_rad
    b: list[float] = field(default_factory=list)  # lon_deg (unused for headings)

    def add(self, t_usec: int, a: float, b: float = 0.0) -> None:
        if math.isfinite(a) and math.isfinite(b):
            self.t_usec.append(t_usec)
            self.a.append(a)
            self.b.append(b)

    def __len__(self) -> int:
        return len(self.t_usec)


def _id(name: str) -> int:
    return SPECS_BY_NAME[name].msgid


_GPI, _ATT, _GPS, _HIL_GPS = (
    _id("GLOBAL_POSITION_INT"),
    _id("ATTITUDE"),
    _id("GPS_RAW_INT"),
    _id("HIL_GPS"),
)
_SIMSTATE, _HSQ = _id("SIMSTATE"), _id("HIL_STATE_QUATERNION")
_EKF_STATUS = _id("EKF_STATUS_REPORT")
VEHICLE_REFERENCES = frozenset({_GPI, _ATT, _GPS, _EKF_STATUS})
SIMULATOR_REFERENCES = frozenset({_HIL_GPS, _HSQ})
TRUTH_REFERENCES = frozenset({_SIMSTATE})


@dataclass
class References:
    log_position: Series2D = field(default_factory=Series2D)
    log_heading: Series2D = field(default_factory=Series2D)
    gps: Series2D = field(default_factory=Series2D)
    sim_gps: Series2D = field(default_factory=Series2D)  # our simulator's HIL_GPS
    truth_position: Series2D = field(default_factory=Series2D)
    truth_heading: Series2D = field(default_factory=Series2D)
    truth_from: str = ""
    ekf_flags: int | None = None  # the log's latest EKF_STATUS_REPORT flags (None: none yet)
    log_excluded: int = 0  # positions and headings logged while the log's filter was not valid

    def take(self, raw: RawPacket, now_usec: int, boot_offset_usec: int = 0) -> None:
        """One reference message; `now_usec` dates one without a time (SIMSTATE), and
        `boot_offset_usec` carries the sender's time since boot onto the re-run's clock."""
        msgid = raw.spec.msgid
        f = fields_of(raw)
        if msgid == _EKF_STATUS:
            self.ekf_flags = int(f["flags"])
        elif msgid in (_GPI, _ATT) and not self._log_valid(msgid):
            self.log_excluded += 1
        elif msgid == _GPI:
            if f["lat"] or f["lon"]:
                t = f["time_boot_ms"] * 1000 + boot_offset_usec
                self.log_position.add(t, f["lat"] * 1e-7, f["lon"] * 1e-7)
        elif msgid == _ATT:
            self.log_heading.add(f["time_boot_ms"] * 1000 + boot_offset_usec, f["yaw"])
        elif msgid == _GPS:
            if f["fix_type"] >= GPS_MIN_FIX:
                self.gps.add(f["time_usec"] + boot_offset_usec, f["lat"] * 1e-7, f["lon"] * 1e-7)
        elif msgid == _HIL_GPS:
            if f["fix_type"] >= GPS_MIN_FIX:
                self.sim_gps.add(f["time_usec"], f["lat"] * 1e-7, f["lon"] * 1e-7)
        elif msgid == _SIMSTATE:
            self.truth_from = "SIMSTATE"
            self.truth_position.add(now_usec, f["lat"] * 1e-7, f["lng"] * 1e-7)
            self.truth_heading.add(now_usec, f["yaw"])
        elif msgid == _HSQ:
            self.truth_from = "HIL_STATE_QUATERNION"
            q = f["attitude_quaternion"]
            yaw = euler_from_quaternion(*(float(x) for x in q))[2]
            t = f["time_usec"]
            self.truth_position.add(t, f["lat"] * 1e-7, f["lon"] * 1e-7)
            self.truth_heading.add(t, yaw)

    def _log_valid(self, msgid: int) -> bool:
        """Whether the log's filter said its position (or attitude) was its own estimate.

        ArduPilot falls back from EKF3 to its DCM (position: the GPS itself) when EKF3 is
        not usable, and EKF3 without GPS holds a constant position: GLOBAL_POSITION_INT is
        then no filter's estimate to be compared with. EKF_STATUS_REPORT says which.
        """
        flags = self.ekf_flags
        if flags is None:
            return True  # a log without the report: every position counts
        if msgid == _ATT:
            return bool(flags & EKF_ATTITUDE)
        return bool(flags & EKF_POS_HORIZ_ABS) and not flags & EKF_CONST_POS_MODE


@dataclass(frozen=True)
class Path2D:
    """A series in one local frame, sorted by time: t (s), north, east (m), yaw (rad,
    unwrapped along the sorted times)."""

    t_s: np.ndarray
    north_m: np.ndarray
    east_m: np.ndarray
    yaw_rad: np.ndarray


def _path(t_usec: list[int], north: Any, east: Any, yaw: Any) -> Path2D:
    t = np.asarray(t_usec, dtype=np.float64) / 1e6
    order = np.argsort(t, kind="stable")
    north, east, yaw = (np.asarray(x, dtype=np.float64) for x in (north, east, yaw))
    return Path2D(t[order], north[order], east[order], np.unwrap(yaw[order]))


def track_path(track: Track) -> Path2D:
    return _path(track.t_usec, track.north_m, track.east_m, track.yaw_rad)


def positions(series: Series2D, frame: LocalFrame) -> Path2D:
    to_ned = frame.to_ned
    ne = np.asarray(
        [to_ned(lat, lon)[:2] for lat, lon in zip(series.a, series.b, strict=True)],
        dtype=np.float64,
    ).reshape(-1, 2)
    return _path(series.t_usec, ne[:, 0], ne[:, 1], np.zeros(len(series)))


def headings(series: Series2D) -> Path2D:
    zeros = np.zeros(len(series))
    return _path(series.t_usec, zeros, zeros, series.a)


def _bracketed(t: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Where both samples of `t` around each time of `at` are within MAX_BRACKET_S of it."""
    if len(t) < 2:
        return np.zeros(len(at), dtype=bool)
    hi = np.minimum(np.searchsorted(t, at, side="left"), len(t) - 1)
    lo = np.maximum(hi - 1, 0)
    exact = t[hi] == at
    inside = (at >= t[0]) & (at <= t[-1])
    close = (at - t[lo] <= MAX_BRACKET_S) & (t[hi] - at <= MAX_BRACKET_S)
    return inside & (close | exact)


def at_common_times(reference: Path2D, *others: Path2D | None) -> Path2D:
    """The reference's samples at the times every one of `others` has a value for."""
    keep = np.ones(len(reference.t_s), dtype=bool)
    for other in others:
        if other is not None:
            keep &= _bracketed(other.t_s, reference.t_s)
    r = reference
    return Path2D(r.t_s[keep], r.north_m[keep], r.east_m[keep], r.yaw_rad[keep])


def position_differences(reference: Path2D, other: Path2D) -> np.ndarray:
    """Horizontal distances at the reference's times (see the module doc), valid ones only."""
    ok = _bracketed(other.t_s, reference.t_s)
    t = reference.t_s[ok]
    n = np.interp(t, other.t_s, other.north_m)
    e = np.interp(t, other.t_s, other.east_m)
    return np.hypot(n - reference.north_m[ok], e - reference.east_m[ok])


def heading_differences_deg(reference: Path2D, other: Path2D) -> np.ndarray:
    ok = _bracketed(other.t_s, reference.t_s)
    yaw = np.interp(reference.t_s[ok], other.t_s, other.yaw_rad)
    diff = np.degrees(yaw - reference.yaw_rad[ok])
    return (diff + 180.0) % 360.0 - 180.0


def versus(
    position_reference: Path2D | None,
    position_other: Path2D | None,
    heading_reference: Path2D | None = None,
    heading_other: Path2D | None = None,
) -> dict[str, Any] | None:
    """The figures of one comparison (CONTRACT.md's keys first), None when nothing compares."""
    if position_reference is None or position_other is None:
        return None
    d = position_differences(position_reference, position_other)
    if not len(d):
        return None
    out: dict[str, Any] = {
        "position_rms_m": _r(np.sqrt(np.mean(d**2))),
        "heading_rms_deg": None,
        "samples": len(d),
        "position_median_m": _r(np.median(d)),
        "position_p95_m": _r(np.percentile(d, 95)),
        "position_max_m": _r(d.max()),
    }
    if heading_reference is not None and heading_other is not None:
        h = heading_differences_deg(heading_reference, heading_other)
        if len(h):
            out["heading_rms_deg"] = _r(np.sqrt(np.mean(h**2)))
            out["heading_median_abs_deg"] = _r(np.median(np.abs(h)))
            out["heading_samples"] = len(h)
    return out


def _r(x: Any, digits: int = 4) -> float | None:
    value = float(x)
    return round(value, digits) if math.isfinite(value) else None
