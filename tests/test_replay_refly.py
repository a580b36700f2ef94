"""`--refly`: the log's mission, home, parameters and current flown again, twice.

A log is made by the scenario runner on configs/scenarios/replay_refly.toml (two
legs, 0.3 m/s current towards 90 deg), then `--refly --param HDG_KP=0.5` flies
the scenario made from it as logged and with the heading gain at a sixth of its
default: the sluggish heading loop must show a worse cross-track figure. Three
lockstep flights of about 30 s of simulated time (the two refly runs in
parallel): 15-25 s of wall time here.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = ROOT / "configs" / "scenarios" / "replay_refly.toml"


def _run(*args: str) -> str:
    done = subprocess.run(
        [sys.executable, *args], cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout


@pytest.fixture(scope="module")
def logged(tmp_path_factory: pytest.TempPathFactory) -> Path:
    work = tmp_path_factory.mktemp("refly_src")
    result = json.loads(
        _run("-m", "sitl.scenario", str(SCENARIO), "--json", "--work-dir", str(work))
    )
    assert result["mission_complete"], result
    return Path(result["tlog"])


def test_a_worse_heading_gain_flies_a_worse_cross_track(logged: Path, tmp_path: Path) -> None:
    out = json.loads(
        _run(
            "-m",
            "autopilot.replay",
            str(logged),
            "--refly",
            "--param",
            "HDG_KP=0.5",
            "--json",
            "--refly-dir",
            str(tmp_path),
        )
    )
    refly = out["refly"]
    as_logged, changed = refly["as_logged"], refly["changed"]
    assert refly["changes"] == {"HDG_KP": 0.5}
    assert as_logged["mission_complete"] and changed["mission_complete"]
    assert changed["cross_track_rms_m"] > as_logged["cross_track_rms_m"] + 0.2
    for metrics in (as_logged, changed):
        assert metrics["mission_time_s"] > 10 and metrics["energy_krpm3_s"] > 0
    # The scenario made from the log: its mission, its home, its current, its parameters.
    made = tomllib.loads((tmp_path / "scenario.toml").read_text())
    original = tomllib.loads(SCENARIO.read_text())
    assert len(made["mission"]) == len(original["mission"]) == refly["made_from_log"]["waypoints"]
    assert made["home"]["lat_deg"] == pytest.approx(original["home"]["lat_deg"], abs=1e-4)
    assert made["params"]["FS_GCS_ENABLE"] == 2.0  # the runner's, from the start record
    current = refly["made_from_log"]["current"]
    assert current["speed_mps"] == pytest.approx(0.3, abs=0.15)
    assert current["towards_deg"] == pytest.approx(90.0, abs=20.0)
    assert (tmp_path / "refly.png").stat().st_size > 10_000
