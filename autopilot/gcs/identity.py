"""Who the vehicle says it is: HEARTBEAT and AUTOPILOT_VERSION.

The vehicle presents itself as an ArduPilot Rover boat so that ground stations
show and set its modes by Rover's custom-mode numbers.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mav

from autopilot.mode_numbers import (
    AUTO,
    GUIDED,
    LOITER,
    MANUAL,
    RTL,
    SMART_RTL,
)

# Modes in which ArduPilot Rover sets MAV_MODE_FLAG_GUIDED_ENABLED (Rover's is_autopilot_mode).
_GUIDED_FLAG_MODES = {AUTO, GUIDED, RTL, SMART_RTL, LOITER}

CAPABILITIES = (
    mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
)

# Version 0.1.0, release type "official" (0xFF) in the low byte, as ArduPilot packs it.
FLIGHT_SW_VERSION = (0 << 24) | (1 << 16) | (0 << 8) | 0xFF


def base_mode(custom_mode: int, armed: bool) -> int:
    flags = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if armed:
        flags |= mav.MAV_MODE_FLAG_SAFETY_ARMED
    if custom_mode == MANUAL:
        flags |= mav.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    if custom_mode in _GUIDED_FLAG_MODES:
        flags |= mav.MAV_MODE_FLAG_GUIDED_ENABLED
    return flags


def heartbeat(custom_mode: int, armed: bool, system_status: int) -> mav.MAVLink_heartbeat_message:
    return mav.MAVLink_heartbeat_message(
        type=mav.MAV_TYPE_SURFACE_BOAT,
        autopilot=mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
        base_mode=base_mode(custom_mode, armed),
        custom_mode=custom_mode,
        system_status=system_status,
        mavlink_version=3,
    )


def autopilot_version(sysid: int) -> mav.MAVLink_autopilot_version_message:
    # uid is not a hardware id: the sysid keeps two vehicles apart in MAVSDK.
    return mav.MAVLink_autopilot_version_message(
        capabilities=CAPABILITIES,
        flight_sw_version=FLIGHT_SW_VERSION,
        middleware_sw_version=0,
        os_sw_version=0,
        board_version=0,
        flight_custom_version=[0] * 8,
        middleware_custom_version=[0] * 8,
        os_custom_version=[0] * 8,
        vendor_id=0,
        product_id=0,
        uid=sysid,
    )
