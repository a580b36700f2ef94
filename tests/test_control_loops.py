"""The speed, heading and RPM loops: wrapping, reversal, steering thrust, feed-forward, bumpless."""

from __future__ import annotations

import math

import pytest

from autopilot.control.loops import Controllers, speed_along_bow
from autopilot.control.pid import PositionalPID, VelocityPID
from autopilot.params import Params
from autopilot.types import NavState, Setpoint
from drivers.samples import ActuatorCommand

TS_US = 30_000


def nav(yaw_deg: float = 0.0, speed: float = 0.0, course_deg: float | None = None) -> NavState:
    course = math.radians(yaw_deg if course_deg is None else course_deg)
    return NavState(
        time_usec=0,
        north_m=0.0,
        east_m=0.0,
        vel_north_mps=speed * math.cos(course),
        vel_east_mps=speed * math.sin(course),
        yaw_rad=math.radians(yaw_deg),
        yaw_rate_radps=0.0,
        gyro_bias_z_radps=0.0,
        position_std_m=0.5,
        yaw_std_rad=0.01,
        position_healthy=True,
        heading_healthy=True,
    )


def params(**overrides: float) -> Params:
    # Integral and setpoint ramp off so one tick shows the proportional response alone.
    base = {"HDG_KI": 0.0, "HDG_KD": 0.0, "SPD_KI": 0.0, "HDG_SP_SLEW": 720.0}
    base.update(overrides)
    return Params(overrides=base)


def sp(speed: float, yaw_deg: float | None) -> Setpoint:
    return Setpoint(speed_mps=speed, yaw_rad=None if yaw_deg is None else math.radians(yaw_deg))


def test_speed_along_bow_is_negative_astern() -> None:
    assert speed_along_bow(nav(90.0, 1.0)) == pytest.approx(1.0)
    assert speed_along_bow(nav(90.0, 1.0, course_deg=-90.0)) == pytest.approx(-1.0)
    assert speed_along_bow(nav(0.0, 1.0, course_deg=90.0)) == pytest.approx(0.0, abs=1e-12)


def test_heading_error_wraps_across_pi() -> None:
    c = Controllers(params(HDG_KP=1.0))
    cmd = c.update(nav(-179.0, 1.5), sp(1.5, 179.0), None, TS_US)
    # 179 deg wanted from -179 deg is 2 deg to port, not 358 deg to starboard.
    assert cmd.nozzle == pytest.approx(-math.radians(2.0), rel=1e-9)
    assert c.heading_terms.p == pytest.approx(-math.radians(2.0), rel=1e-9)


def test_bucket_down_astern_flips_the_nozzle() -> None:
    ahead = Controllers(params(HDG_KP=1.0)).update(nav(0.0), sp(1.0, 10.0), None, TS_US)
    astern = Controllers(params(HDG_KP=1.0)).update(nav(0.0), sp(-1.0, 10.0), None, TS_US)
    assert ahead.bucket == 0.0 and astern.bucket == 1.0
    assert ahead.nozzle > 0.0
    assert astern.nozzle == pytest.approx(-ahead.nozzle)
    assert astern.throttle == pytest.approx(ahead.throttle)  # throttle from |speed|


def test_astern_speed_loop_pushes_harder_when_moving_the_wrong_way() -> None:
    p = params(SPD_KP=0.5)
    still = Controllers(p).update(nav(0.0, 0.0), sp(-1.0, 0.0), None, TS_US)
    forward = Controllers(p).update(nav(0.0, 0.5), sp(-1.0, 0.0), None, TS_US)
    assert still.bucket == forward.bucket == 1.0
    # First tick is bumpless (P starts from the error it sees), so compare a second tick.
    c = Controllers(p)
    c.update(nav(0.0, 0.0), sp(-1.0, 0.0), None, TS_US)
    slower = c.update(nav(0.0, -0.5), sp(-1.0, 0.0), None, 2 * TS_US)  # going astern at 0.5
    c2 = Controllers(p)
    c2.update(nav(0.0, 0.0), sp(-1.0, 0.0), None, TS_US)
    faster = c2.update(nav(0.0, -1.5), sp(-1.0, 0.0), None, 2 * TS_US)
    assert slower.throttle > faster.throttle


def test_minimum_throttle_while_heading_error_is_large() -> None:
    p = params(STEER_MIN_THR=0.3, STEER_ERR_DEG=30.0)
    large = Controllers(p).update(nav(0.0), sp(0.0, 90.0), None, TS_US)
    small = Controllers(p).update(nav(0.0), sp(0.0, 10.0), None, TS_US)
    none = Controllers(p).update(nav(0.0), sp(0.0, None), None, TS_US)
    assert large.throttle == pytest.approx(0.3)
    assert small.throttle == 0.0
    assert none.throttle == 0.0 and none.nozzle == 0.0


