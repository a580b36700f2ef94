"""Who sent each packet of a log: the vehicle, a ground station, or the simulator's link.

A tlog holds every packet in and out of every link, so played back to a ground
station as it stands it would echo that station's own traffic (the recorded
station's heartbeats, parameter sets, mission uploads) and show it the
simulator's sensor frames, which no ground station sees live. This module tells
them apart from the log itself:

- a ground station is a source whose HEARTBEAT says MAV_TYPE_GCS, or one that
  sends no heartbeat from a system id of 240 and up (MAVProxy, QGroundControl
  and Mission Planner use 255, MAVSDK 245, ArduPilot's autotest 250);
- the vehicle is the source with the most heartbeats from a real autopilot
  (not MAV_AUTOPILOT_INVALID, not a ground station);
- simulator-link traffic is the HIL family, and RPM from a source that also
  sends HIL_SENSOR (our simulator and our autopilot share 1/1 in older logs; a
  source that sends HIL_SENSOR and no heartbeat is the simulator altogether);
- the vehicle's replies to the recorded ground station (acknowledgements,
  mission and parameter transfers, MAVFTP, timesync) are a conversation the new
  station never started: replay's own responder answers it instead;
- commands and requests to the vehicle from any other source (a companion
  computer on the vehicle's own system id sends COMMAND_LONG and SET_MODE too)
  are not the vehicle's voice either.

Our own logs since the `.links` sidecar (autopilot/tlog_sidecars.py) say for each
record which link it took and which way: there the roles are facts, not
guesses. A packet received on a ground-station link is the station's; anything
on the simulator's link is the simulator's link; what the vehicle sent on its
first ground-station link is its voice, and the copies of the same telemetry it
sent on its other links (and everything on a flight controller's link) are
`other_links`, never streamed twice. The guesses above stand for the records the
sidecar does not cover.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

from autopilot.replay.index import LogIndex
from autopilot.tlog_sidecars import RecordLinks, StartRecord
from drivers.mavlink import SPECS_BY_NAME

GCS_SYSID_FROM = 240
HIL_MESSAGES = (
    "HIL_SENSOR",
    "HIL_GPS",
    "HIL_STATE",
    "HIL_STATE_QUATERNION",
    "HIL_CONTROLS",
    "HIL_RC_INPUTS_RAW",
    "HIL_ACTUATOR_CONTROLS",
    "HIL_OPTICAL_FLOW",
)
REPLY_MESSAGES = (
    "COMMAND_ACK",
    "MISSION_REQUEST",
    "MISSION_REQUEST_INT",
    "MISSION_ACK",
    "MISSION_COUNT",
    "MISSION_ITEM",
    "MISSION_ITEM_INT",
    "PARAM_VALUE",
    "PARAM_EXT_VALUE",
    "PARAM_EXT_ACK",
    "FILE_TRANSFER_PROTOCOL",
    "TIMESYNC",
    "AUTOPILOT_VERSION",
    "LOG_ENTRY",
    "LOG_DATA",
)


# What a ground station or a companion computer sends a vehicle: never the vehicle's own voice.
REQUEST_MESSAGES = (
    "COMMAND_LONG",
    "COMMAND_INT",
    "SET_MODE",
    "SET_POSITION_TARGET_LOCAL_NED",
    "SET_POSITION_TARGET_GLOBAL_INT",
    "SET_ATTITUDE_TARGET",
    "SET_GPS_GLOBAL_ORIGIN",
    "SET_HOME_POSITION",
    "MANUAL_CONTROL",
    "RC_CHANNELS_OVERRIDE",
    "REQUEST_DATA_STREAM",
    "PARAM_REQUEST_LIST",
    "PARAM_REQUEST_READ",
    "PARAM_SET",
    "MISSION_REQUEST_LIST",
    "MISSION_CLEAR_ALL",
    "MISSION_SET_CURRENT",
    "MISSION_WRITE_PARTIAL_LIST",
    "SETUP_SIGNING",
)


def _ids(names: tuple[str, ...]) -> np.ndarray:
    return np.asarray([SPECS_BY_NAME[n].msgid for n in names], dtype=np.int32)


_HIL_IDS = _ids(HIL_MESSAGES)
_REPLY_IDS = _ids(REPLY_MESSAGES)
_REQUEST_IDS = _ids(REQUEST_MESSAGES)
_HIL_SENSOR = SPECS_BY_NAME["HIL_SENSOR"].msgid
_RPM = SPECS_BY_NAME["RPM"].msgid


def source_name(source: int) -> str:
    return f"{source >> 8}/{source & 0xFF}"


@dataclass(frozen=True)
class Origins:
    """The sources of one log, by role, and which of its records a ground station gets."""

    vehicle: int | None  # sysid << 8 | compid of the vehicle, None if no autopilot heartbeat
    ground_stations: tuple[int, ...]
    simulators: tuple[int, ...]  # sources whose every packet is simulator-link traffic
    from_ground_station: np.ndarray  # bool per record
    simulator_link: np.ndarray  # bool per record
    replies: np.ndarray  # bool per record: the vehicle answering the recorded station
    requests: np.ndarray  # bool per record: commands and requests to the vehicle, from others
    to_ground_station: np.ndarray  # bool per record: what replay streams
    other_links: np.ndarray  # bool per record: on a link the stream leaves out (sidecar only)

    @property
    def vehicle_ids(self) -> tuple[int, int] | None:
        return None if self.vehicle is None else (self.vehicle >> 8, self.vehicle & 0xFF)

    def skipped(self) -> dict[str, int]:
        return {
            "from_ground_station": int(self.from_ground_station.sum()),
            "simulator_link": int((self.simulator_link & ~self.from_ground_station).sum()),
            "replies_to_recorded_station": int(self.replies.sum()),
            "requests_to_vehicle": int(self.requests.sum()),
            "other_links": int(self.other_links.sum()),
        }


def classify(
    index: LogIndex, links: RecordLinks | None = None, start: StartRecord | None = None
) -> Origins:
    """Roles from the heartbeats and the message types each source sent, and from the
    `.links` sidecar where there is one (with the start record's names for its links)."""
    kinds: dict[int, Counter[tuple[int, int]]] = {}
    for _k, hb in index.of("HEARTBEAT"):
        source = hb.get_srcSystem() << 8 | hb.get_srcComponent()
        kinds.setdefault(source, Counter())[(hb.type, hb.autopilot)] += 1
    sources = index.sources
    present = set(np.unique(sources).tolist())
    gcs = {s for s, c in kinds.items() if c.most_common(1)[0][0][0] == mav.MAV_TYPE_GCS}
    gcs |= {s for s in present - set(kinds) if s >> 8 >= GCS_SYSID_FROM}
    candidates = Counter(
        {
            s: sum(c.values())
            for s, c in kinds.items()
            if s not in gcs and c.most_common(1)[0][0][1] != mav.MAV_AUTOPILOT_INVALID
        }
    )
    vehicle = candidates.most_common(1)[0][0] if candidates else None
    sends_hil = set(np.unique(sources[index.msgids == _HIL_SENSOR]).tolist())
    simulators = tuple(sorted(sends_hil - set(kinds)))
    shared = tuple(sorted(sends_hil & set(kinds)))

    from_gcs = np.isin(sources, list(gcs))
    sim = (
        np.isin(index.msgids, _HIL_IDS)
        | np.isin(sources, simulators)
        | (np.isin(sources, shared) & (index.msgids == _RPM))
    )
    other_links = np.zeros(len(sources), dtype=bool)
    if links is not None and start is not None:
        from_gcs, sim, other_links = _by_link(links, start, from_gcs, sim)
    replies = ~from_gcs & ~sim & ~other_links & np.isin(index.msgids, _REPLY_IDS)
    others = np.ones(len(sources), dtype=bool) if vehicle is None else sources != vehicle
    requests = ~from_gcs & ~sim & ~other_links & others & np.isin(index.msgids, _REQUEST_IDS)
    return Origins(
        vehicle=vehicle,
        ground_stations=tuple(sorted(gcs)),
        simulators=simulators,
        from_ground_station=from_gcs,
        simulator_link=sim,
        replies=replies,
        requests=requests,
        to_ground_station=~(from_gcs | sim | replies | requests | other_links),
        other_links=other_links,
    )


def _by_link(
    links: RecordLinks, start: StartRecord, from_gcs: np.ndarray, sim: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The sidecar's facts over the guesses, where it covers a record."""
    names = {link.number: link.name for link in start.links}
    gcs = [n for n, name in names.items() if name.startswith("gcs")]
    first_gcs = min(gcs, key=lambda n: names[n]) if gcs else -2
    on = links.link
    known = on >= 0
    on_gcs = np.isin(on, gcs)
    on_sim = np.isin(on, [n for n, name in names.items() if name == "sim"])
    from_gcs = np.where(known, on_gcs & ~links.sent, from_gcs)
    sim = np.where(known, on_sim, sim)
    other = known & ~on_sim & ~(on_gcs & ~links.sent) & ~(on == first_gcs)
    return from_gcs, sim, other
