"""MAVProxy, headless, against the real autopilot and simulator (issue 12, item 10).

One session, as a user would type it: the parameters fetched (all of them), one
set and read back, a QGC WPL 110 file loaded and listed back identical, GUIDED,
AUTO, arm, disarm, `rc 3 1700` in MANUAL (40 % throttle), and `signing setup`,
after which an unsigned `param set` from a second client is dropped and a signed
one taken. The simulator runs at 5x real time, so the session also shows a live
ground station at a speed-up without a GCS failsafe (item 6). Then pymavlink's
`mavlogdump.py` reads the session's tlog. Cost: about 35 s (the two processes,
MAVProxy, 92 parameters, the mission and the steps).
"""

from __future__ import annotations

import hashlib
import math
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from autopilot_harness import REPO, free_udp_port
from gcs_clients import Boat, MavProxy
from pymavlink import mavutil

from autopilot.params import Params

pytestmark = pytest.mark.timeout(300)
SPEEDUP = 5.0
PASSPHRASE = "jetpilot-test-passphrase"
HOME = (37.9838, 23.7275)
MAVLOGDUMP = Path(sys.executable).with_name("mavlogdump.py")


def wpl(path: Path) -> list[list[float]]:
    """A QGC WPL 110 file's rows, numbers only."""
    lines = path.read_text().splitlines()
    assert lines[0].startswith("QGC WPL 110"), lines[:1]
    return [[float(field) for field in line.split()] for line in lines[1:] if line.strip()]


def write_mission(path: Path) -> None:
    rows = [
        (0, 1, 0, 16, HOME[0], HOME[1]),
        (1, 0, 3, 16, HOME[0] + 0.00018, HOME[1]),
        (2, 0, 3, 16, HOME[0] + 0.00018, HOME[1] + 0.00023),
    ]
    text = ["QGC WPL 110"]
    for seq, current, frame, command, lat, lon in rows:
        text.append(f"{seq}\t{current}\t{frame}\t{command}\t0\t0\t0\t0\t{lat:.8f}\t{lon:.8f}\t0\t1")
    path.write_text("\n".join(text) + "\n")


def config_with_signing(url: str) -> str:
    text = (REPO / "configs" / "autopilot.toml").read_text()
    return text.replace("[links]\n", f'[links]\nsigned = ["{url}"]\ntrusted = ["{url}"]\n', 1)


