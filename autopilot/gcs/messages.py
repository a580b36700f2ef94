"""Telemetry messages built from a `VehicleSnapshot`, one function per message.

Unknown values are sent the way MAVLink marks them unknown (UINT16_MAX, -1, 0
position), never as a made-up number. SYS_STATUS claims only sensors the boat
has: gyro, accelerometer, magnetometer, GPS, the estimator (AHRS), the battery
monitor once one has reported, and the pre-arm check; no geofence (there is none,
and MAVProxy reads a claimed, unhealthy one as a fence breach).

A builder returns None when it has nothing true to say (no home yet, no leg
followed); PID_TUNING is the one message sent several times at once, one per loop
GCS_PID_MASK selects, so its builder returns a list (`MULTI_BUILDERS`).
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mav

from autopilot.control.loops import LoopTerms
from autopilot.gcs.identity import heartbeat
from autopilot.gcs.vehicle_api import VehicleSnapshot
from autopilot.mode_numbers import AUTO, GUIDED
from autopilot.params import GCS_PID_STEERING, GCS_PID_THROTTLE

UINT16_MAX = 65535
INT16_MAX = 32767
INT32_MAX = 2**31 - 1
# MISSION_CURRENT mission_mode: in a mode that flies the mission, or suspended.
MISSION_MODE_IN_MISSION = 1
MISSION_MODE_SUSPENDED = 2
# POSITION_TARGET_GLOBAL_INT type_mask: only the position is meant (as ArduPilot Rover).
_POSITION_ONLY = (
    mav.POSITION_TARGET_TYPEMASK_VX_IGNORE | mav.POSITION_TARGET_TYPEMASK_VY_IGNORE
    | mav.POSITION_TARGET_TYPEMASK_VZ_IGNORE | mav.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | mav.POSITION_TARGET_TYPEMASK_AY_IGNORE | mav.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | mav.POSITION_TARGET_TYPEMASK_YAW_IGNORE | mav.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
)  # fmt: skip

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
MultiBuilder = Callable[[VehicleSnapshot, int], "list[mav.MAVLink_message]"]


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
    if s.battery_present:
        present |= mav.MAV_SYS_STATUS_SENSOR_BATTERY
        if s.battery_healthy:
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
    """The current item (mission sequence: item 0 is home) and the mission's state.

    `total` excludes home, as MAVLink asks of autopilots that store home as item 0, so
    `seq == total` on the last item. The state, as ArduPilot reports it: no mission
    (home alone), not started, active (AUTO flies it), paused (stopped part way, out
    of AUTO), complete; `mission_mode` 1 in AUTO, 2 (suspended) in any other mode.
    """
    total = max(0, s.mission_count - 1) if s.mission_count else UINT16_MAX
    if s.mission_count <= 1:
        state = mav.MISSION_STATE_NO_MISSION
    elif s.mission_done:
        state = mav.MISSION_STATE_COMPLETE
    elif s.custom_mode == AUTO:
        state = mav.MISSION_STATE_ACTIVE
    else:
        state = (
            mav.MISSION_STATE_NOT_STARTED if s.mission_current <= 1 else mav.MISSION_STATE_PAUSED
        )
    in_mission = s.custom_mode == AUTO
    return mav.MAVLink_mission_current_message(
        seq=max(0, s.mission_current),
        total=total,
        mission_state=state,
        mission_mode=MISSION_MODE_IN_MISSION if in_mission else MISSION_MODE_SUSPENDED,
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
    """The pack as the vehicle reads it (its monitor, else its ESCs): sent before any reading
    too, with every value unknown, because QGroundControl re-requests its streams when
    BATTERY_STATUS stops."""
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
        current_consumed=_clamp_int(s.battery_consumed_mah, -1, INT32_MAX, -1),
        energy_consumed=-1,
        battery_remaining=max(-1, min(100, s.battery_remaining_pct)),
        time_remaining=0,
        charge_state=s.battery_charge_state,
        voltages_ext=[0, 0, 0, 0],
        mode=mav.MAV_BATTERY_MODE_UNKNOWN,
        fault_bitmask=0,
    )


# HOME_POSITION before home is set: QGroundControl re-sends its stream-rate requests when it
# hears none for 10 s (APMFirmwarePlugin::adjustIncomingMavlinkMessage), so it streams from
# the start, with an unknown position (INT32_MAX: 214.7 deg, no valid coordinate to draw).
HOME_UNKNOWN_E7 = 2**31 - 1
def esc_telemetry_1_to_4(
    s: VehicleSnapshot, _boot_ms: int
) -> mav.MAVLink_esc_telemetry_1_to_4_message | None:
    """ESCs 0..3 as they last reported (DroneCAN esc.Status); None until one has."""
    if not s.escs:
        return None
    temperature, voltage, current, total, rpm, count = ([0] * 4 for _ in range(6))
    for esc in s.escs:
        i = esc.index
        temperature[i] = _clamp_int(esc.temperature_c, 0, 255, 0)
        voltage[i] = _clamp_int(esc.voltage_v * 100.0, 0, UINT16_MAX, 0)
        current[i] = _clamp_int(esc.current_a * 100.0, 0, UINT16_MAX, 0)
        total[i] = _clamp_int(esc.consumed_mah, 0, UINT16_MAX, 0)
        rpm[i] = _clamp_int(esc.rpm, 0, UINT16_MAX, 0)
        count[i] = esc.count & 0xFFFF
    return mav.MAVLink_esc_telemetry_1_to_4_message(temperature, voltage, current, total, rpm,
                                                    count)


def nav_controller_output(
    s: VehicleSnapshot, _boot_ms: int
) -> mav.MAVLink_nav_controller_output_message | None:
    """Where guidance steers while it follows a leg or holds a point: the heading it asks
    for, the bearing and distance to the target, the cross-track error (what Mission
    Planner draws as the boat's bearing lines and its HUD)."""
    nav = s.nav
    if nav is None:
        return None
    return mav.MAVLink_nav_controller_output_message(
        nav_roll=0.0,
        nav_pitch=0.0,
        nav_bearing=_deg_360(nav.nav_bearing_rad),
        target_bearing=_deg_360(nav.target_bearing_rad),
        wp_dist=_clamp_int(nav.wp_distance_m, 0, UINT16_MAX, 0),
        alt_error=0.0,
        aspd_error=nav.speed_error_mps,
        xtrack_error=nav.cross_track_m,
    )


def position_target_global_int(
    s: VehicleSnapshot, boot_ms: int
) -> mav.MAVLink_position_target_global_int_message | None:
    """The point GUIDED steers to (a go-to target, or where it holds), as ArduPilot sends."""
    nav = s.nav
    if nav is None or s.custom_mode != GUIDED:
        return None
    return mav.MAVLink_position_target_global_int_message(
        time_boot_ms=boot_ms,
        coordinate_frame=mav.MAV_FRAME_GLOBAL,
        type_mask=_POSITION_ONLY,
        lat_int=_deg_e7(nav.target_lat_deg),
        lon_int=_deg_e7(nav.target_lon_deg),
        alt=s.home_alt_m,
        vx=0.0, vy=0.0, vz=0.0, afx=0.0, afy=0.0, afz=0.0, yaw=0.0, yaw_rate=0.0,
    )  # fmt: skip


def pid_tuning(s: VehicleSnapshot, _boot_ms: int) -> list[mav.MAVLink_message]:
    """PID_TUNING for each loop GCS_PID_MASK selects while it runs, as ArduPilot Rover: the
    heading loop (bit "Steering") on axis STEER, desired and achieved heading in degrees;
    the speed loop (bit "Throttle") on axis ACCZ, Rover's axis for it, in m/s. FF, P, I
    and D are the loop's output terms (nozzle fraction, throttle fraction)."""
    out: list[mav.MAVLink_message] = []
    if s.pid_mask & GCS_PID_STEERING and s.pid_heading is not None:
        t = s.pid_heading
        out.append(_pid(mav.PID_TUNING_STEER, t, math.degrees(t.desired),
                        math.degrees(t.achieved)))
    if s.pid_mask & GCS_PID_THROTTLE and s.pid_speed is not None:
        t = s.pid_speed
        out.append(_pid(mav.PID_TUNING_ACCZ, t, t.desired, t.achieved))
    return out


def _pid(axis: int, t: LoopTerms, desired: float, achieved: float) -> mav.MAVLink_message:
    return mav.MAVLink_pid_tuning_message(axis, desired, achieved, t.ff, t.p, t.i, t.d, 0.0, 0.0)


def _deg_360(angle_rad: float) -> int:
    """A bearing in whole degrees 0..359, as ArduPilot fills NAV_CONTROLLER_OUTPUT."""
    if not math.isfinite(angle_rad):
        return 0
    return round(math.degrees(angle_rad)) % 360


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
    mav.MAVLINK_MSG_ID_ESC_TELEMETRY_1_TO_4: esc_telemetry_1_to_4,
    mav.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT: nav_controller_output,
    mav.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT: position_target_global_int,
}
MULTI_BUILDERS: dict[int, MultiBuilder] = {
    mav.MAVLINK_MSG_ID_PID_TUNING: pid_tuning,
}
