"""`python -m autopilot.replay`: every bad input is one line on stderr and exit code 2.

In-process through `main` (a traceback would fail the test as an exception),
and one real process to show the same at the shell. About 1 s.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav
from replay_logs import UNIX_BASE_USEC, record, write_session

from autopilot.replay.__main__ import PROG, main
from drivers.mavlink import Encoder

ROOT = Path(__file__).resolve().parent.parent


def _fails(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"{PROG}: error: "), err
    return err


@pytest.fixture
def good_log(tmp_path: Path) -> Path:
    return write_session(tmp_path / "good.tlog", duration_s=2.0).path


@pytest.mark.parametrize(
    ("content", "why"),
    [
        (None, "no such file"),
        (b"", "empty file"),
        (b"%PDF-1.7 not a telemetry log\n" * 20, "not a telemetry log"),
        (b"".join(record(UNIX_BASE_USEC + i, b"?") for i in range(64)), "no MAVLink packets"),
    ],
    ids=["missing", "empty", "not_a_log", "no_mavlink"],
)
def test_a_file_that_is_no_usable_log(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], content: bytes | None, why: str
) -> None:
    path = tmp_path / "bad.tlog"
    if content is not None:
        path.write_bytes(content)
    for extra in (
        [],
        ["--report", str(tmp_path / "out")],
        ["--to", "udpout:127.0.0.1:9"],
        ["--rerun"],
    ):
        assert why in _fails([str(path), *extra], capsys)
    assert not (tmp_path / "out").exists()  # no half-made report folder


@pytest.mark.parametrize(
    ("argv", "why"),
    [
        (["--speed", "0", "--to", "udpout:127.0.0.1:9"], "must be > 0"),
        (["--speed", "nan", "--to", "udpout:127.0.0.1:9"], "not a finite number"),
        (["--from", "-3", "--to", "udpout:127.0.0.1:9"], "must be >= 0"),
        (["--from", "99", "--to", "udpout:127.0.0.1:9"], "past the end of the log"),
        (["--loop"], "--loop needs --to URL"),
        (["--speed", "2"], "--speed needs --to URL"),
        (["--to", "carrier-pigeon:home"], "carrier-pigeon"),
        (["--rerun", "--param", "HDG_XX=2"], "no parameter HDG_XX"),
        (["--rerun", "--param", "HDG_KP=fast"], "'fast' is not a number"),
        (["--rerun", "--param", "HDG_KP=nan"], "not a finite number"),
        (["--rerun", "--param", "HDG_KP=99"], "outside [0, 20]"),
        (["--rerun", "--param", "SPD_FORM=0.5"], "must be a whole number"),
        (["--rerun", "--param", "HDG_KP"], "expected NAME=VALUE"),
        (["--refly", "--param", "=3"], "expected NAME=VALUE"),
        (["--param", "HDG_KP=2"], "--param needs --rerun or --refly"),
        (["--refly-dir", "x"], "--refly-dir needs --refly"),
    ],
)
def test_flags_that_do_not_fit(
    good_log: Path, capsys: pytest.CaptureFixture[str], argv: list[str], why: str
) -> None:
    assert why in _fails([str(good_log), *argv], capsys)


def test_a_log_with_no_sensor_messages_cannot_be_rerun(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A ground station's log of a vehicle's telemetry alone: nothing to feed the vehicle."""
    vehicle = Encoder(1, 1)
    beat = mav.MAVLink_heartbeat_message(11, 3, 1, 4, 3, 3)
    records = []
    for i in range(40):
        position = mav.MAVLink_global_position_int_message(i * 100, 379838000, 237275000,
                                                           0, 0, 0, 0, 0, 0)  # fmt: skip
        records += [
            record(UNIX_BASE_USEC + i * 100_000, vehicle.encode(m)) for m in (beat, position)
        ]
    path = tmp_path / "telemetry_only.tlog"
    path.write_bytes(b"".join(records))
    err = _fails([str(path), "--rerun"], capsys)
    assert "no sensor messages to re-run" in err and "an IMU and a GPS is missing" in err
    assert "no mission in the log to fly again" in _fails([str(path), "--refly"], capsys)


def test_a_report_folder_that_cannot_be_made(
    good_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    blocker = tmp_path / "taken"
    blocker.write_text("a file where the folder should go")
    assert "cannot make the report folder" in _fails(
        [str(good_log), "--report", str(blocker)], capsys
    )


def test_the_summary_and_the_real_process(good_log: Path, tmp_path: Path) -> None:
    ok = subprocess.run(
        [sys.executable, "-m", "autopilot.replay", str(good_log), "--json"],
        cwd=ROOT, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert ok.returncode == 0, ok.stderr
    summary = json.loads(ok.stdout)
    for key in ("messages", "bad_data", "log_duration_s", "wall_time_s"):  # CONTRACT.md's keys
        assert key in summary
    assert summary["vehicle"] == "1/1" and summary["ground_stations"] == ["255/190"]
    missing = subprocess.run(
        [sys.executable, "-m", "autopilot.replay", str(tmp_path / "nope.tlog")],
        cwd=ROOT, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert missing.returncode == 2
    assert missing.stderr == f"{PROG}: error: {tmp_path / 'nope.tlog'}: no such file\n"
    helped = subprocess.run(
        [sys.executable, "-m", "autopilot.replay", "--help"],
        cwd=ROOT, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    for flag in ("--to", "--speed", "--from", "--loop", "--report", "--json", "--rerun",
                 "--param", "--refly"):  # fmt: skip
        assert flag in helped.stdout