def test_feed_forward_gives_cruise_throttle_at_cruise_speed() -> None:
    p = params(CRUISE_SPEED=2.0, CRUISE_THROTTLE=60.0)
    c = Controllers(p)
    cmd = c.update(nav(0.0, 2.0), sp(2.0, 0.0), None, TS_US)
    assert cmd.throttle == pytest.approx(0.6)
    assert c.speed_terms.ff == pytest.approx(0.6)
    half = Controllers(p).update(nav(0.0, 1.0), sp(1.0, 0.0), None, TS_US)
    assert half.throttle == pytest.approx(0.3)


def _motor_rpm(throttle: float, rpm: float, load: float, dt: float) -> float:
    """First-order PMDC motor whose steady rpm is throttle * 15000 * load."""
    return rpm + (throttle * 15000.0 * load - rpm) * dt / 0.1


def test_rpm_loop_holds_the_rpm_setpoint_under_load() -> None:
    p = params(RPM_LOOP_ENABLE=1, RPM_MAX=15000.0, RPM_KP=0.5, RPM_KI=3.0, SPD_KP=0.0)
    c = Controllers(p)
    rpm = 0.0
    cmd = None
    for k in range(1, 400):
        cmd = c.update(nav(0.0, 1.0), sp(1.0, 0.0), rpm, k * TS_US)
        rpm = _motor_rpm(cmd.throttle, rpm, load=0.7, dt=0.03)
    assert cmd is not None
    demand = c.speed_terms.output  # the speed loop's demand, 1/1.5 * 0.5
    assert c.rpm_terms.desired == pytest.approx(demand * 15000.0)
    assert rpm == pytest.approx(demand * 15000.0, rel=0.01)  # load compensated by the PI
    assert cmd.throttle == pytest.approx(demand / 0.7, rel=0.01)


def test_rpm_loop_is_bypassed_when_disabled_or_unmeasured() -> None:
    on = params(RPM_LOOP_ENABLE=1)
    off = params(RPM_LOOP_ENABLE=0)
    a = Controllers(off).update(nav(0.0, 1.0), sp(1.0, 0.0), 1000.0, TS_US)
    b = Controllers(on).update(nav(0.0, 1.0), sp(1.0, 0.0), None, TS_US)
    c = Controllers(on)
    c.update(nav(0.0, 1.0), sp(1.0, 0.0), 1000.0, TS_US)
    d = c.update(nav(0.0, 1.0), sp(1.0, 0.0), 1000.0, 2 * TS_US)
    demand = 0.5 / 1.5
    assert a.throttle == pytest.approx(demand) and b.throttle == pytest.approx(demand)
    assert d.throttle > demand  # rpm far below the setpoint: the PI adds throttle


def _boat_speed(throttle: float, speed: float, dt: float) -> float:
    """Surge: thrust ~ throttle^2, drag ~ speed^2, top speed 2.5 m/s, 4 kg."""
    thrust = 6.0 * throttle**2
    drag = 6.0 / 2.5**2 * speed * abs(speed)
    return speed + (thrust - drag) / 4.0 * dt


def _settle(c: Controllers, p: Params, steps: int, speed: float = 0.0, t0: int = 0):
    outs = []
    for k in range(steps):
        cmd = c.update(nav(0.0, speed), sp(1.5, 0.0), None, t0 + (k + 1) * TS_US)
        speed = _boat_speed(cmd.throttle, speed, 0.03)
        outs.append(cmd.throttle)
    return speed, outs


def test_speed_loop_closes_on_a_boat_model() -> None:
    p = Params()
    c = Controllers(p)
    speed, _ = _settle(c, p, 1500)
    assert speed == pytest.approx(1.5, abs=0.02)


@pytest.mark.parametrize("name,value", [("SPD_KP", 1.5), ("SPD_KI", 1.0), ("CTRL_TS", 0.05)])
def test_live_gain_change_is_bumpless(name: str, value: float) -> None:
    p = Params()
    c = Controllers(p)
    speed, outs = _settle(c, p, 300)
    before = outs[-1]
    assert p.set(name, value) is None
    cmd = c.update(nav(0.0, speed), sp(1.5, 0.0), None, 301 * TS_US)
    assert abs(cmd.throttle - before) < 0.01
    assert c.speed_pid.gains == (p["SPD_KP"], p["SPD_KI"], p["SPD_KD"])
    assert c.speed_pid.ts == p["CTRL_TS"]


