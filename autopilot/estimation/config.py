"""The estimator's tunables, loaded from TOML through `drivers.tomlconfig`.

Defaults suit the sensors the boat carries (and the simulator models): GPS at
5 Hz with about 1.5 m of noise and a wandering bias, a MEMS IMU at 100 Hz with
noise and bias, a magnetometer at 50 Hz with a few degrees of heading noise.
Process noises are deliberately larger than the datasheet figures: they also
have to cover vibration from the jets, tilt errors and the boat's motion in
waves, which the model leaves out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from drivers.tomlconfig import ConfigError, bounded


@dataclass(frozen=True, slots=True)
class EstimatorConfig:
    # Process noise (continuous white-noise densities).
    accel_noise_mps2_rthz: float = bounded(
        0.05, lo=0.0, lo_open=True, unit="m/s^2/sqrt(Hz)", doc="velocity random walk"
    )
    gyro_noise_radps_rthz: float = bounded(
        0.002, lo=0.0, lo_open=True, unit="rad/s/sqrt(Hz)", doc="heading random walk"
    )
    gyro_bias_rw_radps_rthz: float = bounded(
        5e-5, lo=0.0, lo_open=True, unit="rad/s/sqrt(s)", doc="gyro z bias random walk"
    )
    accel_bias_rw_mps2_rthz: float = bounded(
        5e-4, lo=0.0, lo_open=True, unit="m/s^2/sqrt(s)", doc="accel x/y bias random walk"
    )
    # Initial uncertainty of the states not set from a first measurement.
    init_gyro_bias_std_radps: float = bounded(0.02, lo=0.0, lo_open=True, unit="rad/s")
    init_accel_bias_std_mps2: float = bounded(0.1, lo=0.0, lo_open=True, unit="m/s^2")
    # GPS measurement model.
    gps_pos_std_min_m: float = bounded(
        0.5, lo=0.0, lo_open=True, unit="m", doc="floor under the fix's eph_m"
    )
    gps_pos_std_default_m: float = bounded(
        2.5, lo=0.0, lo_open=True, unit="m", doc="used when a fix reports eph_m <= 0"
    )
    gps_max_eph_m: float = bounded(
        30.0, lo=0.0, lo_open=True, unit="m", doc="fixes less accurate than this are refused"
    )
    gps_delay_s: float = bounded(
        0.1, lo=0.0, hi=1.0, unit="s", doc="how long before its time_usec a fix was measured"
    )
    gps_vel_std_mps: float = bounded(0.2, lo=0.0, lo_open=True, unit="m/s")
    gps_min_fix_type: int = bounded(3, lo=2, hi=8, doc="GPS_FIX_TYPE: 2 accepts 2D fixes")
    gps_min_satellites: int = bounded(4, lo=0, hi=64)
    gps_gate_chi2: float = bounded(
        11.8, lo=0.0, lo_open=True, doc="position NIS gate, 2 dof (11.8 is 3 sigma)"
    )
    gps_vel_gate_chi2: float = bounded(11.8, lo=0.0, lo_open=True, doc="velocity NIS gate, 2 dof")
    gps_reset_after: int = bounded(
        10, lo=1, hi=1000, doc="consecutive rejections that make the filter jump to GPS"
    )
    gps_reset_pos_std_m: float = bounded(10.0, lo=0.0, lo_open=True, unit="m")
    gps_reset_vel_std_mps: float = bounded(1.0, lo=0.0, lo_open=True, unit="m/s")
    # Magnetometer measurement model.
    mag_heading_std_deg: float = bounded(4.0, lo=0.0, lo_open=True, unit="deg")
    mag_declination_deg: float = bounded(0.0, lo=-180.0, hi=180.0, unit="deg", doc="east +")
    mag_offset_gauss: tuple[float, float, float] = (0.0, 0.0, 0.0)  # hard iron, body FRD
    mag_min_horizontal_gauss: float = bounded(
        0.05, lo=0.0, unit="gauss", doc="weaker horizontal fields give no usable heading"
    )
    mag_max_field_gauss: float = bounded(2.0, lo=0.0, lo_open=True, unit="gauss")
    mag_gate_chi2: float = bounded(9.0, lo=0.0, lo_open=True, doc="heading NIS gate, 1 dof")
    mag_reset_after: int = bounded(50, lo=1, hi=10000)
    mag_reset_yaw_std_deg: float = bounded(30.0, lo=0.0, lo_open=True, unit="deg")
    # A heading measured directly (GPS compass, dual-antenna GPS: HeadingSample).
    heading_std_default_deg: float = bounded(
        2.0, lo=0.0, lo_open=True, unit="deg", doc="used when a sample gives no accuracy"
    )
    heading_std_min_deg: float = bounded(
        0.3, lo=0.0, lo_open=True, unit="deg", doc="floor under a sample's own accuracy"
    )
    heading_max_std_deg: float = bounded(
        20.0, lo=0.0, lo_open=True, unit="deg", doc="samples less accurate are refused"
    )
    heading_gate_chi2: float = bounded(9.0, lo=0.0, lo_open=True, doc="heading NIS gate, 1 dof")
    heading_reset_after: int = bounded(25, lo=1, hi=10000)
    # Tilt (roll/pitch) from the accelerometer: a complementary filter on the gyro.
    tilt_time_constant_s: float = bounded(2.0, lo=0.0, lo_open=True, unit="s")
    gps_accel_time_constant_s: float = bounded(
        0.5, lo=0.0, lo_open=True, unit="s", doc="low-pass on the GPS acceleration fed to tilt"
    )
    # Timing and sanity limits on inputs.
    imu_max_gap_s: float = bounded(0.1, lo=0.0, lo_open=True, unit="s")
    imu_max_accel_mps2: float = bounded(160.0, lo=0.0, lo_open=True, unit="m/s^2")
    imu_max_gyro_radps: float = bounded(35.0, lo=0.0, lo_open=True, unit="rad/s")
    sensor_max_skew_s: float = bounded(
        0.5, lo=0.0, lo_open=True, unit="s", doc="GPS/mag this far from the IMU's time are refused"
    )
    # Health.
    position_std_max_m: float = bounded(5.0, lo=0.0, lo_open=True, unit="m")
    gps_timeout_s: float = bounded(
        3.0, lo=0.0, lo_open=True, unit="s", doc="GPS older than this is reported unhealthy"
    )
    dead_reckoning_max_s: float = bounded(
        30.0,
        lo=0.0,
        lo_open=True,
        unit="s",
        doc="without a GPS fix the position stays usable this long, at most (and only while "
        "position_std_max_m holds): a short outage must not stop a mission",
    )
    yaw_std_max_deg: float = bounded(10.0, lo=0.0, lo_open=True, unit="deg")
    mag_timeout_s: float = bounded(1.0, lo=0.0, lo_open=True, unit="s")
    imu_timeout_s: float = bounded(0.2, lo=0.0, lo_open=True, unit="s")

    def __post_init__(self) -> None:
        if len(self.mag_offset_gauss) != 3:
            raise ConfigError(
                f"mag_offset_gauss: must have 3 values (x, y, z), got {len(self.mag_offset_gauss)}"
            )
        if not all(math.isfinite(v) for v in self.mag_offset_gauss):
            raise ConfigError(f"mag_offset_gauss: must be finite, got {self.mag_offset_gauss}")
