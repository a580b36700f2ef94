"""The tlog reader on logs made byte by byte: good records, junk, MAVLink 1, a cut-short tail.

Also the index, who is who in a log, and which clock paces it. About 0.5 s.
"""

from __future__ import annotations

import struct
from pathlib import Path

import pytest
from pymavlink.dialects.v10 import ardupilotmega as mav1
from pymavlink.dialects.v20 import ardupilotmega as mav
from replay_logs import UNIX_BASE_USEC, record, write_session

from autopilot.replay import LogError, TlogReader, decode
from autopilot.replay.index import BOOT_MS_OFFSETS, BOOT_USEC_OFFSETS, NO_TIME, index_log
from autopilot.replay.load import load
from autopilot.replay.origins import classify, source_name
from autopilot.replay.timeline import MAX_GAP_S, RECORDS, VEHICLE, build
from drivers.mavlink import SPECS, Encoder, RawPacket


def _v1_packet(msg: object) -> bytes:
    return bytes(msg.pack(mav1.MAVLink(None, srcSystem=1, srcComponent=1)))  # type: ignore[attr-defined]


def _good_packets() -> list[bytes]:
    enc = Encoder(1, 1)
    out = []
    for i in range(50):
        out.append(enc.encode(mav.MAVLink_attitude_message(i * 100, 0.0, 0.0, 0.01 * i, 0, 0, 0)))
        out.append(enc.encode(mav.MAVLink_heartbeat_message(11, 3, 1, 4, 3, 3)))
    return out


def test_junk_stretches_mavlink1_unknown_ids_and_a_cut_short_tail_are_counted_exactly(
    tmp_path: Path,
) -> None:
    good = _good_packets()
    v1 = _v1_packet(mav1.MAVLink_attitude_message(42, 0.1, 0.2, 0.3, 0, 0, 0))
    unknown = bytearray(good[0])
    unknown[7:10] = (0x00, 0xFF, 0xFF)  # message id 0xFFFF00: no dialect has it
    corrupted = bytearray(good[2])
    corrupted[-1] ^= 0xFF  # a CRC that does not match
    too_long = bytearray(good[3])
    too_long[1] = 255  # a payload length past the end of the file
    t = UNIX_BASE_USEC
    console = b"Init ArduRover V4.7.0-dev\n"  # a simulator's text, logged one byte a record
    junk_records = b"".join(record(t + i, bytes([c])) for i, c in enumerate(console))
    raw_noise = bytes([0x55, 0xFD, 0x09, 0x00, 0xFE, 0x01]) * 5  # magic bytes with no packet
    parts = [
        junk_records,  # stretch 1, at the very start
        *(record(t + 10_000 * k, p) for k, p in enumerate(good[:40])),
        raw_noise,  # stretch 2: bare bytes between records
        record(t + 500_000, v1),
        record(t + 510_000, bytes(unknown)),  # well framed, unknown id: skipped, counted
        *(record(t + 520_000 + 10_000 * k, p) for k, p in enumerate(good[40:80])),
        record(t + 990_000, bytes(corrupted)),  # stretch 3: a record whose CRC is wrong
        *(record(t + 1_000_000 + 10_000 * k, p) for k, p in enumerate(good[80:])),
        record(t + 1_500_000, bytes(too_long)),  # stretch 4: claims more than the file holds
        record(t + 1_600_000, good[0]),
        record(t + 1_700_000, good[1]),  # ...but good records follow: it is no cut tail
    ]
    tail = record(t + 2_000_000, good[0])[:-5]  # the logger killed mid-record
    path = tmp_path / "junk.tlog"
    path.write_bytes(b"".join(parts) + tail)

    reader = TlogReader(path)
    got = list(reader)
    stats = reader.stats
    assert [bytes(raw.buf) for _t, raw in got] == [*good[:40], v1, *good[40:], *good[:2]]
    assert got[0][0] == t and got[40][0] == t + 500_000
    assert stats.records == 103
    assert stats.mavlink1 == 1
    assert stats.unknown_id == 1
    assert stats.bad_data == 4
    assert stats.bad_data_bytes == (
        len(junk_records) + len(raw_noise) + 8 + len(corrupted) + 8 + len(too_long)
    )
    assert stats.truncated_tail_bytes == len(tail)
    assert any("cut short" in note for note in stats.notes)

    # MAVLink 1 decodes to the same object a MAVLink 2 packet would give, header and all.
    att = decode(got[40][1])
    assert att.get_type() == "ATTITUDE" and att.time_boot_ms == 42 and att.yaw == pytest.approx(0.3)
    assert att.get_srcSystem() == 1 and att.get_header().mlen == v1[1]
    # Lazily: only the types asked for become objects.
    beats = list(reader.messages({"HEARTBEAT"}))
    assert len(beats) == 51 and {m.get_type() for _t, m in beats} == {"HEARTBEAT"}
    # The counters are those of the latest pass, not a sum.
    assert reader.stats.records == 103


