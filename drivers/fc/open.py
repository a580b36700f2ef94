"""The factory the autopilot's process calls: one link, one connection, a source and a sink."""

from __future__ import annotations

from drivers.fc.connection import FcConnection, Tap
from drivers.fc.servo import ServoSettings, ServoSink
from drivers.fc.settings import FcSettings
from drivers.fc.source import FcSource
from drivers.links import LoopbackHub, open_link
from drivers.sinks import OutputLimits


async def open_fc(
    url: str,
    settings: FcSettings | None = None,
    servo: ServoSettings | None = None,
    *,
    sensors: bool = True,
    limits: OutputLimits | None = None,
    tap: Tap | None = None,
    loopback: LoopbackHub | None = None,
) -> tuple[FcSource | None, ServoSink | None]:
    """Open the flight controller at `url` (LinkError, one line, if it cannot be).

    `sensors` makes the source (`--sensors fc`); `servo` makes the sink
    (`--actuators servo`). The link closes when both have been closed.
    """
    link = await open_link(url, loopback=loopback)
    connection = FcConnection(link, settings or FcSettings(), tap)
    source = FcSource(connection) if sensors else None
    sink = ServoSink(connection, servo, limits) if servo is not None else None
    if source is None and sink is None:
        connection.close()
    return source, sink
