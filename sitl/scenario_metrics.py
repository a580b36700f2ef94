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
    # The actuators as they were (after their servos) and each motor's shaft speed and
    # current (the energy proxy); None when not read.
    bucket: np.ndarray | None = None
    motor_current_a: np.ndarray | None = None
    nozzle_rad: np.ndarray | None = None
    rpm: np.ndarray | None = None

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
        bucket=np.asarray(data["bucket"]),
        motor_current_a=np.asarray(data["motor_current_a"]),
        nozzle_rad=np.asarray(data["nozzle_rad"]),
        rpm=np.asarray(data["rpm"]),
    )


def electrical_energy_wh(
    truth: Truth,
    t0_usec: int,
    t1_usec: int,
    motors: int,
    resistance_ohm: float,
    back_emf_vs_per_rad: float,
) -> float:
    """The energy the motors drew from the battery between t0 and t1, in watt-hours.

    The simulated motor's current is quasi-steady (sitl/waterjet.py), so its terminal
    voltage R i + K_e omega is the duty's share of the battery's, and i (R i + K_e omega)
    is the power the PWM bridge takes from the battery. A motor its load drives (i < 0,
    coasting down) gives nothing back here: the figure is what a mission costs to run.
    """
    if truth.rpm is None or truth.motor_current_a is None:
        raise ValueError("electrical_energy_wh needs the truth's rpm and motor current")
    mask = (truth.time_usec >= t0_usec) & (truth.time_usec <= t1_usec)
    if int(mask.sum()) < 2:
        return math.nan
    t = truth.time_usec[mask] * 1e-6
    current = truth.motor_current_a[mask]
    omega = truth.rpm[mask] * (2.0 * math.pi / 60.0)
    power = np.maximum(current * (resistance_ohm * current + back_emf_vs_per_rad * omega), 0.0)
    joules = float(np.sum(0.5 * (power[1:] + power[:-1]) * np.diff(t))) * motors
    return joules / 3600.0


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


def samples_cross_track_stats(
    samples: Sequence[tuple[int, float, float]], legs: Sequence[LegSpan]
) -> tuple[float, float, int]:
    """As `cross_track_stats`, for (time_usec, north_m, east_m) samples: the estimate's
    cross-track error against the path, which is what the control loops achieved (they
    see only the estimate); the truth's is what the user got, the GPS's error included."""
    if not samples:
        return math.nan, math.nan, 0
    t, north, east = (np.asarray(column, dtype=float) for column in zip(*samples, strict=True))
    errors = []
    for leg in legs:
        mask = (t >= leg.t0_usec) & (t <= leg.t1_usec)
        if mask.any():
            errors.append(cross_track(north[mask], east[mask], leg.start, leg.end))
    if not errors:
        return math.nan, math.nan, 0
    all_errors = np.concatenate(errors)
    return (
        float(np.sqrt(np.mean(all_errors**2))),
        float(np.max(np.abs(all_errors))),
        int(all_errors.size),
    )


def _unit(start: tuple[float, float], end: tuple[float, float]) -> tuple[float, float]:
    dn, de = end[0] - start[0], end[1] - start[1]
    length = math.hypot(dn, de)
    return (dn / length, de / length) if length > 0.0 else (0.0, 0.0)


def corner_passed_usec(truth: Truth, before: LegSpan, after: LegSpan) -> int | None:
    """When the boat crossed the bisector of the corner between two legs (half way round),
    between the start of `before` and the end of `after`; None if it did not."""
    ua, ub = _unit(before.start, before.end), _unit(after.start, after.end)
    corner = after.start
    t = truth.time_usec
    mask = (t >= before.t0_usec) & (t <= after.t1_usec)
    progress = (truth.north_m[mask] - corner[0]) * (ua[0] + ub[0]) + (
        truth.east_m[mask] - corner[1]
    ) * (ua[1] + ub[1])
    passed = np.nonzero(progress >= 0.0)[0]
    return int(t[mask][passed[0]]) if passed.size else None


def split_at_corners(truth: Truth, legs: Sequence[LegSpan]) -> list[LegSpan]:
    """The legs with each boundary moved to where the boat passed the corner.

    The autopilot moves to the next leg when it accepts the waypoint, which with a
    turn begun early is metres before the corner: scored from then, the new leg
    would count the corner's inside as cross-track error. Half way round the
    corner, on its bisector, the boat is as far from one leg as from the other.
    """
    out = list(legs)
    for i in range(len(out) - 1):
        passed = corner_passed_usec(truth, out[i], out[i + 1])
        if passed is not None and out[i].t0_usec <= passed <= out[i + 1].t1_usec:
            a, b = out[i], out[i + 1]
            out[i] = LegSpan(a.start, a.end, a.t0_usec, passed)
            out[i + 1] = LegSpan(b.start, b.end, passed, b.t1_usec)
    return out


