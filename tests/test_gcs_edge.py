"""The ground-station edge (issue 8): hostile numbers, strangers, blocked uploads, rates.

Every test talks to a real GcsServer through real MAVLink 2 packing
(test_gcs_support.GcsWire) with a recording fake vehicle, so it shows what a
ground station sees: the NAK, the STATUSTEXT, and that the vehicle was never
asked. The real vehicle behind the same server is driven in test_gcs_hostile.py.
"""

from __future__ import annotations

import math
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav
from test_gcs_support import HOME, GcsWire, command_long, make_server, of_type, texts

from autopilot.gcs import AUTO, CHECKERS, HOLD
from autopilot.mission_items import DO_JUMP, NAV_LOITER_TIME, NAV_WAYPOINT
from autopilot.params import Params
from drivers.mavlink import SIGNED_UNVERIFIED, Encoder, Parser
from drivers.mavlink.signing import Signing

pytestmark = pytest.mark.timeout(30)
GLOBAL_REL_INT = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
STRANGER = 66


def item(seq: int, **kw: Any) -> mav.MAVLink_mission_item_int_message:
    fields: dict[str, Any] = {
        "target_system": 1,
        "target_component": 1,
        "seq": seq,
        "frame": GLOBAL_REL_INT,
        "command": NAV_WAYPOINT,
        "current": 0,
        "autocontinue": 1,
        "param1": 0.0,
        "param2": 0.0,
        "param3": 0.0,
        "param4": 0.0,
        "x": round((HOME[0] + 0.0005 * seq) * 1e7),
        "y": round(HOME[1] * 1e7),
        "z": 0.0,
        "mission_type": 0,
    }
    fields.update(kw)
    return mav.MAVLink_mission_item_int_message(**fields)


def jump(seq: int, target: float, repeat: float) -> mav.MAVLink_mission_item_int_message:
    return item(seq, command=DO_JUMP, frame=2, param1=target, param2=repeat, x=0, y=0)


def count(n: int) -> mav.MAVLink_mission_count_message:
    return mav.MAVLink_mission_count_message(1, 1, n, 0)


def requested(replies: list[Any]) -> list[int]:
    return [m.seq for m in of_type(replies, "MISSION_REQUEST_INT")]


def acks(replies: list[Any]) -> list[int]:
    return [m.type for m in of_type(replies, "MISSION_ACK")]


def upload(wire: GcsWire, items: list[Any], now: float = 0.0) -> list[Any]:
    replies = wire.send(count(len(items)), now)
    while requested(replies):
        replies = wire.send(items[requested(replies)[0]], now)
    return replies


def plan(n: int) -> list[Any]:
    return [item(seq) for seq in range(n + 1)]


# --- finding 1: one mission item must not crash the autopilot ----------------------------


@pytest.mark.parametrize(
    ("target", "repeat", "error", "reason"),
    [
        (math.inf, 1.0, mav.MAV_MISSION_INVALID_PARAM1, "param1:inf"),
        (-math.inf, 1.0, mav.MAV_MISSION_INVALID_PARAM1, "param1:inf"),
        (math.nan, 1.0, mav.MAV_MISSION_INVALID_PARAM1, "param1:nan"),
        (1.5, 1.0, mav.MAV_MISSION_INVALID_PARAM1, "param1:range"),
        (1.0, math.inf, mav.MAV_MISSION_INVALID_PARAM2, "param2:inf"),
        (1.0, -math.inf, mav.MAV_MISSION_INVALID_PARAM2, "param2:inf"),
        (1.0, math.nan, mav.MAV_MISSION_INVALID_PARAM2, "param2:nan"),
        (1.0, -2.0, mav.MAV_MISSION_INVALID_PARAM2, "param2:range"),
        (1.0, 1e9, mav.MAV_MISSION_INVALID_PARAM2, "param2:range"),
    ],
)
def test_a_do_jump_with_a_non_finite_or_fractional_parameter_is_refused(
    target: float, repeat: float, error: int, reason: str
) -> None:
    server, vehicle = make_server()
    wire = GcsWire(server)
    upload(wire, plan(1))
    items = [*plan(2), jump(3, target, repeat)]
    replies = upload(wire, items)
    assert acks(replies) == [error]
    assert any("mission refused" in t and "item 3" in t for t in texts(replies))
    assert server.refusals["MISSION_ITEM_INT"] == {reason: 1}
    assert len(vehicle.missions) == 1  # the old mission is kept


