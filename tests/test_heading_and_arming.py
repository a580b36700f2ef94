"""A GPS compass's heading through the estimator and the vehicle, the start-up tilt, and the
arming check on the estimator's innovations (issue 13, and issue 9's `on_heading`)."""

from __future__ import annotations

import math

import pytest

from autopilot.arming import SensorWatch, arming_refusal
from autopilot.config import load_config
from autopilot.estimation import Estimator, EstimatorConfig
from autopilot.modes import HOLD
from autopilot.params import Params
from autopilot.types import NavState
from autopilot.vehicle import Vehicle
from drivers.geo import LocalFrame
from drivers.samples import ActuatorCommand, GpsFix, HeadingSample, ImuSample, MagSample
from sitl.config import EnvironmentConfig, load_boat_config
from sitl.world import Home, World

G = 9.80665
ORIGIN = LocalFrame(37.9838, 23.7275)
NORTH_FIELD = (0.25, 0.0, 0.40)  # body field of a level boat heading north, no declination


def fix(t: int) -> GpsFix:
    return GpsFix(t, ORIGIN.lat0_deg, ORIGIN.lon0_deg, 0.0, 0.0, 0.0, 0.0, 1.5, 3.0, 3, 10)


def still(seconds: float, heading: bool = True, mag: bool = True) -> Estimator:
    """An estimator fed a boat at rest heading north: IMU at 100 Hz, mag and a GPS compass
    (true north, 1 degree) at 50 Hz, GPS at 5 Hz."""
    est = Estimator(EstimatorConfig(), ORIGIN)
    for i in range(round(seconds * 100) + 1):
        t = i * 10_000
        assert est.on_imu(ImuSample(t, (0.0, 0.0, -G), (0.0, 0.0, 0.0))) is None
        if i % 2 == 0 and mag:
            assert est.on_mag(MagSample(t, NORTH_FIELD)) is None
        if i % 2 == 1 and heading:
            assert est.on_heading(HeadingSample(t, 0.0, math.radians(1.0))) is None
        if i % 20 == 0:
            assert est.on_gps(fix(t)) is None
    return est


def test_a_gps_compass_alone_sets_and_holds_the_heading() -> None:
    est = Estimator(EstimatorConfig(), ORIGIN)
    t = 0
    for i in range(300):
        t = i * 10_000
        est.on_imu(ImuSample(t, (0.0, 0.0, -G), (0.0, 0.0, 0.0)))
        if i % 10 == 0:
            assert est.on_heading(HeadingSample(t, math.radians(30.0), math.radians(0.5))) is None
        if i % 20 == 0:
            est.on_gps(fix(t))
    nav = est.nav_state()
    assert nav.yaw_rad == pytest.approx(math.radians(30.0), abs=1e-3)
    assert nav.heading_healthy  # the compass keeps the heading fresh without a magnetometer
    assert est.counters["heading_ok"] == 30 and est.counters["mag_ok"] == 0


def test_a_wrong_heading_is_gated_counted_then_reset_to_after_a_run() -> None:
    est = still(2.0)
    yaw_before = est.nav_state().yaw_rad
    t = 2_005_000
    note = est.on_heading(HeadingSample(t, math.radians(40.0), math.radians(1.0)))
    assert note is not None and note.startswith("HEADING rejected: innovation")
    assert est.counters["heading_gated"] == 1
    assert est.nav_state().yaw_rad == pytest.approx(yaw_before)  # not fused
    reset_after = EstimatorConfig().heading_reset_after
    for k in range(1, reset_after):
        est.on_imu(ImuSample(t + k * 1_000, (0.0, 0.0, -G), (0.0, 0.0, 0.0)))
        note = est.on_heading(HeadingSample(t + k * 1_000, math.radians(40.0), math.radians(1.0)))
    assert note is not None and note.startswith("HEADING heading reset to the GPS heading")
    assert est.counters["heading_resets"] == 1
    assert est.nav_state().yaw_rad == pytest.approx(math.radians(40.0))


@pytest.mark.parametrize(
    "sample, reason",
    [
        (HeadingSample(2_010_000, math.nan, 0.01), "HEADING rejected: heading nan rad"),
        (HeadingSample(2_010_000, 9.0, 0.01), "HEADING rejected: heading 9.0 rad"),
        (HeadingSample(2_010_000, 0.0, -0.1), "HEADING rejected: accuracy -0.1 rad"),
        (HeadingSample(2_010_000, 0.0, math.radians(45.0)), "HEADING rejected: accuracy 45.0"),
        (HeadingSample(1_000, 0.0, 0.01), "HEADING rejected: time 1000 not after 1990000"),
    ],
)
def test_bad_headings_are_refused_and_counted(sample: HeadingSample, reason: str) -> None:
    est = still(2.0)
    before = est.state_vector()
    note = est.on_heading(sample)
    assert note is not None and note.startswith(reason), note
    assert est.counters["heading_bad"] == 1
    assert est.state_vector() == before


