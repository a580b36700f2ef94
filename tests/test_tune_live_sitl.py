"""The live tune against the real processes: `python -m autopilot.tune --connect`, a ground station.

One boat for the module: the real autopilot and the real simulator playing the
heavy boat (configs/boats/heavy.toml) at 10x real time, its ground-station link
`udpin`. The tune runs as its own process on that link; a second client (pymavlink,
system 254: another ground station) reads the parameters and, in the abort test,
takes the boat away mid-manoeuvre. The manoeuvre is a short form of the default
(speed steps 1, 2, 1.5 m/s of 10 s; four 20 deg holds of 7 s at 1.5 and 2 m/s: 106 s
of the boat's time, about 11 s here), enough for two speed bins of the heading model.

The heavy boat's Nomoto model at 1.5 m/s is K 0.59 rad/s, T 0.91 s (README, "Two more
boats", from the simulator's own HIL log through the offline path).

Cost: about 35 s (the processes' start, the pre-arm checks, the aborted start, a
refused write, one manoeuvre, the identification and the design twice: live and
offline from the session's tlog).
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from autopilot_harness import REPO, free_udp_port
from gcs_clients import Boat
from pymavlink import mavutil

from autopilot.tune_live.abort import Abort
from autopilot.tune_live.plan import build_plan
from autopilot.tune_live.session import LiveOptions, LiveTune, Stopped
from autopilot.tune_live.station import Station
from drivers.links import open_link

pytestmark = pytest.mark.timeout(180)
SPEEDUP = 10.0
HEAVY = REPO / "configs" / "boats" / "heavy.toml"
HEAVY_K_RADPS, HEAVY_T_S = 0.59, 0.91  # at 1.5 m/s
SHORT = [
    "--speed-steps", "1,2,1.5", "--speed-step-s", "10", "--zigzag-speeds", "1.5,2",
    "--holds", "4",
]  # fmt: skip
GAINS = ("HDG_KP", "HDG_KI", "HDG_KD", "SPD_KP", "SPD_KI", "CRUISE_THROTTLE")
GUIDED, MANUAL = 15, 0


class GroundStation:
    """The other ground station: pymavlink, system 254."""

    def __init__(self, port: int) -> None:
        os.environ["MAVLINK20"] = "1"
        mavutil.set_dialect("ardupilotmega")
        self.conn: Any = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=254, source_component=190,
            dialect="ardupilotmega",
        )  # fmt: skip
        self.conn.mav.heartbeat_send(6, 8, 0, 0, 4)

    def param(self, name: str, timeout_s: float = 5.0) -> float:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.conn.mav.param_request_read_send(1, 1, name.encode(), -1)
            until = time.monotonic() + 0.5
            while time.monotonic() < until:
                msg = self.conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.1)
                if msg is not None and msg.param_id == name:
                    return float(msg.param_value)
        raise AssertionError(f"no PARAM_VALUE {name} in {timeout_s} s")

    def wait_mode(self, mode: int, timeout_s: float) -> float:
        """When (monotonic) the vehicle's heartbeat first shows `mode`."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.conn.mav.heartbeat_send(6, 8, 0, 0, 4)
            msg = self.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
            if msg is not None and msg.get_srcSystem() == 1 and msg.custom_mode == mode:
                return time.monotonic()
        raise AssertionError(f"the vehicle never showed mode {mode} in {timeout_s} s")

    def wait_vehicle_s(self, seconds: float, timeout_s: float) -> None:
        """Until the vehicle's own clock (ATTITUDE's time_boot_ms) has run `seconds` on."""
        start: int | None = None
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.conn.mav.heartbeat_send(6, 8, 0, 0, 4)
            msg = self.conn.recv_match(type="ATTITUDE", blocking=True, timeout=0.2)
            if msg is None or msg.get_srcSystem() != 1:
                continue
            start = msg.time_boot_ms if start is None else start
            if msg.time_boot_ms - start >= seconds * 1000:
                return
        raise AssertionError(f"the vehicle's clock did not run {seconds} s in {timeout_s} s")

    def set_mode(self, mode: int) -> None:
        self.conn.mav.command_long_send(1, 1, 176, 0, 1, mode, 0, 0, 0, 0, 0)

    def close(self) -> None:
        self.conn.close()


@pytest.fixture(scope="module")
def boat(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Boat, int]]:
    port = free_udp_port()
    work = tmp_path_factory.mktemp("heavy")
    with Boat(
        work, [f"udpin:127.0.0.1:{port}"], speedup=SPEEDUP, sim_args=["--config", str(HEAVY)]
    ) as running:
        yield running, port


def tune(port: int, tlog: Path, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "autopilot.tune", "--connect", f"udpout:127.0.0.1:{port}",
         "--yes", "--accept", "--tlog", str(tlog), *SHORT, *extra],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip


