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
# Libraries Rover-4.6.3 builds whose @Param blocks were read at ArduPilot master (the index
# holds them at other commits than 4.6.3's); each block below is the same in the 4.x files read.
_LIBRARY = "read at master; the library Rover-4.6.3 builds"
RCMAPPER_CPP = f"libraries/AP_RCMapper/AP_RCMapper.cpp ({_LIBRARY})"
RC_CHANNEL_CPP = f"libraries/RC_Channel/RC_Channel.cpp ({_LIBRARY})"
RC_CHANNELS_VARINFO = f"libraries/RC_Channel/RC_Channels_VarInfo.h ({_LIBRARY})"
COMPASS_CPP = f"libraries/AP_Compass/AP_Compass.cpp ({_LIBRARY})"
INS_CPP = f"libraries/AP_InertialSensor/AP_InertialSensor_Params.cpp ({_LIBRARY})"
ROVER_MODES = {
    0: "Manual", 1: "Acro", 3: "Steering", 4: "Hold", 5: "Loiter", 6: "Follow", 7: "Simple",
    8: "Dock", 9: "Circle", 10: "Auto", 11: "RTL", 12: "SmartRTL", 15: "Guided",
}  # fmt: skip
# The battery monitor's parameters (BATT_*) were read at ArduPilot master, commit
# 0134d01ac18cd1ff7a4f61515424cdfc63c4c0b2: the ones shared here (CAPACITY, LOW_TIMER,
# LOW_VOLT, LOW_MAH, CRT_VOLT, CRT_MAH, FS_LOW_ACT, FS_CRT_ACT) have kept their names,
# units and Rover values since 4.0. GCS_PID_MASK's Rover bits at master, commit
# 00dff1258d5ba71ae07b14111422f35ff3f2e390 (Rover/Parameters.cpp).
BATT_CPP = "libraries/AP_BattMonitor/AP_BattMonitor_Params.cpp, ArduPilot master (0134d01ac18c)"
ROVER_MASTER = "Rover/Parameters.cpp, ArduPilot master (00dff1258d5b)"
BATT_ROVER_ACTIONS = {
    0: "None", 1: "RTL", 2: "Hold", 3: "SmartRTL", 4: "SmartRTL or Hold", 5: "Terminate"
}  # fmt: skip