class SecondClient:
    """Another station on the same link, with pymavlink: signs or not, as told."""

    def __init__(self, port: int) -> None:
        # MAVLink 2 from the first packet (mavutil switches only after hearing one, and then
        # for the whole process, through this same variable).
        os.environ["MAVLINK20"] = "1"
        mavutil.set_dialect("ardupilotmega")
        self.conn: Any = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=254, source_component=190,
            dialect="ardupilotmega",
        )  # fmt: skip
        self.conn.mav.robust_parsing = True

    def param_set(self, name: str, value: float) -> None:
        self.conn.mav.param_set_send(1, 1, name.encode(), value, 9)

    def echo(self, name: str, value: float, timeout_s: float) -> bool:
        """Whether a PARAM_VALUE of `name` = `value` comes within `timeout_s`."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            msg = self.conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.2)
            if (
                msg is not None
                and msg.param_id == name
                and math.isclose(msg.param_value, value, rel_tol=1e-6)
            ):
                return True
        return False


def test_a_mavproxy_session_and_its_tlog(tmp_path: Path) -> None:
    port = free_udp_port()
    url = f"udpin:127.0.0.1:{port}"
    mission = tmp_path / "mission.txt"
    write_mission(mission)
    with Boat(
        tmp_path / "boat", [url], speedup=SPEEDUP, config_text=config_with_signing(url)
    ) as boat:
        with MavProxy(f"udpout:127.0.0.1:{port}", tmp_path) as mp:
            mp.expect(r"AP: Home set at", timeout_s=30.0)
            mark = mp.send("param fetch")
            received = mp.expect(r"Received (\d+) parameters", mark, timeout_s=20.0)
            assert int(received.group(1)) == len(Params())
            mp.send("param set WP_SPEED 2.2")
            mp.poll("param show WP_SPEED", r"WP_SPEED\s+2\.2")

            mark = mp.send(f"wp load {mission}")
            mp.expect(r"Loaded 3 waypoints", mark)
            mp.expect(r"Got MISSION_ACK: TYPE_MISSION: ACCEPTED", mark, timeout_s=15.0)
            listed = tmp_path / "listed.txt"
            mark = mp.send("wp list")
            mp.expect(r"Requesting 3 waypoints", mark)
            mp.expect(rf"^16 3 {HOME[0] + 0.00018:.10f} {HOME[1] + 0.00023:.10f}", mark)  # the last
            mark = mp.send(f"wp save {listed}")
            mp.expect(r"Saved 3 waypoints", mark)
            sent, back = wpl(mission), wpl(listed)
            assert len(back) == 3
            # Item 0 is the boat's home (ArduPilot's convention); column 1 is which item is
            # current now, the vehicle's state, not the mission's.
            for ours, theirs in zip(sent[1:], back[1:], strict=True):
                assert ours[:1] + ours[2:8] == theirs[:1] + theirs[2:8] and ours[10:] == theirs[10:]
                assert math.isclose(ours[8], theirs[8], abs_tol=1e-7)
                assert math.isclose(ours[9], theirs[9], abs_tol=1e-7)

            for mode in ("GUIDED", "AUTO"):
                mark = mp.send(f"mode {mode}")
                mp.expect(rf"AP: Mode {mode}", mark)
            mark = mp.send("arm throttle")
            mp.expect(r"AP: Armed", mark)
            mp.expect(r"AP: Reached waypoint #1", mark, timeout_s=30.0)
            mark = mp.send("disarm")
            mp.expect(r"AP: Disarmed", mark)

            mark = mp.send("mode MANUAL")
            mp.expect(r"AP: Mode MANUAL", mark)
            mark = mp.send("arm throttle")
            mp.expect(r"AP: Armed", mark)
            mp.send("rc 3 1700")  # 40 % ahead: (1700 - RC3_TRIM) / (RC3_MAX - RC3_TRIM)
            mp.poll("status VFR_HUD", r"VFR_HUD \{.*throttle : 40,")
            mp.send("rc 3 0")
            mark = mp.send("disarm")
            mp.expect(r"AP: Disarmed", mark)

            mark = mp.send(f"signing setup {PASSPHRASE}")
            mp.expect(r"AP: Signing key set", mark)
            other = SecondClient(port)
            try:
                other.param_set("WP_RADIUS", 3.3)  # unsigned: dropped
                assert not other.echo("WP_RADIUS", 3.3, timeout_s=1.5)
                other.conn.setup_signing(hashlib.sha256(PASSPHRASE.encode()).digest())
                other.param_set("WP_RADIUS", 3.4)  # signed with the key: taken
                assert other.echo("WP_RADIUS", 3.4, timeout_s=5.0)
            finally:
                other.conn.close()
            mp.send("param set WP_SPEED 2.5")  # MAVProxy signs now, and is still obeyed
            mp.poll("param show WP_SPEED", r"WP_SPEED\s+2\.5")
            session = mp.text()
        codes = boat.stop()
    assert codes == (0, 0), boat.output()
    assert "GCS lost" not in session, "a live station at 5x must not trip the GCS failsafe"
    (summary,) = boat.log_dir.glob("*.summary.json")
    assert '"unsigned"' in summary.read_text()

    (tlog,) = boat.tlogs()
    dump = subprocess.run(
        [sys.executable, str(MAVLOGDUMP), "--types", "HEARTBEAT,PARAM_SET,STATUSTEXT", str(tlog)],
        capture_output=True, text=True, timeout=60, check=True,
    )  # fmt: skip
    lines = dump.stdout.splitlines()
    assert any("HEARTBEAT" in line and "type : 11" in line for line in lines)
    assert any("PARAM_SET" in line and "WP_SPEED" in line for line in lines)
    assert any("Signing key set" in line for line in lines)