@pytest.mark.parametrize(
    ("bad", "error", "reason"),
    [
        (item(1, frame=99), mav.MAV_MISSION_UNSUPPORTED_FRAME, "frame:unsupported"),
        (item(1, command=31000), mav.MAV_MISSION_UNSUPPORTED, "command:unsupported"),
        (item(1, current=3), mav.MAV_MISSION_INVALID, "current:value"),
        (item(1, autocontinue=2), mav.MAV_MISSION_INVALID, "autocontinue:value"),
        (item(1, param1=math.inf), mav.MAV_MISSION_INVALID_PARAM1, "param1:inf"),
        (item(1, param1=-1.0), mav.MAV_MISSION_INVALID_PARAM1, "param1:range"),
        (item(1, param2=-math.inf), mav.MAV_MISSION_INVALID_PARAM2, "param2:inf"),
        (item(1, param3=math.inf), mav.MAV_MISSION_INVALID_PARAM3, "param3:inf"),
        (item(1, param4=-math.inf), mav.MAV_MISSION_INVALID_PARAM4, "param4:inf"),
        (item(1, x=round(95e7)), mav.MAV_MISSION_INVALID_PARAM5_X, "x:range"),
        (item(1, y=-(2**31)), mav.MAV_MISSION_INVALID_PARAM6_Y, "y:range"),
        (item(1, z=math.inf), mav.MAV_MISSION_INVALID_PARAM7, "z:inf"),
        (item(1, mission_type=7), mav.MAV_MISSION_UNSUPPORTED, "mission_type:value"),
        (
            item(1, command=NAV_LOITER_TIME, param1=math.nan),
            mav.MAV_MISSION_INVALID_PARAM1,
            "param1:nan",
        ),
    ],
)
def test_every_field_of_a_mission_item_is_checked(bad: Any, error: int, reason: str) -> None:
    server, vehicle = make_server()
    wire = GcsWire(server)
    wire.send(count(3), 0.0)
    wire.send(item(0), 0.0)
    replies = wire.send(bad, 0.0)
    assert acks(replies) == [error]
    (name,) = server.refusals
    assert server.refusals[name] == {reason: 1}
    assert vehicle.missions == []
    assert requested(wire.send(item(2), 0.0)) == []  # the upload ended with the refusal


def test_legacy_mission_items_are_checked_too() -> None:
    server, _ = make_server()
    wire = GcsWire(server)
    for x, reason in ((math.nan, "x:nan"), (math.inf, "x:inf")):
        wire.send(count(2), 0.0)
        wire.send(item(0), 0.0)
        legacy = mav.MAVLink_mission_item_message(
            1,
            1,
            1,
            mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
            NAV_WAYPOINT,
            0,
            1,
            0.0,
            0.0,
            0.0,
            0.0,
            x,
            HOME[1],
            0.0,
            0,
        )
        assert acks(wire.send(legacy, 0.0)) == [mav.MAV_MISSION_INVALID_PARAM5_X]
        assert reason in server.refusals["MISSION_ITEM"]


def test_nan_where_mavlink_means_not_set_is_accepted() -> None:
    server, vehicle = make_server()
    wire = GcsWire(server)
    # A waypoint's hold time, its unused yaw and the altitude may be NaN ("not set").
    items = [item(0), item(1, param1=math.nan, param4=math.nan, z=math.nan)]
    assert acks(upload(wire, items)) == [mav.MAV_MISSION_ACCEPTED]
    assert len(vehicle.missions) == 1


