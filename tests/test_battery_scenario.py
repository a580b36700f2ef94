"""`configs/scenarios/battery_rtl.toml`: a small pack, and the boat turns home in time.

The real simulator and autopilot, two processes in lockstep, through the command a
user types (`python -m sitl.scenario FILE --json`); 200 simulated seconds, about 5 s of
wall time. What the test reads: the truth CSV (where the boat really went),
the tlog (the autopilot's STATUSTEXTs and the simulator's own BATTERY_STATUS, which is
the pack as its monitor measured it).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink import mavutil
from test_scenarios import run_scenario

from drivers.hil import SIMULATOR_COMPID
from sitl.scenario_metrics import read_truth

CAPACITY_MAH = 80.0  # the scenario's [battery] and BATT_CAPACITY


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    return run_scenario("battery_rtl", tmp_path_factory.mktemp("battery_rtl"))


def read_log(tlog: str) -> tuple[list[tuple[float, str, float]], list[int]]:
    """The autopilot's texts (chunks joined), each with the vehicle time and the charge the
    simulator's monitor had measured when it was said; and every such measurement."""
    log = mavutil.mavlink_connection(tlog, dialect="ardupilotmega")
    texts: list[tuple[float, str, float]] = []
    consumed: list[int] = []
    boot_s, last_id = 0.0, 0
    while (msg := log.recv_match(type=["STATUSTEXT", "BATTERY_STATUS", "SYSTEM_TIME"])):
        kind = msg.get_type()
        if kind == "SYSTEM_TIME":
            boot_s = msg.time_boot_ms * 1e-3
        elif kind == "BATTERY_STATUS" and msg.get_srcComponent() == SIMULATOR_COMPID:
            consumed.append(msg.current_consumed)
        elif kind == "STATUSTEXT":
            if msg.id and msg.id == last_id:
                t, text, mah = texts[-1]
                texts[-1] = (t, text + msg.text, mah)
            else:
                texts.append((boot_s, msg.text, consumed[-1] if consumed else math.nan))
            last_id = msg.id
    return texts, consumed


def test_the_boat_turns_home_on_low_battery_and_gets_there_with_charge_left(
    run: dict[str, Any],
) -> None:
    assert "failure" not in run, run.get("failure")
    assert run["mission_complete"] is False  # 300 m out and back is more than the pack holds
    texts, consumed = read_log(run["tlog"])
    failsafes = [(t, text, mah) for t, text, mah in texts if text.startswith("Failsafe: battery")]
    assert len(failsafes) == 1, texts  # acted once
    turned_s, text, used_at_turn = failsafes[0]
    assert text.startswith("Failsafe: battery low (") and "BATT_LOW_MAH 52" in text
    assert text.endswith("AUTO -> RTL")
    assert CAPACITY_MAH - used_at_turn == pytest.approx(52.0, abs=2.0)
    home = [(t, mah) for t, text, mah in texts if text == "Reached home, holding"]
    assert len(home) == 1 and home[0][0] > turned_s
    _, used_at_home = home[0]

    truth = read_truth(run["truth_csv"])
    t_s = truth.time_usec * 1e-6
    distance = np.hypot(truth.north_m, truth.east_m)
    at_turn = float(np.interp(turned_s, t_s, distance))
    assert at_turn > 80.0  # it had gone far out before the pack ran low
    back = distance[t_s > turned_s]
    assert float(back.min()) < 3.0  # and came back to home (then coasts on, holding)
    assert float(truth.north_m.max()) < at_turn + 15.0  # it turned when told, not later
    # In time: a tenth of the pack still left at home, and none spent holding there.
    assert CAPACITY_MAH - used_at_home > 0.1 * CAPACITY_MAH
    assert consumed[-1] - used_at_home <= 2


def test_the_scenario_file_is_what_it_says(run: dict[str, Any]) -> None:
    path = Path(__file__).resolve().parents[1] / "configs" / "scenarios" / "battery_rtl.toml"
    text = path.read_text(encoding="utf-8")
    assert "capacity_mah = 80.0" in text and "BATT_CAPACITY = 80" in text
    assert run["waypoints_total"] == 2
