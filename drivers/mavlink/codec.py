"""MAVLink 2 framing: an encoder that packs and a parser that never raises on bad input.

Both sit on one pymavlink `MAVLink(file=None)` object each, which holds the
sequence counter; nothing here touches `mavutil`. Signing (drivers/mavlink/
signing.py) is a `Signing` object an encoder and the parsers of a link share:
the encoder signs with it, the parsers check with it.

The parser works on datagrams by default: whatever is left after the last
complete packet of a datagram is counted as truncated and dropped, because a UDP
datagram never continues in the next one. With `stream=True` (TCP, serial) the
tail is kept for the next call.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from fastcrc import crc16
from pymavlink.dialects.v20 import ardupilotmega as dialect

from drivers.mavlink.signing import (
    BAD_SIGNATURE,
    REPLAYED,
    SIGNATURE_LEN,
    TOO_MANY_STREAMS,
    Signing,
)
from drivers.mavlink.specs import SPECS, MAVLinkMessage, MessageSpec

MAGIC_V2 = 0xFD
MAGIC_V1 = 0xFE
HEADER_V2 = struct.Struct("<BBBBBBBHB")
_HEADER_AFTER_MAGIC = struct.Struct("<BBBBBBHB")
_MAGIC_V2_BYTE = bytes((MAGIC_V2,))
_HEADER_LEN = 10
_CRC = struct.Struct("<H")
_SIGNATURE_LEN = SIGNATURE_LEN
_IFLAG_SIGNED = 0x01
_crc = crc16.mcrf4xx
_unpack_header = HEADER_V2.unpack_from
_unpack_crc = _CRC.unpack_from
# By class, not `msg.id`: some messages (BATTERY_STATUS) have a field named `id`.
_SPECS_BY_CLASS = {spec.msg_class: spec for spec in SPECS.values()}
_CRC_EXTRA_BYTES = {msgid: bytes((spec.crc_extra,)) for msgid, spec in SPECS.items()}

# Reasons a packet is dropped, the keys of ParseStats.bad.
BAD_PREFIX = "bad_prefix"  # bytes that do not start a packet
BAD_CRC = "crc"
UNKNOWN_ID = "unknown_id"
TRUNCATED = "truncated"
BAD_FLAGS = "incompat_flags"
# A packet with the signed flag on a link that holds no key: nothing can verify it, and a
# zero or forged signature must not pass as "signed".
SIGNED_UNVERIFIED = "signed_without_key"
UNSIGNED = "unsigned"  # an unsigned packet on a link that requires signing
# What a link that requires signing still takes unsigned: ArduPilot's accept list
# (RADIO_STATUS and RADIO, which a telemetry radio injects and cannot sign) and HEARTBEAT,
# so a station that cannot sign is still seen (the ground-station layer does not count an
# unsigned heartbeat on such a link for its failsafe).
UNSIGNED_ALLOWED = frozenset(
    {
        dialect.MAVLINK_MSG_ID_HEARTBEAT,
        dialect.MAVLINK_MSG_ID_RADIO_STATUS,
        dialect.MAVLINK_MSG_ID_RADIO,
    }
)
SIGNING_REFUSALS = (UNSIGNED, BAD_SIGNATURE, REPLAYED, TOO_MANY_STREAMS)
MAVLINK1 = "mavlink1"  # a MAVLink 1 packet: this project speaks MAVLink 2 only


@dataclass
class ParseStats:
    packets: int = 0
    bytes: int = 0
    bad: dict[str, int] = field(default_factory=dict)
    last_reason: dict[str, str] = field(default_factory=dict)  # a human line per kind

    @property
    def bad_total(self) -> int:
        return sum(self.bad.values())

    def count(self, kind: str, reason: str) -> None:
        self.bad[kind] = self.bad.get(kind, 0) + 1
        self.last_reason[kind] = reason


@dataclass(slots=True)  # made for every packet: a value, not frozen (drivers/samples.py)
class RawPacket:
    """A framed, CRC-checked packet of a known message, not yet turned into an object."""

    spec: MessageSpec
    seq: int
    sysid: int
    compid: int
    payload: bytes  # zero-padded to the message's full size
    buf: bytes  # the packet as received, for logs
    signed: bool


class Encoder:
    """Packs messages as one system/component, numbering them with a wrapping sequence."""

    def __init__(self, sysid: int, compid: int) -> None:
        if not (0 < sysid < 256 and 0 <= compid < 256):
            raise ValueError(f"sysid {sysid} / compid {compid} out of range")
        self.mav = dialect.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.packets = 0
        self.signing: Signing | None = None  # set: every packet is signed with it
        self.link_id = 0  # the signature's link id (the link's number)

    def sign_with(self, signing: Signing | None, link_id: int = 0) -> None:
        """Sign every packet from now on (None: stop signing)."""
        self.signing = signing if signing is not None and signing.enabled else None
        self.link_id = link_id & 0xFF

    @property
    def sysid(self) -> int:
        return int(self.mav.srcSystem)

    @property
    def compid(self) -> int:
        return int(self.mav.srcComponent)

    def set_sysid(self, sysid: int) -> None:
        """Sign every packet from now on as `sysid` (SYSID_THISMAV changed live)."""
        if not 0 < sysid < 256:
            raise ValueError(f"sysid {sysid} out of range")
        self.mav.srcSystem = sysid

    @property
    def seq(self) -> int:
        return int(self.mav.seq)

    def encode(self, msg: MAVLinkMessage) -> bytes:
        """Any pymavlink message object, signed if the link signs.

        Unsigned messages without arrays or strings (all the streamed telemetry) take
        the fast path: the same bytes as pymavlink's `msg.pack` at a fraction of its cost.
        """
        spec = _SPECS_BY_CLASS.get(type(msg))
        if spec is not None and spec.simple:
            return self.pack(spec, spec.wire_values(msg))
        buf: bytes = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        self.packets += 1
        if self.signing is not None:
            buf = self._signed(buf, msg.crc_extra)
        return buf

    def _signed(self, packet: bytes, crc_extra: int) -> bytes:
        """pymavlink's unsigned packet with the signed flag set, its CRC redone, signed."""
        assert self.signing is not None
        body = bytearray(packet[1:-2])
        body[1] |= _IFLAG_SIGNED
        crc = _crc(bytes(body) + bytes((crc_extra,)))
        signed = packet[:1] + bytes(body) + _CRC.pack(crc)
        return signed + self.signing.sign(self.link_id, signed)

    def pack(self, spec: MessageSpec, values: Sequence[Any]) -> bytes:
        """The fast path: `values` in wire order with arrays flattened (see MessageSpec)."""
        payload = spec.payload.pack(*values)
        # MAVLink 2 drops trailing zero bytes of the payload (at least one byte stays).
        end = len(payload.rstrip(b"\x00")) or 1
        mav = self.mav
        signing = self.signing
        flags = _IFLAG_SIGNED if signing is not None else 0
        seq = mav.seq
        mav.seq = (seq + 1) & 0xFF
        self.packets += 1
        msgid = spec.msgid
        # The CRC covers the header after its magic byte and the payload, then CRC_EXTRA.
        body = _HEADER_AFTER_MAGIC.pack(
            end, flags, 0, seq, mav.srcSystem, mav.srcComponent, msgid & 0xFFFF, msgid >> 16
        ) + payload[:end]  # fmt: skip
        packet = _MAGIC_V2_BYTE + body + _CRC.pack(_crc(body + _CRC_EXTRA_BYTES[msgid]))
        if signing is not None:
            packet += signing.sign(self.link_id, packet)
        return packet


