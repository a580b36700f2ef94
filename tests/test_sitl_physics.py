"""Hull, waterjets and environment of the simulated boat, checked numerically."""

from __future__ import annotations

import itertools
import json
import math
import statistics
import subprocess
import sys
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numba
import numpy as np
import pytest

from drivers.samples import ActuatorCommand
from sitl.config import BoatConfig, EnvironmentConfig, load_boat_config
from sitl.environment import Environment, WaveFilter
from sitl.hull import (
    BoatModel,
    BoatState,
    Integrator,
    StepResult,
    initial_state,
    rk4_step,
    wind_forces,
    wrap_pi,
)
from sitl.station_physics import equilibria, holdable_drifts
from sitl.validate import (
    check_bucket,
    check_no_thrust,
    check_turn,
    check_zigzag,
    loglog_slope,
    simulate,
    thrust_and_power,
)
from sitl.waterjet import brake_power_w, static_thrust_n, steady_rpm


@pytest.fixture(scope="module")
def config() -> BoatConfig:
    return load_boat_config()


@pytest.fixture(scope="module")
def model(config: BoatConfig) -> BoatModel:
    return BoatModel(config)


def cmd(throttle: float, nozzle: float = 0.0, bucket: float = 0.0) -> ActuatorCommand:
    return ActuatorCommand(0, throttle, nozzle, bucket)


def run_env(model: BoatModel, env: Environment, command: ActuatorCommand, seconds: float,
            state: BoatState | None = None) -> list[BoatState]:
    s = state if state is not None else initial_state()
    out = []
    for _ in range(round(seconds / 0.005)):
        s = model.step(s, command, 5000, env.forcing(s.time_usec * 1e-6, s))
        out.append(s)
    return out


def make_env(config: BoatConfig, seed: int = 3, **keys: float) -> Environment:
    return Environment(EnvironmentConfig(**keys), config.wind_model, config.wave_model, 0.005,
                       np.random.default_rng(seed))


def test_static_thrust_is_quadratic_and_brake_power_cubic_in_rpm(config: BoatConfig) -> None:
    rows = thrust_and_power(config)
    assert loglog_slope(rows["rpm"], rows["thrust_n"]) == pytest.approx(2.0, abs=0.02)
    assert loglog_slope(rows["rpm"], rows["power_w"]) == pytest.approx(3.0, abs=0.05)
    assert rows["rpm"][-1] == pytest.approx(15000, rel=0.05)
    # Eq. A8: the measured thrust is what the brake power predicts.
    for measured, predicted in zip(rows["thrust_n"], rows["thrust_eq_a8_n"], strict=True):
        assert measured == pytest.approx(predicted, rel=0.01)


def test_helper_curves_scale_as_the_paper_says(config: BoatConfig) -> None:
    assert static_thrust_n(config, 14000) / static_thrust_n(config, 7000) == pytest.approx(4.0)
    assert brake_power_w(config, 14000) / brake_power_w(config, 7000) == pytest.approx(8.0)
    assert 2.0 < static_thrust_n(config, 15000) < 30.0  # newtons, two small jets
    assert steady_rpm(config, 1.0) == pytest.approx(15000, rel=0.05)
    assert steady_rpm(config, 0.0) == 0.0


def test_speed_rises_with_throttle_to_about_three_metres_per_second(model: BoatModel) -> None:
    speeds = [simulate(model, cmd(t), 30.0)[-1].u_mps for t in (0.25, 0.5, 0.75, 1.0)]
    assert speeds == sorted(speeds)
    assert 2.5 <= speeds[-1] <= 3.0


def test_thrust_falls_as_the_boat_speeds_up(model: BoatModel) -> None:
    states = simulate(model, cmd(1.0), 30.0)
    early = next(s for s in states if s.rpm > 14900)
    assert states[-1].rpm == pytest.approx(early.rpm, rel=0.01)
    assert early.u_mps < 1.0 < 2.5 < states[-1].u_mps
    assert states[-1].thrust_n < 0.8 * early.thrust_n


