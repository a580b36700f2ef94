"""The ground-station side of MAVLink: identity, parameters, missions, commands, telemetry.

Pure protocol logic on injected time; every incoming message is checked into a
value at this layer's edge (`inbound.py`) before a handler sees it. The codec and
the sockets live in `drivers/`, the asyncio shell in `autopilot/app.py`.
"""

from autopilot.gcs.commands import Command, CommandHandler
from autopilot.gcs.fields import Refusal
from autopilot.gcs.identity import CAPABILITIES, autopilot_version, base_mode, heartbeat
from autopilot.gcs.inbound import CHECKERS
from autopilot.gcs.mission_protocol import MissionProtocol, encode_item
from autopilot.gcs.params_protocol import ParamsProtocol
from autopilot.gcs.server import GcsServer
from autopilot.gcs.telemetry import DATA_STREAMS, DEFAULT_RATES_HZ, StreamSchedule, Telemetry
from autopilot.gcs.vehicle_api import (
    MAV_STATE_ACTIVE,
    MAV_STATE_BOOT,
    MAV_STATE_CRITICAL,
    MAV_STATE_STANDBY,
    VehicleApi,
    VehicleSnapshot,
)
from autopilot.gcs.wire import Reply, statustext
from autopilot.mode_numbers import (
    ACRO,
    AUTO,
    GUIDED,
    HOLD,
    LOITER,
    MANUAL,
    MODE_NAMES,
    RTL,
    SMART_RTL,
    STEERING,
)

__all__ = [
    "ACRO",
    "AUTO",
    "CAPABILITIES",
    "CHECKERS",
    "DATA_STREAMS",
    "DEFAULT_RATES_HZ",
    "GUIDED",
    "HOLD",
    "LOITER",
    "MANUAL",
    "MAV_STATE_ACTIVE",
    "MAV_STATE_BOOT",
    "MAV_STATE_CRITICAL",
    "MAV_STATE_STANDBY",
    "MODE_NAMES",
    "RTL",
    "SMART_RTL",
    "STEERING",
    "Command",
    "CommandHandler",
    "GcsServer",
    "MissionProtocol",
    "ParamsProtocol",
    "Refusal",
    "Reply",
    "StreamSchedule",
    "Telemetry",
    "VehicleApi",
    "VehicleSnapshot",
    "autopilot_version",
    "base_mode",
    "encode_item",
    "heartbeat",
    "statustext",
]
