"""Corners: where the turn onto the next leg begins, and how fast the boat takes it.

A boat that switches legs at WP_RADIUS and carries its speed through the turn
swings wide: a jet turns on a circle of its turning radius R whatever its
speed (its side force grows with thrust as its drag does with speed), so it
ends up outside the new leg by about R(1 - cos) of the turn plus the way it
made while the heading loop took up the turn. Here the turn begins before the
waypoint, by the lead of a circle of radius WP_TURN_RADIUS tangent to both
legs, R tan(turn / 2), plus the way made at the corner speed in WP_TURN_LAG;
and a sharp turn is taken slower (WP_TURN_SPEED from WP_TURN_ANGLE up), which
shortens the lag's share and leaves the current less time to set the boat
across. The boat brakes for it at WP_ACCEL and speeds up again on the new leg.

The lead is capped so that a corner never swallows a leg: at most half of the
leg before it and half of the leg after, so the boat still passes every
waypoint in order, each at most half a leg early.
"""

from __future__ import annotations

import math

from autopilot.control.pid import wrap_pi
from autopilot.guidance.los import Leg

# tan(turn / 2) grows without bound towards a U-turn: the lead of a turn sharper than this
# is that of this one (a 170 degree turn's lead is already 11 turning radii).
MAX_LEAD_TURN_RAD = math.radians(170.0)
LEG_SHARE = 0.5  # of each leg, the most a corner's lead may take


def turn_angle_rad(leg_in: Leg, leg_out: Leg) -> float:
    """How far the course turns at the corner between two legs, 0..pi."""
    if leg_in.length_m < 1e-9 or leg_out.length_m < 1e-9:
        return 0.0
    return abs(wrap_pi(leg_out.angle_rad - leg_in.angle_rad))


def corner_speed_mps(
    turn_rad: float, leg_speed_mps: float, turn_speed_mps: float, slow_from_rad: float
) -> float:
    """The speed to take a turn at: the leg's up to `slow_from_rad`, then down linearly to
    `turn_speed_mps` at a right angle and beyond (never faster than the leg's)."""
    if turn_rad <= slow_from_rad or leg_speed_mps <= turn_speed_mps:
        return leg_speed_mps
    span = max(1e-6, 0.5 * math.pi - slow_from_rad)
    share = min(1.0, (turn_rad - slow_from_rad) / span)
    return leg_speed_mps + share * (turn_speed_mps - leg_speed_mps)


def turn_lead_m(
    turn_rad: float, speed_mps: float, radius_m: float, lag_s: float, leg_in: Leg, leg_out: Leg
) -> float:
    """How far before the waypoint the turn begins; 0 when WP_TURN_RADIUS is 0 (no lead)."""
    if radius_m <= 0.0 or turn_rad <= 0.0:
        return 0.0
    half = 0.5 * min(turn_rad, MAX_LEAD_TURN_RAD)
    lead = radius_m * math.tan(half) + speed_mps * lag_s
    return min(lead, LEG_SHARE * leg_in.length_m, LEG_SHARE * leg_out.length_m)


def approach_speed_mps(
    leg_speed_mps: float, corner_mps: float, to_turn_m: float, accel_mps2: float
) -> float:
    """Braking for the corner: the speed from which the boat slows to `corner_mps` at
    `accel_mps2` by the time it has covered `to_turn_m` (the way left to the turn)."""
    if corner_mps >= leg_speed_mps:
        return leg_speed_mps
    braking = math.sqrt(corner_mps * corner_mps + 2.0 * accel_mps2 * max(0.0, to_turn_m))
    return min(leg_speed_mps, braking)
