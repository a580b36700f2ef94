"""Small helpers shared by the GCS protocols: addressing, char fields, STATUSTEXT."""

from __future__ import annotations

from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mav

COMPID = mav.MAV_COMP_ID_AUTOPILOT1
STATUSTEXT_LEN = 50
_MAX_CHUNKS = 256  # chunk_seq is a uint8


@dataclass(slots=True)
class Reply:
    """What a handler sends back on the link a request came in on.

    `reason`, when set, goes out after the messages as a STATUSTEXT of `severity`;
    with `once` set, only the first time a reply with that key is sent (a
    notice that would repeat on every request, e.g. a rate capped).
    """

    messages: list[mav.MAVLink_message] = field(default_factory=list)
    reason: str | None = None
    severity: int = mav.MAV_SEVERITY_WARNING
    once: str | None = None


def addressed_to_us(msg: mav.MAVLink_message, sysid: int) -> bool:
    """True unless the message names another system or another component.

    0 is broadcast; a message without target fields is for everyone.
    """
    target_system = getattr(msg, "target_system", 0)
    target_component = getattr(msg, "target_component", 0)
    return target_system in (0, sysid) and target_component in (0, COMPID)


def sender(msg: mav.MAVLink_message) -> tuple[int, int]:
    return msg.get_srcSystem(), msg.get_srcComponent()


def char_field(value: str | bytes) -> str:
    """A char[N] field as text: up to the first NUL, which a full-length name lacks."""
    if isinstance(value, bytes):
        value = value.decode("ascii", errors="replace")
    return value.split("\x00", 1)[0]


def statustext(severity: int, text: str, chunk_id: int) -> list[mav.MAVLink_statustext_message]:
    """STATUSTEXT messages for `text`: one if it fits in 50 bytes, else chunks.

    Chunks share a nonzero `id` and count up `chunk_seq`; the last one is shorter than
    50 bytes (an empty one when the text is a multiple of 50), which is how a receiver
    knows it is complete.
    """
    data = text.encode("ascii", errors="replace")[: STATUSTEXT_LEN * _MAX_CHUNKS - 1]
    if len(data) <= STATUSTEXT_LEN:
        return [mav.MAVLink_statustext_message(severity, data, 0, 0)]
    if chunk_id == 0:
        raise ValueError("a chunked STATUSTEXT needs a nonzero id")
    pieces = [data[i : i + STATUSTEXT_LEN] for i in range(0, len(data), STATUSTEXT_LEN)]
    if len(pieces[-1]) == STATUSTEXT_LEN:
        pieces.append(b"")
    return [
        mav.MAVLink_statustext_message(severity, piece, chunk_id, seq)
        for seq, piece in enumerate(pieces)
    ]
