"""The NMEA source (drivers/nmea/): a fixture of our own and a real chart plotter's log, both
through a pseudo-terminal pair read as a serial port, cut into chunks anywhere. About 3 s.
"""

from __future__ import annotations

import asyncio
import math
import random
from pathlib import Path

import pynmea2
import pytest
from fc_peer import RecordingSink, until

from drivers.links.pty import PtyLink
from drivers.links.serial import SerialLink
from drivers.nmea import NmeaDecoder, NmeaSettings, NmeaSource, open_nmea
from drivers.samples import GpsFix, HeadingSample

ZEUS = (Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "logs"
        / "gpsd_bundg_zeus_9_boat.nmea")  # fmt: skip
KNOT = 1852.0 / 3600.0


def sentence(body: str) -> str:
    """`$` + body + its checksum."""
    checksum = 0
    for ch in body.encode():
        checksum ^= ch
    return f"${body}*{checksum:02X}"


def fixture() -> tuple[list[str], list[tuple[float, float, float, float]]]:
    """Lines of a GPS compass's output with every kind of trouble, and the fixes in it."""
    lines = ["# a comment, as gpsd writes its logs", "45.12,N,02330.0000,E,1,08*5C"]  # partial
    fixes = []
    for k in range(6):
        lat, lon = 37.9838 + k * 1e-4, 23.7275 + k * 2e-4
        lat_text = f"{int(lat):02d}{(lat % 1) * 60:07.4f}"
        lon_text = f"{int(lon):03d}{(lon % 1) * 60:07.4f}"
        knots, track = 3.0 + k, 40.0 + 10 * k
        t = f"1200{k:02d}"
        lines += [
            sentence(f"GPGGA,{t},{lat_text},N,{lon_text},E,1,09,0.80,12.5,M,35.0,M,,"),
            sentence("GPGSA,A,3,01,02,03,04,05,06,07,08,09,,,,1.4,0.8,1.1"),
            sentence(f"GPGST,{t},1.0,0.9,0.6,10.0,0.6,0.8,1.2"),
            sentence(f"GPRMC,{t},A,{lat_text},N,{lon_text},E,{knots:.1f},{track:.1f},160826,,"),
            sentence(f"GPVTG,{track:.1f},T,,M,{knots:.1f},N,{knots * 1.852:.1f},K,A"),
            sentence(f"HEHDT,{track + 1:.1f},T"),
            sentence(f"GPTHS,{track + 2:.1f},A"),
            sentence("GPGLC,9960,,,,,,,,,,,,"),  # no such sentence
            sentence(f"GPRMC,{t},A,{lat_text},N,{lon_text},E,9.9,9.9,160826,,")[:-2] + "00",
            sentence(f"XXRMC,{t},A,{lat_text},N,{lon_text},E,1.0,1.0,160826,,"),  # talker XX
        ]
        fixes.append((round(int(lat_text[:2]) + float(lat_text[2:]) / 60, 7),
                      round(int(lon_text[:3]) + float(lon_text[3:]) / 60, 7), knots, track))
    lines.append(sentence("GPTHS,0.0,V"))  # not valid: counted, no heading
    return lines, fixes


async def through_pty(
    data: bytes, tmp: Path, chunk_sizes: random.Random, largest: int = 200
) -> NmeaSource:
    """Write `data` to one end of a pty pair in random chunks; the source reads the other."""
    path = tmp / "ttyGPS"
    gps = await PtyLink.open(f"pty:{path}")
    source = NmeaSource(await SerialLink.open(f"{path}:38400"))
    sink = RecordingSink()
    task = asyncio.ensure_future(source.run(sink))
    sent = 0
    assert source.link is not None
    try:
        while sent < len(data):
            size = chunk_sizes.randint(1, largest)
            assert gps.send(data[sent : sent + size])
            sent += len(data[sent : sent + size])
            # Flow control: the pty's buffer is small and a pty has no baud rate to pace it.
            await until(lambda link=source.link, target=sent: link.stats.received_bytes >= target)
        await until(lambda: source.decoder._tail == b"")
    finally:
        source.close()
        gps.close()
        await asyncio.gather(task, return_exceptions=True)
    source.sink = sink  # type: ignore[attr-defined]
    return source