class Parser:
    """Splits bytes into messages, counting what it has to drop and why, never raising.

    `feed` returns pymavlink message objects (with header, buffer and CRC set as
    pymavlink's own decoder sets them); `feed_raw` stops before building the
    object, for hot paths that unpack the payload themselves.

    Signatures are judged in one place, here. With a key (`signing`) a signed
    packet must carry a valid signature that is not a replay (BAD_SIGNATURE,
    REPLAYED); with `require_signed` as well, an unsigned packet is refused
    (UNSIGNED) unless its message is in UNSIGNED_ALLOWED. Without a key, a packet
    that claims to be signed is refused (SIGNED_UNVERIFIED), because its signature
    cannot be checked; `unverified_signed=True` keeps them, for reading logs
    recorded elsewhere.
    """

    def __init__(
        self,
        *,
        stream: bool = False,
        unverified_signed: bool = False,
        signing: Signing | None = None,
        require_signed: bool = False,
    ) -> None:
        self.stats = ParseStats()
        self._stream = stream
        self._unverified_signed = unverified_signed
        self._tail = b""
        self.signing: Signing | None = None
        self.require_signed = False
        self.use_signing(signing, require_signed)

    def use_signing(self, signing: Signing | None, require_signed: bool = False) -> None:
        """Check signatures with `signing` from now on (None: no key); `require_signed`
        refuses unsigned packets while a key is set."""
        self.signing = signing if signing is not None and signing.enabled else None
        self.require_signed = require_signed and self.signing is not None

    def feed(self, data: bytes) -> list[MAVLinkMessage]:
        out: list[MAVLinkMessage] = []
        for raw in self.feed_raw(data):
            msg = to_message(raw)
            out.append(msg)
        return out

    def feed_raw(self, data: bytes) -> list[RawPacket]:
        stats = self.stats
        stats.bytes += len(data)
        if self._tail:
            data = self._tail + data
            self._tail = b""
        out: list[RawPacket] = []
        # Hoisted out of the loop: this runs for every packet of every simulator frame.
        specs_get = SPECS.get
        crc = _crc
        unpack_header = _unpack_header
        unpack_crc = _unpack_crc
        extra_bytes = _CRC_EXTRA_BYTES
        signing = self.signing
        require_signed = self.require_signed
        n = len(data)
        i = 0
        while i < n:
            magic = data[i]
            if magic != MAGIC_V2:
                if magic == MAGIC_V1 and i + 1 < n and i + data[i + 1] + 8 <= n:
                    stats.count(MAVLINK1, "a MAVLink 1 packet (only MAVLink 2 is spoken)")
                    i += data[i + 1] + 8
                    continue
                j = data.find(MAGIC_V2, i + 1)
                j = n if j < 0 else j
                stats.count(BAD_PREFIX, f"{j - i} byte(s) that do not start a MAVLink 2 packet")
                i = j
                continue
            if i + _HEADER_LEN > n:
                i = self._truncated(data, i, out)
                break
            _m, mlen, iflags, _cflags, seq, sysid, compid, lo, hi = unpack_header(data, i)
            signed = iflags & _IFLAG_SIGNED
            crc_end = i + _HEADER_LEN + mlen
            end = crc_end + 2 + (_SIGNATURE_LEN if signed else 0)
            if end > n:
                i = self._truncated(data, i, out)
                break
            if iflags & ~_IFLAG_SIGNED:
                stats.count(BAD_FLAGS, f"unknown incompat_flags 0x{iflags:02x}")
                i = end
                continue
            msgid = lo | hi << 16
            spec = specs_get(msgid)
            if spec is None:
                stats.count(UNKNOWN_ID, f"message id {msgid} is not in the ardupilotmega dialect")
                i = end
                continue
            if crc(data[i + 1 : crc_end] + extra_bytes[msgid]) != unpack_crc(data, crc_end)[0]:
                stats.count(BAD_CRC, f"bad CRC on a {spec.name} packet")
                i = end
                continue
            buf = data[i:end]
            if signed:
                if signing is not None:
                    refused = signing.check(buf, sysid, compid)
                    if refused is not None:
                        stats.count(refused, _signing_reason(refused, spec.name, sysid))
                        i = end
                        continue
                elif not self._unverified_signed:
                    text = f"a signed {spec.name} packet, no key to check it"
                    stats.count(SIGNED_UNVERIFIED, text)
                    i = end
                    continue
            elif require_signed and msgid not in UNSIGNED_ALLOWED:
                text = f"an unsigned {spec.name} from system {sysid} (signing required)"
                stats.count(UNSIGNED, text)
                i = end
                continue
            payload = data[i + _HEADER_LEN : crc_end]
            size = spec.payload.size
            if mlen < size:
                payload += bytes(size - mlen)
            elif mlen > size:
                payload = payload[:size]  # fields from a newer dialect we do not know
            out.append(RawPacket(spec, seq, sysid, compid, payload, buf, bool(signed)))
            i = end
        stats.packets += len(out)
        return out

    def _truncated(self, data: bytes, i: int, out: list[RawPacket]) -> int:
        if self._stream:
            self._tail = data[i:]
        else:
            self.stats.count(TRUNCATED, f"a packet cut short after {len(data) - i} byte(s)")
        return len(data)


