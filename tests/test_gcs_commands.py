"""Commands and request messages: ACKs, reasons, addressing, TIMESYNC, MAVFTP refusal."""

from __future__ import annotations

import math
import struct
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav
from test_gcs_support import HOME, GcsWire, command_long, make_server, of_type, texts

from autopilot.gcs import AUTO, CAPABILITIES, GUIDED, HOLD, MANUAL, RTL

pytestmark = pytest.mark.timeout(30)
CUSTOM = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


def ack_of(replies: list[Any], command: int) -> Any:
    (ack,) = [m for m in of_type(replies, "COMMAND_ACK") if m.command == command]
    assert (ack.target_system, ack.target_component) == (255, 190)
    return ack


def test_unknown_command_is_unsupported() -> None:
    server, _ = make_server()
    replies = GcsWire(server).send(command_long(31999), 0.0)
    assert ack_of(replies, 31999).result == mav.MAV_RESULT_UNSUPPORTED
    assert texts(replies) == []


def test_ack_comes_from_the_autopilot_component() -> None:
    server, _ = make_server()
    wire = GcsWire(server)
    data = server.on_message(0, wire.deliver(command_long(31999)), 0.0)[0].pack(wire.vehicle_side)
    parsed = wire.vehicle_parser.parse_char(data)
    assert (parsed.get_srcSystem(), parsed.get_srcComponent()) == (1, 1)


def test_arm_and_disarm() -> None:
    server, vehicle = make_server()
    wire = GcsWire(server)
    replies = wire.send(command_long(400, 1.0), 0.0)
    assert ack_of(replies, 400).result == mav.MAV_RESULT_ACCEPTED
    assert vehicle.snap.armed
    assert ack_of(wire.send(command_long(400, 0.0), 0.0), 400).result == mav.MAV_RESULT_ACCEPTED
    assert not vehicle.snap.armed


@pytest.mark.parametrize("force", [2989.0, 21196.0])
def test_refused_arming_is_denied_with_a_reason_unless_forced(force: float) -> None:
    server, vehicle = make_server()
    vehicle.arm_refusal = "PreArm: GPS has no fix"
    wire = GcsWire(server)
    replies = wire.send(command_long(400, 1.0), 0.0)
    assert ack_of(replies, 400).result == mav.MAV_RESULT_DENIED
    assert texts(replies) == ["PreArm: GPS has no fix"]
    assert not vehicle.snap.armed
    assert ack_of(wire.send(command_long(400, 1.0, force), 0.0), 400).result == 0
    assert vehicle.calls[-1] == ("arm", True, True)


def test_do_set_mode_takes_the_custom_mode_from_param2() -> None:
    server, vehicle = make_server()
    wire = GcsWire(server)
    replies = wire.send(command_long(176, CUSTOM, GUIDED), 0.0)
    assert ack_of(replies, 176).result == mav.MAV_RESULT_ACCEPTED
    assert vehicle.snap.custom_mode == GUIDED
    replies = wire.send(command_long(176, CUSTOM, 2.0), 0.0)
    assert ack_of(replies, 176).result == mav.MAV_RESULT_DENIED
    assert "not a Rover mode" in texts(replies)[0]
    # Modes QGroundControl lists for Rover that this boat does not fly say so by name.
    for mode, name in ((6.0, "FOLLOW"), (7.0, "SIMPLE")):
        server, _ = make_server()  # each its own server: a reason is said once per server
        replies = GcsWire(server).send(command_long(176, CUSTOM, mode), 0.0)
        assert ack_of(replies, 176).result == mav.MAV_RESULT_DENIED
        (text,) = texts(replies)
        assert f"{name} (Rover mode {mode:g}) is not flown by this boat" in text
    assert ack_of(wire.send(command_long(176, 0.0, HOLD), 0.0), 176).result == 2


def test_set_mode_message_is_acked_like_ardupilot() -> None:
    server, vehicle = make_server()
    replies = GcsWire(server).send(mav.MAVLink_set_mode_message(1, CUSTOM, MANUAL), 0.0)
    assert ack_of(replies, 11).result == mav.MAV_RESULT_ACCEPTED
    assert vehicle.snap.custom_mode == MANUAL


def test_rtl_mission_start_and_speed() -> None:
    server, vehicle = make_server()
    wire = GcsWire(server)
    assert ack_of(wire.send(command_long(20), 0.0), 20).result == 0
    assert vehicle.snap.custom_mode == RTL
    replies = wire.send(command_long(300), 0.0)
    assert ack_of(replies, 300).result == mav.MAV_RESULT_DENIED
    assert texts(replies) == ["no mission loaded"]
    vehicle.update(mission_count=3)
    assert ack_of(wire.send(command_long(300), 0.0), 300).result == 0
    assert vehicle.snap.custom_mode == AUTO
    assert ack_of(wire.send(command_long(178, 1.0, 2.5), 0.0), 178).result == 0
    assert vehicle.calls[-1] == ("change_speed", 2.5)
    assert ack_of(wire.send(command_long(178, 1.0, -3.0), 0.0), 178).result == 2