@pytest.mark.parametrize("sim_compid", [1, 51], ids=["simulator_on_1_1", "simulator_on_1_51"])
def test_index_reads_clocks_from_payloads_and_origins_tell_the_parties_apart(
    tmp_path: Path, sim_compid: int
) -> None:
    made = write_session(tmp_path / "session.tlog", sim_compid=sim_compid)
    log = load(made.path)
    index, origins = log.index, log.origins
    assert source_name(origins.vehicle) == "1/1"
    assert [source_name(s) for s in origins.ground_stations] == ["255/190"]
    assert [source_name(s) for s in origins.simulators] == ([] if sim_compid == 1 else ["1/51"])
    names = [decode(raw).get_type() for _t, raw in index.reader]
    sent = {n for n, keep in zip(names, origins.to_ground_station, strict=True) if keep}
    assert sent == made.vehicle_types
    skipped = origins.skipped()
    assert skipped["from_ground_station"] == 7 + 5  # heartbeats; a set, a mission, an arm
    assert skipped["replies_to_recorded_station"] == 4
    assert skipped["simulator_link"] == names.count("HIL_SENSOR") * 2
    # time_boot_ms and time_usec come straight out of the payloads.
    attitudes = index.msgids == mav.MAVLINK_MSG_ID_ATTITUDE
    assert index.boot_ms[attitudes][:3].tolist() == [0, 50, 100]
    assert (index.boot_usec[index.msgids == mav.MAVLINK_MSG_ID_HIL_SENSOR][:2] == [0, 50_000]).all()
    assert (index.boot_ms[index.msgids == mav.MAVLINK_MSG_ID_HEARTBEAT] == NO_TIME).all()
    assert log.vehicle.params == {"WP_SPEED": (pytest.approx(1.75), 9)}
    assert log.vehicle.mission is not None and len(log.vehicle.mission.items) == 2


def test_compressed_stamps_are_paced_by_the_vehicle_clock(tmp_path: Path) -> None:
    live = load(write_session(tmp_path / "live.tlog", duration_s=6.0).path).timeline
    assert live.clock == RECORDS and "1.00x" in live.reason
    assert live.duration_s == pytest.approx(6.0, abs=0.02)
    fast = load(write_session(tmp_path / "fast.tlog", duration_s=6.0, compress=20).path)
    assert fast.timeline.clock == VEHICLE and "compressed 20.0x" in fast.timeline.reason
    assert fast.timeline.duration_s == pytest.approx(6.0, abs=0.06)


