"""Checking one field of an incoming message: type, NaN, infinities, range.

The checkers of `inbound.py` are written as straight lines of these calls; the
first bad field raises `Bad`, which `checked()` turns into a `Refusal`, so a
checker never returns a half-checked value. Parsed packets always carry the
wire types (int, float, bytes), but a message can also be built in-process (a
test, a replay), so types are checked too: `True` is not an integer here and a
string is not a number.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

from autopilot.mission_items import MISSION_INVALID

T = TypeVar("T")


@dataclass(frozen=True, slots=True)
class Refusal:
    """A message refused at the edge: what it was, a stable reason key and one line for people.

    `reason` is `field:kind` ("param1:inf", "x:range", "WP_RADIUS:range") or a
    word for the sender ("sysid"): the key of the counters and of "said once".
    `mission_error` is the MAV_MISSION_RESULT a mission message's NAK carries.
    """

    message: str
    reason: str
    text: str
    mission_error: int = MISSION_INVALID


class Bad(Exception):
    """Raised by a field check; `checked()` makes it a Refusal. Never escapes this layer."""

    def __init__(
        self,
        field: str,
        kind: str,
        text: str,
        *,
        mission_error: int = MISSION_INVALID,
        prefix: str | None = None,
    ) -> None:
        super().__init__(text)
        self.field = field
        self.kind = kind
        self.text = text
        self.mission_error = mission_error
        self.prefix = prefix  # None: "<MESSAGE> refused"; "": the text stands alone


def checked(name: str, check: Callable[[], T]) -> T | Refusal:
    """Run one message's checker: its value, or the refusal of its first bad field."""
    try:
        return check()
    except Bad as bad:
        prefix = f"{name} refused" if bad.prefix is None else bad.prefix
        text = f"{prefix}: {bad.text}" if prefix else bad.text
        return Refusal(name, f"{bad.field}:{bad.kind}", text, bad.mission_error)


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def uint(msg: Any, field: str, bits: int, **kw: Any) -> int:
    """An unsigned integer field of `bits` bits."""
    return integer(getattr(msg, field, None), field, 0, (1 << bits) - 1, **kw)


def sint(msg: Any, field: str, bits: int, **kw: Any) -> int:
    """A signed integer field of `bits` bits."""
    half = 1 << (bits - 1)
    return integer(getattr(msg, field, None), field, -half, half - 1, **kw)


def integer(value: Any, field: str, lo: int, hi: int, **kw: Any) -> int:
    if not _is_int(value):
        raise Bad(field, "type", f"{field} {value!r} is not an integer", **kw)
    if not lo <= value <= hi:
        raise Bad(field, "range", f"{field} {value} outside {lo}..{hi}", **kw)
    return int(value)


def real(
    value: Any,
    field: str,
    lo: float = -math.inf,
    hi: float = math.inf,
    *,
    nan: bool = False,
    unit: str = "",
    **kw: Any,
) -> float:
    """A number: never an infinity; NaN only when `nan` (MAVLink's "not set"); within lo..hi."""
    if not (_is_int(value) or isinstance(value, float)):
        raise Bad(field, "type", f"{field} {value!r} is not a number", **kw)
    number = float(value)
    if math.isnan(number):
        if nan:
            return number
        raise Bad(field, "nan", f"{field} is NaN", **kw)
    if math.isinf(number):
        raise Bad(field, "inf", f"{field} is {number}", **kw)
    if not lo <= number <= hi:
        suffix = f" {unit}" if unit else ""
        raise Bad(field, "range", f"{field} {number:g}{suffix} outside {lo:g}..{hi:g}", **kw)
    return number


def whole(value: Any, field: str, lo: int, hi: int, **kw: Any) -> int:
    """A float field (a command parameter) that must hold a whole number within lo..hi."""
    number = real(value, field, lo, hi, **kw)
    if number != int(number):
        raise Bad(field, "fraction", f"{field} {number:g} is not a whole number", **kw)
    return int(number)


def one_of(value: Any, field: str, allowed: tuple[float, ...], **kw: Any) -> float:
    number = real(value, field, **kw)
    if number not in allowed:
        shown = ", ".join(f"{a:g}" for a in allowed)
        raise Bad(field, "value", f"{field} {number:g} is not one of {shown}", **kw)
    return number


def chars(msg: Any, field: str, size: int) -> str:
    """A char[size] field: printable ASCII up to the first NUL (a full-length one has none)."""
    value = getattr(msg, field, None)
    if isinstance(value, str):
        value = value.encode("latin-1", errors="replace")
    if not isinstance(value, bytes | bytearray):
        raise Bad(field, "type", f"{field} {value!r} is not text")
    text = bytes(value).split(b"\x00", 1)[0]
    if len(text) > size:
        raise Bad(field, "range", f"{field} longer than {size} characters")
    if not all(0x20 < byte < 0x7F for byte in text):
        raise Bad(field, "text", f"{field} {text!r} is not printable ASCII")
    return text.decode("ascii")


def payload(msg: Any, field: str, size: int) -> bytes:
    """A uint8[size] array."""
    value = getattr(msg, field, None)
    if isinstance(value, bytes | bytearray) and len(value) == size:
        return bytes(value)
    if not (isinstance(value, list | tuple) and len(value) == size):
        raise Bad(field, "type", f"{field} is not {size} bytes")
    if not all(_is_int(byte) and 0 <= byte <= 255 for byte in value):
        raise Bad(field, "range", f"{field} holds a value outside 0..255")
    return bytes(value)
