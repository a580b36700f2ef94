"""`--rerun` on our own log: the recomputed outputs are the logged ones, exactly.

The log is flown once per module by the real scenario runner (sitl.scenario's
`Runner`: the real simulator and autopilot processes over UDP in lockstep) on
configs/scenarios/replay_rerun.toml, with the ground station doing what the
scenario format cannot say yet: at two of its pauses it changes HDG_KP and
switches back to AUTO instead of sending a heading target. The run therefore
holds mode changes (HOLD, AUTO, GUIDED, AUTO), a parameter change made in flight,
a GPS outage (8 s) and the recorded ground station's packets at their place.
About 6 s of wall time for the flight; each re-run 1-2 s.
"""

from __future__ import annotations

import asyncio
import itertools
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from autopilot.replay.reader import TlogReader
from autopilot.tlog_sidecars import links_path, start_path
from drivers.mavlink import Encoder
from sitl.cli import load_scenario
from sitl.ground_station import command_long
from sitl.scenario import CONFIRM, GUIDED, Runner
from sitl.scenario_plan import GuidedStep, load_plan

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = ROOT / "configs" / "scenarios" / "replay_rerun.toml"
PARAM_AT_S, AUTO_AGAIN_AT_S = 20.0, 28.0
NEW_HDG_KP = 1.5
HOLD, AUTO = 4, 10


class ScriptedRunner(Runner):
    """The scenario runner, with two of the scenario's guided steps turned into other acts
    of a ground station (a parameter change, a return to AUTO), each while the world holds
    still and confirmed before it moves on."""

    async def _guided(self, step: GuidedStep) -> None:
        gs = self._gs
        assert gs is not None
        if step.at_s == PARAM_AT_S:
            gs.send(mav.MAVLink_param_set_message(1, 1, b"HDG_KP", NEW_HDG_KP, 9))
            await self._command(
                command_long(CONFIRM, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION), "parameter set"
            )
        elif step.at_s == AUTO_AGAIN_AT_S:
            await self._command(
                command_long(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, AUTO),
                "mode AUTO",
            )
        else:
            await super()._guided(step)


@pytest.fixture(scope="module")
def flown(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    work = tmp_path_factory.mktemp("rerun")
    runner = ScriptedRunner(SCENARIO, load_scenario(SCENARIO), load_plan(SCENARIO), work)
    result = asyncio.run(runner.run())
    assert "failure" not in result, result.get("failure")
    assert result["mission_complete"], result
    return Path(result["tlog"]), result


def replay(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "autopilot.replay", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        check=check,
    )


def rerun_json(*args: str) -> dict[str, Any]:
    return json.loads(replay(*args, "--rerun", "--json").stdout)


def _logged_modes(log: Path) -> list[int]:
    modes: list[int] = []
    for _t, hb in TlogReader(log).messages(["HEARTBEAT"]):
        ours = (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
        if ours and hb.base_mode & 128 and (not modes or modes[-1] != hb.custom_mode):
            modes.append(int(hb.custom_mode))
    return modes


def test_the_log_holds_what_the_rerun_must_reproduce(flown: tuple[Path, dict[str, Any]]) -> None:
    log, _result = flown
    assert _logged_modes(log) == [HOLD, AUTO, GUIDED, AUTO]  # armed in HOLD first
    sets = [m for _t, m in TlogReader(log).messages(["PARAM_SET"])]
    assert [(m.param_id, m.param_value) for m in sets] == [("HDG_KP", NEW_HDG_KP)]
    fixes = [m.time_usec for _t, m in TlogReader(log).messages(["HIL_GPS"]) if m.fix_type >= 3]
    assert max(b - a for a, b in itertools.pairwise(fixes)) > 7_000_000  # the outage
    assert links_path(log).exists() and start_path(log).exists()


def test_rerun_recomputes_every_logged_output_exactly(flown: tuple[Path, dict[str, Any]]) -> None:
    log, _result = flown
    out = rerun_json(str(log))
    rerun = out["rerun"]
    assert out["outputs_max_abs_diff"] == 0.0
    assert rerun["answers_compared"] == rerun["frames"] > 1000
    assert rerun["answer_time_mismatches"] == 0
    assert rerun["started_from"] == "start record"
    assert rerun["records_told_apart"].startswith("by the links sidecar")
    assert rerun["ground_station_messages"] > 50
    # The estimate the vehicle reported, recomputed: the same to the telemetry's resolution.
    assert out["estimator_vs_log"]["position_rms_m"] < 0.01
    assert out["estimator_vs_truth"]["samples"] > 1000
    assert out["gps_vs_truth"]["position_rms_m"] > out["estimator_vs_truth"]["position_rms_m"]


def test_what_if_a_gain_had_differed_shows_other_commands_open_loop(
    flown: tuple[Path, dict[str, Any]],
) -> None:
    log, _result = flown
    out = rerun_json(str(log), "--param", "HDG_KP=6", "--param", "spd_kp=0.4")
    assert out["outputs_max_abs_diff"] == 0.0  # the as-logged re-run still matches
    what_if = out["what_if"]
    assert what_if["changes"] == {"HDG_KP": 6.0, "SPD_KP": 0.4}
    assert "open loop" in what_if["note"] and "moved differently" in what_if["note"]
    assert what_if["commands_vs_logged"]["nozzle"]["max_abs"] > 0.05
    assert what_if["commands_vs_logged"]["throttle"]["rms"] > 0.0
    text = replay(str(log), "--rerun", "--param", "HDG_KP=6").stdout
    assert "open loop" in text and "nozzle" in text


def test_an_older_log_without_sidecars_and_with_the_simulator_on_1_1_is_still_rerun(
    flown: tuple[Path, dict[str, Any]], tmp_path: Path
) -> None:
    """Before the sidecars and the simulator's own component: told apart by ids and types."""
    log, _result = flown
    old = tmp_path / "old.tlog"
    renumbered = Encoder(1, 1)
    out = bytearray()
    for stamp, raw in TlogReader(log):
        packet = raw.buf
        if (raw.sysid, raw.compid) == (1, 51):
            if raw.spec.name == "BATTERY_STATUS":
                continue  # the simulators of those logs had no battery
            packet = renumbered.pack(raw.spec, raw.spec.payload.unpack(raw.payload))
        out += stamp.to_bytes(8, "big") + packet
    old.write_bytes(bytes(out))
    result = rerun_json(str(old))
    rerun = result["rerun"]
    assert rerun["records_told_apart"] == "by their ids (no links sidecar)"
    assert rerun["started_from"] == "defaults and the log's PARAM_VALUEs"
    assert any("no start record" in line for line in rerun["assumed"])
    assert rerun["frames"] == rerun["answers_compared"] > 1000
    # What the run started with is not in such a log (FS_GCS_ENABLE=2 was a --param): the
    # outputs need not match, but every answer is paired with its frame.
    assert rerun["answer_time_mismatches"] == 0
