"""Telemetry logs (.tlog) read fast and forgivingly, as (record time, raw packet) pairs.

A tlog is a sequence of records: an 8-byte big-endian count of microseconds
since the Unix epoch, then one raw MAVLink packet (MAVProxy's format, which
pymavlink, QGroundControl and Mission Planner also write). Logs written by other
tools carry more than that:

- MAVLink 1 packets (an old peer on the link): read like MAVLink 2 ones, counted;
- bytes that are not MAVLink at all: MAVProxy logs whatever its master sends, so a
  simulator's console text ("Init ArduRover V4.7.0-dev") lands in the log one
  record per read, and a radio link adds corrupted records. Every maximal stretch
  of bytes between two good records is skipped and counted once (`bad_data`), with
  its size in bytes; reading goes on with the next good record;
- well-framed packets of a message id the dialect lacks: skipped, counted;
- a last record cut short (the logger was killed): reported, the rest kept.

A good record is one whose packet is framed right and whose CRC (with the
message's CRC_EXTRA) matches; after a stretch of bad bytes the next one must also
carry a plausible time stamp (within a day of the last good one), so that a
0xFD byte inside text is not taken for a packet.

The reader yields `drivers.mavlink.RawPacket`s, the project's own parser's
undecoded packets, and decodes nothing itself: `messages(names)` turns only the
message types asked for into pymavlink objects, which is most of the speed. The
file is mapped, not read, so a long log costs no memory up front.
"""

from __future__ import annotations

import mmap
import os
import struct
from collections.abc import Collection, Iterator
from dataclasses import dataclass, field
from pathlib import Path

from fastcrc import crc16
from pymavlink.dialects.v20 import ardupilotmega as dialect

from drivers.errors import JetpilotError
from drivers.mavlink import SPECS, SPECS_BY_NAME, MAVLinkMessage, Parser, RawPacket, to_message

STAMP = struct.Struct(">Q")
STAMP_LEN = 8
MAGIC_V2 = 0xFD
MAGIC_V1 = 0xFE
_V2_HEADER = 10  # magic, len, incompat, compat, seq, sysid, compid, msgid (3 bytes)
_V1_HEADER = 6  # magic, len, seq, sysid, compid, msgid
_SIGNATURE = 13
_IFLAG_SIGNED = 0x01
# Time stamps a log can hold: from 2000 to 2100. Only consulted to resynchronise.
_PLAUSIBLE_USEC = (946_684_800 * 10**6, 4_102_444_800 * 10**6)
_RESYNC_WINDOW_USEC = 24 * 3600 * 10**6
_DATAFLASH_MAGIC = b"\xa3\x95"
_crc = crc16.mcrf4xx
_CRC_EXTRA = {msgid: bytes((spec.crc_extra,)) for msgid, spec in SPECS.items()}


class LogError(JetpilotError):
    """A file that cannot be read as a telemetry log; the message names it and why."""


@dataclass
class ReadStats:
    """What one pass over a log met. `notes` says each kind of trouble once, with where."""

    file_bytes: int = 0
    records: int = 0  # good packets yielded (MAVLink 1 and 2)
    mavlink1: int = 0  # of which MAVLink 1
    bad_data: int = 0  # stretches of bytes between good records that are not records
    bad_data_bytes: int = 0
    unknown_id: int = 0  # well-framed records of a message id the dialect lacks
    truncated_tail_bytes: int = 0  # a last record cut short, 0 when the log ends cleanly
    notes: list[str] = field(default_factory=list)
    _noted: set[str] = field(default_factory=set, repr=False)

    def note_once(self, kind: str, line: str) -> None:
        if kind not in self._noted:
            self._noted.add(kind)
            self.notes.append(line)

    def as_dict(self) -> dict[str, int]:
        return {
            "records": self.records,
            "mavlink1": self.mavlink1,
            "bad_data": self.bad_data,
            "bad_data_bytes": self.bad_data_bytes,
            "unknown_id": self.unknown_id,
            "truncated_tail_bytes": self.truncated_tail_bytes,
        }


def message_ids(names: Collection[str]) -> frozenset[int]:
    """The message ids of `names` ("ATTITUDE", ...); LogError names one the dialect lacks."""
    unknown = sorted(n for n in names if n not in SPECS_BY_NAME)
    if unknown:
        raise LogError(f"no such MAVLink message: {', '.join(unknown)}")
    return frozenset(SPECS_BY_NAME[n].msgid for n in names)


def decode(raw: RawPacket) -> MAVLinkMessage:
    """The pymavlink object of a packet, MAVLink 1 ones with a header that says so."""
    msg = to_message(raw)
    if raw.buf[0] == MAGIC_V1:
        msg._header = dialect.MAVLink_header(
            raw.spec.msgid, 0, 0, raw.buf[1], raw.seq, raw.sysid, raw.compid
        )
    return msg


