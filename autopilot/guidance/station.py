"""Station keeping: hold a point within a radius, in current too.

Outside the radius the bow points at the target and the speed grows with the
distance (LOIT_KP, capped at LOIT_SPEED_MAX). Inside it the boat keeps the
bow (or, if the target is behind it, the stern) toward the target and asks for
a speed proportional to the error along the bow, negative when it has
overshot, so the bucket backs it up instead of turning it round. Holding a
ground speed of 0 against a current needs thrust: the speed loop's integral
supplies it, since it measures speed over ground.
"""

from __future__ import annotations

import math

from autopilot.control.pid import wrap_pi
from autopilot.types import NavState, Setpoint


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
        bearing = math.atan2(de, dn)
        # Near the point the bearing is noise; keep the heading chosen last.
        deadband = min(0.5, 0.25 * radius_m)
        if distance > radius_m:
            self._yaw_sp = bearing
        elif distance <= deadband:
            if self._yaw_sp is None:
                self._yaw_sp = nav.yaw_rad
        else:
            ahead = abs(wrap_pi(bearing - nav.yaw_rad)) <= math.pi / 2
            self._yaw_sp = bearing if ahead else wrap_pi(bearing + math.pi)
        along_bow = dn * math.cos(nav.yaw_rad) + de * math.sin(nav.yaw_rad)
        if distance > radius_m:
            speed = min(speed_max, kp * distance)
        else:
            speed = max(-speed_max, min(speed_max, kp * along_bow))
        return Setpoint(speed_mps=speed, yaw_rad=self._yaw_sp)
