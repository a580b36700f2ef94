"""What the boat keeps, through the real `python -m autopilot` process (issue 12, item 1).

One state folder across several starts of the process: the precedence of the
parameter layers (command line > environment > stored > config file > defaults),
a ground station's set and mission kept for the next start, PREFLIGHT_STORAGE's
reset answered as ArduPilot answers it and applied by a reboot, a corrupt file
reported in one line with the backup used, and kill -9 during a burst of
parameter sets, twice, never leaving a file the next start cannot read.
Cost: about 18 s (six starts of the process).
"""

from __future__ import annotations

import math
import random
import signal
import time
from pathlib import Path

import pytest
from autopilot_harness import QUICK_WATCHDOG_TOML, Autopilot, is_type
from pymavlink.dialects.v20 import ardupilotmega as mav
from test_autopilot_process import param_set, param_value, square, upload

from autopilot.state import MISSION_FILE, PARAMS_FILE, encode_params, parse_params
from autopilot.storage import backup_path, read_with_backup

pytestmark = pytest.mark.timeout(180)
CONFIG = QUICK_WATCHDOG_TOML + "\n[params]\nWP_SPEED = 1.1\nHDG_KP = 2.5\nLOIT_RADIUS = 3.0\n"
CONFIG += "WP_RADIUS = 4.0\n"


def value(ap: Autopilot, name: str) -> float:
    return float(param_value(ap, name).param_value)


def close(a: float, b: float) -> bool:
    return math.isclose(a, b, rel_tol=1e-6)  # values travel as float32


def command(ap: Autopilot, number: int, *params: float):  # type: ignore[no-untyped-def]
    values = (list(params) + [0.0] * 7)[:7]
    msg = mav.MAVLink_command_long_message(1, 1, number, 0, *values)
    ack, since = ap.request(msg, is_type("COMMAND_ACK", command=number))
    assert ack is not None, f"no COMMAND_ACK for {number}"
    return ack, since


def start(tmp_path: Path, run: str, state: Path, **kwargs: object) -> Autopilot:
    logs = tmp_path / run
    ap = Autopilot(
        logs, ["--state-dir", str(state), *kwargs.pop("args", [])],  # type: ignore[list-item]
        config_text=CONFIG, **kwargs,  # type: ignore[arg-type]
    )  # fmt: skip
    ap.sync()
    ap.run(3)
    return ap


