"""The values that flow between the autopilot's rooms: estimate and setpoint."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(slots=True)  # made every frame: a value, not frozen (drivers/samples.py)
class NavState:
    """The estimator's belief, in the local NED frame anchored at the origin (home).

    yaw is the heading of the bow from north, clockwise, wrapped to (-pi, pi].
    """

    time_usec: int
    north_m: float
    east_m: float
    vel_north_mps: float
    vel_east_mps: float
    yaw_rad: float
    yaw_rate_radps: float
    gyro_bias_z_radps: float
    position_std_m: float  # sqrt of the larger eigenvalue of the position covariance
    yaw_std_rad: float
    position_healthy: bool
    heading_healthy: bool

    @property
    def healthy(self) -> bool:
        return self.position_healthy and self.heading_healthy


@dataclass(slots=True)  # made every frame: a value, not frozen (drivers/samples.py)
class Setpoint:
    """What guidance asks of the two loops.

    speed_mps is through the water along the bow; negative means astern (bucket down).
    yaw_rad is the heading wanted; None leaves the nozzle centred.
    idle means motor at idle and nozzle centred (HOLD).
    """

    speed_mps: float
    yaw_rad: float | None
    idle: bool = False