def test_turning_circle_is_a_few_boat_lengths_to_starboard(config: BoatConfig) -> None:
    check = check_turn(config)
    assert check.data["yaw_rate_radps"] > 0.0
    assert 2.0 <= check.data["diameter_m"] / config.hull.length_m <= 8.0


def test_port_nozzle_mirrors_starboard(model: BoatModel) -> None:
    port = simulate(model, cmd(1.0, -1.0), 20.0)[-1]
    starboard = simulate(model, cmd(1.0, 1.0), 20.0)[-1]
    assert port.r_radps == pytest.approx(-starboard.r_radps, rel=1e-9)
    assert port.v_mps == pytest.approx(-starboard.v_mps, rel=1e-9)


def test_zigzag_20_20_completes(config: BoatConfig) -> None:
    check = check_zigzag(config)
    assert check.passed, check.figure


def test_no_yaw_without_thrust(config: BoatConfig) -> None:
    check = check_no_thrust(config)
    assert check.data["max_yaw_rate_radps"] == 0.0


def test_bucket_reverses_surge_and_turn(config: BoatConfig) -> None:
    data = check_bucket(config).data
    assert data["ahead_u"] > 0.0 > data["astern_u"]
    assert data["ahead_r"] > 0.0 > data["astern_r"]


def test_half_bucket_cancels_most_thrust(model: BoatModel) -> None:
    neutral_point = 1.0 / (1.0 + model.jets.reverse_efficiency)
    start = replace(initial_state(), bucket=neutral_point)
    s = simulate(model, cmd(1.0, 0.0, neutral_point), 5.0, state=start)[-1]
    assert s.rpm > 14000
    assert abs(s.thrust_n) > 5.0
    assert abs(s.u_mps) < 1e-9


def test_nozzle_and_bucket_servos_are_slew_limited(config: BoatConfig, model: BoatModel) -> None:
    s = model.step(initial_state(), cmd(0.5, 1.0, 1.0), 5000)
    assert s.nozzle_rad == pytest.approx(math.radians(config.nozzle.slew_deg_per_s) * 0.005)
    assert s.bucket == pytest.approx(config.bucket.slew_per_s * 0.005)
    s = simulate(model, cmd(0.5, 1.0, 1.0), 1.0)[-1]
    assert s.nozzle_rad == pytest.approx(math.radians(config.nozzle.max_angle_deg))
    assert s.bucket == 1.0


def test_rk4_converges_with_step_size(model: BoatModel) -> None:
    # Start with the servo at its target: its rate limit is applied per step (a hold).
    start = replace(initial_state(), nozzle_rad=0.6 * model.jets.max_angle_rad)
    coarse = simulate(model, cmd(0.8, 0.6), 5.0, state=start, step_usec=5000)[-1]
    fine = simulate(model, cmd(0.8, 0.6), 5.0, state=start, step_usec=1000)[-1]
    assert coarse.north_m == pytest.approx(fine.north_m, abs=1e-4)
    assert coarse.east_m == pytest.approx(fine.east_m, abs=1e-4)
    assert coarse.yaw_rad == pytest.approx(fine.yaw_rad, abs=1e-5)


def test_dynamic_current_matches_quasi_steady_current(config: BoatConfig) -> None:
    """With a step small enough to integrate L di/dt, the motor behaves the same."""
    slow_motor = replace(config, motor=replace(config.motor, inductance_h=2e-3))
    dynamic = BoatModel(slow_motor)
    assert dynamic.electrical_tau_s > 2 * 0.0005
    a = simulate(dynamic, cmd(1.0), 0.5, step_usec=500)[-1]
    b = simulate(BoatModel(config), cmd(1.0), 0.5, step_usec=500)[-1]
    assert a.motor_current_a != b.motor_current_a or a.motor_radps != b.motor_radps
    assert a.rpm == pytest.approx(b.rpm, rel=0.02)


def test_boat_drifts_with_the_current(config: BoatConfig, model: BoatModel) -> None:
    env = make_env(config, current_speed_mps=0.5, current_towards_deg=90.0)
    s = run_env(model, env, cmd(0.0), 60.0)[-1]
    assert s.vel_east_mps == pytest.approx(0.5, abs=0.01)
    assert s.vel_north_mps == pytest.approx(0.0, abs=0.01)


