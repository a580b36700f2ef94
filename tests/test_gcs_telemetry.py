"""Heartbeat identity, stream rates over simulated time, rate requests, peers."""

from __future__ import annotations

from collections import Counter
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav
from test_gcs_support import GcsWire, command_long, gcs_heartbeat, make_server, of_type

from autopilot.gcs import (
    ACRO,
    AUTO,
    GUIDED,
    HOLD,
    LOITER,
    MANUAL,
    MAV_STATE_ACTIVE,
    RTL,
    SMART_RTL,
    STEERING,
    heartbeat,
)

pytestmark = pytest.mark.timeout(30)
TICK_S = 0.02


def run(wire: GcsWire, start: float, seconds: float, every: float = TICK_S) -> Counter[str]:
    """Tick the server at `every` for `seconds` of simulated time; count what one link got."""
    counts: Counter[str] = Counter()
    steps = round(seconds / every)
    for n in range(steps):
        counts.update(m.get_type() for m in wire.tick(start + n * every))
    return counts


@pytest.mark.parametrize(
    ("mode", "armed", "expected"),
    [
        (MANUAL, False, 1 + 64),
        (MANUAL, True, 1 + 64 + 128),
        (ACRO, True, 1 + 128),
        (STEERING, False, 1),
        (HOLD, True, 1 + 128),
        (LOITER, False, 1 + 8),
        (AUTO, True, 1 + 8 + 128),
        (RTL, True, 1 + 8 + 128),
        (SMART_RTL, False, 1 + 8),
        (GUIDED, True, 1 + 8 + 128),
    ],
)
def test_heartbeat_fields_per_mode_and_arming(mode: int, armed: bool, expected: int) -> None:
    hb = heartbeat(mode, armed, MAV_STATE_ACTIVE)
    assert (hb.type, hb.autopilot) == (11, 3)
    assert (hb.base_mode, hb.custom_mode, hb.system_status) == (expected, mode, MAV_STATE_ACTIVE)
    packed = hb.pack(mav.MAVLink(None, srcSystem=1, srcComponent=1))
    assert mav.MAVLink(None).parse_char(packed).base_mode == expected


def test_a_new_peer_gets_a_heartbeat_at_once() -> None:
    server, _ = make_server()
    wire = GcsWire(server)
    (hb,) = wire.greeting
    assert (hb.get_type(), hb.type, hb.custom_mode) == ("HEARTBEAT", 11, HOLD)
    assert wire.send(gcs_heartbeat(), 0.5) == []
    other = GcsWire(server, link=0, sysid=254)
    assert [m.get_type() for m in other.greeting] == ["HEARTBEAT"]


def test_stream_rates_over_ten_seconds() -> None:
    server, vehicle = make_server()
    vehicle.update(battery_voltage_v=12.6)
    wire = GcsWire(server)
    counts = run(wire, 0.0, 10.0)
    assert counts["GLOBAL_POSITION_INT"] == 50
    assert counts["ATTITUDE"] == 100
    for name in ("SYS_STATUS", "GPS_RAW_INT"):
        assert counts[name] == 20
    assert counts["VFR_HUD"] == 50
    for name in ("HEARTBEAT", "MISSION_CURRENT", "HOME_POSITION", "BATTERY_STATUS",
                 "SERVO_OUTPUT_RAW", "SYSTEM_TIME", "EKF_STATUS_REPORT"):  # fmt: skip
        assert counts[name] == 10, name


def test_the_default_streams_share_ticks_at_the_control_rate() -> None:
    """On 30 ms control ticks, telemetry goes out on 10 per second (the fastest stream's
    rate), not on a tick of its own for every stream."""
    server, _ = make_server()
    wire = GcsWire(server)
    busy = 0
    for n in range(1, 334):  # 10 s of 30 ms ticks
        if wire.tick(n * 0.030):
            busy += 1
    assert busy == 100


def test_a_slow_tick_does_not_burst_missed_messages() -> None:
    server, _ = make_server()
    wire = GcsWire(server)
    wire.tick(0.0)
    counts = Counter(m.get_type() for m in wire.tick(3.0))
    assert counts["ATTITUDE"] == 1 and counts["HEARTBEAT"] == 1


