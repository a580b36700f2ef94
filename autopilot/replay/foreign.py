"""Our estimator configured for another vehicle, from what its log says about it.

Our estimator's defaults are our boat's (configs/autopilot.toml: the simulator's
declination and hard iron, a 100 Hz IMU). A flight controller's log carries
what is needed to do better, and what it does not carry is assumed and said:

- magnetic declination: the log's COMPASS_DEC (ArduPilot, radians) when it has
  one, else the World Magnetic Model (pygeomag) at the first fix and the log's
  date, which is what ArduPilot's own table is built from;
- hard iron: none. ArduPilot's RAW_IMU and SCALED_IMU carry the compass already
  corrected by its calibration (COMPASS_OFS*, `Compass::get_field`), so there is
  nothing left to remove;
- GPS latency: GPS_DELAY_MS when the log sets it, else ArduPilot's figure for a
  u-blox M8 or newer (0.12 s, AP_GPS_UBLOX's `get_lag`) on a real vehicle, and
  SITL's simulated GPS delay (SIM_GPS1_LAG_MS, 100 ms by default) under its
  simulator (a log with SIMSTATE). A flight controller stamps a fix with the
  time it received it (GPS_RAW_INT `time_usec`), so this is how much older the
  position is than its stamp;
- the IMU's rate: a log streams it at a few hertz (SRn_RAW_SENS), not the 100 Hz
  of our boat's, so the gap that resets the prediction and the IMU's health
  timeout are widened to a few of the log's own intervals;
- the noises, from the log's own sensors: an IMU logged at a few hertz gives
  snapshots of the vehicle's vibration, each integrated over a whole interval,
  so the accelerometer's noise density is the spread of its own horizontal
  samples in motion times the root of the interval; the GPS velocity's noise is
  the receiver's own speed accuracy (GPS_RAW_INT `vel_acc`, RMS over the log's
  3D fixes; the decoder does not carry it per fix); the compass's heading noise
  is its RMS difference from the GPS course while the vehicle runs straight
  above 2 m/s (a car's course is its heading; a boat's crab angle counts against
  the compass here, so this errs on the side of trusting it less). Each only
  ever raises our boat's figure, never lowers it.
"""

from __future__ import annotations

import dataclasses
import datetime
import math

import numpy as np

from autopilot.estimation.config import EstimatorConfig
from autopilot.gcs.wire import char_field
from autopilot.replay.load import LoadedLog
from drivers.fc.decode import fields_of
from drivers.mavlink import SPECS_BY_NAME

UBLOX_LAG_S = 0.12  # AP_GPS_UBLOX::get_lag for the M8 and later
SITL_GPS_LAG_S = 0.10  # SIM_GPS1_LAG_MS's default
GAP_INTERVALS = 2.5  # an IMU gap longer than this many of its usual intervals resets
HEALTH_INTERVALS = 4.0
WMM_YEARS = (2010, 2030)  # what pygeomag's coefficient files cover


def log_params(log: LoadedLog, sysid: int) -> dict[str, float]:
    """Every finite PARAM_VALUE of system `sysid`, from any of its components (MAVProxy
    logs a parameter download as its vehicle's component 190), the last value of each."""
    out: dict[str, float] = {}
    for _k, msg in log.index.of("PARAM_VALUE"):
        if msg.get_srcSystem() != sysid or not math.isfinite(msg.param_value):
            continue
        name = char_field(msg.param_id)
        if name:
            out[name] = float(msg.param_value)
    return out