def test_current_speed_can_vary_slowly(config: BoatConfig) -> None:
    env = make_env(config, current_speed_mps=0.5, current_variation_mps=0.2,
                   current_variation_period_s=100.0)
    assert env.current_ned(0.0) == pytest.approx((0.5, 0.0))
    assert env.current_ned(25.0)[0] == pytest.approx(0.7)
    assert env.current_ned(75.0)[0] == pytest.approx(0.3)


def test_wind_pushes_the_boat_downwind(config: BoatConfig, model: BoatModel) -> None:
    env = make_env(config, wind_speed_mps=8.0, wind_towards_deg=180.0)
    s = run_env(model, env, cmd(0.0), 30.0)[-1]
    assert s.vel_north_mps < -0.05
    calm = run_env(model, make_env(config), cmd(0.0), 30.0)[-1]
    assert calm.vel_north_mps == 0.0


def test_waves_are_band_limited_and_scale_with_height(config: BoatConfig,
                                                      model: BoatModel) -> None:
    wave = WaveFilter(config.wave_model, 0.005)
    rng = np.random.default_rng(5)
    ys = wave.run(rng.standard_normal((40000, 3)))[:, 0].tolist()
    assert statistics.pstdev(ys) == pytest.approx(1.0, rel=0.15)
    # Band-limited: successive samples are strongly correlated at a 5 ms step.
    lag1 = sum(a * b for a, b in itertools.pairwise(ys)) / sum(y * y for y in ys)
    assert lag1 > 0.95

    def yaw_rate_std(height: float) -> float:
        env = make_env(config, seed=9, wave_height_m=height)
        return statistics.pstdev(s.r_radps for s in run_env(model, env, cmd(0.0), 20.0))

    small, large = yaw_rate_std(0.1), yaw_rate_std(0.4)
    assert yaw_rate_std(0.0) == 0.0
    assert large > 2.0 * small > 0.0