def test_a_mode_change_by_another_station_aborts_at_once_and_keeps_the_gains(
    boat: tuple[Boat, int], tmp_path: Path
) -> None:
    _, port = boat
    other = GroundStation(port)
    try:
        before = {name: other.param(name) for name in GAINS}
        proc = tune(port, tmp_path / "aborted.tlog")
        other.wait_mode(GUIDED, timeout_s=60.0)  # armed by the tune, flying its plan
        other.wait_vehicle_s(10.0, timeout_s=20.0)  # ten seconds into the manoeuvre
        other.set_mode(MANUAL)
        changed = other.wait_mode(MANUAL, timeout_s=5.0)
        out, err = proc.communicate(timeout=30)
        stopped_after_s = time.monotonic() - changed
        assert proc.returncode == 3, err
        lines = err.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in err, err
        assert "aborted" in lines[0] and "mode changed to MANUAL" in lines[0], lines[0]
        assert "left in MANUAL" in lines[0] and "gains unchanged" in lines[0], lines[0]
        assert stopped_after_s < 3.0, f"the tune ended {stopped_after_s:.1f} s after the change"
        assert "writing" not in out and "manoeuvre: " in out
        other.wait_mode(MANUAL, timeout_s=2.0)  # the user's mode is left alone
        assert {name: other.param(name) for name in GAINS} == before
    finally:
        other.close()


def test_a_refused_gain_puts_back_the_ones_already_written(
    boat: tuple[Boat, int], tmp_path: Path
) -> None:
    """The writer of the session on its own: SPD_KP 99 is out of its range (0..10), the
    vehicle keeps its value and says why, and HDG_KP, written just before, gets its old
    value back."""
    _, port = boat

    async def write() -> tuple[str, dict[str, float]]:
        link = await open_link(f"udpout:127.0.0.1:{port}")
        station = Station(link, 255)
        options = LiveOptions(f"udpout:127.0.0.1:{port}", build_plan(), tmp_path / "unused")
        live = LiveTune(station, options, Abort(wake=station.wake))
        tasks = [asyncio.create_task(station.read_forever()),
                 asyncio.create_task(station.heartbeat_forever())]  # fmt: skip
        try:
            await live.connect()
            with pytest.raises(Stopped) as stopped:
                await live.write({"HDG_KP": live.old["HDG_KP"] + 1.0, "SPD_KP": 99.0})
            return str(stopped.value), dict(live.old)
        finally:
            for task in tasks:
                task.cancel()
            link.close()

    reason, old = asyncio.run(write())
    assert "SPD_KP=99 not stored" in reason and "outside [0, 10]" in reason, reason
    assert f"the old gains are back: HDG_KP={old['HDG_KP']:g}" in reason, reason
    other = GroundStation(port)
    try:
        assert other.param("HDG_KP") == pytest.approx(old["HDG_KP"])
        assert other.param("SPD_KP") == pytest.approx(old["SPD_KP"])
    finally:
        other.close()


def test_the_live_tune_flies_identifies_the_heavy_boat_and_writes_verified_gains(
    boat: tuple[Boat, int], tmp_path: Path
) -> None:
    _, port = boat
    tlog = tmp_path / "tune.tlog"
    proc = tune(port, tlog, "--json")  # the progress on stderr, one JSON object on stdout
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err[-3000:]
    result = json.loads(out)
    assert result["complete"], result["refused"]
    bins = {round(b["speed_mps"] * 2) / 2: b for b in result["heading"]["bins"]}
    assert set(bins) == {1.5, 2.0}
    at_cruise = bins[1.5]
    assert at_cruise["usable"] and at_cruise["vaf_held_out_pct"] > 90.0
    assert at_cruise["K"]["value"] == pytest.approx(HEAVY_K_RADPS, rel=0.1)
    assert at_cruise["T_s"]["value"] == pytest.approx(HEAVY_T_S, rel=0.1)
    # The zig-zag as flown with the gains the boat had, against the model in the same loop.
    for step in result["live"]["steps_flown"]:
        assert step["steps"] == 4
        assert abs(step["measured_overshoot_pct"] - step["predicted_overshoot_pct"]) < 5.0
        assert step["measured_rise_s"] == pytest.approx(step["predicted_rise_s"], rel=0.15)
    written = result["live"]["written"]
    assert written == result["params"]
    other = GroundStation(port)
    try:
        for name, value in written.items():
            assert other.param(name) == pytest.approx(value, rel=1e-6), name
    finally:
        other.close()
    # The session's tlog is the offline path's input: the same proposal from it.
    offline = subprocess.run(
        [sys.executable, "-m", "autopilot.tune", str(tlog), "--json"],
        cwd=REPO, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert offline.returncode == 0, offline.stderr
    assert json.loads(offline.stdout)["params"] == result["params"]
    assert math.isfinite(result["heading"]["schedule"]["K"]["per_mps"])
