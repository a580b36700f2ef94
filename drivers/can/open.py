"""`open_dronecan`: the one call the autopilot makes to put its jets on a CAN bus."""

from __future__ import annotations

from collections.abc import Callable

from drivers.can.bus import BusConfig, CanBus
from drivers.can.esc_status import EscStatusSource
from drivers.can.node import CanNode, NodeIdentity
from drivers.can.settings import DroneCanSettings
from drivers.can.sink import DroneCanSink
from drivers.sinks import OutputLimits

AUTOPILOT_NODE_NAME = "org.jetpilot.autopilot"


def bus_config(settings: DroneCanSettings) -> BusConfig:
    return BusConfig(settings.interface, settings.channel, settings.bitrate)


def open_dronecan(
    settings: DroneCanSettings,
    now_usec: Callable[[], int] | None = None,
    limits: OutputLimits | None = None,
) -> tuple[DroneCanSink, EscStatusSource]:
    """Open the bus and our node on it: the sink (which owns the node) and the ESC source.

    Raises `CanError` (one line) when the bus cannot be opened. Run `sink.run()` and
    `source.run(sample_sink)` in the process's task group; `sink.close()` sends the
    safe set and closes the bus. `now_usec` stamps the ESC samples (default: the
    SampleSink's clock).
    """
    bus = CanBus.open(bus_config(settings))
    node = CanNode(bus, NodeIdentity(settings.node_id, AUTOPILOT_NODE_NAME))
    return DroneCanSink(node, settings, limits), EscStatusSource(node, settings, now_usec)