def test_a_fixture_through_a_pty_decodes_every_fix_and_counts_every_bad_line(tmp_path: Path):
    lines, expected = fixture()
    data = ("\r\n".join(lines) + "\r\n").encode()
    source = asyncio.run(asyncio.wait_for(through_pty(data, tmp_path, random.Random(7)), 20))
    sink: RecordingSink = source.sink  # type: ignore[attr-defined]
    fixes = sink.samples(GpsFix)
    assert len(fixes) == len(expected)
    for fix, (lat, lon, knots, track) in zip(fixes, expected, strict=True):
        assert (fix.lat_deg, fix.lon_deg) == pytest.approx((lat, lon), abs=1e-7)
        assert math.hypot(fix.vel_north_mps, fix.vel_east_mps) == pytest.approx(knots * KNOT)
        assert math.degrees(math.atan2(fix.vel_east_mps, fix.vel_north_mps)) == pytest.approx(track)
        assert (fix.alt_m, fix.satellites, fix.fix_type) == (12.5, 9, 3)
        assert fix.eph_m == pytest.approx(math.hypot(0.6, 0.8))  # GST's, not HDOP's
    headings = sink.samples(HeadingSample)
    assert len(headings) == 12  # HDT and THS of each epoch; THS mode V refused
    assert math.degrees(headings[0].heading_rad) == pytest.approx(expected[0][3] + 1)
    c = source.counters
    assert (c["comment"], c["partial"], c["unknown_sentence"], c["checksum"]) == (1, 1, 6, 6)
    assert (c["unknown_talker"], c["ths_invalid"]) == (6, 1)
    assert sink.late == []
    events = source.take_events()
    assert sum("checksum" in e for e in events) == 1  # said once, counted six times


def test_a_line_cut_in_half_across_two_reads_still_decodes():
    decoder = NmeaDecoder()
    line = sentence("GPRMC,120000,A,3759.0280,N,02343.6500,E,5.0,90.0,160826,,") + "\r\n"
    assert decoder.feed(line[:25].encode(), 1_000) == []
    (fix,) = decoder.feed(line[25:].encode(), 2_000)
    assert isinstance(fix, GpsFix) and fix.time_usec == 2_000
    assert fix.vel_east_mps == pytest.approx(5.0 * KNOT)
    assert decoder.report.counters.get("partial", 0) == 0


def test_receipt_time_minus_the_latency_and_hdg_made_true():
    decoder = NmeaDecoder(NmeaSettings(latency_s=0.05).decode_settings())
    out = decoder.feed((sentence("SDHDG,229.8,0.5,W,1.3,E") + "\n").encode(), 1_000_000)
    (heading,) = out
    assert isinstance(heading, HeadingSample) and heading.time_usec == 950_000
    assert math.degrees(heading.heading_rad) == pytest.approx(229.8 - 0.5 + 1.3)
    assert decoder.feed((sentence("SDHDG,229.8,,,,") + "\n").encode(), 1_100_000) == []
    assert decoder.report.counters["hdg_no_variation"] == 1


@pytest.mark.skipif(not ZEUS.exists(), reason=f"third-party log {ZEUS} not present")
def test_a_real_chart_plotters_log_through_a_pty(tmp_path: Path):
    data = ZEUS.read_bytes()
    reference = []  # the valid RMC fixes, parsed straight by pynmea2
    for text in data.decode("ascii", "replace").splitlines():
        if text.startswith("$GPRMC"):
            rmc = pynmea2.parse(text, check=True)
            if rmc.status == "A":
                reference.append((rmc.latitude, rmc.longitude, rmc.spd_over_grnd * KNOT,
                                  rmc.true_course))  # fmt: skip
    source = asyncio.run(asyncio.wait_for(through_pty(data, tmp_path, random.Random(3), 2000), 60))
    sink: RecordingSink = source.sink  # type: ignore[attr-defined]
    fixes = sink.samples(GpsFix)
    assert len(fixes) == len(reference) == 146
    for fix, (lat, lon, speed, track) in zip(fixes, reference, strict=True):
        assert (fix.lat_deg, fix.lon_deg) == pytest.approx((lat, lon), abs=1e-9)
        assert math.hypot(fix.vel_north_mps, fix.vel_east_mps) == pytest.approx(speed)
        course = math.degrees(math.atan2(fix.vel_east_mps, fix.vel_north_mps)) % 360.0
        assert course == pytest.approx(track)
    c = source.counters
    assert (c["comment"], c["unknown_sentence"]) == (8, 146)  # the `#` lines, the $GPGLC
    assert c.get("checksum", 0) == 0 and c.get("partial", 0) == 0
    assert len(sink.samples(HeadingSample)) == 1457  # every $SDHDG, made true with its variation


def test_open_nmea_plays_a_file_paced_by_its_utc_times(tmp_path: Path):
    lines, expected = fixture()
    path = tmp_path / "track.nmea"
    path.write_text("\n".join(lines) + "\n", encoding="ascii")

    async def scenario() -> tuple[NmeaSource, RecordingSink]:
        source = await open_nmea(f"nmea:{path}", NmeaSettings(file_speedup=20.0))
        sink = RecordingSink()
        await source.run(sink)
        return source, sink

    source, sink = asyncio.run(asyncio.wait_for(scenario(), 10))
    assert source.counters["gps"] == len(expected)
    fixes = sink.samples(GpsFix)
    assert len(fixes) == len(expected)
    spread_s = (fixes[-1].time_usec - fixes[0].time_usec) / 1e6
    assert spread_s == pytest.approx(5 / 20.0, abs=0.1)  # 5 s of UTC at 20x
