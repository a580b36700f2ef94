"""The lockstep tie between a simulator frame's answer and the commands on the bus.

In lockstep SITL the simulator steps when the autopilot answers its frame
(HIL_ACTUATOR_CONTROLS carrying the frame's time), but with `--actuators
dronecan` the values it steps with come from the bus. Two transports do not keep
each other's order, so the bus carries a mark: right before it answers frame T
the autopilot's sink sends the tick's RawCommand and ArrayCommand (if not sent
already) and then a `dronecan.protocol.FlexDebug` (the standard type "for
development purposes") with id `SYNC_MARK_ID` and T as five little-endian
bytes (one frame; 2^40 us is 12 days of simulated time), at the lowest priority
so a controller's transmit queue never puts it ahead of the commands. One
sender's frames keep their order on a bus, so when
the simulator has heard mark T it has heard every command sent before it; it
waits (bounded) for that mark on each answer and steps with the newest command
heard before it. Same seed, same answers, same commands: the same run, byte for
byte, with the bus in the loop.
"""

from __future__ import annotations

from typing import Any

import dronecan

FlexDebug = dronecan.dronecan.protocol.FlexDebug
MARK_BYTES = 5
SYNC_MARK_ID = 0x4A50  # "JP": jetpilot's FlexDebug id, outside the vendor blocks reserved so far


def sync_mark(time_usec: int) -> Any:
    return FlexDebug(id=SYNC_MARK_ID, u8=list(int(time_usec).to_bytes(MARK_BYTES, "little")))


def read_sync_mark(payload: Any) -> int | None:
    """The time a FlexDebug mark carries, or None if it is not one of ours."""
    if payload.id != SYNC_MARK_ID or len(payload.u8) != MARK_BYTES:
        return None
    return int.from_bytes(bytes(payload.u8), "little")
