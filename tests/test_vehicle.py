"""The Vehicle core in-process, fed by the simulator's world (no sockets)."""

from __future__ import annotations

from autopilot.config import load_config
from autopilot.mission_items import NAV_WAYPOINT, MissionItem
from autopilot.modes import AUTO, HOLD
from autopilot.params import Params
from autopilot.vehicle import Vehicle
from drivers.samples import ActuatorCommand
from sitl.config import load_boat_config
from sitl.world import Home, World

HOME = Home(37.9838, 23.7275, 0.0)
FRAME_USEC = 30_000


def fly(vehicle: Vehicle, world: World, seconds: float) -> None:
    command = ActuatorCommand(0, 0.0, 0.0, 0.0)
    for _ in range(round(seconds * 1e6 / FRAME_USEC)):
        frame = world.advance(command, FRAME_USEC)
        mags = {m.time_usec: m for m in frame.mag}
        for imu in frame.imu:
            vehicle.on_imu(imu)
            if imu.time_usec in mags:
                vehicle.on_mag(mags[imu.time_usec])
        for fix in frame.gps:
            vehicle.on_gps(fix)
        command = vehicle.tick(frame.time_usec)


def make() -> tuple[Vehicle, World]:
    config = load_config()
    vehicle = Vehicle(Params(overrides=dict(config.params)), config.estimator)
    return vehicle, World(load_boat_config(), HOME, seed=2)


def test_home_is_set_at_the_first_fix_and_arming_waits_for_it() -> None:
    vehicle, world = make()
    assert vehicle.arm(True, False) == "PreArm: waiting for a GPS fix to set home"
    fly(vehicle, world, 10.0)
    assert vehicle.home is not None
    assert abs(vehicle.home[0] - HOME.lat_deg) < 1e-4 and abs(vehicle.home[1] - HOME.lon_deg) < 1e-4
    assert vehicle.arm(True, False) is None
    assert vehicle.snapshot().armed


def test_auto_needs_a_mission_and_says_so() -> None:
    vehicle, world = make()
    fly(vehicle, world, 10.0)
    assert vehicle.set_mode(AUTO) == "AUTO needs a mission with a waypoint"
    lat, lon = vehicle.home or (0.0, 0.0)
    vehicle.set_mission(
        [
            MissionItem(0, NAV_WAYPOINT, 0, 0, 0, 0, 0, lat, lon, 0),
            MissionItem(1, NAV_WAYPOINT, 3, 0, 0, 0, 0, lat + 2e-4, lon, 0),
        ]
    )
    assert vehicle.set_mode(AUTO) is None
    assert vehicle.snapshot().custom_mode == AUTO


def test_reboot_starts_the_estimate_and_home_again_but_not_when_armed() -> None:
    vehicle, world = make()
    fly(vehicle, world, 10.0)
    assert vehicle.arm(True, False) is None
    assert vehicle.reboot() == "disarm before rebooting"
    assert vehicle.arm(False, False) is None
    observers = len(vehicle.params._observers)  # the old loops must stop following params
    assert vehicle.reboot() is None
    assert len(vehicle.params._observers) == observers - 1
    assert vehicle.home is None and vehicle.machine is None
    assert vehicle.snapshot().custom_mode == HOLD
    assert any("Rebooting" in m.text for m in vehicle.drain_messages())
    fly(vehicle, world, 5.0)
    assert vehicle.home is not None  # set again at the next good fix


def test_guided_and_mission_speeds_are_bounded_by_wp_speeds_range() -> None:
    vehicle, world = make()
    fly(vehicle, world, 10.0)
    lat, lon = vehicle.home or (0.0, 0.0)
    assert vehicle.reposition(lat + 1e-4, lon, 1e38) == "speed 1e+38 m/s outside [0, 10]"
    assert vehicle.set_guided_heading(0.0, -1.0) == "speed -1 m/s outside [0, 10]"
    assert vehicle.change_speed(0.0) == "speed 0 m/s outside (0, 10]"
    assert vehicle.change_speed(float("nan")) == "speed nan m/s outside (0, 10]"
    assert vehicle.change_speed(2.0) is None
    assert vehicle.reposition(lat + 1e-4, lon, 1.5) is None
