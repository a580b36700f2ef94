"""`--report DIR` on one of our own scenario logs and on ArduPilot's boat log.

Our log comes from a real run of the scenario runner (simulator and autopilot
over UDP, a 25 m mission: about 3 s, mostly starting the two processes, 8 s on a
busy machine); the foreign one from ../shared/data/logs (skipped when absent;
about 4 s).
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread
from replay_logs import shared_log

from autopilot.replay.load import load
from autopilot.replay.plots import PLOTS
from autopilot.replay.report import REPORT_TYPES, report_data, write_report

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = """
seed = 3
duration_s = 60.0
auto_start_s = 3.0
[home]
lat_deg = 37.9838
lon_deg = 23.7275
heading_deg = 0.0
[[mission]]
north_m = 15.0
east_m = 0.0
speed_mps = 1.5
[[mission]]
north_m = 15.0
east_m = 10.0
"""


@pytest.fixture(scope="module")
def our_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    work = tmp_path_factory.mktemp("scenario")
    scenario = work / "short.toml"
    scenario.write_text(SCENARIO)
    run = subprocess.run(
        [sys.executable, "-m", "sitl.scenario", str(scenario), "--json", "--work-dir",
         str(work / "run")],
        cwd=ROOT, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr
    result = json.loads(run.stdout)
    assert result["mission_complete"], result
    return Path(result["tlog"])


def _check_pngs_and_page(directory: Path, expected: set[str]) -> dict[str, object]:
    summary = json.loads((directory / "summary.json").read_text())
    assert set(summary["plots"]) == expected
    for name in expected:
        image = imread(directory / f"{name}.png")
        assert image.shape[0] > 300 and image.shape[1] > 300
        assert np.ptp(image) > 0.5  # something is drawn, not a blank canvas
    page = (directory / "report.html").read_text()
    assert page.count("data:image/png;base64,") == len(expected)
    assert not re.search(r'src="(?!data:)', page)  # self-contained: nothing fetched
    return summary


def test_report_on_our_own_log_draws_every_plot(our_log: Path, tmp_path: Path) -> None:
    out = tmp_path / "report"
    run = subprocess.run(
        [sys.executable, "-m", "autopilot.replay", str(our_log), "--report", str(out), "--json"],
        cwd=ROOT, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr
    assert json.loads(run.stdout)["report"] == str(out / "report.html")
    summary = _check_pngs_and_page(out, set(PLOTS))
    assert summary["ours"] is True and summary["plots_skipped"] == {}
    assert summary["mission"] == {
        "waypoints_total": 2,
        "waypoints_reached": 2,
        "reached_at_s": summary["mission"]["reached_at_s"],  # type: ignore[index]
    }
    assert summary["setpoints"] == {
        "speed": "mission speed (DO_CHANGE_SPEED)",
        "heading": "mission leg direction (derived)",
    }
    truth = summary["log_estimate_vs_truth"]
    assert isinstance(truth, dict) and truth["truth"] == "HIL_STATE_QUATERNION"
    assert 0.0 < truth["position_rms_m"] < 5.0 and truth["samples"] > 100


def test_report_on_a_foreign_log_says_what_it_lacks(tmp_path: Path) -> None:
    path = shared_log("uavlogviewer_flight_logs.tlog")
    report = write_report(path, tmp_path / "report")
    summary = _check_pngs_and_page(report.directory, set(PLOTS) - {"loops"})
    assert "no PID terms" in report.skipped["loops"]
    assert "Not drawn: no PID terms" in report.html.read_text()
    assert summary["clock"] == "vehicle" and summary["bad_data"] == 10
    assert summary["setpoints"] == {  # ArduPilot logs no setpoints; a bearing is a reference
        "speed": None,
        "heading": "bearing to the waypoint (NAV_CONTROLLER_OUTPUT)",
    }
    # ArduPilot's EKF3 against its simulator's truth (SIMSTATE): 0.046 m RMS in the issue.
    truth = summary["log_estimate_vs_truth"]
    assert isinstance(truth, dict) and truth["position_rms_m"] == pytest.approx(0.046, abs=0.005)
    # The plot says there is no setpoint instead of drawing an empty one.
    figure = PLOTS["speed_heading"](report_data(load(path, REPORT_TYPES)))
    assert not isinstance(figure, str)
    notes = "; ".join(ax.get_title(loc="left") for ax in figure.axes)
    assert "no speed setpoint in this log" in notes and "no heading setpoint" in notes
