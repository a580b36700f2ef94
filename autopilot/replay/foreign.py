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
  timeout are widened to a few of the log's own intervals.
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
    config = dataclasses.replace(
        defaults,
        mag_declination_deg=declination,
        mag_offset_gauss=(0.0, 0.0, 0.0),
        gps_delay_s=delay,
        imu_max_gap_s=gap,
        imu_timeout_s=timeout,
    )
    return config, said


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