def test_form_switch_is_bumpless_and_takes_effect() -> None:
    p = Params()
    c = Controllers(p)
    assert isinstance(c.speed_pid, PositionalPID) and isinstance(c.heading_pid, PositionalPID)
    speed, outs = _settle(c, p, 300)
    assert p.set("SPD_FORM", 1) is None
    assert p.set("HDG_FORM", 1) is None
    assert isinstance(c.speed_pid, VelocityPID) and isinstance(c.heading_pid, VelocityPID)
    cmd = c.update(nav(0.0, speed), sp(1.5, 0.0), None, 301 * TS_US)
    assert abs(cmd.throttle - outs[-1]) < 0.01
    speed, _ = _settle(c, p, 1500, speed, 301 * TS_US)
    assert speed == pytest.approx(1.5, abs=0.02)


def test_reset_from_manual_command_is_bumpless() -> None:
    c = Controllers(Params())
    c.reset(ActuatorCommand(0, 0.7, 0.4, 0.0))
    cmd = c.update(nav(0.0, 1.0), sp(1.0, 20.0), None, TS_US)
    assert cmd.throttle == pytest.approx(0.7, abs=0.01)
    assert cmd.nozzle == pytest.approx(0.4, abs=0.01)


def test_nozzle_limit_and_slew() -> None:
    p = params(HDG_KP=10.0, NOZZLE_MAX=0.5, NOZZLE_SLEW=2.0)
    c = Controllers(p)
    seen = [c.update(nav(0.0, 1.0), sp(1.0, 60.0), None, k * TS_US).nozzle for k in range(1, 30)]
    steps = [b - a for a, b in zip([0.0, *seen], seen, strict=False)]
    assert max(steps) == pytest.approx(2.0 * 0.03)  # slew-limited at NOZZLE_SLEW * dt
    assert max(seen) == pytest.approx(0.5)
    assert p.set("NOZZLE_MAX", 0.3) is None
    for k in range(30, 60):
        last = c.update(nav(0.0, 1.0), sp(1.0, 60.0), None, k * TS_US).nozzle
    assert last == pytest.approx(0.3)


def test_idle_setpoint_gives_safe_outputs() -> None:
    c = Controllers(Params())
    c.update(nav(0.0, 1.0), sp(-1.0, 60.0), None, TS_US)
    cmd = c.update(nav(0.0, 1.0), Setpoint(0.0, None, idle=True), None, 2 * TS_US)
    assert (cmd.throttle, cmd.nozzle, cmd.bucket) == (0.0, 0.0, 0.0)


def test_heading_loop_turns_a_yaw_model_without_overshoot_beyond_10_percent() -> None:
    # Yaw: r' = (N * nozzle * thrust - r) / tau, thrust ~ throttle^2.
    c = Controllers(Params())
    yaw, r, speed = 0.0, 0.0, 1.5
    target = math.radians(90.0)
    peak = 0.0
    for k in range(1, 1000):
        n = nav(math.degrees(yaw), speed)
        cmd = c.update(n, Setpoint(1.5, target), None, k * TS_US)
        speed = _boat_speed(cmd.throttle, speed, 0.03)
        r += (2.5 * cmd.nozzle * (cmd.throttle / 0.5) ** 2 - r) / 0.5 * 0.03
        yaw = math.remainder(yaw + r * 0.03, math.tau)
        peak = max(peak, yaw)
    assert yaw == pytest.approx(target, abs=math.radians(2.0))
    assert peak < target * 1.10


def test_heading_setpoint_is_ramped_at_hdg_sp_slew() -> None:
    c = Controllers(params(HDG_SP_SLEW=30.0))
    desired = []
    for k in range(1, 5):
        c.update(nav(0.0, 1.0), sp(1.0, 90.0), None, k * TS_US)
        desired.append(math.degrees(c.heading_terms.desired))
    assert desired == pytest.approx([0.9, 1.8, 2.7, 3.6])


def test_heading_gain_change_during_a_large_error_is_bumpless() -> None:
    p = params(HDG_KP=2.0, NOZZLE_SLEW=100.0)
    c = Controllers(p)
    for k in range(1, 10):
        before = c.update(nav(0.0, 1.0), sp(1.0, 20.0), None, k * TS_US).nozzle
    assert p.set("HDG_KP", 5.0) is None  # moves the error clamp too
    after = c.update(nav(0.0, 1.0), sp(1.0, 20.0), None, 10 * TS_US).nozzle
    assert abs(after - before) < 0.01