def test_wrap_pi_range() -> None:
    assert wrap_pi(math.pi) == pytest.approx(math.pi)
    assert wrap_pi(-math.pi) == pytest.approx(math.pi)
    assert wrap_pi(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    for k in range(-20, 21):
        assert -math.pi < wrap_pi(k * 0.7) <= math.pi


def test_validate_cli_passes_writes_plots_and_reports_json(tmp_path: Path) -> None:
    result = subprocess.run(
        [sys.executable, "-m", "sitl.validate", "--plot", str(tmp_path), "--json"],
        capture_output=True, text=True, timeout=60, check=False,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    report = json.loads(result.stdout)
    assert report["passed"] is True
    assert set(report["checks"]) == {
        "thrust_vs_rpm", "power_vs_rpm", "speed_vs_throttle", "turning_circle", "zigzag_20_20",
        "no_thrust_no_turn", "bucket_reverses"}
    assert sorted(p.name for p in tmp_path.glob("*.png")) == [
        "speed_throttle.png", "thrust_power.png", "turning_circle.png", "zigzag.png"]


def test_validate_cli_rejects_a_bad_config_in_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "boat.toml"
    bad.write_text("[hull]\nmass_kg = 0.0\n")
    result = subprocess.run([sys.executable, "-m", "sitl.validate", "--config", str(bad)],
                            capture_output=True, text=True, timeout=60, check=False)
    assert result.returncode == 2
    assert result.stderr.count("\n") == 1 and "hull.mass_kg" in result.stderr


def manoeuvre(time_s: float) -> ActuatorCommand:
    """Full ahead, hard over both ways, bucket down and up again, then slow ahead."""
    nozzle = 0.0
    for start, angle in ((2.0, 1.0), (5.0, -1.0), (8.0, 0.3), (14.0, -0.5)):
        if time_s >= start:
            nozzle = angle
    return ActuatorCommand(0, 1.0 if time_s < 16.0 else 0.4, nozzle,
                           1.0 if 11.0 <= time_s < 14.0 else 0.0)


def fly_manoeuvre(model: BoatModel, config: BoatConfig, step_usec: int,
                  **environment: float) -> dict[int, BoatState]:
    """20 s of `manoeuvre`, commands held per 30 ms frame; the state at each frame's end."""
    env = Environment(EnvironmentConfig(**environment), config.wind_model, config.wave_model,
                      step_usec * 1e-6, np.random.default_rng(1))
    s, out = initial_state(), {}
    while s.time_usec < 20_000_000:
        command = manoeuvre(s.time_usec // 30000 * 0.03)
        s = model.step(s, command, step_usec, env.forcing(s.time_usec * 1e-6, s))
        if s.time_usec % 30000 == 0:
            out[s.time_usec] = s
    return out


@pytest.mark.parametrize("environment", [
    {}, {"current_speed_mps": 0.3, "current_towards_deg": 90.0, "wind_speed_mps": 4.0,
         "wind_towards_deg": 200.0}], ids=["calm", "current_and_wind"])
def test_configured_step_tracks_a_fine_step_reference(config: BoatConfig, model: BoatModel,
                                                      environment: dict[str, float]) -> None:
    # The 10 ms step against 1 ms over 20 s of hard manoeuvring. Measured: 0.3 mm / 0.003 deg
    # in calm water, 2.5 mm / 0.03 deg with wind (its drag is held over the step, first
    # order). The bounds, 1 cm and 0.1 deg, are 50x below the GPS noise and the heading
    # noise the autopilot sees, so the coarse step is invisible to it.
    assert config.physics_step_usec == 10000
    coarse = fly_manoeuvre(model, config, config.physics_step_usec, **environment)
    fine = fly_manoeuvre(model, config, 1000, **environment)
    assert coarse.keys() == fine.keys() and len(fine) == 666
    for t, ref in fine.items():
        s = coarse[t]
        assert math.hypot(s.north_m - ref.north_m, s.east_m - ref.east_m) < 0.01, t
        assert abs(math.degrees(wrap_pi(s.yaw_rad - ref.yaw_rad))) < 0.1, t
        assert s.rpm == pytest.approx(ref.rpm, abs=5.0)
        assert s.u_mps == pytest.approx(ref.u_mps, abs=2e-3)
        assert s.nozzle_rad == pytest.approx(ref.nozzle_rad, abs=1e-12)
        assert s.bucket == pytest.approx(ref.bucket, abs=1e-12)
    assert max(abs(s.r_radps) for s in fine.values()) > 0.5  # the manoeuvre turns hard


def test_servos_move_inside_the_step(model: BoatModel) -> None:
    # Without wind, the only error of a coarse step is RK4's own: a helm that acted at the
    # step's start (the servo position held over the step) would miss by centimetres.
    s0 = initial_state()
    coarse, fine = s0, s0
    for k in range(2000):
        command = manoeuvre(k * 0.01 // 0.03 * 0.03)
        coarse = model.step(coarse, command, 10000)
        for _ in range(10):
            fine = model.step(fine, command, 1000)
    assert coarse.time_usec == fine.time_usec == 20_000_000
    assert math.hypot(coarse.north_m - fine.north_m, coarse.east_m - fine.east_m) < 1e-3
    assert abs(wrap_pi(coarse.yaw_rad - fine.yaw_rad)) < math.radians(0.01)


def test_dynamic_and_quasi_steady_current_agree_on_the_hull(model: BoatModel) -> None:
    """The two integrators share the hull: at a step that resolves L/R they agree."""
    def run(integrate: Integrator) -> StepResult:
        x = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # yaw, u, v, r, omega, i, nozzle, bucket
        out: StepResult | None = None
        for _ in range(10000):  # 0.2 s at 20 us
            out = integrate(*x, 1.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 2e-5)
            x = out[2:6] + out[8:12]
        assert out is not None
        return out

    assert model.resolves_current(2e-5)
    dynamic, quasi = run(model.integrate_dynamic), run(model.integrate)
    assert dynamic[8] != quasi[8]  # the shaft speeds differ, by the current's lag only
    assert dynamic[8] == pytest.approx(quasi[8], rel=2e-3)
    assert dynamic[5] == pytest.approx(quasi[5], rel=2e-3)  # yaw rate
    assert dynamic[10] == quasi[10]  # nozzle


@pytest.mark.skipif(numba.config.DISABLE_JIT, reason="NUMBA_DISABLE_JIT: nothing is compiled")
def test_compiled_step_agrees_with_its_python_source(config: BoatConfig, model: BoatModel) -> None:
    """numba's build of the step and the wind drag against the same source run as Python
    (as NUMBA_DISABLE_JIT=1 runs it), over the hard manoeuvre in wind and current."""
    env = make_env(config, current_speed_mps=0.3, current_towards_deg=90.0, wind_speed_mps=4.0,
                   wind_towards_deg=200.0)
    cn, ce = env.current_steady_ned

    def advance(step: Integrator, wind: Callable[..., tuple[float, float, float]],
                x: tuple[float, ...], command: ActuatorCommand) -> tuple[float, ...]:
        psi, u, v, r, w, nozzle, bucket = x
        fx, fy, mz = wind(env.wind, math.cos(psi), math.sin(psi), u, v)
        return step(model.constants, psi, u, v, r, w, nozzle, bucket, command.throttle,
                    command.nozzle, command.bucket, cn, ce, fx, fy, mz, 0.01)

    compiled = python = (0.0,) * 7  # yaw, u, v, r, omega, nozzle, bucket
    worst, turned = 0.0, 0.0
    for k in range(2000):
        command = manoeuvre(k * 0.01 // 0.03 * 0.03)
        a = advance(rk4_step, wind_forces, compiled, command)
        b = advance(rk4_step.py_func, wind_forces.py_func, python, command)
        worst = max(worst, *(abs(p - q) / max(1.0, abs(p)) for p, q in zip(a, b, strict=True)))
        compiled = (wrap_pi(a[2]), *a[3:6], a[8], a[10], a[11])
        python = (wrap_pi(b[2]), *b[3:6], b[8], b[10], b[11])
        turned = max(turned, abs(a[5]))
    assert worst < 1e-12
    assert turned > 0.5  # the manoeuvre turns hard


def test_the_hull_holds_still_with_wind_and_current_in_line_but_not_across(
    config: BoatConfig,
) -> None:
    """Issue 13's storm: a still hold needs the side force of air and water through the
    jet, within the nozzle's deflection. In line (4.5 m/s wind against a 0.35 m/s
    current) end-on to the wind it takes 0.09 N and no nozzle; across, every such
    heading needs more nozzle than the jet has (sitl/station_physics.py)."""
    wind = {"wind_speed_mps": 4.5, "wind_towards_deg": 0.0, "current_speed_mps": 0.35}
    in_line = equilibria(config, EnvironmentConfig(current_towards_deg=180.0, **wind))
    across = equilibria(config, EnvironmentConfig(current_towards_deg=90.0, **wind))
    held = [e for e in in_line if e.feasible]
    assert held and min(e.thrust_n for e in held) < 0.1
    assert across and not any(e.feasible for e in across)
    assert min(e.nozzle_deg for e in across) > config.nozzle.max_angle_deg


def test_across_the_wind_the_hull_creeps_against_the_push_but_cannot_drift_back_slowly(
    config: BoatConfig,
) -> None:
    """Why a storm hold cycles (sitl/station_physics.py --moving): with a 0.35 m/s current
    at right angles to 4.5 m/s of wind, steady drifts of 0.1-0.2 m/s against the push can
    be held, none between the wind's way and the current's, where both push."""
    env = EnvironmentConfig(
        wind_speed_mps=4.5, wind_towards_deg=0.0, current_speed_mps=0.35, current_towards_deg=90.0
    )
    for speed in (0.1, 0.2):
        towards = {d for d, _ in holdable_drifts(config, env, speed)}
        assert 225.0 in towards  # against both: south-west
        assert not any(0.0 <= d <= 90.0 for d in towards), (speed, sorted(towards))
