"""The mission protocol as MAVProxy and MAVSDK drive it, with drops, duplicates and reorders."""

from __future__ import annotations

from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav
from test_gcs_support import HOME, GcsWire, make_server, of_type, texts

from autopilot.mission_items import DO_CHANGE_SPEED, NAV_WAYPOINT

pytestmark = pytest.mark.timeout(30)
FENCE = mav.MAV_MISSION_TYPE_FENCE
GLOBAL_REL_INT = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def waypoint(seq: int, north_deg: float = 0.0, command: int = NAV_WAYPOINT, **kw: Any) -> Any:
    fields: dict[str, Any] = {
        "target_system": 1,
        "target_component": 1,
        "seq": seq,
        "frame": GLOBAL_REL_INT,
        "command": command,
        "current": 0,
        "autocontinue": 1,
        "param1": 0.0,
        "param2": 0.0,
        "param3": 0.0,
        "param4": 0.0,
        "x": round((HOME[0] + north_deg) * 1e7),
        "y": round(HOME[1] * 1e7),
        "z": 0.0,
        "mission_type": 0,
    }
    fields.update(kw)
    return mav.MAVLink_mission_item_int_message(**fields)


def plan(n: int) -> list[Any]:
    """Home plus n waypoints 0.0005 degrees of latitude apart."""
    return [waypoint(seq, 0.0005 * seq) for seq in range(n + 1)]


def requested(replies: list[Any]) -> list[int]:
    return [m.seq for m in of_type(replies, "MISSION_REQUEST_INT")]


def acks(replies: list[Any]) -> list[int]:
    return [m.type for m in of_type(replies, "MISSION_ACK")]


def upload(wire: GcsWire, items: list[Any], now: float = 0.0) -> list[Any]:
    """A well-behaved upload: answer every request at once. Returns the last replies."""
    replies = wire.send(mav.MAVLink_mission_count_message(1, 1, len(items), 0), now)
    while requested(replies):
        replies = wire.send(items[requested(replies)[0]], now)
    return replies


def test_first_request_comes_at_once_addressed_to_the_sender() -> None:
    server, _ = make_server()
    wire = GcsWire(server, sysid=245, compid=190)
    replies = wire.send(mav.MAVLink_mission_count_message(1, 1, 3, 0), 0.0)
    (request,) = of_type(replies, "MISSION_REQUEST_INT")
    assert (request.seq, request.target_system, request.target_component) == (0, 245, 190)
    assert request.mission_type == 0


def test_full_upload_hands_the_mission_to_the_vehicle() -> None:
    server, vehicle = make_server()
    wire = GcsWire(server)
    replies = upload(wire, plan(3))
    assert acks(replies) == [mav.MAV_MISSION_ACCEPTED]
    (mission,) = vehicle.missions
    assert [item.seq for item in mission] == [0, 1, 2, 3]
    assert mission[2].lat_deg == pytest.approx(HOME[0] + 0.001, abs=1e-7)
    assert mission[2].lon_deg == pytest.approx(HOME[1], abs=1e-7)
    assert mission[2].frame == GLOBAL_REL_INT


def test_a_dropped_item_is_requested_again_after_the_timeout() -> None:
    server, vehicle = make_server(mission_timeout_s=1.0)
    wire = GcsWire(server)
    items = plan(2)
    replies = wire.send(mav.MAVLink_mission_count_message(1, 1, 3, 0), 0.0)
    assert requested(replies) == [0]
    assert requested(wire.send(items[0], 0.1)) == [1]
    # Item 1 is lost on the way; nothing happens before the timeout...
    assert requested(wire.tick(0.5)) == []
    assert requested(wire.tick(1.05)) == []
    # ...and once it passes, the vehicle asks again for the same item.
    assert requested(wire.tick(1.11)) == [1]
    assert requested(wire.send(items[1], 1.2)) == [2]
    assert acks(wire.send(items[2], 1.3)) == [mav.MAV_MISSION_ACCEPTED]
    assert len(vehicle.missions[-1]) == 3


def test_an_upload_gives_up_after_the_retries_and_keeps_the_old_mission() -> None:
    server, vehicle = make_server(mission_timeout_s=1.0, mission_retries=3)
    wire = GcsWire(server)
    upload(wire, plan(1))
    wire.send(mav.MAVLink_mission_count_message(1, 1, 4, 0), 10.0)
    rerequests, final = 0, []
    for step in range(1, 60):
        out = wire.tick(10.0 + step * 0.1)
        rerequests += len(requested(out))
        if acks(out):
            final = out
            break
    assert rerequests == 3
    assert acks(final) == [mav.MAV_MISSION_OPERATION_CANCELLED]
    assert "timed out waiting for item 0" in texts(final)[0]
    assert len(vehicle.missions) == 1 and len(server.mission) == 2


