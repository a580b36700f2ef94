"""The autopilot's configuration: precedence, and one-line errors that name the key."""

from __future__ import annotations

from pathlib import Path

import pytest

from autopilot.config import load_config
from drivers.tomlconfig import ConfigError


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "autopilot.toml"
    path.write_text(text)
    return path


def test_flag_beats_environment_beats_file(tmp_path: Path) -> None:
    path = write(tmp_path, '[links]\nsysid = 3\nlog_dir = "from-file"\n')
    config = load_config(path, environ={"JETPILOT_SYSID": "4"})
    assert config.links.sysid == 4 and config.links.log_dir == "from-file"
    config = load_config(path, environ={"JETPILOT_SYSID": "4"}, overrides={"sysid": 5})
    assert config.links.sysid == 5
    assert load_config(path, environ={}).links.sysid == 3


def test_repository_config_matches_the_simulators_magnetometer() -> None:
    config = load_config()
    assert config.estimator.mag_declination_deg == 5.0
    assert config.links.gcs == ("udpout:127.0.0.1:14550",)


@pytest.mark.parametrize(
    "text, message",
    [
        ("links = 5\n", "links: must be a table"),
        ("estimator = 'x'\n", "estimator: must be a table"),
        ("[bogus]\n", "bogus: unknown section"),
        ("[links]\nsysid = 0\n", "links.sysid: must be >= 1, got 0"),
        ("[links]\nactuators = 'rc'\n", "links.actuators: must be one of hil, servo, dronecan"),
        ("[params]\nWP_RADIUS = -1\n", "params.WP_RADIUS:"),
        ("[params]\nNOPE = 1\n", "params.NOPE: no such parameter"),
        ("[estimator]\ngps_timeout_s = -1\n", "estimator.gps_timeout_s: must be > 0"),
    ],
)
def test_bad_values_are_one_line_errors_naming_the_key(
    tmp_path: Path, text: str, message: str
) -> None:
    with pytest.raises(ConfigError) as info:
        load_config(write(tmp_path, text), environ={})
    assert message in str(info.value) and "\n" not in str(info.value)


def test_a_bad_flag_is_named_as_the_flag(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"^--sysid: must be <= 255, got 300$"):
        load_config(write(tmp_path, ""), environ={}, overrides={"sysid": 300})
