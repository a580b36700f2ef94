"""A log read once and understood: its index, who is who, its timeline, its vehicle.

What every use of replay starts from (`--to`, `--report`, the plain summary,
and the re-run to come), and the summary every one of them prints.
"""

from __future__ import annotations

from collections.abc import Callable, Collection
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from autopilot.replay import origins as origins_module
from autopilot.replay import timeline as timeline_module
from autopilot.replay.index import LogIndex, index_log
from autopilot.replay.logged import LOGGED_TYPES, LoggedVehicle, gather
from autopilot.replay.origins import Origins, source_name
from autopilot.replay.reader import TlogReader
from autopilot.replay.timeline import Timeline
from autopilot.tlog_sidecars import RecordLinks, SidecarError, StartRecord, read_links, read_start


@dataclass(frozen=True)
class LoadedLog:
    path: Path
    index: LogIndex
    origins: Origins
    timeline: Timeline
    vehicle: LoggedVehicle
    start: StartRecord | None = None  # our logs' NAME.start.json: what the run started with
    links: RecordLinks | None = None  # our logs' NAME.links: each record's link and way
    sidecar_notes: tuple[str, ...] = ()  # why a sidecar beside the log was not used (in part)

    def summary(self) -> dict[str, Any]:
        """The facts of the log, the keys of replay's JSON that every mode prints."""
        stats = self.index.stats
        o = self.origins
        return {
            "log": str(self.path),
            "messages": stats.records,
            "bad_data": stats.bad_data,
            "bad_data_bytes": stats.bad_data_bytes,
            "mavlink1": stats.mavlink1,
            "unknown_id": stats.unknown_id,
            "truncated_tail_bytes": stats.truncated_tail_bytes,
            "log_duration_s": round(self.timeline.duration_s, 3),
            "clock": self.timeline.clock,
            "clock_reason": self.timeline.reason,
            "vehicle": None if o.vehicle is None else source_name(o.vehicle),
            "ground_stations": [source_name(s) for s in o.ground_stations],
            "simulators": [source_name(s) for s in o.simulators],
            "to_ground_station": int(o.to_ground_station.sum()),
            "not_to_ground_station": o.skipped(),
            "types": self.index.counts_by_type(),
            "sidecars": {
                "start": None if self.start is None else self.start.path.name,
                "links": None if self.links is None else int(self.links.aligned),
            },
            "notes": [*stats.notes, *self.sidecar_notes],
        }


def load(
    path: str | Path,
    decode_types: Collection[str] = LOGGED_TYPES,
    progress: Callable[[int], None] | None = None,
) -> LoadedLog:
    """Open and index `path` (LogError, one line, when it is not a usable log)."""
    reader = TlogReader(path)
    index = index_log(reader, tuple(dict.fromkeys((*LOGGED_TYPES, *decode_types))), progress)
    notes: list[str] = []
    start: StartRecord | None = None
    links: RecordLinks | None = None
    try:
        start = read_start(reader.path)
    except SidecarError as exc:
        notes.append(f"start record not used: {exc}")
    try:
        links = read_links(reader.path, index.last_bytes)
    except SidecarError as exc:
        notes.append(f"links sidecar not used: {exc}")
    if links is not None and links.note:
        notes.append(links.note)
    origins = origins_module.classify(index, links, start)
    timeline = timeline_module.build(index, origins.vehicle)
    vehicle = gather(index, origins.vehicle)
    return LoadedLog(reader.path, index, origins, timeline, vehicle, start, links, tuple(notes))
