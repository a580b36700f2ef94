"""The two files beside a tlog: which link each record took, and what the run started with.

A tlog is a plain sequence of (time stamp, packet) records, and the project
keeps it so: pymavlink, MAVProxy and every ground station read it. What a
replay needs beyond the packets lives beside it, written by autopilot/tlog.py:

`NAME.links` (binary): the 8 bytes `LINKS_MAGIC`, then two bytes per record of
the tlog, in the same order:

- the link: its number (0..126) in the start record's `links` table, plus
  `SENT` (0x80) when the vehicle sent the packet; 0x7F for a record written
  through no named link (direction unknown);
- a check byte: the packet's last byte (a CRC or signature byte), so a reader
  can tell that the two files are still in step (a tlog edited or cut by hand).

`NAME.start.json`: one object, written once when the links are open:

```json
{"format": 1, "tlog": "jetpilot-....tlog", "unix_base_usec": 1761000000000000,
 "params": {"SPD_KP": 0.2, ...},          # every parameter's value at start
 "config": {"links": {...}, "estimator": {...}, "routes": {...}, ...},
 "links": [{"number": 0, "name": "gcs0", "url": "udpout:127.0.0.1:14550"}, ...]}
```

The record stamps of the tlog are `unix_base_usec` + the vehicle clock, so the
vehicle time of any record is its stamp minus the base.

Both are read as hostile (a log may come from anywhere): a file that does not
parse or a value that does not check out is a `SidecarError` with one line.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from drivers.errors import JetpilotError

if TYPE_CHECKING:
    from autopilot.config import AutopilotConfig
    from autopilot.params import Params

LINKS_MAGIC = b"JPLINKS1"
SENT = 0x80
UNKNOWN_LINK = 0x7F
START_FORMAT = 1
NO_LINK = -1  # an aligned record whose link is unknown
_MAGIC_V1 = 0xFE

Ids = tuple[int, int]  # (sysid, compid)


class SidecarError(JetpilotError):
    """A sidecar file that cannot be used; the message says which and why."""


@dataclass(frozen=True)
class LinkInfo:
    number: int
    name: str  # "sim", "gcs0", "gcs1", "fc"
    url: str


def links_path(tlog: Path) -> Path:
    return tlog.with_suffix(".links")


def start_path(tlog: Path) -> Path:
    return tlog.with_suffix(".start.json")


def sender_ids(packet: bytes) -> Ids:
    """(sysid, compid) from a packet's header, MAVLink 1 or 2."""
    if packet[0] == _MAGIC_V1:
        return packet[3], packet[4]
    return packet[5], packet[6]


# --- the start record -------------------------------------------------------------------------


def start_record(
    config: AutopilotConfig,
    params: Params,
    unix_base_usec: int,
    links: Sequence[LinkInfo],
    tlog_name: str,
) -> dict[str, Any]:
    return {
        "format": START_FORMAT,
        "tlog": tlog_name,
        "unix_base_usec": unix_base_usec,
        "params": {name: params[name] for name in params.names},
        "config": {
            "source": config.source,
            "links": dataclasses.asdict(config.links),
            "estimator": dataclasses.asdict(config.estimator),
            "routes": dict(config.routes),
            "dronecan": dataclasses.asdict(config.dronecan),
            "fc": dataclasses.asdict(config.fc),
            "servo": dataclasses.asdict(config.servo),
            "nmea": dataclasses.asdict(config.nmea),
        },
        "links": [dataclasses.asdict(link) for link in links],
    }


@dataclass(frozen=True)
class StartRecord:
    """What a run started with, read back (see the module doc)."""

    path: Path
    unix_base_usec: int
    params: dict[str, float]  # as logged; a replay checks them against its own table
    config: AutopilotConfig
    links: tuple[LinkInfo, ...]

    def link_named(self, name: str) -> LinkInfo | None:
        return next((link for link in self.links if link.name == name), None)


