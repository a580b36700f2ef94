"""A live ground station at any speed-up (issue 12, item 6).

Outside lockstep a sped-up simulation runs vehicle time faster than the wall's,
while a live ground station (MAVProxy, QGroundControl) beats once a wall
second: counted in vehicle time alone the GCS failsafe flapped at 10x. The
silence is now the shorter of vehicle and wall time since the last heartbeat.

The pure tests hold the rule (1x unchanged, 10x live, a real loss still seen,
lockstep on vehicle time only). The process test runs the real autopilot
against the test's simulator at 10x real time (a 30 ms frame every 3 ms), with
heartbeats once a wall second: no failsafe in 40 s of vehicle time; then the
heartbeats stop and the failsafe acts once FS_GCS_TIMEOUT of wall time has
passed. Cost: about 7 s.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from autopilot_harness import FRAME_USEC, Autopilot, is_type
from pymavlink.dialects.v20 import ardupilotmega as mav
from test_failsafe import Rig

from autopilot.modes import HOLD, MANUAL

S = 1_000_000
SPEEDUP = 10


def test_the_silence_is_the_shorter_of_vehicle_and_wall_time() -> None:
    rig = Rig(MANUAL)
    # 10x: vehicle time runs ten times the wall's; heartbeats once a wall second.
    for beat in range(10):
        rig.fs.note_gcs_heartbeat(beat * 10 * S, wall_s=float(beat))
        for step in range(1, 10):
            t = beat * 10 * S + step * S
            assert rig.fs.update(rig.machine, None, rig.sensors, t, wall_s=beat + step / 10) == []
    assert rig.machine.mode == MANUAL and not rig.fs.active["gcs"]
    # The station dies: after FS_GCS_TIMEOUT (5 s) of wall time plus FS_TIMEOUT (1.5 s) of
    # vehicle time, the failsafe acts.
    last_t, last_wall = 90 * S, 9.0
    out: list[str] = []
    for step in range(1, 80):
        t, wall = last_t + step * S, last_wall + step / 10
        out += rig.fs.update(rig.machine, None, rig.sensors, t, wall_s=wall)
        if out:
            break
    assert out == ["Failsafe: GCS lost for 5.3 s, MANUAL -> HOLD"]  # seen at 5.1, acted 2 ticks on
    assert rig.machine.mode == HOLD


def test_at_real_time_and_in_lockstep_nothing_changes() -> None:
    for wall in (True, False):  # 1x with the wall clock, or lockstep (no wall clock given)
        rig = Rig(MANUAL)
        rig.fs.note_gcs_heartbeat(0, wall_s=0.0 if wall else None)
        out: list[str] = []
        t = 0
        while not out:
            t += S // 10
            out = rig.fs.update(rig.machine, None, rig.sensors, t, wall_s=t / S if wall else None)
        assert t == 6_600_000, t  # 5 s FS_GCS_TIMEOUT, then 1.5 s FS_TIMEOUT, on the 0.1 s ticks


@pytest.mark.timeout(60)
def test_a_live_station_at_10x_keeps_the_failsafe_quiet_a_dead_one_trips_it(
    tmp_path: Path,
) -> None:
    args = ["--param", "FS_GCS_TIMEOUT=2"]
    with Autopilot(tmp_path, args, lockstep=False) as ap:
        ap.sync()
        ap.run(150)
        heartbeat = mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)
        ap.send_gcs(heartbeat)
        for command in ((176, 1.0, 0.0), (400, 1.0, 0.0)):  # MANUAL, armed
            msg = mav.MAVLink_command_long_message(1, 1, command[0], 0, *command[1:], 0, 0, 0, 0, 0)
            ack, _ = ap.request(msg, is_type("COMMAND_ACK", command=command[0]), timeout_s=5.0)
            assert ack is not None and ack.result == 0, ap.texts_since(0)
        since = ap.mark()
        last_beat = [time.monotonic()]

        def run_at_speedup(wall_s: float, beating: bool) -> None:
            """Frames at SPEEDUP times real time, a heartbeat each wall second if `beating`."""
            start = time.monotonic()
            next_frame = start
            next_beat = start + 1.0
            while (now := time.monotonic()) < start + wall_s:
                if now < next_frame:
                    time.sleep(next_frame - now)  # the simulator's own pace
                ap.step()
                next_frame += FRAME_USEC / 1e6 / SPEEDUP
                if beating and now >= next_beat:
                    ap.send_gcs(heartbeat)
                    last_beat[0] = time.monotonic()
                    next_beat += 1.0

        run_at_speedup(4.0, beating=True)  # 40 s of vehicle time, twenty FS_GCS_TIMEOUTs
        assert not any("GCS lost" in t for t in ap.texts_since(since)), ap.texts_since(since)
        silent_from = time.monotonic()
        lost = None
        while lost is None and time.monotonic() - silent_from < 6.0:
            run_at_speedup(0.1, beating=False)
            lost = next((t for t in ap.texts_since(since) if "GCS lost" in t), None)
        assert lost is not None, ap.texts_since(since)
        waited = time.monotonic() - last_beat[0]  # since the last heartbeat
        assert 1.9 < waited < 3.5, waited  # FS_GCS_TIMEOUT (2 s) of wall, then FS_TIMEOUT/10
        assert ap.stop() == 0
