"""Who the vehicle says it is: HEARTBEAT, AUTOPILOT_VERSION and the version banner.

The vehicle presents itself as an ArduPilot Rover boat so that ground stations
show and set its modes by Rover's custom-mode numbers.

The version it reports is 4.6.3, release type "dev" (FIRMWARE_VERSION_TYPE_DEV):
- QGroundControl reads ArduPilot's parameter descriptions for the version a
  vehicle reports, supports ArduPilot 4.0 and up only, and warns "not running
  latest stable firmware" on every connect when an *official* release is older
  than the newest it knows (FirmwarePlugin::checkIfIsLatestStable: only type
  OFFICIAL is compared). 4.6.3 is the Rover release whose parameter definitions
  ours are held against (tests/ardupilot_rover_params.py), so the descriptions it
  shows are the right ones; "dev" says truthfully that this is not that release
  and keeps the warning away.
- Our own version (the package's) is in the banner, the STATUSTEXT lines that
  MAV_CMD_DO_SEND_BANNER answers with, which Mission Planner asks for at connect.
"""

from __future__ import annotations

from importlib import metadata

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

# Rover 4.6.3's parameter definitions, release type "dev" in the low byte, as ArduPilot packs it.
ROVER_VERSION = (4, 6, 3)
FLIGHT_SW_VERSION = (
    (ROVER_VERSION[0] << 24)
    | (ROVER_VERSION[1] << 16)
    | (ROVER_VERSION[2] << 8)
    | mav.FIRMWARE_VERSION_TYPE_DEV
)


def jetpilot_version() -> str:
    try:
        return metadata.version("jetpilot")
    except metadata.PackageNotFoundError:  # run from a source tree that was never installed
        return "unknown"


def banner() -> list[str]:
    """The version banner, each line one STATUSTEXT (at most 50 characters): ArduPilot's
    first line names the firmware and its version, its last the frame; ours says what
    answers and which Rover version it reports."""
    rover = ".".join(str(n) for n in ROVER_VERSION)
    return [
        f"jetpilot V{jetpilot_version()} (as Rover {rover} dev)"[:50],
        "Frame: BOAT (twin waterjet)",
    ]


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
