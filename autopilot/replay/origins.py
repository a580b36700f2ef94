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
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

from autopilot.replay.index import LogIndex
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

    @property
    def vehicle_ids(self) -> tuple[int, int] | None:
        return None if self.vehicle is None else (self.vehicle >> 8, self.vehicle & 0xFF)

    def skipped(self) -> dict[str, int]:
        return {
            "from_ground_station": int(self.from_ground_station.sum()),
            "simulator_link": int((self.simulator_link & ~self.from_ground_station).sum()),
            "replies_to_recorded_station": int(self.replies.sum()),
            "requests_to_vehicle": int(self.requests.sum()),
        }


def classify(index: LogIndex) -> Origins:
    """Roles from the heartbeats and the message types each source sent."""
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
    replies = ~from_gcs & ~sim & np.isin(index.msgids, _REPLY_IDS)
    others = np.ones(len(sources), dtype=bool) if vehicle is None else sources != vehicle
    requests = ~from_gcs & ~sim & others & np.isin(index.msgids, _REQUEST_IDS)
    return Origins(
        vehicle=vehicle,
        ground_stations=tuple(sorted(gcs)),
        simulators=simulators,
        from_ground_station=from_gcs,
        simulator_link=sim,
        replies=replies,
        requests=requests,
        to_ground_station=~(from_gcs | sim | replies | requests),
    )