def test_a_vehicle_reboot_and_a_long_pause_do_not_stall_the_timeline(tmp_path: Path) -> None:
    enc = Encoder(1, 1)
    beat = enc.encode(mav.MAVLink_heartbeat_message(11, 3, 1, 4, 3, 3))
    rows = [record(UNIX_BASE_USEC, beat)]
    boot_ms = [*range(0, 10_000, 100), *range(0, 5_000, 100)]  # a restart half way
    for k, ms in enumerate(boot_ms):
        attitude = enc.encode(mav.MAVLink_attitude_message(ms, 0, 0, 0, 0, 0, 0))
        rows.append(record(UNIX_BASE_USEC + k * 5_000, attitude))  # compressed 20x
    pause = 3_600 * 10**6  # an hour later, the same log appended to
    rows.append(record(UNIX_BASE_USEC + pause, beat))
    path = tmp_path / "reboot.tlog"
    path.write_bytes(b"".join(rows))
    index = index_log(TlogReader(path), ["HEARTBEAT"])
    timeline = build(index, classify(index).vehicle)
    assert timeline.clock == VEHICLE
    assert (timeline.t_s[1:] >= timeline.t_s[:-1]).all()
    assert timeline.t_s[-1] == pytest.approx(9.9 + 4.9, abs=0.01)  # both boots, no jump back
    records = build(index, None)
    assert records.clock == RECORDS and records.gaps_shortened == 1
    assert records.duration_s == pytest.approx(149 * 0.005 + MAX_GAP_S, abs=1e-6)


@pytest.mark.parametrize(
    ("content", "why"),
    [
        (None, "no such file"),
        (b"", "empty file"),
        (b"this is a text file, not a log at all\n" * 50, "not a telemetry log"),
        (b"\xa3\x95\x80\x80" + bytes(200), "DataFlash"),
        (b"".join(record(UNIX_BASE_USEC + i, b"x") for i in range(100)), "no MAVLink packets"),
        (b"".join(_good_packets()), "without tlog time stamps"),
    ],
    ids=["missing", "empty", "text", "dataflash", "tlog_without_mavlink", "raw_mavlink"],
)
def test_files_that_are_not_usable_logs_say_which_in_one_line(
    tmp_path: Path, content: bytes | None, why: str
) -> None:
    path = tmp_path / "log.tlog"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(LogError, match=why) as err:
        TlogReader(path)
    assert "\n" not in str(err.value) and str(path) in str(err.value)


def test_hostile_time_fields_stay_inside_the_arrays(tmp_path: Path) -> None:
    enc = Encoder(1, 1)
    sensor = mav.MAVLink_hil_sensor_message(2**64 - 1, *[0.0] * 13, 7, 0)
    path = tmp_path / "hostile.tlog"
    later = mav.MAVLink_hil_sensor_message(2**63 + 5, *[0.0] * 13, 7, 0)
    path.write_bytes(record(2**64 - 1, enc.encode(sensor)) + record(0, enc.encode(later)))
    index = index_log(TlogReader(path))
    # uint64's largest value is what a sender without a clock fills in: no time.
    assert index.boot_usec.tolist() == [NO_TIME, 1 << 62]  # past int64: clamped, not wrapped
    assert (index.stamps_usec >= 0).all()


def test_clock_fields_are_read_where_pymavlink_reads_them() -> None:
    """Every message with time_boot_ms (and the listed time_usec ones): the offset the index
    reads from agrees with pymavlink's own decoding of the same payload."""
    checked = 0
    for table, name, value in ((BOOT_MS_OFFSETS, "time_boot_ms", 123_456_789),
                               (BOOT_USEC_OFFSETS, "time_usec", 2**40 + 7)):  # fmt: skip
        for msgid, offset in table.items():
            spec = SPECS[msgid]
            payload = bytearray(spec.payload.size)
            struct.pack_into("<Q" if name == "time_usec" else "<I", payload, offset, value)
            raw = RawPacket(spec, 0, 1, 1, bytes(payload), b"\xfd" + bytes(11), False)
            assert getattr(spec.msg_class(*spec.unpack_args(raw.payload)), name) == value
            checked += 1
    assert checked > 40
