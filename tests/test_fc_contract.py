"""The source and sink contracts (drivers/sources.py, drivers/sinks.py) on the flight-controller
path, over a stream loopback that cuts every chunk anywhere and over a pty-backed serial link,
with the simulated flight controller (sitl/fc.py) as the real peer. About 1.5 s each."""

from __future__ import annotations

import asyncio
import itertools
import math
from pathlib import Path

import pytest
from fc_peer import LINK_KINDS, fc_rig, until
from pymavlink.dialects.v20 import ardupilotmega as mav

from drivers.fc import FcSettings, ServoSettings
from drivers.mavlink import Encoder
from drivers.samples import ActuatorCommand, GpsFix, ImuSample, MagSample

TIMEOUT_S = 20.0


def run(coro: object) -> None:
    asyncio.run(asyncio.wait_for(coro, TIMEOUT_S))  # type: ignore[arg-type]


@pytest.fixture(params=LINK_KINDS)
def kind(request: pytest.FixtureRequest) -> str:
    return str(request.param)


def test_streams_arrive_at_their_rates_stamped_on_the_vehicle_clock(kind: str, tmp_path: Path):
    async def scenario() -> None:
        async with fc_rig(kind, tmp_path) as rig:
            await until(lambda: len(rig.sink.samples(GpsFix)) >= 6, 8.0)
            t0 = len(rig.sink.samples(ImuSample))
            start = rig.sink.now_usec()
            await until(lambda: rig.sink.now_usec() - start >= 1_000_000)
            imu_hz = len(rig.sink.samples(ImuSample)) - t0
            imus = rig.sink.samples(ImuSample)
            assert 40 <= imu_hz <= 60, imu_hz  # asked at 50 Hz
            assert all(b.time_usec > a.time_usec for a, b in itertools.pairwise(imus))
            assert rig.sink.late == []  # never ahead of the clock, never stale at delivery
            assert rig.sink.samples(MagSample)
            assert rig.source.clock.timesync_offset_usec is not None  # TIMESYNC answered
            at_rest = imus[-1].accel_mps2
            assert at_rest[2] == pytest.approx(-9.8, abs=0.5)  # FRD: z down reads -g
            assert rig.source.counters.get("other_system", 0) == 0

    run(scenario())


def test_bad_input_is_counted_said_once_and_the_stream_goes_on(kind: str, tmp_path: Path):
    async def scenario() -> None:
        async with fc_rig(kind, tmp_path) as rig:
            await until(lambda: len(rig.sink.samples(ImuSample)) > 5)
            fc = Encoder(1, 1)  # the flight controller's own ids: hostile bytes from it
            bad = [
                fc.encode(mav.MAVLink_highres_imu_message(
                    5_000_000, math.nan, 0, -9.8, 0, 0, 0, 0.2, 0, 0.4, 1013, 0, 0, 20, 0x1FFF, 0)),
                fc.encode(mav.MAVLink_raw_imu_message(5_000_000, 0, 0, 0, 1, 1, 1, 300, 0, 400)),
                fc.encode(mav.MAVLink_gps_raw_int_message(
                    5_000_000, 3, 0, 0, 0, 100, 100, 0, 0, 10)),
                b"\xfd\x09garbage\x00\x01",
            ]
            for _ in range(3):
                for data in bad:
                    rig.fc_link.send(data)
            await until(lambda: rig.source.counters.get("gps_null_island", 0) >= 3)
            counters = rig.source.counters
            assert counters.get("imu_no_data", 0) >= 3
            events = rig.source.take_events()
            assert sum("a fix at 0, 0" in e for e in events) == 1, events  # said once
            before = len(rig.sink.samples(ImuSample))
            await until(lambda: len(rig.sink.samples(ImuSample)) > before + 5)
            imus = rig.sink.samples(ImuSample)
            assert all(math.isfinite(v) for s in imus for v in s.accel_mps2)

    run(scenario())


def test_a_silent_flight_controller_is_reported(kind: str, tmp_path: Path):
    async def scenario() -> None:
        async with fc_rig(kind, tmp_path, fc=FcSettings(stale_s=0.3)) as rig:
            await until(lambda: len(rig.sink.samples(ImuSample)) > 5)
            rig.fc.stop()
            await until(lambda: rig.source.counters.get("stale", 0) == 1, 3.0)
            assert any("no IMU" in e for e in rig.source.take_events())

    run(scenario())


def test_rc_overrides_drive_the_outputs_and_close_leaves_them_safe(kind: str, tmp_path: Path):
    async def scenario() -> None:
        async with fc_rig(kind, tmp_path, servo=ServoSettings()) as rig:
            servo = rig.servo
            assert servo is not None
            outputs = rig.fc.state.outputs
            for _ in range(40):
                servo.command(ActuatorCommand(rig.sink.now_usec(), 0.5, -0.5, 1.0), True)
                await asyncio.sleep(0.02)
                if outputs[:4] == [1300, 0, 1500, 1900]:
                    break
            # nozzle -0.5: 1500 - 0.5 x 400; motor 0.5: 1000 + 0.5 x 1000; bucket 1: max.
            assert outputs[:4] == [1300, 0, 1500, 1900]
            command = rig.fc.state.command
            assert (command.throttle, command.nozzle, command.bucket) == (0.5, -0.5, 1.0)
            await until(lambda: servo.readback_seen)
            servo.close()
            await until(lambda: outputs[:4] == [1500, 0, 1000, 1100], 2.0)
            assert servo.take_events()[0].startswith("servo: servo outputs by RC_CHANNELS")

    run(scenario())


