"""The parameter protocol as MAVProxy and MAVSDK drive it."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav
from test_gcs_support import GcsWire, make_server, of_type, texts

from autopilot.params import PARAMETERS

DEFAULTS = {spec.name: spec.default for spec in PARAMETERS}

pytestmark = pytest.mark.timeout(30)
REAL32 = mav.MAV_PARAM_TYPE_REAL32


def test_request_list_streams_every_parameter_with_fixed_count_and_indices() -> None:
    server, _ = make_server()
    wire = GcsWire(server)
    replies = wire.send(mav.MAVLink_param_request_list_message(1, 1), 0.0)
    values = of_type(replies, "PARAM_VALUE")
    assert [v.param_index for v in values] == list(range(len(PARAMETERS)))
    assert {v.param_count for v in values} == {len(PARAMETERS)}
    assert {v.param_type for v in values} == {REAL32}
    assert [v.param_id for v in values] == [spec.name for spec in PARAMETERS]
    by_name = {v.param_id: v.param_value for v in values}
    assert by_name["SPD_KP"] == pytest.approx(DEFAULTS["SPD_KP"])
    # A 14-char name survives the wire.
    assert by_name["FS_GCS_TIMEOUT"] == pytest.approx(DEFAULTS["FS_GCS_TIMEOUT"])


def test_request_read_by_name_and_by_index() -> None:
    server, _ = make_server()
    wire = GcsWire(server)
    (by_name,) = wire.send(mav.MAVLink_param_request_read_message(1, 1, b"WP_RADIUS", -1), 0.0)
    assert by_name.param_id == "WP_RADIUS"
    assert by_name.param_value == pytest.approx(DEFAULTS["WP_RADIUS"])
    index = by_name.param_index
    (by_index,) = wire.send(mav.MAVLink_param_request_read_message(1, 1, b"", index), 0.0)
    assert by_index.param_id == "WP_RADIUS"


def test_request_read_of_unknown_name_says_why() -> None:
    server, _ = make_server()
    replies = GcsWire(server).send(mav.MAVLink_param_request_read_message(1, 1, b"NOPE", -1), 0.0)
    assert of_type(replies, "PARAM_VALUE") == []
    assert texts(replies) == ["NOPE: no such parameter"]


def test_set_echoes_the_stored_value_with_same_name_and_type() -> None:
    server, _ = make_server()
    wire = GcsWire(server)
    wanted = DEFAULTS["HDG_KP"] + 0.5
    (echo,) = wire.send(mav.MAVLink_param_set_message(1, 1, b"HDG_KP", wanted, REAL32), 0.0)
    assert (echo.param_id, echo.param_type) == ("HDG_KP", REAL32)
    assert echo.param_value == pytest.approx(wanted, rel=1e-6)
    (read,) = wire.send(mav.MAVLink_param_request_read_message(1, 1, b"HDG_KP", -1), 0.0)
    assert read.param_value == pytest.approx(wanted, rel=1e-6)


def test_out_of_range_set_echoes_the_old_value_and_warns() -> None:
    server, _ = make_server()
    wire = GcsWire(server)
    replies = wire.send(mav.MAVLink_param_set_message(1, 1, b"WP_RADIUS", 500.0, REAL32), 0.0)
    (echo,) = of_type(replies, "PARAM_VALUE")
    assert echo.param_id == "WP_RADIUS"
    assert echo.param_value == pytest.approx(DEFAULTS["WP_RADIUS"])
    (warning,) = of_type(replies, "STATUSTEXT")
    assert warning.severity == mav.MAV_SEVERITY_WARNING
    assert "WP_RADIUS" in warning.text and "outside" in warning.text


def test_fractional_value_of_an_integral_parameter_is_refused() -> None:
    server, _ = make_server()
    replies = GcsWire(server).send(
        mav.MAVLink_param_set_message(1, 1, b"FS_ACTION", 1.5, REAL32), 0.0
    )
    assert of_type(replies, "PARAM_VALUE")[0].param_value == DEFAULTS["FS_ACTION"]
    assert "whole number" in texts(replies)[0]


def test_a_change_is_broadcast_to_the_other_links_only() -> None:
    server, _ = make_server()
    setter, other = GcsWire(server, 0), GcsWire(server, 1)
    server.add_link(1, 0.0)
    wanted = DEFAULTS["WP_SPEED"] + 0.5
    setter.send(mav.MAVLink_param_set_message(1, 1, b"WP_SPEED", wanted, REAL32), 0.0)
    out = server.tick(0.0)
    assert of_type(out[0], "PARAM_VALUE") == []
    (seen,) = of_type(out[1], "PARAM_VALUE")
    assert seen.param_id == "WP_SPEED"
    assert seen.param_value == pytest.approx(wanted, rel=1e-6)
    assert of_type(server.tick(0.01)[1], "PARAM_VALUE") == []
    assert other.link == 1


def test_a_change_made_by_the_vehicle_reaches_every_link() -> None:
    server, _ = make_server()
    server.add_link(0, 0.0)
    server.add_link(1, 0.0)
    params = server._params._params
    assert params.set("CTRL_TS", DEFAULTS["CTRL_TS"] + 0.01) is None
    out = server.tick(0.0)
    for link in (0, 1):
        assert [m.param_id for m in of_type(out[link], "PARAM_VALUE")] == ["CTRL_TS"]


def test_set_addressed_to_another_system_is_ignored() -> None:
    server, _ = make_server()
    wire = GcsWire(server)
    replies = wire.send(
        mav.MAVLink_param_set_message(2, 1, b"HDG_KP", DEFAULTS["HDG_KP"] + 1, REAL32), 0.0
    )
    assert replies == []
    (read,) = wire.send(mav.MAVLink_param_request_read_message(0, 0, b"HDG_KP", -1), 0.0)
    assert read.param_value == pytest.approx(DEFAULTS["HDG_KP"])
