"""A flight controller's telemetry as the core's samples: every unit converted, every field checked.

Pure: a `RawPacket` in (from `drivers.mavlink.Parser`, live or from a log), an
`FcDecode` out, with the samples on the flight controller's own clock (time
since its boot, microseconds) and an `Issue` for every value refused. The live
source (`drivers.fc.source`) and replay's `--rerun` of a flight-controller log
both decode here; there is no second copy.

What each message carries, as ArduPilot sends it (GCS_Common.cpp `send_raw_imu`,
`send_scaled_imu`, `send_scaled_pressure_instance`; AP_GPS.cpp
`send_mavlink_gps_raw`) and as the MAVLink definitions say:

| message | time | accel | gyro | mag | other |
|---|---|---|---|---|---|
| RAW_IMU | `time_usec` since boot | mG | mrad/s | mgauss | IMU 0 |
| SCALED_IMU, SCALED_IMU2, SCALED_IMU3 | `time_boot_ms` | mG | mrad/s | mgauss | IMU 0, 1, 2 |
| HIGHRES_IMU (PX4) | `time_usec` | m/s^2 | rad/s | gauss | hPa, degC; `fields_updated` |
| GPS_RAW_INT, GPS2_RAW | `time_usec` | | | | 1e-7 deg, mm, cm/s, cdeg, HDOP x100, yaw cdeg |
| SCALED_PRESSURE(2, 3) | `time_boot_ms` | | | | hPa, cdegC |
| RPM, ESC_TELEMETRY_*, SYS_STATUS, BATTERY_STATUS | none | | | | rpm, cV, cA, mAh, mV |

(the untimed ones are dated by the caller, on the flight controller's clock)

ArduPilot's RAW_IMU is not raw ADC counts: it carries the first IMU scaled as
SCALED_IMU does (mG = accel * 1000 / 9.80665), and the first compass in
milligauss. Both ArduPilot and PX4 use the body frame FRD (x forward, y right,
z down), as `drivers.samples` does: the axes pass through unchanged, and at
rest the accelerometer reads (0, 0, -1 g).

Sentinels: UINT16_MAX is "unknown" for HDOP, VDOP, speed and course; 255 for the
satellite count; 0 for `h_acc`/`v_acc` ("not given") and for GPS yaw ("no yaw
configured"), 65535 for GPS yaw "configured but unavailable", 36000 for yaw
due north; an all-zero magnetometer is "no compass". Unknown accuracies come
out as 0.0 when nothing can be derived (the estimator then uses its
configured default), and a GPS yaw without `hdg_acc` as GPS_YAW_STD_DEG.

Stable issue kinds (`Issue.kind`, counted by the source): `<sensor>_range`,
`<sensor>_nonfinite`, `<sensor>_saturated`, `<sensor>_no_data`, `time_epoch`,
`time_zero`, `gps_no_fix`, `gps_no_velocity`, `gps_null_island`, `mag_absent`
(not an error: no compass), `battery_absent`, `rpm_unhealthy`.

Known firmware quirk: ArduPilot's HIGHRES_IMU sends the compass in milligauss
times 1000 where the definition says gauss; its field comes out thousands of
gauss and is refused as `mag_range` with a line that says so (use RAW_IMU).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from drivers.hil import Issue
from drivers.mavlink.codec import RawPacket
from drivers.mavlink.specs import MessageSpec, spec
from drivers.samples import (
    BatterySample,
    EscTelemetry,
    GpsFix,
    HeadingSample,
    ImuSample,
    MagSample,
    PressureSample,
    RpmSample,
)
from drivers.sources import Sample

GRAVITY_MPS2 = 9.80665  # ArduPilot's GRAVITY_MSS: what 1000 mG means
UINT16_UNKNOWN = 0xFFFF
SATELLITES_UNKNOWN = 255
INT16_LIMITS = (-32768, 32767)  # a reading at either end is a clipped sensor
# A time since boot past this is a UNIX time (31.7 years of uptime is not a boot).
EPOCH_USEC = 1_000_000_000_000_000
GPS_YAW_NONE = 0
GPS_YAW_UNAVAILABLE = 0xFFFF
# Position accuracy when a receiver gives only HDOP: HDOP times a typical
# user-equivalent range error of a single-frequency receiver.
GPS_UERE_M = 1.5
GPS_YAW_STD_DEG = 1.0  # a moving-baseline GPS's yaw when it does not give hdg_acc

# Physical bounds: what a boat's sensors can read, not what the fields can hold.
ACCEL_MAX_MPS2 = 16.0 * GRAVITY_MPS2  # a 16 g accelerometer's full scale
GYRO_MAX_RADPS = 35.0  # 2000 deg/s full scale
MAG_MAX_GAUSS = 8.0  # the full scale of common magnetometers (HMC5883, IST8310: 8 to 16)
PRESSURE_RANGE_HPA = (300.0, 1200.0)
TEMPERATURE_RANGE_C = (-60.0, 150.0)
ALT_RANGE_M = (-1000.0, 20000.0)
GPS_MAX_SPEED_MPS = 100.0
RPM_MAX = 100_000.0
BATTERY_MAX_V = 200.0
BATTERY_MAX_A = 1000.0


@dataclass(slots=True)
class FcDecode:
    """What one telemetry message gave: samples on the FC's clock, and what was refused."""

    message: str
    instance: int  # which IMU, GPS, barometer, battery or ESC group (0 first)
    samples: list[Sample] = field(default_factory=list)
    issues: list[Issue] = field(default_factory=list)


