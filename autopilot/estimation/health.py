"""The estimator's health summary, shaped for SYS_STATUS and EKF_STATUS_REPORT.

The caller maps `imu_healthy`, `gps_healthy` and `mag_healthy` onto the
SYS_STATUS sensor health bits (gyro and accel share the IMU), and sends
`flags` and the three test ratios as EKF_STATUS_REPORT. The ratios are what
ArduPilot reports in those fields: the last innovation's NIS divided by its
gate, so 1.0 is at the gate and above 1 was rejected; ground stations colour
them at 0.5 and 0.8.
"""

from __future__ import annotations

from typing import NamedTuple

# MAVLink EKF_STATUS_FLAGS (common.xml); kept here so the core need not import pymavlink.
EKF_ATTITUDE = 1
EKF_VELOCITY_HORIZ = 2
EKF_VELOCITY_VERT = 4
EKF_POS_HORIZ_REL = 8
EKF_POS_HORIZ_ABS = 16
EKF_POS_VERT_ABS = 32
EKF_PRED_POS_HORIZ_REL = 256
EKF_PRED_POS_HORIZ_ABS = 512
EKF_UNINITIALIZED = 1024
EKF_GPS_GLITCHING = 32768


class EstimatorHealth(NamedTuple):
    """One immutable health snapshot.

    A NamedTuple rather than a frozen dataclass: it is built once per control
    frame, and with 20 fields the dataclass's per-field frozen setattr made it
    2.5x dearer (3.0 us against 1.1 us).
    """

    time_usec: int
    heading_initialised: bool
    position_initialised: bool
    heading_healthy: bool  # initialised, yaw_std small enough and the magnetometer fresh
    velocity_healthy: bool
    position_healthy: bool  # initialised, position_std small enough and GPS fused recently
    imu_healthy: bool  # an accepted IMU sample within the IMU timeout
    gps_healthy: bool  # a usable fix within the GPS timeout
    mag_healthy: bool  # a usable magnetometer sample within the magnetometer timeout
    position_std_m: float
    velocity_std_mps: float
    yaw_std_rad: float
    imu_age_s: float  # inf when never seen
    gps_age_s: float
    mag_age_s: float
    velocity_variance: float  # EKF_STATUS_REPORT test ratios, see the module docstring
    pos_horiz_variance: float
    compass_variance: float
    flags: int  # EKF_STATUS_FLAGS bits
    last_reason: str | None  # the latest rejection or reset, for a log line or STATUSTEXT
