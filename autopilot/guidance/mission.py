"""Walking a mission: which item is current, when it is reached, what comes next.

Items follow ArduPilot's convention: item 0 is home, the mission runs from
item 1. DO_ items act when the walk passes them (DO_CHANGE_SPEED sets the
speed of the legs that follow; DO_JUMP jumps back `param2` times, -1 for ever)
and NAV_ items become the current target. Positions are converted once to the
local NED frame.

The items must have passed `check_item` and `check_mission` (the GCS edge
refuses any that do not): a DO_JUMP's target and repeat count are then whole
numbers in range and `int()` of them cannot fail. A runner handed anything else
is a bug and raises at once, not at the jump, mid-mission.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from autopilot.guidance.events import (
    CurrentItemChanged,
    GuidanceEvent,
    MissionComplete,
    WaypointReached,
)
from autopilot.guidance.los import Leg
from autopilot.mission_items import (
    DO_CHANGE_SPEED,
    DO_JUMP,
    NAV_LOITER_TIME,
    NAV_LOITER_UNLIM,
    NAV_RETURN_TO_LAUNCH,
    NAV_WAYPOINT,
    MissionItem,
    check_item,
    check_mission,
)
from drivers.geo import LocalFrame

NAV_COMMANDS = frozenset({NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_RETURN_TO_LAUNCH})

# A walk that passes this many DO_ items without finding a NAV_ item is a jump loop
# with nothing to fly (e.g. DO_JUMP to itself); it ends the mission.
_MAX_WALK = 10_000


@dataclass(slots=True)  # made every frame: a value, not frozen (drivers/samples.py)
class MissionTarget:
    """The current NAV item as guidance flies it."""

    seq: int
    command: int
    leg: Leg
    speed_mps: float | None  # from DO_CHANGE_SPEED; None: the default (WP_SPEED)
    final: bool  # the boat stops here (last NAV item or a loiter): slow down on approach
    arrived: bool  # reached, now loitering (NAV_LOITER_*, or a waypoint's hold time)
    next_leg: Leg | None = None  # the leg after this one when the boat goes straight on
    next_speed_mps: float | None = None  # that leg's speed (None: the default)


class MissionRunner:
    def __init__(self, items: Sequence[MissionItem], frame: LocalFrame) -> None:
        if not items:
            raise ValueError("a mission needs at least item 0 (home)")
        problem = check_mission(items) or next(filter(None, map(check_item, items)), None)
        if problem is not None:
            raise ValueError(f"an unchecked mission reached guidance: {problem.text}")
        self.items = tuple(items)
        self._ned = [frame.to_ned(it.lat_deg, it.lon_deg)[:2] for it in self.items]
        self.home_ne: tuple[float, float] = self._ned[0]
        self.current_seq = 0
        self._jumps: dict[int, int] = {}
        self._speed: float | None = None
        self._leg: Leg | None = None
        self._arrived_usec: int | None = None
        self.done = False
        # target() depends on the walk's state alone (current item, leg, jumps, speed,
        # arrival), which changes only in _enter and at arrival: it is built once per change,
        # not once per control tick.
        self._target: MissionTarget | None = None

    @property
    def has_nav_items(self) -> bool:
        return any(it.command in NAV_COMMANDS for it in self.items[1:])

    def position_of(self, seq: int) -> tuple[float, float]:
        if self.items[seq].command == NAV_RETURN_TO_LAUNCH:
            return self.home_ne
        return self._ned[seq]

    def _walk(
        self, seq: int, jumps: dict[int, int], speed: float | None
    ) -> tuple[int | None, float | None]:
        """From `seq` on, the first NAV item (None at the end), applying DO_ items on the way."""
        for _ in range(_MAX_WALK):
            if seq >= len(self.items):
                return None, speed
            item = self.items[seq]
            if item.command in NAV_COMMANDS:
                return seq, speed
            if item.command == DO_CHANGE_SPEED and item.param2 > 0:
                speed = item.param2
            if item.command == DO_JUMP:
                remaining = jumps.get(seq, int(item.param2))
                target = int(item.param1)
                if remaining != 0 and 1 <= target < len(self.items):
                    if remaining > 0:
                        jumps[seq] = remaining - 1
                    seq = target
                    continue
            seq += 1
        return None, speed

    def start(self, north_m: float, east_m: float, seq: int = 1) -> list[GuidanceEvent]:
        """Begin (or restart) at item `seq`; the first leg starts where the boat is."""
        self._jumps = {}
        self._speed = None
        self.done = False
        return self._enter(max(1, seq), (north_m, east_m))

    def set_current(self, seq: int, north_m: float, east_m: float) -> list[GuidanceEvent]:
        """Jump to item `seq` (MISSION_SET_CURRENT), keeping the speed and jump counts."""
        self.done = False
        return self._enter(max(1, seq), (north_m, east_m))

    def _enter(self, seq: int, leg_start: tuple[float, float]) -> list[GuidanceEvent]:
        self._target = None
        nav_seq, self._speed = self._walk(seq, self._jumps, self._speed)
        self._arrived_usec = None
        if nav_seq is None:
            self.done = True
            self._leg = None
            return [MissionComplete(self.current_seq)]
        self.current_seq = nav_seq
        end = self.position_of(nav_seq)
        self._leg = Leg(leg_start[0], leg_start[1], end[0], end[1])
        return [CurrentItemChanged(nav_seq)]

    def target(self) -> MissionTarget | None:
        """The current item as guidance flies it (the same object until the walk moves on:
        read it, do not change it)."""
        if self.done or self._leg is None:
            return None
        if self._target is None:
            self._target = self._current_target(self._leg)
        return self._target

    def _current_target(self, leg: Leg) -> MissionTarget:
        item = self.items[self.current_seq]
        following, next_speed = self._walk(self.current_seq + 1, dict(self._jumps), self._speed)
        stops = item.command in (NAV_LOITER_TIME, NAV_LOITER_UNLIM) or (
            item.command == NAV_WAYPOINT and item.param1 > 0
        )
        final = following is None or stops
        next_leg = None
        if not final and following is not None:
            end = self.position_of(following)
            next_leg = Leg(leg.end_n, leg.end_e, end[0], end[1])
        return MissionTarget(
            seq=self.current_seq,
            command=item.command,
            leg=leg,
            speed_mps=self._speed,
            final=final,
            arrived=self._arrived_usec is not None,
            next_leg=next_leg,
            next_speed_mps=next_speed,
        )

    def update(
        self, north_m: float, east_m: float, radius_m: float, time_usec: int, lead_m: float = 0.0
    ) -> list[GuidanceEvent]:
        """Check arrival at the current item and move on when it is done.

        `lead_m` > 0 (a corner ahead, `autopilot.guidance.turns`) also counts the
        item reached once the boat is within that distance of its end along the leg
        and no further than that beside it: the turn onto the next leg begins there.
        """
        if self.done or self._leg is None:
            return []
        events: list[GuidanceEvent] = []
        item = self.items[self.current_seq]
        if self._arrived_usec is None:
            close = self._leg.distance_to_end(north_m, east_m) <= radius_m
            if lead_m > 0.0 and not close:
                along, cross = self._leg.along_cross(north_m, east_m)
                close = along >= self._leg.length_m - lead_m and abs(cross) <= lead_m + radius_m
            if not (close or self._leg.passed_end(north_m, east_m)):
                return []
            self._arrived_usec = time_usec
            self._target = None
            events.append(WaypointReached(self.current_seq))
        if item.command == NAV_LOITER_UNLIM:
            return events
        hold_s = item.param1 if item.command in (NAV_LOITER_TIME, NAV_WAYPOINT) else 0.0
        if not math.isfinite(hold_s) or (time_usec - self._arrived_usec) * 1e-6 < hold_s:
            return events
        end = (self._leg.end_n, self._leg.end_e)
        events.extend(self._enter(self.current_seq + 1, end))
        return events
