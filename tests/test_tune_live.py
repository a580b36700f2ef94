"""The live tune's parts without the boat: its plan, a ground station's log, the abort rules,
the command line's mistakes and a silent link. The flight itself is tests/test_tune_live_sitl.py.

Costs about 2 s (one real UDP port that nobody answers, for half a second).
"""

from __future__ import annotations

import math
import struct
import tomllib
from pathlib import Path

import numpy as np
import pytest
from autopilot_harness import free_udp_port
from pymavlink.dialects.v20 import ardupilotmega as mav

from autopilot import tune
from autopilot.mode_numbers import GUIDED, HOLD, MANUAL
from autopilot.tune_live.abort import Abort, manoeuvre_refusal, text_refusal
from autopilot.tune_live.plan import PlanError, build_plan
from autopilot.tuning.logdata import read_tlog
from drivers.mavlink import Encoder

ROOT = Path(__file__).resolve().parents[1]


def test_the_default_plan_is_the_offline_scenarios_manoeuvre() -> None:
    """configs/scenarios/tune_zigzag.toml's steps, from its start, are the live default."""
    scenario = tomllib.loads((ROOT / "configs/scenarios/tune_zigzag.toml").read_text())
    start = scenario["auto_start_s"]
    expected = [(g["at_s"] - start, g["heading_deg"], g["speed_mps"]) for g in scenario["guided"]]
    plan = build_plan()
    assert [(s.at_s, s.heading_offset_deg, s.speed_mps) for s in plan.steps] == expected
    assert plan.duration_s == scenario["duration_s"] - start
    room = plan.room()
    # +20 deg at 2 m/s for 7 s is the farthest the ideal track goes aside, to starboard only.
    assert room.starboard_m == pytest.approx(2.0 * 7.0 * math.sin(math.radians(20.0)))
    assert room.port_m == 0.0
    ends = [t.at_s for t in plan.steps[1:]] + [plan.duration_s]
    travelled = sum(s.speed_mps * (end - s.at_s) for s, end in zip(plan.steps, ends, strict=True))
    assert 0.95 * travelled < room.ahead_m < travelled


@pytest.mark.parametrize(
    ("kwargs", "reason"),
    [
        ({"zigzag_speeds_mps": ()}, "at least one zig-zag speed"),
        ({"speed_steps_mps": (1.0, -1.0)}, "speed step -1"),
        ({"zigzag_speeds_mps": (math.nan,)}, "zig-zag speed nan"),
        ({"holds": 1}, "at least 2"),
        ({"step_deg": 60.0}, "at most 45"),
        ({"hold_s": math.inf}, "hold time inf"),
    ],
)
def test_a_plan_that_cannot_be_flown_is_refused(kwargs: dict, reason: str) -> None:
    with pytest.raises(PlanError, match=reason):
        build_plan(**kwargs)