def test_every_link_gets_every_telemetry_message() -> None:
    server, _ = make_server()
    a, b = GcsWire(server, 0), GcsWire(server, 1, sysid=254)
    server.add_link(2, 0.0)  # an outbound link nobody has spoken on yet
    out = server.tick(0.0)
    names = [sorted(m.get_type() for m in out[link]) for link in (0, 1, 2)]
    assert names[0] == names[1] == names[2] and "HEARTBEAT" in names[0]
    assert a.link != b.link


def test_set_message_interval_changes_disables_and_restores_a_rate() -> None:
    server, _ = make_server()
    wire = GcsWire(server)
    ack = wire.send(command_long(511, 33.0, 50_000.0), 0.0)[0]
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    assert run(wire, 0.0, 2.0)["GLOBAL_POSITION_INT"] == 40
    interval = of_type(wire.send(command_long(510, 33.0), 2.0), "MESSAGE_INTERVAL")[0]
    assert (interval.message_id, interval.interval_us) == (33, 50_000)
    wire.send(command_long(511, 33.0, -1.0), 2.0)
    assert run(wire, 2.0, 2.0)["GLOBAL_POSITION_INT"] == 0
    wire.send(command_long(511, 33.0, 0.0), 4.0)
    assert run(wire, 4.0, 2.0)["GLOBAL_POSITION_INT"] == 10
    assert wire.send(command_long(511, 9999.0, 1e5), 6.0)[0].result == 3


def test_set_message_interval_is_per_link() -> None:
    server, _ = make_server(telemetry_period_s=TICK_S)  # this test ticks every 20 ms
    fast, plain = GcsWire(server, 0), GcsWire(server, 1, sysid=254)
    fast.send(command_long(511, 30.0, 20_000.0), 0.0)
    counts: list[Counter[str]] = [Counter(), Counter()]
    for n in range(50):
        out = server.tick(n * TICK_S)
        for i, link in enumerate((0, 1)):
            counts[i].update(m.get_type() for m in out[link])
    assert (counts[0]["ATTITUDE"], counts[1]["ATTITUDE"]) == (50, 10)
    assert plain.link == 1


def test_request_data_stream_sets_and_stops_a_group() -> None:
    server, _ = make_server()
    wire = GcsWire(server)
    wire.send(mav.MAVLink_request_data_stream_message(1, 1, mav.MAV_DATA_STREAM_POSITION, 2, 1), 0)
    assert run(wire, 0.0, 5.0)["GLOBAL_POSITION_INT"] == 10
    wire.send(mav.MAVLink_request_data_stream_message(1, 1, mav.MAV_DATA_STREAM_ALL, 0, 0), 5.0)
    counts = run(wire, 5.0, 3.0)
    for name in ("GLOBAL_POSITION_INT", "ATTITUDE", "SYS_STATUS", "VFR_HUD"):
        assert counts[name] == 0
    assert counts["HEARTBEAT"] == 3  # not a data stream: never stopped
    wire.send(mav.MAVLink_request_data_stream_message(1, 1, mav.MAV_DATA_STREAM_ALL, 4, 1), 8.0)
    assert run(wire, 8.0, 5.0)["ATTITUDE"] == 20


def test_heartbeat_at_once_after_a_mode_or_arming_change() -> None:
    server, vehicle = make_server()
    wire = GcsWire(server)
    other = GcsWire(server, 1, sysid=254)
    run(wire, 0.0, 0.5)
    assert of_type(wire.tick(0.52), "HEARTBEAT") == []
    wire.send(command_long(176, 1.0, GUIDED), 0.53)
    out = server.tick(0.54)
    for link in (0, 1):
        (hb,) = of_type(out[link], "HEARTBEAT")
        assert (hb.custom_mode, hb.base_mode) == (GUIDED, 1 + 8)
    vehicle.update(armed=True)  # the vehicle armed itself (e.g. a script)
    (hb,) = of_type(wire.tick(0.56), "HEARTBEAT")
    assert hb.base_mode & 128
    assert other.link == 1


def test_time_boot_ms_never_goes_backwards() -> None:
    server, vehicle = make_server()
    wire = GcsWire(server)
    seen: list[int] = []
    for n, boot_ms in enumerate([100, 300, 200, 250, 400]):
        vehicle.update(time_boot_ms=boot_ms)
        for m in wire.tick(n * 1.0):
            if hasattr(m, "time_boot_ms"):
                seen.append(m.time_boot_ms)
    assert seen == sorted(seen) and seen[-1] == 400 and 200 not in seen


