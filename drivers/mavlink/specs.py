"""Prebuilt wire layouts of the MAVLink 2 messages of the ardupilotmega dialect.

pymavlink's generated classes know their layout (`unpacker`, `orders`,
`lengths`, `crc_extra`) but spend most of their time rebuilding headers and
walking field lists on every packet. A `MessageSpec` derives everything that
does not change between packets once, so packing and unpacking a message is one
`struct` call plus a CRC.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass
from operator import attrgetter
from typing import Any, TypeAlias

from pymavlink.dialects.v20 import ardupilotmega as dialect

# pymavlink ships no type information: its message objects are Any to mypy.
MAVLinkMessage: TypeAlias = Any


@dataclass(frozen=True, slots=True)
class MessageSpec:
    """How one message type lies on the wire.

    `payload` packs the fields in wire order (sizes descending, extensions
    last), arrays flattened. `args` tells, for each constructor argument of the
    pymavlink class (XML order), the slice of the unpacked tuple it comes from.
    """

    msgid: int
    name: str
    crc_extra: int
    payload: struct.Struct
    msg_class: type[Any]
    args: tuple[tuple[int, int], ...]  # (start, count) into the unpacked tuple; count>1 = array
    bytes_args: tuple[int, ...]  # constructor arguments that are char arrays
    simple: bool  # no arrays and no strings: the unpacked tuple reorders directly
    order: tuple[int, ...]  # for simple messages: constructor argument i is unpacked[order[i]]
    wire_values: Callable[[Any], tuple[Any, ...]]  # a simple message object's fields, wire order

    @property
    def size(self) -> int:
        return self.payload.size

    def unpack_args(self, payload: bytes) -> list[Any]:
        """Constructor arguments of the pymavlink class from a zero-padded payload."""
        values = self.payload.unpack(payload)
        if self.simple:
            return [values[i] for i in self.order]
        args: list[Any] = []
        for start, count in self.args:
            args.append(values[start] if count == 1 else list(values[start : start + count]))
        for i in self.bytes_args:
            args[i] = args[i].rstrip(b"\x00")
        return args


def _build(msg_class: type[Any]) -> MessageSpec:
    lengths = list(msg_class.lengths)
    starts = [sum(lengths[:j]) for j in range(len(lengths))]
    args = tuple((starts[j], lengths[j]) for j in msg_class.orders)
    wire_types = [
        msg_class.fieldtypes[msg_class.fieldnames.index(n)] for n in msg_class.ordered_fieldnames
    ]
    char_wire = {
        j for j, t in enumerate(wire_types) if t == "char" and msg_class.array_lengths[j] > 0
    }
    bytes_args = tuple(i for i, j in enumerate(msg_class.orders) if j in char_wire)
    simple = not bytes_args and all(n == 1 for n in lengths)
    names = list(msg_class.ordered_fieldnames)
    # attrgetter of one name returns the bare value, of several a tuple.
    getter = attrgetter(*names) if len(names) > 1 else lambda m, n=names[0]: (getattr(m, n),)
    return MessageSpec(
        msgid=msg_class.id,
        name=msg_class.msgname,
        crc_extra=msg_class.crc_extra,
        payload=msg_class.unpacker,
        msg_class=msg_class,
        args=args,
        bytes_args=bytes_args,
        simple=simple,
        order=tuple(start for start, _count in args),
        wire_values=getter,
    )


SPECS: dict[int, MessageSpec] = {msgid: _build(cls) for msgid, cls in dialect.mavlink_map.items()}
SPECS_BY_NAME: dict[str, MessageSpec] = {spec.name: spec for spec in SPECS.values()}


def spec(name: str) -> MessageSpec:
    """The spec of message `name` (e.g. "HIL_SENSOR"); KeyError if the dialect lacks it."""
    return SPECS_BY_NAME[name]
