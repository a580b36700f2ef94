"""Guidance: LOS path following, acceptance, mission items, end of mission, RTL, loiter, guided."""

from __future__ import annotations

import itertools
import math

import pytest

from autopilot.guidance import (
    CurrentItemChanged,
    Leg,
    MissionComplete,
    Navigator,
    StationKeeper,
    StationState,
    Task,
    WaypointReached,
    los_course,
)
from autopilot.mission_items import (
    DO_CHANGE_SPEED,
    DO_JUMP,
    NAV_LOITER_TIME,
    NAV_RETURN_TO_LAUNCH,
    NAV_WAYPOINT,
    MissionItem,
)
from autopilot.params import Params
from autopilot.types import NavState, Setpoint
from drivers.geo import LocalFrame

FRAME = LocalFrame(37.9838, 23.7275)
DT = 0.1


def item(seq: int, command: int, n: float = 0.0, e: float = 0.0, p1: float = 0.0, p2: float = 0.0):
    lat, lon, _ = FRAME.to_geodetic(n, e)
    if command in (DO_CHANGE_SPEED, DO_JUMP, NAV_RETURN_TO_LAUNCH):
        lat = lon = 0.0
    return MissionItem(seq, command, 0 if lat else 2, p1, p2, 0.0, 0.0, lat, lon, 0.0)


def wp(seq: int, n: float, e: float, hold_s: float = 0.0) -> MissionItem:
    return item(seq, NAV_WAYPOINT, n, e, p1=hold_s)


class KinematicBoat:
    """Turns at a bounded rate toward the heading wanted; water speed follows the setpoint."""

    def __init__(self, n: float = 0.0, e: float = 0.0, yaw: float = 0.0, current=(0.0, 0.0)):
        self.n, self.e, self.yaw, self.speed = n, e, yaw, 0.0
        self.current = current
        self.t_us = 0

    def nav(self) -> NavState:
        vn = self.speed * math.cos(self.yaw) + self.current[0]
        ve = self.speed * math.sin(self.yaw) + self.current[1]
        return NavState(
            self.t_us, self.n, self.e, vn, ve, self.yaw, 0.0, 0.0, 0.5, 0.01, True, True
        )

    def step(self, sp: Setpoint) -> None:
        if sp.idle:
            self.speed += (0.0 - self.speed) * DT / 1.0
        else:
            self.speed += (sp.speed_mps - self.speed) * min(1.0, DT / 1.0)
            if sp.yaw_rad is not None:
                err = math.remainder(sp.yaw_rad - self.yaw, math.tau)
                rate = max(-0.6, min(0.6, 1.5 * err))
                self.yaw = math.remainder(self.yaw + rate * DT, math.tau)
        nav = self.nav()
        self.n += nav.vel_north_mps * DT
        self.e += nav.vel_east_mps * DT
        self.t_us += int(DT * 1e6)


def run(nav: Navigator, boat: KinematicBoat, seconds: float):
    """Step the pair; collect every output."""
    outs = []
    for _ in range(int(seconds / DT)):
        out = nav.update(boat.nav(), boat.t_us)
        outs.append(out)
        boat.step(out.setpoint)
    return outs


def events_of(outs) -> list:
    return [e for o in outs for e in o.events]


def test_leg_geometry_signs() -> None:
    leg = Leg(0.0, 0.0, 100.0, 0.0)
    assert leg.along_cross(10.0, 5.0) == pytest.approx((10.0, 5.0))  # east of a north leg: +
    assert leg.along_cross(10.0, -5.0) == pytest.approx((10.0, -5.0))
    # To starboard of the line the course wanted turns to port, toward the line.
    assert los_course(leg, 10.0, 5.0, 5.0) == pytest.approx(-math.pi / 4)
    assert los_course(leg, 10.0, 0.0, 5.0) == pytest.approx(0.0)
    assert leg.passed_end(100.1, 30.0) and not leg.passed_end(99.0, 0.0)


def test_los_converges_to_the_leg_from_an_offset_start() -> None:
    p = Params()
    navigator = Navigator(p, FRAME)
    navigator.set_mission([wp(0, 0, 0), wp(1, 0, 0), wp(2, 150.0, 0.0)])
    boat = KinematicBoat(n=0.0, e=0.0)
    navigator.start_mission(boat.nav())
    run(navigator, boat, 5)  # reach wp 1 at the start point
    boat.e = 15.0  # pushed 15 m to starboard of the leg
    outs = run(navigator, boat, 60)
    cross = [abs(o.cross_track_m) for o in outs if o.cross_track_m is not None]
    assert cross[0] > 14.0
    assert cross[-1] < 0.1
    # Converges without crossing far over to the other side.
    assert min(o.cross_track_m for o in outs if o.cross_track_m is not None) > -1.0