def test_a_refusal_is_counted_every_time_and_said_once() -> None:
    server, _ = make_server()
    wire = GcsWire(server)
    said = []
    for _ in range(3):
        wire.send(count(2), 0.0)
        wire.send(item(0), 0.0)
        replies = wire.send(jump(1, math.inf, 1.0), 0.0)
        assert acks(replies) == [mav.MAV_MISSION_INVALID_PARAM1]
        said.extend(texts(replies))
    assert server.refusals["MISSION_ITEM_INT"] == {"param1:inf": 3}
    assert len(said) == 1 and "param1 is inf" in said[0]
    assert server.take_notes() == said
    assert server.take_notes() == []


def test_every_handled_message_id_has_a_checker() -> None:
    server, _ = make_server()
    assert set(server.handled_ids) <= set(CHECKERS)
    assert mav.MAVLINK_MSG_ID_HEARTBEAT in server.handled_ids


# --- commands, per command --------------------------------------------------------------


@pytest.mark.parametrize(
    ("command", "params"),
    [
        (mav.MAV_CMD_DO_REPOSITION, (-math.inf, 0, 0, 0, HOME[0], HOME[1], 0)),
        (mav.MAV_CMD_DO_REPOSITION, (1.0, 0, 0, math.inf, HOME[0], HOME[1], 0)),
        (mav.MAV_CMD_DO_SET_MODE, (1.0, 4.5)),
        (mav.MAV_CMD_DO_SET_MODE, (0.0, 4.0)),
        (mav.MAV_CMD_DO_CHANGE_SPEED, (1.0, math.nan)),
        (mav.MAV_CMD_COMPONENT_ARM_DISARM, (0.5,)),
        (mav.MAV_CMD_DO_SET_MISSION_CURRENT, (2.5,)),
        (mav.MAV_CMD_SET_MESSAGE_INTERVAL, (33.0, -5.0)),
        (mav.MAV_CMD_DO_SET_HOME, (0.0, 0, 0, 0, math.nan, HOME[1], 0)),
    ],
)
def test_command_parameters_are_checked_per_command(
    command: int, params: tuple[float, ...]
) -> None:
    server, vehicle = make_server()
    replies = GcsWire(server).send(command_long(command, *params), 0.0)
    (ack,) = of_type(replies, "COMMAND_ACK")
    assert (ack.command, ack.result) == (command, mav.MAV_RESULT_DENIED)
    assert vehicle.calls == []
    assert sum(server.refusals["COMMAND_LONG"].values()) == 1


def test_hostile_set_position_target_and_manual_control_reach_nothing() -> None:
    server, vehicle = make_server()
    wire = GcsWire(server)
    velocity_only = 0b110111000111
    target = mav.MAVLink_set_position_target_global_int_message(
        0,
        1,
        1,
        mav.MAV_FRAME_GLOBAL_INT,
        velocity_only,
        0,
        0,
        0.0,
        math.inf,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
    )
    wire.send(target, 0.0)
    wire.send(mav.MAVLink_manual_control_message(1, 5000, 0, 0, 0, 0), 0.0)
    assert vehicle.calls == []
    assert server.refusals == {
        "SET_POSITION_TARGET_GLOBAL_INT": {"vx:inf": 1},
        "MANUAL_CONTROL": {"x:range": 1},
    }


# --- finding 4: who may command the boat ---------------------------------------------------