Decoder = Callable[[dict[str, Any], int | None, FcDecode], None]


def fields_of(raw: RawPacket) -> dict[str, Any]:
    """The message's fields by name (arrays as lists), from the zero-padded payload."""
    message_spec: MessageSpec = raw.spec
    names = message_spec.msg_class.fieldnames
    return dict(zip(names, message_spec.unpack_args(raw.payload), strict=True))


def decode(raw: RawPacket, untimed_usec: int | None = None) -> FcDecode | None:
    """Decode one telemetry message, or None when it is not one of DECODED.

    `untimed_usec` dates the messages that carry no time (RPM, ESC, battery), on
    the flight controller's clock; when it is None they give no samples.
    """
    entry = _DECODERS.get(raw.spec.msgid)
    if entry is None:
        return None
    name, instance, decoder = entry
    out = FcDecode(name, instance)
    decoder(fields_of(raw), untimed_usec, out)
    return out


# ------------------------------------------------------------------------------ time


def _time(out: FcDecode, usec: int) -> int | None:
    if usec == 0:
        _refuse(out, "time_zero", "time 0: the flight controller has no time for it")
        return None
    if usec >= EPOCH_USEC:
        _refuse(out, "time_epoch", f"time {usec} us is UNIX time; expected time since boot")
        return None
    return usec


# ------------------------------------------------------------------------------ IMUs


def _imu_scaled(f: dict[str, Any], time_usec: int | None, out: FcDecode) -> None:
    """RAW_IMU and SCALED_IMU(2, 3): int16 mG, mrad/s, mgauss."""
    if time_usec is None:
        return
    accel_mg = (f["xacc"], f["yacc"], f["zacc"])
    gyro_mrad = (f["xgyro"], f["ygyro"], f["zgyro"])
    mag_mgauss = (f["xmag"], f["ymag"], f["zmag"])
    raw_imu = (*accel_mg, *gyro_mrad)
    if accel_mg == (0, 0, 0):
        # A working accelerometer always reads gravity: all zero is a missing IMU.
        _refuse(out, "imu_no_data", f"{out.message}: accelerometer all zero (no IMU)")
    elif any(v in INT16_LIMITS for v in raw_imu):
        _refuse(out, "imu_saturated", f"{out.message}: reading at the field's limit {raw_imu}")
    else:
        g = GRAVITY_MPS2 / 1000.0
        accel = (accel_mg[0] * g, accel_mg[1] * g, accel_mg[2] * g)
        gyro = (gyro_mrad[0] / 1000.0, gyro_mrad[1] / 1000.0, gyro_mrad[2] / 1000.0)
        if _imu_in_range(out, accel, gyro):
            out.samples.append(ImuSample(time_usec, accel, gyro))
    if mag_mgauss == (0, 0, 0):
        out.issues.append(Issue("mag_absent", f"{out.message}: no compass {out.instance}"))
    elif any(v in INT16_LIMITS for v in mag_mgauss):
        _refuse(out, "mag_saturated", f"{out.message}: compass at the field's limit {mag_mgauss}")
    else:
        x, y, z = mag_mgauss
        _mag(out, time_usec, (x / 1000.0, y / 1000.0, z / 1000.0))


def _raw_imu(f: dict[str, Any], _untimed: int | None, out: FcDecode) -> None:
    out.instance = f["id"]
    _imu_scaled(f, _time(out, f["time_usec"]), out)


