"""Sensor models inside the World: rates, timing, noise statistics, latency, outages."""

from __future__ import annotations

import itertools
import math
import statistics
from dataclasses import replace

import numpy as np
import pytest

from drivers.geo import LocalFrame
from drivers.samples import ActuatorCommand, GpsFix
from sitl.config import BoatConfig, load_boat_config
from sitl.hull import ROW_FIELDS
from sitl.sensors import GRAVITY_MPS2, Imu, Magnetometer, earth_field_ned
from sitl.world import IMU_MOTION, Fault, Frame, Home, World

HOME = Home(37.9838, 23.7275, heading_deg=0.0)
IDLE = ActuatorCommand(0, 0.0, 0.0, 0.0)
FULL = ActuatorCommand(0, 1.0, 0.0, 0.0)


@pytest.fixture(scope="module")
def config() -> BoatConfig:
    return load_boat_config()


def run(world: World, command: ActuatorCommand, seconds: float) -> list[Frame]:
    return [world.advance(command, 30000) for _ in range(round(seconds / 0.03))]


def test_rates_and_sample_times_line_up_with_the_imu(config: BoatConfig) -> None:
    frames = run(World(config, HOME, seed=1), IDLE, 3.0)
    imu = [s for f in frames for s in f.imu]
    mag = [s for f in frames for s in f.mag]
    gps = [s for f in frames for s in f.gps]
    rpm = [s for f in frames for s in f.rpm]
    assert (len(imu), len(mag), len(gps), len(rpm)) == (300, 150, 15, 30)
    imu_times = {s.time_usec for s in imu}
    assert all(s.time_usec in imu_times for s in mag)
    assert all(s.time_usec in imu_times for s in rpm)
    assert all(g.time_usec in imu_times for g in gps)
    start = 0
    for f in frames:
        times = [s.time_usec for s in f.imu]
        assert times == sorted(times) and len(times) == 3
        assert all(start < t <= f.time_usec for t in times)
        assert times[-1] == f.time_usec == f.truth.time_usec
        start = f.time_usec


def test_imu_at_rest_reads_gravity_bias_and_noise(config: BoatConfig) -> None:
    frames = run(World(config, HOME, seed=2), IDLE, 30.0)
    imu = [s for f in frames for s in f.imu]
    for axis in range(3):
        accel = [s.accel_mps2[axis] for s in imu]
        gyro = [s.gyro_radps[axis] for s in imu]
        gravity = -GRAVITY_MPS2 if axis == 2 else 0.0
        expected_accel = gravity + config.imu.accel_bias_mps2[axis]
        assert statistics.fmean(accel) == pytest.approx(expected_accel, abs=0.01)
        assert statistics.fmean(gyro) == pytest.approx(config.imu.gyro_bias_radps[axis], abs=1e-3)
        # Differences remove the slowly walking bias and leave sqrt(2) x white noise.
        diffs = [b - a for a, b in itertools.pairwise(accel)]
        assert statistics.pstdev(diffs) / math.sqrt(2) == pytest.approx(
            config.imu.accel_noise_mps2, rel=0.1)
        gdiffs = [b - a for a, b in itertools.pairwise(gyro)]
        assert statistics.pstdev(gdiffs) / math.sqrt(2) == pytest.approx(
            config.imu.gyro_noise_radps, rel=0.1)


def test_imu_reads_the_motion_columns_of_a_step_row() -> None:
    assert ROW_FIELDS[IMU_MOTION:IMU_MOTION + 5] == (
        "u_mps", "v_mps", "r_radps", "u_dot_mps2", "v_dot_mps2")


def test_imu_feels_the_acceleration(config: BoatConfig) -> None:
    world = World(config, HOME, seed=3)
    first = run(world, FULL, 0.6)
    surge = statistics.fmean(s.accel_mps2[0] for f in first[5:] for s in f.imu)
    assert surge > 0.5  # the boat accelerates forward at full throttle from rest
    quiet = replace(config, imu=replace(config.imu, accel_noise_mps2=0.0,
                                        accel_bias_mps2=(0.0, 0.0, 0.0),
                                        accel_bias_walk_mps2_rts=0.0))
    world = World(quiet, HOME, seed=3)
    frame = run(world, ActuatorCommand(0, 1.0, 1.0, 0.0), 20.0)[-1]
    state = world.state
    # Steady turn: centripetal acceleration r*u on the y axis, pointing into the turn.
    assert frame.imu[-1].accel_mps2[1] == pytest.approx(
        state.v_dot_mps2 + state.r_radps * state.u_mps, abs=1e-12)
    assert frame.imu[-1].accel_mps2[1] > 1.0


def test_magnetometer_follows_heading(config: BoatConfig) -> None:
    east_home = Home(HOME.lat_deg, HOME.lon_deg, heading_deg=90.0)
    frames = run(World(config, east_home, seed=4), IDLE, 3.0)
    mag = [s for f in frames for s in f.mag]
    bn, be, bd = earth_field_ned(config.mag)
    hard = config.mag.hard_iron_gauss
    # Heading east: body x points east, body y points south.
    expect = (be + hard[0], -bn + hard[1], bd + hard[2])
    for axis in range(3):
        values = [s.field_gauss[axis] for s in mag]
        assert statistics.fmean(values) == pytest.approx(expect[axis], abs=1e-3)
        assert statistics.pstdev(values) == pytest.approx(config.mag.noise_gauss, rel=0.2)
    assert math.hypot(bn, be, bd) == pytest.approx(config.mag.strength_gauss)