def test_reposition_by_command_int_and_command_long() -> None:
    server, vehicle = make_server()
    wire = GcsWire(server)
    lat, lon = HOME[0] + 0.001, HOME[1] + 0.002
    as_int = mav.MAVLink_command_int_message(
        1, 1, mav.MAV_FRAME_GLOBAL_INT, 192, 0, 0,
        -1.0, 1.0, 0.0, math.nan, round(lat * 1e7), round(lon * 1e7), 0.0,
    )  # fmt: skip
    assert ack_of(wire.send(as_int, 0.0), 192).result == mav.MAV_RESULT_ACCEPTED
    _, got_lat, got_lon, speed = vehicle.calls[-1]
    assert (got_lat, got_lon, speed) == (pytest.approx(lat), pytest.approx(lon), None)
    replies = wire.send(command_long(192, 2.0, 1.0, 0.0, math.nan, lat, lon, 0.0), 0.0)
    assert ack_of(replies, 192).result == 0
    # COMMAND_LONG carries float32 degrees (about 0.4 m here), hence COMMAND_INT.
    near = pytest.approx
    assert vehicle.calls[-1] == ("reposition", near(lat, abs=1e-5), near(lon, abs=1e-5), 2.0)
    replies = wire.send(command_long(192, -1.0, 1.0, 0.0, 0.0, 0.0, 0.0), 0.0)
    assert ack_of(replies, 192).result == mav.MAV_RESULT_DENIED
    assert "0, 0" in texts(replies)[0]


def test_set_home_current_or_given() -> None:
    server, vehicle = make_server()
    wire = GcsWire(server)
    assert ack_of(wire.send(command_long(179, 1.0), 0.0), 179).result == 0
    assert vehicle.calls[-1] == ("set_home", None, None)
    replies = wire.send(command_long(179, 0.0, 0, 0, 0, 38.0, 23.5, 0.0), 0.0)
    assert ack_of(replies, 179).result == 0
    assert vehicle.calls[-1] == ("set_home", 38.0, 23.5)


def test_get_home_position_and_request_message() -> None:
    server, vehicle = make_server()
    wire = GcsWire(server)
    replies = wire.send(command_long(410), 0.0)
    assert ack_of(replies, 410).result == 0
    (home,) = of_type(replies, "HOME_POSITION")
    assert (home.latitude, home.longitude) == (round(HOME[0] * 1e7), round(HOME[1] * 1e7))
    replies = wire.send(command_long(512, 148.0), 0.0)
    assert ack_of(replies, 512).result == 0
    (version,) = of_type(replies, "AUTOPILOT_VERSION")
    assert version.capabilities == CAPABILITIES
    replies = wire.send(command_long(512, 33.0), 0.0)
    assert of_type(replies, "GLOBAL_POSITION_INT")[0].lat == round(HOME[0] * 1e7)
    assert ack_of(wire.send(command_long(512, 9999.0), 0.0), 512).result == 3
    vehicle.update(home_lat_deg=None, home_lon_deg=None)
    replies = wire.send(command_long(512, 242.0), 0.0)
    assert ack_of(replies, 512).result == mav.MAV_RESULT_FAILED
    assert of_type(replies, "HOME_POSITION") == [] and texts(replies)


def test_capabilities_are_exactly_the_implemented_ones() -> None:
    server, _ = make_server()
    replies = GcsWire(server).send(command_long(520, 1.0), 0.0)
    assert ack_of(replies, 520).result == 0
    (version,) = of_type(replies, "AUTOPILOT_VERSION")
    expected = (
        mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
        | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        | mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        | mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
        | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    )
    assert version.capabilities == expected


def test_mission_current_command() -> None:
    server, vehicle = make_server()
    wire = GcsWire(server)
    replies = wire.send(command_long(224, 3.0), 0.0)
    assert ack_of(replies, 224).result == mav.MAV_RESULT_DENIED
    assert vehicle.calls[-1] == ("set_mission_current", 3)


def test_reboot_only_when_disarmed() -> None:
    server, vehicle = make_server()
    wire = GcsWire(server)
    wire.send(command_long(400, 1.0), 0.0)
    replies = wire.send(command_long(246, 1.0), 0.0)
    assert ack_of(replies, 246).result == mav.MAV_RESULT_DENIED
    assert "disarm" in texts(replies)[0]
    assert ("reboot",) not in vehicle.calls
    wire.send(command_long(400, 0.0), 0.0)
    assert ack_of(wire.send(command_long(246, 1.0), 0.0), 246).result == 0
    assert vehicle.calls[-1] == ("reboot",)


