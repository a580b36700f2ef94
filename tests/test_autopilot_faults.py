"""Faults on the sensor side, against the real `python -m autopilot` process.

A dead or restarted simulator, hostile times, a crash inside the process, a fuzz of
the simulator link, and a ground-station radio too slow for every stream: the process
goes on, acts on what it lost within its timeouts, and says what happened.
"""

from __future__ import annotations

import math
import os
import random
import select
import time
from pathlib import Path

import pytest
from autopilot_harness import HOME_LAT_DEG, HOME_LON_DEG, Autopilot, is_type, run_cli
from pymavlink.dialects.v20 import ardupilotmega as mav

from drivers.hil import HIL_ACTUATOR_CONTROLS, HIL_GPS, HIL_SENSOR, RPM, decode_actuators
from drivers.mavlink import Encoder, Parser

GUIDED = 15
WARMUP_FRAMES = 20


def command_long(command: int, *params: float) -> mav.MAVLink_command_long_message:
    p = [*params, *[0.0] * (7 - len(params))]
    return mav.MAVLink_command_long_message(1, 1, command, 0, *p)


def healthy(ap: Autopilot) -> None:
    ap.sync()
    prearm = mav.MAV_SYS_STATUS_PREARM_CHECK
    ready = ap.expect(
        lambda m: m.get_type() == "SYS_STATUS" and bool(m.onboard_control_sensors_health & prearm),
        since=0,
        timeout_s=10.0,
    )
    assert ready is not None, "the estimator never became healthy on a still boat"


def drive_north(ap: Autopilot) -> None:
    """Armed in GUIDED, heading for a point 100 m north: the motor runs."""
    for command in (command_long(400, 1.0), command_long(176, 1.0, GUIDED)):
        ack, _ = ap.request(command, is_type("COMMAND_ACK", command=command.command))
        assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED, ap.texts_since(0)
    target = mav.MAVLink_command_int_message(
        1, 1, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 192, 0, 0, -1, 0, 0, math.nan,
        round((HOME_LAT_DEG + 0.0009) * 1e7), round(HOME_LON_DEG * 1e7), 0.0,
    )  # fmt: skip
    ack, _ = ap.request(target, is_type("COMMAND_ACK", command=192))
    assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED, ap.texts_since(0)
    ap.run(30)
    assert ap.last_command is not None and ap.last_command.throttle > 0.1


# --- a simulator that dies, in real time ---------------------------------------------------------


def test_a_dead_simulator_in_real_time_is_acted_on_within_its_timeouts(tmp_path: Path) -> None:
    """Finding 3: the last command (54 % throttle) was held for 5.6 s with no ticks and no
    heartbeat. Now the tick goes on from the monotonic clock, the outputs are made safe within
    0.5 s, the IMU failsafe acts on its own timeout and the heartbeats never stop."""
    with Autopilot(tmp_path, lockstep=False) as ap:
        healthy(ap)
        drive_north(ap)
        ap.drain_gcs()
        since = len(ap.gcs_inbox)
        died = time.monotonic()
        safe_after = None
        beats: list[float] = []
        times_boot: list[tuple[float, int]] = []
        parser = Parser()
        while (elapsed := time.monotonic() - died) < 2.0:
            ready, _, _ = select.select([ap.sim, ap.gcs], [], [], 0.05)
            if ap.sim in ready:
                for raw in parser.feed_raw(ap.sim.recv(65535)):
                    if raw.spec.msgid == HIL_ACTUATOR_CONTROLS.msgid:
                        command = decode_actuators(raw).command
                        if command.throttle == 0.0 and safe_after is None:
                            safe_after = elapsed
            if ap.gcs in ready:
                for msg in ap.gcs_parser.feed(ap.gcs.recv(65535)):
                    ap.gcs_inbox.append(msg)
                    if msg.get_type() == "HEARTBEAT":
                        beats.append(elapsed)
                    if msg.get_type() == "ATTITUDE":
                        times_boot.append((elapsed, msg.time_boot_ms))
        texts = ap.texts_since(since)
        assert safe_after is not None and safe_after < 0.5, (safe_after, texts)
        assert any("Simulator silent" in t for t in texts), texts
        assert any("IMU silent" in t for t in texts), texts
        gaps = [b - a for a, b in zip([0.0, *beats], [*beats, 2.0], strict=True)]
        assert max(gaps) < 1.2, beats
        # The vehicle's own time went on with the wall's: the ticks did not stop.
        (t0, ms0), (t1, ms1) = times_boot[0], times_boot[-1]
        assert (ms1 - ms0) / 1000 > 0.8 * (t1 - t0), times_boot


