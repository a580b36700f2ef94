"""Line-of-sight path following along a straight leg (Fossen's LOS guidance law).

The boat steers for a point `lookahead` metres further along the leg than its
own projection on it, so it converges on the line rather than on the
waypoint: course = leg angle - atan(cross_track / lookahead). Cross-track
error is positive to starboard of the leg (right of the direction of travel).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from autopilot.control.pid import wrap_pi


@dataclass(frozen=True, slots=True)
class Leg:
    """A straight leg from (start_n, start_e) to (end_n, end_e) in local NED metres."""

    start_n: float
    start_e: float
    end_n: float
    end_e: float
    # Derived once: guidance asks for them several times every control tick.
    length_m: float = field(init=False, repr=False, compare=False)
    angle_rad: float = field(init=False, repr=False, compare=False)
    _unit: tuple[float, float] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        dn, de = self.end_n - self.start_n, self.end_e - self.start_e
        length = math.hypot(dn, de)
        object.__setattr__(self, "length_m", length)
        # Direction of travel from north, clockwise; toward the end if the leg has no length.
        object.__setattr__(self, "angle_rad", math.atan2(de, dn))
        unit = (dn / length, de / length) if length >= 1e-9 else (0.0, 0.0)
        object.__setattr__(self, "_unit", unit)

    def along_cross(self, north_m: float, east_m: float) -> tuple[float, float]:
        """Distance along the leg from its start, and cross-track error (+ starboard)."""
        if self.length_m < 1e-9:
            return 0.0, 0.0
        un, ue = self._unit
        dn = north_m - self.start_n
        de = east_m - self.start_e
        return dn * un + de * ue, -dn * ue + de * un

    def passed_end(self, north_m: float, east_m: float) -> bool:
        """Past the line through the end point square to the leg."""
        along, _ = self.along_cross(north_m, east_m)
        return self.length_m > 1e-9 and along >= self.length_m

    def distance_to_end(self, north_m: float, east_m: float) -> float:
        return math.hypot(self.end_n - north_m, self.end_e - east_m)


def los_course(leg: Leg, north_m: float, east_m: float, lookahead_m: float) -> float:
    """The course over ground to steer: toward the line, then along it."""
    if leg.length_m < 1e-9:
        return math.atan2(leg.end_e - east_m, leg.end_n - north_m)
    _, cross = leg.along_cross(north_m, east_m)
    return wrap_pi(leg.angle_rad - math.atan2(cross, lookahead_m))


class CrabEstimator:
    """The angle between course over ground and heading (drift from current and wind), low-passed.

    Guidance asks for a course; the heading loop holds a heading. Subtracting
    the estimated crab from the course wanted turns the bow into the current,
    so the boat tracks the line without a standing cross-track offset.
    """

    def __init__(
        self,
        time_constant_s: float,
        min_speed_mps: float = 0.3,
        limit_rad: float = 0.7,
        max_turn_rate_radps: float = 0.15,
    ):
        self.time_constant_s = time_constant_s
        self.min_speed_mps = min_speed_mps
        self.limit_rad = limit_rad
        self.max_turn_rate_radps = max_turn_rate_radps
        self.crab_rad = 0.0
        self._last_usec: int | None = None

    def reset(self) -> None:
        self.crab_rad = 0.0
        self._last_usec = None

    def update(
        self,
        vel_north_mps: float,
        vel_east_mps: float,
        yaw_rad: float,
        time_usec: int,
        yaw_rate_radps: float = 0.0,
    ) -> float:
        dt = 0.0 if self._last_usec is None else max(0.0, (time_usec - self._last_usec) * 1e-6)
        self._last_usec = time_usec
        if self.time_constant_s <= 0.0:
            self.crab_rad = 0.0
            return 0.0
        if math.hypot(vel_north_mps, vel_east_mps) < self.min_speed_mps:
            return self.crab_rad  # course is meaningless at a standstill: keep the last estimate
        if abs(yaw_rate_radps) > self.max_turn_rate_radps:
            return self.crab_rad  # turning, the hull slides outwards: that is not the current
        measured = wrap_pi(math.atan2(vel_east_mps, vel_north_mps) - yaw_rad)
        measured = max(-self.limit_rad, min(self.limit_rad, measured))
        a = dt / (self.time_constant_s + dt)
        self.crab_rad += a * (measured - self.crab_rad)
        return self.crab_rad
