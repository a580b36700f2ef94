"""The parameter table: every tunable a ground station can see and change.

One table, `PARAMETERS`, holds each parameter's name (at most 16 characters),
unit, range, default, description and, for an enumeration, the meaning of each
value. The README's parameter table is generated from it (`python -m
autopilot.params --markdown`). Values are floats on the wire
(MAV_PARAM_TYPE_REAL32); integral parameters are marked so a set to 2.5 is
refused rather than rounded.

A name ArduPilot Rover also uses means what it means there: ground stations
label every such parameter with ArduPilot's own description, unit and value
list, so a user who picks "Hold" must get a hold. Our range may be narrower than
ArduPilot's, never wider, and an enumeration offers a subset of its values with
their meanings. `tests/test_params_ardupilot.py` holds the table against
ArduPilot Rover 4.6.3's definitions; a parameter of our own gets a name
ArduPilot does not use.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class ParamSpec:
    name: str
    default: float
    lo: float
    hi: float
    unit: str
    description: str
    integral: bool = False
    values: Mapping[int, str] | None = None  # an enumeration: value -> meaning
    bits: Mapping[int, str] | None = None  # a bitmask: bit number -> meaning

    def __post_init__(self) -> None:
        if len(self.name) > 16 or not self.name.isupper():
            raise ValueError(f"parameter name {self.name!r} must be upper-case, at most 16 chars")
        if not self.lo <= self.default <= self.hi:
            raise ValueError(f"{self.name}: default {self.default} outside [{self.lo}, {self.hi}]")
        if self.values is not None and (
            not self.integral
            or (min(self.values), max(self.values)) != (self.lo, self.hi)
            or self.default not in self.values
        ):
            raise ValueError(f"{self.name}: an enumeration's range is its values, its default one")
        if self.bits is not None and (
            not self.integral or self.lo != 0 or self.hi != sum(1 << bit for bit in self.bits)
        ):
            raise ValueError(f"{self.name}: a bitmask ranges over the sums of its bits")

    @property
    def read_only(self) -> bool:
        """A range of one value: what it says is a fact of this boat, not a setting."""
        return self.lo == self.hi

    def check(self, value: float) -> str | None:
        """The reason `value` cannot be stored, or None when it can."""
        if not math.isfinite(value):
            return f"{self.name}: {value} is not a finite number"
        if self.read_only and value != self.lo:
            return f"{self.name}: read-only ({self.lo:g}: {self.description})"
        if not self.lo <= value <= self.hi:
            return f"{self.name}: {value:g} outside [{self.lo:g}, {self.hi:g}] {self.unit}".rstrip()
        if self.integral and value != round(value):
            return f"{self.name}: {value:g} must be a whole number"
        if self.values is not None and int(value) not in self.values:
            allowed = ", ".join(f"{v} {meaning}" for v, meaning in self.values.items())
            return f"{self.name}: {value:g} is not one of {allowed}"
        return None


FORM_POSITIONAL = 0
FORM_VELOCITY = 1

# FS_ACTION and FS_GCS_ENABLE, as ArduPilot Rover numbers them.
FS_ACTION_NOTHING = 0
FS_ACTION_RTL = 1
FS_ACTION_HOLD = 2
FS_GCS_DISABLED = 0
FS_GCS_ENABLED = 1
FS_GCS_CONTINUE_AUTO = 2
FS_OPTION_ACTIVE_IN_HOLD = 1  # FS_OPTIONS bit 0

FRAME_CLASS_BOAT = 2
RC_CHANNELS = 8  # RC1_.. RC8_: the channels of RC_CHANNELS_OVERRIDE this boat reads
# ArduPilot Rover's mode numbers and names (MODE1's @Values), for those this boat flies.
ROVER_MODE_VALUES = {
    0: "Manual", 1: "Acro", 3: "Steering", 4: "Hold", 5: "Loiter", 10: "Auto", 11: "RTL",
    12: "SmartRTL", 15: "Guided",
}  # fmt: skip
# The hard-iron offset of the config file (`[estimator] mag_offset_gauss`) is what
# COMPASS_OFS_* say, in ArduPilot's sign (added to the field) and unit (milligauss).
COMPASS_OFS_NAMES = ("COMPASS_OFS_X", "COMPASS_OFS_Y", "COMPASS_OFS_Z")
INS_ACCOFFS_NAMES = ("INS_ACCOFFS_X", "INS_ACCOFFS_Y", "INS_ACCOFFS_Z")
MILLIGAUSS_PER_GAUSS = 1000.0
# BATT_FS_LOW_ACT and BATT_FS_CRT_ACT, as ArduPilot Rover numbers them.
BATT_FS_NONE = 0
BATT_FS_RTL = 1
BATT_FS_HOLD = 2
# GCS_PID_MASK bits, as ArduPilot Rover numbers them: its steering loop is our heading
# loop (the nozzle), its throttle loop our speed loop.
GCS_PID_STEERING = 1
GCS_PID_THROTTLE = 2


def _p(
    name: str,
    default: float,
    lo: float,
    hi: float,
    unit: str,
    description: str,
    integral: bool = False,
    values: Mapping[int, str] | None = None,
) -> ParamSpec:
    integral = integral or values is not None
    return ParamSpec(name, default, lo, hi, unit, description, integral, values)


def _bitmask(name: str, default: int, description: str, bits: Mapping[int, str]) -> ParamSpec:
    """A bitmask: 0 .. the sum of its bits, each bit's meaning in the description."""
    meanings = ", ".join(f"{1 << bit} {meaning}" for bit, meaning in bits.items())
    described = f"{description} (add): {meanings}"
    hi = sum(1 << bit for bit in bits)
    return ParamSpec(name, default, 0, hi, "", described, integral=True, bits=bits)


