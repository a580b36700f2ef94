"""Corners (where the turn begins, how fast), the turning radius they rely on measured on
the simulated hull, and the scenario metrics that score corners and station keeping."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.guidance import Leg, Navigator, WaypointReached
from autopilot.guidance.mission import MissionRunner
from autopilot.guidance.turns import (
    approach_speed_mps,
    corner_speed_mps,
    turn_angle_rad,
    turn_lead_m,
)
from autopilot.mission_items import NAV_WAYPOINT, MissionItem
from autopilot.params import Params
from drivers.geo import LocalFrame
from drivers.samples import ActuatorCommand
from sitl.config import load_boat_config
from sitl.hull import BoatModel
from sitl.scenario_metrics import (
    LegSpan,
    Truth,
    corner_response,
    split_at_corners,
    station_activity,
)
from sitl.validate import simulate

FRAME = LocalFrame(37.9838, 23.7275)
NORTH = Leg(0.0, 0.0, 40.0, 0.0)
EAST = Leg(40.0, 0.0, 40.0, 40.0)


def wp(seq: int, n: float, e: float) -> MissionItem:
    lat, lon, _ = FRAME.to_geodetic(n, e)
    return MissionItem(seq, NAV_WAYPOINT, 0, 0.0, 0.0, 0.0, 0.0, lat, lon, 0.0)


def test_the_lead_is_the_tangent_circle_plus_the_lag_and_never_takes_a_leg() -> None:
    turn = turn_angle_rad(NORTH, EAST)
    assert turn == pytest.approx(math.pi / 2)
    # R tan(45 deg) + v * lag
    assert turn_lead_m(turn, 0.8, 2.8, 1.2, NORTH, EAST) == pytest.approx(2.8 + 0.96)
    assert turn_lead_m(turn, 0.8, 0.0, 1.2, NORTH, EAST) == 0.0  # WP_TURN_RADIUS 0: at the point
    short = Leg(40.0, 0.0, 40.0, 4.0)
    assert turn_lead_m(turn, 0.8, 2.8, 1.2, NORTH, short) == pytest.approx(2.0)  # half of 4 m
    u_turn = Leg(40.0, 0.0, 0.0, 0.01)
    assert turn_lead_m(turn_angle_rad(NORTH, u_turn), 0.8, 2.8, 0.0, NORTH, u_turn) < 2.8 * 11.5


def test_sharp_turns_slow_down_and_the_boat_brakes_for_them() -> None:
    slow_from = math.radians(45.0)
    assert corner_speed_mps(math.radians(30.0), 1.6, 0.8, slow_from) == 1.6
    assert corner_speed_mps(math.radians(67.5), 1.6, 0.8, slow_from) == pytest.approx(1.2)
    assert corner_speed_mps(math.radians(150.0), 1.6, 0.8, slow_from) == pytest.approx(0.8)
    assert corner_speed_mps(math.radians(150.0), 0.5, 0.8, slow_from) == 0.5  # never faster
    assert approach_speed_mps(1.6, 0.8, 0.0, 0.3) == pytest.approx(0.8)
    assert approach_speed_mps(1.6, 0.8, 2.0, 0.3) == pytest.approx(math.sqrt(0.64 + 1.2))
    assert approach_speed_mps(1.6, 0.8, 50.0, 0.3) == 1.6


def test_a_lead_accepts_the_waypoint_early_but_in_order() -> None:
    mission = MissionRunner([wp(0, 0, 0), wp(1, 40, 0), wp(2, 40, 40)], FRAME)
    mission.start(0.0, 0.0)
    assert mission.update(35.0, 0.0, 2.0, 0, lead_m=4.0) == []  # 5 m short
    events = mission.update(36.5, 0.5, 2.0, 1, lead_m=4.0)
    assert WaypointReached(1) in events and mission.current_seq == 2
    # Beside the leg by more than the lead and the radius, it is not reached early.
    mission = MissionRunner([wp(0, 0, 0), wp(1, 40, 0), wp(2, 40, 40)], FRAME)
    mission.start(0.0, 0.0)
    assert mission.update(37.0, 7.0, 2.0, 0, lead_m=4.0) == []


def test_a_corner_is_turned_early_and_short_legs_are_never_skipped() -> None:
    p = Params()
    navigator = Navigator(p, FRAME)
    # A zig-zag of 3 m legs: shorter than any corner's lead.
    points = [(0, 0), (20, 0), (20, 3), (23, 3), (23, 6), (40, 6)]
    navigator.set_mission([wp(i, n, e) for i, (n, e) in enumerate(points)])
    n, e, yaw = 0.0, 0.0, 0.0
    from autopilot.types import NavState

    def nav(t: int) -> NavState:
        return NavState(t, n, e, 1.0 * math.cos(yaw), 1.0 * math.sin(yaw), yaw, 0.0, 0.0, 0.5,
                        0.01, True, True)  # fmt: skip

    navigator.start_mission(nav(0))
    reached = []
    for k in range(2000):
        out = navigator.update(nav(k * 100_000), k * 100_000)
        reached += [ev.seq for ev in out.events if isinstance(ev, WaypointReached)]
        if out.setpoint.yaw_rad is None:
            break
        err = math.remainder(out.setpoint.yaw_rad - yaw, math.tau)
        yaw += max(-0.1, min(0.1, err))
        n += 0.1 * math.cos(yaw)
        e += 0.1 * math.sin(yaw)
    assert reached == [1, 2, 3, 4, 5]


def test_wp_turn_radius_is_the_simulated_hulls_turning_radius() -> None:
    """Steady turns, nozzle hard over, at throttles from crawling to full: a jet's side
    force grows with thrust as the hull's drag does with speed, so the radius hardly
    changes (2.3 m at 0.14 m/s to 2.8 m at 2.2 m/s). WP_TURN_RADIUS is its upper end."""
    model = BoatModel(load_boat_config())
    radii = []
    for throttle in (0.1, 0.3, 0.6, 1.0):
        s = simulate(model, ActuatorCommand(0, throttle, 1.0, 0.0), 30.0)[-1]
        radii.append(math.hypot(s.u_mps, s.v_mps) / abs(s.r_radps))
    default = Params()["WP_TURN_RADIUS"]
    assert max(radii) == pytest.approx(default, rel=0.05)
    assert min(radii) > 0.8 * default


def truth(north: np.ndarray, east: np.ndarray, **columns: np.ndarray) -> Truth:
    t = np.arange(north.size, dtype=float) * 10_000.0  # a row every 10 ms
    return Truth(t, north, east, np.zeros_like(north), **columns)


def test_corner_response_measures_the_way_past_the_new_leg_and_the_settling() -> None:
    # Up the north leg at 1 m/s, overshoot the east leg (north = 40) by 1.5 m, come back
    # within 1 m after 3 s and stay there.
    s = np.arange(0.0, 80.0, 0.01)
    north = np.where(s < 40.0, s, 40.0 + 1.5 * np.exp(-((s - 40.0 - 1.0) ** 2)))
    east = np.where(s < 40.0, 0.0, s - 40.0)
    tr = truth(north, east)
    before = LegSpan((0.0, 0.0), (40.0, 0.0), 0, int(40e6))
    after = LegSpan((40.0, 0.0), (40.0, 40.0), int(40e6), int(79e6))
    out = corner_response(tr, before, after)
    assert out["turn_deg"] == 90.0
    assert out["overshoot_m"] == pytest.approx(1.5, abs=0.01)
    assert out["settled"] is True
    assert 1.0 < float(out["settle_s"] or 0.0) < 3.0
    assert out["speed_in_mps"] == pytest.approx(1.0, abs=0.01)


def test_corner_overshoot_ends_where_the_boat_has_settled() -> None:
    # Past the east leg by 0.6 m a second after the corner, within 1 m at once; 15 s
    # later, slowing to a short leg's end in a beam current, set 1.5 m across: the leg's
    # wander, not the corner's overshoot.
    s = np.arange(0.0, 80.0, 0.01)
    bump = 0.6 * np.exp(-((s - 41.0) ** 2)) + 1.5 * np.exp(-(((s - 55.0) / 2.0) ** 2))
    north = np.where(s < 40.0, s, 40.0 + bump)
    east = np.where(s < 40.0, 0.0, s - 40.0)
    before = LegSpan((0.0, 0.0), (40.0, 0.0), 0, int(40e6))
    after = LegSpan((40.0, 0.0), (40.0, 40.0), int(40e6), int(79e6))
    out = corner_response(truth(north, east), before, after)
    assert out["settled"] is True and out["settle_s"] == 0.0
    assert out["overshoot_m"] == pytest.approx(0.6, abs=0.01)


def test_legs_are_split_where_the_boat_passes_the_corner() -> None:
    s = np.arange(0.0, 80.0, 0.01)
    tr = truth(np.minimum(s, 40.0), np.maximum(s - 40.0, 0.0))
    legs = [
        LegSpan((0.0, 0.0), (40.0, 0.0), 0, int(36e6)),  # accepted 4 m early
        LegSpan((40.0, 0.0), (40.0, 40.0), int(36e6), int(79e6)),
    ]
    split = split_at_corners(tr, legs)
    assert split[0].t1_usec == split[1].t0_usec == pytest.approx(40e6, abs=2e4)


def test_station_activity_counts_reversals_idle_charge_and_whole_turns() -> None:
    n = 6001  # 60 s
    t = np.arange(n)
    bucket = np.where((t > 1000) & (t < 2000), 1.0, 0.0)  # down once: two reversals
    current = np.where(t < 1500, 1.0, 0.0)  # drawing 1 A per motor for 15 s, then idle
    yaw = np.remainder(np.linspace(0.0, 2.5 * math.tau, n) + math.pi, math.tau) - math.pi
    tr = Truth(
        t * 10_000.0, np.zeros(n), np.zeros(n), yaw,
        bucket=bucket, motor_current_a=current, nozzle_rad=np.zeros(n),
    )  # fmt: skip
    out = station_activity(tr, 0, int(60e6), motors=2, nozzle_max_rad=math.radians(30.0))
    assert out["bucket_reversals_per_min"] == pytest.approx(2.0)
    assert out["motor_idle_share"] == pytest.approx(0.75, abs=0.001)
    assert out["charge_mah"] == pytest.approx(2 * 15.0 / 3.6, rel=1e-3)
    assert out["heading_turns"] == 2
    assert out["nozzle_saturated_share"] == 0.0
