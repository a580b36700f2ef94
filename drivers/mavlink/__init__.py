"""MAVLink 2 codec over pymavlink's ardupilotmega dialect: prebuilt specs, encoder, parser."""

from drivers.mavlink.codec import (
    BAD_CRC,
    BAD_FLAGS,
    BAD_PREFIX,
    BAD_SIGNATURE,
    MAVLINK1,
    SIGNED_UNVERIFIED,
    SIGNING_REFUSALS,
    TRUNCATED,
    UNKNOWN_ID,
    UNSIGNED,
    UNSIGNED_ALLOWED,
    Encoder,
    Parser,
    ParseStats,
    RawPacket,
    to_message,
)
from drivers.mavlink.signing import REPLAYED, Signing
from drivers.mavlink.specs import SPECS, SPECS_BY_NAME, MAVLinkMessage, MessageSpec, dialect, spec

__all__ = [
    "BAD_CRC",
    "BAD_FLAGS",
    "BAD_PREFIX",
    "BAD_SIGNATURE",
    "MAVLINK1",
    "REPLAYED",
    "SIGNED_UNVERIFIED",
    "SIGNING_REFUSALS",
    "SPECS",
    "SPECS_BY_NAME",
    "TRUNCATED",
    "UNKNOWN_ID",
    "UNSIGNED",
    "UNSIGNED_ALLOWED",
    "Encoder",
    "MAVLinkMessage",
    "MessageSpec",
    "ParseStats",
    "Parser",
    "RawPacket",
    "Signing",
    "dialect",
    "spec",
    "to_message",
]
