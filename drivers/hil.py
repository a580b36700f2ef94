"""HIL messages to and from the samples of drivers/samples.py, SI at the boundary.

The simulator encodes its sensors (HIL_SENSOR, HIL_GPS, RPM, and its battery
monitor as BATTERY_STATUS, the message a flight controller sends of its own) and
its ground truth (HIL_STATE_QUATERNION); the autopilot answers with
HIL_ACTUATOR_CONTROLS.
Encoders pack straight from the sample fields in wire order (see MessageSpec),
so a frame costs one struct call and one CRC per message.

Decoders check what comes from outside: a non-finite or out-of-range value is
clamped or ignored and reported as an `Issue` whose `kind` is stable, so a
caller can log each kind once.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from drivers.mavlink.codec import Encoder, RawPacket
from drivers.mavlink.specs import spec
from drivers.samples import (
    ActuatorCommand,
    BatterySample,
    GpsFix,
    ImuSample,
    MagSample,
    RpmSample,
    TruthState,
)

HIL_SENSOR = spec("HIL_SENSOR")
HIL_GPS = spec("HIL_GPS")
RPM = spec("RPM")
HIL_STATE_QUATERNION = spec("HIL_STATE_QUATERNION")
HIL_ACTUATOR_CONTROLS = spec("HIL_ACTUATOR_CONTROLS")
BATTERY_STATUS = spec("BATTERY_STATUS")

# The simulator's own component id (MAV_COMP_ID_USER27): its packets and the autopilot's
# share the system id, and a log must tell them apart.
SIMULATOR_COMPID = 51

ACCEL_BITS = 0x007
GYRO_BITS = 0x038
MAG_BITS = 0x1C0
IMU_BITS = ACCEL_BITS | GYRO_BITS
LOCKSTEP_FLAG = 1  # HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
UNKNOWN_U16 = 0xFFFF
UNKNOWN_I16 = -1  # BATTERY_STATUS current_battery and current_consumed: not measured
UNKNOWN_TEMPERATURE = 0x7FFF  # BATTERY_STATUS temperature: INT16_MAX
MAV_BATTERY_FUNCTION_ALL = 1
MAV_BATTERY_TYPE_LIPO = 1
_ZERO_UNUSED = (0.0,) * 13


@dataclass(frozen=True, slots=True)
class Issue:
    kind: str  # stable key, e.g. "throttle_nan", "nozzle_range", "unused_channel"
    text: str  # one human line with the value


# ---------------------------------------------------------------- encoders


def encode_sensor(enc: Encoder, imu: ImuSample, mag: MagSample | None = None) -> bytes:
    """HIL_SENSOR with accel/gyro, and mag only when `mag` is given (same time as the IMU)."""
    a, g = imu.accel_mps2, imu.gyro_radps
    if mag is None:
        m, bits = (0.0, 0.0, 0.0), IMU_BITS
    else:
        m, bits = mag.field_gauss, IMU_BITS | MAG_BITS
    return enc.pack(
        HIL_SENSOR,
        (
            imu.time_usec,
            a[0],
            a[1],
            a[2],
            g[0],
            g[1],
            g[2],
            m[0],
            m[1],
            m[2],
            0.0,
            0.0,
            0.0,
            0.0,
            bits,
            0,
        ),
    )


def encode_gps(enc: Encoder, fix: GpsFix) -> bytes:
    vn, ve, vd = fix.vel_north_mps, fix.vel_east_mps, fix.vel_down_mps
    ground_speed = math.hypot(vn, ve)
    cog = (
        round(math.degrees(math.atan2(ve, vn)) * 100.0) % 36000
        if ground_speed > 0.0
        else UNKNOWN_U16
    )
    return enc.pack(
        HIL_GPS,
        (
            fix.time_usec,
            round(fix.lat_deg * 1e7),
            round(fix.lon_deg * 1e7),
            round(fix.alt_m * 1000.0),
            _u16(fix.eph_m * 100.0),
            _u16(fix.epv_m * 100.0),
            _u16(ground_speed * 100.0),
            _i16(vn * 100.0),
            _i16(ve * 100.0),
            _i16(vd * 100.0),
            cog,
            fix.fix_type,
            min(max(fix.satellites, 0), 255),
            0,
            0,  # yaw 0 = not available
        ),
    )


def encode_rpm(enc: Encoder, sample: RpmSample) -> bytes:
    """RPM carries no time; decoders date it by the HIL_SENSOR before it in the frame."""
    return enc.pack(RPM, (sample.rpm, 0.0))


def encode_battery(enc: Encoder, sample: BatterySample) -> bytes:
    """BATTERY_STATUS of the pack: its voltage in cell 0 and the others unknown, as MAVLink
    asks when the cells are not measured one by one. It carries no time; decoders date
    it by the HIL_SENSOR before it, as RPM."""
    consumed, current = sample.consumed_mah, sample.current_a
    return enc.pack(
        BATTERY_STATUS,
        (
            _measured(round(consumed)) if math.isfinite(consumed) else UNKNOWN_I16,
            -1,  # energy_consumed: not measured
            UNKNOWN_TEMPERATURE,
            _u16(sample.voltage_v * 1000.0),
            *(UNKNOWN_U16,) * 9,
            _measured(_i16(current * 100.0)) if math.isfinite(current) else UNKNOWN_I16,
            0,  # id
            MAV_BATTERY_FUNCTION_ALL,
            MAV_BATTERY_TYPE_LIPO,
            -1,  # battery_remaining: the autopilot works it out from its BATT_CAPACITY
            0, 0, 0, 0, 0, 0, 0, 0,  # time_remaining, charge_state, voltages_ext, mode, faults
        ),
    )


def encode_truth(enc: Encoder, truth: TruthState) -> bytes:
    qw, qx, qy, qz = quaternion_from_euler(truth.roll_rad, truth.pitch_rad, truth.yaw_rad)
    return enc.pack(
        HIL_STATE_QUATERNION,
        (
            truth.time_usec, qw, qx, qy, qz,
            truth.roll_rate_radps, truth.pitch_rate_radps, truth.yaw_rate_radps,
            round(truth.lat_deg * 1e7), round(truth.lon_deg * 1e7), round(truth.alt_m * 1000.0),
            _i16(truth.vel_north_mps * 100.0), _i16(truth.vel_east_mps * 100.0),
            _i16(truth.vel_down_mps * 100.0),
            0, 0, 0, 0, 0,
        ),
    )  # fmt: skip


def encode_actuators(
    enc: Encoder, command: ActuatorCommand, *, mode: int = 0, flags: int = LOCKSTEP_FLAG
) -> bytes:
    return enc.pack(
        HIL_ACTUATOR_CONTROLS,
        (
            command.time_usec,
            flags,
            command.throttle,
            command.nozzle,
            command.bucket,
            *_ZERO_UNUSED,
            mode,
        ),
    )


# ---------------------------------------------------------------- decoders


@dataclass(slots=True)  # made every frame: a value, not frozen (drivers/samples.py)
class SensorDecode:
    time_usec: int  # of the message, valid samples or not: lockstep answers it
    imu: ImuSample | None
    mag: MagSample | None
    issues: tuple[Issue, ...] = ()


def decode_sensor(raw: RawPacket) -> SensorDecode:
    v = HIL_SENSOR.payload.unpack(raw.payload)
    t, bits = v[0], v[14]
    issues: list[Issue] = []
    imu = mag = None
    if bits & IMU_BITS == IMU_BITS:
        accel, gyro = (v[1], v[2], v[3]), (v[4], v[5], v[6])
        if _finite(accel) and _finite(gyro):
            imu = ImuSample(t, accel, gyro)
        else:
            issues.append(_imu_nonfinite(v))
    elif bits & IMU_BITS:
        issues.append(_imu_partial(t, bits))
    if bits & MAG_BITS == MAG_BITS:
        field_gauss = (v[7], v[8], v[9])
        if _finite(field_gauss):
            mag = MagSample(t, field_gauss)
        else:
            issues.append(_mag_nonfinite(v))
    return SensorDecode(t, imu, mag, tuple(issues))


def _imu_nonfinite(v: tuple[Any, ...]) -> Issue:
    text = f"HIL_SENSOR at {v[0]} us: non-finite accel/gyro {v[1:4]} {v[4:7]}"
    return Issue("imu_nonfinite", text)


def _imu_partial(t: int, bits: int) -> Issue:
    text = f"HIL_SENSOR at {t} us: fields_updated 0x{bits:x} lacks accel or gyro bits"
    return Issue("imu_partial", text)


def _mag_nonfinite(v: tuple[Any, ...]) -> Issue:
    return Issue("mag_nonfinite", f"HIL_SENSOR at {v[0]} us: non-finite mag {v[7:10]}")


def decode_gps(raw: RawPacket) -> GpsFix:
    """Unknown eph/epv (UINT16_MAX) come out as infinite accuracy."""
    t, lat, lon, alt, eph, epv, _vel, vn, ve, vd, _cog, fix_type, sats, _id, _yaw = (
        HIL_GPS.payload.unpack(raw.payload)
    )
    return GpsFix(
        time_usec=t,
        lat_deg=lat * 1e-7,
        lon_deg=lon * 1e-7,
        alt_m=alt * 1e-3,
        vel_north_mps=vn * 0.01,
        vel_east_mps=ve * 0.01,
        vel_down_mps=vd * 0.01,
        eph_m=math.inf if eph == UNKNOWN_U16 else eph * 0.01,
        epv_m=math.inf if epv == UNKNOWN_U16 else epv * 0.01,
        fix_type=fix_type,
        satellites=sats,
    )


def decode_rpm(raw: RawPacket, time_usec: int) -> RpmSample | None:
    rpm = RPM.payload.unpack(raw.payload)[0]
    return RpmSample(time_usec, rpm) if math.isfinite(rpm) else None


def decode_battery(raw: RawPacket, time_usec: int) -> BatterySample | Issue:
    """The pack's voltage, current and consumed charge; unknown current or charge are NaN.

    A message without a voltage (cell 0 unknown) is no reading of the pack: an Issue.
    A pack of more than 65.5 V would put its voltage in `voltages_ext` as well; none of
    ours does, so cell 0 alone is read.
    """
    v = BATTERY_STATUS.payload.unpack(raw.payload)
    consumed, millivolts, centiamps = v[0], v[3], v[13]
    if millivolts == UNKNOWN_U16:
        return Issue("battery_voltage_unknown", "BATTERY_STATUS without a voltage ignored")
    return BatterySample(
        time_usec,
        millivolts * 1e-3,
        math.nan if centiamps == UNKNOWN_I16 else centiamps * 0.01,
        math.nan if consumed == UNKNOWN_I16 else float(consumed),
    )


def decode_truth(raw: RawPacket) -> TruthState:
    v = HIL_STATE_QUATERNION.payload.unpack(raw.payload)
    roll, pitch, yaw = euler_from_quaternion(v[1], v[2], v[3], v[4])
    return TruthState(
        time_usec=v[0],
        lat_deg=v[8] * 1e-7,
        lon_deg=v[9] * 1e-7,
        alt_m=v[10] * 1e-3,
        roll_rad=roll,
        pitch_rad=pitch,
        yaw_rad=yaw,
        roll_rate_radps=v[5],
        pitch_rate_radps=v[6],
        yaw_rate_radps=v[7],
        vel_north_mps=v[11] * 0.01,
        vel_east_mps=v[12] * 0.01,
        vel_down_mps=v[13] * 0.01,
    )


_NEUTRAL = ActuatorCommand(0, 0.0, 0.0, 0.0)
_LIMITS = (("throttle", 0.0, 1.0), ("nozzle", -1.0, 1.0), ("bucket", 0.0, 1.0))


@dataclass(slots=True)  # made every frame: a value, not frozen (drivers/samples.py)
class ActuatorDecode:
    command: ActuatorCommand
    mode: int
    flags: int
    issues: tuple[Issue, ...] = ()


def decode_actuators(raw: RawPacket, previous: ActuatorCommand | None = None) -> ActuatorDecode:
    """Channels 0-2 as throttle, nozzle, bucket; out of range is clamped, non-finite
    keeps the previous value (neutral if none), nonzero unused channels are reported."""
    v = HIL_ACTUATOR_CONTROLS.payload.unpack(raw.payload)
    t, flags, mode = v[0], v[1], v[18]
    fallback = previous or _NEUTRAL
    issues: list[Issue] = []
    out = []
    for (name, lo, hi), value in zip(_LIMITS, v[2:5], strict=True):
        if not math.isfinite(value):
            kept = getattr(fallback, name)
            issues.append(
                Issue(f"{name}_nonfinite", f"{name} {value} at {t} us ignored, kept {kept}")
            )
            value = kept
        elif not lo <= value <= hi:
            clamped = min(max(value, lo), hi)
            issues.append(
                Issue(f"{name}_range", f"{name} {value} at {t} us outside [{lo}, {hi}], clamped")
            )
            value = clamped
        out.append(value)
    unused = v[5:18]
    if any(unused):  # what a channel holds when it is not 0.0 (NaN too): said, once a kind
        used = [f"controls[{i}]={x}" for i, x in enumerate(unused, start=3) if x != 0.0]
        issues.append(
            Issue("unused_channel", f"unused channel(s) set at {t} us: {', '.join(used)}")
        )
    return ActuatorDecode(ActuatorCommand(t, out[0], out[1], out[2]), mode, flags, tuple(issues))


@dataclass
class HilFrame:
    """Everything the HIL messages of one datagram carry."""

    sensors: list[SensorDecode] = field(default_factory=list)  # every HIL_SENSOR, in order
    imu: list[ImuSample] = field(default_factory=list)
    mag: list[MagSample] = field(default_factory=list)
    gps: list[GpsFix] = field(default_factory=list)
    rpm: list[RpmSample] = field(default_factory=list)
    truth: list[TruthState] = field(default_factory=list)
    battery: list[BatterySample] = field(default_factory=list)
    issues: list[Issue] = field(default_factory=list)
    other: list[RawPacket] = field(default_factory=list)  # not a simulator-to-autopilot HIL message

    @property
    def last_sensor_usec(self) -> int | None:
        """The time of the datagram's last HIL_SENSOR, valid or not: what lockstep waits for."""
        return self.sensors[-1].time_usec if self.sensors else None