class TlogReader:
    """One tlog on disk. Iterate it for `(record_time_usec, RawPacket)`, as often as needed.

    Opening checks that the file is there, is not empty and holds at least one
    good record; otherwise `LogError` says which of those it is. `stats` holds the
    counters of the latest pass (each pass starts them afresh).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            size = self.path.stat().st_size
            if self.path.is_dir():
                raise LogError(f"{self.path}: is a directory, not a log")
            with self.path.open("rb"):
                pass
        except FileNotFoundError:
            raise LogError(f"{self.path}: no such file") from None
        except PermissionError:
            raise LogError(f"{self.path}: cannot be read (permission denied)") from None
        except OSError as exc:
            raise LogError(f"{self.path}: cannot be read ({exc.strerror or exc})") from None
        if size == 0:
            raise LogError(f"{self.path}: empty file, not a log")
        self.stats = ReadStats(file_bytes=size)
        with self.path.open("rb") as f:
            head = f.read(1 << 16)
        if not_a_tlog := _foreign_format(head):
            raise LogError(f"{self.path}: {not_a_tlog}")
        if next(iter(self), None) is None:
            raise LogError(self._why_no_records(head))

    def __iter__(self) -> Iterator[tuple[int, RawPacket]]:
        self.stats = ReadStats()
        with self.path.open("rb") as f:
            if os.fstat(f.fileno()).st_size == 0:  # emptied since it was opened
                return
            with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as data:
                self.stats.file_bytes = len(data)
                yield from _records(data, self.stats)

    def messages(self, names: Collection[str]) -> Iterator[tuple[int, MAVLinkMessage]]:
        """`(record_time_usec, message)` for the message types named, decoded; others skipped."""
        wanted = message_ids(names)
        for stamp, raw in self:
            if raw.spec.msgid in wanted:
                yield stamp, decode(raw)

    def _why_no_records(self, head: bytes) -> str:
        if len(head) >= STAMP_LEN and _plausible(STAMP.unpack_from(head)[0], None):
            return f"{self.path}: a tlog with no MAVLink packets in it"
        size = self.stats.file_bytes
        return f"{self.path}: not a telemetry log (no MAVLink records in {size} bytes)"


def _foreign_format(head: bytes) -> str | None:
    """What a file is when it is a known other format (a tlog starts with a time stamp)."""
    if head.startswith(_DATAFLASH_MAGIC):
        return "an ArduPilot DataFlash log (.bin), not a telemetry log (.tlog)"
    if head[:1] in (b"\xfd", b"\xfe") and Parser().feed_raw(head[:280]):
        return "MAVLink without tlog time stamps (a raw capture?), not a tlog"
    return None


def _records(data: mmap.mmap, stats: ReadStats) -> Iterator[tuple[int, RawPacket]]:
    """The loop every record goes through; the MAVLink 2 case is written out for speed."""
    n = len(data)
    view = memoryview(data)
    specs_get = SPECS.get
    extra = _CRC_EXTRA
    crc = _crc
    unpack_stamp = STAMP.unpack_from
    i = 0
    last_stamp: int | None = None
    try:
        while i < n:
            p = i + STAMP_LEN
            if p < n and data[p] == MAGIC_V2 and p + _V2_HEADER <= n:
                mlen = data[p + 1]
                iflags = data[p + 2]
                crc_end = p + _V2_HEADER + mlen
                end = crc_end + 2 + (_SIGNATURE if iflags & _IFLAG_SIGNED else 0)
                if end <= n and not iflags & ~_IFLAG_SIGNED:
                    msgid = data[p + 7] | data[p + 8] << 8 | data[p + 9] << 16
                    spec = specs_get(msgid)
                    logged_crc = data[crc_end] | data[crc_end + 1] << 8
                    body_crc = crc(view[p + 1 : crc_end])
                    if spec is not None and crc(extra[msgid], body_crc) == logged_crc:
                        last_stamp = unpack_stamp(data, i)[0]
                        payload = data[p + _V2_HEADER : crc_end]
                        size = spec.payload.size
                        if mlen != size:
                            # MAVLink 2 drops trailing zeros; a newer dialect may add fields.
                            payload = payload[:size] if mlen > size else payload.ljust(size, b"\0")
                        stats.records += 1
                        yield (
                            last_stamp,
                            RawPacket(
                                spec,
                                data[p + 4],
                                data[p + 5],
                                data[p + 6],
                                payload,
                                data[p:end],
                                bool(iflags),
                            ),
                        )
                        i = end
                        continue
            # Everything else (MAVLink 1, an unknown id, bad bytes, the end) is rare.
            kind, end = _frame(data, i, n)
            if kind == _GOOD_V2:
                raise AssertionError(f"byte {i}: a good MAVLink 2 record the fast path missed")
            if kind == _GOOD:
                last_stamp = unpack_stamp(data, i)[0]
                stats.records += 1
                stats.mavlink1 += 1
                yield last_stamp, _v1_packet(data, i + STAMP_LEN, end)
                i = end
            elif kind == _UNKNOWN and _next_is_good(data, end, n):
                stats.unknown_id += 1
                stats.note_once("unknown_id", f"byte {i}: a record of an unknown message, skipped")
                i = end
            elif kind == _TRUNCATED and _resync(data, i + 1, n, last_stamp, good_only=True) == n:
                _truncated(stats, i, n)  # nothing good after it: the logger stopped mid-record
                break
            else:
                i = _skip_bad_stretch(data, i, n, last_stamp, stats)
    finally:
        view.release()


def _skip_bad_stretch(
    data: mmap.mmap, start: int, n: int, last_stamp: int | None, stats: ReadStats
) -> int:
    """Count the bad bytes from `start` up to the next good record (or the end); return it."""
    end = _resync(data, start + 1, n, last_stamp)
    stats.bad_data += 1
    stats.bad_data_bytes += end - start
    stats.note_once(
        "bad_data", f"byte {start}: {end - start} byte(s) that are not MAVLink, skipped"
    )
    return end


def _resync(
    data: mmap.mmap, start: int, n: int, last_stamp: int | None, good_only: bool = False
) -> int:
    """The offset of the next good (or, unless `good_only`, cut-short last) record at or
    after `start`, else n."""
    search = start + STAMP_LEN
    next_v2 = data.find(b"\xfd", search)
    next_v1 = data.find(b"\xfe", search)
    while next_v2 >= 0 or next_v1 >= 0:
        if next_v1 < 0 or 0 <= next_v2 < next_v1:
            p, next_v2 = next_v2, data.find(b"\xfd", next_v2 + 1)
        else:
            p, next_v1 = next_v1, data.find(b"\xfe", next_v1 + 1)
        i = p - STAMP_LEN
        if not _plausible(STAMP.unpack_from(data, i)[0], last_stamp):
            continue
        kind, _end = _frame(data, i, n)
        if kind in (_GOOD, _GOOD_V2) or (kind == _TRUNCATED and not good_only):
            return i
    return n


_GOOD, _GOOD_V2, _UNKNOWN, _TRUNCATED, _BAD = range(5)


def _frame(data: mmap.mmap, i: int, n: int) -> tuple[int, int]:
    """What the record at `i` is, and where it ends: (kind, end offset).

    _GOOD is a MAVLink 1 record, _GOOD_V2 a MAVLink 2 one (the fast loop takes
    those itself), _UNKNOWN a well-framed packet of an unknown message id.
    """
    p = i + STAMP_LEN
    if p >= n:
        return _TRUNCATED, n  # cut inside the time stamp, or right after it
    magic = data[p]
    if magic == MAGIC_V2:
        if p + _V2_HEADER > n:
            return _TRUNCATED, n
        mlen, iflags = data[p + 1], data[p + 2]
        if iflags & ~_IFLAG_SIGNED:
            return _BAD, p
        crc_end = p + _V2_HEADER + mlen
        end = crc_end + 2 + (_SIGNATURE if iflags & _IFLAG_SIGNED else 0)
        if end > n:
            return _TRUNCATED, n
        msgid = data[p + 7] | data[p + 8] << 8 | data[p + 9] << 16
        if msgid not in SPECS:
            return _UNKNOWN, end
        good = _crc(data[p + 1 : crc_end] + _CRC_EXTRA[msgid]) == _u16(data, crc_end)
        return (_GOOD_V2, end) if good else (_BAD, p)
    if magic == MAGIC_V1:
        if p + _V1_HEADER > n:
            return _TRUNCATED, n
        mlen = data[p + 1]
        crc_end = p + _V1_HEADER + mlen
        end = crc_end + 2
        if end > n:
            return _TRUNCATED, n
        msgid = data[p + 5]
        if msgid not in SPECS:
            return _UNKNOWN, end
        good = _crc(data[p + 1 : crc_end] + _CRC_EXTRA[msgid]) == _u16(data, crc_end)
        return (_GOOD, end) if good else (_BAD, p)
    return _BAD, p


def _next_is_good(data: mmap.mmap, i: int, n: int) -> bool:
    """Whether a good record (or the end of the log) follows: an unknown id is trusted
    only when framing it lands on the next record."""
    return i >= n or _frame(data, i, n)[0] in (_GOOD, _GOOD_V2, _TRUNCATED)


def _v1_packet(data: mmap.mmap, p: int, end: int) -> RawPacket:
    spec = SPECS[data[p + 5]]
    payload = data[p + _V1_HEADER : end - 2]
    size = spec.payload.size
    payload = payload[:size] if len(payload) > size else payload.ljust(size, b"\0")
    return RawPacket(spec, data[p + 2], data[p + 3], data[p + 4], payload, data[p:end], False)


def _truncated(stats: ReadStats, i: int, n: int) -> None:
    stats.truncated_tail_bytes = n - i
    stats.note_once(
        "truncated", f"byte {i}: the last record is cut short ({n - i} byte(s)), dropped"
    )


def _u16(data: mmap.mmap, at: int) -> int:
    return data[at] | data[at + 1] << 8


def _plausible(stamp_usec: int, last_usec: int | None) -> bool:
    if last_usec is None:
        return _PLAUSIBLE_USEC[0] <= stamp_usec <= _PLAUSIBLE_USEC[1]
    return abs(stamp_usec - last_usec) <= _RESYNC_WINDOW_USEC