_BATT_ACTIONS = {BATT_FS_NONE: "None", BATT_FS_RTL: "RTL", BATT_FS_HOLD: "Hold"}


def _enum(name: str, default: int, description: str, values: Mapping[int, str]) -> ParamSpec:
    """An enumeration: its range is its values, each value's meaning goes in the description."""
    meanings = ", ".join(f"{value} {meaning}" for value, meaning in values.items())
    described = f"{description}: {meanings}"
    return _p(name, default, min(values), max(values), "", described, values=values)


PARAMETERS: tuple[ParamSpec, ...] = (
    # The speed loop: speed error -> throttle (eq. 30 or eq. 37 of the paper).
    _p("SPD_KP", 0.20, 0.0, 10.0, "1/(m/s)", "Speed loop proportional gain K_pc"),
    _p("SPD_KI", 0.10, 0.0, 10.0, "1/m", "Speed loop integral gain K_ic"),
    _p("SPD_KD", 0.0, 0.0, 10.0, "s/(m/s)", "Speed loop derivative gain K_dc"),
    _p(
        "SPD_FORM",
        FORM_POSITIONAL,
        0,
        1,
        "",
        "Speed PID form: 0 positional (eq. 30), 1 velocity (eq. 37)",
        integral=True,
    ),
    # The heading loop: heading error -> nozzle fraction.
    _p("HDG_KP", 3.0, 0.0, 20.0, "1/rad", "Heading loop proportional gain K_pc"),
    _p("HDG_KI", 0.2, 0.0, 20.0, "1/(rad s)", "Heading loop integral gain K_ic"),
    _p("HDG_KD", 0.3, 0.0, 20.0, "s/rad", "Heading loop derivative gain K_dc"),
    _p(
        "HDG_FORM",
        FORM_POSITIONAL,
        0,
        1,
        "",
        "Heading PID form: 0 positional (eq. 30), 1 velocity (eq. 37)",
        integral=True,
    ),
    _p("CTRL_TS", 0.03, 0.005, 0.5, "s", "Control sampling period T_s"),
    # Guidance.
    _p("WP_RADIUS", 2.0, 0.2, 50.0, "m", "Waypoint acceptance radius"),
    _p("WP_SPEED", 1.5, 0.1, 10.0, "m/s", "Default mission speed"),
    # Failsafes and arming, numbered as ArduPilot Rover numbers them.
    _enum(
        "FS_ACTION",
        FS_ACTION_HOLD,
        "Failsafe action (on ground-station loss)",
        {FS_ACTION_NOTHING: "Nothing", FS_ACTION_RTL: "RTL", FS_ACTION_HOLD: "Hold"},
    ),
    _enum(
        "FS_GCS_ENABLE",
        FS_GCS_ENABLED,
        "Ground-station failsafe (no SYSID_MYGCS heartbeat for FS_GCS_TIMEOUT)",
        {
            FS_GCS_DISABLED: "Disabled",
            FS_GCS_ENABLED: "Enabled",
            FS_GCS_CONTINUE_AUTO: "Enabled Continue with Mission in Auto",
        },
    ),
    _p("FS_GCS_TIMEOUT", 5.0, 2.0, 120.0, "s", "Ground-station heartbeat timeout"),
    _enum("ARMING_CHECK", 1, "Pre-arm checks", {0: "None", 1: "All"}),
    _p("SYSID_THISMAV", 1, 1, 255, "", "MAVLink system id of this vehicle", integral=True),
    _p(
        "SYSID_MYGCS",
        255,
        1,
        255,
        "",
        "MAVLink system id of the ground station: only its heartbeats count for the "
        "ground-station failsafe, only it may send MANUAL_CONTROL",
        integral=True,
    ),
    _enum(
        "SYSID_ENFORCE",
        0,
        "Commands, mode changes and writes only from SYSID_MYGCS",
        {0: "NotEnforced", 1: "Enforced"},
    ),
    # Speed loop feed-forward and the optional inner RPM loop (the appendix's PI regulation).
    _p("CRUISE_SPEED", 1.5, 0.1, 10.0, "m/s", "Speed reached at CRUISE_THROTTLE (feed-forward)"),
    _p("CRUISE_THROTTLE", 50.0, 0.0, 100.0, "%", "Throttle giving CRUISE_SPEED (feed-forward)"),
    _p(
        "RPM_LOOP_ENABLE",
        0,
        0,
        1,
        "",
        "Speed loop drives an RPM setpoint through a PI when RPM is measured (1) or not (0)",
        integral=True,
    ),
    _p("RPM_KP", 0.5, 0.0, 10.0, "1", "RPM loop proportional gain, on rpm/RPM_MAX"),
    _p("RPM_KI", 3.0, 0.0, 50.0, "1/s", "RPM loop integral gain, on rpm/RPM_MAX"),
    _p("RPM_MAX", 15000.0, 1000.0, 50000.0, "rpm", "Jet shaft speed at full throttle"),
    # Steering: nozzle limits and the waterjet's need for thrust to steer.
    _p("NOZZLE_MAX", 1.0, 0.05, 1.0, "", "Largest nozzle command, fraction of full angle"),
    _p("NOZZLE_SLEW", 4.0, 0.1, 100.0, "1/s", "Fastest nozzle command change, fraction per second"),
    _p(
        "HDG_SP_SLEW",
        40.0,
        1.0,
        720.0,
        "deg/s",
        "Fastest change of the heading setpoint fed to the heading PID",
    ),
    _p("STEER_MIN_THR", 0.25, 0.0, 1.0, "", "Least throttle while the heading error is large"),
    _p("STEER_ERR_DEG", 30.0, 1.0, 180.0, "deg", "Heading error above which STEER_MIN_THR holds"),
    # Guidance: line-of-sight path following, approach, loiter.
    _p("WP_LOOKAHEAD", 5.0, 0.5, 100.0, "m", "Line-of-sight look-ahead distance along the leg"),
    _p("WP_SPEED_MIN", 0.3, 0.05, 5.0, "m/s", "Least speed when slowing for the final waypoint"),
    _p("WP_ACCEL", 0.3, 0.02, 5.0, "m/s/s", "Waypoint acceleration (braking into the last one)"),
    _p("WP_CRAB_TC", 3.0, 0.0, 60.0, "s", "Crab (drift) estimate time constant; 0 disables"),
    _p("LOIT_RADIUS", 2.0, 0.3, 20.0, "m", "Station-keeping radius in LOITER"),
    _p("LOIT_SPEED_MAX", 1.0, 0.1, 5.0, "m/s", "Fastest speed used to regain the loiter point"),
    _p("LOIT_KP", 0.1, 0.01, 5.0, "1/s", "Loiter speed per metre of position error"),
    _enum(
        "MIS_DONE_BEHAVE",
        1,
        "At the end of a mission (loiter: at the last waypoint)",
        {0: "Hold in Auto Mode", 1: "Loiter in Auto Mode"},
    ),
    _p(
        "RTL_DONE_BEHAVE",
        1,
        0,
        1,
        "",
        "On reaching home in RTL: 0 hold (idle), 1 loiter at home",
        integral=True,
    ),
    # Sensor and loop failsafes.
    _p("FS_IMU_TIMEOUT", 0.5, 0.02, 10.0, "s", "IMU silent this long: failsafe"),
    _p("FS_GPS_TIMEOUT", 2.0, 0.2, 30.0, "s", "GPS silent this long: failsafe"),
    _p("FS_MAG_TIMEOUT", 2.0, 0.05, 30.0, "s", "Magnetometer silent this long: failsafe"),
    _p("FS_MAN_TIMEOUT", 1.0, 0.1, 30.0, "s", "MANUAL_CONTROL silent this long: motor idle"),
    _p(
        "FS_OVERRUN_N",
        10,
        1,
        1000,
        "",
        "Consecutive overrunning control ticks before safe outputs",
        integral=True,
    ),
    # Station keeping (issue 13): rest inside LOIT_RADIUS, return bow or stern first.
    _enum(
        "LOIT_TYPE",
        0,
        "Loiter behaviour when moving to the target point (ArduPilot's)",
        {
            0: "Forward or reverse to target point",
            1: "Always face bow towards target point",
            2: "Always face stern towards target point",
        },
    ),
    _p(
        "LOIT_REST_MIN_S",
        20.0,
        0.0,
        600.0,
        "s",
        "A rest inside LOIT_RADIUS shorter than this (current or wind pushed the boat out)"
        " makes the next arrival hold the point with thrust; 0 always rests",
    ),
    _p(
        "LOIT_HOLD_S",
        120.0,
        5.0,
        3600.0,
        "s",
        "Holding the point with thrust this long, the boat tries resting again",
    ),
    # Corners (issue 13): the turn begins before the waypoint, sharp ones slower.
    _p(
        "WP_TURN_RADIUS",
        2.8,
        0.0,
        50.0,
        "m",
        "The boat's turning radius with the nozzle hard over (about the same at any speed"
        " for a jet); the turn onto the next leg begins R tan(turn/2) early; 0 turns at the"
        " waypoint",
    ),
    _p(
        "WP_TURN_LAG",
        1.2,
        0.0,
        10.0,
        "s",
        "The heading loop's delay into a turn: the turn also begins this long early",
    ),
    _p(
        "WP_TURN_SPEED",
        0.8,
        0.1,
        10.0,
        "m/s",
        "Speed through right-angle and sharper turns (never faster than the leg's)",
    ),
    _p(
        "WP_TURN_ANGLE",
        45.0,
        0.0,
        180.0,
        "deg",
        "Turns sharper than this slow down, down to WP_TURN_SPEED at 90 deg",
    ),
    _p(
        "WP_TURN_BOOST",
        0.4,
        0.0,
        5.0,
        "m/s",
        "Speed asked above the leg's while turning onto it: a jet turns with its thrust",
    ),
    # Start-up (issue 13).
    _p(
        "ARMING_INNOV_S",
        2.0,
        0.0,
        60.0,
        "s",
        "Arming waits until every estimator innovation has passed its gate this long",
    ),
    # --- Issue 12: the ground station's side. ------------------------------------------------
    # Manual control from a ground station's RC_CHANNELS_OVERRIDE (MAVProxy's `rc`), mapped as
    # ArduPilot Rover maps its channels (its roll channel steers). Channels above RC8 are not
    # read. The ranges default to 1000..2000 us, MAVLink's override range: there is no radio
    # receiver to calibrate, the ground station is the radio.
    _p(
        "RCMAP_ROLL",
        1,
        1,
        8,
        "",
        "RC channel of the steering (the nozzle), Rover's roll channel",
        integral=True,
    ),
    _p(
        "RCMAP_PITCH",
        2,
        1,
        8,
        "",
        "RC channel Rover calls pitch; nothing on this boat reads it",
        integral=True,
    ),
    _p(
        "RCMAP_THROTTLE",
        3,
        1,
        8,
        "",
        "RC channel of the throttle: above its trim ahead, below it astern",
        integral=True,
    ),
    _p(
        "RCMAP_YAW",
        4,
        1,
        8,
        "",
        "RC channel Rover uses for lateral thrust; nothing on this boat reads it",
        integral=True,
    ),
    *(
        spec
        for channel in range(1, RC_CHANNELS + 1)
        for spec in (
            _p(
                f"RC{channel}_MIN",
                1000,
                800,
                2200,
                "PWM",
                f"RC channel {channel}: override value of full negative",
                integral=True,
            ),
            _p(
                f"RC{channel}_TRIM",
                1500,
                800,
                2200,
                "PWM",
                f"RC channel {channel}: override value of the centre",
                integral=True,
            ),
            _p(
                f"RC{channel}_MAX",
                2000,
                800,
                2200,
                "PWM",
                f"RC channel {channel}: override value of full positive",
                integral=True,
            ),
        )
    ),
    _p(
        "RC_OVERRIDE_TIME",
        3.0,
        0.0,
        120.0,
        "s",
        "RC override silent this long: back to idle (0 refuses overrides)",
    ),
    # The RC mode switch: the MODE_CH channel's override value picks MODE1..MODE6 by
    # ArduPilot's six bands (MAVProxy's `switch N`).
    _p("MODE_CH", 8, 0, 8, "", "RC channel of the mode switch (0: none)", integral=True),
    *(
        _enum(f"MODE{n}", 0, f"Mode for switch position {n} ({band})", ROVER_MODE_VALUES)
        for n, band in enumerate(
            (
                "910 to 1230 and above 2049",
                "1231 to 1360",
                "1361 to 1490",
                "1491 to 1620",
                "1621 to 1749",
                "1750 to 2049",
            ),
            start=1,
        )
    ),
    # Failsafes, as ArduPilot Rover times and gates them.
    _p(
        "FS_TIMEOUT",
        1.5,
        1.0,
        100.0,
        "s",
        "A failsafe condition (the ground station lost) lasts this long before FS_ACTION",
    ),
    _enum(
        "FS_OPTIONS",
        0,
        "Failsafe options",
        {0: "None", FS_OPTION_ACTIVE_IN_HOLD: "Failsafe enabled in Hold mode"},
    ),
    # What the boat is; facts, read-only.
    _enum("FRAME_CLASS", FRAME_CLASS_BOAT, "Frame class (read-only)", {FRAME_CLASS_BOAT: "Boat"}),
    _p("COMPASS_DEV_ID", 1, 1, 1, "", "A magnetometer: the sensor source's (read-only)"),
    _p("COMPASS_DEV_ID2", 0, 0, 0, "", "No second magnetometer (read-only)"),
    _p("COMPASS_DEV_ID3", 0, 0, 0, "", "No third magnetometer (read-only)"),
    _enum(
        "COMPASS_USE", 1, "Heading from the compass (read-only: no other source)", {1: "Enabled"}
    ),
    # Calibrations: zero unless one was made (the config's hard iron seeds COMPASS_OFS_*).
    *(
        _p(
            name,
            0.0,
            -400.0,
            400.0,
            "mGauss",
            f"Compass hard-iron offset added to the {axis} field (calibration)",
        )
        for name, axis in zip(COMPASS_OFS_NAMES, "xyz", strict=True)
    ),
    *(
        _p(
            name,
            0.0,
            -3.5,
            3.5,
            "m/s/s",
            f"Accelerometer offset taken from the {axis} reading (calibration)",
        )
        for name, axis in zip(INS_ACCOFFS_NAMES, "xyz", strict=True)
    ),
    # The battery (ArduPilot's BATT_ names, meanings and units; our pack's defaults) and
    # what the ground station is shown.
    _p("BATT_CAPACITY", 5000, 0, 500_000, "mAh", "Battery capacity when full (0: unknown)",
       integral=True),
    _p("BATT_LOW_VOLT", 10.5, 0.0, 1000.0, "V",
       "Battery voltage below which, for BATT_LOW_TIMER, the low-battery failsafe acts "
       "(0 disables)"),
    _p("BATT_LOW_MAH", 1000, 0, 500_000, "mAh",
       "Charge left (BATT_CAPACITY minus consumed) below which the low-battery failsafe acts "
       "(0 disables)", integral=True),
    _enum("BATT_FS_LOW_ACT", BATT_FS_RTL, "Low-battery failsafe action", _BATT_ACTIONS),
    _p("BATT_CRT_VOLT", 10.0, 0.0, 1000.0, "V",
       "Battery voltage below which, for BATT_LOW_TIMER, the critical-battery failsafe acts "
       "(0 disables)"),
    _p("BATT_CRT_MAH", 250, 0, 500_000, "mAh",
       "Charge left below which the critical-battery failsafe acts (0 disables)", integral=True),
    _enum("BATT_FS_CRT_ACT", BATT_FS_HOLD, "Critical-battery failsafe action", _BATT_ACTIONS),
    _p("BATT_LOW_TIMER", 10, 0, 120, "s",
       "How long the voltage must stay below BATT_LOW_VOLT or BATT_CRT_VOLT (0 disables the "
       "voltage failsafes)", integral=True),
    _bitmask("GCS_PID_MASK", 0, "Loops reported in PID_TUNING",
             {0: "Steering", 1: "Throttle"}),
)