def test_first_leg_starts_where_the_boat_was() -> None:
    navigator = Navigator(Params(), FRAME)
    navigator.set_mission([wp(0, 0, 0), wp(1, 50.0, 0.0)])
    boat = KinematicBoat(n=0.0, e=20.0)
    navigator.start_mission(boat.nav())
    out = navigator.update(boat.nav(), 0)
    assert out.cross_track_m == pytest.approx(0.0)
    assert out.setpoint.yaw_rad == pytest.approx(math.atan2(-20.0, 50.0))


def test_acceptance_radius_reaches_and_advances() -> None:
    p = Params(overrides={"WP_RADIUS": 3.0, "WP_TURN_RADIUS": 0.0})  # no early turn
    navigator = Navigator(p, FRAME)
    navigator.set_mission([wp(0, 0, 0), wp(1, 30.0, 0.0), wp(2, 30.0, 30.0)])
    boat = KinematicBoat()
    navigator.start_mission(boat.nav())
    reached_at = None
    for _ in range(400):
        out = navigator.update(boat.nav(), boat.t_us)
        if WaypointReached(1) in out.events:
            reached_at = math.hypot(30.0 - boat.n, boat.e)
            assert CurrentItemChanged(2) in out.events
            break
        boat.step(out.setpoint)
    assert reached_at is not None and reached_at <= 3.0


def test_passing_the_end_line_counts_as_reached() -> None:
    p = Params(overrides={"WP_RADIUS": 1.0})
    navigator = Navigator(p, FRAME)
    navigator.set_mission([wp(0, 0, 0), wp(1, 20.0, 0.0), wp(2, 40.0, 0.0)])
    boat = KinematicBoat(yaw=0.0)
    navigator.start_mission(boat.nav())
    navigator.update(boat.nav(), 0)
    # Beside the waypoint, 6 m off, outside the radius but past the line square to the leg.
    boat.n, boat.e = 20.5, 6.0
    out = navigator.update(boat.nav(), 100_000)
    assert WaypointReached(1) in out.events
    boat.n, boat.e = 19.0, 6.0
    navigator2 = Navigator(p, FRAME)
    navigator2.set_mission([wp(0, 0, 0), wp(1, 20.0, 0.0), wp(2, 40.0, 0.0)])
    navigator2.start_mission(KinematicBoat().nav())
    assert WaypointReached(1) not in navigator2.update(boat.nav(), 0).events


def test_do_change_speed_sets_the_following_legs() -> None:
    p = Params(overrides={"WP_SPEED": 1.5})
    navigator = Navigator(p, FRAME)
    mission = [
        wp(0, 0, 0),
        wp(1, 40, 0),
        item(2, DO_CHANGE_SPEED, p2=0.8),
        wp(3, 80, 0),
        wp(4, 200, 0),
    ]
    navigator.set_mission(mission)
    boat = KinematicBoat()
    navigator.start_mission(boat.nav())
    speeds_by_seq: dict[int, float] = {}
    assert navigator.mission is not None
    for _ in range(1200):
        out = navigator.update(boat.nav(), boat.t_us)
        speeds_by_seq.setdefault(navigator.mission.current_seq, out.setpoint.speed_mps)
        boat.step(out.setpoint)
    assert speeds_by_seq[1] == pytest.approx(1.5)
    assert speeds_by_seq[3] == pytest.approx(0.8)
    assert speeds_by_seq[4] == pytest.approx(0.8)


def test_do_jump_repeats_then_continues() -> None:
    navigator = Navigator(Params(), FRAME)
    mission = [wp(0, 0, 0), wp(1, 20, 0), wp(2, 20, 20), item(3, DO_JUMP, p1=1, p2=2), wp(4, 0, 20)]
    navigator.set_mission(mission)
    boat = KinematicBoat()
    navigator.start_mission(boat.nav())
    outs = run(navigator, boat, 400)
    reached = [e.seq for e in events_of(outs) if isinstance(e, WaypointReached)]
    assert reached == [1, 2, 1, 2, 1, 2, 4]
    assert MissionComplete(4) in events_of(outs)


def test_slows_down_for_the_final_waypoint_only() -> None:
    p = Params(
        overrides={
            "WP_SPEED": 3.0,
            "WP_ACCEL": 0.2,
            "LOIT_KP": 0.2,
            "WP_SPEED_MIN": 0.3,
            "WP_RADIUS": 0.5,
        }
    )
    navigator = Navigator(p, FRAME)
    navigator.set_mission([wp(0, 0, 0), wp(1, 30, 0), wp(2, 60, 0)])
    boat = KinematicBoat()
    navigator.start_mission(boat.nav())
    boat.n = 27.0
    assert navigator.update(boat.nav(), 0).setpoint.speed_mps == pytest.approx(3.0)
    navigator.set_mission([wp(0, 0, 0), wp(1, 30, 0)])
    navigator.start_mission(KinematicBoat().nav())

    def speed(before_m: float) -> float:
        boat.n = 30.0 - before_m
        return navigator.update(boat.nav(), 0).setpoint.speed_mps

    assert speed(16.0) == pytest.approx(math.sqrt(2 * 0.2 * 16.0))  # braking at WP_ACCEL
    assert speed(5.0) == pytest.approx(0.2 * 5.0)  # no faster than it coasts to a stop from
    assert speed(1.0) == pytest.approx(0.3)  # never slower than WP_SPEED_MIN