# --- a simulator restarted, and stamps from nowhere, in lockstep ----------------------------------


def test_a_restarted_simulator_is_adopted_and_said_not_waited_for(tmp_path: Path) -> None:
    """Finding 2b: a simulator restarted within sim_timeout_s froze the vehicle for 17 s."""
    with Autopilot(tmp_path) as ap:
        ap.sync()
        ap.run(200)  # 6 s of simulated time
        since = ap.mark()
        before = ap.expect(is_type("SYSTEM_TIME"), since)
        assert before is not None
        ap.time_usec = 0  # the new simulator's time starts again
        started = time.monotonic()
        ap.run(100)  # every frame answered, none waits for the old time to come back
        assert time.monotonic() - started < 20.0
        after_mark = ap.mark()
        later = ap.expect(is_type("SYSTEM_TIME"), after_mark)
        assert later is not None and later.time_boot_ms >= before.time_boot_ms + 2500
        texts = ap.texts_since(since)
        assert any("went back" in t and "following its time again" in t for t in texts), texts


def test_a_simulator_that_started_long_before_the_autopilot_listened_is_followed(
    tmp_path: Path,
) -> None:
    """`make run` in real time: the simulator's first frame heard may be seconds into its run."""
    with Autopilot(tmp_path, lockstep=False) as ap:
        ap.time_usec = 7_000_000
        ap.sync()
        ap.run(60)
        since = ap.mark()
        beat = ap.expect(is_type("SYSTEM_TIME"), since)
        assert beat is not None and 1_000 <= beat.time_boot_ms < 7_000  # ticks from its start
        assert any("followed from the vehicle's present" in t for t in ap.texts_since(0))


def test_one_hil_sensor_stamped_days_ahead_neither_freezes_nor_jumps_the_vehicle(
    tmp_path: Path,
) -> None:
    """Finding 2a: fields_updated = 0 and time_usec X s ahead stopped everything for X s."""
    with Autopilot(tmp_path) as ap:
        ap.sync()
        ap.run(WARMUP_FRAMES)
        since = ap.mark()
        encoder = Encoder(1, 51)
        hostile = encoder.pack(HIL_SENSOR, (ap.time_usec + 10**13, *([0.0] * 13), 0, 0))
        ap.send_sim_raw(hostile)
        assert ap.await_actuators(ap.time_usec + 10**13) is not None  # it asked, it is answered
        ap.run(40)
        beat = ap.expect(is_type("SYSTEM_TIME"), since)
        assert beat is not None and beat.time_boot_ms < 10**7  # the clock did not leap
        texts = ap.texts_since(since)
        assert any("refused" in t and "vehicle clock" in t for t in texts), texts
        assert ap.stop() == 0
    assert ap.summary()["rejected_samples"].get("time") == 1


# --- the process itself breaking ----------------------------------------------------------------

CRASH_AFTER_TICKS = 150
CRASHING = f"""
import sys
import autopilot.vehicle as vehicle
from autopilot.__main__ import main

real_tick = vehicle.Vehicle.tick
ticks = [0]

def tick(self, *args, **kwargs):
    ticks[0] += 1
    if ticks[0] > {CRASH_AFTER_TICKS}:
        raise RuntimeError("injected fault in the control tick")
    return real_tick(self, *args, **kwargs)

vehicle.Vehicle.tick = tick
sys.exit(main(sys.argv[1:]))
"""