def decode_frame(packets: Iterable[RawPacket], *, truth: bool = True) -> HilFrame:
    """Sensor samples of a simulator datagram; RPM and BATTERY_STATUS are dated by the last
    HIL_SENSOR before them.

    With `truth=False` HIL_STATE_QUATERNION is skipped (not decoded, not in `other`): an
    autopilot must not see the ground truth, and decoding it costs a frame's microseconds.
    """
    frame = HilFrame()
    sensors, imus, mags, issues = frame.sensors, frame.imu, frame.mag, frame.issues
    last_time = 0
    # decode_sensor inlined: a frame holds several HIL_SENSOR and this runs once per frame.
    sensor_id, unpack_sensor = HIL_SENSOR.msgid, HIL_SENSOR.payload.unpack
    isfinite = math.isfinite
    for raw in packets:
        msgid = raw.spec.msgid
        if msgid == sensor_id:
            v = unpack_sensor(raw.payload)
            t, bits = v[0], v[14]
            imu = mag = None
            if bits & IMU_BITS == IMU_BITS:
                if (
                    isfinite(v[1]) and isfinite(v[2]) and isfinite(v[3])
                    and isfinite(v[4]) and isfinite(v[5]) and isfinite(v[6])
                ):  # fmt: skip
                    imu = ImuSample(t, (v[1], v[2], v[3]), (v[4], v[5], v[6]))
                    imus.append(imu)
                    sensor_issues: tuple[Issue, ...] = ()
                else:
                    sensor_issues = (_imu_nonfinite(v),)
            elif bits & IMU_BITS:
                sensor_issues = (_imu_partial(t, bits),)
            else:
                sensor_issues = ()
            if bits & MAG_BITS == MAG_BITS:
                if isfinite(v[7]) and isfinite(v[8]) and isfinite(v[9]):
                    mag = MagSample(t, (v[7], v[8], v[9]))
                    mags.append(mag)
                else:
                    sensor_issues += (_mag_nonfinite(v),)
            sensors.append(SensorDecode(t, imu, mag, sensor_issues))
            if sensor_issues:
                issues.extend(sensor_issues)
            last_time = t
        elif msgid == HIL_GPS.msgid:
            frame.gps.append(decode_gps(raw))
        elif msgid == RPM.msgid:
            rpm = decode_rpm(raw, last_time)
            if rpm is None:
                issues.append(Issue("rpm_nonfinite", "non-finite RPM ignored"))
            else:
                frame.rpm.append(rpm)
        elif msgid == HIL_STATE_QUATERNION.msgid:
            if truth:
                frame.truth.append(decode_truth(raw))
        elif msgid == BATTERY_STATUS.msgid:
            battery = decode_battery(raw, last_time)
            if isinstance(battery, Issue):
                issues.append(battery)
            else:
                frame.battery.append(battery)
        else:
            frame.other.append(raw)
    return frame


