"""How well a run went, measured against the simulator's ground truth.

Pure functions over arrays: the truth CSV the simulator writes at every
physics step, and the estimates the autopilot sent to its ground station.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class Truth:
    time_usec: np.ndarray
    north_m: np.ndarray
    east_m: np.ndarray
    yaw_rad: np.ndarray

    def at(self, time_usec: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Truth interpolated at the given times (yaw through its unit vector)."""
        t = self.time_usec
        n = np.interp(time_usec, t, self.north_m)
        e = np.interp(time_usec, t, self.east_m)
        c = np.interp(time_usec, t, np.cos(self.yaw_rad))
        s = np.interp(time_usec, t, np.sin(self.yaw_rad))
        return n, e, np.arctan2(s, c)


def read_truth(path: str | Path) -> Truth:
    data = np.genfromtxt(path, delimiter=",", names=True)
    return Truth(
        time_usec=np.asarray(data["time_usec"], dtype=float),
        north_m=np.asarray(data["north_m"]),
        east_m=np.asarray(data["east_m"]),
        yaw_rad=np.asarray(data["yaw_rad"]),
    )


def cross_track(
    north: np.ndarray,
    east: np.ndarray,
    start: tuple[float, float],
    end: tuple[float, float],
) -> np.ndarray:
    """Signed distance of each point from the straight line start -> end (right positive)."""
    dn, de = end[0] - start[0], end[1] - start[1]
    length = math.hypot(dn, de)
    if length == 0.0:
        return np.hypot(north - start[0], east - start[1])
    return ((east - start[1]) * dn - (north - start[0]) * de) / length


@dataclass(frozen=True)
class LegSpan:
    """The boat was on the leg start -> end from t0 to t1 (microseconds)."""

    start: tuple[float, float]
    end: tuple[float, float]
    t0_usec: int
    t1_usec: int


def cross_track_stats(truth: Truth, legs: Sequence[LegSpan]) -> tuple[float, float, int]:
    """RMS and maximum cross-track error over the legs' spans, and the sample count."""
    errors = []
    for leg in legs:
        mask = (truth.time_usec >= leg.t0_usec) & (truth.time_usec <= leg.t1_usec)
        if mask.any():
            errors.append(cross_track(truth.north_m[mask], truth.east_m[mask], leg.start, leg.end))
    if not errors:
        return math.nan, math.nan, 0
    all_errors = np.concatenate(errors)
    return (
        float(np.sqrt(np.mean(all_errors**2))),
        float(np.max(np.abs(all_errors))),
        int(all_errors.size),
    )


def position_rms(truth: Truth, samples: Sequence[tuple[int, float, float]]) -> tuple[float, int]:
    """RMS horizontal error of (time_usec, north_m, east_m) samples; NaN when there are none."""
    if not samples:
        return math.nan, 0
    t, north, east = (np.asarray(column, dtype=float) for column in zip(*samples, strict=True))
    n, e, _ = truth.at(t)
    error = np.hypot(north - n, east - e)
    return float(np.sqrt(np.mean(error**2))), int(t.size)


def heading_rms_deg(truth: Truth, samples: Sequence[tuple[int, float]]) -> tuple[float, int]:
    """RMS wrapped heading error of (time_usec, yaw_rad) samples, in degrees."""
    if not samples:
        return math.nan, 0
    t, yaw_est = (np.asarray(column, dtype=float) for column in zip(*samples, strict=True))
    _, _, yaw = truth.at(t)
    error = np.remainder(yaw_est - yaw + math.pi, 2.0 * math.pi) - math.pi
    return float(np.degrees(np.sqrt(np.mean(error**2)))), int(t.size)


def position_errors(truth: Truth, samples: Sequence[tuple[int, float, float]]) -> list[float]:
    """The horizontal error of each (time_usec, north_m, east_m) sample."""
    if not samples:
        return []
    t, north, east = (np.asarray(column, dtype=float) for column in zip(*samples, strict=True))
    n, e, _ = truth.at(t)
    return [float(x) for x in np.hypot(north - n, east - e)]


def heading_step_response(
    truth: Truth, target_rad: float, t0_usec: int, t1_usec: int, band_deg: float = 3.0
) -> dict[str, float | None]:
    """Overshoot and settling of the true heading after a step to `target_rad` at t0.

    Overshoot is how far the heading went past the target, in the direction of
    the step, as a fraction of the step; settling is the last time it was
    outside +-band_deg of the target.
    """
    mask = (truth.time_usec >= t0_usec) & (truth.time_usec <= t1_usec)
    if not mask.any():
        return {"step_deg": None, "overshoot": None, "settle_s": None, "final_error_deg": None}
    t = truth.time_usec[mask]
    yaw = np.unwrap(truth.yaw_rad[mask])
    error = np.remainder(yaw - target_rad + math.pi, 2.0 * math.pi) - math.pi
    step = -float(error[0])  # from the heading at t0 to the target
    if abs(step) < 1e-6:
        return {
            "step_deg": 0.0,
            "overshoot": 0.0,
            "settle_s": 0.0,
            "final_error_deg": float(np.degrees(error[-1])),
        }
    past = error * math.copysign(1.0, step)  # > 0 beyond the target in the step's direction
    outside = np.nonzero(np.abs(error) > math.radians(band_deg))[0]
    settle = (t[outside[-1]] - t0_usec) * 1e-6 if outside.size else 0.0
    return {
        "step_deg": round(math.degrees(step), 3),
        "overshoot": round(max(0.0, float(np.max(past))) / abs(step), 4),
        "settle_s": round(float(settle), 3),
        "final_error_deg": round(float(np.degrees(error[-1])), 3),
    }


def station_keeping(
    truth: Truth, goal: tuple[float, float], t0_usec: int, t1_usec: int
) -> tuple[float, float, float]:
    """Largest and RMS distance from `goal` between t0 and t1, and the seconds observed."""
    mask = (truth.time_usec >= t0_usec) & (truth.time_usec <= t1_usec)
    if not mask.any():
        return math.nan, math.nan, 0.0
    d = np.hypot(truth.north_m[mask] - goal[0], truth.east_m[mask] - goal[1])
    seconds = (truth.time_usec[mask][-1] - truth.time_usec[mask][0]) * 1e-6
    return float(np.max(d)), float(np.sqrt(np.mean(d**2))), float(seconds)
