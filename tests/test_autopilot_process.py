"""The real `python -m autopilot` process over UDP: heartbeat, arming, commands, missions,
parameters, and a clean SIGINT shutdown with its summary and tlog.

One process serves the module (tests run in file order; each leaves the vehicle
disarmed in HOLD); the before-the-first-fix test has a process of its own.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from autopilot_harness import (
    HOME_LAT_DEG,
    HOME_LON_DEG,
    Autopilot,
    is_type,
    read_tlog,
)
from pymavlink.dialects.v20 import ardupilotmega as mav

from drivers.links import spinning_pays

VEHICLE_SYSID, VEHICLE_COMPID = 1, 1
HOLD, ARMED_FLAG, CUSTOM_MODE_FLAG = 4, mav.MAV_MODE_FLAG_SAFETY_ARMED, 1
MAGIC_V2 = 0xFD


def command_long(command: int, *params: float) -> mav.MAVLink_command_long_message:
    p = [*params, *[0.0] * (7 - len(params))]
    return mav.MAVLink_command_long_message(VEHICLE_SYSID, VEHICLE_COMPID, command, 0, *p)


def ack_of(command: int):  # type: ignore[no-untyped-def]
    return is_type("COMMAND_ACK", command=command)


def stop_and_check_logs(ap: Autopilot) -> tuple[dict[str, object], list[mav.MAVLink_message]]:
    """SIGINT: exit 0, summary.json written, and a tlog holding both directions."""
    assert ap.stop() == 0, ap.stderr
    assert "Traceback" not in ap.stderr
    summary = ap.summary()
    tlogs = sorted(ap.log_dir.glob("*.tlog"))
    assert [str(p) for p in tlogs] == [summary["tlog"]]
    logged = read_tlog(tlogs[0])
    sensors_in = [m for m in logged if m.get_type() == "HIL_SENSOR"]
    heartbeats_out = [
        m
        for m in logged
        if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == VEHICLE_SYSID and m.type == 11
    ]
    assert sensors_in and heartbeats_out
    assert len(sensors_in) >= summary["estimator_counters"]["imu_ok"]  # type: ignore[index]
    return summary, logged


def test_before_the_first_fix_heartbeat_says_hold_and_arming_is_refused(tmp_path: Path) -> None:
    with Autopilot(tmp_path) as ap:
        ap.gps_on = False
        ap.sync()
        ap.run(10)
        beats = [m for m in ap.gcs_inbox if m.get_type() == "HEARTBEAT"]
        assert beats, "no HEARTBEAT before the first GPS fix"
        beat = beats[0]
        assert (beat.type, beat.autopilot) == (mav.MAV_TYPE_SURFACE_BOAT, 3)
        assert beat.custom_mode == HOLD
        assert beat.base_mode == CUSTOM_MODE_FLAG  # custom mode, disarmed
        assert beat.system_status == mav.MAV_STATE_STANDBY
        assert (beat.get_srcSystem(), beat.get_srcComponent()) == (VEHICLE_SYSID, VEHICLE_COMPID)
        assert all(m.get_msgbuf()[0] == MAGIC_V2 for m in ap.gcs_inbox), "not all MAVLink 2"

        ack, since = ap.request(command_long(400, 1.0), ack_of(400))
        assert ack is not None, "no COMMAND_ACK for arm"
        assert ack.result in (mav.MAV_RESULT_DENIED, mav.MAV_RESULT_TEMPORARILY_REJECTED)
        assert ack.get_srcComponent() == VEHICLE_COMPID
        ap.step()
        texts = ap.texts_since(since)
        assert any("PreArm" in t and "GPS" in t for t in texts), texts
        later = [m for m in ap.gcs_inbox[since:] if m.get_type() == "HEARTBEAT"]
        assert all(not m.base_mode & ARMED_FLAG for m in later)
        summary, _ = stop_and_check_logs(ap)
        assert summary["estimator_counters"]["gps_ok"] == 0  # type: ignore[index]


@pytest.fixture(scope="module")
def boat(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Autopilot]:
    """A running autopilot whose estimator is healthy (SYS_STATUS says it may arm)."""
    with Autopilot(tmp_path_factory.mktemp("autopilot")) as ap:
        ap.sync()
        prearm = mav.MAV_SYS_STATUS_PREARM_CHECK
        ready = ap.expect(
            lambda m: (
                m.get_type() == "SYS_STATUS" and bool(m.onboard_control_sensors_health & prearm)
            ),
            since=0,
            timeout_s=10.0,
        )
        assert ready is not None, "the estimator never became healthy on a still boat"
        yield ap


def test_arm_and_disarm_when_healthy(boat: Autopilot) -> None:
    ack, since = boat.request(command_long(400, 1.0), ack_of(400))
    assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED, boat.texts_since(0)
    assert ack.get_srcComponent() == VEHICLE_COMPID
    assert (ack.target_system, ack.target_component) == (255, 190)
    armed = boat.expect(
        lambda m: m.get_type() == "HEARTBEAT" and bool(m.base_mode & ARMED_FLAG), since
    )
    assert armed is not None, "no armed HEARTBEAT after the arm was accepted"
    assert armed.custom_mode == HOLD and armed.system_status == mav.MAV_STATE_ACTIVE

    ack, since = boat.request(command_long(400, 0.0), ack_of(400))
    assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED
    disarmed = boat.expect(
        lambda m: m.get_type() == "HEARTBEAT" and not m.base_mode & ARMED_FLAG, since
    )
    assert disarmed is not None


def test_unknown_command_is_unsupported(boat: Autopilot) -> None:
    ack, _ = boat.request(command_long(31000, 1.0), ack_of(31000))
    assert ack is not None and ack.result == mav.MAV_RESULT_UNSUPPORTED
    assert ack.get_srcComponent() == VEHICLE_COMPID


# --- missions ---------------------------------------------------------------------------------


def mission_item(seq: int, lat_deg: float, lon_deg: float, command: int = 16):  # type: ignore[no-untyped-def]
    frame = mav.MAV_FRAME_GLOBAL if seq == 0 else mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    return mav.MAVLink_mission_item_int_message(
        VEHICLE_SYSID, VEHICLE_COMPID, seq, frame, command, 0, 1, 0.0, 0.0, 0.0, 0.0,
        round(lat_deg * 1e7), round(lon_deg * 1e7), 0.0, mav.MAV_MISSION_TYPE_MISSION,
    )  # fmt: skip


def square(n: int) -> list[mav.MAVLink_mission_item_int_message]:
    home = mission_item(0, HOME_LAT_DEG, HOME_LON_DEG)
    legs = [mission_item(i, HOME_LAT_DEG + 0.0003 * i, HOME_LON_DEG) for i in range(1, n)]
    return [home, *legs]


def upload(ap: Autopilot, items: list[mav.MAVLink_mission_item_int_message]):  # type: ignore[no-untyped-def]
    """MISSION_COUNT, then each requested item, until the MISSION_ACK: (ack, mark)."""
    since = ap.mark()
    ap.send_gcs(
        mav.MAVLink_mission_count_message(
            VEHICLE_SYSID, VEHICLE_COMPID, len(items), mav.MAV_MISSION_TYPE_MISSION
        )
    )
    index = since
    for _ in range(len(items) + 1):
        reply = ap.expect(lambda m: m.get_type() in ("MISSION_REQUEST_INT", "MISSION_ACK"), index)
        assert reply is not None, "the upload stalled"
        index = ap.gcs_inbox.index(reply) + 1
        if reply.get_type() == "MISSION_ACK":
            return reply, since
        ap.send_gcs(items[reply.seq])
    raise AssertionError("more requests than items")


def stored_count(ap: Autopilot) -> int:
    request = mav.MAVLink_mission_request_list_message(
        VEHICLE_SYSID, VEHICLE_COMPID, mav.MAV_MISSION_TYPE_MISSION
    )
    reply, _ = ap.request(request, is_type("MISSION_COUNT"))
    assert reply is not None
    return int(reply.count)


@pytest.mark.parametrize(
    ("bad_item", "result", "why"),
    [
        (
            mission_item(2, HOME_LAT_DEG, HOME_LON_DEG, command=31000),
            mav.MAV_MISSION_UNSUPPORTED,
            "not supported",
        ),
        (mission_item(2, 95.0, HOME_LON_DEG), mav.MAV_MISSION_INVALID_PARAM5_X, "latitude"),
    ],
    ids=["command_31000", "latitude_95"],
)
def test_invalid_mission_is_refused_and_the_old_one_kept(
    boat: Autopilot, bad_item: mav.MAVLink_mission_item_int_message, result: int, why: str
) -> None:
    ack, _ = upload(boat, square(4))
    assert ack.type == mav.MAV_MISSION_ACCEPTED
    assert stored_count(boat) == 4

    items = square(4)
    items[2] = bad_item
    ack, since = upload(boat, items)
    assert ack.type == result
    boat.step()
    texts = boat.texts_since(since)
    assert any("mission refused" in t and why in t for t in texts), texts
    assert stored_count(boat) == 4


# --- parameters ------------------------------------------------------------------------------


def param_value(ap: Autopilot, name: str):  # type: ignore[no-untyped-def]
    read = mav.MAVLink_param_request_read_message(VEHICLE_SYSID, VEHICLE_COMPID, name.encode(), -1)
    reply, _ = ap.request(read, is_type("PARAM_VALUE", param_id=name))
    assert reply is not None, f"no PARAM_VALUE for {name}"
    return reply


def param_set(ap: Autopilot, name: str, value: float):  # type: ignore[no-untyped-def]
    msg = mav.MAVLink_param_set_message(
        VEHICLE_SYSID, VEHICLE_COMPID, name.encode(), value, mav.MAV_PARAM_TYPE_REAL32
    )
    reply, since = ap.request(msg, is_type("PARAM_VALUE", param_id=name))
    assert reply is not None, f"no PARAM_VALUE echo for {name}"
    return reply, since


@pytest.mark.parametrize(("name", "bad"), [("WP_RADIUS", -5.0), ("SPD_FORM", 7.0)])
def test_impossible_param_set_echoes_the_old_value(boat: Autopilot, name: str, bad: float) -> None:
    before = param_value(boat, name).param_value
    echo, since = param_set(boat, name, bad)
    assert echo.param_value == before != bad
    assert echo.param_type == mav.MAV_PARAM_TYPE_REAL32
    texts = boat.texts_since(since)
    assert any(name in t for t in texts), texts
    assert param_value(boat, name).param_value == before


def test_valid_param_set_echoes_the_new_value(boat: Autopilot) -> None:
    before = param_value(boat, "WP_RADIUS").param_value
    wanted = before + 1.5
    echo, _ = param_set(boat, "WP_RADIUS", wanted)
    assert echo.param_value == pytest.approx(wanted)
    assert echo.param_type == mav.MAV_PARAM_TYPE_REAL32
    assert param_value(boat, "WP_RADIUS").param_value == pytest.approx(wanted)


def test_param_request_list_streams_every_index_once(boat: Autopilot) -> None:
    since = boat.mark()
    boat.send_gcs(mav.MAVLink_param_request_list_message(VEHICLE_SYSID, VEHICLE_COMPID))
    first = boat.expect(is_type("PARAM_VALUE"), since)
    assert first is not None
    count = first.param_count
    assert count >= 15  # CONTRACT.md names fifteen

    def have_all(_msg: object) -> bool:
        values = [m for m in boat.gcs_inbox[since:] if m.get_type() == "PARAM_VALUE"]
        return len({m.param_index for m in values}) >= count

    boat.expect(have_all, since)
    values = [m for m in boat.gcs_inbox[since:] if m.get_type() == "PARAM_VALUE"]
    assert sorted(m.param_index for m in values) == list(range(count))
    assert {m.param_count for m in values} == {count}
    assert {m.param_type for m in values} == {mav.MAV_PARAM_TYPE_REAL32}
    names = {m.param_id for m in values}
    assert {"WP_RADIUS", "SPD_FORM", "SYSID_THISMAV", "CTRL_TS"} <= names


# --- shutdown (last: it stops the module's process) ------------------------------------------


def test_sigint_exits_zero_with_summary_and_both_directions_in_the_tlog(boat: Autopilot) -> None:
    boat.run(5)
    summary, logged = stop_and_check_logs(boat)
    assert summary["frames"] > 0 and summary["control_ticks"] > 0  # type: ignore[operator]
    from_gcs = [m for m in logged if m.get_srcSystem() == 255 and m.get_type() == "COMMAND_LONG"]
    acks = [m for m in logged if m.get_type() == "COMMAND_ACK"]
    assert from_gcs and acks


@pytest.mark.parametrize("spin_us", [1000.0, 0.0])
def test_simulator_frames_sent_back_to_back_are_caught_by_polling_unless_turned_off(
    tmp_path: Path, spin_us: float
) -> None:
    """The answers and the log are the same either way; only the wake-ups differ."""
    config = f"[links]\nsim_spin_us = {spin_us}\n"
    with Autopilot(tmp_path, config_text=config) as ap:
        ap.sync()
        ap.run(60)
        summary, logged = stop_and_check_logs(ap)
    hits = summary["sim_spin_hits"]
    assert isinstance(hits, int)
    if spin_us == 0.0 or not spinning_pays():
        assert hits == 0
    else:
        assert 1 <= hits <= summary["frames"]  # type: ignore[operator]
    # Each answer is logged after the frame it answers, though it was sent before the log.
    exchange = ("HIL_SENSOR", "HIL_ACTUATOR_CONTROLS")
    kinds = [m.get_type() for m in logged if m.get_type() in exchange]
    assert kinds[:4] == ["HIL_SENSOR", "HIL_SENSOR", "HIL_SENSOR", "HIL_ACTUATOR_CONTROLS"]


@pytest.mark.parametrize("spin_us", [1000.0, 0.0])
def test_a_ground_station_command_takes_effect_within_a_frame_or_two_in_lockstep(
    tmp_path: Path, spin_us: float
) -> None:
    """Polling for the next frame must not keep a ground station waiting for the loop."""
    with Autopilot(tmp_path, config_text=f"[links]\nsim_spin_us = {spin_us}\n") as ap:
        ap.sync()
        ap.run(20)
        for _ in range(10):
            since = ap.mark()
            ap.send_gcs(command_long(mav.MAV_CMD_REQUEST_MESSAGE, 148.0))  # AUTOPILOT_VERSION
            frames = 0
            while not any(m.get_type() == "COMMAND_ACK" for m in ap.gcs_inbox[since:]):
                assert frames < 50, "no COMMAND_ACK"
                ap.step()
                frames += 1
            # The frame sent right after the command may race it; the next one may not.
            assert frames <= 2
        assert ap.stop() == 0