def _scaled_imu(f: dict[str, Any], _untimed: int | None, out: FcDecode) -> None:
    _imu_scaled(f, _time(out, f["time_boot_ms"] * 1000), out)


HIGHRES_ACCEL = 0x007
HIGHRES_GYRO = 0x038
HIGHRES_MAG = 0x1C0
HIGHRES_ABS_PRESSURE = 0x200
HIGHRES_TEMPERATURE = 0x1000


def _highres_imu(f: dict[str, Any], _untimed: int | None, out: FcDecode) -> None:
    """HIGHRES_IMU: floats in SI (accel m/s^2, gyro rad/s), mag in gauss, hPa, degC."""
    out.instance = f["id"]
    time_usec = _time(out, f["time_usec"])
    if time_usec is None:
        return
    bits = f["fields_updated"]
    if bits & (HIGHRES_ACCEL | HIGHRES_GYRO) == HIGHRES_ACCEL | HIGHRES_GYRO:
        accel = (f["xacc"], f["yacc"], f["zacc"])
        gyro = (f["xgyro"], f["ygyro"], f["zgyro"])
        if not _finite(*accel, *gyro):
            _refuse(out, "imu_nonfinite", f"HIGHRES_IMU: non-finite accel/gyro {accel} {gyro}")
        elif _imu_in_range(out, accel, gyro):
            out.samples.append(ImuSample(time_usec, accel, gyro))
    if bits & HIGHRES_MAG == HIGHRES_MAG:
        mag = (f["xmag"], f["ymag"], f["zmag"])
        if not _finite(*mag):
            _refuse(out, "mag_nonfinite", f"HIGHRES_IMU: non-finite magnetometer {mag}")
        else:
            _mag(out, time_usec, mag)
    wanted = HIGHRES_ABS_PRESSURE | HIGHRES_TEMPERATURE
    if bits & wanted == wanted:
        _pressure(out, time_usec, f["abs_pressure"], f["temperature"])


def _imu_in_range(
    out: FcDecode, accel: tuple[float, ...], gyro: tuple[float, ...]
) -> bool:
    if any(abs(a) > ACCEL_MAX_MPS2 for a in accel) or any(abs(g) > GYRO_MAX_RADPS for g in gyro):
        _refuse(
            out, "imu_range",
            f"{out.message}: accel {_fmt(accel)} m/s^2 or gyro {_fmt(gyro)} rad/s beyond "
            f"{ACCEL_MAX_MPS2:.0f} m/s^2 / {GYRO_MAX_RADPS:g} rad/s",
        )  # fmt: skip
        return False
    return True


def _mag(out: FcDecode, time_usec: int, field_gauss: tuple[float, float, float]) -> None:
    strength = math.sqrt(sum(v * v for v in field_gauss))
    if strength > MAG_MAX_GAUSS:
        hint = " (ArduPilot's HIGHRES_IMU is milligauss x 1000: use RAW_IMU)" if (
            out.message == "HIGHRES_IMU" and strength > 1000.0) else ""  # fmt: skip
        _refuse(out, "mag_range", f"{out.message}: field {strength:.3g} gauss > "
                                  f"{MAG_MAX_GAUSS:g}{hint}")  # fmt: skip
        return
    out.samples.append(MagSample(time_usec, field_gauss))


# ------------------------------------------------------------------------------ pressure


def _scaled_pressure(f: dict[str, Any], _untimed: int | None, out: FcDecode) -> None:
    time_usec = _time(out, f["time_boot_ms"] * 1000)
    if time_usec is not None:
        _pressure(out, time_usec, f["press_abs"], f["temperature"] / 100.0)


def _pressure(out: FcDecode, time_usec: int, hpa: float, temperature_c: float) -> None:
    if not _finite(hpa, temperature_c):
        _refuse(out, "pressure_nonfinite", f"{out.message}: non-finite {hpa} hPa {temperature_c} C")
        return
    if hpa == 0.0:
        _refuse(out, "pressure_no_data", f"{out.message}: pressure 0 (no barometer)")
        return
    lo, hi = PRESSURE_RANGE_HPA
    t_lo, t_hi = TEMPERATURE_RANGE_C
    if not (lo <= hpa <= hi and t_lo <= temperature_c <= t_hi):
        text = (f"{out.message}: {hpa:.1f} hPa, {temperature_c:.1f} C outside "
                f"{lo:g}..{hi:g} hPa, {t_lo:g}..{t_hi:g} C")  # fmt: skip
        _refuse(out, "pressure_range", text)
        return
    out.samples.append(PressureSample(time_usec, hpa * 100.0, temperature_c))