def compass_ofs_params(offset_gauss: Sequence[float]) -> dict[str, float]:
    """COMPASS_OFS_* (milligauss, added to the field, ArduPilot's sign) for a hard-iron
    offset as the estimator's config holds it (gauss, taken from the field)."""
    return {
        name: -value * MILLIGAUSS_PER_GAUSS
        for name, value in zip(COMPASS_OFS_NAMES, offset_gauss, strict=True)
    }


def compass_offset_gauss(values: Mapping[str, float]) -> tuple[float, float, float]:
    """The estimator's hard-iron offset (gauss, taken from the field) from COMPASS_OFS_*."""
    x, y, z = (-values[name] / MILLIGAUSS_PER_GAUSS for name in COMPASS_OFS_NAMES)
    return (x, y, z)


# Battery failsafe names of ArduPilot before 3.x (and of the issue that asked for the
# failsafe), renamed since as Rover 4.x and QGroundControl know them: a set by the old name
# is refused with the new one.
RENAMED = {
    "FS_BATT_VOLTAGE": "BATT_LOW_VOLT",
    "FS_BATT_MAH": "BATT_LOW_MAH",
    "FS_BATT_ACTION": "BATT_FS_LOW_ACT",
}


class Params:
    """The live values of a parameter table, with change observers.

    `overrides` come from the config file and replace the table's defaults;
    they are checked like any set, so a bad config fails at start.
    """

    def __init__(
        self, specs: Iterable[ParamSpec] = PARAMETERS, overrides: Mapping[str, float] | None = None
    ) -> None:
        self._specs = {spec.name: spec for spec in specs}
        self._names = list(self._specs)
        self._values = {spec.name: float(spec.default) for spec in self._specs.values()}
        self._observers: list[Callable[[str, float], None]] = []
        for name, value in (overrides or {}).items():
            reason = self.set(name, value)
            if reason is not None:
                raise ValueError(reason)

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def __contains__(self, name: object) -> bool:
        return name in self._values

    def __len__(self) -> int:
        return len(self._names)

    @property
    def names(self) -> list[str]:
        """Names in table order; the index of a name is its MAVLink param_index."""
        return list(self._names)

    def spec(self, name: str) -> ParamSpec:
        return self._specs[name]

    def index(self, name: str) -> int:
        return self._names.index(name)

    def set(self, name: str, value: float) -> str | None:
        """Store `value`, telling the observers; return the reason when it is refused."""
        spec = self._specs.get(name)
        if spec is None:
            renamed = RENAMED.get(name)
            if renamed is not None:
                return (
                    f"{name}: no such parameter (ArduPilot's older name: this boat's is {renamed})"
                )
            return f"{name}: no such parameter"
        reason = spec.check(float(value))
        if reason is not None:
            return reason
        value = float(value)
        if self._values[name] != value:
            self._values[name] = value
            for observer in self._observers:
                observer(name, value)
        return None

    def observe(self, callback: Callable[[str, float], None]) -> None:
        self._observers.append(callback)

    def unobserve(self, callback: Callable[[str, float], None]) -> None:
        """Stop telling `callback` (its owner is gone); unknown callbacks are a bug."""
        self._observers.remove(callback)


