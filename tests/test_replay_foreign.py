"""The reader on other people's logs, against pymavlink's own reading of the same files.

Skipped when ../shared/data/logs is absent. pymavlink is slow (reading the two
logs it is compared on costs it 2-4 s here, ours a tenth of that).
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import pytest
from pymavlink import mavutil
from replay_logs import shared_log

from autopilot.replay import TlogReader
from autopilot.replay.load import load


def _pymavlink(path: Path) -> tuple[Counter[bytes], Counter[str]]:
    """The packets pymavlink decodes (as bytes), and the count of every type it returns."""
    conn = mavutil.mavlink_connection(str(path))
    packets: Counter[bytes] = Counter()
    types: Counter[str] = Counter()
    try:
        while (msg := conn.recv_msg()) is not None:
            kind = msg.get_type()
            types[kind] += 1
            if kind != "BAD_DATA" and not kind.startswith("UNKNOWN_"):
                packets[bytes(msg.get_msgbuf())] += 1
    finally:
        conn.close()
    return packets, types


def _ours(path: Path) -> tuple[Counter[bytes], TlogReader]:
    reader = TlogReader(path)
    return Counter(bytes(raw.buf) for _t, raw in reader), reader


def test_arduroverboat_sitl_log_with_console_text_mixed_in() -> None:
    path = shared_log("uavlogviewer_flight_logs.tlog")
    theirs, their_types = _pymavlink(path)
    ours, reader = _ours(path)
    # Every packet pymavlink decodes, we decode too; pymavlink loses five heartbeats that
    # follow the console text while it resynchronises, and makes three UNKNOWN_* of it.
    assert not theirs - ours
    assert (ours - theirs) == Counter({p: n for p, n in (ours - theirs).items()})
    assert sum((ours - theirs).values()) == 5
    extra = {reader_type(p) for p in (ours - theirs)}
    assert extra == {"HEARTBEAT"}
    # The simulator's console text ("Init ArduRover V4.7.0-dev ...") is 285 one-byte records
    # in 10 stretches between good records: pymavlink calls it 140 BAD_DATA, we count the
    # stretches and their bytes.
    assert their_types["BAD_DATA"] == 140
    stats = reader.stats
    assert (stats.bad_data, stats.bad_data_bytes) == (10, 2565)
    assert stats.records == 96_646 and stats.truncated_tail_bytes == 0


def reader_type(packet: bytes) -> str:
    msgid = packet[7] | packet[8] << 8 | packet[9] << 16
    return str(mavutil.mavlink.mavlink_map[msgid].msgname)


@pytest.mark.parametrize(
    ("name", "records", "mavlink1", "bad_data", "unknown_id"),
    [
        ("car_rl_lane_ims_mav.tlog", 7_337, 0, 2, 27),
        ("solar_rover_sitl_mav.tlog", 8_701, 2, 0, 0),
    ],
)
def test_small_foreign_logs_agree_with_pymavlink_packet_for_packet(
    name: str, records: int, mavlink1: int, bad_data: int, unknown_id: int
) -> None:
    path = shared_log(name)
    theirs, their_types = _pymavlink(path)
    ours, reader = _ours(path)
    assert ours == theirs  # the same packets, MAVLink 1 ones included
    s = reader.stats
    assert (s.records, s.mavlink1, s.bad_data, s.unknown_id) == (
        records, mavlink1, bad_data, unknown_id
    )  # fmt: skip
    # pymavlink returns the unknown ids as UNKNOWN_* messages (and a few from the junk).
    assert sum(n for t, n in their_types.items() if t.startswith("UNKNOWN_")) >= unknown_id


def test_the_long_real_drive_is_read_whole() -> None:
    log = load(shared_log("car_rl_mav.tlog"))
    assert log.index.stats.records == 75_628  # SOURCES.md's count (pymavlink's too)
    assert log.timeline.clock == "records"
    assert log.timeline.duration_s == pytest.approx(829, abs=1)
    assert log.summary()["vehicle"] == "1/1" and log.summary()["ground_stations"] == ["255/230"]
