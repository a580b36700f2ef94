"""The flight-controller backends in the autopilot's config: flags, tables, routes. Instant."""

from __future__ import annotations

from pathlib import Path

import pytest

from autopilot.config import load_config
from drivers.fc import ServoOutput, ServoSettings
from drivers.samples import ActuatorCommand
from drivers.tomlconfig import ConfigError


def config(tmp_path: Path, text: str, **flags: object):  # type: ignore[no-untyped-def]
    path = tmp_path / "autopilot.toml"
    path.write_text(text, encoding="utf-8")
    return load_config(path, environ={}, overrides=flags)


def test_fc_and_servo_need_the_fc_link(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="--fc: the flight controller's link is needed"):
        config(tmp_path, "", sensors="fc")
    with pytest.raises(ConfigError, match="--fc"):
        config(tmp_path, "", sensors="hil", actuators="servo")
    ok = config(tmp_path, "", sensors="fc", fc="/dev/ttyACM0:115200", actuators="servo")
    assert ok.links.actuators == "servo" and ok.fc.sysid == 255


def test_the_tables_are_typed_and_bounded(tmp_path: Path) -> None:
    text = """
[fc]
imu_hz = 40.0
imu_message = "SCALED_IMU2"
[servo]
method = "set_servo"
[servo.motor]
channel = 5
min_us = 1000
trim_us = 1000
max_us = 1900
reversed = true
"""
    loaded = config(tmp_path, text, sensors="fc", fc="tcp:10.0.0.2:5760")
    assert loaded.fc.imu_hz == 40.0 and loaded.fc.imu_message == "SCALED_IMU2"
    assert loaded.servo.method == "set_servo" and loaded.servo.motor.channel == 5
    for bad, reason in (
        ("[fc]\nimu_hz = 1000.0\n", "imu_hz"),
        ("[fc]\nimu_message = \"RAW\"\n", "imu_message"),
        ("[servo]\nmethod = \"pwm\"\n", "method"),
        ("[servo.nozzle]\nmin_us = 1600\n", "min_us <= trim_us"),
        ("[servo.bucket]\nchannel = 3\n", "three different channels"),
        ("[servo]\nrate_hz = 5.0\n", "rate_hz"),
    ):
        with pytest.raises(ConfigError, match=reason):
            config(tmp_path, bad, sensors="fc", fc="tcp:10.0.0.2:5760")


def test_fc_with_nmea_takes_position_and_heading_from_the_receiver(tmp_path: Path) -> None:
    both = config(tmp_path, "", sensors="fc,nmea:/dev/ttyUSB1:38400", fc="/dev/ttyACM0:115200")
    assert dict(both.routes) == {"imu": "fc", "mag": "fc", "gps": "nmea", "heading": "nmea"}
    own = config(tmp_path, '[routes]\ngps = "fc"\n', sensors="fc,nmea:/dev/ttyUSB1:38400",
                 fc="/dev/ttyACM0:115200")  # fmt: skip
    assert dict(own.routes) == {"gps": "fc"}


def test_pulses_from_the_command_with_trim_as_the_safe_value() -> None:
    settings = ServoSettings()
    assert settings.pulses(ActuatorCommand(0, 0.0, 0.0, 0.0)) == {3: 1000, 1: 1500, 4: 1100}
    assert settings.pulses(ActuatorCommand(0, 1.0, -1.0, 1.0)) == {3: 2000, 1: 1100, 4: 1900}
    assert settings.pulses(ActuatorCommand(0, 2.0, 0.25, -1.0)) == {3: 2000, 1: 1600, 4: 1100}
    mirrored = ServoOutput(channel=1, min_us=1000, trim_us=1400, max_us=2000, reversed=True)
    assert (mirrored.pwm(0.5, signed=True), mirrored.pwm(-0.5, signed=True)) == (1200, 1700)
