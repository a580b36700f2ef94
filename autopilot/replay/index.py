"""One pass over a log, kept as arrays: what every use of a replay needs to know up front.

Streaming needs each record's time and origin before it sends the first one
(is the log's clock compressed? which system is the ground station?); a report
needs a few message types decoded and everything else counted. `index_log`
reads the log once and keeps, per record, its time stamp, message id, source
and the vehicle clock it carries (`time_boot_ms` or `time_usec`, read straight
from the payload without decoding it), plus the decoded messages of the types
asked for. Record k of the index is record k of every later pass over the
same file.
"""

from __future__ import annotations

import re
import struct
from collections.abc import Callable, Collection
from dataclasses import dataclass, field

import numpy as np

from autopilot.replay.reader import ReadStats, TlogReader, decode, message_ids
from drivers.mavlink import SPECS, SPECS_BY_NAME, MAVLinkMessage, MessageSpec

# Messages whose `time_usec` counts from the sender's boot (others may carry Unix time).
BOOT_USEC_MESSAGES = (
    "HIL_SENSOR",
    "HIL_GPS",
    "HIL_STATE_QUATERNION",
    "HIL_ACTUATOR_CONTROLS",
    "RAW_IMU",
    "HIGHRES_IMU",
)
NO_TIME = -1
_TOKEN = re.compile(r"(\d*)([a-zA-Z?])")


def field_offset(spec: MessageSpec, name: str) -> int | None:
    """The byte offset of scalar field `name` in the (zero-padded) payload, None if absent."""
    cls = spec.msg_class
    tokens = _TOKEN.findall(spec.payload.format.lstrip("<"))
    if name not in cls.ordered_fieldnames or len(tokens) != len(cls.ordered_fieldnames):
        return None
    j = list(cls.ordered_fieldnames).index(name)
    return struct.calcsize("<" + "".join(count + code for count, code in tokens[:j]))


def _offsets(field_name: str, names: Collection[str] | None = None) -> dict[int, int]:
    """msgid -> payload offset of `field_name`, for every message that has it (or `names`)."""
    specs = SPECS.values() if names is None else [SPECS_BY_NAME[n] for n in names]
    table = {}
    for spec in specs:
        offset = field_offset(spec, field_name)
        if offset is not None:
            table[spec.msgid] = offset
    return table


BOOT_MS_OFFSETS = _offsets("time_boot_ms")
BOOT_USEC_OFFSETS = _offsets("time_usec", BOOT_USEC_MESSAGES)
_U32 = struct.Struct("<I").unpack_from
_U64 = struct.Struct("<Q").unpack_from
_MAX_USEC = 1 << 62  # beyond any real time; keeps hostile uint64 values inside int64
_MISSING_U64 = (1 << 64) - 1  # stands for NO_TIME while the values are still uint64


def _int64(values: list[int], missing: bool = False) -> np.ndarray:
    """uint64 values as int64, clamped to _MAX_USEC; with `missing`, _MISSING_U64 is NO_TIME."""
    raw = np.asarray(values, dtype=np.uint64)
    out = np.minimum(raw, _MAX_USEC).astype(np.int64)
    if missing:
        out[raw == _MISSING_U64] = NO_TIME
    return out


@dataclass
class LogIndex:
    """Per-record arrays of one log (index k = the k-th record of every pass)."""

    reader: TlogReader
    stats: ReadStats
    stamps_usec: np.ndarray  # int64, the record time stamps
    msgids: np.ndarray  # int32
    sources: np.ndarray  # int32, sysid << 8 | compid
    boot_ms: np.ndarray  # int64, the packet's time_boot_ms, NO_TIME when it has none
    boot_usec: np.ndarray  # int64, the packet's time-since-boot time_usec, NO_TIME if none
    last_bytes: np.ndarray  # uint8, each packet's last byte (checks the .links sidecar)
    messages: dict[str, list[tuple[int, MAVLinkMessage]]] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.stamps_usec)

    def of(self, name: str) -> list[tuple[int, MAVLinkMessage]]:
        """(record index, message) of type `name`, when it was asked for; else empty."""
        return self.messages.get(name, [])

    def counts_by_type(self) -> dict[str, int]:
        ids, counts = np.unique(self.msgids, return_counts=True)
        return {SPECS[int(i)].name: int(c) for i, c in zip(ids, counts, strict=True)}


def index_log(
    reader: TlogReader,
    decode_types: Collection[str] = (),
    progress: Callable[[int], None] | None = None,
) -> LogIndex:
    """Read `reader` once; decode only `decode_types`.

    `progress(bytes_read)` is called every 4096 records and once at the end (with the
    file's size: the bytes of bad stretches count too).
    """
    wanted = message_ids(decode_types)
    messages: dict[str, list[tuple[int, MAVLinkMessage]]] = {name: [] for name in decode_types}
    stamps: list[int] = []
    msgids: list[int] = []
    sources: list[int] = []
    boot_ms: list[int] = []
    boot_usec: list[int] = []
    last_bytes: list[int] = []
    boot_ms_at, boot_usec_at, u32, u64 = BOOT_MS_OFFSETS, BOOT_USEC_OFFSETS, _U32, _U64
    done = 0
    for k, (stamp, raw) in enumerate(reader):
        msgid = raw.spec.msgid
        stamps.append(stamp)
        msgids.append(msgid)
        sources.append(raw.sysid << 8 | raw.compid)
        at = boot_ms_at.get(msgid)
        boot_ms.append(NO_TIME if at is None else u32(raw.payload, at)[0])
        at = boot_usec_at.get(msgid)
        boot_usec.append(_MISSING_U64 if at is None else u64(raw.payload, at)[0])
        last_bytes.append(raw.buf[-1])
        if msgid in wanted:
            messages[raw.spec.name].append((k, decode(raw)))
        if progress is not None:
            done += len(raw.buf) + 8
            if not k & 4095:
                progress(done)
    if progress is not None:
        progress(reader.stats.file_bytes)
    return LogIndex(
        reader=reader,
        stats=reader.stats,
        stamps_usec=_int64(stamps),
        msgids=np.asarray(msgids, dtype=np.int32),
        sources=np.asarray(sources, dtype=np.int32),
        boot_ms=np.asarray(boot_ms, dtype=np.int64),
        boot_usec=_int64(boot_usec, missing=True),
        last_bytes=np.asarray(last_bytes, dtype=np.uint8),
        messages=messages,
    )