def test_duplicates_are_tolerated_and_not_answered_twice() -> None:
    server, vehicle = make_server()
    wire = GcsWire(server)
    items = plan(2)
    wire.send(mav.MAVLink_mission_count_message(1, 1, 3, 0), 0.0)
    assert requested(wire.send(items[0], 0.0)) == [1]
    assert wire.send(items[0], 0.0) == []
    assert requested(wire.send(items[1], 0.0)) == [2]
    assert acks(wire.send(items[2], 0.0)) == [mav.MAV_MISSION_ACCEPTED]
    assert [item.seq for item in vehicle.missions[-1]] == [0, 1, 2]


def test_out_of_order_items_are_kept_and_the_lowest_missing_is_asked_for() -> None:
    server, vehicle = make_server()
    wire = GcsWire(server)
    items = plan(3)
    wire.send(mav.MAVLink_mission_count_message(1, 1, 4, 0), 0.0)
    assert requested(wire.send(items[2], 0.0)) == [0]
    assert requested(wire.send(items[0], 0.0)) == [1]
    assert requested(wire.send(items[1], 0.0)) == [3]
    assert acks(wire.send(items[3], 0.0)) == [mav.MAV_MISSION_ACCEPTED]
    assert [item.lat_deg for item in vehicle.missions[-1]] == pytest.approx(
        [HOME[0] + 0.0005 * s for s in range(4)], abs=1e-7
    )


def test_legacy_mission_item_is_accepted_during_an_upload() -> None:
    server, vehicle = make_server()
    wire = GcsWire(server)
    wire.send(mav.MAVLink_mission_count_message(1, 1, 2, 0), 0.0)
    for seq in range(2):
        legacy = mav.MAVLink_mission_item_message(
            1, 1, seq, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, NAV_WAYPOINT, 0, 1,
            0.0, 0.0, 0.0, 0.0, HOME[0] + 0.001 * seq, HOME[1], 0.0, 0,
        )  # fmt: skip
        replies = wire.send(legacy, 0.0)
    assert acks(replies) == [mav.MAV_MISSION_ACCEPTED]
    # Legacy x/y are float32 degrees: about 4e-6 degrees (0.4 m) of resolution here.
    assert vehicle.missions[-1][1].lat_deg == pytest.approx(HOME[0] + 0.001, abs=1e-5)


@pytest.mark.parametrize(
    ("bad", "error", "reason"),
    [
        (waypoint(2, command=31000), mav.MAV_MISSION_UNSUPPORTED, "not supported"),
        (waypoint(2, frame=mav.MAV_FRAME_LOCAL_NED), mav.MAV_MISSION_UNSUPPORTED_FRAME, "frame"),
        (waypoint(2, x=0, y=0), mav.MAV_MISSION_INVALID_PARAM5_X, "0, 0"),
        (waypoint(2, y=round(190 * 1e7)), mav.MAV_MISSION_INVALID_PARAM6_Y, "longitude"),
        (
            waypoint(2, command=DO_CHANGE_SPEED, frame=2, param2=40.0),
            mav.MAV_MISSION_INVALID_PARAM2,
            "speed",
        ),
    ],
)
def test_an_invalid_item_ends_the_upload_and_the_old_mission_is_kept(
    bad: Any, error: int, reason: str
) -> None:
    server, vehicle = make_server()
    wire = GcsWire(server)
    upload(wire, plan(1))
    before = server.mission
    items = plan(3)
    items[2] = bad
    replies = upload(wire, items)
    assert acks(replies) == [error]
    assert reason in texts(replies)[0]
    assert server.mission == before and len(vehicle.missions) == 1
    # The next item after the refusal is not part of any upload any more.
    assert acks(wire.send(items[3], 0.0)) == []


def test_a_jump_beyond_the_last_item_is_refused() -> None:
    server, vehicle = make_server()
    items = plan(2)
    items.append(waypoint(3, command=177, frame=2, param1=9.0, param2=1.0))
    replies = upload(GcsWire(server), items)
    assert acks(replies) == [mav.MAV_MISSION_INVALID_PARAM1]
    assert vehicle.missions == []


