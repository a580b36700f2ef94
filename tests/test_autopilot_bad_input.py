"""Bad input from outside the real autopilot process: non-finite and out-of-range samples,
time going backwards, UDP garbage on both links, a silent simulator, and bad command lines.

Each test has its own process because each asserts its own counters in summary.json.
"""

from __future__ import annotations

import math
import socket
import time
from pathlib import Path

from autopilot_harness import (
    HOST,
    QUICK_WATCHDOG_TOML,
    Autopilot,
    Frame,
    home_fix,
    recv_until,
    run_cli,
    still_imu,
)
from pymavlink.dialects.v20 import ardupilotmega as mav

from drivers.samples import ImuSample

NAN_GYRO = (math.nan, 0.0, 0.0)
WARMUP_FRAMES = 20


def with_nan_gyro(frame: Frame, index: int) -> Frame:
    sample = frame.imu[index]
    frame.imu[index] = ImuSample(sample.time_usec, sample.accel_mps2, NAN_GYRO)
    return frame


def stopped_summary(ap: Autopilot) -> dict[str, object]:
    assert ap.stop() == 0, ap.stderr
    assert "Traceback" not in ap.stderr
    return ap.summary()


def test_out_of_range_gps_is_rejected_counted_and_reported_once(tmp_path: Path) -> None:
    # HIL_GPS carries latitude as int32 degE7, so NaN cannot reach the wire; 95 deg can.
    bad_fixes = 4
    with Autopilot(tmp_path) as ap:
        ap.sync()
        ap.run(WARMUP_FRAMES)
        since = ap.mark()
        for _ in range(bad_fixes):
            frame = ap.still_frame(gps=False)
            frame.gps = [home_fix(frame.last_sensor_usec, lat_deg=95.0)]
            ap.step(frame)
        ap.run(10)  # still answering, now with good fixes again
        texts = [t for t in ap.texts_since(since) if "GPS rejected" in t]
        assert len(texts) == 1 and "95" in texts[0], ap.texts_since(since)
        summary = stopped_summary(ap)
    assert summary["rejected_samples"] == {"gps": bad_fixes}
    counters = summary["estimator_counters"]
    assert isinstance(counters, dict) and counters["gps_bad"] == bad_fixes


def test_nan_gyro_keeps_the_process_answering_and_is_reported_once(tmp_path: Path) -> None:
    with Autopilot(tmp_path) as ap:
        ap.sync()
        ap.run(WARMUP_FRAMES)
        since = ap.mark()
        for _ in range(5):
            ap.step(with_nan_gyro(ap.still_frame(), 1))
        ap.run(10)
        texts = [t for t in ap.texts_since(since) if "non-finite" in t]
        assert len(texts) == 1 and "gyro" in texts[0], ap.texts_since(since)
        stopped_summary(ap)


def test_nan_gyro_samples_are_counted_in_the_summary(tmp_path: Path) -> None:
    bad_samples = 5
    with Autopilot(tmp_path) as ap:
        ap.sync()
        ap.run(WARMUP_FRAMES)
        for _ in range(bad_samples):
            ap.step(with_nan_gyro(ap.still_frame(), 1))
        summary = stopped_summary(ap)
    counters = summary["estimator_counters"]
    rejected = summary["rejected_samples"]
    assert isinstance(counters, dict) and isinstance(rejected, dict)
    assert rejected.get("imu", 0) + counters["imu_bad"] >= bad_samples, summary


def test_a_frame_ending_in_a_nan_sample_still_gets_its_lockstep_answer(tmp_path: Path) -> None:
    with Autopilot(tmp_path) as ap:
        ap.sync()
        ap.run(WARMUP_FRAMES)
        frame = with_nan_gyro(ap.still_frame(), -1)
        ap.send_frame(frame)
        assert ap.await_actuators(frame.last_sensor_usec, timeout_s=1.0) is not None


def test_time_going_backwards_is_rejected_and_counted(tmp_path: Path) -> None:
    with Autopilot(tmp_path) as ap:
        ap.sync()
        ap.run(WARMUP_FRAMES)
        since = ap.mark()
        now = ap.time_usec
        # The same three instants again (a repeat), then a frame 100 ms in the past.
        repeat = Frame([still_imu(now - 20_000), still_imu(now - 10_000), still_imu(now)])
        ap.step(repeat)
        past = Frame([still_imu(now - 100_000 + 10_000 * i) for i in range(3)])
        ap.step(past)
        ap.run(10)
        texts = ap.texts_since(since)
        imu_texts = [t for t in texts if t.startswith("IMU rejected")]
        assert len(imu_texts) == 1 and "not after" in imu_texts[0], texts
        summary = stopped_summary(ap)
    rejected = summary["rejected_samples"]
    counters = summary["estimator_counters"]
    assert isinstance(rejected, dict) and isinstance(counters, dict)
    assert rejected["imu"] == counters["imu_bad"] == 6
    assert rejected["mag"] == counters["mag_bad"] == 6
    assert counters["imu_gaps"] == 0  # the good frames after them carry straight on