def test_a_crash_leaves_safe_outputs_a_summary_with_the_reason_and_the_traceback(
    tmp_path: Path,
) -> None:
    with Autopilot(tmp_path, python_code=CRASHING) as ap:
        ap.sync()
        for _ in range(CRASH_AFTER_TICKS * 2):
            frame = ap.still_frame()
            ap.send_frame(frame)
            if ap.await_actuators(frame.last_sensor_usec, timeout_s=1.0) is None:
                break
        _out, stderr = ap.process.communicate(timeout=20)
        assert ap.process.returncode == 1
        assert "Traceback" in stderr and "injected fault" in stderr  # a bug keeps its traceback
    summary = ap.summary()
    assert summary["exit_reason"] == "crashed: RuntimeError: injected fault in the control tick"
    assert summary["control_ticks"] == CRASH_AFTER_TICKS


# --- a fuzz of the simulator link ---------------------------------------------------------------

FUZZ_DATAGRAMS = 100_000


def fuzz_datagrams(rng: random.Random, now: int, valid: bytes) -> list[bytes]:
    """Random bytes, mutated and truncated valid frames, oversized ones, and valid frames
    with hostile values, in equal shares."""
    encoder = Encoder(1, 51)
    out = []
    for i in range(FUZZ_DATAGRAMS):
        kind = i % 5
        if kind == 0:
            out.append(rng.randbytes(rng.randint(0, 300)))
        elif kind == 1:
            frame = bytearray(valid)
            for _ in range(rng.randint(1, 6)):
                frame[rng.randrange(len(frame))] = rng.randrange(256)
            out.append(bytes(frame))
        elif kind == 2:
            out.append(valid[: rng.randrange(len(valid))])
        elif kind == 3:
            # Longer than any frame: a few times a frame, now and then near UDP's limit.
            out.append(valid * (100 if i % 1000 == 3 else rng.randint(3, 8)))
        else:
            values = [rng.choice([float("nan"), float("inf"), -float("inf"), 3.4e38, 0.0])
                      for _ in range(13)]  # fmt: skip
            t = rng.choice([0, 2**64 - 1, now - 10**9, now + 10**9, now + rng.randint(-1000, 1000)])
            out.append(encoder.pack(HIL_SENSOR, (max(0, t), *values, rng.getrandbits(32), 0))
                       + encoder.pack(HIL_GPS, (t if t >= 0 else 0, rng.getrandbits(31),
                                                -rng.getrandbits(31), 0, 65535, 65535, 65535,
                                                32767, -32768, 0, 65535, 6, 255, 0, 0))
                       + encoder.pack(RPM, (float("nan"), float("inf"))))  # fmt: skip
    return out


def test_a_fuzz_of_the_simulator_link_never_crashes_freezes_or_corrupts_the_vehicle(
    tmp_path: Path,
) -> None:
    rng = random.Random(20261216)
    with Autopilot(tmp_path) as ap:
        healthy(ap)
        valid = ap.encode_frame(ap.still_frame())
        datagrams = fuzz_datagrams(rng, ap.time_usec, valid)
        started = time.monotonic()
        slowest = 0.0
        for start in range(0, FUZZ_DATAGRAMS, 500):
            for datagram in datagrams[start : start + 500]:
                ap.send_sim_raw(datagram)
            # After every 500: an honest frame is answered at once (no freeze). The flood may
            # overflow the socket's buffer and lose it, so it is resent, as the simulator does.
            frame = ap.still_frame()
            sent = time.monotonic()
            answer = None
            while answer is None and time.monotonic() - sent < 5.0:
                ap.send_frame(frame)
                answer = ap.await_actuators(frame.last_sensor_usec, timeout_s=0.1)
            assert answer is not None, "no answer to an honest frame for 5 s"
            slowest = max(slowest, time.monotonic() - sent)
            ap.drain_gcs()
        wall = time.monotonic() - started
        since = ap.mark()
        ready = ap.expect(
            lambda m: (
                m.get_type() == "SYS_STATUS"
                and bool(m.onboard_control_sensors_health & mav.MAV_SYS_STATUS_PREARM_CHECK)
            ),
            since,
            timeout_s=5.0,
        )
        assert ready is not None, "the estimator did not come out of the fuzz healthy"
        position = ap.expect(is_type("GLOBAL_POSITION_INT"), since)
        assert position is not None
        assert abs(position.lat * 1e-7 - HOME_LAT_DEG) < 1e-4  # nothing hostile was believed
        assert abs(position.lon * 1e-7 - HOME_LON_DEG) < 1e-4
        assert ap.stop() == 0
    summary = ap.summary()
    print(
        f"\nsimulator-link fuzz: {FUZZ_DATAGRAMS} datagrams in {wall:.1f} s, slowest honest "
        f"answer {slowest * 1e3:.0f} ms; bad packets {summary['bad_packets']['sim']}; "
        f"refused samples {summary['rejected_samples']}"
    )
    assert summary["sim_time_s"] < 3600  # no hostile time moved the clock


