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
