"""ArduPilot Rover's parameter definitions, for the names this project shares with it.

Read from ArduPilot's sources at Rover-4.6.3 (ArduPilot/ardupilot commit
6f0c7d9b0beb98ef0b63f867ca47a1c260f1593f, Rover/version.h "ArduRover V4.6.3"),
each entry naming the file its @Param block is in. Ground stations
(QGroundControl, Mission Planner) label a parameter with exactly these
@Units, @Range and @Values, so ours must agree wherever a name is shared.

`DEFINITIONS` holds every parameter we share, in full. `NAMES` lists the
Rover 4.6.3 parameter names under the prefixes this project uses, so that a
new parameter of ours that happens to take an ArduPilot name is caught even
before anyone adds its definition. `OUR_PREFIXES` are prefixes Rover 4.6.3
has no parameter under at all (its RPM sensors are RPM1_*, RPM2_*: a digit).
"""

from __future__ import annotations

from dataclasses import dataclass

ROVER_463 = "ArduPilot Rover-4.6.3 (commit 6f0c7d9b0beb98ef0b63f867ca47a1c260f1593f)"
PARAMETERS_CPP = f"Rover/Parameters.cpp, {ROVER_463}"
WPNAV_CPP = f"libraries/AR_WPNav/AR_WPNav.cpp, {ROVER_463}"
# AP_Arming.cpp was read in its 4.x form (var_info: REQUIRE 0, ACCTHRESH 3, RUDDER 6,
# MIS_ITEMS 7, CHECK 8, OPTIONS 9, MAGTHRESH 10, CRSDP_IGN 11) and at commit 00166c80:
# ARMING_CHECK is a bitmask whose bit 0 is "All" (default 1) and 0 runs no check, up to
# 4.6.x; master later replaced it by ARMING_SKIPCHK.
ARMING_CPP = "libraries/AP_Arming/AP_Arming.cpp, ArduPilot 4.x (ARMING_CHECK bitmask, bit 0 All)"


@dataclass(frozen=True)
class ArduPilotParam:
    unit: str  # @Units ("" when none)
    lo: float | None  # @Range, None when there is none
    hi: float | None
    values: dict[int, str] | None  # @Values (ARMING_CHECK: its bitmask read as values)
    source: str


DEFINITIONS: dict[str, ArduPilotParam] = {
    "SYSID_THISMAV": ArduPilotParam("", 1, 255, None, PARAMETERS_CPP),
    "SYSID_MYGCS": ArduPilotParam("", 1, 255, None, PARAMETERS_CPP),
    "SYSID_ENFORCE": ArduPilotParam(
        "", None, None, {0: "NotEnforced", 1: "Enforced"}, PARAMETERS_CPP
    ),
    "CRUISE_SPEED": ArduPilotParam("m/s", 0, 100, None, PARAMETERS_CPP),
    "CRUISE_THROTTLE": ArduPilotParam("%", 0, 100, None, PARAMETERS_CPP),
    "FS_ACTION": ArduPilotParam(
        "",
        None,
        None,
        {
            0: "Nothing",
            1: "RTL",
            2: "Hold",
            3: "SmartRTL or RTL",
            4: "SmartRTL or Hold",
            5: "Terminate",
        },
        PARAMETERS_CPP,
    ),
    "FS_GCS_ENABLE": ArduPilotParam(
        "",
        None,
        None,
        {0: "Disabled", 1: "Enabled", 2: "Enabled Continue with Mission in Auto"},
        PARAMETERS_CPP,
    ),
    "FS_GCS_TIMEOUT": ArduPilotParam("s", 2, 120, None, PARAMETERS_CPP),
    "FS_TIMEOUT": ArduPilotParam("s", 1, 100, None, PARAMETERS_CPP),
    "LOIT_RADIUS": ArduPilotParam("m", 0, 20, None, PARAMETERS_CPP),
    "LOIT_SPEED_GAIN": ArduPilotParam("", 0, 5, None, PARAMETERS_CPP),
    "LOIT_TYPE": ArduPilotParam(
        "",
        None,
        None,
        {
            0: "Forward or reverse to target point",
            1: "Always face bow towards target point",
            2: "Always face stern towards target point",
        },
        PARAMETERS_CPP,
    ),
    "MIS_DONE_BEHAVE": ArduPilotParam(
        "",
        None,
        None,
        {0: "Hold in Auto Mode", 1: "Loiter in Auto Mode", 2: "Acro Mode", 3: "Manual Mode"},
        PARAMETERS_CPP,
    ),
    "SPEED_MAX": ArduPilotParam("m/s", 0, 30, None, PARAMETERS_CPP),
    "RTL_SPEED": ArduPilotParam("m/s", 0, 100, None, PARAMETERS_CPP),
    "TURN_RADIUS": ArduPilotParam("m", 0, 10, None, PARAMETERS_CPP),
    "WP_SPEED": ArduPilotParam("m/s", 0, 100, None, WPNAV_CPP),
    "WP_RADIUS": ArduPilotParam("m", 0, 100, None, WPNAV_CPP),
    "WP_ACCEL": ArduPilotParam("m/s/s", 0, 100, None, WPNAV_CPP),
    "WP_JERK": ArduPilotParam("m/s/s/s", 0, 100, None, WPNAV_CPP),
    "ARMING_CHECK": ArduPilotParam("", None, None, {0: "None", 1: "All"}, ARMING_CPP),
}