def test_broadcast_targets_are_accepted_and_other_systems_ignored() -> None:
    server, vehicle = make_server()
    wire = GcsWire(server)
    assert ack_of(wire.send(command_long(20, target=(0, 0)), 0.0), 20).result == 0
    assert ack_of(wire.send(command_long(20, target=(1, 0)), 0.0), 20).result == 0
    calls = len(vehicle.calls)
    assert wire.send(command_long(20, target=(2, 1)), 0.0) == []
    assert wire.send(command_long(20, target=(1, 100)), 0.0) == []
    assert len(vehicle.calls) == calls


def test_sysid_is_configurable() -> None:
    server, _ = make_server(sysid=7)
    wire = GcsWire(server)
    assert wire.send(command_long(20, target=(1, 1)), 0.0) == []
    assert ack_of(wire.send(command_long(20, target=(7, 1)), 0.0), 20).result == 0


def test_set_position_target_global_int() -> None:
    server, vehicle = make_server()
    wire = GcsWire(server)
    lat, lon = HOME[0] + 0.001, HOME[1]
    position_only = 0b0000_1111_1111_1000
    target = mav.MAVLink_set_position_target_global_int_message(
        0, 1, 1, mav.MAV_FRAME_GLOBAL_INT, position_only,
        round(lat * 1e7), round(lon * 1e7), 0.0, 0, 0, 0, 0, 0, 0, 0, 0,
    )  # fmt: skip
    assert wire.send(target, 0.0) == []
    assert vehicle.calls[-1][:3] == ("reposition", pytest.approx(lat), pytest.approx(lon))
    velocity_only = 0b0000_1111_1100_0111
    target = mav.MAVLink_set_position_target_global_int_message(
        0, 1, 1, mav.MAV_FRAME_GLOBAL_INT, velocity_only, 0, 0, 0.0, 0.0, 2.0, 0, 0, 0, 0, 0, 0
    )
    wire.send(target, 0.0)
    assert vehicle.calls[-1] == ("set_guided_heading", pytest.approx(math.pi / 2), 2.0)
    nothing = 0b0000_1111_1111_1111
    target = mav.MAVLink_set_position_target_global_int_message(
        0, 1, 1, mav.MAV_FRAME_GLOBAL_INT, nothing, 0, 0, 0.0, 0, 0, 0, 0, 0, 0, 0, 0
    )
    assert "refused" in texts(wire.send(target, 0.0))[0]


def test_manual_control_is_scaled() -> None:
    server, vehicle = make_server()
    GcsWire(server).send(mav.MAVLink_manual_control_message(1, 500, -1000, 32767, 250, 3), 0.0)
    assert vehicle.calls[-1] == ("manual_control", 0.5, -1.0, 0.0, 0.25, 3)


def test_mavproxy_guided_mission_item_repositions() -> None:
    server, vehicle = make_server()
    item = mav.MAVLink_mission_item_int_message(
        1, 1, 0, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 16, 2, 0,
        0, 0, 0, 0, round(38.0 * 1e7), round(23.7 * 1e7), 0.0, 0,
    )  # fmt: skip
    replies = GcsWire(server).send(item, 0.0)
    assert of_type(replies, "MISSION_ACK")[0].type == mav.MAV_MISSION_ACCEPTED
    assert vehicle.calls[-1] == ("reposition", 38.0, 23.7, None)


def test_timesync_request_is_answered_with_our_time_and_their_stamp() -> None:
    server, _ = make_server()
    wire = GcsWire(server)
    (answer,) = wire.send(mav.MAVLink_timesync_message(0, 123456789), 12.5)
    assert (answer.tc1, answer.ts1) == (12_500_000_000, 123456789)
    assert wire.send(mav.MAVLink_timesync_message(5, 6), 13.0) == []


def ftp_request(seq: int, opcode: int, path: bytes = b"") -> Any:
    header = struct.pack("<HBBBBBBI", seq, 0, opcode, len(path), 0, 0, 0, 0)
    payload = (header + path).ljust(251, b"\x00")
    return mav.MAVLink_file_transfer_protocol_message(0, 1, 1, list(payload))


def test_mavftp_open_is_nakked_with_file_not_found() -> None:
    server, _ = make_server()
    (answer,) = GcsWire(server).send(ftp_request(41, 4, b"@PARAM/param.pck"), 0.0)
    seq, session, opcode, size, req_opcode = struct.unpack_from("<HBBBB", bytes(answer.payload))
    assert (seq, opcode, size, req_opcode) == (42, 129, 1, 4)
    assert answer.payload[12] == 10  # FileNotFound
    assert (answer.target_system, answer.target_component) == (255, 190)
    assert session == 0


def test_mavftp_terminate_is_acked() -> None:
    server, _ = make_server()
    (answer,) = GcsWire(server).send(ftp_request(7, 1), 0.0)
    assert struct.unpack_from("<HBB", bytes(answer.payload)) == (8, 0, 128)