@pytest.mark.parametrize("behave", [0, 1])
def test_end_of_mission_loiters_or_holds(behave: int) -> None:
    navigator = Navigator(Params(overrides={"MIS_DONE_BEHAVE": behave}), FRAME)
    navigator.set_mission([wp(0, 0, 0), wp(1, 20, 0)])
    boat = KinematicBoat()
    navigator.start_mission(boat.nav())
    outs = run(navigator, boat, 60)
    assert MissionComplete(1) in events_of(outs)
    last = outs[-1]
    if behave:
        assert navigator.task is Task.LOITER
        assert last.target_ne == pytest.approx((20.0, 0.0))
        assert math.hypot(boat.n - 20.0, boat.e) < Params()["LOIT_RADIUS"]
        assert last.setpoint.idle  # inside the radius it rests, the motor idle
    else:
        assert navigator.task is Task.HOLD
        assert last.setpoint.idle


def test_loiter_time_waits_then_moves_on() -> None:
    navigator = Navigator(Params(), FRAME)
    navigator.set_mission([wp(0, 0, 0), item(1, NAV_LOITER_TIME, 10, 0, p1=20.0), wp(2, 10, 20)])
    boat = KinematicBoat()
    navigator.start_mission(boat.nav())
    t_reached = t_next = None
    for _ in range(1000):
        out = navigator.update(boat.nav(), boat.t_us)
        if WaypointReached(1) in out.events:
            t_reached = boat.t_us
        if CurrentItemChanged(2) in out.events:
            t_next = boat.t_us
            break
        boat.step(out.setpoint)
    assert t_reached is not None and t_next is not None
    assert (t_next - t_reached) * 1e-6 == pytest.approx(20.0, abs=0.15)


@pytest.mark.parametrize("behave", [0, 1])
def test_rtl_goes_home_then_loiters_or_holds(behave: int) -> None:
    navigator = Navigator(Params(overrides={"RTL_DONE_BEHAVE": behave}), FRAME)
    navigator.set_mission([wp(0, 5, 5), wp(1, 40, 0)])
    boat = KinematicBoat(n=40.0, e=-10.0, yaw=math.pi)
    navigator.start_rtl(boat.nav())
    assert navigator.task is Task.RTL
    run(navigator, boat, 90)
    if behave:
        assert navigator.task is Task.LOITER
        assert math.hypot(boat.n - 5.0, boat.e - 5.0) < Params()["LOIT_RADIUS"]
    else:
        assert navigator.task is Task.HOLD


def test_mission_rtl_item_returns_home() -> None:
    navigator = Navigator(Params(), FRAME)
    navigator.set_mission([wp(0, 0, 0), wp(1, 30, 0), item(2, NAV_RETURN_TO_LAUNCH)])
    boat = KinematicBoat()
    navigator.start_mission(boat.nav())
    outs = run(navigator, boat, 120)
    assert [e.seq for e in events_of(outs) if isinstance(e, WaypointReached)] == [1, 2]
    assert math.hypot(boat.n, boat.e) < 2.5


def test_station_keeping_rests_inside_the_radius_in_still_water() -> None:
    navigator = Navigator(Params(), FRAME)
    boat = KinematicBoat(n=0.5, e=0.5)
    navigator.loiter_at(0.0, 0.0)
    outs = run(navigator, boat, 120)
    assert all(o.setpoint.idle for o in outs)
    assert navigator._station is not None and navigator._station.state is StationState.REST


def test_station_keeping_averages_the_gps_bias_but_takes_a_corrected_estimate_at_once() -> None:
    keeper = StationKeeper(0.0, 0.0)
    p = Params()

    def nav(t_s: float, north_m: float) -> NavState:
        return NavState(int(t_s * 1e6), north_m, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5, 0.01,
                        True, True)  # fmt: skip

    keeper.update(nav(0.0, 0.0), p, 0)
    # A still boat whose estimate wanders 1 m with the bias: the position steered by
    # moves a little of it, not all.
    steady = keeper._steady_position(nav(1.0, 1.0), 1.0, (0.0, 0.0))
    assert 0.0 < steady[0] < 0.05
    # A fix back after an outage moves the estimate 8 m: that is no bias, it is taken.
    assert keeper._steady_position(nav(2.0, 8.0), 1.0, (0.0, 0.0)) == (8.0, 0.0)