def test_sys_status_claims_only_what_is_true() -> None:
    server, vehicle = make_server()
    wire = GcsWire(server)
    vehicle.update(gyro_healthy=True, accel_healthy=True, mag_healthy=False, gps_healthy=True,
                   prearm_ok=False)  # fmt: skip
    (status,) = of_type(wire.tick(0.0), "SYS_STATUS")
    gyro, accel, mag = 1, 2, 4
    gps, prearm = mav.MAV_SYS_STATUS_SENSOR_GPS, mav.MAV_SYS_STATUS_PREARM_CHECK
    present, health = status.onboard_control_sensors_present, status.onboard_control_sensors_health
    for bit in (gyro, accel, mag, gps, prearm):
        assert present & bit
    assert health & gyro and health & accel and health & gps
    assert not health & mag and not health & prearm
    assert not present & mav.MAV_SYS_STATUS_GEOFENCE
    assert not present & mav.MAV_SYS_STATUS_SENSOR_BATTERY  # no voltage reported
    assert status.voltage_battery == 65535
    vehicle.update(prearm_ok=True, battery_voltage_v=12.4)
    (status,) = of_type(wire.tick(1.0), "SYS_STATUS")
    assert status.onboard_control_sensors_health & prearm
    assert status.voltage_battery == 12400


def test_position_attitude_and_hud_values() -> None:
    server, vehicle = make_server()
    wire = GcsWire(server)
    vehicle.update(vel_north_mps=1.0, vel_east_mps=-0.5, yaw_rad=-1.5707963, throttle=0.42,
                   water_speed_mps=1.2, ground_speed_mps=1.1, time_boot_ms=1234)  # fmt: skip
    out: list[Any] = wire.tick(0.0)
    (pos,) = of_type(out, "GLOBAL_POSITION_INT")
    assert (pos.vx, pos.vy, pos.hdg, pos.time_boot_ms) == (100, -50, 27000, 1234)
    (hud,) = of_type(out, "VFR_HUD")
    assert (hud.heading, hud.throttle) == (270, 42)
    assert hud.airspeed == pytest.approx(1.2) and hud.groundspeed == pytest.approx(1.1)
    (att,) = of_type(out, "ATTITUDE")
    assert att.yaw == pytest.approx(-1.5707963)


def test_home_position_and_battery_status_stream_before_home_is_set() -> None:
    """QGroundControl re-sends its stream rates after 10 s without either (issue 12)."""
    server, vehicle = make_server()
    vehicle.update(home_lat_deg=None, home_lon_deg=None)
    wire = GcsWire(server)
    seen = []
    for step in range(300):  # 9 s at the 30 ms tick
        seen += wire.tick(step * 0.03)
    homes = of_type(seen, "HOME_POSITION")
    assert len(homes) >= 8 and len(of_type(seen, "BATTERY_STATUS")) >= 8
    assert all((h.latitude, h.longitude) == (2**31 - 1, 2**31 - 1) for h in homes)  # unknown
    vehicle.update(home_lat_deg=38.0, home_lon_deg=23.0)
    (home, *_) = of_type(wire.tick(9.0) + wire.tick(10.0), "HOME_POSITION")
    assert (home.latitude, home.longitude) == (380000000, 230000000)


def test_seconds_since_gcs_heartbeat() -> None:
    server, _ = make_server()
    server.add_link(3, 0.0)
    assert server.seconds_since_gcs_heartbeat(1.0) is None
    wire = GcsWire(server, 1)
    assert server.seconds_since_gcs_heartbeat(2.5) == 2.5
    wire.send(gcs_heartbeat(), 4.0)
    assert server.seconds_since_gcs_heartbeat(4.5) == 0.5
    assert server.last_gcs_heartbeat(1) == 4.0 and server.last_gcs_heartbeat(3) is None
    # A heartbeat from something that is not a ground station keeps no failsafe alive.
    companion = GcsWire(server, 2, sysid=1, compid=191, connect=False)
    onboard = mav.MAVLink_heartbeat_message(mav.MAV_TYPE_ONBOARD_CONTROLLER, 8, 0, 0, 4, 3)
    companion.send(onboard, 9.0)
    assert server.seconds_since_gcs_heartbeat(10.0) == 6.0
