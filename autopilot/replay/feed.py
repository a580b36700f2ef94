"""What a re-run feeds the vehicle from a log, record by record, and what it checks against.

Every record of a log is one of:

- `SENSOR`: a sensor message the vehicle was fed: our simulator's frames
  (HIL_SENSOR, HIL_GPS, RPM and the truth it sends beside them) or a flight
  controller's telemetry (RAW_IMU, SCALED_IMU/2/3, HIGHRES_IMU, GPS_RAW_INT, ...);
- `STATION`: a ground station's packet to the vehicle, with the link it came on;
- `ANSWER`: the vehicle's own HIL_ACTUATOR_CONTROLS to the simulator, the logged
  output a re-run's output is compared with;
- `OTHER`: everything else (the vehicle's telemetry, its replies).

Our logs with a `.links` sidecar say this outright (autopilot/tlog_sidecars.py).
Older logs of ours and other people's logs are told apart by their ids and
message types (autopilot/replay/origins.py): our simulator is 1/51 (1/1 in logs
before it had its own component, where its HIL messages and RPM still say it),
and a flight controller's log is the vehicle's own telemetry.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from autopilot.replay.load import LoadedLog
from autopilot.replay.reader import LogError
from drivers.mavlink import SPECS_BY_NAME

OTHER, SENSOR, STATION, ANSWER = 0, 1, 2, 3
HIL = "hil"
FC = "fc"

_SIM_IN = ("HIL_SENSOR", "HIL_GPS", "RPM", "HIL_STATE_QUATERNION")
FC_IMUS = ("RAW_IMU", "SCALED_IMU", "SCALED_IMU2", "SCALED_IMU3", "HIGHRES_IMU")
FC_GPS = ("GPS_RAW_INT", "GPS2_RAW")
FC_OTHERS = ("SCALED_PRESSURE", "RPM", "SYS_STATUS", "BATTERY_STATUS")


def _ids(*names: str) -> list[int]:
    return [SPECS_BY_NAME[name].msgid for name in names]


_HIL_SENSOR = SPECS_BY_NAME["HIL_SENSOR"].msgid
_ANSWER = SPECS_BY_NAME["HIL_ACTUATOR_CONTROLS"].msgid


@dataclass(frozen=True)
class Feed:
    kind: str  # HIL or FC
    roles: np.ndarray  # int8 per record: OTHER, SENSOR, STATION, ANSWER
    station_link: np.ndarray  # int16 per record: the ground-station link index of STATION
    stations: tuple[int, ...]  # the ground-station link indices that occur
    how: str  # one line: how the records were told apart
    fc_source: tuple[int, int] | None = None  # FC: (sysid, compid) of the flight controller
    imu_message: str = ""  # FC: the IMU (and compass) message fed
    gps_message: str = ""  # FC: the GPS message fed


def plan(log: LoadedLog) -> Feed:
    """The roles of `log`'s records; LogError when it holds no sensor message to re-run."""
    index, origins = log.index, log.origins
    n = len(index)
    roles = np.zeros(n, dtype=np.int8)
    station_link = np.full(n, -1, dtype=np.int16)
    msgids, sources = index.msgids, index.sources
    links, start = log.links, log.start
    names = {} if start is None else {link.number: link.name for link in start.links}
    if links is not None and names:
        on, sent = links.link, links.sent
        sim = [k for k, name in names.items() if name == "sim"]
        fc = [k for k, name in names.items() if name == "fc"]
        sim_in = np.isin(on, sim) & ~sent
        answers = np.isin(on, sim) & sent & (msgids == _ANSWER)
        fc_in = np.isin(on, fc) & ~sent
        for number, name in names.items():
            if name.startswith("gcs") and name[3:].isdigit():
                mine = (on == number) & ~sent
                roles[mine] = STATION
                station_link[mine] = int(name[3:])
        how = f"by the links sidecar ({log.links.aligned if log.links else 0} records)"
        unknown = on < 0
        if unknown.any():
            how += f"; {int(unknown.sum())} record(s) past it by their ids"
            sim_in |= unknown & origins.simulator_link & np.isin(msgids, _ids(*_SIM_IN))
            answers |= unknown & _answers_by_ids(log)
            from_gcs = unknown & origins.from_ground_station
            roles[from_gcs] = STATION
            station_link[from_gcs] = 0
    else:
        sim_in = origins.simulator_link & np.isin(msgids, _ids(*_SIM_IN))
        answers = _answers_by_ids(log)
        fc_in = np.zeros(n, dtype=bool)
        roles[origins.from_ground_station] = STATION
        station_link[origins.from_ground_station] = 0
        how = "by their ids (no links sidecar)"
    if (sim_in & (msgids == _HIL_SENSOR)).any():
        roles[sim_in] = SENSOR
        roles[answers] = ANSWER
        return _feed(HIL, roles, station_link, how)
    if not fc_in.any() and origins.vehicle is not None:
        fc_in = sources == origins.vehicle  # a flight controller's own log: it is the vehicle
    imu = _first_present(index.msgids[fc_in], FC_IMUS)
    gps = _first_present(index.msgids[fc_in], FC_GPS)
    if imu is None or gps is None:
        lacks = " and ".join(what for what, got in (("an IMU", imu), ("a GPS", gps)) if got is None)
        raise LogError(
            f"{log.path}: no sensor messages to re-run: {lacks} is missing (needs our "
            "simulator's HIL_SENSOR and HIL_GPS, or a flight controller's RAW_IMU, "
            "SCALED_IMU/2/3 or HIGHRES_IMU and GPS_RAW_INT)"
        )
    wanted = fc_in & np.isin(msgids, _ids(imu, gps, *FC_OTHERS))
    roles[wanted] = SENSOR
    source = int(np.bincount(sources[wanted]).argmax())
    feed = _feed(FC, roles, station_link, how)
    return Feed(
        feed.kind,
        feed.roles,
        feed.station_link,
        feed.stations,
        feed.how,
        (source >> 8, source & 0xFF),
        imu,
        gps,
    )


def _answers_by_ids(log: LoadedLog) -> np.ndarray:
    vehicle = log.origins.vehicle
    if vehicle is None:
        return np.zeros(len(log.index), dtype=bool)
    return (log.index.msgids == _ANSWER) & (log.index.sources == vehicle)


def _first_present(msgids: np.ndarray, names: tuple[str, ...]) -> str | None:
    present = set(np.unique(msgids).tolist())
    return next((name for name in names if SPECS_BY_NAME[name].msgid in present), None)


def _feed(kind: str, roles: np.ndarray, station_link: np.ndarray, how: str) -> Feed:
    stations = tuple(sorted(set(station_link[roles == STATION].tolist())))
    return Feed(kind, roles, station_link, stations, how)
