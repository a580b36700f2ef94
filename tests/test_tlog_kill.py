"""Issue 8, finding 7: the tlog reaches the file at least once a second, so `kill -9` loses
at most a second of it.

The process test runs the real autopilot against the test's simulator in real time
(a frame every 30 ms of wall time, as `make run` does: the rate at which a 64 KiB
buffer took seconds to fill), kills it with SIGKILL and reads what the file holds:
the newest simulator frame in it was sent at most a second before the kill. Cost:
about 4 s.
"""

from __future__ import annotations

import signal
import time
from pathlib import Path

from autopilot_harness import FRAME_USEC, Autopilot

from autopilot.clock import SteppedClock
from autopilot.tlog import FLUSH_PERIOD_S, TlogWriter
from drivers.mavlink import Parser, spec

HIL_SENSOR = spec("HIL_SENSOR").msgid
RUN_S = 3.0


def logged_packets(path: Path) -> list[bytes]:
    """The whole records of a tlog, the last one possibly cut by the kill left out."""
    data = path.read_bytes()
    packets, i = [], 0
    while i + 8 + 12 <= len(data):
        length = data[i + 9]
        signed = data[i + 10] & 0x01
        end = i + 8 + 12 + length + (13 if signed else 0)
        if end > len(data):
            break
        packets.append(data[i + 8 : end])
        i = end
    return packets


def test_kill_9_loses_at_most_a_second_of_the_tlog(tmp_path: Path) -> None:
    sent_at: dict[int, float] = {}
    with Autopilot(tmp_path) as ap:
        ap.sync()
        next_frame = time.monotonic()
        stop = next_frame + RUN_S
        while (now := time.monotonic()) < stop:
            if now < next_frame:
                time.sleep(next_frame - now)  # the simulator keeps real time
            frame = ap.still_frame()
            sent_at[frame.last_sensor_usec] = time.monotonic()
            ap.step(frame)
            next_frame += FRAME_USEC / 1e6
        ap.process.send_signal(signal.SIGKILL)
        killed_at = time.monotonic()
        ap.process.wait(timeout=10)
    (tlog,) = tmp_path.glob("*.tlog")
    parser = Parser()
    logged = [
        int.from_bytes(raw.payload[:8], "little")
        for packet in logged_packets(tlog)
        for raw in parser.feed_raw(packet)
        if raw.spec.msgid == HIL_SENSOR
    ]
    newest = max((t for t in logged if t in sent_at), default=None)
    assert newest is not None, f"no simulator frame reached the file in {RUN_S} s"
    lost_s = killed_at - sent_at[newest]
    print(f"\nkill -9: the tlog ends {lost_s:.2f} s before the kill ({len(logged)} HIL_SENSOR)")
    assert lost_s <= 1.0


def test_the_writer_flushes_on_its_own_without_more_writes(tmp_path: Path) -> None:
    writer = TlogWriter(tmp_path / "a.tlog", SteppedClock(), unix_base_usec=0)
    try:
        writer.write(b"\xfd" + bytes(20))
        deadline = time.monotonic() + 4 * FLUSH_PERIOD_S
        while writer.path.stat().st_size == 0:
            assert time.monotonic() < deadline, "nothing reached the file"
            time.sleep(0.01)  # polling the file for the flusher's write, with a deadline
        assert writer.path.stat().st_size == 8 + 21
    finally:
        writer.close()
    writer.close()  # again: nothing happens