def _signing_reason(kind: str, name: str, sysid: int) -> str:
    if kind == BAD_SIGNATURE:
        return f"a {name} from system {sysid} with a bad signature (another key?)"
    if kind == REPLAYED:
        return f"a replayed {name} from system {sysid} (its timestamp is old)"
    return f"a signed {name} from system {sysid}: too many signing streams"


def to_message(raw: RawPacket) -> MAVLinkMessage:
    """The pymavlink message object of a raw packet, as pymavlink's decoder builds it."""
    spec = raw.spec
    msg = spec.msg_class(*spec.unpack_args(raw.payload))
    msg._signed = raw.signed
    msg._msgbuf = bytearray(raw.buf)
    msg._payload = raw.payload
    crc_at = len(raw.buf) - 2 - (_SIGNATURE_LEN if raw.signed else 0)
    msg._crc = _CRC.unpack_from(raw.buf, crc_at)[0]
    msg._header = dialect.MAVLink_header(
        spec.msgid, raw.buf[2], raw.buf[3], raw.buf[1], raw.seq, raw.sysid, raw.compid
    )
    return msg



def real32_decimal(value: float) -> float:
    """The shortest decimal that is the same float32: a PARAM_VALUE's 0.029999999329 is the
    0.03 a user set, as ground stations show it. Out of float32's range: unchanged."""
    if not math.isfinite(value) or abs(value) > _REAL32_MAX:
        return value
    as32 = _real32(value)
    for digits in range(1, 10):  # nine significant digits always round-trip a float32
        candidate = float(f"{as32:.{digits}g}")
        if _real32(candidate) == as32:
            return candidate
    return as32


_REAL32_MAX = 3.4028234663852886e38


def _real32(value: float) -> float:
    return float(struct.unpack("<f", struct.pack("<f", value))[0])
