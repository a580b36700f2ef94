"""The injected clocks and the tlog format (read back by pymavlink)."""

from __future__ import annotations

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from autopilot.clock import SteppedClock
from autopilot.tlog import TlogWriter


def test_stepped_clock_never_goes_backwards():
    clock = SteppedClock()
    clock.advance_to(30_000)
    clock.advance_to(10_000)  # a late duplicate frame
    assert clock.now_usec() == 30_000
    clock.advance_by(5)
    assert clock.now_usec() == 30_005
    with pytest.raises(ValueError):
        clock.advance_by(-1)


def test_tlog_is_read_by_pymavlink_with_clock_timestamps(tmp_path):
    clock = SteppedClock()
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    mav.robust_parsing = True
    path = tmp_path / "run.tlog"
    base = 1_700_000_000_000_000
    with TlogWriter(path, clock, unix_base_usec=base) as log:
        for k in range(3):
            clock.advance_to(k * 1_000_000)
            log.write(mav.heartbeat_encode(11, 3, 0, 0, 3).pack(mav))
    conn = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    stamps = []
    while (msg := conn.recv_match(type="HEARTBEAT")) is not None:
        stamps.append(msg._timestamp)
        assert msg.type == 11
    assert stamps == pytest.approx([base / 1e6, base / 1e6 + 1, base / 1e6 + 2])


def test_tlog_write_all_is_the_same_file_as_writing_each_packet(tmp_path):
    clock = SteppedClock()
    clock.advance_to(5_000)
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    packets = [mav.heartbeat_encode(11, 3, 0, 0, k).pack(mav) for k in range(3)]
    with TlogWriter(tmp_path / "each.tlog", clock, unix_base_usec=7) as each:
        for packet in packets:
            each.write(packet)
    with TlogWriter(tmp_path / "all.tlog", clock, unix_base_usec=7) as together:
        together.write_all(packets)
        assert together.packets == 3
    assert (tmp_path / "all.tlog").read_bytes() == (tmp_path / "each.tlog").read_bytes()