def foreign_estimator(log: LoadedLog, feed: object) -> tuple[EstimatorConfig, list[str]]:
    """The estimator's config for the log's vehicle, and one line per thing assumed."""
    fc_source = getattr(feed, "fc_source", None)
    imu_message = getattr(feed, "imu_message", "")
    sysid = fc_source[0] if fc_source else 1
    params = log_params(log, sysid)
    said: list[str] = []
    defaults = EstimatorConfig()
    declination = _declination_deg(log, params, said)
    simulated = "SIMSTATE" in log.index.counts_by_type()
    delay_ms = params.get("GPS_DELAY_MS", 0.0)
    if 0.0 < delay_ms <= 1000.0:
        delay = delay_ms / 1000.0
        said.append(f"GPS latency {delay:.3f} s: the log's GPS_DELAY_MS")
    elif simulated:
        delay = SITL_GPS_LAG_S
        said.append(f"GPS latency {delay:.2f} s: SITL's simulated GPS (SIM_GPS1_LAG_MS default)")
    else:
        delay = UBLOX_LAG_S
        said.append(f"GPS latency {delay:.2f} s assumed: a u-blox M8 or newer, as ArduPilot")
    said.append("compass hard iron: none left (the log's compass is already calibrated)")
    interval = _median_interval_s(log, imu_message, fc_source)
    gap = max(defaults.imu_max_gap_s, GAP_INTERVALS * interval)
    timeout = max(defaults.imu_timeout_s, HEALTH_INTERVALS * interval)
    said.append(
        f"IMU {imu_message} every {interval * 1e3:.0f} ms: a gap over {gap:.2f} s resets the "
        f"prediction, {timeout:.2f} s without one is unhealthy"
    )
    noises = _noises(log, imu_message, fc_source, interval, declination, defaults, said)
    config = dataclasses.replace(
        defaults,
        mag_declination_deg=declination,
        mag_offset_gauss=(0.0, 0.0, 0.0),
        gps_delay_s=delay,
        imu_max_gap_s=gap,
        imu_timeout_s=timeout,
        accel_noise_mps2_rthz=noises.get("accel_noise_mps2_rthz", defaults.accel_noise_mps2_rthz),
        gps_vel_std_mps=noises.get("gps_vel_std_mps", defaults.gps_vel_std_mps),
        mag_heading_std_deg=noises.get("mag_heading_std_deg", defaults.mag_heading_std_deg),
    )
    return config, said


MOVING_MPS = 2.0
STRAIGHT_DEG_S = 5.0


def _noises(
    log: LoadedLog,
    imu_message: str,
    source: tuple[int, int] | None,
    interval_s: float,
    declination_deg: float,
    defaults: EstimatorConfig,
    said: list[str],
) -> dict[str, float]:
    """The accelerometer's, the GPS velocity's and the compass's noise, from the log."""
    imu, gps = _samples(log, imu_message, source), _samples(log, "GPS_RAW_INT", source)
    out: dict[str, float] = {}
    if len(gps) < 10 or len(imu) < 10 or interval_s <= 0:
        said.append("noises: our boat's (too few IMU and GPS samples to measure them)")
        return out
    t_gps = np.array([g["t_usec"] for g in gps]) / 1e6
    speed = np.array([g["vel"] for g in gps]) / 100.0
    t_imu = np.array([i["t_usec"] for i in imu]) / 1e6
    moving = np.interp(t_imu, t_gps, speed) > 0.5
    accel = np.array([(i["xacc"], i["yacc"]) for i in imu], dtype=np.float64) * G_PER_MILLI
    if moving.sum() > 10:
        spread = float(np.sqrt(np.sum(np.var(accel[moving], axis=0))))
        density = spread * math.sqrt(interval_s)
        if density > defaults.accel_noise_mps2_rthz:
            out["accel_noise_mps2_rthz"] = density
            said.append(
                f"accelerometer noise {density:.2f} m/s^2/rtHz: its samples' spread in motion "
                f"({spread:.2f} m/s^2) over the {interval_s * 1e3:.0f} ms it is logged at"
            )
    vel_acc = np.array([g["vel_acc"] for g in gps if g["vel_acc"] > 0]) / 1000.0
    if len(vel_acc) > 10:
        rms = float(np.sqrt(np.mean(vel_acc**2)))
        if rms > defaults.gps_vel_std_mps:
            out["gps_vel_std_mps"] = rms
            said.append(f"GPS velocity noise {rms:.2f} m/s: the receiver's vel_acc, RMS")
    mag_std = _compass_vs_course_deg(imu, gps, t_imu, t_gps, speed, declination_deg)
    if mag_std is not None and mag_std > defaults.mag_heading_std_deg:
        # At most the uncertainty the estimator gives a heading reset to the compass: a
        # compass worse than that is still the only absolute heading it has.
        out["mag_heading_std_deg"] = min(mag_std, defaults.mag_reset_yaw_std_deg)
        said.append(
            f"compass heading noise {out['mag_heading_std_deg']:.0f} deg: its RMS difference "
            f"from the GPS course running straight above {MOVING_MPS:g} m/s"
        )
    return out


G_PER_MILLI = 9.80665 / 1000.0  # ArduPilot's mG


def _samples(log: LoadedLog, name: str, source: tuple[int, int] | None) -> list[dict[str, float]]:
    """The fields of `name` from `source` (3D fixes only for GPS), with `t_usec`."""
    spec = SPECS_BY_NAME.get(name)
    if spec is None:
        return []
    out = []
    index = log.index
    wanted = index.msgids == spec.msgid
    if source is not None:
        wanted &= index.sources == (source[0] << 8 | source[1])
    keep = set(np.flatnonzero(wanted).tolist())
    for k, (_stamp, raw) in enumerate(index.reader):
        if k >= len(index):
            break
        if k not in keep:
            continue
        f = fields_of(raw)
        if name.startswith("GPS") and f["fix_type"] < 3:
            continue
        f["t_usec"] = f["time_usec"] if "time_usec" in f else f["time_boot_ms"] * 1000
        out.append(f)
    return out