def test_gps_noise_is_about_as_configured(config: BoatConfig) -> None:
    world = World(config, HOME, seed=5)
    fixes = [g for f in run(world, IDLE, 60.0) for g in f.gps]
    frame = LocalFrame(HOME.lat_deg, HOME.lon_deg)
    ned = [frame.to_ned(g.lat_deg, g.lon_deg) for g in fixes]
    north = [p[0] for p in ned]
    diffs = [b - a for a, b in itertools.pairwise(north)]
    assert statistics.pstdev(diffs) / math.sqrt(2) == pytest.approx(config.gps.noise_m, rel=0.15)
    speeds = [g.vel_north_mps for g in fixes]
    assert statistics.pstdev(speeds) == pytest.approx(config.gps.vel_noise_mps, rel=0.2)
    assert all(g.fix_type == 3 and g.eph_m == config.gps.eph_m for g in fixes)


def exact_gps(config: BoatConfig) -> BoatConfig:
    return replace(config, gps=replace(config.gps, noise_m=0.0, bias_sigma_m=0.0,
                                       vel_noise_mps=0.0, alt_noise_m=0.0))


def test_gps_reports_where_the_boat_was_one_latency_ago(config: BoatConfig) -> None:
    world = World(exact_gps(config), HOME, seed=6)
    truth_at: dict[int, tuple[float, float]] = {}
    fixes: list[GpsFix] = []
    for _ in range(400):
        frame = world.advance(FULL, 30000, lambda s: truth_at.update(
            {s.time_usec: (s.north_m, s.east_m)}))
        fixes.extend(frame.gps)
    local = LocalFrame(HOME.lat_deg, HOME.lon_deg)
    lag = round(config.gps.latency_s * 1e6)
    late = [g for g in fixes if g.time_usec > 5_000_000]
    for g in late:
        north, _east, _down = local.to_ned(g.lat_deg, g.lon_deg)
        assert north == pytest.approx(truth_at[g.time_usec - lag][0], abs=1e-6)
        assert north < truth_at[g.time_usec][0] - 0.2  # moving at ~2.7 m/s: visibly behind


def test_gps_outage_yields_no_fixes_during_it(config: BoatConfig) -> None:
    world = World(config, HOME, seed=7, faults=[Fault("gps_outage", 2.0, 3.0)])
    fixes = [g for f in run(world, IDLE, 8.0) for g in f.gps]
    times = [g.time_usec for g in fixes]
    assert not [t for t in times if 2_000_000 <= t < 5_000_000]
    assert [t for t in times if t < 2_000_000] and [t for t in times if t >= 5_000_000]
    assert len(fixes) == 40 - 15


def test_mag_and_imu_outages(config: BoatConfig) -> None:
    faults = [Fault("mag_outage", 1.0, 1.0), Fault("imu_outage", 3.0, 0.5)]
    world = World(config, HOME, seed=8, faults=faults)
    frames = run(world, IDLE, 6.0)
    mag_times = [s.time_usec for f in frames for s in f.mag]
    assert not [t for t in mag_times if 1_000_000 <= t < 2_000_000]
    assert len(mag_times) == 300 - 50
    imu = [s for f in frames for s in f.imu]
    assert len(imu) == 600
    dead = [s for s in imu if math.isnan(s.accel_mps2[0])]
    assert {s.time_usec for s in dead} == set(range(3_000_000, 3_500_000, 10_000))
    assert all(math.isnan(v) for s in dead for v in s.accel_mps2 + s.gyro_radps)
    assert world.fault_active("gcs_link_loss") is False


def test_rpm_sensor_reads_shaft_speed_with_noise(config: BoatConfig) -> None:
    world = World(config, HOME, seed=9)
    samples = [r for f in run(world, FULL, 10.0) for r in f.rpm][-50:]
    assert statistics.fmean(r.rpm for r in samples) == pytest.approx(world.state.rpm, rel=0.01)
    assert statistics.pstdev(r.rpm for r in samples) == pytest.approx(
        config.rpm_sensor.noise_rpm, rel=0.35)


def test_imu_and_mag_blocks_do_not_change_the_samples(config: BoatConfig) -> None:
    # The noise is drawn a block at a time and the IMU works out a frame's samples in one
    # call; neither the block nor the samples per call may show in the output, and the
    # deviates are the Generator's own sequence in order (12 per IMU, 3 per mag).
    truth = np.array([[1.0 + 0.01 * k, -0.2, 0.3, 0.1, -0.05] for k in range(40)])  # u v r u' v'
    valid = [k % 5 != 0 for k in range(40)]

    def imu_run(block: int, per_call: int, seed: int = 5) -> list[object]:
        imu = Imu(config.imu, 0.01, np.random.default_rng(seed), block=block)
        out: list[object] = []
        for k in range(0, 40, per_call):
            count = min(per_call, 40 - k)
            out += imu.samples(k, 1, truth, k, 1, 0, count, valid[k:k + count])
        return out

    def mag_run(block: int) -> list[object]:
        mag = Magnetometer(config.mag, np.random.default_rng(6), block=block)
        return [mag.sample(k, math.cos(0.1 * k), math.sin(0.1 * k)) for k in range(40)]

    assert imu_run(3, 1) == imu_run(256, 3) == imu_run(7, 40)
    assert mag_run(7) == mag_run(256)
    imu = Imu(config.imu, 0.01, np.random.default_rng(5), block=4)
    first = imu.samples(1, 1, np.zeros((1, 5)), 0, 1, 0, 1)[0]
    n = np.random.default_rng(5).standard_normal(12)
    walk = config.imu.gyro_bias_walk_radps_rts * math.sqrt(0.01)
    assert first.gyro_radps[0] == (config.imu.gyro_bias_radps[0] + walk * n[9]
                                   + config.imu.gyro_noise_radps * n[3])
    assert imu_run(3, 1) != imu_run(3, 1, seed=6)