def test_download_returns_home_as_item_0_then_the_mission() -> None:
    server, vehicle = make_server()
    wire = GcsWire(server)
    items = plan(2)
    items[0] = waypoint(0, x=0, y=0)  # MAVSDK's placeholder home
    upload(wire, items)
    vehicle.update(home_lat_deg=HOME[0] + 0.01, home_lon_deg=HOME[1] - 0.01, mission_current=1)
    (count,) = wire.send(mav.MAVLink_mission_request_list_message(1, 1, 0), 0.0)
    assert (count.get_type(), count.count, count.mission_type) == ("MISSION_COUNT", 3, 0)
    assert (count.target_system, count.target_component) == (255, 190)
    got = [wire.send(mav.MAVLink_mission_request_int_message(1, 1, s, 0), 0.0)[0] for s in range(3)]
    assert [m.get_type() for m in got] == ["MISSION_ITEM_INT"] * 3
    assert (got[0].x, got[0].y) == (round((HOME[0] + 0.01) * 1e7), round((HOME[1] - 0.01) * 1e7))
    assert got[2].x == items[2].x and got[2].y == items[2].y
    assert [m.current for m in got] == [0, 1, 0]


def test_legacy_mission_request_is_answered_with_mission_item_int() -> None:
    server, _ = make_server()
    wire = GcsWire(server)
    upload(wire, plan(1))
    (item,) = wire.send(mav.MAVLink_mission_request_message(1, 1, 1, 0), 0.0)
    assert item.get_type() == "MISSION_ITEM_INT" and item.seq == 1


def test_download_of_an_empty_mission_is_just_home() -> None:
    server, _ = make_server()
    wire = GcsWire(server)
    (count,) = wire.send(mav.MAVLink_mission_request_list_message(1, 1, 0), 0.0)
    assert count.count == 1
    replies = wire.send(mav.MAVLink_mission_request_int_message(1, 1, 5, 0), 0.0)
    assert acks(replies) == [mav.MAV_MISSION_INVALID_SEQUENCE]


def test_fence_and_rally_are_unsupported_and_copy_the_mission_type() -> None:
    server, vehicle = make_server()
    wire = GcsWire(server)
    for mission_type in (FENCE, mav.MAV_MISSION_TYPE_RALLY):
        (ack,) = wire.send(mav.MAVLink_mission_count_message(1, 1, 5, mission_type), 0.0)
        assert (ack.type, ack.mission_type) == (mav.MAV_MISSION_UNSUPPORTED, mission_type)
        (count,) = wire.send(mav.MAVLink_mission_request_list_message(1, 1, mission_type), 0.0)
        assert (count.count, count.mission_type) == (0, mission_type)
        (ack,) = wire.send(mav.MAVLink_mission_clear_all_message(1, 1, mission_type), 0.0)
        assert (ack.type, ack.mission_type) == (mav.MAV_MISSION_UNSUPPORTED, mission_type)
    assert vehicle.missions == []


def test_clear_all_empties_the_mission() -> None:
    server, vehicle = make_server()
    wire = GcsWire(server)
    upload(wire, plan(2))
    (ack,) = wire.send(mav.MAVLink_mission_clear_all_message(1, 1, 0), 0.0)
    assert ack.type == mav.MAV_MISSION_ACCEPTED
    assert vehicle.missions[-1] == [] and server.mission == []


def test_a_second_ground_station_cannot_interleave_an_upload() -> None:
    server, _ = make_server()
    first, second = GcsWire(server, 0), GcsWire(server, 1, sysid=254)
    first.send(mav.MAVLink_mission_count_message(1, 1, 3, 0), 0.0)
    replies = second.send(mav.MAVLink_mission_count_message(1, 1, 2, 0), 0.0)
    assert acks(replies) == [mav.MAV_MISSION_DENIED]
    assert requested(first.send(plan(2)[0], 0.0)) == [1]


def test_set_current_answers_with_mission_current_and_it_is_streamed_on_change() -> None:
    server, vehicle = make_server()
    wire = GcsWire(server)
    upload(wire, plan(3))
    wire.tick(0.0)
    (current,) = wire.send(mav.MAVLink_mission_set_current_message(1, 1, 2), 0.1)
    assert (current.get_type(), current.seq, current.total) == ("MISSION_CURRENT", 2, 3)
    assert vehicle.snap.mission_current == 2
    vehicle.update(mission_current=3)
    assert [m.seq for m in of_type(wire.tick(0.2), "MISSION_CURRENT")] == [3]
    replies = wire.send(mav.MAVLink_mission_set_current_message(1, 1, 9), 0.3)
    assert of_type(replies, "MISSION_CURRENT")[0].seq == 3
    assert "does not exist" in texts(replies)[0]


def test_item_reached_goes_to_every_link() -> None:
    server, _ = make_server()
    server.add_link(0, 0.0)
    server.add_link(1, 0.0)
    server.mission_item_reached(2)
    out = server.tick(0.0)
    for link in (0, 1):
        assert [m.seq for m in of_type(out[link], "MISSION_ITEM_REACHED")] == [2]