def test_udp_garbage_on_both_links_is_counted_and_the_process_keeps_answering(
    tmp_path: Path,
) -> None:
    with Autopilot(tmp_path) as ap:
        ap.sync()
        ap.run(5)
        header = bytes([0xFD, 9, 0, 0, 0, 255, 190, 0, 0, 0])  # a HEARTBEAT header
        ap.send_gcs_raw(b"not mavlink at all")
        ap.send_gcs_raw(header + bytes(11))  # the CRC cannot match
        ap.send_sim_raw(b"\x00\x01\x02 noise")
        ap.send_sim_raw(header[:6])  # cut short
        ap.run(5)
        # The ground-station link still answers requests after its garbage.
        read = mav.MAVLink_param_request_read_message(1, 1, b"WP_RADIUS", -1)
        reply, _ = ap.request(read, lambda m: m.get_type() == "PARAM_VALUE")
        assert reply is not None
        summary = stopped_summary(ap)
    bad = summary["bad_packets"]
    assert bad == {
        "gcs0": {"bad_prefix": 1, "crc": 1},
        "sim": {"bad_prefix": 1, "truncated": 1},
    }


def test_silent_simulator_heartbeats_go_on_and_the_silence_is_reported(tmp_path: Path) -> None:
    with Autopilot(tmp_path, config_text=QUICK_WATCHDOG_TOML) as ap:
        ap.sync()
        ap.run(10)
        since = ap.mark()
        silent_from = time.monotonic()
        heartbeats = []
        # 2.6 s of silence: QGroundControl drops a vehicle after 3.5 s without heartbeats.
        while time.monotonic() - silent_from < 2.6:
            _match, fresh = recv_until(ap.gcs, ap.gcs_parser, lambda _m: False, 0.2)
            ap.gcs_inbox.extend(fresh)
            arrived = time.monotonic() - silent_from
            heartbeats += [arrived for m in fresh if m.get_type() == "HEARTBEAT"]
        texts = ap.texts_since(since)
        assert any("Simulator silent" in t for t in texts), texts
        assert len(heartbeats) >= 2, heartbeats
        gaps = [b - a for a, b in zip([0.0, *heartbeats], [*heartbeats, 2.6], strict=True)]
        assert max(gaps) < 1.6, heartbeats
        # The simulator comes back: lockstep answers resume and the vehicle says so.
        ap.run(5)
        assert any("Simulator back" in t for t in ap.texts_since(since))
        summary = stopped_summary(ap)
    assert summary["sim_silences"] == 1


# --- bad command lines -----------------------------------------------------------------------


def assert_usage_error(args: list[str], mentions: str) -> None:
    result = run_cli(args)
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and mentions in lines[0], result.stderr


def test_missing_config_is_a_usage_error(tmp_path: Path) -> None:
    assert_usage_error(
        ["--config", str(tmp_path / "missing.toml"), "--log-dir", str(tmp_path)], "missing.toml"
    )


def test_sysid_zero_is_a_usage_error(tmp_path: Path) -> None:
    assert_usage_error(["--sysid", "0", "--log-dir", str(tmp_path)], "sysid")


def test_bogus_sim_url_is_a_usage_error(tmp_path: Path) -> None:
    assert_usage_error(["--sim", "bogus:1", "--log-dir", str(tmp_path)], "bogus:1")


def test_port_in_use_is_a_usage_error(tmp_path: Path) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind((HOST, 0))
        port = taken.getsockname()[1]
        assert_usage_error(["--sim", f"udpin:{HOST}:{port}", "--log-dir", str(tmp_path)], "in use")


# --- non-finite command parameters -----------------------------------------------------------

CONTRACT_COMMANDS = (400, 176, 300, 20, 192, 178, 179, 224, 410, 511, 512, 520, 246, 31000)
# Those whose meaning is in their parameters: a non-finite one cannot be accepted.
NEEDS_PARAMS = {400, 176, 178, 179, 192, 224, 246, 511, 512, 31000}


def test_non_finite_command_params_get_an_ack_and_never_crash(tmp_path: Path) -> None:
    with Autopilot(tmp_path) as ap:
        ap.sync()
        ap.run(WARMUP_FRAMES)
        for command in CONTRACT_COMMANDS:
            for value in (math.nan, math.inf, -math.inf):
                params = [value] * 7
                if command == 176:
                    params[0] = 1.0  # custom mode enabled: the NaN is the mode itself
                long = mav.MAVLink_command_long_message(1, 1, command, 0, *params)
                ack, _ = ap.request(long, lambda m, c=command: _ack_for(m, c), timeout_s=1.0)
                assert ack is not None, f"no COMMAND_ACK for {command} with {value}"
                if command in NEEDS_PARAMS:
                    assert ack.result != mav.MAV_RESULT_ACCEPTED, (command, value)
                as_int = mav.MAVLink_command_int_message(
                    1, 1, 0, command, 0, 0, *params[:4], 2**31 - 1, 2**31 - 1, value
                )
                ack, _ = ap.request(as_int, lambda m, c=command: _ack_for(m, c), timeout_s=1.0)
                assert ack is not None, f"no COMMAND_ACK for COMMAND_INT {command} with {value}"
        ap.run(5)
        stopped_summary(ap)


def _ack_for(msg: mav.MAVLink_message, command: int) -> bool:
    return msg.get_type() == "COMMAND_ACK" and msg.command == command
