"""`python -m autopilot.mission upload|download` against the real autopilot process.

The autopilot runs as a user starts it, with a second ground-station link
(`--gcs udpin:...`) for the tool; the test plays its simulator (a boat at rest at a
known home, tests/autopilot_harness.py) until home is set, then lets it run on its
own clock while the tool, a process of its own, moves the mission. Files are compared
byte for byte (WPL) and item by item (.plan, which QGroundControl and we write with
different key orders and spacing). About 5 s in all.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from autopilot_harness import HOME_LAT_DEG, HOME_LON_DEG, REPO, Autopilot, free_udp_port

from autopilot.mission.files import MissionFileError, format_wpl, parse_plan, parse_wpl

pytestmark = pytest.mark.timeout(90)

# Home as the vehicle sets it (the harness's first fix), then what a boat can fly: a leg's
# speed, waypoints with a hold and an acceptance radius, a jump back and a loiter.
WPL = f"""QGC WPL 110
0\t1\t0\t16\t0.00000000\t0.00000000\t0.00000000\t0.00000000\t{HOME_LAT_DEG:.8f}\t{HOME_LON_DEG:.8f}\t0.000000\t1
1\t0\t2\t178\t1.00000000\t1.80000000\t-1.00000000\t0.00000000\t0.00000000\t0.00000000\t0.000000\t1
2\t0\t3\t16\t2.50000000\t3.00000000\t0.00000000\tnan\t37.98430000\t23.72750000\t0.000000\t1
3\t0\t3\t16\t0.00000000\t0.00000000\t0.00000000\t0.00000000\t37.98430120\t23.72810070\t0.300000\t1
4\t0\t2\t177\t2.00000000\t1.00000000\t0.00000000\t0.00000000\t0.00000000\t0.00000000\t0.000000\t1
5\t0\t3\t19\t12.00000000\t0.00000000\t0.00000000\t0.00000000\t37.98390000\t23.72790000\t0.000000\t0
"""


def mission_tool(*args: str, timeout_s: float = 30.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "autopilot.mission", *args],
        cwd=REPO, capture_output=True, text=True, timeout=timeout_s,
    )  # fmt: skip


@pytest.fixture(scope="module")
def vehicle(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """The autopilot with home set; the URL the tool reaches it on."""
    port = free_udp_port()
    logs = tmp_path_factory.mktemp("mission_cli")
    with Autopilot(logs, ["--gcs", f"udpin:127.0.0.1:{port}"], lockstep=False) as autopilot:
        autopilot.sync()
        autopilot.run(40)  # 1.2 s of frames: the first fix sets home exactly at the harness's
        # From here the vehicle runs on its own clock: the simulator fell silent.
        yield f"udpout:127.0.0.1:{port}"


def test_a_wpl_file_goes_up_and_comes_back_byte_for_byte(vehicle: str, tmp_path: Path) -> None:
    sent, got = tmp_path / "square.waypoints", tmp_path / "back.waypoints"
    sent.write_text(WPL, encoding="utf-8")
    up = mission_tool("upload", str(sent), "--to", vehicle)
    assert up.returncode == 0, up.stderr
    assert up.stdout.strip().endswith(f"uploaded 6 items (home and 5) from {sent} to vehicle 1")
    down = mission_tool("download", str(got), "--from", vehicle)
    assert down.returncode == 0, down.stderr
    assert got.read_bytes() == sent.read_bytes()


def test_a_plan_goes_up_and_comes_back_the_same_mission(vehicle: str, tmp_path: Path) -> None:
    plan = {
        "fileType": "Plan", "groundStation": "QGroundControl", "version": 1,
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "rallyPoints": {"points": [], "version": 2},
        "mission": {
            "cruiseSpeed": 2, "firmwareType": 3, "globalPlanAltitudeMode": 1, "hoverSpeed": 1,
            "vehicleType": 10, "version": 2,
            "plannedHomePosition": [HOME_LAT_DEG, HOME_LON_DEG, 0],
            "items": [
                {"type": "SimpleItem", "autoContinue": True, "command": 16, "doJumpId": 1,
                 "frame": 3, "params": [0, 2, 0, None, 37.9845, 23.7281, 0],
                 "Altitude": 0, "AltitudeMode": 1, "AMSLAltAboveTerrain": None},
                {"type": "SimpleItem", "autoContinue": True, "command": 178, "doJumpId": 2,
                 "frame": 2, "params": [1, 1.2, -1, 0, 0, 0, 0]},
                {"type": "SimpleItem", "autoContinue": True, "command": 16, "doJumpId": 3,
                 "frame": 3, "params": [5, 0, 0, None, 37.9841, 23.7283, 0],
                 "Altitude": 0, "AltitudeMode": 1, "AMSLAltAboveTerrain": None},
                {"type": "SimpleItem", "autoContinue": True, "command": 177, "doJumpId": 4,
                 "frame": 2, "params": [1, 2, 0, 0, 0, 0, 0]},
            ],
        },
    }  # fmt: skip
    sent, got = tmp_path / "qgc.plan", tmp_path / "back.plan"
    sent.write_text(json.dumps(plan, indent=4), encoding="utf-8")
    assert mission_tool("upload", str(sent), "--to", vehicle).returncode == 0
    down = mission_tool("download", str(got), "--from", vehicle)
    assert down.returncode == 0, down.stderr
    back = json.loads(got.read_text(encoding="utf-8"))
    assert back["fileType"] == "Plan" and back["mission"]["firmwareType"] == 3
    assert back["mission"]["plannedHomePosition"] == [HOME_LAT_DEG, HOME_LON_DEG, 0]
    keys = ("command", "frame", "params", "autoContinue", "doJumpId")
    assert [{k: i[k] for k in keys} for i in back["mission"]["items"]] == [
        {k: i[k] for k in keys} for i in plan["mission"]["items"]  # type: ignore[index]
    ]
    # And the .plan is the same mission as its WPL: the jump's target is a sequence number.
    assert parse_plan(got.read_text(encoding="utf-8")) == parse_plan(sent.read_text("utf-8"))


def test_a_bad_file_is_one_line_and_exit_2_before_any_link(tmp_path: Path) -> None:
    cases = {
        "nope.waypoints": None,
        "header.txt": "QGC WPL 100\n",
        "fields.txt": "QGC WPL 110\n0\t1\t0\t16\t0\t0\n",
        "lat.txt": "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t91.0\t23.7\t0\t1\n",
        "seq.txt": "QGC WPL 110\n1\t0\t0\t16\t0\t0\t0\t0\t37.9\t23.7\t0\t1\n",
        "inf.txt": "QGC WPL 110\n0\t1\t0\t16\tinf\t0\t0\t0\t37.9\t23.7\t0\t1\n",
        "survey.plan": json.dumps({"fileType": "Plan", "mission": {
            "plannedHomePosition": [37.9, 23.7, 0], "items": [
                {"type": "ComplexItem", "complexItemType": "survey"}]}}),
        "json.plan": "{not json",
    }  # fmt: skip
    reasons = {}
    for name, text in cases.items():
        path = tmp_path / name
        if text is not None:
            path.write_text(text, encoding="utf-8")
        # A port nothing listens on: the file is judged before the link is opened.
        result = mission_tool("upload", str(path), "--to", "udpout:127.0.0.1:9", "--timeout", "1")
        assert result.returncode == 2, (name, result.stderr)
        assert "Traceback" not in result.stderr and result.stderr.count("\n") == 1, result.stderr
        reasons[name] = result.stderr.split(": error: ", 1)[1].strip()
    assert reasons["nope.waypoints"].endswith("no such file")
    assert "expected 'QGC WPL 110'" in reasons["header.txt"]
    assert "line 2: 6 fields" in reasons["fields.txt"]
    assert "latitude 91 outside -90..90" in reasons["lat.txt"]
    assert "seq 1, expected 0" in reasons["seq.txt"]
    assert "param1 inf does not fit a float32" in reasons["inf.txt"]
    assert "a survey item cannot be uploaded" in reasons["survey.plan"]
    assert "invalid JSON at line 1" in reasons["json.plan"]


def test_an_unreachable_vehicle_or_a_refused_mission_is_one_line_and_exit_2(
    vehicle: str, tmp_path: Path
) -> None:
    path = tmp_path / "land.txt"
    path.write_text(WPL.split("\n1\t")[0] + "\n1\t0\t3\t21\t0\t0\t0\t0\t37.9845\t23.7281\t0\t1\n",
                    encoding="utf-8")  # fmt: skip
    silent = mission_tool("upload", str(path), "--to", f"udpout:127.0.0.1:{free_udp_port()}",
                          "--timeout", "1")  # fmt: skip
    assert silent.returncode == 2
    assert silent.stderr.strip().endswith("no heartbeat from a vehicle in 1 s")
    refused = mission_tool("upload", str(path), "--to", vehicle)
    assert refused.returncode == 2 and "Traceback" not in refused.stderr
    assert "upload refused at item 1 (MAV_CMD_NAV_LAND 21, frame 3): MAV_MISSION_UNSUPPORTED" in (
        refused.stderr
    )
    nowhere = mission_tool("download", str(tmp_path / "no" / "dir.plan"), "--from", vehicle)
    assert nowhere.returncode == 2 and "does not exist" in nowhere.stderr
    # The vehicle kept the mission it had: a refused upload replaces nothing.
    kept = tmp_path / "kept.waypoints"
    assert mission_tool("download", str(kept), "--from", vehicle).returncode == 0
    assert "\t21\t" not in kept.read_text(encoding="utf-8")


def test_the_formats_are_checked_and_written_as_documented() -> None:
    items = parse_wpl(WPL)
    assert format_wpl(items) == WPL
    assert math.isnan(items[2].param4) and items[5].autocontinue is False
    assert items[3].lat_deg == pytest.approx(37.9843012)
    with pytest.raises(MissionFileError, match="no items"):
        parse_wpl("QGC WPL 110\n# only a comment\n")