# ---------------------------------------------------------------- helpers


def quaternion_from_euler(
    roll: float, pitch: float, yaw: float
) -> tuple[float, float, float, float]:
    """(w, x, y, z) of the ZYX (yaw, pitch, roll) rotation from NED to body."""
    cr, sr = math.cos(roll * 0.5), math.sin(roll * 0.5)
    cp, sp = math.cos(pitch * 0.5), math.sin(pitch * 0.5)
    cy, sy = math.cos(yaw * 0.5), math.sin(yaw * 0.5)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def euler_from_quaternion(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in radians, yaw wrapped to (-pi, pi]."""
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, (math.pi if yaw == -math.pi else yaw)


def _finite(v: tuple[float, float, float]) -> bool:
    return math.isfinite(v[0]) and math.isfinite(v[1]) and math.isfinite(v[2])


def _u16(x: float) -> int:
    """A non-negative quantity in a uint16 field; UINT16_MAX is reserved for 'unknown'."""
    return min(max(round(x), 0), UNKNOWN_U16 - 1) if math.isfinite(x) else UNKNOWN_U16


def _measured(x: int) -> int:
    """A measured value that rounds to -1, which BATTERY_STATUS reserves for "unknown": 0."""
    return 0 if x == UNKNOWN_I16 else x


def _i16(x: float) -> int:
    return min(max(round(x), -32768), 32767)