# ------------------------------------------------------------------------------ GPS


def _gps(f: dict[str, Any], _untimed: int | None, out: FcDecode) -> None:
    """GPS_RAW_INT and GPS2_RAW (the same fields, GPS2_RAW's in another order)."""
    time_usec = _time(out, f["time_usec"])
    if time_usec is None:
        return
    fix_type, lat_e7, lon_e7 = f["fix_type"], f["lat"], f["lon"]
    if fix_type < 2:
        out.issues.append(Issue("gps_no_fix", f"{out.message}: no fix (fix_type {fix_type})"))
        return
    if fix_type > 8:
        _refuse(out, "gps_range", f"{out.message}: fix_type {fix_type} is not a GPS_FIX_TYPE")
        return
    if lat_e7 == 0 and lon_e7 == 0:
        _refuse(out, "gps_null_island", f"{out.message}: a fix at 0, 0 (no position)")
        return
    lat, lon, alt_m = lat_e7 * 1e-7, lon_e7 * 1e-7, f["alt"] * 1e-3
    speed_cms, cog_cdeg = f["vel"], f["cog"]
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        _refuse(out, "gps_range", f"{out.message}: position {lat:.7f}, {lon:.7f} out of range")
        return
    if not ALT_RANGE_M[0] <= alt_m <= ALT_RANGE_M[1]:
        _refuse(out, "gps_range", f"{out.message}: altitude {alt_m:.1f} m out of range")
        return
    if speed_cms == UINT16_UNKNOWN or (cog_cdeg == UINT16_UNKNOWN and speed_cms > 0):
        _refuse(out, "gps_no_velocity", f"{out.message}: speed or course unknown")
        return
    speed = speed_cms * 0.01
    if speed > GPS_MAX_SPEED_MPS or (cog_cdeg != UINT16_UNKNOWN and cog_cdeg > 36000):
        _refuse(out, "gps_range", f"{out.message}: speed {speed:.2f} m/s, course {cog_cdeg} cdeg")
        return
    course = math.radians(cog_cdeg * 0.01) if cog_cdeg != UINT16_UNKNOWN else 0.0
    sats = f["satellites_visible"]
    out.samples.append(
        GpsFix(
            time_usec=time_usec,
            lat_deg=lat,
            lon_deg=lon,
            alt_m=alt_m,
            vel_north_mps=speed * math.cos(course),
            vel_east_mps=speed * math.sin(course),
            vel_down_mps=0.0,  # neither message carries a vertical speed
            eph_m=_accuracy_m(f["h_acc"], f["eph"]),
            epv_m=_accuracy_m(f["v_acc"], f["epv"]),
            fix_type=fix_type,
            satellites=0 if sats == SATELLITES_UNKNOWN else sats,
        )
    )
    yaw_cdeg = f["yaw"]
    if yaw_cdeg not in (GPS_YAW_NONE, GPS_YAW_UNAVAILABLE):
        if yaw_cdeg > 36000:
            _refuse(out, "heading_range", f"{out.message}: yaw {yaw_cdeg} cdeg out of range")
            return
        hdg_acc = f["hdg_acc"]  # degE5; 0 is "unknown"
        accuracy = math.radians(hdg_acc * 1e-5 if hdg_acc else GPS_YAW_STD_DEG)
        heading = math.radians((yaw_cdeg % 36000) * 0.01)
        out.samples.append(HeadingSample(time_usec, heading, accuracy))


def _accuracy_m(acc_mm: int, dop_x100: int) -> float:
    """The receiver's own 1-sigma accuracy, else DOP x UERE, else 0.0 (unknown)."""
    if acc_mm > 0:
        return acc_mm * 1e-3
    if dop_x100 != UINT16_UNKNOWN and dop_x100 > 0:
        return dop_x100 * 0.01 * GPS_UERE_M
    return 0.0


# ------------------------------------------------------------------------------ untimed


def _rpm(f: dict[str, Any], untimed_usec: int | None, out: FcDecode) -> None:
    if untimed_usec is None:
        return
    rpm = f["rpm1"]
    if not math.isfinite(rpm):
        _refuse(out, "rpm_nonfinite", f"RPM: non-finite {rpm}")
    elif rpm < 0.0:
        # ArduPilot sends -1 for a sensor that is not healthy.
        out.issues.append(Issue("rpm_unhealthy", f"RPM: {rpm} (the sensor is not healthy)"))
    elif rpm > RPM_MAX:
        _refuse(out, "rpm_range", f"RPM: {rpm:.0f} > {RPM_MAX:.0f}")
    else:
        out.samples.append(RpmSample(untimed_usec, rpm))


