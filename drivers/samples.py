"""The small values that cross the driver boundary.

Everything past `drivers/` sees these, never a pymavlink message, a CAN frame
or an NMEA sentence. Units are SI unless the field name says otherwise.
They are values: nothing changes one after it is made (a changed copy comes from
`dataclasses.replace`). They are not `frozen`, because a frozen dataclass sets
each field through `object.__setattr__`, about 100 ns a field: a quarter of the
simulator's frame went into building these. `slots` still refuses a stray field.
Frames: NED for the world, FRD (forward, right, down) for the body; angles in
radians; yaw measured from north, clockwise positive (seen from above).
`time_usec` is the time of the measurement on the source's clock (simulation
time in SITL, the flight controller's clock on a boat).
"""

from __future__ import annotations

from dataclasses import dataclass

Vector3 = tuple[float, float, float]


@dataclass(slots=True)
class ImuSample:
    time_usec: int
    accel_mps2: Vector3  # specific force in the body frame (at rest: (0, 0, -9.81))
    gyro_radps: Vector3  # body angular rate


@dataclass(slots=True)
class MagSample:
    time_usec: int
    field_gauss: Vector3  # magnetic field in the body frame


@dataclass(slots=True)
class GpsFix:
    time_usec: int
    lat_deg: float
    lon_deg: float
    alt_m: float  # above mean sea level
    vel_north_mps: float
    vel_east_mps: float
    vel_down_mps: float
    eph_m: float  # horizontal position accuracy (1 sigma)
    epv_m: float
    fix_type: int  # as GPS_FIX_TYPE: 0-1 no fix, 2 2D, 3 3D and better
    satellites: int


@dataclass(slots=True)
class RpmSample:
    time_usec: int
    rpm: float  # jet shaft speed, revolutions per minute


@dataclass(slots=True)
class HeadingSample:
    """A heading measured directly: a GPS compass (NMEA HDT/THS) or a dual-antenna GPS."""

    time_usec: int
    heading_rad: float  # true heading of the bow, from north, clockwise
    accuracy_rad: float  # 1 sigma; math.inf when the source does not say


@dataclass(slots=True)
class PressureSample:
    time_usec: int
    pressure_pa: float  # absolute
    temperature_c: float


@dataclass(slots=True)
class BatterySample:
    time_usec: int
    voltage_v: float
    current_a: float  # positive while discharging
    consumed_mah: float  # since the battery was connected; math.nan when unknown


@dataclass(slots=True)
class EscTelemetry:
    """One ESC's report (DroneCAN esc.Status, MAVLink ESC_TELEMETRY_*)."""

    time_usec: int
    index: int  # the ESC's slot in the command
    rpm: float
    voltage_v: float
    current_a: float
    temperature_c: float  # math.nan when the ESC does not say


@dataclass(slots=True)
class ActuatorCommand:
    """What the autopilot asks of the jets; one meaning for every backend.

    throttle: motor command for both jets, 0..1.
    nozzle: nozzle angle as a fraction of its maximum, -1..1; positive turns the
        bow to starboard (positive yaw rate) when the bucket is up.
    bucket: reversing bucket, 0 = up (thrust forwards) .. 1 = fully down.
    """

    time_usec: int
    throttle: float
    nozzle: float
    bucket: float


@dataclass(slots=True)
class TruthState:
    """The simulator's ground truth, as HIL_STATE_QUATERNION carries it."""

    time_usec: int
    lat_deg: float
    lon_deg: float
    alt_m: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    roll_rate_radps: float
    pitch_rate_radps: float
    yaw_rate_radps: float
    vel_north_mps: float
    vel_east_mps: float
    vel_down_mps: float
