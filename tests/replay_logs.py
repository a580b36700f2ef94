"""Telemetry logs made for replay's tests: a vehicle, a ground station and a simulator link.

Records are written as the tlog format has them (8-byte big-endian µs stamp,
then the packet), packets by the project's own encoder, so a test knows every
byte of the log it reads back.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from drivers.mavlink import Encoder

ROOT = Path(__file__).resolve().parent.parent
# ../shared/data/logs beside the checkout, or beside the folder of worktrees it sits in.
SHARED_LOGS = next(
    (p / "shared/data/logs" for p in ROOT.parents if (p / "shared/data/logs").is_dir()),
    ROOT.parent / "shared/data/logs",
)
STAMP = struct.Struct(">Q")
UNIX_BASE_USEC = 1_765_000_000_000_000  # December 2025
PARAM_NAME = "WP_SPEED"
PARAM_VALUE = 1.75


def shared_log(name: str) -> Path:
    """A third-party log from ../shared/data/logs; skips the test when it is not there."""
    path = SHARED_LOGS / name
    if not path.is_file():
        pytest.skip(f"{name} is not in {SHARED_LOGS} (third-party logs live outside the repo)")
    return path


def record(stamp_usec: int, data: bytes) -> bytes:
    return STAMP.pack(stamp_usec) + data


@dataclass
class MadeLog:
    path: Path
    duration_s: float
    vehicle_types: set[str] = field(default_factory=set)  # what a ground station should get


def write_session(
    path: Path,
    duration_s: float = 6.0,
    compress: float = 1.0,
    start_s: float = 0.0,
    sim_compid: int = 1,
) -> MadeLog:
    """A vehicle (1/1) talking to a ground station (255/190) and a simulator (HIL on 1/1).

    The vehicle: HEARTBEAT at 2 Hz, ATTITUDE at 20 Hz (time_boot_ms = its clock),
    GLOBAL_POSITION_INT at 4 Hz, a STATUSTEXT. The station: HEARTBEAT at 1 Hz, a
    PARAM_SET, a mission upload, an arm command; the vehicle's replies to those.
    The simulator link: HIL_SENSOR (from `sim_compid`: 1 in older logs of ours, where
    the simulator shared the autopilot's ids, 51 since) and HIL_ACTUATOR_CONTROLS at
    20 Hz. Record stamps run `compress` times slower than the vehicle clock (a sped-up
    simulation).
    """
    vehicle, station = Encoder(1, 1), Encoder(255, 190)
    simulator = vehicle if sim_compid == 1 else Encoder(1, sim_compid)
    events: list[tuple[float, bytes]] = []

    def at(t_s: float, data: bytes) -> None:
        events.append((t_s, data))

    steps = round(duration_s / 0.05)
    for i in range(steps + 1):
        t = i * 0.05
        boot_ms = round((start_s + t) * 1000)
        sensor = mav.MAVLink_hil_sensor_message(boot_ms * 1000, *[0.0] * 13, 7, 0)
        at(t, simulator.encode(sensor))
        at(t, vehicle.encode(mav.MAVLink_attitude_message(boot_ms, 0.0, 0.0, 0.1 * t, 0, 0, 0)))
        at(
            t,
            vehicle.encode(
                mav.MAVLink_hil_actuator_controls_message(boot_ms * 1000, [0.5] + [0.0] * 15, 0, 1)
            ),
        )
        if i % 5 == 0:
            at(
                t,
                vehicle.encode(
                    mav.MAVLink_global_position_int_message(
                        boot_ms, 379838000 + i * 10, 237275000, 0, 0, 100, 0, 0, 0
                    )
                ),
            )
        if i % 10 == 0:
            at(
                t,
                vehicle.encode(
                    mav.MAVLink_heartbeat_message(
                        mav.MAV_TYPE_SURFACE_BOAT, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 1, 4, 3, 3
                    )
                ),
            )
        if i % 20 == 0:
            at(
                t + 0.01,
                station.encode(
                    mav.MAVLink_heartbeat_message(
                        mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3
                    )
                ),
            )
    name = PARAM_NAME.encode()
    at(1.0, station.encode(mav.MAVLink_param_set_message(1, 1, name, PARAM_VALUE, 9)))
    at(1.01, vehicle.encode(mav.MAVLink_param_value_message(name, PARAM_VALUE, 9, 1, 0)))
    at(2.0, station.encode(mav.MAVLink_mission_count_message(1, 1, 2, 0)))
    at(2.01, vehicle.encode(mav.MAVLink_mission_request_int_message(255, 190, 0, 0)))
    for seq in range(2):
        at(
            2.02 + seq / 100,
            station.encode(
                mav.MAVLink_mission_item_int_message(
                    1, 1, seq, 3, 16, 0, 1, 0, 0, 0, 0, 379838000 + seq * 1000, 237275000, 0.0, 0
                )
            ),
        )
    at(2.05, vehicle.encode(mav.MAVLink_mission_ack_message(255, 190, 0, 0)))
    at(3.0, station.encode(mav.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)))
    at(3.01, vehicle.encode(mav.MAVLink_command_ack_message(400, 0, 0, 0, 255, 190)))
    at(3.02, vehicle.encode(mav.MAVLink_statustext_message(6, b"Armed", 0, 0)))
    events.sort(key=lambda e: e[0])
    path.write_bytes(
        b"".join(record(UNIX_BASE_USEC + round(t * 1e6 / compress), d) for t, d in events)
    )
    return MadeLog(
        path,
        duration_s,
        {"HEARTBEAT", "ATTITUDE", "GLOBAL_POSITION_INT", "STATUSTEXT"},
    )
