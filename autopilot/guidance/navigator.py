"""Guidance: turns a mission, an RTL, a guided target or a loiter into the loops' setpoint.

One `Navigator` holds what the boat is doing (its `task`) and, every tick,
gives the Setpoint for the speed and heading loops plus the events the shell
reports (waypoint reached, current item changed, mission complete) and the
cross-track error of the leg being followed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum

from autopilot.control.pid import wrap_pi
from autopilot.guidance.events import CurrentItemChanged, GuidanceEvent, MissionComplete
from autopilot.guidance.los import CrabEstimator, Leg, los_course
from autopilot.guidance.mission import MissionRunner, MissionTarget
from autopilot.guidance.station import StationKeeper
from autopilot.guidance.turns import (
    approach_speed_mps,
    corner_speed_mps,
    turn_angle_rad,
    turn_lead_m,
)
from autopilot.mission_items import MissionItem
from autopilot.params import Params
from autopilot.types import NavState, Setpoint
from drivers.geo import LocalFrame

IDLE = Setpoint(speed_mps=0.0, yaw_rad=None, idle=True)
# Out of a corner, the heading wanted is the new leg's itself until the boat is this close
# to it; the line-of-sight law takes over from there (it would ease into the turn).
TURN_DONE_RAD = math.radians(25.0)
GPS_VELOCITY_FRESH_USEC = 1_000_000  # an older fix's velocity is not used by station keeping


class Task(Enum):
    HOLD = "hold"  # motor idle, nozzle centred
    LOITER = "loiter"  # station keeping at a point
    MISSION = "mission"
    RTL = "rtl"
    GOTO = "goto"  # guided go-to, then loiter there
    HEADING = "heading"  # guided: hold a heading and a speed


@dataclass(slots=True)  # made every frame: a value, not frozen (drivers/samples.py)
class GuidanceOutput:
    setpoint: Setpoint
    events: tuple[GuidanceEvent, ...] = ()
    cross_track_m: float | None = None  # of the leg followed; None when not on a leg
    distance_m: float | None = None  # to the current target point
    target_ne: tuple[float, float] | None = None


class Navigator:
    def __init__(self, params: Params, frame: LocalFrame) -> None:
        self._params = params
        self.frame = frame
        self.mission: MissionRunner | None = None
        self.home_ne: tuple[float, float] = (0.0, 0.0)
        self.task = Task.HOLD
        self._station: StationKeeper | None = None
        self._leg: Leg | None = None  # the RTL or guided leg
        self._goal_speed: float | None = None
        self._heading_sp: Setpoint | None = None
        self._crab = CrabEstimator(params["WP_CRAB_TC"])
        self._pending: list[GuidanceEvent] = []
        self._turn_speed: float | None = None  # set while turning onto a new leg (its corner speed)
        self._gps_velocity: tuple[int, float, float] | None = None  # time, north, east

    # --- what to do ------------------------------------------------------------------------

    def set_mission(self, items: Sequence[MissionItem]) -> None:
        """Replace the mission; item 0 becomes home. An empty list clears it."""
        self.mission = MissionRunner(items, self.frame) if items else None
        if self.mission is not None:
            self.home_ne = self.mission.home_ne
        if self.task is Task.MISSION:
            self.hold()

    def note_gps_velocity(self, vel_north_mps: float, vel_east_mps: float, time_usec: int) -> None:
        """A valid fix's velocity over ground, for station keeping at rest: unlike the
        estimate's, it does not follow the GPS position's wandering bias."""
        self._gps_velocity = (time_usec, vel_north_mps, vel_east_mps)

    def set_home(self, north_m: float, east_m: float) -> None:
        self.home_ne = (north_m, east_m)

    def hold(self) -> None:
        self.task = Task.HOLD
        self._station = None

    def loiter_at(self, north_m: float, east_m: float) -> None:
        self.task = Task.LOITER
        self._station = StationKeeper(north_m, east_m)

    def start_mission(self, nav: NavState, seq: int = 1) -> str | None:
        """Fly the mission from item `seq`; the reason when there is none to fly."""
        if self.mission is None or not self.mission.has_nav_items:
            return "no mission loaded"
        self._pending.extend(self.mission.start(nav.north_m, nav.east_m, seq))
        self.task = Task.MISSION
        self._crab.reset()
        return None

    def resume_mission(self, nav: NavState) -> str | None:
        """Continue at the current item (AUTO after a pause), from where the boat is."""
        if self.mission is None or not self.mission.has_nav_items:
            return "no mission loaded"
        if self.mission.current_seq < 1 or self.mission.done:
            return self.start_mission(nav)
        self._pending.extend(
            self.mission.set_current(self.mission.current_seq, nav.north_m, nav.east_m)
        )
        self.task = Task.MISSION
        return None

    def set_current(self, seq: int, nav: NavState) -> str | None:
        if self.mission is None or not 1 <= seq < len(self.mission.items):
            return f"no mission item {seq}"
        self._pending.extend(self.mission.set_current(seq, nav.north_m, nav.east_m))
        return None

    def start_rtl(self, nav: NavState) -> None:
        self._go(nav, self.home_ne, None, Task.RTL)

    def goto(
        self, nav: NavState, north_m: float, east_m: float, speed: float | None = None
    ) -> None:
        self._go(nav, (north_m, east_m), speed, Task.GOTO)

    def hold_heading(self, yaw_rad: float, speed_mps: float) -> None:
        self.task = Task.HEADING
        self._heading_sp = Setpoint(speed_mps=speed_mps, yaw_rad=yaw_rad)

    def set_speed(self, speed_mps: float) -> None:
        """DO_CHANGE_SPEED as a command: the speed of the guided/RTL leg or heading hold."""
        self._goal_speed = speed_mps
        if self._heading_sp is not None and self.task is Task.HEADING:
            self._heading_sp = Setpoint(speed_mps=speed_mps, yaw_rad=self._heading_sp.yaw_rad)

    def _go(self, nav: NavState, end: tuple[float, float], speed: float | None, task: Task) -> None:
        self._leg = Leg(nav.north_m, nav.east_m, end[0], end[1])
        self._goal_speed = speed
        self.task = task
        self._crab.reset()

    # --- the tick ------------------------------------------------------------------------------

    def update(self, nav: NavState, time_usec: int) -> GuidanceOutput:
        events = self._pending
        self._pending = []
        p = self._params
        self._crab.time_constant_s = p["WP_CRAB_TC"]
        if self._turn_speed is None:  # in a corner the hull slides out: that is not drift
            self._crab.update(
                nav.vel_north_mps, nav.vel_east_mps, nav.yaw_rad, time_usec, nav.yaw_rate_radps
            )
        if self.task is Task.MISSION and self.mission is not None:
            return self._mission_tick(nav, time_usec, events)
        if self.task in (Task.RTL, Task.GOTO) and self._leg is not None:
            leg = self._leg
            if leg.distance_to_end(nav.north_m, nav.east_m) <= p["WP_RADIUS"] or leg.passed_end(
                nav.north_m, nav.east_m
            ):
                self._arrive(leg, rtl=self.task is Task.RTL)
            else:
                return self._follow(nav, leg, self._goal_speed, True, tuple(events))
        if self.task is Task.HEADING and self._heading_sp is not None:
            return GuidanceOutput(self._heading_sp, tuple(events))
        if self.task is Task.LOITER and self._station is not None:
            return self._loiter(nav, time_usec, tuple(events))
        return GuidanceOutput(IDLE, tuple(events))

    def _arrive(self, leg: Leg, rtl: bool) -> None:
        loiter = self._params["RTL_DONE_BEHAVE"] if rtl else 1.0
        if loiter:
            self.loiter_at(leg.end_n, leg.end_e)
        else:
            self.hold()

    def _corner(self, target: MissionTarget | None) -> tuple[float, float] | None:
        """(corner speed, lead) of the turn at the end of the current leg, if one is ahead."""
        if target is None or target.arrived or target.next_leg is None:
            return None
        p = self._params
        turn = turn_angle_rad(target.leg, target.next_leg)
        leg_speed = p["WP_SPEED"] if target.speed_mps is None else target.speed_mps
        corner = corner_speed_mps(
            turn, leg_speed, p["WP_TURN_SPEED"], math.radians(p["WP_TURN_ANGLE"])
        )
        lead = turn_lead_m(
            turn, corner, p["WP_TURN_RADIUS"], p["WP_TURN_LAG"], target.leg, target.next_leg
        )
        return corner, lead

    def _mission_tick(
        self, nav: NavState, time_usec: int, events: list[GuidanceEvent]
    ) -> GuidanceOutput:
        assert self.mission is not None
        p = self._params
        target = self.mission.target()
        corner = self._corner(target)
        lead = corner[1] if corner is not None else 0.0
        new = self.mission.update(nav.north_m, nav.east_m, p["WP_RADIUS"], time_usec, lead)
        if new:  # the item moved on (or was reached): its target and corner are new
            if corner is not None and any(isinstance(e, CurrentItemChanged) for e in new):
                self._turn_speed = corner[0]  # onto the next leg: turn at the corner's speed
            events.extend(new)
            target = self.mission.target()
            corner = self._corner(target)
        if target is None:
            self._turn_speed = None
            if any(isinstance(e, MissionComplete) for e in events):
                last = self.mission.position_of(self.mission.current_seq)
                if p["MIS_DONE_BEHAVE"]:
                    self.loiter_at(*last)
                else:
                    self.hold()
            else:
                self.hold()
            if self.task is Task.LOITER:
                return self._loiter(nav, time_usec, tuple(events))
            return GuidanceOutput(IDLE, tuple(events))
        if target.arrived:
            self._turn_speed = None
            if self._station is None or (self._station.north_m, self._station.east_m) != (
                target.leg.end_n,
                target.leg.end_e,
            ):
                self._station = StationKeeper(target.leg.end_n, target.leg.end_e)
            out = self._loiter(nav, time_usec, tuple(events))
            return GuidanceOutput(out.setpoint, out.events, None, out.distance_m, out.target_ne)
        self._station = None
        return self._follow(nav, target.leg, target.speed_mps, target.final, tuple(events), corner)

    def _follow(
        self,
        nav: NavState,
        leg: Leg,
        speed: float | None,
        final: bool,
        events: tuple[GuidanceEvent, ...],
        corner: tuple[float, float] | None = None,
    ) -> GuidanceOutput:
        p = self._params
        speed_mps = p["WP_SPEED"] if speed is None else speed
        distance = leg.distance_to_end(nav.north_m, nav.east_m)
        along, cross = leg.along_cross(nav.north_m, nav.east_m)
        if final:
            # Plan to stop at the end: v = sqrt(2 a d), and near the end no faster than the
            # boat coasts to a stop from (LOIT_KP d: a jet brakes only by its drag, which
            # fades with the speed), never slower than WP_SPEED_MIN.
            braking = math.sqrt(2.0 * p["WP_ACCEL"] * distance)
            coasting = p["LOIT_KP"] * distance
            speed_mps = min(speed_mps, max(p["WP_SPEED_MIN"], min(braking, coasting)))
        elif corner is not None:
            corner_mps, lead = corner
            to_turn = leg.length_m - along - lead
            speed_mps = approach_speed_mps(speed_mps, corner_mps, to_turn, p["WP_ACCEL"])
        course = los_course(leg, nav.north_m, nav.east_m, p["WP_LOOKAHEAD"])
        if self._turn_speed is not None:
            # Out of a corner: steer the new leg's heading until nearly on it, then the
            # line-of-sight law.
            turned = wrap_pi(leg.angle_rad - self._crab.crab_rad - nav.yaw_rad)
            if abs(turned) < TURN_DONE_RAD:
                self._turn_speed = None
            else:
                course = leg.angle_rad
                # A jet's turning moment is its thrust: ask for more speed while it turns,
                # so the speed loop's feed-forward opens the throttle at once.
                speed_mps += p["WP_TURN_BOOST"]
        yaw_sp = course - self._crab.crab_rad
        yaw_sp = math.remainder(yaw_sp, math.tau)
        return GuidanceOutput(
            Setpoint(speed_mps=speed_mps, yaw_rad=yaw_sp),
            events,
            cross,
            distance,
            (leg.end_n, leg.end_e),
        )

    def _loiter(
        self, nav: NavState, time_usec: int, events: tuple[GuidanceEvent, ...]
    ) -> GuidanceOutput:
        assert self._station is not None
        gps = self._gps_velocity
        fresh = gps is not None and time_usec - gps[0] <= GPS_VELOCITY_FRESH_USEC
        sp = self._station.update(
            nav, self._params, time_usec, (gps[1], gps[2]) if gps is not None and fresh else None
        )
        return GuidanceOutput(
            sp,
            events,
            None,
            self._station.distance_m(nav),
            (self._station.north_m, self._station.east_m),
        )

    @property
    def cross_track_leg(self) -> Leg | None:
        """The leg currently followed, if any."""
        if self.task is Task.MISSION and self.mission is not None:
            target = self.mission.target()
            return None if target is None else target.leg
        if self.task in (Task.RTL, Task.GOTO):
            return self._leg
        return None
