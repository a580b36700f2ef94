"""ArduPilot Rover's custom-mode numbers, which this boat uses as its own.

Ground stations (QGroundControl, Mission Planner, MAVProxy, MAVSDK) show and
set modes by these numbers when the vehicle reports MAV_AUTOPILOT_ARDUPILOTMEGA.
"""

MANUAL = 0
ACRO = 1
STEERING = 3
HOLD = 4
LOITER = 5
AUTO = 10
RTL = 11
SMART_RTL = 12
GUIDED = 15

MODE_NAMES = {
    MANUAL: "MANUAL",
    ACRO: "ACRO",
    STEERING: "STEERING",
    HOLD: "HOLD",
    LOITER: "LOITER",
    AUTO: "AUTO",
    RTL: "RTL",
    SMART_RTL: "SMART_RTL",
    GUIDED: "GUIDED",
}

# Rover modes QGroundControl and Mission Planner list that this boat does not fly: refused
# by name, so a user learns it is a choice of this boat, not a wrong number.
NOT_FLOWN = {6: "FOLLOW", 7: "SIMPLE", 8: "DOCK", 9: "CIRCLE"}


def refusal_of_mode(mode: float) -> str:
    """Why a mode number that is not one of MODE_NAMES is refused."""
    if mode == int(mode) and int(mode) in NOT_FLOWN:
        return f"{NOT_FLOWN[int(mode)]} (Rover mode {int(mode)}) is not flown by this boat"
    return f"mode {mode:g} is not a Rover mode"
