"""DroneCAN (UAVCAN v0) over python-can: the jets' ESC and servos on a CAN bus.

- `bus.CanBus`: a python-can bus of any interface, read on a thread, reopened
  when it fails;
- `node.CanNode`: our node id on it, NodeStatus, GetNodeInfo, subscriptions,
  with the dronecan package's DSDL types and transfer layer;
- `sink.DroneCanSink`: ESC RawCommand and actuator ArrayCommand (an ActuatorSink);
- `esc_status.EscStatusSource`: esc.Status as RPM and ESC telemetry (a SampleSource);
- `sync`: the lockstep tie between the simulator's frames and the bus;
- `python -m drivers.can monitor|esc-test`: tools for people wiring a bus.

`open_dronecan(settings)` is the one call the autopilot makes.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from drivers.can.bus import BusConfig, CanBus, CanError
    from drivers.can.esc_status import EscStatusSource
    from drivers.can.node import CanNode, NodeIdentity
    from drivers.can.open import bus_config, open_dronecan
    from drivers.can.settings import DroneCanSettings
    from drivers.can.sink import DroneCanSink

# The package's face loads nothing until a name is used: the autopilot's config reads
# DroneCanSettings at every start, and the dronecan package's DSDL costs 0.15 s to load.
_WHERE = {
    "BusConfig": "bus",
    "CanBus": "bus",
    "CanError": "bus",
    "CanNode": "node",
    "NodeIdentity": "node",
    "DroneCanSettings": "settings",
    "DroneCanSink": "sink",
    "EscStatusSource": "esc_status",
    "bus_config": "open",
    "open_dronecan": "open",
}


def __getattr__(name: str) -> Any:
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'drivers.can' has no attribute {name!r}")
    return getattr(importlib.import_module(f"drivers.can.{module}"), name)


__all__ = [
    "BusConfig",
    "CanBus",
    "CanError",
    "CanNode",
    "DroneCanSettings",
    "DroneCanSink",
    "EscStatusSource",
    "NodeIdentity",
    "bus_config",
    "open_dronecan",
]