def test_station_keeping_in_a_current_returns_bow_first_then_holds_without_the_bucket() -> None:
    p = Params()
    navigator = Navigator(p, FRAME)
    # Water flows east at 0.3 m/s; the boat faces west, into it.
    boat = KinematicBoat(n=0.0, e=0.0, yaw=-math.pi / 2, current=(0.0, 0.3))
    navigator.loiter_at(0.0, 0.0)
    outs = run(navigator, boat, 300)
    station = navigator._station
    assert station is not None
    # It rested, was pushed out, came back bow first and now holds the point with thrust.
    assert any(o.setpoint.idle for o in outs[:200])
    assert station.state in (StationState.HOLD, StationState.RETURN)
    assert all(o.setpoint.speed_mps >= 0.0 for o in outs)  # never astern, never the bucket
    assert max(o.distance_m for o in outs[-1500:]) < p["LOIT_RADIUS"] + 0.5


def test_a_point_dead_astern_is_backed_up_to_without_turning_round() -> None:
    navigator = Navigator(Params(), FRAME)
    navigator.loiter_at(0.0, 0.0)
    boat = KinematicBoat(n=3.0, e=0.0, yaw=0.0)  # facing north, the point 3 m astern
    out = navigator.update(boat.nav(), 0)
    assert math.copysign(1.0, out.setpoint.speed_mps) < 0.0  # astern (bucket down)
    assert out.setpoint.yaw_rad == pytest.approx(0.0, abs=1e-9)
    outs = run(navigator, boat, 60)
    assert math.hypot(boat.n, boat.e) < Params()["LOIT_RADIUS"]
    assert abs(boat.yaw) < math.radians(20.0)  # it backed up, it did not turn round
    # LOIT_TYPE 1 (ArduPilot's "always face bow towards target point"): it turns instead.
    navigator = Navigator(Params(overrides={"LOIT_TYPE": 1}), FRAME)
    navigator.loiter_at(0.0, 0.0)
    out = navigator.update(KinematicBoat(n=3.0, e=0.0, yaw=0.0).nav(), 0)
    assert out.setpoint.speed_mps >= 0.0
    assert abs(out.setpoint.yaw_rad) == pytest.approx(math.pi, abs=1e-6)
    assert outs[-1].setpoint.idle


def test_station_keeping_does_not_chatter_at_the_edge() -> None:
    """Position noise across the radius: one return, then rest, not a return every tick."""
    navigator = Navigator(Params(), FRAME)
    navigator.loiter_at(0.0, 0.0)
    station_states = []
    for k in range(200):
        n = 2.05 if k % 2 else 1.95  # the estimate flickers across LOIT_RADIUS
        nav = KinematicBoat(n=n, e=0.0, yaw=0.0).nav()
        navigator.update(nav, k * 100_000)
        assert navigator._station is not None
        station_states.append(navigator._station.state)
    changes = sum(a is not b for a, b in itertools.pairwise(station_states))
    assert changes <= 2


def test_crab_compensation_removes_the_cross_current_offset() -> None:
    def steady_cross(tc: float) -> float:
        navigator = Navigator(Params(overrides={"WP_CRAB_TC": tc}), FRAME)
        navigator.set_mission([wp(0, 0, 0), wp(1, 300, 0)])
        boat = KinematicBoat(current=(0.0, 0.3))
        navigator.start_mission(boat.nav())
        outs = run(navigator, boat, 120)
        return abs(outs[-1].cross_track_m or 0.0)

    assert steady_cross(0.0) > 0.5  # LOS alone: lookahead * tan(crab)
    assert steady_cross(3.0) < 0.1


def test_guided_goto_then_loiter_and_heading_hold() -> None:
    navigator = Navigator(Params(), FRAME)
    boat = KinematicBoat()
    navigator.goto(boat.nav(), 0.0, 25.0, speed=1.0)
    assert navigator.update(boat.nav(), 0).setpoint.speed_mps == pytest.approx(1.0)
    run(navigator, boat, 60)
    assert navigator.task is Task.LOITER
    assert math.hypot(boat.n, boat.e - 25.0) < Params()["LOIT_RADIUS"]
    navigator.hold_heading(1.0, 0.7)
    assert navigator.update(boat.nav(), 0).setpoint == Setpoint(0.7, 1.0)


def test_start_without_mission_is_refused() -> None:
    navigator = Navigator(Params(), FRAME)
    assert navigator.start_mission(KinematicBoat().nav()) == "no mission loaded"
    navigator.set_mission([wp(0, 0, 0), item(1, DO_CHANGE_SPEED, p2=1.0)])
    assert navigator.start_mission(KinematicBoat().nav()) == "no mission loaded"
