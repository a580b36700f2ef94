"""MAVLink 2 message signing: one secret key, our timestamp, and the streams heard.

A signed packet carries 13 bytes after its CRC: the sender's link id, a 48-bit
timestamp in units of 10 µs since 1 January 2015, and the first 6 bytes of
SHA-256(key + the packet up to its CRC + link id + timestamp). What MAVLink's
C library (and so ArduPilot) checks, we check, in this order:

1. the signature, with the key (a forger without it stops here);
2. the stream (link id, system, component): a timestamp not newer than the
   last one accepted on it is a replay; a stream heard for the first time may
   not be more than a minute behind our own timestamp (a recorded packet
   played back later);
3. our timestamp follows the newest timestamp accepted, so it never goes
   back, and the host's clock moves it forward (`advance_to_unix`).

The stream table is shared by every link that holds the key, as ArduPilot's
is, so a packet replayed from another address or onto another link is still a
replay. Nothing here reads a clock: the shell passes the time.
"""

from __future__ import annotations

import hashlib
import struct

SIGNATURE_LEN = 13
KEY_LEN = 32
EPOCH_UNIX_S = 1_420_070_400  # 2015-01-01T00:00:00Z, the signing timestamp's zero
TICKS_PER_S = 100_000  # one tick is 10 µs
# A new stream's first timestamp may lag ours by this much (the C library's 60 s).
NEW_STREAM_WINDOW = 60 * TICKS_PER_S
MAX_STREAMS = 256  # streams are only made by validly signed packets: a bound, not a filter
TIMESTAMP_MAX = (1 << 48) - 1

_BLOCK = struct.Struct("<BQ")

# Why a signed packet was refused, the keys of the parser's counters.
BAD_SIGNATURE = "signature"
REPLAYED = "replayed"
TOO_MANY_STREAMS = "signing_streams_full"


def unix_to_timestamp(unix_s: float) -> int:
    """The signing timestamp of a Unix time (0 before 2015)."""
    return max(0, int((unix_s - EPOCH_UNIX_S) * TICKS_PER_S))


def key_from_hex(text: str) -> bytes:
    """A key written as 64 hex digits (what MAVProxy's `signing setup` derives from a
    passphrase with SHA-256, as hex); ValueError with the reason otherwise."""
    digits = text.strip()
    if len(digits) != 2 * KEY_LEN:
        raise ValueError(f"a signing key is {2 * KEY_LEN} hex digits, got {len(digits)} characters")
    try:
        return bytes.fromhex(digits)
    except ValueError:
        raise ValueError("a signing key is hex digits only (0-9, a-f)") from None


def key_from_passphrase(passphrase: str) -> bytes:
    """MAVProxy's `signing setup PASSPHRASE`: the key is SHA-256 of the passphrase."""
    return hashlib.sha256(passphrase.encode("ascii")).digest()


class Signing:
    """A key and the timestamps that go with it; see the module's docstring."""

    def __init__(self, secret_key: bytes, timestamp: int = 0) -> None:
        if len(secret_key) != KEY_LEN:
            raise ValueError(f"a signing key is {KEY_LEN} bytes, got {len(secret_key)}")
        self.secret_key = bytes(secret_key)
        self.timestamp = min(max(0, int(timestamp)), TIMESTAMP_MAX)
        self.streams: dict[tuple[int, int, int], int] = {}

    @property
    def enabled(self) -> bool:
        """ArduPilot's rule: an all-zero key with timestamp 0 (MAVProxy's `signing remove`)
        means no signing."""
        return any(self.secret_key) or self.timestamp != 0

    def advance_to_unix(self, unix_s: float) -> None:
        """Our timestamp is at least the host's clock (it never goes back)."""
        self.timestamp = max(self.timestamp, min(unix_to_timestamp(unix_s), TIMESTAMP_MAX))

    def sign(self, link_id: int, packet: bytes) -> bytes:
        """The 13-byte signature block for `packet` (header to CRC, signed flag set)."""
        self.timestamp = min(self.timestamp + 1, TIMESTAMP_MAX)
        block = _BLOCK.pack(link_id & 0xFF, self.timestamp)[:7]
        return block + hashlib.sha256(self.secret_key + packet + block).digest()[:6]

    def check(self, buf: bytes | memoryview, sysid: int, compid: int) -> str | None:
        """Why the signed packet `buf` (whole, signature included) is refused, or None."""
        body = bytes(buf[:-6])
        digest = hashlib.sha256(self.secret_key + body).digest()[:6]
        if digest != bytes(buf[-6:]):
            return BAD_SIGNATURE
        link_id = buf[-SIGNATURE_LEN]
        timestamp = int.from_bytes(buf[-12:-6], "little")
        stream = (link_id, sysid, compid)
        last = self.streams.get(stream)
        if last is None:
            if timestamp + NEW_STREAM_WINDOW < self.timestamp:
                return REPLAYED
            if len(self.streams) >= MAX_STREAMS:
                return TOO_MANY_STREAMS
        elif timestamp <= last:
            return REPLAYED
        self.streams[stream] = timestamp
        if timestamp > self.timestamp:
            self.timestamp = timestamp
        return None
