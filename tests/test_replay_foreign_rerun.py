"""`--rerun` on other people's logs: our estimator against ArduPilot's EKF3 and the truth.

Skipped when ../shared/data/logs is absent. Each re-run takes 2-5 s here.

- `car_rl_mav.tlog`, a real ArduRover drive: our estimate fed its RAW_IMU and
  GPS_RAW_INT must be closer to EKF3 (GLOBAL_POSITION_INT, while its
  EKF_STATUS_REPORT says it is EKF3's own) than the raw GPS is, on the same instants;
- `uavlogviewer_flight_logs.tlog`, ArduPilot's boat in its SITL: ours and EKF3's
  against the simulator's truth (SIMSTATE), side by side; EKF3's is 0.046 m RMS.
"""

from __future__ import annotations

from typing import Any

import pytest
from replay_logs import shared_log

from autopilot.replay.load import load
from autopilot.replay.whatif import rerun


@pytest.fixture(scope="module")
def car() -> dict[str, Any]:
    return rerun(load(shared_log("car_rl_mav.tlog")), quiet=True)


@pytest.fixture(scope="module")
def boat() -> dict[str, Any]:
    return rerun(load(shared_log("uavlogviewer_flight_logs.tlog")), quiet=True)


def test_on_a_real_drive_ours_is_closer_to_ekf3_than_the_raw_gps(car: dict[str, Any]) -> None:
    ours, gps = car["estimator_vs_log"], car["gps_vs_log"]
    assert ours["samples"] == gps["samples"] > 1500  # the same instants
    assert ours["position_rms_m"] < gps["position_rms_m"]
    assert ours["heading_rms_deg"] is not None and ours["heading_samples"] > 1500
    assert car["log_estimate_not_its_filter"] > 0  # ArduPilot's DCM fallback, left out
    rerun_info = car["rerun"]
    assert (rerun_info["feed"], rerun_info["imu"], rerun_info["gps"]) == (
        "fc",
        "RAW_IMU",
        "GPS_RAW_INT",
    )
    assumed = " ".join(rerun_info["assumed"])
    assert "COMPASS_DEC" in assumed and "GPS latency" in assumed and "hard iron" in assumed
    assert car["outputs_max_abs_diff"] is None  # no outputs of ours in an ArduPilot log


def test_in_ardupilots_sitl_both_estimates_against_the_truth(boat: dict[str, Any]) -> None:
    theirs, ours, gps = (
        boat["log_estimate_vs_truth"], boat["estimator_vs_truth"], boat["gps_vs_truth"]
    )  # fmt: skip
    assert theirs["truth"] == ours["truth"] == "SIMSTATE"
    assert theirs["samples"] == ours["samples"] == gps["samples"] > 2000
    assert theirs["position_rms_m"] == pytest.approx(0.046, abs=0.01)
    assert ours["position_rms_m"] < gps["position_rms_m"]
    assert ours["heading_rms_deg"] < 3.0
    assert any("World Magnetic Model" in line for line in boat["rerun"]["assumed"])
