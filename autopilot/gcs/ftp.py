"""MAVFTP refusal: this vehicle has no file system to offer.

A ground station that tries MAVFTP first (MAVProxy fetches parameters through
"@PARAM/param.pck") waits seconds for an answer before it falls back; a NAK
makes it fall back at once. Sessions are never opened, so closing is an ACK.
"""

from __future__ import annotations

import struct

from pymavlink.dialects.v20 import ardupilotmega as mav

PAYLOAD_LEN = 251
_HEADER = struct.Struct("<HBBBBBBI")  # seq, session, opcode, size, req_opcode, burst, pad, offset

OP_TERMINATE_SESSION = 1
OP_RESET_SESSIONS = 2
OP_ACK = 128
OP_NAK = 129

ERR_FAIL = 1
ERR_INVALID_SESSION = 4
ERR_UNKNOWN_COMMAND = 7
ERR_FILE_NOT_FOUND = 10

_PATH_OPS = {3, 4, 8, 10, 12, 13, 14}  # list, open, remove, rmdir, truncate, rename, crc
_SESSION_OPS = {5, 7, 15}  # read, write, burst read


def reply(payload: bytes, src: tuple[int, int]) -> mav.MAVLink_file_transfer_protocol_message:
    """The answer to a checked FILE_TRANSFER_PROTOCOL payload (251 bytes) from `src`."""
    seq, session, opcode, *_ = _HEADER.unpack_from(payload)
    if opcode in (OP_TERMINATE_SESSION, OP_RESET_SESSIONS):
        out = _HEADER.pack((seq + 1) & 0xFFFF, session, OP_ACK, 0, opcode, 0, 0, 0)
    else:
        if opcode in _PATH_OPS:
            error = ERR_FILE_NOT_FOUND
        elif opcode in _SESSION_OPS:
            error = ERR_INVALID_SESSION
        else:
            error = ERR_UNKNOWN_COMMAND
        out = _HEADER.pack((seq + 1) & 0xFFFF, session, OP_NAK, 1, opcode, 0, 0, 0) + bytes([error])
    return mav.MAVLink_file_transfer_protocol_message(
        target_network=0,
        target_system=src[0],
        target_component=src[1],
        payload=list(out.ljust(PAYLOAD_LEN, b"\x00")),
    )