def read_start(tlog: Path) -> StartRecord | None:
    """The start record beside `tlog`, None when there is none (an older or foreign log)."""
    path = start_path(tlog)
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise SidecarError(f"{path}: not a start record ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != START_FORMAT:
        raise SidecarError(f"{path}: not a start record of format {START_FORMAT}")
    try:
        return StartRecord(
            path=path,
            unix_base_usec=_int(data.get("unix_base_usec"), "unix_base_usec"),
            params=_params(data.get("params")),
            config=_config(data.get("config", {})),
            links=_links(data.get("links", [])),
        )
    except JetpilotError as exc:
        raise SidecarError(f"{path}: {exc}") from None


def _int(value: Any, key: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < 1 << 62:
        raise SidecarError(f"{key}: must be a whole number of microseconds, got {value!r}")
    return value


def _params(table: Any) -> dict[str, float]:
    if not isinstance(table, dict):
        raise SidecarError("params: must be an object of NAME: value")
    out: dict[str, float] = {}
    for name, value in table.items():
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise SidecarError(f"params.{name}: must be a number, got {value!r}")
        if not math.isfinite(value):
            raise SidecarError(f"params.{name}: {value} is not a finite number")
        out[str(name)] = float(value)
    return out


def _links(items: Any) -> tuple[LinkInfo, ...]:
    if not isinstance(items, list):
        raise SidecarError("links: must be a list")
    out = []
    for k, item in enumerate(items):
        if not (
            isinstance(item, dict)
            and item.get("number") == k
            and isinstance(item.get("name"), str)
            and isinstance(item.get("url"), str)
        ):
            raise SidecarError(f"links[{k}]: must be {{number: {k}, name, url}}")
        out.append(LinkInfo(k, item["name"], item["url"]))
    return tuple(out)


def _config(table: Any) -> AutopilotConfig:
    from autopilot.config import (
        MEASUREMENT_NAMES,
        ROUTE_SOURCES,
        AutopilotConfig,
        LinkConfig,
    )
    from autopilot.estimation.config import EstimatorConfig
    from drivers.can.settings import DroneCanSettings
    from drivers.fc import FcSettings, ServoSettings
    from drivers.nmea import NmeaSettings
    from drivers.tomlconfig import from_dict

    if not isinstance(table, dict):
        raise SidecarError("config: must be an object")
    routes = table.get("routes", {})
    if not isinstance(routes, Mapping) or not all(
        k in MEASUREMENT_NAMES and v in ROUTE_SOURCES for k, v in routes.items()
    ):
        raise SidecarError(f"config.routes: not a table of measurement: source ({routes!r})")
    source = table.get("source", "start record")
    return AutopilotConfig(
        links=from_dict(LinkConfig, _table(table, "links"), "config.links"),
        estimator=from_dict(EstimatorConfig, _table(table, "estimator"), "config.estimator"),
        routes=dict(routes),
        dronecan=from_dict(DroneCanSettings, _table(table, "dronecan"), "config.dronecan"),
        fc=from_dict(FcSettings, _table(table, "fc"), "config.fc"),
        servo=from_dict(ServoSettings, _table(table, "servo"), "config.servo"),
        nmea=from_dict(NmeaSettings, _table(table, "nmea"), "config.nmea"),
        source=source if isinstance(source, str) else "start record",
    )


def _table(table: dict[str, Any], key: str) -> dict[str, Any]:
    value = table.get(key, {})
    if not isinstance(value, dict):
        raise SidecarError(f"config.{key}: must be an object")
    # JSON has no tuples: the config's tuple fields come back from lists (from_dict converts).
    return value


# --- the links ------------------------------------------------------------------------------


@dataclass(frozen=True)
class RecordLinks:
    """Per record of a log: its link number (NO_LINK when unknown) and whether we sent it."""

    link: np.ndarray  # int16
    sent: np.ndarray  # bool
    aligned: int  # records the sidecar covered and checked
    note: str  # "" when every record was covered and in step


def read_links(tlog: Path, last_bytes: np.ndarray) -> RecordLinks | None:
    """The `.links` sidecar of `tlog` aligned with its records, None when there is none.

    `last_bytes` holds each record's last byte as the reader read it. The sidecar is used
    up to the first record whose check byte disagrees (a log cut or edited by hand, or a
    record the reader skipped): from there on every link is unknown, and `note` says so.
    """
    path = links_path(tlog)
    if not path.exists():
        return None
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise SidecarError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    if not data.startswith(LINKS_MAGIC):
        raise SidecarError(f"{path}: not a links sidecar (no {LINKS_MAGIC.decode()} header)")
    pairs = np.frombuffer(data, dtype=np.uint8, offset=len(LINKS_MAGIC))
    pairs = pairs[: len(pairs) // 2 * 2].reshape(-1, 2)
    records = len(last_bytes)
    n = min(records, len(pairs))
    mismatch = np.flatnonzero(pairs[:n, 1] != last_bytes[:n])
    aligned = int(mismatch[0]) if len(mismatch) else n
    marks = pairs[:aligned, 0].astype(np.int16)
    link = np.full(records, NO_LINK, dtype=np.int16)
    sent = np.zeros(records, dtype=bool)
    known = (marks & UNKNOWN_LINK) != UNKNOWN_LINK
    link[:aligned] = np.where(known, marks & UNKNOWN_LINK, NO_LINK)
    sent[:aligned] = known & (marks & SENT != 0)
    note = ""
    if aligned < records:
        why = "out of step with the log" if len(mismatch) else "shorter than the log"
        note = (
            f"{path.name}: {why} from record {aligned} of {records}; "
            "the links of the rest are unknown"
        )
    return RecordLinks(link, sent, aligned, note)
