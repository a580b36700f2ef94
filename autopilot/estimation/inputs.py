"""Sanity checks on raw samples before they may reach the filter.

Each check returns None for a usable sample, else a one-line reason. Timing
(monotonic, stale) is checked by the estimator, which knows the clocks.
"""

from __future__ import annotations

import math

from autopilot.estimation.config import EstimatorConfig
from drivers.samples import GpsFix, HeadingSample, ImuSample, MagSample

_GPS_FLOATS = (
    "lat_deg",
    "lon_deg",
    "alt_m",
    "vel_north_mps",
    "vel_east_mps",
    "vel_down_mps",
    "eph_m",
    "epv_m",
)


def _finite(values: tuple[float, ...]) -> bool:
    return all(math.isfinite(v) for v in values)


def check_imu(s: ImuSample, cfg: EstimatorConfig) -> str | None:
    # Fast path for the 100 Hz common case: NaN fails every comparison and inf fails the
    # limit, so a sample passing these is finite and in range; any other falls through to
    # the checks that name the reason.
    ax, ay, az = s.accel_mps2
    gx, gy, gz = s.gyro_radps
    a_max, g_max = cfg.imu_max_accel_mps2, cfg.imu_max_gyro_radps
    if (
        s.time_usec >= 0
        and -a_max <= ax <= a_max
        and -a_max <= ay <= a_max
        and -a_max <= az <= a_max
        and -g_max <= gx <= g_max
        and -g_max <= gy <= g_max
        and -g_max <= gz <= g_max
    ):
        return None
    if s.time_usec < 0:
        return f"IMU rejected: negative time {s.time_usec}"
    if not _finite(s.accel_mps2):
        return f"IMU rejected: non-finite accel {s.accel_mps2}"
    if not _finite(s.gyro_radps):
        return f"IMU rejected: non-finite gyro {s.gyro_radps}"
    if max(abs(v) for v in s.accel_mps2) > cfg.imu_max_accel_mps2:
        return f"IMU rejected: accel {s.accel_mps2} beyond {cfg.imu_max_accel_mps2:g} m/s^2"
    if max(abs(v) for v in s.gyro_radps) > cfg.imu_max_gyro_radps:
        return f"IMU rejected: gyro {s.gyro_radps} beyond {cfg.imu_max_gyro_radps:g} rad/s"
    return None


def check_gps(s: GpsFix, cfg: EstimatorConfig) -> str | None:
    if s.time_usec < 0:
        return f"GPS rejected: negative time {s.time_usec}"
    for name in _GPS_FLOATS:
        value = getattr(s, name)
        if not math.isfinite(value):
            return f"GPS rejected: non-finite {name} {value}"
    if s.fix_type < cfg.gps_min_fix_type:
        return f"GPS rejected: fix type {s.fix_type} < {cfg.gps_min_fix_type}"
    if s.satellites < cfg.gps_min_satellites:
        return f"GPS rejected: {s.satellites} satellites < {cfg.gps_min_satellites}"
    if not (-90.0 < s.lat_deg < 90.0 and -180.0 <= s.lon_deg <= 180.0):
        return f"GPS rejected: position {s.lat_deg}, {s.lon_deg} out of range"
    if s.eph_m > cfg.gps_max_eph_m:
        return f"GPS rejected: eph {s.eph_m:.1f} m > {cfg.gps_max_eph_m:g} m"
    return None


def check_mag(s: MagSample, cfg: EstimatorConfig) -> str | None:
    mx, my, mz = s.field_gauss
    limit = cfg.mag_max_field_gauss
    if s.time_usec >= 0 and mx * mx + my * my + mz * mz <= limit * limit:
        return None  # finite and in range (NaN and inf fail the comparison)
    if s.time_usec < 0:
        return f"MAG rejected: negative time {s.time_usec}"
    if not _finite(s.field_gauss):
        return f"MAG rejected: non-finite field {s.field_gauss}"
    strength = math.sqrt(sum(v * v for v in s.field_gauss))
    if strength > cfg.mag_max_field_gauss:
        return f"MAG rejected: field {strength:.2f} gauss > {cfg.mag_max_field_gauss:g}"
    return None


def check_heading(s: HeadingSample, cfg: EstimatorConfig) -> str | None:
    """A GPS compass's heading: finite, within a turn either way, accuracy >= 0 (inf: unknown)."""
    if s.time_usec < 0:
        return f"HEADING rejected: negative time {s.time_usec}"
    if not math.isfinite(s.heading_rad) or abs(s.heading_rad) > 2.0 * math.pi:
        return f"HEADING rejected: heading {s.heading_rad} rad is not an angle"
    if math.isnan(s.accuracy_rad) or s.accuracy_rad < 0.0:
        return f"HEADING rejected: accuracy {s.accuracy_rad} rad"
    if math.isfinite(s.accuracy_rad) and s.accuracy_rad > math.radians(cfg.heading_max_std_deg):
        return (
            f"HEADING rejected: accuracy {math.degrees(s.accuracy_rad):.1f} deg"
            f" > {cfg.heading_max_std_deg:g} deg"
        )
    return None
