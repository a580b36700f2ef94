"""The tlog's sidecars: each record's link and way, and what the run started with.

The tlog stays a plain tlog (pymavlink reads it); the `.links` sidecar is read in
step with it, and only as far as it is in step; a start record is read back as
the config and parameters it was written from, and a hostile one is refused with
one line while the log itself stays readable. In-process, well under a second.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from autopilot.clock import SteppedClock
from autopilot.config import load_config
from autopilot.params import Params
from autopilot.replay.load import load
from autopilot.tlog import TlogWriter
from autopilot.tlog_sidecars import (
    NO_LINK,
    SidecarError,
    links_path,
    read_start,
    start_path,
)
from drivers.mavlink import Encoder

US, STATION, SIM = Encoder(1, 1), Encoder(255, 190), Encoder(1, 51)


def _beat(encoder: Encoder, kind: int) -> bytes:
    return encoder.encode(mav.MAVLink_heartbeat_message(kind, 3, 1, 4, 3, 3))


def _write(path: Path) -> tuple[list[int], list[bool]]:
    """A vehicle on two ground-station links and a simulator link; the expected marks."""
    clock = SteppedClock()
    expected_link: list[int] = []
    expected_sent: list[bool] = []
    with TlogWriter(path, clock, unix_base_usec=1_765_000_000_000_000) as log:
        gcs0 = log.link("gcs0", "udpout:127.0.0.1:14550", lambda: (1, 1))
        gcs1 = log.link("gcs1", "udpout:127.0.0.1:14551", lambda: (1, 1))
        sim = log.link("sim", "udpin:127.0.0.1:14560", lambda: (1, 1))
        for k in range(20):
            clock.advance_to(k * 50_000)
            frame = SIM.encode(mav.MAVLink_hil_sensor_message(k * 50_000, *[0.0] * 13, 0x3F, 0))
            sim([frame])
            sim(
                [US.encode(mav.MAVLink_hil_actuator_controls_message(k * 50_000, [0.0] * 16, 0, 1))]
            )
            expected_link += [2, 2]
            expected_sent += [False, True]
            beat = _beat(US, mav.MAV_TYPE_SURFACE_BOAT)
            gcs0.write(beat)
            gcs1.write(beat)  # every link gets the telemetry: the same packet twice
            expected_link += [0, 1]
            expected_sent += [True, True]
            if k % 5 == 0:
                gcs0.write(_beat(STATION, mav.MAV_TYPE_GCS))
                expected_link.append(0)
                expected_sent.append(False)
        log.write(_beat(US, mav.MAV_TYPE_SURFACE_BOAT))  # through no named link
        expected_link.append(NO_LINK)
        expected_sent.append(False)
        log.write_start(load_config(), Params(overrides={"HDG_KP": 2.5}))
    return expected_link, expected_sent


def test_each_record_is_marked_with_its_link_and_way(tmp_path: Path) -> None:
    path = tmp_path / "run.tlog"
    links, sent = _write(path)
    conn = mavutil.mavlink_connection(str(path))
    plain = 0
    while conn.recv_msg() is not None:
        plain += 1
    assert plain == len(links)  # a plain tlog for pymavlink
    log = load(path)
    assert log.links is not None and log.links.note == ""
    assert log.links.link.tolist() == links
    assert log.links.sent.tolist() == sent
    # Streamed once: the first station link's copy, never the second's or the station's own.
    o = log.origins
    to_station = np.flatnonzero(o.to_ground_station).tolist()
    assert to_station == [k for k, (n, s) in enumerate(zip(links, sent, strict=True))
                          if (n == 0 and s) or n == NO_LINK]  # fmt: skip
    assert o.other_links.sum() == 20 and o.from_ground_station.sum() == 4


def test_a_sidecar_out_of_step_is_used_up_to_where_it_agrees(tmp_path: Path) -> None:
    path = tmp_path / "run.tlog"
    _write(path)
    data = bytearray(links_path(path).read_bytes())
    data[8 + 2 * 10 + 1] ^= 0xFF  # record 10's check byte
    links_path(path).write_bytes(bytes(data))
    log = load(path)
    assert log.links is not None and log.links.aligned == 10
    assert (log.links.link[10:] == NO_LINK).all()
    assert "out of step with the log from record 10" in log.links.note
    assert log.links.note in log.summary()["notes"]
    links_path(path).write_bytes(bytes(data[: 8 + 2 * 7]))  # a kill left it short
    shorter = load(path).links
    assert shorter is not None and shorter.aligned == 7 and "shorter" in shorter.note
    links_path(path).write_bytes(b"not a sidecar")
    assert "links sidecar not used" in " ".join(load(path).summary()["notes"])


def test_the_start_record_is_what_the_run_started_with(tmp_path: Path) -> None:
    path = tmp_path / "run.tlog"
    _write(path)
    start = read_start(path)
    assert start is not None
    config = load_config()
    assert start.config.estimator == config.estimator
    assert start.config.links == config.links
    assert dataclasses.asdict(start.config.fc) == dataclasses.asdict(config.fc)
    assert start.params["HDG_KP"] == 2.5 and len(start.params) == len(Params())
    assert [link.name for link in start.links] == ["gcs0", "gcs1", "sim"]
    assert start.unix_base_usec == 1_765_000_000_000_000


@pytest.mark.parametrize(
    ("edit", "why"),
    [
        (lambda d: "{ not json", "not a start record"),
        (lambda d: json.dumps(d | {"format": 99}), "format 1"),
        (
            lambda d: json.dumps(d | {"params": {"HDG_KP": "fast"}}),
            "params.HDG_KP: must be a number",
        ),
        (lambda d: json.dumps(d | {"unix_base_usec": -5}), "unix_base_usec"),
        (
            lambda d: json.dumps(d | {"config": d["config"] | {"estimator": {"gps_delay_s": 9.0}}}),
            "config.estimator.gps_delay_s",
        ),
        (lambda d: json.dumps(d | {"links": [{"number": 3}]}), "links[0]"),
    ],
    ids=["json", "format", "param", "base", "estimator", "links"],
)
def test_a_hostile_start_record_is_one_line_and_the_log_still_reads(
    tmp_path: Path, edit: object, why: str
) -> None:
    path = tmp_path / "run.tlog"
    _write(path)
    record = json.loads(start_path(path).read_text())
    start_path(path).write_text(edit(record))  # type: ignore[operator]
    with pytest.raises(SidecarError, match=r"start\.json") as caught:
        read_start(path)
    assert why in str(caught.value) and "\n" not in str(caught.value)
    log = load(path)
    assert log.start is None
    assert any(note.startswith("start record not used") for note in log.summary()["notes"])
