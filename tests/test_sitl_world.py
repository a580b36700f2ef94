"""The World API: determinism, config errors, frames, truth and faults."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from drivers.geo import LocalFrame
from drivers.samples import ActuatorCommand
from drivers.tomlconfig import ConfigError
from sitl.config import DEFAULT_CONFIG_PATH, BoatConfig, EnvironmentConfig, load_boat_config
from sitl.hull import BoatModel, BoatState, initial_state
from sitl.world import Fault, Home, World, truth_csv_header, truth_csv_row

HOME = Home(37.9838, 23.7275, heading_deg=30.0, alt_m=2.0)
ROUGH = EnvironmentConfig(current_speed_mps=0.3, current_towards_deg=90.0, wind_speed_mps=4.0,
                          wind_towards_deg=200.0, wave_height_m=0.3)


def truth_csv(seed: int, seconds: float = 6.0) -> str:
    world = World(load_boat_config(), HOME, seed=seed, environment=ROUGH)
    lines = [truth_csv_header()]
    sensors = []
    for k in range(round(seconds / 0.03)):
        command = ActuatorCommand(0, 0.7, math.sin(k * 0.05), 0.0)
        frame = world.advance(command, 30000, lambda s: lines.append(truth_csv_row(s)))
        sensors.append((frame.imu, frame.mag, frame.gps, frame.rpm))
    return "\n".join(lines) + "\n" + repr(sensors)


def assert_close(a: list[tuple[float, ...]], b: list[tuple[float, ...]]) -> None:
    """Equal rows but for rounding (numba's libm may round differently from CPython's)."""
    assert len(a) == len(b)
    for row_a, row_b in zip(a, b, strict=True):
        assert row_a == pytest.approx(row_b, rel=1e-12, abs=1e-12)


def test_same_seed_gives_identical_output_and_different_seed_differs() -> None:
    first, again, other = truth_csv(11), truth_csv(11), truth_csv(12)
    assert first == again
    assert first != other
    truth_only = [t.split("\n[")[0] for t in (first, other)]
    assert truth_only[0] != truth_only[1]  # waves make the truth itself depend on the seed


def test_truth_csv_has_a_value_per_column() -> None:
    config = load_boat_config()
    step = config.physics_step_usec
    world = World(config, HOME, seed=1)
    rows: list[str] = []
    world.advance(ActuatorCommand(0, 0.5, 0.0, 0.0), 30000, lambda s: rows.append(truth_csv_row(s)))
    assert len(rows) == 30000 // step  # one per physics step
    header = truth_csv_header().split(",")
    assert header[0] == "time_usec"
    assert all(len(r.split(",")) == len(header) for r in rows)
    assert [int(r.split(",")[0]) for r in rows] == list(range(step, 30001, step))


def test_recording_the_truth_does_not_change_the_run() -> None:
    config = load_boat_config()
    recorded, plain = (World(config, HOME, seed=8, environment=ROUGH) for _ in range(2))
    rows: list[str] = []
    for k in range(50):
        command = ActuatorCommand(0, 0.8, math.sin(k * 0.1), 0.0)
        a = recorded.advance(command, 30000, lambda s: rows.append(truth_csv_row(s)))
        b = plain.advance(command, 30000)
        assert a == b
    assert recorded.state == plain.state
    assert rows[-1] == truth_csv_row(plain.state)


def test_frame_truth_matches_state_and_local_frame() -> None:
    world = World(load_boat_config(), HOME, seed=2)
    assert world.state.yaw_rad == pytest.approx(math.radians(30.0))
    frame = None
    for _ in range(100):
        frame = world.advance(ActuatorCommand(0, 1.0, 0.3, 0.0), 30000)
    assert frame is not None and world.time_usec == 3_000_000 == frame.time_usec
    state: BoatState = world.state
    lat, lon, alt = LocalFrame(HOME.lat_deg, HOME.lon_deg, HOME.alt_m).to_geodetic(
        state.north_m, state.east_m)
    t = frame.truth
    assert (t.lat_deg, t.lon_deg, t.alt_m) == (lat, lon, alt)
    assert t.yaw_rad == state.yaw_rad and t.yaw_rate_radps == state.r_radps
    assert math.hypot(t.vel_north_mps, t.vel_east_mps) == pytest.approx(
        math.hypot(state.u_mps, state.v_mps))
    assert (t.roll_rad, t.pitch_rad) == (0.0, 0.0)


def test_environment_argument_overrides_the_config() -> None:
    config = load_boat_config()
    still = World(config, HOME, seed=3)
    drifting = World(config, HOME, seed=3, environment=EnvironmentConfig(
        current_speed_mps=0.5, current_towards_deg=0.0))
    for _ in range(300):
        still.advance(ActuatorCommand(0, 0.0, 0.0, 0.0), 30000)
        drifting.advance(ActuatorCommand(0, 0.0, 0.0, 0.0), 30000)
    assert still.state.north_m == 0.0
    assert drifting.state.north_m > 2.0


def test_advance_rejects_durations_off_the_imu_grid() -> None:
    world = World(load_boat_config(), HOME, seed=4)
    for bad in (0, -10000, 15000):
        with pytest.raises(ValueError, match="multiple of the IMU period"):
            world.advance(ActuatorCommand(0, 0.0, 0.0, 0.0), bad)
    frame = world.advance(ActuatorCommand(0, 0.0, 0.0, 0.0), 10000)
    assert len(frame.imu) == 1


def test_fault_kinds_are_checked_and_timed() -> None:
    with pytest.raises(ValueError, match="unknown fault kind"):
        Fault("engine_fire", 1.0, 2.0)
    with pytest.raises(ValueError):
        Fault("gps_outage", 1.0, -2.0)
    fault = Fault("gcs_link_loss", 1.0, 2.0)
    assert [fault.active(t) for t in (999_999, 1_000_000, 2_999_999, 3_000_000)] == [
        False, True, True, False]
    world = World(load_boat_config(), HOME, seed=5, faults=[fault])
    assert world.fault_active("gcs_link_loss", 1_500_000)
    assert not world.fault_active("gcs_link_loss")


def test_default_config_file_matches_the_documented_defaults() -> None:
    assert DEFAULT_CONFIG_PATH.is_file()
    assert load_boat_config() == BoatConfig()
    config = load_boat_config()
    assert (config.physics_step_usec, config.frame_period_usec, config.imu_period_usec) == (
        10000, 30000, 10000)


def write_variant(tmp_path: Path, old: str, new: str) -> Path:
    text = DEFAULT_CONFIG_PATH.read_text()
    assert old in text
    path = tmp_path / "boat.toml"
    path.write_text(text.replace(old, new, 1))
    return path


@pytest.mark.parametrize(
    ("old", "new", "key"),
    [
        ("mass_kg = 4.0", "mass_kg = -1.0", "hull.mass_kg"),
        ("mass_kg = 4.0", "mass_kgs = 4.0", "hull.mass_kgs"),
        ("count = 2", "count = 2.5", "waterjet.count"),
        ("rate_hz = 50.0", "rate_hz = 30.0", "mag.rate_hz"),
        ("frame_period_s = 0.030", "frame_period_s = 0.025", "sim.frame_period_s"),
        ("accel_bias_mps2 = [0.05, -0.03, 0.02]", "accel_bias_mps2 = [0.05]",
         "imu.accel_bias_mps2"),
        ("max_angle_deg = 30.0", 'max_angle_deg = "wide"', "nozzle.max_angle_deg"),
    ],
)
def test_invalid_config_names_the_key(tmp_path: Path, old: str, new: str, key: str) -> None:
    with pytest.raises(ConfigError) as info:
        load_boat_config(write_variant(tmp_path, old, new))
    message = str(info.value)
    assert key in message and "\n" not in message


def test_unreadable_config_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no such file"):
        load_boat_config(tmp_path / "missing.toml")
    broken = tmp_path / "broken.toml"
    broken.write_text("[hull\nmass_kg = 4")
    with pytest.raises(ConfigError, match="invalid TOML"):
        load_boat_config(broken)


def test_commands_beyond_the_actuator_travel_are_clamped() -> None:
    config = load_boat_config()
    wild, tame = World(config, HOME, seed=6), World(config, HOME, seed=6)
    for _ in range(50):
        wild.advance(ActuatorCommand(0, 3.0, -7.0, -1.0), 30000)
        tame.advance(ActuatorCommand(0, 1.0, -1.0, 0.0), 30000)
    assert wild.state == tame.state
    with pytest.raises(ValueError, match="finite"):
        wild.advance(ActuatorCommand(0, float("nan"), 0.0, 0.0), 30000)


@pytest.mark.parametrize(("physics_step_s", "motor_inductance_h"),
                         [(0.01, None), (0.005, None), (0.01, 1.3e-2)],
                         ids=["quasi_steady", "two_steps_per_imu_sample", "current_state"])
def test_frames_step_the_model_as_its_step_function_does(
    physics_step_s: float, motor_inductance_h: float | None
) -> None:
    # The compiled frame loop, with the forcing table and the wind worked out inside it,
    # against BoatModel.step with Environment.forcing one step at a time; 13 mH makes the
    # 10 ms step resolve the motor's L/R, so the current is then a state. A noiseless IMU
    # shows which step's truth each sample read.
    config = load_boat_config()
    quiet = replace(config.imu, accel_noise_mps2=0.0, gyro_noise_radps=0.0,
                    accel_bias_mps2=(0.0, 0.0, 0.0), gyro_bias_radps=(0.0, 0.0, 0.0),
                    accel_bias_walk_mps2_rts=0.0, gyro_bias_walk_radps_rts=0.0)
    config = replace(config, sim=replace(config.sim, physics_step_s=physics_step_s), imu=quiet)
    if motor_inductance_h is not None:
        config = replace(config, motor=replace(config.motor, inductance_h=motor_inductance_h))
    # An ideal pack (no resistance, too large to drain), so the world's supply is the
    # model's own; tests/test_sitl_battery.py checks the world against a real pack.
    config = replace(config, battery=replace(config.battery, internal_resistance_ohm=0.0,
                                             capacity_mah=1e15))
    step_usec = config.physics_step_usec
    rough = replace(ROUGH, current_variation_mps=0.1, current_variation_period_s=5.0)
    world, spare = (World(config, HOME, seed=4, environment=rough) for _ in range(2))
    model, env = BoatModel(config), spare.environment  # the same seed: the same wave noise
    assert model.resolves_current(step_usec * 1e-6) == (motor_inductance_h is not None)
    s = initial_state(0, math.radians(HOME.heading_deg))
    stepped: list[BoatState] = []
    expected: list[BoatState] = []
    imu = []
    for k in range(400):  # past a refill of the forcing table
        command = ActuatorCommand(0, 0.7, math.sin(k * 0.05), 1.0 if 200 <= k < 230 else 0.0)
        imu.extend(world.advance(command, 30000, stepped.append).imu)
        for _ in range(30000 // step_usec):
            s = model.step(s, command, step_usec, env.forcing(s.time_usec * 1e-6, s))
            expected.append(s)
    assert [x.time_usec for x in stepped] == [x.time_usec for x in expected]
    assert_close([astuple_floats(x) for x in stepped], [astuple_floats(x) for x in expected])
    assert world.state == stepped[-1]
    at = {x.time_usec: x for x in stepped}
    assert len(imu) == 1200
    for sample in imu:
        x = at[sample.time_usec]
        assert sample.accel_mps2[:2] == (x.u_dot_mps2 - x.r_radps * x.v_mps,
                                         x.v_dot_mps2 + x.r_radps * x.u_mps)
        assert sample.gyro_radps[2] == x.r_radps


def astuple_floats(s: BoatState) -> tuple[float, ...]:
    return (s.north_m, s.east_m, s.yaw_rad, s.u_mps, s.v_mps, s.r_radps, s.u_dot_mps2,
            s.v_dot_mps2, s.motor_radps, s.motor_current_a, s.nozzle_rad, s.bucket, s.thrust_n)


def test_numba_disable_jit_runs_the_same_world() -> None:
    """NUMBA_DISABLE_JIT=1 runs the compiled functions' source as Python: the same run."""
    script = ("import sys; sys.path.insert(0, sys.argv[1]); import tests.test_sitl_world as t; "
              "print(t.truth_csv(11, 1.5))")
    root = Path(__file__).resolve().parents[1]
    result = subprocess.run([sys.executable, "-c", script, str(root)], capture_output=True,
                            text=True, timeout=60, check=True,
                            env=dict(os.environ, NUMBA_DISABLE_JIT="1"))
    python, compiled = result.stdout.rstrip("\n"), truth_csv(11, 1.5)
    rows = [line.split(",") for line in python.split("\n[")[0].splitlines()[1:]]
    expected = [line.split(",") for line in compiled.split("\n[")[0].splitlines()[1:]]
    assert [r[0] for r in rows] == [r[0] for r in expected]
    assert_close([tuple(map(float, r[1:])) for r in rows],
                 [tuple(map(float, r[1:])) for r in expected])


def test_warm_compiles_or_loads_the_simulators_numba_code_and_says_so() -> None:
    root = Path(__file__).resolve().parents[1]
    proc = subprocess.run(
        [sys.executable, "-m", "sitl.warm"], cwd=root, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.startswith("sitl.warm: compiled or loaded in ")