def markdown_table(specs: Iterable[ParamSpec] = PARAMETERS) -> str:
    rows = ["| name | default | range | unit | description |", "|---|---|---|---|---|"]
    for s in specs:
        rows.append(
            f"| `{s.name}` | {s.default:g} | {s.lo:g} .. {s.hi:g} | {s.unit} | {s.description} |"
        )
    return "\n".join(rows)


README_BEGIN = "<!-- parameters:begin (python -m autopilot.params --markdown) -->"
README_END = "<!-- parameters:end -->"


def check_assignments(assignments: Iterable[str]) -> str | None:
    """The first NAME=VALUE that cannot be set (`NAME=VALUE: reason`), or None."""
    params = Params()
    for text in assignments:
        name, sep, value = text.partition("=")
        name = name.strip().upper()
        if not sep or not name:
            return f"{text}: expected NAME=VALUE"
        try:
            number = float(value)
        except ValueError:
            return f"{text}: {value!r} is not a number"
        reason = params.set(name, number)
        if reason is not None:
            return f"{text}: {reason}"
    return None


class TableTargetError(Exception):
    """A file the table cannot be written into; the message is one line."""


def update_readme(path: str) -> None:
    """Replace the table between the file's markers with the generated one.

    Raises TableTargetError when the file cannot be read or written or has no markers.
    """
    from pathlib import Path

    target = Path(path)
    try:
        text = target.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise TableTargetError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise TableTargetError(f"{path}: cannot read: {getattr(exc, 'strerror', exc)}") from None
    if README_BEGIN not in text or README_END not in text:
        raise TableTargetError(f"{path}: no table markers ({README_BEGIN} ... {README_END})")
    begin, end = text.index(README_BEGIN) + len(README_BEGIN), text.index(README_END)
    try:
        target.write_text(f"{text[:begin]}\n{markdown_table()}\n{text[end:]}", encoding="utf-8")
    except OSError as exc:
        raise TableTargetError(f"{path}: cannot write: {exc.strerror}") from None


def main(argv: Sequence[str] | None = None) -> int:
    """`python -m autopilot.params --markdown`: the README's parameter table."""
    import argparse
    import sys

    parser = argparse.ArgumentParser(prog="python -m autopilot.params", description=main.__doc__)
    parser.add_argument("--markdown", action="store_true", help="print the table as Markdown")
    parser.add_argument(
        "--update-readme", metavar="FILE.md",
        help="rewrite the table between the markers of this file (README.md, docs/parameters.md)",
    )  # fmt: skip
    parser.add_argument(
        "--check", metavar="NAME=VALUE", nargs="+",
        help="check values as `python -m autopilot --param` would take them, without starting "
        "anything: exit 0 when all can be set, else 2 with the first reason",
    )  # fmt: skip
    args = parser.parse_args(argv)
    if args.check:
        reason = check_assignments(args.check)
        if reason is not None:
            print(f"{parser.prog}: error: {reason}", file=sys.stderr)
            return 2
        return 0
    if args.update_readme:
        try:
            update_readme(args.update_readme)
        except TableTargetError as exc:
            print(f"{parser.prog}: error: {exc}", file=sys.stderr)
            return 2
    else:
        print(markdown_table())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
