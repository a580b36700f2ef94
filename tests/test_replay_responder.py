"""The responder: what a live ground station gets back from a recorded vehicle. Pure, fast."""

from __future__ import annotations

import math
import struct

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav
from replay_logs import PARAM_NAME, PARAM_VALUE, write_session

from autopilot.replay.load import load
from autopilot.replay.responder import READ_ONLY, Responder


def _from_station(msg: mav.MAVLink_message) -> mav.MAVLink_message:
    """As if parsed off the wire from 255/190."""
    msg.pack(mav.MAVLink(None, srcSystem=255, srcComponent=190))
    return msg


@pytest.fixture(scope="module")
def responder(tmp_path_factory: pytest.TempPathFactory) -> Responder:
    made = write_session(tmp_path_factory.mktemp("log") / "session.tlog", duration_s=4.0)
    return Responder(load(made.path).vehicle)


def test_parameters_are_the_logged_ones_and_cannot_be_set(responder: Responder) -> None:
    (listed,) = responder.handle(_from_station(mav.MAVLink_param_request_list_message(1, 1)), 0)
    assert (listed.param_id, listed.param_count, listed.param_index) == (PARAM_NAME, 1, 0)
    by_index = responder.handle(
        _from_station(mav.MAVLink_param_request_read_message(1, 1, b"", 0)), 0
    )
    assert [m.param_value for m in by_index] == [pytest.approx(PARAM_VALUE)]
    assert (
        responder.handle(
            _from_station(mav.MAVLink_param_request_read_message(1, 1, b"NOPE", -1)), 0
        )
        == []
    )
    echo, text = responder.handle(
        _from_station(mav.MAVLink_param_set_message(1, 1, PARAM_NAME.encode(), 9.0, 9)), 0
    )
    assert echo.param_value == pytest.approx(PARAM_VALUE) and text.text == READ_ONLY


def test_mission_downloads_and_refuses_uploads(responder: Responder) -> None:
    (count,) = responder.handle(_from_station(mav.MAVLink_mission_request_list_message(1, 1)), 0)
    assert (count.count, count.target_system, count.target_component) == (2, 255, 190)
    (item,) = responder.handle(
        _from_station(mav.MAVLink_mission_request_int_message(1, 1, 1, 0)), 0
    )
    assert (item.seq, item.x, item.y) == (1, 379839000, 237275000)
    (nack,) = responder.handle(
        _from_station(mav.MAVLink_mission_request_int_message(1, 1, 7, 0)), 0
    )
    assert nack.type == mav.MAV_MISSION_INVALID_SEQUENCE
    (fence,) = responder.handle(_from_station(mav.MAVLink_mission_request_list_message(1, 1, 1)), 0)
    assert (fence.count, fence.mission_type) == (0, 1)
    ack = responder.handle(_from_station(mav.MAVLink_mission_count_message(1, 1, 3, 0)), 0)[0]
    assert ack.type == mav.MAV_MISSION_DENIED


@pytest.mark.parametrize(
    ("command", "param1", "result"),
    [
        (400, 1.0, mav.MAV_RESULT_DENIED),  # arm: a recording cannot
        (512, 148.0, mav.MAV_RESULT_UNSUPPORTED),  # AUTOPILOT_VERSION: not in this log
        (512, math.inf, mav.MAV_RESULT_UNSUPPORTED),  # hostile: no crash
        (512, math.nan, mav.MAV_RESULT_UNSUPPORTED),
    ],
)
def test_commands(responder: Responder, command: int, param1: float, result: int) -> None:
    msg = mav.MAVLink_command_long_message(1, 1, command, 0, param1, 0, 0, 0, 0, 0, 0)
    ack = responder.handle(_from_station(msg), 0)[0]
    assert (ack.command, ack.result, ack.target_system) == (command, result, 255)


def test_ftp_timesync_and_what_is_not_for_us(responder: Responder) -> None:
    header = struct.pack("<HBBBBBBI", 5, 0, 4, 0, 0, 0, 0, 0)  # open a file
    ftp = mav.MAVLink_file_transfer_protocol_message(0, 1, 1, list(header.ljust(251, b"\0")))
    (nak,) = responder.handle(_from_station(ftp), 0)
    assert nak.payload[3] == 129  # NAK
    (sync,) = responder.handle(_from_station(mav.MAVLink_timesync_message(0, 77)), 2.5)
    assert (sync.tc1, sync.ts1) == (2_500_000_000, 77)
    other = mav.MAVLink_param_request_list_message(9, 1)  # another system's
    assert responder.handle(_from_station(other), 0) == []
    assert responder.ignored["PARAM_REQUEST_LIST"] == 1