def _esc(first_index: int) -> Decoder:
    def decode_esc(f: dict[str, Any], untimed_usec: int | None, out: FcDecode) -> None:
        """ESC_TELEMETRY_x_TO_y: degC, cV, cA, rpm for four ESCs; all zero is no ESC."""
        if untimed_usec is None:
            return
        for i in range(4):
            volts, amps = f["voltage"][i] * 0.01, f["current"][i] * 0.01
            rpm, temperature = float(f["rpm"][i]), float(f["temperature"][i])
            if f["count"][i] == 0 and volts == 0.0 and rpm == 0.0 and amps == 0.0:
                continue
            out.samples.append(
                EscTelemetry(untimed_usec, first_index + i, rpm, volts, amps, temperature)
            )

    return decode_esc


def _sys_status(f: dict[str, Any], untimed_usec: int | None, out: FcDecode) -> None:
    """SYS_STATUS's battery: mV (UINT16_MAX unknown, 0 no monitor), cA (-1 unknown)."""
    if untimed_usec is None:
        return
    mv, ca = f["voltage_battery"], f["current_battery"]
    if mv in (0, UINT16_UNKNOWN):
        out.issues.append(Issue("battery_absent", "SYS_STATUS: no battery voltage"))
        return
    _battery(out, untimed_usec, mv * 1e-3, ca, -1)


def _battery_status(f: dict[str, Any], untimed_usec: int | None, out: FcDecode) -> None:
    """BATTERY_STATUS: the pack's voltage is the sum of its cells (UINT16_MAX: no cell);
    ArduPilot spreads a pack without cell voltages over the cells, 65534 mV each at most."""
    out.instance = f["id"]
    if untimed_usec is None:
        return
    cells = [*f["voltages"], *f["voltages_ext"]]
    volts = sum(mv for mv in cells if 0 < mv < UINT16_UNKNOWN) * 1e-3
    if volts == 0.0:
        out.issues.append(Issue("battery_absent", f"BATTERY_STATUS {out.instance}: no voltage"))
        return
    _battery(out, untimed_usec, volts, f["current_battery"], f["current_consumed"])


def _battery(out: FcDecode, time_usec: int, volts: float, ca: int, consumed: int) -> None:
    amps = math.nan if ca == -1 else ca * 0.01
    if volts > BATTERY_MAX_V or (ca != -1 and abs(amps) > BATTERY_MAX_A):
        _refuse(out, "battery_range", f"{out.message}: {volts:.2f} V, {amps:.2f} A out of range")
        return
    mah = math.nan if consumed == -1 else float(consumed)
    out.samples.append(BatterySample(time_usec, volts, amps, mah))


# ------------------------------------------------------------------------------ helpers


def _refuse(out: FcDecode, kind: str, text: str) -> None:
    out.issues.append(Issue(kind, text))


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def _fmt(values: tuple[float, ...]) -> str:
    return "(" + ", ".join(f"{v:.3g}" for v in values) + ")"


_DECODERS: dict[int, tuple[str, int, Decoder]] = {
    spec(name).msgid: (name, instance, decoder)
    for name, instance, decoder in (
        ("RAW_IMU", 0, _raw_imu),
        ("SCALED_IMU", 0, _scaled_imu),
        ("SCALED_IMU2", 1, _scaled_imu),
        ("SCALED_IMU3", 2, _scaled_imu),
        ("HIGHRES_IMU", 0, _highres_imu),
        ("GPS_RAW_INT", 0, _gps),
        ("GPS2_RAW", 1, _gps),
        ("SCALED_PRESSURE", 0, _scaled_pressure),
        ("SCALED_PRESSURE2", 1, _scaled_pressure),
        ("SCALED_PRESSURE3", 2, _scaled_pressure),
        ("RPM", 0, _rpm),
        ("ESC_TELEMETRY_1_TO_4", 0, _esc(0)),
        ("ESC_TELEMETRY_5_TO_8", 1, _esc(4)),
        ("SYS_STATUS", 0, _sys_status),
        ("BATTERY_STATUS", 0, _battery_status),
    )
}
DECODED: tuple[str, ...] = tuple(name for name, _i, _d in _DECODERS.values())

# Issue kinds that are conditions, not refusals: counted, said once, not "bad input".
CONDITIONS = frozenset({"mag_absent", "gps_no_fix", "battery_absent", "rpm_unhealthy"})
