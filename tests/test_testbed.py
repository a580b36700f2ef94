"""The paper's testbed: its numbers, its two verifications, and an independent third."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys

import control
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from autopilot.control import testbed
from autopilot.control.pid import PositionalPID, VelocityPID


@pytest.fixture(scope="module")
def paper():
    return testbed.run(ts=0.03, kp=2.0, ki=1.0, kd=0.0, duration=10.0)


def test_analog_peak_is_one_plus_e_to_minus_two_at_two_seconds(paper):
    assert round(paper.analog_peak, 4) == 1.1353
    assert paper.analog_peak == pytest.approx(1.0 + math.exp(-2.0), abs=1e-6)
    assert paper.analog_peak_time == pytest.approx(2.0, abs=1e-3)


def test_positional_form_peak_matches_paper(paper):
    assert round(paper.positional.peak, 4) == 1.1395
    assert paper.positional.peak_time == pytest.approx(1.95)
    assert paper.positional.stable


def test_velocity_form_has_no_overshoot_and_is_slower(paper):
    vel, pos = paper.velocity, paper.positional
    assert vel.peak < 1.0
    assert np.all(np.diff(vel.block) >= -1e-12), "velocity form response is not monotonic"
    t = paper.t
    rise = lambda y: t[np.argmax(y >= 0.9)]  # noqa: E731
    assert rise(vel.block) > rise(pos.block) + 1.0
    assert vel.stable


def test_block_equals_equation_for_the_paper(paper):
    assert paper.positional.block_vs_equation_max_abs < 1e-12
    assert paper.velocity.block_vs_equation_max_abs < 1e-12


@settings(max_examples=200, deadline=None)
@given(
    kp=st.floats(0.0, 5.0),
    ki=st.floats(0.0, 5.0),
    kd=st.floats(0.0, 0.4),
    ts=st.floats(0.005, 0.3),
)
def test_block_simulation_equals_difference_equations(kp, ki, kd, ts):
    # Rounding grows like 1/(1-|p|)^2 along the recursion; a loop with a pole at
    # 0.9992 amplifies the last bit of a double to ~1e-12 by itself.
    assume(np.max(np.abs(testbed.closed_loop_poles(kp, ki, kd, ts))) < 0.98)
    n = 200
    for pid, equation in (
        (PositionalPID(kp, ki, kd, ts), testbed.equation_positional(kp, ki, kd, ts, n)),
        (VelocityPID(kp, ki, kd, ts), testbed.equation_velocity(kp, ki, kd, ts, n)),
    ):
        block = testbed.simulate_block(pid, ts, n)
        scale = max(1.0, float(np.max(np.abs(equation))))
        assert np.max(np.abs(block - equation)) <= 1e-12 * scale


def _python_control_step(kp, ki, kd, ts, n, form):
    """The same loop built independently: ZOH(1/s) in feedback with the PID's z-domain TF."""
    plant = control.c2d(control.tf([1.0], [1.0, 0.0]), ts, method="zoh")  # T_s / (z - 1)
    z = control.tf([1.0, 0.0], [1.0], ts)
    pid_tf = kp + ki * ts / (z - 1) + (kd / ts) * (z - 1) / z  # eq. (27) with z^-1 = 1/z
    if form == "positional":
        loop = control.feedback(pid_tf * plant, 1)
    else:
        # Eq. (39): only the integral sees the reference, through K_ic T_s z / (z - 1).
        loop = (ki * ts * z / (z - 1)) * control.feedback(plant, pid_tf)
    loop = control.minreal(loop, verbose=False)
    _, y = control.forced_response(loop, T=np.arange(n) * ts, U=np.ones(n))
    return np.asarray(y).ravel()


@pytest.mark.parametrize("form", ["positional", "velocity"])
@pytest.mark.parametrize("kp, ki, kd, ts", [(2.0, 1.0, 0.0, 0.03), (1.5, 0.7, 0.05, 0.1)])
def test_independent_cross_check_with_python_control(form, kp, ki, kd, ts):
    n = testbed.sample_count(ts, 10.0)
    ours = testbed.run(ts=ts, kp=kp, ki=ki, kd=kd, duration=10.0)
    loop = ours.positional if form == "positional" else ours.velocity
    reference = _python_control_step(kp, ki, kd, ts, n, form)
    assert np.max(np.abs(loop.block - reference)) < 1e-9


def test_unstable_period_is_reported_with_a_pole_outside_the_unit_circle():
    result = testbed.run(ts=2.5, kp=2.0, ki=1.0, kd=0.0, duration=25.0)
    for loop in (result.positional, result.velocity):
        assert not loop.stable
        assert np.max(np.abs(loop.poles)) > 1.0


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"ts": 0.0}, "ts must be > 0"),
        ({"ts": -0.03}, "ts must be > 0"),
        ({"kp": float("nan")}, "kp must be a finite"),
        ({"duration": 0.001}, "duration"),
    ],
)
def test_bad_arguments_raise_value_error(kwargs, match):
    with pytest.raises(ValueError, match=match):
        testbed.run(**kwargs)


def _cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "autopilot.testbed", *args],
        capture_output=True,
        text=True,
        timeout=60,
    )


def test_cli_json_prints_the_papers_figures():
    proc = _cli("--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["ts"] == 0.03 and out["kp"] == 2.0 and out["ki"] == 1.0 and out["kd"] == 0.0
    assert out["analog"] == {"peak": 1.1353, "peak_time": 2.0}
    assert out["positional"]["peak"] == 1.1395
    assert out["positional"]["peak_time"] == pytest.approx(1.95)
    assert out["positional"]["stable"] is True
    assert out["velocity"]["peak"] < 1.0
    assert out["velocity"]["block_vs_equation_max_abs"] < 1e-12
    assert all(len(p) == 2 for p in out["positional"]["poles"])


def test_cli_csv_and_plot(tmp_path):
    csv_path, png_path = tmp_path / "tb.csv", tmp_path / "tb.png"
    proc = _cli("--csv", str(csv_path), "--plot", str(png_path), "--duration", "3")
    assert proc.returncode == 0, proc.stderr
    with csv_path.open() as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == list(testbed.CSV_COLUMNS)
    assert len(rows) == 101  # n = 0..round(3 / 0.03)
    assert float(rows[0]["t"]) == 0.0 and float(rows[0]["positional_block"]) == 0.0
    assert float(rows[1]["positional_block"]) == pytest.approx(0.06)
    assert png_path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    "args",
    [
        ("--ts", "0"),
        ("--ts", "-1"),
        ("--kp", "nan"),
        ("--ki", "abc"),
        ("--bogus",),
        ("--duration", "1e9"),
        ("--ts", "1e-9"),
    ],
)
def test_cli_bad_arguments_one_line_exit_2(args):
    proc = _cli(*args)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "error" in lines[0] and "Traceback" not in proc.stderr