def writes() -> list[Any]:
    """One of each write a ground station can send."""
    return [
        command_long(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 21196.0),
        command_long(mav.MAV_CMD_DO_SET_MODE, 1.0, float(HOLD)),
        mav.MAVLink_set_mode_message(1, 1, 0),
        mav.MAVLink_param_set_message(1, 1, b"ARMING_CHECK", 0.0, 9),
        count(2),
        mav.MAVLink_mission_clear_all_message(1, 1, 0),
        mav.MAVLink_mission_set_current_message(1, 1, 1),
        item(1, current=2),  # MAVProxy's guided go-to
        mav.MAVLink_set_position_target_global_int_message(
            0,
            1,
            1,
            6,
            0b110111111000,
            round(HOME[0] * 1e7),
            round(HOME[1] * 1e7),
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
        ),
        mav.MAVLink_manual_control_message(1, 0, 0, 1000, 0, 0),
        mav.MAVLink_request_data_stream_message(1, 1, 0, 10, 0),
        mav.MAVLink_command_int_message(
            1,
            1,
            6,
            mav.MAV_CMD_DO_REPOSITION,
            0,
            0,
            -1.0,
            0.0,
            0.0,
            math.nan,
            round(HOME[0] * 1e7) + 9000,
            round(HOME[1] * 1e7),
            0.0,
        ),
    ]


def test_with_sysid_enforce_every_write_from_another_system_is_refused() -> None:
    params = Params(overrides={"SYSID_ENFORCE": 1})
    server, vehicle = make_server(params=params)
    stranger = GcsWire(server, sysid=STRANGER)
    before = (dict((n, params[n]) for n in params.names), vehicle.snap)
    for msg in writes():
        stranger.send(msg, 0.0)
    assert vehicle.calls == [] and vehicle.missions == [] and vehicle.gcs_heard == []
    assert (dict((n, params[n]) for n in params.names), vehicle.snap) == before
    refused = {name: reasons["sysid"] for name, reasons in server.refusals.items()}
    assert sum(refused.values()) == len(writes())
    # Reads still work: a second screen may watch.
    (value,) = of_type(
        stranger.send(mav.MAVLink_param_request_read_message(1, 1, b"WP_SPEED", -1), 0.0),
        "PARAM_VALUE",
    )
    assert value.param_id == "WP_SPEED"
    # SYSID_MYGCS itself is obeyed.
    owner = GcsWire(server, sysid=255)
    for msg in writes():
        owner.send(msg, 0.0)
    assert ("arm", True, True) in vehicle.calls and params["ARMING_CHECK"] == 0


def test_a_refused_stranger_gets_an_answer_it_understands() -> None:
    params = Params(overrides={"SYSID_ENFORCE": 1})
    server, _ = make_server(params=params)
    stranger = GcsWire(server, sysid=STRANGER)
    (ack,) = of_type(stranger.send(command_long(400, 1.0), 0.0), "COMMAND_ACK")
    assert ack.result == mav.MAV_RESULT_DENIED
    replies = stranger.send(count(3), 0.0)
    assert acks(replies) == [mav.MAV_MISSION_DENIED]
    assert any("SYSID_MYGCS" in t for t in texts(replies) + server.take_notes())
    (echo,) = of_type(
        stranger.send(mav.MAVLink_param_set_message(1, 1, b"WP_SPEED", 3.0, 9), 0.0),
        "PARAM_VALUE",
    )
    assert echo.param_value == params["WP_SPEED"] != 3.0


