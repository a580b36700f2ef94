"""Issue 8, finding 6: a mission uploaded again in AUTO no longer stops the boat silently.

The real Vehicle behind the real GcsServer, flying the simulator's physics in
process. ArduPilot accepts an upload while AUTO runs and keeps its current item
index; so does this autopilot, and it says so. When the new mission has nothing
left to fly from that item, the mission is done where the boat is (MIS_DONE_BEHAVE),
never a sudden run back to home. Cost: about 1.5 s.
"""

from __future__ import annotations

from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav
from test_gcs_support import GcsWire, command_long, gcs_heartbeat, of_type

from autopilot.config import load_config
from autopilot.gcs import AUTO, GcsServer
from autopilot.params import Params
from autopilot.vehicle import Vehicle
from drivers.geo import LocalFrame
from drivers.samples import ActuatorCommand
from sitl.config import load_boat_config
from sitl.world import Home, World

pytestmark = pytest.mark.timeout(60)
HOME = Home(37.9838, 23.7275, 0.0)
FRAME_USEC = 30_000
LEG_M = 40.0


class Boat:
    """Vehicle, server and simulated world, stepped frame by frame; the test is the clock."""

    def __init__(self) -> None:
        config = load_config()
        self.vehicle = Vehicle(Params(overrides=dict(config.params)), config.estimator)
        self.world = World(load_boat_config(), HOME, seed=3)
        self.server = GcsServer(self.vehicle, self.vehicle.params)
        self.wire = GcsWire(self.server)
        self.command = ActuatorCommand(0, 0.0, 0.0, 0.0)
        self.texts: list[str] = []

    def fly(self, seconds: float) -> list[float]:
        throttles = []
        for _ in range(round(seconds * 1e6 / FRAME_USEC)):
            frame = self.world.advance(self.command, FRAME_USEC)
            mags = {m.time_usec: m for m in frame.mag}
            for imu in frame.imu:
                self.vehicle.on_imu(imu)
                if imu.time_usec in mags:
                    self.vehicle.on_mag(mags[imu.time_usec])
            for fix in frame.gps:
                self.vehicle.on_gps(fix)
            self.command = self.vehicle.tick(frame.time_usec)
            throttles.append(self.command.throttle)
            if frame.time_usec % 1_000_000 < FRAME_USEC:  # the ground station's 1 Hz heartbeat
                self.send(gcs_heartbeat())
            self.texts.extend(m.text for m in self.vehicle.drain_messages())
        return throttles

    def send(self, msg: Any) -> list[Any]:
        replies = self.wire.send(msg, self.world.time_usec / 1e6)
        self.texts.extend(m.text for m in self.vehicle.drain_messages())
        return replies

    def upload(self, north_m: list[float]) -> int:
        frame = LocalFrame(HOME.lat_deg, HOME.lon_deg)
        items = []
        for seq, north in enumerate([0.0, *north_m]):
            lat, lon, _ = frame.to_geodetic(north, 0.0)
            items.append(
                mav.MAVLink_mission_item_int_message(
                    1,
                    1,
                    seq,
                    mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                    16,
                    0,
                    1,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    round(lat * 1e7),
                    round(lon * 1e7),
                    0.0,
                    0,
                )
            )
        replies = self.send(mav.MAVLink_mission_count_message(1, 1, len(items), 0))
        while requests := of_type(replies, "MISSION_REQUEST_INT"):
            replies = self.send(items[requests[0].seq])
        (ack,) = of_type(replies, "MISSION_ACK")
        return int(ack.type)


@pytest.fixture
def boat_on_its_second_leg() -> Boat:
    boat = Boat()
    boat.fly(8.0)  # home at the first fix, the estimate settles
    assert boat.upload([LEG_M, 2 * LEG_M, 3 * LEG_M]) == mav.MAV_MISSION_ACCEPTED
    for command in (command_long(400, 1.0), command_long(176, 1.0, float(AUTO))):
        (ack,) = of_type(boat.send(command), "COMMAND_ACK")
        assert ack.result == mav.MAV_RESULT_ACCEPTED, boat.texts
    throttles = boat.fly(40.0)
    assert boat.vehicle.snapshot().mission_current == 2, boat.texts
    assert min(throttles[-30:]) > 0.1
    return boat


def test_the_same_mission_uploaded_again_in_auto_carries_on_at_the_same_item(
    boat_on_its_second_leg: Boat,
) -> None:
    boat = boat_on_its_second_leg
    boat.texts.clear()
    assert boat.upload([LEG_M, 2 * LEG_M, 3 * LEG_M]) == mav.MAV_MISSION_ACCEPTED
    throttles = boat.fly(3.0)
    snapshot = boat.vehicle.snapshot()
    assert snapshot.custom_mode == AUTO and snapshot.mission_current == 2
    assert min(throttles) > 0.1, "the boat stopped (throttle 0) after the upload"
    assert "Mission replaced in AUTO: continuing at item 2 of 3" in boat.texts


def test_a_new_mission_with_nothing_left_from_the_current_item_ends_where_the_boat_is(
    boat_on_its_second_leg: Boat,
) -> None:
    boat = boat_on_its_second_leg
    boat.texts.clear()
    assert boat.upload([LEG_M]) == mav.MAV_MISSION_ACCEPTED  # one item: the boat is past it
    assert any("nothing to fly from item 2 of 1, loitering here" in t for t in boat.texts)
    north_before = boat.world.state.north_m
    boat.fly(5.0)
    # Loitering where it was told, not running back to home (north 0).
    assert boat.world.state.north_m > north_before - 5.0
