"""The state folder's files survive anything: atomic writes, backups, hostile contents.

Also the layers of a parameter's start value and the judging of what is read back.

The kill test runs a real process that rewrites one file as fast as it can (each
version 200 KB with its own checksum, so a torn write would show) and kills it
with SIGKILL at 40 seeded instants; after each kill the file and its backup must
each be a whole version, and the file the newer of the two. Cost: about 4 s.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from autopilot.mission_items import NAV_WAYPOINT, MissionItem
from autopilot.params import PARAMETERS
from autopilot.state import (
    MISSION_FILE,
    PARAMS_FILE,
    ParamLayers,
    StateDir,
    encode_mission,
    encode_params,
)
from autopilot.storage import StateWriter, backup_path, read_with_backup, write_atomic

REPO = Path(__file__).resolve().parents[1]
KILLS = 40
SEED = 12

WRITER = """
import hashlib, json, sys
from pathlib import Path
from autopilot.storage import write_atomic
path = Path(sys.argv[1])
version = int(sys.argv[2])
print("ready", flush=True)
while True:
    version += 1
    body = ("%08d" % version) * 25_000
    doc = {"version": version, "body": body, "sha": hashlib.sha256(body.encode()).hexdigest()}
    write_atomic(path, json.dumps(doc).encode())