def _compass_vs_course_deg(
    imu: list[dict[str, float]],
    gps: list[dict[str, float]],
    t_imu: np.ndarray,
    t_gps: np.ndarray,
    speed: np.ndarray,
    declination_deg: float,
) -> float | None:
    """The compass heading's RMS difference from the GPS course where the course is steady
    and the speed high (the heading the compass gives levelled on the accelerometer)."""
    course = np.unwrap(np.radians([g["cog"] / 100.0 for g in gps]))
    dt = np.diff(t_gps)
    step = np.divide(np.diff(course), dt, out=np.full(len(dt), np.inf), where=dt > 0)
    rate = np.degrees(np.abs(np.concatenate(([np.inf], step))))  # from the previous fix
    fast = (speed > MOVING_MPS) & (rate < STRAIGHT_DEG_S)
    if fast.sum() < 20:
        return None
    mag = np.array([(i["xmag"], i["ymag"], i["zmag"]) for i in imu], dtype=np.float64)
    acc = np.array([(i["xacc"], i["yacc"], i["zacc"]) for i in imu], dtype=np.float64)
    roll = np.arctan2(-acc[:, 1], -acc[:, 2])
    pitch = np.arctan2(acc[:, 0], np.hypot(acc[:, 1], acc[:, 2]))
    cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
    xh = mag[:, 0] * cp + mag[:, 1] * sr * sp + mag[:, 2] * cr * sp
    yh = mag[:, 1] * cr - mag[:, 2] * sr
    heading = np.unwrap(np.arctan2(-yh, xh)) + math.radians(declination_deg)
    at = t_gps[fast]
    inside = (at >= t_imu[0]) & (at <= t_imu[-1])
    diff = np.interp(at[inside], t_imu, heading) - course[fast][inside]
    diff = (diff + math.pi) % (2 * math.pi) - math.pi
    return float(np.degrees(np.sqrt(np.mean(diff**2)))) if len(diff) else None


def _declination_deg(log: LoadedLog, params: dict[str, float], said: list[str]) -> float:
    dec = params.get("COMPASS_DEC")
    if dec is not None and abs(dec) <= math.pi:
        said.append(f"magnetic declination {math.degrees(dec):.2f} deg: the log's COMPASS_DEC")
        return math.degrees(dec)
    fix = _first_fix(log)
    if fix is None:
        said.append("magnetic declination 0 deg assumed: no fix and no COMPASS_DEC in the log")
        return 0.0
    lat, lon, alt_km, when = fix
    year = min(max(when.year + (when.timetuple().tm_yday - 1) / 365.25, WMM_YEARS[0]), 2029.99)
    from pygeomag import GeoMag  # its coefficients load on first use only

    declination = float(GeoMag(base_year=int(year)).calculate(lat, lon, alt_km, year).d)
    said.append(
        f"magnetic declination {declination:.2f} deg: the World Magnetic Model at "
        f"{lat:.4f}, {lon:.4f} on {when:%Y-%m-%d} (the log has no COMPASS_DEC)"
    )
    return declination


def _first_fix(log: LoadedLog) -> tuple[float, float, float, datetime.datetime] | None:
    """The first 3D fix's place and the date of its record."""
    index = log.index
    gps = SPECS_BY_NAME["GPS_RAW_INT"]
    for k, (stamp, raw) in enumerate(index.reader):
        if k >= len(index):
            return None
        if raw.spec.msgid != gps.msgid:
            continue
        v = fields_of(raw)
        if v["fix_type"] >= 3 and (v["lat"] or v["lon"]):
            when = datetime.datetime.fromtimestamp(stamp / 1e6, tz=datetime.UTC)
            return v["lat"] * 1e-7, v["lon"] * 1e-7, v["alt"] * 1e-6, when
    return None


def _median_interval_s(log: LoadedLog, message: str, source: tuple[int, int] | None) -> float:
    index = log.index
    spec = SPECS_BY_NAME.get(message)
    if spec is None:
        return 0.0
    mine = index.msgids == spec.msgid
    if source is not None:
        mine &= index.sources == (source[0] << 8 | source[1])
    usec = index.boot_usec[mine]
    if not len(usec) or (usec < 0).all():
        usec = index.boot_ms[mine] * 1000
    steps = np.diff(usec[usec >= 0]) / 1e6
    steps = steps[(steps > 0) & (steps < 10.0)]
    return float(np.median(steps)) if len(steps) else 0.0