def test_an_unknown_accuracy_uses_the_configured_default() -> None:
    est = still(2.0, heading=False)
    assert est.on_heading(HeadingSample(2_010_000, 0.0, math.inf)) is None
    assert est.counters["heading_ok"] == 1


def test_vehicle_routes_headings_and_says_a_refusal_once() -> None:
    config = load_config()
    vehicle = Vehicle(Params(overrides=dict(config.params)), config.estimator)
    vehicle.on_imu(ImuSample(1_000_000, (0.0, 0.0, -G), (0.0, 0.0, 0.0)))
    vehicle.on_heading(HeadingSample(1_000_000, math.nan, 0.01))
    vehicle.on_heading(HeadingSample(1_010_000, math.nan, 0.01))
    assert vehicle.rejected["heading"] == 2
    said = [m.text for m in vehicle.drain_messages()]
    assert len([t for t in said if t.startswith("HEADING rejected")]) == 1, said
    vehicle.on_heading(HeadingSample(1_020_000, 0.5, 0.01))
    assert vehicle.estimator.counters["heading_ok"] == 1


def test_innovations_settle_before_arming_and_the_refusal_says_how_long() -> None:
    est = still(1.0)
    assert est.innovations_ok_s(1_000_000) == pytest.approx(1.0, abs=0.02)
    p = Params()
    sensors = SensorWatch(imu_usec=1_000_000, gps_usec=1_000_000, mag_usec=1_000_000)
    sensors.gps_fix_type = 3
    nav = NavState(1_000_000, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5, 0.01, True, True)
    reason = arming_refusal(p, nav, sensors, HOLD, 1_000_000, est.innovations_ok_s(1_000_000))
    assert reason == (
        "PreArm: estimator settling, innovations within their gates for 1.0 of 2 s"
    )
    later = still(3.5)
    settled = later.innovations_ok_s(3_500_000)
    assert settled > p["ARMING_INNOV_S"]
    assert arming_refusal(p, nav, sensors, HOLD, 1_000_000, settled) is None
    # A rejection starts the count again.
    later.on_heading(HeadingSample(3_505_000, math.radians(60.0), math.radians(1.0)))
    assert later.innovations_ok_s(3_505_000) == 0.0


def test_power_up_drifting_in_a_beam_current_keeps_the_heading_and_the_gps() -> None:
    """The simulated boat is released at rest into a 0.7 m/s current across its bow: its
    accelerometer feels the current take hold. Read as tilt, that push once put the heading
    15 degrees off and had correct GPS velocity rejected until the filter reset."""
    config = load_config()
    vehicle = Vehicle(Params(overrides=dict(config.params)), config.estimator)
    world = World(
        load_boat_config(),
        Home(37.9838, 23.7275, 0.0),
        seed=41,
        environment=EnvironmentConfig(current_speed_mps=0.7, current_towards_deg=90.0),
    )
    command = ActuatorCommand(0, 0.0, 0.0, 0.0)
    worst = 0.0
    armable_at = None
    for _ in range(round(10.0 / 0.03)):
        frame = world.advance(command, 30_000)
        mags = {m.time_usec: m for m in frame.mag}
        for imu in frame.imu:
            vehicle.on_imu(imu)
            if imu.time_usec in mags:
                vehicle.on_mag(mags[imu.time_usec])
        for gps in frame.gps:
            vehicle.on_gps(gps)
        command = vehicle.tick(frame.time_usec)
        nav = vehicle.nav()
        if nav is not None and vehicle.snapshot().prearm_ok:
            armable_at = armable_at or frame.time_usec
            error = math.remainder(nav.yaw_rad - world.state.yaw_rad, math.tau)
            worst = max(worst, abs(math.degrees(error)))
    counters = vehicle.estimator.counters
    assert counters["gps_pos_gated"] + counters["gps_vel_gated"] == 0
    assert counters["gps_pos_resets"] + counters["gps_vel_resets"] == 0
    # ARMING_INNOV_S after the first fix (at 0.2 s)
    assert armable_at is not None and armable_at >= 2_000_000
    assert worst < 2.0