def test_only_sysid_mygcs_heartbeats_keep_the_ground_station_failsafe_quiet() -> None:
    server, vehicle = make_server()
    stranger = GcsWire(server, sysid=STRANGER)
    stranger.send(stranger_heartbeat(), 1.0)
    assert vehicle.gcs_heard == [] and server.seconds_since_gcs_heartbeat(2.0) is None
    mavsdk = GcsWire(server, 1, sysid=245)  # MAVSDK's default system id is not 255
    mavsdk.send(stranger_heartbeat(), 2.0)
    assert vehicle.gcs_heard == []
    owner = GcsWire(server, sysid=255)  # connects with a heartbeat at 0.0
    owner.send(stranger_heartbeat(), 3.0)
    assert vehicle.gcs_heard == [0.0, 3.0]
    # MANUAL_CONTROL from SYSID_MYGCS counts as a heartbeat (ArduPilot), from others it is
    # refused whether SYSID_ENFORCE is on or not.
    owner.send(mav.MAVLink_manual_control_message(1, 0, 0, 500, 0, 0), 4.0)
    assert vehicle.gcs_heard[-1] == 4.0 and vehicle.calls[-1][0] == "manual_control"
    stranger.send(mav.MAVLink_manual_control_message(1, 0, 0, 1000, 0, 0), 5.0)
    assert vehicle.calls[-1][3] == 0.5 and server.refusals["MANUAL_CONTROL"] == {"sysid": 1}


def test_sysid_mygcs_is_a_parameter() -> None:
    server, vehicle = make_server()
    server._params_table.set("SYSID_MYGCS", 245)
    GcsWire(server, sysid=245).send(stranger_heartbeat(), 1.0)
    assert vehicle.gcs_heard == [0.0, 1.0]


def stranger_heartbeat() -> mav.MAVLink_heartbeat_message:
    return mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)


def test_signed_packets_are_refused_until_signing_exists() -> None:
    encoder = Encoder(STRANGER, 1)
    encoder.sign_with(Signing(bytes(range(32)), 1))
    signed = encoder.encode(command_long(400, 0.0))
    assert signed[2] & 0x01  # the signed flag: the CRC covers it, not the signature
    # The signed flag with a zero signature, as the probe sent it.
    forged = signed[:-13] + bytes(13)
    parser = Parser()
    assert parser.feed(forged) == []
    assert parser.stats.bad == {SIGNED_UNVERIFIED: 1}
    assert len(Parser(unverified_signed=True).feed(forged)) == 1  # a log reader may keep it


# --- finding 5: uploads cannot be blocked ----------------------------------------------------


def test_a_second_senders_upload_during_one_is_refused_with_a_nak_and_a_statustext() -> None:
    server, _ = make_server(mission_timeout_s=1.0)
    first, second = GcsWire(server, 0), GcsWire(server, 1, sysid=254)
    first.send(count(3), 0.0)
    replies = second.send(count(2), 0.5)
    assert acks(replies) == [mav.MAV_MISSION_DENIED]
    (text,) = texts(replies)
    assert "mission upload refused" in text and "255/190 is uploading" in text


def test_a_stalled_upload_blocks_nobody_beyond_its_own_timeout() -> None:
    server, vehicle = make_server(mission_timeout_s=1.0)
    first, second = GcsWire(server, 0), GcsWire(server, 1, sysid=254)
    items = plan(2)
    first.send(count(3), 0.0)
    first.send(items[0], 0.2)  # progress at 0.2 s, then silence
    assert acks(second.send(count(3), 1.1)) == [mav.MAV_MISSION_DENIED]  # 0.9 s idle: busy
    assert acks(upload(second, items, now=1.3)) == [mav.MAV_MISSION_ACCEPTED]  # 1.1 s: free
    assert len(vehicle.missions) == 1
    # The first station learns, on its own link, that its upload was cancelled.
    told = first.tick(1.4)
    assert acks(told) == [mav.MAV_MISSION_OPERATION_CANCELLED]
    assert any("taken over by 254/190" in t for t in texts(told))


def test_a_mission_count_every_4_s_does_not_hold_the_protocol() -> None:
    """Issue 8, finding 5: 0 of 3,618 attempts got through in 20 s."""
    server, vehicle = make_server(mission_timeout_s=1.0)
    pest, good = GcsWire(server, 0, sysid=STRANGER), GcsWire(server, 1)
    items = plan(3)
    uploaded_at = None
    t = 0.0
    while t < 20.0 and uploaded_at is None:
        if round(t * 10) % 40 == 0:
            pest.send(count(5), t)  # and never an item
        replies = good.send(count(len(items)), t)
        if requested(replies):
            while requested(replies):
                replies = good.send(items[requested(replies)[0]], t)
            if acks(replies) == [mav.MAV_MISSION_ACCEPTED]:
                uploaded_at = t
        server.tick(t)
        t = round(t + 0.1, 1)
    assert uploaded_at is not None and uploaded_at <= 1.2
    assert len(vehicle.missions) == 1


