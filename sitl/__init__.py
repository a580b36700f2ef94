"""The simulated waterjet boat, its water and its sensors, and its UDP link.

The names below load on first use (PEP 562): `python -m sitl.run`, `sitl.scenario`
and `sitl.warm --help` import this package first, and the physics behind these
names (numba, numpy) took seconds to import on a loaded machine, long enough for a
Ctrl-C to land in the middle of it.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from sitl.config import (
        BoatConfig,
        EnvironmentConfig,
        boat_config_from_dict,
        load_boat_config,
    )
    from sitl.hull import BoatModel, BoatState, Forcing, initial_state, wrap_pi
    from sitl.waterjet import brake_power_w, static_thrust_n, steady_rpm
    from sitl.world import Fault, Frame, Home, World, truth_csv_header, truth_csv_row

_WHERE = {
    "BoatConfig": "sitl.config",
    "EnvironmentConfig": "sitl.config",
    "boat_config_from_dict": "sitl.config",
    "load_boat_config": "sitl.config",
    "BoatModel": "sitl.hull",
    "BoatState": "sitl.hull",
    "Forcing": "sitl.hull",
    "initial_state": "sitl.hull",
    "wrap_pi": "sitl.hull",
    "brake_power_w": "sitl.waterjet",
    "static_thrust_n": "sitl.waterjet",
    "steady_rpm": "sitl.waterjet",
    "Fault": "sitl.world",
    "Frame": "sitl.world",
    "Home": "sitl.world",
    "World": "sitl.world",
    "truth_csv_header": "sitl.world",
    "truth_csv_row": "sitl.world",
}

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


def __getattr__(name: str) -> Any:
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'sitl' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
