"""Acceptance in SITL: the real simulator and autopilot, two processes over UDP.

Each scenario runs once per session through the command a user types,
`python -m sitl.scenario FILE --json`, and the tests read its JSON, its truth
CSV and its tlog. The thresholds are the issue's.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavutil

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "configs" / "scenarios"
CONTRACT_KEYS = {
    "waypoints_total": int,
    "waypoints_reached": int,
    "mission_complete": bool,
    "cross_track_rms_m": float,
    "cross_track_max_m": float,
    "sim_time_s": float,
    "wall_time_s": float,
    "realtime_factor": float,
    "estimator_position_rms_m": float,
    "estimator_heading_rms_deg": float,
    "control_overruns": int,
    "tlog": str,
}
# Measured on the wall clock, so they vary with the machine's load. control_overruns is
# one: in lockstep an overrun is counted but changes nothing the vehicle does, which the
# identical truth of two runs proves.
# Keys that depend on the machine's speed: wall time, file names, and what the autopilot
# counted until it was stopped, a few frames after completion when the machine says.
WALL_CLOCK_KEYS = {
    "wall_time_s", "realtime_factor", "startup_wall_s", "tlog", "truth_csv", "control_overruns",
    "estimator_counters",
}


def run_scenario(name: str, work_dir: Path) -> dict[str, Any]:
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "sitl.scenario",
            str(SCENARIOS / f"{name}.toml"),
            "--json",
            "--work-dir",
            str(work_dir),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
    )
    assert proc.returncode == 0, f"{name}: {proc.stdout[-500:]} {proc.stderr[-2000:]}"
    result: dict[str, Any] = json.loads(proc.stdout)
    return result


def statustexts(tlog: str) -> list[str]:
    log = mavutil.mavlink_connection(tlog, dialect="ardupilotmega")
    texts = []
    while (msg := log.recv_match(type="STATUSTEXT")) is not None:
        texts.append(msg.text)
    return texts


@pytest.fixture(scope="module")
def square(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    return run_scenario("square", tmp_path_factory.mktemp("square"))


@pytest.fixture(scope="module")
def square_again(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    return run_scenario("square", tmp_path_factory.mktemp("square_again"))


def test_json_has_the_contract_keys(square: dict[str, Any]) -> None:
    for key, kind in CONTRACT_KEYS.items():
        assert key in square, key
        assert isinstance(square[key], kind) or (kind is float and isinstance(square[key], int)), (
            key,
            square[key],
        )
    assert Path(square["tlog"]).stat().st_size > 0


def test_square_in_a_cross_current_reaches_every_waypoint(square: dict[str, Any]) -> None:
    assert square["waypoints_total"] == 4
    assert square["waypoints_reached"] == 4
    assert square["mission_complete"] is True
    assert square["cross_track_rms_m"] < 1.5
    # Overruns are wall time: a shared machine may preempt a tick now and then, but a
    # slow control cycle would overrun on thousands of the 5500 ticks.
    assert square["control_overruns"] < 5


def test_estimator_beats_raw_gps_and_holds_heading(square: dict[str, Any]) -> None:
    assert square["estimator_position_rms_m"] < square["gps_position_rms_m"]
    assert square["estimator_heading_rms_deg"] < 3.0


def test_same_scenario_and_seed_give_identical_results(
    square: dict[str, Any], square_again: dict[str, Any]
) -> None:
    # The processes stop a few frames after completion, when the machine's speed says;
    # up to the end of the shorter run, every physics step must be the same.
    rows_a = Path(square["truth_csv"]).read_text().splitlines()
    rows_b = Path(square_again["truth_csv"]).read_text().splitlines()
    common = min(len(rows_a), len(rows_b))
    assert int(rows_a[common - 1].split(",")[0]) >= square["sim_time_s"] * 1e6
    assert rows_a[:common] == rows_b[:common], "the truth differs between two runs"
    same = {k: v for k, v in square.items() if k not in WALL_CLOCK_KEYS}
    again = {k: v for k, v in square_again.items() if k not in WALL_CLOCK_KEYS}
    assert same == again


def test_the_realtime_factor_is_the_rate_of_the_run_with_the_startup_apart(
    square: dict[str, Any],
) -> None:
    assert square["startup_wall_s"] > 0.0  # the processes took some time to come up
    assert square["wall_time_s"] > 0.0
    # Both are rounded in the JSON, the factor from the unrounded wall time.
    rate = square["sim_time_s"] / square["wall_time_s"]
    assert square["realtime_factor"] == pytest.approx(rate, abs=0.1 + rate * 1e-3)


def test_heading_step_of_90_degrees_overshoots_less_than_10_percent(
    tmp_path: Path,
) -> None:
    result = run_scenario("heading_step", tmp_path)
    step = result["heading_steps"][-1]
    assert step["step_deg"] == pytest.approx(90.0, abs=3.0)
    assert step["overshoot"] < 0.10
    assert abs(step["final_error_deg"]) < 3.0
    assert step["settle_s"] < 15.0


def test_loiter_stays_within_3_m_for_60_s_in_current(tmp_path: Path) -> None:
    result = run_scenario("loiter", tmp_path)
    assert result["mission_complete"] is True
    assert result["loiter_observed_s"] >= 59.9
    assert result["loiter_max_distance_m"] < 3.0


def test_gps_outage_mid_leg_dead_reckons_and_completes(tmp_path: Path) -> None:
    result = run_scenario("gps_outage", tmp_path)
    assert result["mission_complete"] is True
    assert result["waypoints_reached"] == result["waypoints_total"] == 2
    assert result["estimator_position_max_m"] < 5.0
    texts = statustexts(result["tlog"])
    assert any("GPS silent" in t and "dead reckoning" in t for t in texts), texts
    assert any("GPS fix back" in t for t in texts), texts
    assert not any("HOLD" in t for t in texts), texts


def test_gcs_loss_with_fs_action_rtl_brings_the_boat_home(tmp_path: Path) -> None:
    result = run_scenario("gcs_loss", tmp_path)
    assert result["waypoints_reached"] == 0  # the leg was cut short
    texts = statustexts(result["tlog"])
    assert any(t.startswith("Failsafe: GCS lost") and "AUTO -> RTL" in t for t in texts), texts
    last = Path(result["truth_csv"]).read_text().strip().splitlines()[-1].split(",")
    north, east = float(last[1]), float(last[2])
    assert (north**2 + east**2) ** 0.5 < 3.0, (north, east)


@pytest.mark.parametrize(
    "content, message",
    [
        ("seed = 1\n", "needs [[mission]] waypoints or [[guided]] steps"),
        ("[[mission]]\nnorth_m = 'x'\neast_m = 0\n", "mission[0].north_m: must be a number"),
        ("bogus = 1\n[[mission]]\nnorth_m = 1\neast_m = 0\n", "bogus: unknown key"),
        ("[[mission]]\nnorth_m = 1\n", "mission[0].east_m: missing"),
    ],
)
def test_bad_scenario_file_is_one_line_and_exit_2(
    tmp_path: Path, content: str, message: str
) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(content)
    proc = subprocess.run(
        [sys.executable, "-m", "sitl.scenario", str(path), "--json"],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], proc.stderr


# --- Issue 13: station keeping, corners, start-up, and the metrics that separate them ---
#
# Each runs once: the four 600 s loiters (module fixtures, each asserted by several tests)
# are about 24 s of the suite at 100x real time, the corners, the start-up and the RTK
# square about 4 s, and the eight process start-ups about 8 s: some 36 s in all. Ten
# minutes of station keeping is what the targets are stated over (reversals a
# minute, whole turns in ten minutes), and the GPS's bias wanders on a minute's scale.


@pytest.fixture(scope="module")
def loiter_still(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    return run_scenario("loiter_still", tmp_path_factory.mktemp("loiter_still"))


@pytest.fixture(scope="module")
def loiter_current(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    return run_scenario("loiter_current", tmp_path_factory.mktemp("loiter_current"))


@pytest.fixture(scope="module", params=["loiter_storm", "loiter_storm_cross"])
def loiter_storm(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> dict[str, Any]:
    name = str(request.param)
    return run_scenario(name, tmp_path_factory.mktemp(name))


# The charge of the station keeper before issue 13 in loiter_current.toml (the issue's
# "today's charge"): 242.5 mAh in 600 s, measured on main (README, "Measured").
CHARGE_BEFORE_IN_CURRENT_MAH = 242.5


def test_the_json_has_the_metrics_that_separate_control_from_navigation(
    square: dict[str, Any], loiter_still: dict[str, Any]
) -> None:
    for key in ("cross_track_est_rms_m", "cross_track_est_max_m", "corners", "armable_at_s",
                "gps_rejections", "gps_resets", "heading_error_after_armable_max_deg"):  # fmt: skip
        assert key in square, key
    corner = square["corners"][0]
    assert set(corner) >= {"seq", "turn_deg", "overshoot_m", "settle_s", "settled"}
    for key in ("bucket_reversals_per_min", "motor_idle_share", "charge_mah",
                "heading_turns", "nozzle_saturated_share"):  # fmt: skip
        assert f"loiter_{key}" in loiter_still, key


def test_loiter_in_still_water_rests_with_the_motor_idle(loiter_still: dict[str, Any]) -> None:
    assert loiter_still["loiter_observed_s"] >= 599.9
    assert loiter_still["loiter_motor_idle_share"] >= 0.80
    assert loiter_still["loiter_bucket_reversals_per_min"] <= 0.5


def test_loiter_in_a_current_reverses_rarely_and_uses_under_half_the_charge(
    loiter_current: dict[str, Any],
) -> None:
    assert loiter_current["loiter_observed_s"] >= 599.9
    assert loiter_current["loiter_bucket_reversals_per_min"] <= 1.0
    assert loiter_current["loiter_charge_mah"] < 0.5 * CHARGE_BEFORE_IN_CURRENT_MAH


def test_loiter_in_wind_current_and_waves_does_not_orbit(loiter_storm: dict[str, Any]) -> None:
    assert loiter_storm["loiter_observed_s"] >= 599.9
    assert loiter_storm["loiter_heading_turns"] <= 6


@pytest.mark.xfail(
    strict=True,
    reason="issue 13's storm targets (<= 4 m, RMS < 2 m, <= 2 reversals/min) are not met: with"
    " the current across the wind no heading lets the jet hold the boat still"
    " (python -m sitl.station_physics), and the rest-and-return keeper drifts too far",
)
def test_loiter_in_wind_current_and_waves_stays_close(loiter_storm: dict[str, Any]) -> None:
    assert loiter_storm["loiter_max_distance_m"] <= 4.0
    assert loiter_storm["loiter_rms_distance_m"] < 2.0
    assert loiter_storm["loiter_bucket_reversals_per_min"] <= 2.0


@pytest.mark.parametrize("name, past_m", [("corner_90", 1.0), ("corner_150", 2.0)])
def test_corners_with_a_following_current_do_not_overshoot(
    tmp_path: Path, name: str, past_m: float
) -> None:
    result = run_scenario(name, tmp_path)
    assert result["mission_complete"] is True
    (corner,) = result["corners"]
    assert 1.5 <= corner["speed_in_mps"] <= 1.65  # taken at the leg's 1.6 m/s
    assert corner["overshoot_m"] <= past_m
    assert corner["settled"] and corner["settle_s"] < 5.0


def test_power_up_in_a_beam_current_rejects_no_gps_and_arms_with_the_heading_right(
    tmp_path: Path,
) -> None:
    result = run_scenario("startup_current", tmp_path)
    assert result["gps_rejections"] == 0 and result["gps_resets"] == 0
    assert result["armable_at_s"] >= 2.0  # ARMING_INNOV_S of innovations within their gates
    assert result["heading_error_after_armable_max_deg"] < 2.0
    assert result["mission_complete"] is True


def test_square_with_an_rtk_gps_tracks_within_half_a_metre(tmp_path: Path) -> None:
    result = run_scenario("square_rtk", tmp_path)
    assert result["mission_complete"] is True
    assert result["cross_track_rms_m"] < 0.5