def test_repeating_mission_count_restarts_an_upload_but_not_its_clock() -> None:
    server, _ = make_server(mission_timeout_s=1.0)
    owner, other = GcsWire(server, 0), GcsWire(server, 1, sysid=254)
    owner.send(count(3), 0.0)
    for t in (0.4, 0.8, 1.2):
        assert requested(owner.send(count(3), t)) == [0]
    assert requested(other.send(count(2), 1.3)) == [0]  # no item since 0.0: free


# --- finding 6: the mission cannot be cleared under a running AUTO ---------------------------


def test_clearing_the_mission_while_auto_flies_it_is_refused_and_said() -> None:
    server, vehicle = make_server()
    wire = GcsWire(server)
    upload(wire, plan(2))
    vehicle.update(custom_mode=AUTO)
    for request in (mav.MAVLink_mission_clear_all_message(1, 1, 0), count(0)):
        replies = wire.send(request, 0.0)
        assert acks(replies) == [mav.MAV_MISSION_DENIED]
        assert any("AUTO is flying it" in t for t in texts(replies))
    assert len(vehicle.missions) == 1
    vehicle.update(custom_mode=HOLD)
    assert acks(wire.send(count(0), 0.0)) == [mav.MAV_MISSION_ACCEPTED]


# --- finding 8: SET_MESSAGE_INTERVAL says what is delivered; SYSID_THISMAV live ---------------


def test_a_rate_above_what_is_delivered_is_acknowledged_as_delivered() -> None:
    server, _ = make_server(telemetry_period_s=0.03)
    wire = GcsWire(server)
    replies = wire.send(command_long(511, 30.0, 5_000.0), 0.0)  # ATTITUDE at 200 Hz
    assert of_type(replies, "COMMAND_ACK")[0].result == mav.MAV_RESULT_ACCEPTED
    (interval,) = of_type(replies, "MESSAGE_INTERVAL")
    assert (interval.message_id, interval.interval_us) == (30, 30_000)
    assert "every 30000 us at most" in texts(replies)[0]
    asked = of_type(wire.send(command_long(510, 30.0), 0.0), "MESSAGE_INTERVAL")[0]
    assert asked.interval_us == 30_000
    sent = sum(
        len(of_type(wire.tick(n * 0.03), "ATTITUDE")) for n in range(1, 101)
    )  # three seconds of ticks at the frame period
    assert sent == 100  # one per tick: 33 Hz is what is delivered, and what was said
    assert texts(wire.send(command_long(511, 30.0, 1_000.0), 3.1)) == []  # said once


def test_sysid_thismav_set_live_changes_who_the_server_is() -> None:
    server, vehicle = make_server()
    wire = GcsWire(server)
    wire.send(mav.MAVLink_param_set_message(1, 1, b"SYSID_THISMAV", 7.0, 9), 0.0)
    assert server.sysid == 7
    assert wire.send(command_long(400, 1.0, target=(1, 1)), 0.1) == []  # not us any more
    (ack,) = of_type(wire.send(command_long(400, 1.0, target=(7, 1)), 0.2), "COMMAND_ACK")
    assert ack.result == mav.MAV_RESULT_ACCEPTED and vehicle.snap.armed
    request = command_long(mav.MAV_CMD_REQUEST_MESSAGE, 148.0, target=(7, 1))
    (version,) = of_type(wire.send(request, 0.3), "AUTOPILOT_VERSION")
    assert version.uid == 7
