"""The two PID forms: the paper's equations exactly, and what a real controller adds."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.control.pid import PositionalPID, VelocityPID, make_pid, wrap_pi

gains = st.floats(min_value=0.0, max_value=5.0)
periods = st.floats(min_value=0.005, max_value=0.5)
signals = st.lists(st.floats(min_value=-10.0, max_value=10.0), min_size=3, max_size=40)


@given(gains, gains, gains, periods, signals)
def test_positional_is_equation_30_term_for_term(kp, ki, kd, ts, errors):
    pid = PositionalPID(kp, ki, kd, ts)
    m1 = e1 = e2 = 0.0
    for e in errors:
        m = m1 + (kp + kd / ts) * e + (ki * ts - kp - 2 * kd / ts) * e1 + (kd / ts) * e2
        assert pid.update(e, 0.0) == pytest.approx(m, rel=1e-12, abs=1e-9)
        m1, e2, e1 = m, e1, e


@given(gains, gains, gains, periods, signals, st.floats(min_value=-5, max_value=5))
def test_velocity_is_equation_37_term_for_term(kp, ki, kd, ts, measurements, r):
    pid = VelocityPID(kp, ki, kd, ts)
    m1 = c1 = c2 = 0.0
    for c in measurements:
        m = m1 + ki * ts * r - (kp + kd / ts) * c - (ki * ts - kp - 2 * kd / ts) * c1 - kd / ts * c2
        assert pid.update(r, c) == pytest.approx(m, rel=1e-12, abs=1e-9)
        m1, c2, c1 = m, c1, c


def test_velocity_form_ignores_setpoint_steps_in_p_and_d():
    pid = VelocityPID(2.0, 1.0, 0.5, 0.1)
    out = pid.update(1.0, 0.0)  # a setpoint step: only the integral sees it
    assert out == pytest.approx(1.0 * 0.1 * 1.0)
    assert pid.p_term == 0.0 and pid.d_term == 0.0


def test_terms_sum_to_output_and_integral_is_backward_rectangle():
    pid = PositionalPID(2.0, 1.0, 0.1, 0.03)
    pid.update(1.0, 0.0)
    assert pid.i_term == pytest.approx(0.0)  # eq. (16): the integral uses e[n-1]
    assert pid.p_term == pytest.approx(2.0)
    assert pid.d_term == pytest.approx(0.1 / 0.03)
    pid.update(1.0, 0.25)
    assert pid.i_term == pytest.approx(1.0 * 0.03 * 1.0)
    assert pid.p_term + pid.i_term + pid.d_term == pytest.approx(pid.output)


@pytest.mark.parametrize("cls", [PositionalPID, VelocityPID])
def test_anti_windup_leaves_saturation_within_one_sample_of_sign_change(cls):
    pid = cls(1.0, 2.0, 0.0, 0.05, output_limits=(-1.0, 1.0))
    for _ in range(400):  # a long saturation: an unprotected integral would grow to 40
        assert pid.update(5.0, 0.0) <= 1.0
    assert pid.output == 1.0
    pid.update(-0.5, 0.0)  # the error changes sign
    second = pid.update(-0.5, 0.0)
    assert second < 1.0, "still saturated one sample after the error changed sign"


@pytest.mark.parametrize("cls", [PositionalPID, VelocityPID])
def test_bumpless_start_from_manual_output(cls):
    pid = cls(2.0, 1.0, 0.2, 0.03, output_limits=(0.0, 1.0))
    pid.reset(output=0.6, setpoint=1.0, measurement=0.9)
    first = pid.update(1.0, 0.9)
    assert abs(first - 0.6) < 0.01  # only the integral increment, no P or D kick


@pytest.mark.parametrize("cls", [PositionalPID, VelocityPID])
def test_gain_change_at_run_time_keeps_output_continuous(cls):
    pid = cls(1.0, 0.5, 0.0, 0.03)
    for _ in range(50):
        before = pid.update(1.0, 0.2)
    pid.set_gains(8.0, 4.0, 0.0)
    after = pid.update(1.0, 0.2)
    # Same error as before: the only change is one integral increment at the new gain.
    assert after == pytest.approx(before + 4.0 * 0.03 * 0.8)
    assert pid.gains == (8.0, 4.0, 0.0)


def test_heading_error_wraps_across_pi():
    deg = math.radians
    pos = PositionalPID(1.0, 0.0, 0.0, 0.03, error_hook=wrap_pi)
    # From -179 deg to +179 deg is 2 deg to port, not 358 deg to starboard.
    assert pos.update(deg(179.0), deg(-179.0)) == pytest.approx(deg(-2.0))
    # The velocity form differences the measurement: crossing +-pi is a 2 deg step.
    vel = VelocityPID(1.0, 0.0, 0.0, 0.03, error_hook=wrap_pi)
    vel.reset(measurement=deg(179.0))
    assert vel.update(deg(179.0), deg(-179.0)) == pytest.approx(deg(-2.0))


def test_wrap_pi_range():
    assert wrap_pi(math.pi) == math.pi
    assert wrap_pi(-math.pi) == math.pi
    assert wrap_pi(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_pi(0.1) == 0.1


def test_derivative_filter_smooths_but_converges():
    raw = PositionalPID(0.0, 0.0, 1.0, 0.01)
    filtered = PositionalPID(0.0, 0.0, 1.0, 0.01, derivative_tau_s=0.05)
    # A ramp of the error: the raw derivative is 1 at once, the filtered one approaches 1.
    first_raw = first_filtered = 0.0
    for n in range(1, 200):
        raw.update(0.01 * n, 0.0)
        filtered.update(0.01 * n, 0.0)
        if n == 2:
            first_raw, first_filtered = raw.d_term, filtered.d_term
    assert first_raw == pytest.approx(1.0)
    assert 0.0 < first_filtered < 0.5
    assert filtered.d_term == pytest.approx(1.0, rel=1e-6)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"ts": 0.0}, "ts must be > 0"),
        ({"ts": -0.1}, "ts must be > 0"),
        ({"kp": math.nan}, "kp must be a finite number"),
        ({"ki": math.inf}, "ki must be a finite number"),
        ({"output_limits": (1.0, -1.0)}, "lo < hi"),
        ({"output_limits": (1.0, 1.0)}, "lo < hi"),
        ({"derivative_tau_s": -1.0}, "derivative_tau_s"),
    ],
)
def test_bad_arguments_raise_clear_value_error(kwargs, match):
    args = {"kp": 1.0, "ki": 1.0, "kd": 0.0, "ts": 0.03} | kwargs
    limits = args.pop("output_limits", (None, None))
    tau = args.pop("derivative_tau_s", 0.0)
    for cls in (PositionalPID, VelocityPID):
        with pytest.raises(ValueError, match=match):
            cls(**args, output_limits=limits, derivative_tau_s=tau)


def test_make_pid_selects_form():
    assert isinstance(make_pid(0, 1, 1, 0, 0.03), PositionalPID)
    assert isinstance(make_pid(1, 1, 1, 0, 0.03), VelocityPID)
    with pytest.raises(ValueError, match="form"):
        make_pid(2, 1, 1, 0, 0.03)


@settings(max_examples=50)
@given(st.floats(min_value=-1.0, max_value=1.0), st.floats(min_value=-1.0, max_value=1.0))
def test_output_always_within_limits(r, c):
    pid = PositionalPID(50.0, 50.0, 1.0, 0.03, output_limits=(-0.5, 0.5))
    for _ in range(5):
        assert -0.5 <= pid.update(r, c) <= 0.5