def test_precedence_storage_reset_and_a_corrupt_file(tmp_path: Path) -> None:
    state = tmp_path / "state"
    state.mkdir()
    (state / PARAMS_FILE).write_bytes(
        encode_params({"WP_SPEED": 1.2, "HDG_KP": 2.6, "LOIT_RADIUS": 3.1})
    )
    env = {"JETPILOT_PARAM_WP_SPEED": "1.3", "JETPILOT_PARAM_HDG_KP": "2.7"}
    with start(tmp_path, "first", state, args=["--param", "WP_SPEED=1.4"], env=env) as ap:
        # command line > environment > stored > config file > defaults
        assert close(value(ap, "WP_SPEED"), 1.4)
        assert close(value(ap, "HDG_KP"), 2.7)
        assert close(value(ap, "LOIT_RADIUS"), 3.1)
        assert close(value(ap, "WP_RADIUS"), 4.0)
        assert close(value(ap, "WP_LOOKAHEAD"), 5.0)
        # COMPASS_OFS_* say the config's hard iron ([estimator] mag_offset_gauss, negated)
        assert close(value(ap, "COMPASS_OFS_X"), -20.0)
        param_set(ap, "WP_LOOKAHEAD", 7.0)
        ack, _ = upload(ap, square(3))
        assert ack.type == mav.MAV_MISSION_ACCEPTED
        assert ap.stop() == 0, ap.stderr
    stored = read_with_backup(state / PARAMS_FILE, parse_params).value
    assert stored == {"WP_SPEED": 1.2, "HDG_KP": 2.6, "LOIT_RADIUS": 3.1, "WP_LOOKAHEAD": 7.0}
    assert (state / MISSION_FILE).exists()

    with start(tmp_path, "second", state) as ap:
        assert close(value(ap, "WP_LOOKAHEAD"), 7.0) and close(value(ap, "WP_SPEED"), 1.2)
        listing = mav.MAVLink_mission_request_list_message(1, 1, 0)
        count, _ = ap.request(listing, is_type("MISSION_COUNT"))
        assert count is not None and count.count == 3
        item, _ = ap.request(
            mav.MAVLink_mission_request_int_message(1, 1, 2, 0), is_type("MISSION_ITEM_INT", seq=2)
        )
        assert item is not None and item.x == square(3)[2].x
        # PREFLIGHT_STORAGE as ArduPilot: only a reset (param1 2 or 3), then "reboot board"
        ack, _ = command(ap, mav.MAV_CMD_PREFLIGHT_STORAGE, 1.0)
        assert ack.result == mav.MAV_RESULT_DENIED
        ack, since = command(ap, mav.MAV_CMD_PREFLIGHT_STORAGE, 2.0)
        assert ack.result == mav.MAV_RESULT_ACCEPTED
        assert "All parameters reset, reboot board" in ap.texts_since(since)
        assert close(value(ap, "WP_LOOKAHEAD"), 7.0)  # until the reboot
        ack, _ = command(ap, mav.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1.0)
        assert ack.result == mav.MAV_RESULT_ACCEPTED
        assert close(value(ap, "WP_LOOKAHEAD"), 5.0) and close(value(ap, "WP_SPEED"), 1.1)
        assert ap.stop() == 0, ap.stderr
    assert read_with_backup(state / PARAMS_FILE, parse_params).value == {}

    # A corrupt file: one line, and the backup (the store before the reset) is used.
    (state / PARAMS_FILE).write_bytes(b'{"format": "jetpilot-params", "params": {')
    with start(tmp_path, "third", state) as ap:
        assert close(value(ap, "WP_LOOKAHEAD"), 7.0)
        assert ap.stop() == 0, ap.stderr
    lines = [line for line in ap.stderr.splitlines() if PARAMS_FILE in line]
    assert len(lines) == 1 and "corrupt" in lines[0] and "using the backup" in lines[0], lines


def on_disk(path: Path, speed: float, timeout_s: float = 5.0) -> None:
    """Poll the file (with a deadline) until it holds WP_SPEED = `speed`: the writer thread
    fsyncs, which takes milliseconds after the echo."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        loaded = read_with_backup(path, parse_params).value or {}
        if close(loaded.get("WP_SPEED", 0.0), speed):
            return
        time.sleep(0.005)
    raise AssertionError(f"WP_SPEED = {speed} never reached {path}")


def test_kill_9_during_parameter_sets_leaves_a_file_the_next_start_reads(tmp_path: Path) -> None:
    rng = random.Random(5)
    state = tmp_path / "state"
    allowed = {1.1}  # WP_SPEED from the config file, before any set
    loaded_values = []
    for round_ in range(3):
        with start(tmp_path, f"run{round_}", state) as ap:
            loaded = value(ap, "WP_SPEED")
            assert any(close(loaded, v) for v in allowed), (loaded, sorted(allowed))
            loaded_values.append(loaded)
            if round_ == 2:
                break
            sent = [round(1.2 + 0.01 * (40 * round_ + k), 2) for k in range(40)]
            allowed.update(sent)
            param_set(ap, "WP_SPEED", sent[0])
            on_disk(state / PARAMS_FILE, sent[0])  # one set surely kept, then a burst
            stop_at = rng.randrange(5, 35)
            for k, speed in enumerate(sent[1:]):
                ap.send_gcs(mav.MAVLink_param_set_message(1, 1, b"WP_SPEED", speed, 9))
                if k == stop_at:
                    break
            ap.process.send_signal(signal.SIGKILL)
            ap.process.wait(timeout=10)
        loaded_file = read_with_backup(state / PARAMS_FILE, parse_params)
        assert loaded_file.note is None, loaded_file.note  # whole, never fell back
        if backup_path(state / PARAMS_FILE).exists():
            assert read_with_backup(backup_path(state / PARAMS_FILE), parse_params).note is None
    assert all(v > 1.15 for v in loaded_values[1:]), loaded_values  # each kill kept a set
