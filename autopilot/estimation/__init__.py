"""State estimation: GPS, IMU and magnetometer fused by an EKF into a NavState."""

from autopilot.estimation.attitude import TiltEstimator, mag_heading, tilt_from_accel, wrap_angle
from autopilot.estimation.config import EstimatorConfig
from autopilot.estimation.estimator import COUNTER_NAMES, Estimator
from autopilot.estimation.gating import Gate, nis_1d, nis_2d
from autopilot.estimation.health import EstimatorHealth

__all__ = [
    "COUNTER_NAMES",
    "Estimator",
    "EstimatorConfig",
    "EstimatorHealth",
    "Gate",
    "TiltEstimator",
    "mag_heading",
    "nis_1d",
    "nis_2d",
    "tilt_from_accel",
    "wrap_angle",
]
