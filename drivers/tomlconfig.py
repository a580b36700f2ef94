"""Typed TOML configuration: frozen dataclasses, validated once at load.

A config class is a frozen dataclass whose fields are floats, ints, bools,
strings or nested config dataclasses. A field may carry bounds in its metadata
(`bounded(0.0, lo=0.0)`); the loader checks types and bounds and names the
offending key in a one-line `ConfigError`. Unknown keys are errors too, so a
typo never silently falls back to a default.

Shared by the simulator and the autopilot, which may not import each other.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import typing
from pathlib import Path
from typing import Any, TypeVar

from drivers.errors import JetpilotError

T = TypeVar("T")


class ConfigError(JetpilotError, ValueError):
    """A config file or value that cannot be used; the message is one line."""


def bounded(
    default: float,
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    unit: str = "",
    doc: str = "",
) -> Any:
    """A dataclass field with a default, inclusive (or open-below) bounds, a unit and a doc."""
    return dataclasses.field(
        default=default,
        metadata={"lo": lo, "hi": hi, "lo_open": lo_open, "unit": unit, "doc": doc},
    )


def read_toml(path: str | Path) -> dict[str, Any]:
    """Parse a TOML file, turning every failure into a one-line ConfigError."""
    p = Path(path)
    try:
        with p.open("rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such file") from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: invalid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{p}: not UTF-8 text (byte {exc.start}): is it a TOML file?") from None
    except RecursionError:
        # tomllib parses nested arrays and tables by recursion: thousands of '[' exhaust it.
        raise ConfigError(f"{p}: invalid TOML: nested too deeply") from None


def from_dict(cls: type[T], data: dict[str, Any], where: str = "") -> T:
    """Build config dataclass `cls` from a parsed TOML table, validating every key."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where or 'config'}: must be a table")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"{_key(where, unknown[0])}: unknown key")
    values: dict[str, Any] = {}
    for name, field in fields.items():
        if name not in data:
            continue
        key = _key(where, name)
        values[name] = _convert(hints[name], data[name], key, field.metadata)
    try:
        return cls(**values)
    except TypeError as exc:  # a required field without a default was missing
        raise ConfigError(f"{where or cls.__name__}: {exc}") from None


def load(cls: type[T], path: str | Path, section: str | None = None) -> T:
    """Read `path` and build `cls` from it (or from its table `section`)."""
    data = read_toml(path)
    if section is not None:
        data = data.get(section, {})
    try:
        return from_dict(cls, data, section or "")
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def _key(where: str, name: str) -> str:
    return f"{where}.{name}" if where else name


def _convert(hint: Any, value: Any, key: str, meta: Any) -> Any:
    if dataclasses.is_dataclass(hint):
        return from_dict(hint, value, key)  # type: ignore[arg-type]
    origin = typing.get_origin(hint)
    if origin is tuple:
        (item_type, *_rest) = typing.get_args(hint)
        if not isinstance(value, list):
            raise ConfigError(f"{key}: must be an array, got {value!r}")
        return tuple(_convert(item_type, v, f"{key}[{i}]", {}) for i, v in enumerate(value))
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: must be true or false, got {value!r}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: must be an integer, got {value!r}")
        _check_bounds(value, key, meta)
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{key}: must be a number, got {value!r}")
        number = float(value)
        if not math.isfinite(number):
            raise ConfigError(f"{key}: must be finite, got {value!r}")
        _check_bounds(number, key, meta)
        return number
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: must be a string, got {value!r}")
        return value
    raise TypeError(f"unsupported config field type {hint!r} for {key}")


def _check_bounds(value: float | int, key: str, meta: Any) -> None:
    lo, hi = meta.get("lo"), meta.get("hi")
    unit = f" {meta['unit']}" if meta.get("unit") else ""
    if lo is not None and (value <= lo if meta.get("lo_open") else value < lo):
        relation = ">" if meta.get("lo_open") else ">="
        raise ConfigError(f"{key}: must be {relation} {lo}{unit}, got {value}")
    if hi is not None and value > hi:
        raise ConfigError(f"{key}: must be <= {hi}{unit}, got {value}")


def markdown_tables(cls: type[Any], heading: str = "###") -> str:
    """Every key of config class `cls` as Markdown: a table per nested table (section).

    For the documentation (docs/configs.md, `python docs/update.py`): each key's default,
    bounds, unit and doc, straight from the fields, so the page cannot drift from the code.
    """
    out: list[str] = []
    hints = typing.get_type_hints(cls)
    plain = []
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        if dataclasses.is_dataclass(hint):
            out.append(f"{heading} [{f.name}]\n\n{_key_table(hint)}")
        else:
            plain.append(f)
    if plain:
        out.insert(0, _key_table(cls, [f.name for f in plain]))
    return "\n\n".join(out)


def _key_table(cls: Any, names: list[str] | None = None) -> str:
    rows = ["| key | default | range | unit | notes |", "|---|---|---|---|---|"]
    for f in dataclasses.fields(cls):
        if names is not None and f.name not in names:
            continue
        meta = f.metadata
        if f.default is not dataclasses.MISSING:
            default: Any = f.default
        elif f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        else:
            default = "(required)"
        lo, hi = meta.get("lo"), meta.get("hi")
        opening = ">" if meta.get("lo_open") else ">="
        if lo is not None and hi is not None:
            span = f"{lo:g} .. {hi:g}" + (f" ({lo:g} excluded)" if meta.get("lo_open") else "")
        elif lo is not None:
            span = f"{opening} {lo:g}"
        else:
            span = "" if hi is None else f"<= {hi:g}"
        shown = _toml_value(default)
        rows.append(f"| `{f.name}` | {shown} | {span} | {meta.get('unit', '')} | "
                    f"{meta.get('doc', '')} |")  # fmt: skip
    return "\n".join(rows)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'`"{value}"`'
    if isinstance(value, tuple | list):
        return "`[" + ", ".join(_toml_value(v).strip("`") for v in value) + "]`"
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)