"""


def whole_version(path: Path) -> int:
    """The version a file holds, checked against its own checksum (a torn file fails)."""
    doc = json.loads(path.read_bytes())
    assert hashlib.sha256(doc["body"].encode()).hexdigest() == doc["sha"], f"{path} is torn"
    return int(doc["version"])


def test_write_atomic_replaces_the_file_and_keeps_the_previous_one(tmp_path: Path) -> None:
    path = tmp_path / "params.json"
    write_atomic(path, b"one")
    assert path.read_bytes() == b"one" and not backup_path(path).exists()
    write_atomic(path, b"two", mode=0o600)
    assert path.read_bytes() == b"two" and backup_path(path).read_bytes() == b"one"
    assert path.stat().st_mode & 0o777 == 0o600
    assert not (tmp_path / "params.json.tmp").exists()


def parse(data: bytes) -> str:
    text = data.decode()
    if not text.startswith("ok:"):
        raise ValueError("no ok: prefix")
    return text[3:]


def test_a_corrupt_or_unreadable_file_falls_back_to_its_backup_then_to_defaults(
    tmp_path: Path,
) -> None:
    path = tmp_path / "state.json"
    assert read_with_backup(path, parse).value is None  # a first start says nothing
    assert read_with_backup(path, parse).note is None
    write_atomic(path, b"ok:old")
    write_atomic(path, b"ok:new")
    assert read_with_backup(path, parse).value == "new"
    path.write_bytes(b"\x00garbage")  # corrupt behind our back
    loaded = read_with_backup(path, parse)
    assert loaded.value == "old" and loaded.source == backup_path(path)
    assert loaded.note == f"{path}: corrupt (no ok: prefix); using the backup state.json.bak"
    backup_path(path).write_bytes(b"also garbage")
    loaded = read_with_backup(path, parse)
    assert loaded.value is None and loaded.note is not None
    assert loaded.note.endswith("using the defaults") and "\n" not in loaded.note
    path.unlink()
    path.mkdir()  # unreadable as a file
    loaded = read_with_backup(path, parse)
    assert loaded.value is None and "unreadable" in (loaded.note or "")


def test_the_writer_keeps_the_newest_contents_and_reports_a_failure_once(tmp_path: Path) -> None:
    writer = StateWriter()
    try:
        for n in range(50):
            writer.submit(tmp_path / "a.json", f"ok:{n}".encode())
        assert writer.flush()
        assert (tmp_path / "a.json").read_bytes() == b"ok:49"
        assert writer.writes <= 50
        blocked = tmp_path / "not-a-folder"
        blocked.write_text("a file")
        writer.submit(blocked / "b.json", b"x")
        writer.submit(blocked / "b.json", b"y")
        assert writer.flush()
        (line,) = writer.take_events()
        assert "cannot be saved" in line and "the previous copy stays" in line
    finally:
        writer.close()
    writer.close()  # idempotent
    with pytest.raises(RuntimeError):
        writer.submit(tmp_path / "c.json", b"")


def test_kill_9_at_any_instant_leaves_the_old_or_the_new_file_never_a_broken_one(
    tmp_path: Path,
) -> None:
    rng = random.Random(SEED)
    path = tmp_path / "params.json"
    newest = 0
    completed = 0
    started = time.monotonic()
    for _ in range(KILLS):
        process = subprocess.Popen(
            [sys.executable, "-c", WRITER, str(path), str(newest)],
            cwd=REPO,
            stdout=subprocess.PIPE,
            text=True,
            env={**os.environ, "PYTHONPATH": str(REPO)},
        )
        try:
            assert process.stdout is not None and process.stdout.readline() == "ready\n"
            time.sleep(rng.uniform(0.0, 0.05))  # the instant of the kill: seeded
        finally:
            process.send_signal(signal.SIGKILL)
            process.wait(timeout=10)
        if not path.exists():
            continue  # killed before the first rename: nothing was ever promised
        version = whole_version(path)
        if backup_path(path).exists():
            assert whole_version(backup_path(path)) <= version  # equal: killed before the rename
        assert version >= newest
        completed += version - newest
        newest = version
    elapsed = time.monotonic() - started
    print(
        f"\nkill -9: {KILLS} kills in {elapsed:.1f} s, {completed} versions completed between "
        "them; the file and its backup were whole every time"
    )
    assert completed > KILLS  # the kills did land in the middle of a stream of writes


# --- the state folder's contents are hostile input too -----------------------------------


def test_stored_parameters_that_do_not_fit_are_left_out_and_said(tmp_path: Path) -> None:
    state = StateDir(tmp_path)
    (tmp_path / PARAMS_FILE).write_bytes(
        encode_params({"WP_SPEED": 2.0, "NOT_A_PARAM": 1.0, "WP_RADIUS": 500.0})
    )
    values = state.load_params(PARAMETERS)
    assert values == {"WP_SPEED": 2.0}
    notes = state.take_notes()
    assert len(notes) == 2 and all(PARAMS_FILE in n and "left out" in n for n in notes)
    state.close()


def test_a_stored_mission_is_judged_as_an_upload_and_nan_survives(tmp_path: Path) -> None:
    state = StateDir(tmp_path)
    home = MissionItem(0, NAV_WAYPOINT, 0, 0, 0, 0, 0, 37.98, 23.72, 0)
    leg = MissionItem(1, NAV_WAYPOINT, 3, math.nan, 0, 0, 0, 37.99, 23.72, 0)
    (tmp_path / MISSION_FILE).write_bytes(encode_mission([home, leg]))
    (loaded_home, loaded_leg) = state.load_mission()
    assert loaded_home == home and math.isnan(loaded_leg.param1) and loaded_leg.lat_deg == 37.99
    bad = MissionItem(1, NAV_WAYPOINT, 3, 0, 0, 0, 0, 95.0, 23.72, 0)  # latitude 95
    (tmp_path / MISSION_FILE).write_bytes(encode_mission([home, bad]))
    assert state.load_mission() == []
    (note,) = state.take_notes()
    assert "latitude" in note and note.endswith("using the defaults")
    state.close()


def test_the_layers_give_the_precedence_the_readme_promises() -> None:
    layers = ParamLayers(
        config_file={"A": 1.0, "B": 1.0, "C": 1.0, "D": 1.0},
        stored={"A": 2.0, "B": 2.0, "C": 2.0},
        environment={"A": 3.0, "B": 3.0},
        command_line={"A": 4.0},
    )
    assert layers.startup_values() == {"A": 4.0, "B": 3.0, "C": 2.0, "D": 1.0}
    assert layers.startup_values(with_stored=False)["C"] == 1.0
    assert [layers.origin(n) for n in "ABCDE"] == [
        "the command line", "the environment", "the stored parameters", "the config file",
        "the defaults",
    ]  # fmt: skip
