"""Station keeping: hold a point within a radius, in current too.

Outside the radius the bow points at the target and the speed grows with the
distance (LOIT_KP, capped at LOIT_SPEED_MAX). Inside it the boat keeps the
heading it came in on (after a few exits that is into the current: it always
leaves the circle downstream and comes back bow first), moves ahead or astern
along the bow (negative speed backs it up with the bucket instead of turning
it round), and corrects the error across the bow with a small heading offset,
aiming at a point `STEER_LOOK_M` along the bow. Chasing the bearing to a
point a metre away would turn the boat in circles on position noise. Holding a
ground speed of 0 against a current needs thrust: the speed loop's integral
supplies it, since it measures speed over ground.
"""

from __future__ import annotations

import math

from autopilot.control.pid import wrap_pi
from autopilot.types import NavState, Setpoint

STEER_LOOK_M = 3.0  # the across-bow error is steered out over this distance
MAX_OFFSET_RAD = math.radians(30.0)


class StationKeeper:
    def __init__(self, north_m: float, east_m: float) -> None:
        self.north_m = north_m
        self.east_m = east_m
        self._yaw_sp: float | None = None

    def distance_m(self, nav: NavState) -> float:
        return math.hypot(self.north_m - nav.north_m, self.east_m - nav.east_m)

    def update(self, nav: NavState, radius_m: float, kp: float, speed_max: float) -> Setpoint:
        dn = self.north_m - nav.north_m
        de = self.east_m - nav.east_m
        distance = math.hypot(dn, de)
        cos_yaw, sin_yaw = math.cos(nav.yaw_rad), math.sin(nav.yaw_rad)
        along_bow = dn * cos_yaw + de * sin_yaw
        across_bow = -dn * sin_yaw + de * cos_yaw  # target to starboard > 0
        if distance > radius_m or self._yaw_sp is None:
            self._yaw_sp = math.atan2(de, dn) if distance > radius_m else nav.yaw_rad
        if distance > radius_m:
            return Setpoint(speed_mps=min(speed_max, kp * distance), yaw_rad=self._yaw_sp)
        offset = math.atan2(across_bow, STEER_LOOK_M)
        offset = max(-MAX_OFFSET_RAD, min(MAX_OFFSET_RAD, offset))
        if along_bow < 0.0:
            offset = -offset  # going astern, the stern leads: steer the other way
        speed = max(-speed_max, min(speed_max, kp * along_bow))
        return Setpoint(speed_mps=speed, yaw_rad=wrap_pi(self._yaw_sp + offset))
