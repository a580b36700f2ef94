"""Tuning from data in SITL: fly the manoeuvre with each extra boat, tune offline, fly again.

For configs/boats/heavy.toml and light.toml: the scenario runner flies
configs/scenarios/tune_zigzag.toml (the heavy boat chosen with --boat, the
light one with the scenario's `boat` key), `python -m autopilot.tune` proposes
gains from the autopilot's tlog, and the heading-step scenario is flown with
the default gains and with the proposed ones. Costs about 30 s a boat.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from drivers.tomlconfig import ConfigError
from sitl.cli import load_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "configs" / "scenarios"
BOATS = ROOT / "configs" / "boats"


def _run(args: list[str], timeout: float = 300.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, *args], capture_output=True, text=True, timeout=timeout, cwd=ROOT
    )


def fly(scenario: Path, work_dir: Path, *extra: str) -> dict[str, Any]:
    proc = _run(["-m", "sitl.scenario", str(scenario), "--json", "--work-dir", str(work_dir),
                 *extra])  # fmt: skip
    assert proc.returncode == 0, f"{scenario.name}: {proc.stdout[-500:]} {proc.stderr[-1500:]}"
    result: dict[str, Any] = json.loads(proc.stdout)
    return result


def zigzag(boat: str, work_dir: Path) -> dict[str, Any]:
    """The manoeuvre: the heavy boat by --boat, the light one by the scenario's own key."""
    scenario = SCENARIOS / "tune_zigzag.toml"
    if boat == "heavy":
        return fly(scenario, work_dir, "--boat", str(BOATS / "heavy.toml"))
    work_dir.mkdir(parents=True)
    keyed = work_dir / "tune_zigzag_light.toml"
    keyed.write_text(
        f'boat = "{BOATS / "light.toml"}"\n' + scenario.read_text(encoding="utf-8"),
        encoding="utf-8",
    )
    return fly(keyed, work_dir)


def last_step(result: dict[str, Any]) -> dict[str, Any]:
    step: dict[str, Any] = result["heading_steps"][-1]
    assert step["heading_deg"] == 90.0
    return step


@pytest.mark.timeout(
    600
)  # four SITL runs and a tune: 40 s on an idle machine, far more on a busy one
@pytest.mark.parametrize("boat", ["heavy", "light"])
def test_the_offline_tune_improves_the_heading_step(boat: str, tmp_path: Path) -> None:
    manoeuvre = zigzag(boat, tmp_path / "zigzag")
    assert "failure" not in manoeuvre
    proc = _run(["-m", "autopilot.tune", manoeuvre["tlog"], "--json"], timeout=120)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-1000:]
    proposal = json.loads(proc.stdout)
    assert proposal["complete"], proposal["refused"]
    assert {"HDG_KP", "HDG_KD", "SPD_KP", "SPD_KI", "CRUISE_THROTTLE"} <= set(proposal["params"])
    for fit in proposal["heading"]["bins"]:
        if fit["usable"]:
            assert fit["vaf_held_out_pct"] > 90.0
    params = [arg for name, value in proposal["params"].items()
              for arg in ("--param", f"{name}={value}")]  # fmt: skip
    board = ["--boat", str(BOATS / f"{boat}.toml")]
    default = last_step(fly(SCENARIOS / "heading_step.toml", tmp_path / "default", *board))
    tuned = last_step(fly(SCENARIOS / "heading_step.toml", tmp_path / "tuned", *board, *params))
    assert tuned["overshoot"] < 0.10
    assert tuned["overshoot"] < default["overshoot"]
    assert tuned["settle_s"] <= default["settle_s"]


def test_a_scenario_names_its_boat(tmp_path: Path) -> None:
    """`boat` is relative to the scenario's folder, else to the repository; a wrong one is
    the user's one-line error."""
    here = tmp_path / "here.toml"
    (tmp_path / "mine.toml").write_text("", encoding="utf-8")
    here.write_text('boat = "mine.toml"\n', encoding="utf-8")
    assert load_scenario(here).boat == tmp_path / "mine.toml"
    repo = tmp_path / "repo.toml"
    repo.write_text('boat = "configs/boats/heavy.toml"\n', encoding="utf-8")
    assert load_scenario(repo).boat == BOATS / "heavy.toml"
    wrong = tmp_path / "wrong.toml"
    wrong.write_text('boat = "no/such.toml"\n', encoding="utf-8")
    with pytest.raises(ConfigError, match="boat"):
        load_scenario(wrong)
    proc = _run(["-m", "sitl.scenario", str(SCENARIOS / "heading_step.toml"), "--boat",
                 str(tmp_path / "absent.toml")], timeout=60)  # fmt: skip
    assert proc.returncode == 2 and "absent.toml" in proc.stderr and "Traceback" not in proc.stderr