def corner_response(
    truth: Truth,
    before: LegSpan,
    after: LegSpan,
    band_m: float = 1.0,
    hold_s: float = 5.0,
    horizon_s: float = 20.0,
) -> dict[str, float | bool | None]:
    """How the boat went round the corner between two legs, from the truth alone.

    The corner is passed when the boat crosses the bisector of the turn at the
    waypoint (half way round, whatever the guidance did): `corner_s` is that time.
    `settle_s` is how long the boat took to be back within `band_m` of the new
    leg's line to stay there for `hold_s` (`settled` False if it never did before
    the next waypoint), and `overshoot_m` how far it went past the new leg, to the
    outside of the turn, until it had settled (at most `horizon_s`). Later wander
    belongs to the leg, not the corner: the GPS's bias taking the boat off the line,
    or a short leg's end, where a boat slowing to its last waypoint in a beam
    current is set across by it.
    `speed_in_mps` is the speed over ground 5 s before the corner, `speed_min_mps`
    the least within 5 s of it.
    """
    corner = after.start
    ua, ub = _unit(before.start, before.end), _unit(after.start, after.end)
    turn = ua[0] * ub[1] - ua[1] * ub[0]  # > 0 to starboard
    turn_deg = math.degrees(math.atan2(turn, ua[0] * ub[0] + ua[1] * ub[1]))
    empty: dict[str, float | bool | None] = {
        "turn_deg": round(turn_deg, 1), "corner_s": None, "overshoot_m": None,
        "settle_s": None, "settled": False, "speed_in_mps": None, "speed_min_mps": None,
    }  # fmt: skip
    t = truth.time_usec
    mask = (t >= before.t0_usec) & (t <= after.t1_usec)
    if not mask.any():
        return empty
    tt, n, e = t[mask], truth.north_m[mask], truth.east_m[mask]
    progress = (n - corner[0]) * (ua[0] + ub[0]) + (e - corner[1]) * (ua[1] + ub[1])
    passed = np.nonzero(progress >= 0.0)[0]
    if not passed.size:
        return empty
    k = int(passed[0])
    t_corner = tt[k]
    window = tt[k:] <= t_corner + horizon_s * 1e6
    xte = cross_track(n[k:], e[k:], after.start, after.end)
    outside = -math.copysign(1.0, turn) * xte if turn != 0.0 else np.abs(xte)
    within = np.abs(xte) <= band_m
    settle: float | None = None
    hold_usec = hold_s * 1e6
    start = None
    for i, inside in enumerate(within.tolist()):
        if not inside:
            start = None
            continue
        if start is None:
            start = i
        if tt[k + i] - tt[k + start] >= hold_usec:
            settle = (tt[k + start] - t_corner) * 1e-6
            window[i + 1 :] = False  # the corner ends where it has settled
            break
    speed = _speed(tt, n, e)
    near = (tt >= t_corner - 5e6) & (tt <= t_corner + 5e6)
    before_k = int(np.searchsorted(tt, t_corner - 5e6))
    return {
        "turn_deg": round(turn_deg, 1),
        "corner_s": round(t_corner * 1e-6, 3),
        "overshoot_m": round(max(0.0, float(np.max(outside[window]))), 3),
        "settle_s": None if settle is None else round(settle, 3),
        "settled": settle is not None,
        "speed_in_mps": round(float(speed[before_k]), 3),
        "speed_min_mps": round(float(np.min(speed[near])), 3),
    }


def _speed(t: np.ndarray, north: np.ndarray, east: np.ndarray) -> np.ndarray:
    """Speed over ground at each sample, by central differences of the position."""
    if t.size < 2:
        return np.zeros_like(t)
    seconds = t * 1e-6
    return np.hypot(np.gradient(north, seconds), np.gradient(east, seconds))


def station_activity(
    truth: Truth, t0_usec: int, t1_usec: int, motors: int, nozzle_max_rad: float
) -> dict[str, float | int | None]:
    """What holding station cost between t0 and t1, from the actuators' true positions.

    A bucket reversal is one passage of the bucket through half travel (the thrust
    changing direction); the motor is idle when it draws no current from the battery
    (undriven, or coasting down); the charge is what all `motors` drew; the heading
    turns are the whole turns in the span of the unwound heading (an orbit adds one a
    lap, swinging to and fro adds none).
    """
    mask = (truth.time_usec >= t0_usec) & (truth.time_usec <= t1_usec)
    if truth.bucket is None or truth.motor_current_a is None or truth.nozzle_rad is None:
        raise ValueError("station_activity needs the truth's actuator columns")
    if int(mask.sum()) < 2:
        return {"bucket_reversals_per_min": None, "motor_idle_share": None, "charge_mah": None,
                "current_mean_a": None, "heading_turns": None, "nozzle_saturated_share": None}
    t = truth.time_usec[mask]
    minutes = (t[-1] - t[0]) * 1e-6 / 60.0
    down = truth.bucket[mask] > 0.5
    reversals = int(np.count_nonzero(down[1:] != down[:-1]))
    current = truth.motor_current_a[mask]
    drawn = np.maximum(current, 0.0)
    dt_s = np.diff(t) * 1e-6
    charge_as = float(np.sum(0.5 * (drawn[1:] + drawn[:-1]) * dt_s)) * motors
    yaw = np.unwrap(truth.yaw_rad[mask])
    nozzle = np.abs(truth.nozzle_rad[mask])
    return {
        "bucket_reversals_per_min": round(reversals / minutes, 3),
        "motor_idle_share": round(float(np.mean(current <= 0.0)), 4),
        "charge_mah": round(charge_as / 3.6, 2),
        "current_mean_a": round(float(np.mean(drawn)), 4),  # per motor
        "heading_turns": int((float(np.max(yaw)) - float(np.min(yaw))) // (2.0 * math.pi)),
        "nozzle_saturated_share": round(float(np.mean(nozzle >= 0.95 * nozzle_max_rad)), 4),
    }
