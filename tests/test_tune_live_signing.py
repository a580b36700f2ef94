"""The live tune on a link that requires MAVLink signing: `--signing-key FILE` (issue 15).

The real autopilot and simulator (the default boat in real time: nothing here needs it
faster, and a faster one would load the machine for nothing) with the ground-station
link in `[links] signed` and the key given with the autopilot's own
`--signing-key`, so the vehicle signs what it sends there and drops what is not
signed with its key (but heartbeats). `python -m autopilot.tune --connect` with
the same key file connects, reads the gains (PARAM_REQUEST_READ, each answered)
and asks to start; the answer no ends it there (exit 3, gains unchanged).
Without the key it hears nothing it can check: no vehicle. The session's own
writer (its Station with the key, as `--signing-key` builds it) then sets a gain
with PARAM_SET, verified by the vehicle's echo, and puts it back.

Cost: about 10 s (one start of both processes, two short tunes that stop at the
question or at the connect timeout, one write).
"""

from __future__ import annotations

import asyncio
import hashlib
import subprocess
import sys
import time
from pathlib import Path

import pytest
from autopilot_harness import QUICK_WATCHDOG_TOML, REPO, free_udp_port
from gcs_clients import Boat

from autopilot.tune_live.abort import Abort
from autopilot.tune_live.plan import build_plan
from autopilot.tune_live.session import LiveOptions, LiveTune
from autopilot.tune_live.station import Station
from drivers.links import open_link
from drivers.mavlink import Signing
from drivers.mavlink.signing import unix_to_timestamp

pytestmark = pytest.mark.timeout(120)
KEY = hashlib.sha256(b"the owner's passphrase").digest()


def tune(port: int, tmp_path: Path, name: str, *extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "autopilot.tune", "--connect", f"udpout:127.0.0.1:{port}",
         "--tlog", str(tmp_path / f"{name}.tlog"), "--connect-timeout", "3", *extra],
        cwd=REPO, input="n\n", capture_output=True, text=True, timeout=60,
    )  # fmt: skip


def test_the_live_tune_signs_for_a_link_that_requires_it(tmp_path: Path) -> None:
    key_file = tmp_path / "boat.key"
    key_file.write_text(KEY.hex() + "\n")
    port = free_udp_port()
    url = f"udpin:127.0.0.1:{port}"
    config = QUICK_WATCHDOG_TOML.replace("[links]\n", f'[links]\nsigned = ["{url}"]\n')
    with Boat(
        tmp_path / "boat", [url], speedup=1.0, config_text=config,
        autopilot_args=["--signing-key", str(key_file)],
    ):  # fmt: skip
        signed = tune(port, tmp_path, "signed", "--signing-key", str(key_file))
        assert signed.returncode == 3, signed.stdout[-2000:] + signed.stderr[-2000:]
        assert "gains now: HDG_KP=3" in signed.stdout, signed.stdout[-2000:]
        assert "Start the manoeuvre?" in signed.stdout
        assert "not started: the user said no" in signed.stderr, signed.stderr
        assert "gains unchanged" in signed.stderr

        unsigned = tune(port, tmp_path, "unsigned")
        assert unsigned.returncode == 3, unsigned.stderr
        assert "no vehicle heartbeat" in unsigned.stderr, unsigned.stderr
        assert "gains now" not in unsigned.stdout

        async def write_and_restore() -> tuple[float, float]:
            link = await open_link(f"udpout:127.0.0.1:{port}")
            station = Station(link, 255, signing=Signing(KEY, unix_to_timestamp(time.time())))
            options = LiveOptions(f"udpout:127.0.0.1:{port}", build_plan(), tmp_path / "unused")
            live = LiveTune(station, options, Abort(wake=station.wake))
            tasks = [asyncio.create_task(station.read_forever()),
                     asyncio.create_task(station.heartbeat_forever())]  # fmt: skip
            try:
                await live.connect()
                old = live.old["WP_SPEED"]
                await station.set_param("WP_SPEED", old + 0.5)  # verified by its echo
                now = await station.read_param("WP_SPEED")
                await station.set_param("WP_SPEED", old)
                return old, now
            finally:
                for task in tasks:
                    task.cancel()
                link.close()

        old, now = asyncio.run(write_and_restore())
        assert now == pytest.approx(old + 0.5)


def test_a_bad_key_file_is_one_line_and_exit_code_2(tmp_path: Path) -> None:
    bad = tmp_path / "short.key"
    bad.write_text("abcd\n")
    for path, reason in ((tmp_path / "nope.key", "no such file"), (bad, "64 hex digits")):
        proc = subprocess.run(
            [sys.executable, "-m", "autopilot.tune", "--connect", "udpout:127.0.0.1:9",
             "--signing-key", str(path)],
            cwd=REPO, capture_output=True, text=True, timeout=30,
        )  # fmt: skip
        lines = proc.stderr.strip().splitlines()
        assert proc.returncode == 2 and len(lines) == 1 and reason in lines[0], proc.stderr
    log = tmp_path / "x.tlog"
    log.write_bytes(b"")
    proc = subprocess.run(
        [sys.executable, "-m", "autopilot.tune", str(log), "--signing-key", str(bad)],
        cwd=REPO, capture_output=True, text=True, timeout=30,
    )  # fmt: skip
    assert proc.returncode == 2 and "--signing-key is for the live tune" in proc.stderr
