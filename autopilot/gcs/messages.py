"""Telemetry messages built from a `VehicleSnapshot`, one function per message.

Unknown values are sent the way MAVLink marks them unknown (UINT16_MAX, -1, 0
position), never as a made-up number. SYS_STATUS claims only sensors the boat
has: gyro, accelerometer, magnetometer, GPS, the estimator (AHRS), the battery
monitor when it reports a voltage, and the pre-arm check.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mav

from autopilot.gcs.identity import heartbeat
from autopilot.gcs.vehicle_api import VehicleSnapshot
from autopilot.mode_numbers import AUTO

UINT16_MAX = 65535
INT16_MAX = 32767

_SENSOR_BITS = {
    "gyro": mav.MAV_SYS_STATUS_SENSOR_3D_GYRO,
    "accel": mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL,
    "mag": mav.MAV_SYS_STATUS_SENSOR_3D_MAG,
    "gps": mav.MAV_SYS_STATUS_SENSOR_GPS,
    "attitude": mav.MAV_SYS_STATUS_AHRS,
    "prearm": mav.MAV_SYS_STATUS_PREARM_CHECK,
}

# Horizontal and vertical states a surface boat has by construction (it floats at
# sea level), so the vertical flags follow the horizontal position's health.
_EKF_POSITION_FLAGS = (
    mav.EKF_VELOCITY_HORIZ
    | mav.EKF_VELOCITY_VERT
    | mav.EKF_POS_HORIZ_REL
    | mav.EKF_POS_HORIZ_ABS
    | mav.EKF_POS_VERT_ABS
    | mav.EKF_PRED_POS_HORIZ_REL
    | mav.EKF_PRED_POS_HORIZ_ABS
)

Builder = Callable[[VehicleSnapshot, int], "mav.MAVLink_message | None"]


def _deg_e7(value: float) -> int:
    return round(value * 1e7) if math.isfinite(value) else 0


def _clamp_int(value: float, lo: int, hi: int, unknown: int) -> int:
    if not math.isfinite(value):
        return unknown
    return max(lo, min(hi, round(value)))


def _cdeg_0_360(angle_rad: float) -> int:
    """An angle as centidegrees 0..35999, UINT16_MAX when unknown."""
    if not math.isfinite(angle_rad):
        return UINT16_MAX
    return round(math.degrees(angle_rad) * 100.0) % 36000


def sys_status(s: VehicleSnapshot, _boot_ms: int) -> mav.MAVLink_sys_status_message:
    present = sum(_SENSOR_BITS.values())
    healthy_flags = {
        "gyro": s.gyro_healthy,
        "accel": s.accel_healthy,
        "mag": s.mag_healthy,
        "gps": s.gps_healthy,
        "attitude": s.attitude_healthy,
        "prearm": s.prearm_ok,
    }
    health = sum(bit for key, bit in _SENSOR_BITS.items() if healthy_flags[key])
    if math.isfinite(s.battery_voltage_v):
        present |= mav.MAV_SYS_STATUS_SENSOR_BATTERY
        health |= mav.MAV_SYS_STATUS_SENSOR_BATTERY
    return mav.MAVLink_sys_status_message(
        onboard_control_sensors_present=present,
        onboard_control_sensors_enabled=present,
        onboard_control_sensors_health=health,
        load=max(0, min(1000, s.load_permille)),
        voltage_battery=_clamp_int(s.battery_voltage_v * 1000.0, 0, UINT16_MAX - 1, UINT16_MAX),
        current_battery=_clamp_int(s.battery_current_a * 100.0, -1, INT16_MAX, -1),
        battery_remaining=max(-1, min(100, s.battery_remaining_pct)),
        drop_rate_comm=0,
        errors_comm=0,
        errors_count1=0,
        errors_count2=0,
        errors_count3=0,
        errors_count4=0,
    )


def system_time(s: VehicleSnapshot, boot_ms: int) -> mav.MAVLink_system_time_message:
    return mav.MAVLink_system_time_message(max(0, s.unix_time_usec), boot_ms)


def gps_raw_int(s: VehicleSnapshot, _boot_ms: int) -> mav.MAVLink_gps_raw_int_message:
    speed = s.gps_speed_mps
    return mav.MAVLink_gps_raw_int_message(
        time_usec=max(0, s.gps_time_usec),
        fix_type=max(0, s.gps_fix_type),
        lat=_deg_e7(s.gps_lat_deg),
        lon=_deg_e7(s.gps_lon_deg),
        alt=_clamp_int(s.gps_alt_m * 1000.0, -(2**31), 2**31 - 1, 0),
        eph=_clamp_int(s.gps_eph_m * 100.0, 0, UINT16_MAX - 1, UINT16_MAX),
        epv=_clamp_int(s.gps_epv_m * 100.0, 0, UINT16_MAX - 1, UINT16_MAX),
        vel=_clamp_int(speed * 100.0, 0, UINT16_MAX - 1, UINT16_MAX),
        cog=_cdeg_0_360(s.gps_course_rad),
        satellites_visible=255 if s.gps_satellites < 0 else min(254, s.gps_satellites),
        h_acc=_clamp_int(s.gps_eph_m * 1000.0, 0, 2**32 - 1, 0),
        v_acc=_clamp_int(s.gps_epv_m * 1000.0, 0, 2**32 - 1, 0),
    )


def attitude(s: VehicleSnapshot, boot_ms: int) -> mav.MAVLink_attitude_message:
    return mav.MAVLink_attitude_message(
        boot_ms, s.roll_rad, s.pitch_rad, s.yaw_rad,
        s.roll_rate_radps, s.pitch_rate_radps, s.yaw_rate_radps,
    )  # fmt: skip


def global_position_int(
    s: VehicleSnapshot, boot_ms: int
) -> mav.MAVLink_global_position_int_message:
    relative = s.alt_m - s.home_alt_m if s.home_set else 0.0
    return mav.MAVLink_global_position_int_message(
        time_boot_ms=boot_ms,
        lat=_deg_e7(s.lat_deg),
        lon=_deg_e7(s.lon_deg),
        alt=_clamp_int(s.alt_m * 1000.0, -(2**31), 2**31 - 1, 0),
        relative_alt=_clamp_int(relative * 1000.0, -(2**31), 2**31 - 1, 0),
        vx=_clamp_int(s.vel_north_mps * 100.0, -INT16_MAX, INT16_MAX, 0),
        vy=_clamp_int(s.vel_east_mps * 100.0, -INT16_MAX, INT16_MAX, 0),
        vz=_clamp_int(s.vel_down_mps * 100.0, -INT16_MAX, INT16_MAX, 0),
        hdg=_cdeg_0_360(s.yaw_rad),
    )


def servo_output_raw(s: VehicleSnapshot, boot_ms: int) -> mav.MAVLink_servo_output_raw_message:
    channels = [max(0, min(UINT16_MAX, int(us))) for us in s.servo_us[:16]]
    channels += [0] * (16 - len(channels))
    return mav.MAVLink_servo_output_raw_message((boot_ms * 1000) & 0xFFFFFFFF, 0, *channels)


def mission_current(s: VehicleSnapshot, _boot_ms: int) -> mav.MAVLink_mission_current_message:
    # total excludes home, as MAVLink asks of autopilots that store home as item 0.
    total = max(0, s.mission_count - 1) if s.mission_count else UINT16_MAX
    if s.mission_count <= 1:
        state = mav.MISSION_STATE_NO_MISSION
    elif s.custom_mode == AUTO:
        state = mav.MISSION_STATE_ACTIVE
    else:
        state = (
            mav.MISSION_STATE_NOT_STARTED if s.mission_current <= 1 else mav.MISSION_STATE_PAUSED
        )
    return mav.MAVLink_mission_current_message(
        seq=max(0, s.mission_current),
        total=total,
        mission_state=state,
        mission_mode=1 if s.custom_mode == AUTO else 0,
    )


def vfr_hud(s: VehicleSnapshot, _boot_ms: int) -> mav.MAVLink_vfr_hud_message:
    heading = _cdeg_0_360(s.yaw_rad)
    return mav.MAVLink_vfr_hud_message(
        airspeed=s.water_speed_mps,
        groundspeed=s.ground_speed_mps,
        heading=0 if heading == UINT16_MAX else heading // 100,
        throttle=_clamp_int(s.throttle * 100.0, 0, 100, 0),
        alt=s.alt_m,
        climb=-s.vel_down_mps,
    )


def battery_status(s: VehicleSnapshot, _boot_ms: int) -> mav.MAVLink_battery_status_message:
    voltages = [UINT16_MAX] * 10
    # Cell voltages are not measured: the pack voltage goes in cell 0, as MAVLink asks.
    voltages[0] = _clamp_int(s.battery_voltage_v * 1000.0, 0, UINT16_MAX - 1, UINT16_MAX)
    return mav.MAVLink_battery_status_message(
        id=0,
        battery_function=mav.MAV_BATTERY_FUNCTION_ALL,
        type=mav.MAV_BATTERY_TYPE_UNKNOWN,
        temperature=INT16_MAX,
        voltages=voltages,
        current_battery=_clamp_int(s.battery_current_a * 100.0, -1, INT16_MAX, -1),
        current_consumed=-1,
        energy_consumed=-1,
        battery_remaining=max(-1, min(100, s.battery_remaining_pct)),
    )


# HOME_POSITION before home is set: QGroundControl re-sends its stream-rate requests when it
# hears none for 10 s (APMFirmwarePlugin::adjustIncomingMavlinkMessage), so it streams from
# the start, with an unknown position (INT32_MAX: 214.7 deg, no valid coordinate to draw).
HOME_UNKNOWN_E7 = 2**31 - 1


def home_position(s: VehicleSnapshot, boot_ms: int) -> mav.MAVLink_home_position_message | None:
    home_set = s.home_lat_deg is not None and s.home_lon_deg is not None
    return mav.MAVLink_home_position_message(
        latitude=_deg_e7(s.home_lat_deg) if s.home_lat_deg is not None else HOME_UNKNOWN_E7,
        longitude=_deg_e7(s.home_lon_deg) if s.home_lon_deg is not None else HOME_UNKNOWN_E7,
        altitude=_clamp_int(s.home_alt_m * 1000.0, -(2**31), 2**31 - 1, 0) if home_set else 0,
        x=0.0,
        y=0.0,
        z=0.0,
        q=[1.0, 0.0, 0.0, 0.0],
        approach_x=0.0,
        approach_y=0.0,
        approach_z=0.0,
        time_usec=boot_ms * 1000,
    )


def ekf_status_report(s: VehicleSnapshot, _boot_ms: int) -> mav.MAVLink_ekf_status_report_message:
    flags = 0
    if s.attitude_healthy:
        flags |= mav.EKF_ATTITUDE
    if s.position_healthy:
        flags |= _EKF_POSITION_FLAGS
    if not (s.attitude_healthy or s.position_healthy):
        flags |= mav.EKF_UNINITIALIZED
    return mav.MAVLink_ekf_status_report_message(
        flags=flags,
        velocity_variance=s.velocity_variance,
        pos_horiz_variance=s.pos_horiz_variance,
        pos_vert_variance=0.0,
        compass_variance=s.compass_variance,
        terrain_alt_variance=0.0,
    )


def heartbeat_of(s: VehicleSnapshot, _boot_ms: int) -> mav.MAVLink_heartbeat_message:
    return heartbeat(s.custom_mode, s.armed, s.system_status)


BUILDERS: dict[int, Builder] = {
    mav.MAVLINK_MSG_ID_HEARTBEAT: heartbeat_of,
    mav.MAVLINK_MSG_ID_SYS_STATUS: sys_status,
    mav.MAVLINK_MSG_ID_SYSTEM_TIME: system_time,
    mav.MAVLINK_MSG_ID_GPS_RAW_INT: gps_raw_int,
    mav.MAVLINK_MSG_ID_ATTITUDE: attitude,
    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: global_position_int,
    mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: servo_output_raw,
    mav.MAVLINK_MSG_ID_MISSION_CURRENT: mission_current,
    mav.MAVLINK_MSG_ID_VFR_HUD: vfr_hud,
    mav.MAVLINK_MSG_ID_BATTERY_STATUS: battery_status,
    mav.MAVLINK_MSG_ID_HOME_POSITION: home_position,
    mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT: ekf_status_report,
}
