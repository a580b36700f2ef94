"""MAVLink 2 codec over pymavlink's ardupilotmega dialect: prebuilt specs, encoder, parser."""

from drivers.mavlink.codec import (
    BAD_CRC,
    BAD_FLAGS,
    BAD_PREFIX,
    BAD_SIGNATURE,
    MAVLINK1,
    SIGNED_UNVERIFIED,
    TRUNCATED,
    UNKNOWN_ID,
    Encoder,
    Parser,
    ParseStats,
    RawPacket,
    to_message,
)
from drivers.mavlink.specs import SPECS, SPECS_BY_NAME, MAVLinkMessage, MessageSpec, dialect, spec

__all__ = [
    "BAD_CRC",
    "BAD_FLAGS",
    "BAD_PREFIX",
    "BAD_SIGNATURE",
    "MAVLINK1",
    "SIGNED_UNVERIFIED",
    "SPECS",
    "SPECS_BY_NAME",
    "TRUNCATED",
    "UNKNOWN_ID",
    "Encoder",
    "MAVLinkMessage",
    "MessageSpec",
    "ParseStats",
    "Parser",
    "RawPacket",
    "dialect",
    "spec",
    "to_message",
]