@dataclass(frozen=True)
class ArduPilotParam:
    unit: str  # @Units ("" when none)
    lo: float | None  # @Range, None when there is none
    hi: float | None
    values: dict[int, str] | None  # @Values (ARMING_CHECK: its bitmask read as values)
    source: str
    bitmask: dict[int, str] | None = None  # @Bitmask: bit number -> meaning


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
    # Rover/Parameters.cpp: MODE_CH has neither range nor values; MODE1..6 share MODE1's.
    "MODE_CH": ArduPilotParam("", None, None, None, PARAMETERS_CPP),
    **{
        f"MODE{n}": ArduPilotParam("", None, None, ROVER_MODES, PARAMETERS_CPP)
        for n in range(1, 7)
    },
    # FS_OPTIONS is a bitmask (0: Failsafe enabled in Hold mode), read as values.
    "FS_OPTIONS": ArduPilotParam(
        "", None, None, {0: "None", 1: "Failsafe enabled in Hold mode"}, PARAMETERS_CPP
    ),
    "FRAME_CLASS": ArduPilotParam(
        "", None, None, {0: "Undefined", 1: "Rover", 2: "Boat", 3: "BalanceBot"}, PARAMETERS_CPP
    ),
    **{
        f"RCMAP_{axis}": ArduPilotParam("", 1, 16, None, RCMAPPER_CPP)
        for axis in ("ROLL", "PITCH", "THROTTLE", "YAW")
    },
    **{
        f"RC{channel}_{end}": ArduPilotParam("PWM", 800, 2200, None, RC_CHANNEL_CPP)
        for channel in range(1, 17)
        for end in ("MIN", "TRIM", "MAX")
    },
    "RC_OVERRIDE_TIME": ArduPilotParam("s", 0, 120, None, RC_CHANNELS_VARINFO),
    # COMPASS_DEV_IDn are @ReadOnly with neither range nor values.
    **{
        name: ArduPilotParam("", None, None, None, COMPASS_CPP)
        for name in ("COMPASS_DEV_ID", "COMPASS_DEV_ID2", "COMPASS_DEV_ID3")
    },
    "COMPASS_USE": ArduPilotParam("", None, None, {0: "Disabled", 1: "Enabled"}, COMPASS_CPP),
    **{
        f"COMPASS_OFS_{axis}": ArduPilotParam("mGauss", -400, 400, None, COMPASS_CPP)
        for axis in "XYZ"
    },
    **{f"INS_ACCOFFS_{axis}": ArduPilotParam("m/s/s", -3.5, 3.5, None, INS_CPP) for axis in "XYZ"},
    "BATT_CAPACITY": ArduPilotParam("mAh", None, None, None, BATT_CPP),
    "BATT_LOW_TIMER": ArduPilotParam("s", 0, 120, None, BATT_CPP),
    "BATT_LOW_VOLT": ArduPilotParam("V", None, None, None, BATT_CPP),
    "BATT_LOW_MAH": ArduPilotParam("mAh", None, None, None, BATT_CPP),
    "BATT_CRT_VOLT": ArduPilotParam("V", None, None, None, BATT_CPP),
    "BATT_CRT_MAH": ArduPilotParam("mAh", None, None, None, BATT_CPP),
    "BATT_FS_LOW_ACT": ArduPilotParam("", None, None, BATT_ROVER_ACTIONS, BATT_CPP),
    "BATT_FS_CRT_ACT": ArduPilotParam("", None, None, BATT_ROVER_ACTIONS, BATT_CPP),
    "GCS_PID_MASK": ArduPilotParam(
        "",
        None,
        None,
        {0: "None", 1: "Steering", 2: "Throttle", 4: "Pitch", 8: "Left Wheel",
         16: "Right Wheel", 32: "Sailboat Heel", 64: "Velocity North", 128: "Velocity East"},
        ROVER_MASTER,
        bitmask={0: "Steering", 1: "Throttle", 2: "Pitch", 3: "Left Wheel", 4: "Right Wheel",
                 5: "Sailboat Heel", 6: "Velocity North", 7: "Velocity East"},
    ),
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
        # libraries/AP_RCMapper (RCMAP_), RC_Channel (RCn_, RC_), AP_Compass, AP_InertialSensor:
        # only the names this project shares (these prefixes are not covered name by name).
        "RCMAP_ROLL", "RCMAP_PITCH", "RCMAP_THROTTLE", "RCMAP_YAW", "RC_OVERRIDE_TIME",
        *(f"RC{c}_{end}" for c in range(1, 17) for end in ("MIN", "TRIM", "MAX")),
        "COMPASS_DEV_ID", "COMPASS_DEV_ID2", "COMPASS_DEV_ID3", "COMPASS_USE",
        "COMPASS_OFS_X", "COMPASS_OFS_Y", "COMPASS_OFS_Z",
        "INS_ACCOFFS_X", "INS_ACCOFFS_Y", "INS_ACCOFFS_Z",
        # libraries/AP_BattMonitor (BATT_, the first battery): AP_BattMonitor_Params.cpp and
        # the analog, sum and SMBus backends' groups
        "BATT_MONITOR", "BATT_CAPACITY", "BATT_WATT_MAX", "BATT_SERIAL_NUM", "BATT_LOW_TIMER",
        "BATT_FS_VOLTSRC", "BATT_LOW_VOLT", "BATT_LOW_MAH", "BATT_CRT_VOLT", "BATT_CRT_MAH",
        "BATT_FS_LOW_ACT", "BATT_FS_CRT_ACT", "BATT_ARM_VOLT", "BATT_ARM_MAH", "BATT_OPTIONS",
        "BATT_ESC_INDEX", "BATT_CRT_TIMER", "BATT_VOLT_PIN", "BATT_CURR_PIN", "BATT_VOLT_MULT",
        "BATT_AMP_PERVLT", "BATT_AMP_OFFSET", "BATT_VLT_OFFSET", "BATT_SUM_MASK",
        "BATT_I2C_BUS", "BATT_I2C_ADDR", "BATT_MAX_VOLT", "BATT_MAX_AMPS", "BATT_SHUNT",
        # GCS_ (Rover/Parameters.cpp: GCS_PID_MASK, above)
    }
)  # fmt: skip

# The prefixes above are covered name by name; these have no Rover 4.6.3 parameter at all.
COVERED_PREFIXES = frozenset(
    {"SYSID_", "CRUISE_", "FS_", "LOIT_", "MIS_", "WP_", "ARMING_", "RTL_", "SPEED_", "TURN_",
     "BATT_", "GCS_"}
)  # fmt: skip
OUR_PREFIXES = frozenset({"SPD_", "HDG_", "CTRL_", "RPM_", "NOZZLE_", "STEER_"})
