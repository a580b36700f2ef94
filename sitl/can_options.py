"""What the simulated CAN nodes are told by the command line (sitl/can_nodes.py runs them).

Apart from the nodes themselves so that the simulator's command line, read by every
run, does not import dronecan and python-can (0.7 s of its start-up) when the jets
are not on a bus.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from drivers.can.bus import BusConfig
    from drivers.can.settings import DroneCanSettings

ESC_NODE_ID = 60
SERVO_NODE_ID = 61
SYNC_TIMEOUT_S = 1.0  # lockstep: how long an answer waits for its mark on the bus


@dataclass(frozen=True)
class SimCanOptions:
    bus: BusConfig
    settings: DroneCanSettings  # the slots, actuator ids and servo mapping (as the autopilot's)
    esc_node_id: int = ESC_NODE_ID
    servo_node_id: int = SERVO_NODE_ID
    sync_timeout_s: float = SYNC_TIMEOUT_S
