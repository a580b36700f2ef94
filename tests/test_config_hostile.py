"""Issue 8, finding 8: a hostile config file ends in one line that names the file.

A config of 5,000 nested '[' used to end in a RecursionError traceback (tomllib
parses nesting by recursion), and a binary file's error did not say which file.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from autopilot_harness import run_cli

from drivers.tomlconfig import ConfigError, read_toml


def test_deep_nesting_is_a_config_error_naming_the_file(tmp_path: Path) -> None:
    deep = tmp_path / "deep.toml"
    deep.write_text("x = " + "[" * 5000 + "\n", encoding="ascii")
    with pytest.raises(ConfigError, match=r"deep\.toml: invalid TOML: nested too deeply"):
        read_toml(deep)


def test_a_binary_file_is_a_config_error_naming_the_file(tmp_path: Path) -> None:
    binary = tmp_path / "binary.toml"
    binary.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(ConfigError, match=r"binary\.toml: not UTF-8 text"):
        read_toml(binary)


@pytest.mark.parametrize(
    ("name", "content"),
    [("deep.toml", b"x = " + b"[" * 5000), ("binary.toml", b"\x9d\xff\x00\x01" * 64)],
)
def test_the_process_says_one_line_and_exits_2(tmp_path: Path, name: str, content: bytes) -> None:
    config = tmp_path / name
    config.write_bytes(content)
    result = run_cli(["--config", str(config)])
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    (line,) = result.stderr.strip().splitlines()
    assert name in line