# --- a ground-station radio too slow for every stream ---------------------------------------------


def test_a_57600_baud_radio_keeps_heartbeats_acks_and_missions_while_streams_thin(
    tmp_path: Path,
) -> None:
    master, slave = os.openpty()
    os.set_blocking(master, False)
    try:
        path = os.ttyname(slave)
        with Autopilot(tmp_path, gcs_url=f"{path}:57600") as ap:
            ap.sync()
            encoder, parser = Encoder(255, 190), Parser(stream=True)
            received = bytearray()
            seen: list[mav.MAVLink_message] = []

            def pump(seconds: float) -> None:
                end = time.monotonic() + seconds
                while True:
                    ap.step()  # lockstep at full speed: far more telemetry than 57600 carries
                    try:
                        data = os.read(master, 65536)
                    except BlockingIOError:
                        data = b""
                    received.extend(data)
                    seen.extend(parser.feed(data))
                    if time.monotonic() >= end:
                        return

            pump(0.5)
            os.write(master, encoder.encode(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)))
            counted_from, bytes_from = time.monotonic(), len(received)
            pump(3.0)
            rate = (len(received) - bytes_from) / (time.monotonic() - counted_from)
            os.write(master, encoder.encode(command_long(512, 148.0)))  # AUTOPILOT_VERSION
            items = 4
            os.write(master, encoder.encode(mav.MAVLink_mission_count_message(1, 1, items, 0)))
            deadline = time.monotonic() + 15
            answered = 0  # requests are answered each time, a re-request included
            while time.monotonic() < deadline:
                pump(0.0)  # one frame: the upload's timeouts run on the vehicle's fast clock
                for msg in seen[answered:]:
                    if msg.get_type() == "MISSION_REQUEST_INT":
                        item = mav.MAVLink_mission_item_int_message(
                            1, 1, msg.seq, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 16, 0, 1,
                            0, 2, 0, float("nan"), round((HOME_LAT_DEG + 1e-4 * msg.seq) * 1e7),
                            round(HOME_LON_DEG * 1e7), 0, 0,
                        )  # fmt: skip
                        os.write(master, encoder.encode(item))
                answered = len(seen)
                if any(m.get_type() == "MISSION_ACK" for m in seen):
                    break
            kinds = [m.get_type() for m in seen]
            assert rate < 57600 / 10, rate  # within the radio's bytes per second
            assert kinds.count("HEARTBEAT") >= 3
            assert any(m.get_type() == "COMMAND_ACK" and m.command == 512 for m in seen), (
                "no ack through the thinned link"
            )
            acks = [m for m in seen if m.get_type() == "MISSION_ACK"]
            texts = [m.text for m in seen if m.get_type() == "STATUSTEXT"]
            assert acks and acks[-1].type == mav.MAV_MISSION_ACCEPTED, texts[-5:]
            assert any("thinning" in t for t in texts), texts
            assert ap.stop() == 0
        dropped = ap.summary()["telemetry_dropped"]["gcs0"]
        assert dropped and "HEARTBEAT" not in dropped and "COMMAND_ACK" not in dropped
    finally:
        os.close(master)
        os.close(slave)


def test_a_watchdog_that_would_never_fire_is_refused(tmp_path: Path) -> None:
    config = tmp_path / "ap.toml"
    config.write_text("[links]\nsim_timeout_s = 1e300\n")
    result = run_cli(["--config", str(config), "--log-dir", str(tmp_path)])
    assert result.returncode == 2 and "sim_timeout_s" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


pytestmark = pytest.mark.timeout(180)