def _gcs_tlog(path: Path) -> None:
    """What a ground station hears: heartbeats, SERVO_OUTPUT_RAW, ATTITUDE, position, a
    parameter; the vehicle's boot clock passes 2^32 us (71.6 min) in the middle."""
    vehicle, station = Encoder(1, 1), Encoder(255, 190)
    records: list[bytes] = []
    boot_ms0 = 4_290_000  # 4290 s since boot: SERVO_OUTPUT_RAW's uint32 wraps at 4294.97 s
    stamp = 1_700_000_000_000_000

    def add(encoder: Encoder, msg: mav.MAVLink_message, t_ms: int) -> None:
        records.append(struct.pack(">Q", stamp + t_ms * 1000) + encoder.encode(msg))

    ctrl_ts = struct.unpack("<f", struct.pack("<f", 0.03))[0]
    add(vehicle, mav.MAVLink_param_value_message(b"CTRL_TS", ctrl_ts, 9, 90, 5), boot_ms0)
    for k in range(400):
        t_ms = boot_ms0 + 30 * k
        if k % 33 == 0:
            mode = HOLD if k < 132 else GUIDED  # armed in HOLD, then in GUIDED from 132 on
            flags = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_SAFETY_ARMED
            add(vehicle, mav.MAVLink_heartbeat_message(11, 3, flags, mode, 4, 3), t_ms)
            gcs = mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)  # ours: never the vehicle's
            add(station, gcs, t_ms)
        nozzle_us = 1500 + (250 if (k // 50) % 2 else -250)
        servo_time = (t_ms * 1000) & 0xFFFFFFFF
        channels = [1600, nozzle_us, 1000] + [0] * 13
        if k == 200:
            channels[1] = 0  # a channel not driven: no command of ours, counted
        add(vehicle, mav.MAVLink_servo_output_raw_message(servo_time, 0, *channels), t_ms)
        yaw_rate = 0.2 if nozzle_us > 1500 else -0.2
        add(vehicle, mav.MAVLink_attitude_message(t_ms, 0, 0, 0.001 * k, 0, 0, yaw_rate), t_ms)
        if k % 3 == 0:
            position = mav.MAVLink_global_position_int_message(
                t_ms, 379838000, 237275000, 0, 0, 150, 0, 0, 0
            )
            add(vehicle, position, t_ms)
    path.write_bytes(b"".join(records))


def test_a_ground_stations_log_becomes_the_series(tmp_path: Path) -> None:
    path = tmp_path / "gcs.tlog"
    _gcs_tlog(path)
    data = read_tlog(path)
    s = data.series
    assert data.params["CTRL_TS"] == 0.03  # the float32 read as the decimal that was set
    assert s.ts == pytest.approx(0.03) and len(s) == 400, "one grid across the clock's wrap"
    assert s.t_s[-1] - s.t_s[0] == pytest.approx(399 * 0.03)
    assert np.all(s.throttle == pytest.approx(0.6)) and np.all(s.bucket == 0.0)
    assert set(np.round(s.nozzle, 3)) == {-0.5, 0.5}
    # The command and the response on one clock: they agree but where the dropped command
    # left the one before it held (sample 200, the first of a new sign).
    assert list(np.flatnonzero(s.yaw_rate_radps * s.nozzle < 0)) == [200]
    # Armed in HOLD is not engaged (the motor idles there), GUIDED is.
    assert not s.engaged[:131].any() and s.engaged[133:].all()
    notes = "; ".join(s.notes)
    assert "commands from SERVO_OUTPUT_RAW" in notes and "ATTITUDE.yawspeed" in notes
    assert "servo_out_of_range: 1" in notes


def test_the_abort_rules() -> None:
    assert manoeuvre_refusal(GUIDED, True) is None
    reason = manoeuvre_refusal(MANUAL, True)
    assert reason is not None and "MANUAL" in reason
    assert manoeuvre_refusal(GUIDED, False) == "the vehicle disarmed"
    said = text_refusal("Failsafe: GCS lost for 5.0 s, GUIDED -> HOLD")
    assert said is not None and "GCS lost" in said
    assert text_refusal("Failsafe cleared: GCS heartbeat back") is None
    assert text_refusal("Mode GUIDED") is None
    assert text_refusal("position target refused: heading hold needs GUIDED") is not None
    woken: list[int] = []
    abort = Abort(wake=lambda: woken.append(1))
    abort.trigger("first")
    abort.trigger("second")
    assert abort.reason == "first" and abort.set and woken == [1]


def _main(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    try:
        code = tune.main(argv)
    except SystemExit as exc:
        code = int(exc.code or 0)
    return code, capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "reason"),
    [
        (["--connect", "udpout:127.0.0.1:9", "x.tlog"], "not both"),
        (["x.tlog", "--accept"], "--accept is for the live tune"),
        (["x.tlog", "--holds", "4"], "--holds is for the live tune"),
        (["--connect", "udpout:127.0.0.1:9", "--zigzag-speeds", "1,x"], "'x' is not a number"),
        (["--connect", "udpout:127.0.0.1:9", "--holds", "1"], "at least 2"),
        (["--connect", "udpout:127.0.0.1:9", "--source-system", "0"], "not a system id"),
        (["--connect", "nonsense"], "--connect nonsense"),
    ],
)
def test_a_mistake_on_the_command_line_is_one_line_and_exit_2(
    argv: list[str], reason: str, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    tlog = ["--tlog", str(tmp_path / "t.tlog")] if "--connect" in argv else []
    code, err = _main([*argv, *tlog], capsys)
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and reason in err, err


def test_a_session_never_writes_over_another(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    taken = tmp_path / "taken.tlog"
    taken.write_bytes(b"")
    code, err = _main(["--connect", "udpout:127.0.0.1:9", "--tlog", str(taken)], capsys)
    assert code == 2 and "exists already" in err


def test_a_silent_link_is_one_line_and_exit_3(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    url = f"udpout:127.0.0.1:{free_udp_port()}"
    argv = ["--connect", url, "--yes", "--connect-timeout", "0.5", "--tlog", str(tmp_path / "t")]
    code, err = _main(argv, capsys)
    assert code == 3
    assert len(err.strip().splitlines()) == 1
    assert "no vehicle heartbeat" in err and "nothing was changed" in err, err
