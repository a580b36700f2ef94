"""The simulated waterjet boat, its water and its sensors, and its UDP link."""

from sitl.config import (
    BoatConfig,
    EnvironmentConfig,
    boat_config_from_dict,
    load_boat_config,
)
from sitl.hull import BoatModel, BoatState, Forcing, initial_state, wrap_pi
from sitl.waterjet import brake_power_w, static_thrust_n, steady_rpm
from sitl.world import Fault, Frame, Home, World, truth_csv_header, truth_csv_row

__all__ = [
    "BoatConfig",
    "BoatModel",
    "BoatState",
    "EnvironmentConfig",
    "Fault",
    "Forcing",
    "Frame",
    "Home",
    "World",
    "boat_config_from_dict",
    "brake_power_w",
    "initial_state",
    "load_boat_config",
    "static_thrust_n",
    "steady_rpm",
    "truth_csv_header",
    "truth_csv_row",
    "wrap_pi",
]
