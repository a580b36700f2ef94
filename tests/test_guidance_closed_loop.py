"""Closed loop on the simulator's physics (sitl.world.World in-process, truth as NavState).

These are the figures the default gains were tuned for: a 90 degree heading
step at cruise speed, and a 60 m leg across a 0.3 m/s current.
"""

from __future__ import annotations

import math

from autopilot.control.loops import Controllers
from autopilot.guidance import MissionComplete, Navigator
from autopilot.mission_items import NAV_WAYPOINT, MissionItem
from autopilot.params import Params
from autopilot.types import NavState, Setpoint
from drivers.geo import LocalFrame
from sitl.config import BoatConfig, EnvironmentConfig
from sitl.hull import BoatState
from sitl.world import Home, World

HOME = (37.9838, 23.7275)
FRAME_US = 30_000  # one control tick per simulator frame


def truth_nav(s: BoatState) -> NavState:
    return NavState(
        s.time_usec,
        s.north_m,
        s.east_m,
        s.vel_north_mps,
        s.vel_east_mps,
        math.remainder(s.yaw_rad, math.tau),
        s.r_radps,
        0.0,
        0.1,
        0.01,
        True,
        True,
    )


def test_heading_step_of_90_degrees_at_cruise_overshoots_less_than_10_percent() -> None:
    params = Params()
    controllers = Controllers(params)
    world = World(BoatConfig(), Home(*HOME, 0.0), seed=1)
    after: list[float] = []
    for k in range(int(40.0 / 0.03)):
        state = world.state
        yaw_sp = math.pi / 2 if k * 0.03 >= 20.0 else 0.0
        command = controllers.update(
            truth_nav(state), Setpoint(params["CRUISE_SPEED"], yaw_sp), state.rpm, state.time_usec
        )
        world.advance(command, FRAME_US)
        if yaw_sp:
            after.append(math.degrees(math.remainder(world.state.yaw_rad, math.tau)))
        elif k * 0.03 > 19.0:
            assert abs(world.state.u_mps - params["CRUISE_SPEED"]) < 0.05  # at cruise speed
    overshoot = (max(after) - 90.0) / 90.0
    assert overshoot < 0.10
    assert abs(after[-1] - 90.0) < 2.0
    settled = max(i for i, y in enumerate(after) if abs(y - 90.0) > 5.0) * 0.03
    assert settled < 10.0


def test_60_m_leg_across_a_0_3_mps_current_tracks_within_1_5_m_rms() -> None:
    params = Params()
    frame = LocalFrame(*HOME)
    lat, lon, _ = frame.to_geodetic(60.0, 0.0)
    mission = [
        MissionItem(0, NAV_WAYPOINT, 0, 0, 0, 0, 0, HOME[0], HOME[1], 0),
        MissionItem(1, NAV_WAYPOINT, 0, 0, 0, 0, 0, lat, lon, 0),
    ]
    navigator = Navigator(params, frame)
    navigator.set_mission(mission)
    controllers = Controllers(params)
    current = EnvironmentConfig(current_speed_mps=0.3, current_towards_deg=90.0)
    world = World(BoatConfig(), Home(*HOME, 0.0), seed=1, environment=current)
    assert navigator.start_mission(truth_nav(world.state)) is None
    cross: list[float] = []
    complete = False
    for _ in range(int(120.0 / 0.03)):
        state = world.state
        nav = truth_nav(state)
        out = navigator.update(nav, state.time_usec)
        if any(isinstance(e, MissionComplete) for e in out.events):
            complete = True
            break
        world.advance(controllers.update(nav, out.setpoint, state.rpm, state.time_usec), FRAME_US)
        # Measured from truth against the straight leg, as the scenario runner does.
        cross.append(world.state.east_m)
    rms = math.sqrt(sum(x * x for x in cross) / len(cross))
    assert complete
    assert rms < 1.5
    assert max(abs(x) for x in cross) < 1.5