# Every Rover 4.6.3 parameter under the prefixes we use, and the vehicle's own top-level and
# second-group names (Rover/Parameters.cpp var_info and ParametersG2::var_info).
NAMES: frozenset[str] = frozenset(
    {
        # Rover/Parameters.cpp, Rover::var_info
        "FORMAT_VERSION", "LOG_BITMASK", "RST_SWITCH_CH", "INITIAL_MODE", "SYSID_THISMAV",
        "SYSID_MYGCS", "TELEM_DELAY", "GCS_PID_MASK", "AUTO_TRIGGER_PIN", "AUTO_KICKSTART",
        "CRUISE_SPEED", "CRUISE_THROTTLE", "PILOT_STEER_TYPE", "FS_ACTION", "FS_TIMEOUT",
        "FS_THR_ENABLE", "FS_THR_VALUE", "FS_GCS_ENABLE", "FS_CRASH_CHECK", "FS_EKF_ACTION",
        "FS_EKF_THRESH", "MODE_CH", "MODE1", "MODE2", "MODE3", "MODE4", "MODE5", "MODE6",
        # Rover/Parameters.cpp, ParametersG2::var_info
        "SYSID_ENFORCE", "TURN_RADIUS", "ACRO_TURN_RATE", "RTL_SPEED", "FRAME_CLASS",
        "BAL_PITCH_MAX", "CRASH_ANGLE", "FRAME_TYPE", "LOIT_TYPE", "SIMPLE_TYPE",
        "LOIT_RADIUS", "MIS_DONE_BEHAVE", "BAL_PITCH_TRIM", "STICK_MIXING", "SPEED_MAX",
        "LOIT_SPEED_GAIN", "FS_OPTIONS", "GUID_OPTIONS", "MANUAL_OPTIONS", "MANUAL_STR_EXPO",
        "FS_GCS_TIMEOUT",
        # libraries/AR_WPNav/AR_WPNav.cpp (WP_) and AR_PivotTurn.cpp (WP_PIVOT_)
        "WP_SPEED", "WP_RADIUS", "WP_ACCEL", "WP_JERK", "WP_PIVOT_ANGLE", "WP_PIVOT_RATE",
        "WP_PIVOT_DELAY",
        # libraries/AP_Mission/AP_Mission.cpp (MIS_)
        "MIS_TOTAL", "MIS_RESTART", "MIS_OPTIONS",
        # libraries/AP_Arming/AP_Arming.cpp (ARMING_)
        "ARMING_REQUIRE", "ARMING_CHECK", "ARMING_ACCTHRESH", "ARMING_RUDDER",
        "ARMING_MIS_ITEMS", "ARMING_OPTIONS", "ARMING_MAGTHRESH", "ARMING_CRSDP_IGN",
    }
)  # fmt: skip

# The prefixes above are covered name by name; these have no Rover 4.6.3 parameter at all.
COVERED_PREFIXES = frozenset(
    {"SYSID_", "CRUISE_", "FS_", "LOIT_", "MIS_", "WP_", "ARMING_", "RTL_", "SPEED_", "TURN_"}
)
OUR_PREFIXES = frozenset({"SPD_", "HDG_", "CTRL_", "RPM_", "NOZZLE_", "STEER_"})