def test_a_silent_tick_makes_the_outputs_safe_by_themselves(tmp_path: Path):
    async def scenario() -> None:
        async with fc_rig("loopback-stream", tmp_path, servo=ServoSettings()) as rig:
            servo = rig.servo
            assert servo is not None
            servo.command(ActuatorCommand(rig.sink.now_usec(), 0.8, 0.0, 0.0), True)
            await until(lambda: rig.fc.state.outputs[2] == 1800)
            await until(lambda: rig.fc.state.outputs[2] == 1000, 2.0)  # no tick for 0.5 s
            assert any("no control tick" in e for e in servo.take_events())

    run(scenario())


def test_a_wrong_sysid_for_overrides_is_named_and_the_fc_ignores_them(tmp_path: Path):
    async def scenario() -> None:
        params = {"SYSID_MYGCS": 250.0}
        async with fc_rig("loopback-stream", tmp_path, fc_params=params,
                          servo=ServoSettings()) as rig:  # fmt: skip
            servo = rig.servo
            assert servo is not None
            await until(lambda: any("SYSID_MYGCS" in k for k in servo.fc_params))
            events = servo.take_events()
            assert any("only from system 250" in e and "SYSID_MYGCS=255" in e for e in events)
            servo.command(ActuatorCommand(rig.sink.now_usec(), 0.5, 0.0, 0.0), True)
            await until(lambda: rig.fc.stats.overrides_refused > 3)
            assert rig.fc.stats.overrides == 0

    run(scenario())


def test_an_output_that_does_not_follow_is_reported(tmp_path: Path):
    async def scenario() -> None:
        params = {"SERVO3_FUNCTION": 70.0}  # Throttle: Rover drives it, not the override
        settings = ServoSettings(mismatch_s=0.3)
        async with fc_rig("loopback-stream", tmp_path, fc_params=params, servo=settings) as rig:
            servo = rig.servo
            assert servo is not None
            lines: list[str] = []
            for _ in range(150):
                servo.command(ActuatorCommand(rig.sink.now_usec(), 0.6, 0.0, 0.0), True)
                await asyncio.sleep(0.02)
                lines += servo.take_events()
                if any("SERVO3 reads" in e for e in lines) and "SERVO3_FUNCTION" in servo.fc_params:
                    break
            assert any("SERVO3_FUNCTION is 70: set it to 53" in e for e in lines), lines
            assert any("SERVO3 reads 1000 us but 1600 us was asked" in e for e in lines), lines

    run(scenario())


def test_do_set_servo_drives_disabled_outputs(tmp_path: Path):
    async def scenario() -> None:
        params = {"SERVO1_FUNCTION": 0.0, "SERVO3_FUNCTION": 0.0, "SERVO4_FUNCTION": 0.0}
        async with fc_rig("loopback-stream", tmp_path, fc_params=params,
                          servo=ServoSettings(method="set_servo")) as rig:  # fmt: skip
            servo = rig.servo
            assert servo is not None
            servo.command(ActuatorCommand(rig.sink.now_usec(), 0.25, 1.0, 0.5), True)
            await until(lambda: rig.fc.state.outputs[:4] == [1900, 0, 1250, 1500])
            sent = rig.fc.stats.set_servos
            servo.command(ActuatorCommand(rig.sink.now_usec(), 0.25, 1.0, 0.5), True)
            await asyncio.sleep(0.05)
            assert rig.fc.stats.set_servos == sent  # only changed outputs are sent
            assert not [e for e in servo.take_events() if "FUNCTION is" in e]

    run(scenario())


def test_a_reboot_of_the_flight_controller_is_noticed_and_the_streams_come_back(tmp_path: Path):
    async def scenario() -> None:
        settings = FcSettings(request_timeout_s=0.5)
        async with fc_rig("loopback-stream", tmp_path, fc=settings) as rig:
            await until(lambda: len(rig.sink.samples(ImuSample)) > 20)
            rig.connection.command_long(mav.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1)
            await until(lambda: rig.source.clock.reboots == 1, 6.0)
            assert any("rebooted" in e for e in rig.source.take_events())
            count = len(rig.sink.samples(ImuSample))
            await until(lambda: len(rig.sink.samples(ImuSample)) > count + 20, 4.0)
            imus = rig.sink.samples(ImuSample)
            assert all(b.time_usec > a.time_usec for a, b in itertools.pairwise(imus))
            assert rig.sink.late == []

    run(scenario())
