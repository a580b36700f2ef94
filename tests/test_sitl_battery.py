"""The simulated pack: its chart, its sag under current, the charge drawn, the monitor's frames."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from drivers.hil import decode_frame
from drivers.mavlink import Parser
from drivers.samples import ActuatorCommand
from drivers.tomlconfig import ConfigError
from sitl.battery import Battery
from sitl.cli import load_scenario
from sitl.config import BatteryConfig, BoatConfig, load_boat_config
from sitl.hull import BoatModel, initial_state
from sitl.link import FrameEncoder
from sitl.waterjet import RPM_PER_RADPS
from sitl.world import Home, World

HOME = Home(37.9838, 23.7275, 0.0)
FRAME_USEC = 30_000


@pytest.fixture(scope="module")
def config() -> BoatConfig:
    return load_boat_config()


def test_open_circuit_voltage_follows_the_lipo_chart_and_clamps() -> None:
    pack = Battery(BatteryConfig(capacity_mah=1000.0), motors=2)
    assert pack.open_circuit_v() == pytest.approx(12.6)  # 3 x 4.20 V full
    pack.drawn_ah = 0.5  # half
    assert pack.open_circuit_v() == pytest.approx(3 * 3.84)
    pack.drawn_ah = 0.525  # between the chart's 45 % and 50 %
    assert pack.open_circuit_v() == pytest.approx(3 * (3.82 + 3.84) / 2)
    pack.drawn_ah = 2.0  # past empty: the chart's 0 % holds
    assert pack.charge < 0 and pack.open_circuit_v() == pytest.approx(3 * 3.27)


def test_the_world_draws_the_charge_the_motors_take_and_sags_by_the_packs_resistance(
    config: BoatConfig,
) -> None:
    world = World(config, HOME, seed=1)
    pack = world.battery
    throttle, drawn = 0.8, 0.0
    for _ in range(1000):  # 30 s
        before = world.battery.drawn_ah
        frame = world.advance(ActuatorCommand(0, throttle, 0.0, 0.0), FRAME_USEC)
        assert pack.drawn_ah > before
        drawn += pack.drawn_ah - before
    current = pack.current_a
    # The pack gives n d i, and its terminal voltage is E - R_b I.
    assert current == pytest.approx(2 * throttle * world.state.motor_current_a)
    assert pack.terminal_v == pytest.approx(pack.open_circuit_v() - 0.03 * current, abs=1e-4)
    assert 3.0 < current < 10.0  # amperes at 80 % throttle, two 540 motors
    # The monitor's consumed charge is its measured current summed: the pack's, give or take.
    last = frame.battery[-1]
    assert last.consumed_mah == pytest.approx(drawn * 1000.0, rel=0.02)
    assert last.voltage_v == pytest.approx(pack.terminal_v, abs=0.05)


def test_each_motor_sees_the_pack_behind_its_resistance_through_the_pwm(config: BoatConfig) -> None:
    # i = (d E - K_e w) / (R_m + n d^2 R_b): a world with a 1 ohm pack against the model
    # supplied with the same EMF and series resistance by hand.
    soft = replace(config, battery=replace(config.battery, internal_resistance_ohm=1.0,
                                           capacity_mah=1e15))
    world = World(soft, HOME, seed=2)
    model = BoatModel(soft)
    d = 0.6
    model.set_supply(world.battery.open_circuit_v(), 2 * d * d * 1.0)
    state = initial_state()
    for _ in range(300):
        world.advance(ActuatorCommand(0, d, 0.0, 0.0), FRAME_USEC)
        for _ in range(3):
            state = model.step(state, ActuatorCommand(0, d, 0.0, 0.0), 10_000)
    assert world.state.motor_radps == pytest.approx(state.motor_radps, rel=1e-9)
    stiff = World(config, HOME, seed=2)
    for _ in range(300):
        stiff.advance(ActuatorCommand(0, d, 0.0, 0.0), FRAME_USEC)
    assert world.state.motor_radps < 0.97 * stiff.state.motor_radps  # the sag slows the shaft


def test_a_drained_pack_turns_the_jets_slower(config: BoatConfig) -> None:
    def full_throttle_rpm(charge: float) -> float:
        pack = replace(config.battery, initial_charge=charge)
        world = World(replace(config, battery=pack), HOME, seed=3)
        for _ in range(200):  # 6 s: the shaft settles in a fraction of a second
            world.advance(ActuatorCommand(0, 1.0, 0.0, 0.0), FRAME_USEC)
        return world.state.motor_radps * RPM_PER_RADPS

    full, low = full_throttle_rpm(1.0), full_throttle_rpm(0.1)
    assert full == pytest.approx(15000, rel=0.05)  # the paper's 15,000 rpm on a full pack
    assert low < 0.92 * full  # 3.69 V a cell instead of 4.20


def test_frames_carry_the_monitor_at_its_rate_as_battery_status(config: BoatConfig) -> None:
    world = World(config, HOME, seed=4)
    encoder = FrameEncoder(1, 51)
    parser = Parser()
    samples = []
    for _ in range(100):  # 3 s at 10 Hz
        frame = world.advance(ActuatorCommand(0, 0.5, 0.0, 0.0), FRAME_USEC)
        decoded = decode_frame(parser.feed_raw(encoder.encode(frame)))
        assert decoded.issues == []
        for sent, got in zip(frame.battery, decoded.battery, strict=True):
            assert got.voltage_v == pytest.approx(sent.voltage_v, abs=0.001)  # mV
            assert got.current_a == pytest.approx(sent.current_a, abs=0.006)  # cA
            assert got.consumed_mah == pytest.approx(sent.consumed_mah, abs=0.5)  # mAh
            assert got.time_usec == frame.imu[-1].time_usec  # dated by the last HIL_SENSOR
        samples += frame.battery
    assert len(samples) == 30
    assert all(math.isfinite(s.current_a) and 11.5 < s.voltage_v < 12.7 for s in samples)


def test_the_same_seed_gives_the_same_battery_and_the_other_sensors_are_untouched(
    config: BoatConfig,
) -> None:
    runs = []
    for _ in range(2):
        world = World(config, HOME, seed=9)
        frames = [world.advance(ActuatorCommand(0, 0.7, 0.1, 0.0), FRAME_USEC) for _ in range(50)]
        runs.append([(f.battery, f.gps, f.rpm) for f in frames])
    assert runs[0] == runs[1]
    # The monitor draws from a Generator of its own: the seed's first five (environment,
    # IMU, magnetometer, GPS, RPM) are the ones they were before it existed.
    children = np.random.SeedSequence(9).spawn(6)
    assert [c.spawn_key for c in children[:5]] == [
        c.spawn_key for c in np.random.SeedSequence(9).spawn(5)
    ]


def test_a_scenario_replaces_only_the_battery_keys_it_gives(tmp_path, config: BoatConfig) -> None:
    path = tmp_path / "small.toml"
    path.write_text("[battery]\ncapacity_mah = 150.0\n", encoding="utf-8")
    pack = load_scenario(path).battery_of(config.battery)
    assert pack.capacity_mah == 150.0
    assert pack.internal_resistance_ohm == config.battery.internal_resistance_ohm
    bad = tmp_path / "bad.toml"
    bad.write_text("[battery]\ncell_ocv_v = [4.2, 3.0]\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"battery\.cell_ocv_v: must rise"):
        load_scenario(bad)
