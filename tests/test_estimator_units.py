"""The estimator's parts and its handling of bad input, with hand-made samples."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from filterpy import kalman as filterpy_kalman
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.estimation import (
    Estimator,
    EstimatorConfig,
    covariance,
    mag_heading,
    nis_2d,
    tilt_from_accel,
    wrap_angle,
)
from autopilot.estimation import health as health_flags
from autopilot.estimation.ekf import COVARIANCE_BATCH_MAX, DIM_X, NavFilter
from drivers.geo import LocalFrame
from drivers.samples import GpsFix, ImuSample, MagSample
from drivers.tomlconfig import ConfigError, from_dict

G = 9.80665
ORIGIN = LocalFrame(37.9838, 23.7275)
LEVEL = (0.0, 0.0, -G)
STILL = (0.0, 0.0, 0.0)
NORTH_FIELD = (0.25, 0.0, 0.40)  # body field of a level boat heading north, no declination


def imu(t: int, accel: tuple[float, float, float] = LEVEL) -> ImuSample:
    return ImuSample(t, accel, STILL)


def fix(t: int, north: float = 0.0, east: float = 0.0, **kw: float) -> GpsFix:
    lat, lon, _ = ORIGIN.to_geodetic(north, east)
    values = {"lat_deg": lat, "lon_deg": lon, "eph_m": 1.5} | kw
    return GpsFix(t, values["lat_deg"], values["lon_deg"], 0.0, 0.0, 0.0, 0.0,
                  values["eph_m"], 3.0, 3, 10)  # fmt: skip


def settled(seconds: float = 2.0) -> Estimator:
    """An estimator fed a boat at rest at the origin, heading north."""
    est = Estimator(EstimatorConfig(), ORIGIN)
    for i in range(round(seconds * 100) + 1):
        t = i * 10_000
        assert est.on_imu(imu(t)) is None
        if i % 2 == 0:
            assert est.on_mag(MagSample(t, NORTH_FIELD)) is None
        if i % 20 == 0:
            assert est.on_gps(fix(t)) is None
    return est


@given(st.floats(-100.0, 100.0))
def test_wrap_angle_lands_in_half_open_interval_and_keeps_the_angle(a: float) -> None:
    w = wrap_angle(a)
    assert -math.pi < w <= math.pi
    assert math.cos(w) == pytest.approx(math.cos(a), abs=1e-9)
    assert math.sin(w) == pytest.approx(math.sin(a), abs=1e-9)


def test_wrap_angle_edges() -> None:
    assert wrap_angle(math.pi) == math.pi
    assert wrap_angle(-math.pi) == math.pi
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)


def _r_nb(roll: float, pitch: float, yaw: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch),
                              math.cos(yaw), math.sin(yaw))  # fmt: skip
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


@settings(max_examples=200, deadline=None)
@given(
    st.floats(-0.5, 0.5),
    st.floats(-0.5, 0.5),
    st.floats(-math.pi, math.pi),
    st.floats(-20.0, 20.0),
)
def test_tilt_compensated_heading_recovers_true_heading(
    roll: float, pitch: float, yaw: float, declination_deg: float
) -> None:
    dec = math.radians(declination_deg)
    m_ned = np.array([0.22 * math.cos(dec), 0.22 * math.sin(dec), 0.45])
    offset = (0.05, -0.02, 0.03)
    rot = _r_nb(roll, pitch, yaw)
    body = tuple((rot.T @ m_ned + np.array(offset)).tolist())
    assert tilt_from_accel(*(rot.T @ np.array([0.0, 0.0, -G])).tolist()) == pytest.approx(
        (roll, pitch), abs=1e-9
    )
    heading, horizontal = mag_heading(body, roll, pitch, offset, dec)
    assert wrap_angle(heading - yaw) == pytest.approx(0.0, abs=1e-9)
    assert horizontal == pytest.approx(0.22, abs=1e-9)


def test_nis_2d_matches_the_matrix_form() -> None:
    s = np.array([[4.0, 1.0], [1.0, 3.0]])
    y = np.array([1.5, -2.0])
    assert nis_2d(y[0], y[1], s[0, 0], s[0, 1], s[1, 1]) == pytest.approx(y @ np.linalg.solve(s, y))


def test_config_from_toml_table_validates_and_names_the_key() -> None:
    cfg = from_dict(EstimatorConfig, {"gps_gate_chi2": 20, "mag_offset_gauss": [0.1, 0.0, -0.1]})
    assert cfg.gps_gate_chi2 == 20.0 and cfg.mag_offset_gauss == (0.1, 0.0, -0.1)
    with pytest.raises(ConfigError, match="gps_gate_chi2: must be > 0"):
        from_dict(EstimatorConfig, {"gps_gate_chi2": 0.0})
    with pytest.raises(ConfigError, match="gps_gate_chi: unknown key"):
        from_dict(EstimatorConfig, {"gps_gate_chi": 3.0})
    with pytest.raises(ConfigError, match="mag_offset_gauss: must have 3 values"):
        from_dict(EstimatorConfig, {"mag_offset_gauss": [0.1, 0.2]})


def test_first_fix_sets_origin_and_position_round_trips_to_geodetic() -> None:
    est = Estimator(EstimatorConfig())
    assert est.origin is None and est.position_geodetic() is None
    assert est.on_imu(imu(1_000_000)) is None
    assert est.on_gps(GpsFix(1_000_000, 10.5, -20.25, 3.0, 0.5, -0.25, 0.0, 1.5, 3.0, 3, 9)) is None
    assert est.origin is not None and est.origin.lat0_deg == 10.5
    nav = est.nav_state()
    assert (nav.north_m, nav.east_m, nav.vel_north_mps, nav.vel_east_mps) == (0.0, 0.0, 0.5, -0.25)
    assert est.position_geodetic() == pytest.approx((10.5, -20.25), abs=1e-9)


@pytest.mark.parametrize(
    "sample, counter, reason",
    [
        (ImuSample(2_010_000, (math.nan, 0.0, -G), STILL), "imu_bad", "IMU rejected: non-finite"),
        (ImuSample(2_010_000, LEVEL, (0.0, math.inf, 0.0)), "imu_bad", "IMU rejected: non-finite"),
        (ImuSample(2_010_000, (500.0, 0.0, -G), STILL), "imu_bad", "IMU rejected: accel"),
        (ImuSample(2_000_000, LEVEL, STILL), "imu_bad", "IMU rejected: time 2000000 not after"),
        (fix(2_010_000, lat_deg=math.nan), "gps_bad", "GPS rejected: non-finite lat_deg"),
        (fix(2_010_000, eph_m=math.inf), "gps_bad", "GPS rejected: non-finite eph_m"),
        (fix(2_010_000, eph_m=80.0), "gps_bad", "GPS rejected: eph 80.0 m > 30 m"),
        (fix(3_000_000), "gps_bad", "GPS rejected: 1.000 s ahead of the IMU"),
        (MagSample(2_600_000, NORTH_FIELD), "mag_bad", "MAG rejected: 0.600 s ahead of the IMU"),
        (fix(1_800_000), "gps_bad", "GPS rejected: time 1800000 not after 2000000"),
        (MagSample(2_010_000, (0.2, math.nan, 0.4)), "mag_bad", "MAG rejected: non-finite"),
        (MagSample(2_010_000, (0.01, 0.01, 0.45)), "mag_bad", "MAG rejected: horizontal field"),
        (MagSample(2_010_000, (3.0, 0.0, 0.4)), "mag_bad", "MAG rejected: field 3.03 gauss"),
        (MagSample(2_000_000, NORTH_FIELD), "mag_bad", "MAG rejected: time 2000000 not after"),
    ],
)
def test_bad_samples_are_refused_counted_and_never_reach_the_filter(
    sample: ImuSample | GpsFix | MagSample, counter: str, reason: str
) -> None:
    est = settled()
    before, nav_before = est.state_vector(), est.nav_state()
    counts = dict(est.counters)
    if isinstance(sample, ImuSample):
        note = est.on_imu(sample)
    elif isinstance(sample, GpsFix):
        note = est.on_gps(sample)
    else:
        note = est.on_mag(sample)
    assert note is not None and note.startswith(reason), note
    assert est.counters[counter] == counts[counter] + 1
    assert {k: v for k, v in est.counters.items() if k != counter} == {
        k: v for k, v in counts.items() if k != counter
    }
    assert est.state_vector() == before and est.nav_state() == nav_before
    assert est.health(2_000_000).last_reason == note


def test_stale_gps_fix_behind_the_imu_is_refused() -> None:
    est = settled()
    for i in range(1, 101):
        est.on_imu(imu(2_000_000 + i * 10_000))
    assert est.on_gps(fix(2_200_000)) == "GPS rejected: 0.800 s behind the IMU"
    assert est.counters["gps_bad"] == 1
    assert est.on_gps(fix(2_800_000)) is None


def test_imu_gap_resets_the_prediction_reference_and_grows_covariance() -> None:
    est = settled()
    std_before = est.nav_state().position_std_m
    note = est.on_imu(imu(2_500_000))
    assert note == "IMU gap 0.500 s > 0.1 s: prediction reference reset"
    assert est.counters["imu_gaps"] == 1 and est.time_usec == 2_500_000
    assert est.nav_state().position_std_m > std_before
    assert est.on_imu(imu(2_510_000)) is None


def test_health_flags_and_ratios_for_ekf_status_report() -> None:
    fresh = Estimator(EstimatorConfig(), ORIGIN).health(0)
    assert fresh.flags == mavlink.EKF_UNINITIALIZED
    assert not (fresh.position_healthy or fresh.heading_healthy or fresh.imu_healthy)
    assert math.isinf(fresh.gps_age_s)
    est = settled()
    h = est.health(2_000_000)
    assert h.imu_healthy and h.gps_healthy and h.mag_healthy
    assert h.position_healthy and h.heading_healthy and h.velocity_healthy
    for name in ("ATTITUDE", "VELOCITY_HORIZ", "POS_HORIZ_REL", "POS_HORIZ_ABS",
                 "PRED_POS_HORIZ_REL", "PRED_POS_HORIZ_ABS"):  # fmt: skip
        assert getattr(health_flags, f"EKF_{name}") == getattr(mavlink, f"EKF_{name}")
        assert h.flags & getattr(mavlink, f"EKF_{name}")
    assert not h.flags & (mavlink.EKF_UNINITIALIZED | mavlink.EKF_GPS_GLITCHING)
    assert health_flags.EKF_GPS_GLITCHING == mavlink.EKF_GPS_GLITCHING
    assert 0.0 <= h.pos_horiz_variance < 1.0 and 0.0 <= h.compass_variance < 1.0
    note = est.on_gps(fix(2_010_000, north=60.0))
    assert note is not None and note.startswith("GPS rejected: innovation")
    glitch = est.health(2_010_000)
    assert glitch.flags & mavlink.EKF_GPS_GLITCHING and glitch.pos_horiz_variance > 1.0
    late = est.health(9_000_000)
    assert not (late.imu_healthy or late.gps_healthy or late.mag_healthy)
    assert not (late.position_healthy or late.heading_healthy)
    assert late.gps_age_s == pytest.approx(6.99)  # the gated fix was still a usable fix


def test_magnetic_disturbance_is_gated_then_reset_after_a_long_run() -> None:
    est = settled()
    east_field = (0.0, -0.25, 0.40)  # heading 90 deg
    cfg = est.config
    notes = []
    t = 2_000_000
    for i in range(1, 2 * cfg.mag_reset_after + 1):
        t = 2_000_000 + i * 10_000
        est.on_imu(imu(t))
        if i % 2 == 0:
            notes.append(est.on_mag(MagSample(t, east_field)))
    assert all(n is not None and n.startswith("MAG rejected: innovation") for n in notes[:-1])
    assert notes[-1] == "MAG heading reset to the magnetometer after 50 rejections (jump 90.0 deg)"
    assert est.counters["mag_gated"] == cfg.mag_reset_after and est.counters["mag_resets"] == 1
    assert est.nav_state().yaw_rad == pytest.approx(math.pi / 2, abs=1e-6)
    assert est.on_mag(MagSample(t + 20_000, east_field)) is None


def test_gps_delay_is_compensated_along_the_velocity() -> None:
    est = Estimator(EstimatorConfig(gps_delay_s=0.1), ORIGIN)
    speed = 2.0
    east_field = (0.0, -0.25, 0.40)  # heading east, the way the boat moves
    for i in range(1001):
        t = i * 10_000
        assert est.on_imu(imu(t)) is None
        if i % 2 == 0:
            assert est.on_mag(MagSample(t, east_field)) is None
        if i % 20 == 0:
            measured_at = t * 1e-6 - 0.1
            lat, lon, _ = ORIGIN.to_geodetic(0.0, speed * measured_at)
            gps = GpsFix(t, lat, lon, 0.0, 0.0, speed, 0.0, 1.5, 3.0, 3, 10)
            assert est.on_gps(gps) is None
    nav = est.nav_state()
    assert nav.east_m == pytest.approx(speed * 10.0, abs=0.02)  # the fix itself lags by 0.2 m
    assert nav.vel_east_mps == pytest.approx(speed, abs=0.01)


# --- the filter's hand-written algebra ------------------------------------------------------


def _filter() -> NavFilter:
    cfg = EstimatorConfig()
    return NavFilter(
        accel_noise=cfg.accel_noise_mps2_rthz,
        gyro_noise=cfg.gyro_noise_radps_rthz,
        gyro_bias_rw=cfg.gyro_bias_rw_radps_rthz,
        accel_bias_rw=cfg.accel_bias_rw_mps2_rthz,
        init_gyro_bias_std=cfg.init_gyro_bias_std_radps,
        init_accel_bias_std=cfg.init_accel_bias_std_mps2,
    )


def _correlated(flt: NavFilter, seed: int) -> None:
    """Give the filter a full, well-conditioned covariance and a state off zero."""
    rng = np.random.default_rng(seed)
    a = rng.normal(0.0, 1.0, (DIM_X, DIM_X))
    flt.P[...] = a @ a.T + DIM_X * np.eye(DIM_X)
    flt.x[:] = rng.normal(0.0, 1.0, DIM_X).tolist()


@given(st.integers(0, 2**32 - 1))
@settings(max_examples=30, deadline=None)
def test_sequential_scalar_position_fusion_equals_the_joint_kalman_update(seed: int) -> None:
    flt = _filter()
    _correlated(flt, seed)
    x0, p0 = np.array(flt.x), flt.P.copy()
    z, var = np.array([3.0, -2.0]), 2.25
    h = np.zeros((2, DIM_X))
    h[0, 0] = h[1, 1] = 1.0
    s = h @ p0 @ h.T + var * np.eye(2)
    k = p0 @ h.T @ np.linalg.inv(s)
    flt.fuse_position(float(z[0]), float(z[1]), var)
    assert np.allclose(flt.x, x0 + k @ (z - h @ x0), rtol=1e-9, atol=1e-9)
    assert np.allclose(flt.P, (np.eye(DIM_X) - k @ h) @ p0, rtol=1e-9, atol=1e-9)
    assert np.array_equal(flt.P, flt.P.T)


@given(st.integers(0, 2**32 - 1))
@settings(max_examples=30, deadline=None)
def test_position_and_velocity_in_one_update_equal_one_after_the_other(seed: int) -> None:
    joint, sequential = _filter(), _filter()
    _correlated(joint, seed)
    _correlated(sequential, seed)
    joint.fuse_position_velocity((3.0, -2.0), 2.25, (0.4, 1.1), 0.09)
    sequential.fuse_position(3.0, -2.0, 2.25)
    sequential.fuse_velocity(0.4, 1.1, 0.09)
    assert np.allclose(joint.x, sequential.x, rtol=1e-9, atol=1e-9)
    assert np.allclose(joint.P, sequential.P, rtol=1e-9, atol=1e-9)
    assert np.array_equal(joint.P, joint.P.T)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("state", [0, 4, 5])
def test_hand_written_scalar_update_equals_filterpys(seed: int, state: int) -> None:
    """The hot-path update (heading at 50 Hz) is checked against the library's own."""
    flt = _filter()
    _correlated(flt, seed)
    x0, p0 = np.array(flt.x).reshape(DIM_X, 1), flt.P.copy()
    h = np.zeros((1, DIM_X))
    h[0, state] = 1.0
    y, r = 0.3, 0.04
    x_ref, p_ref = filterpy_kalman.update(x0, p0, np.array([x0[state, 0] + y]), r, h)
    flt._fuse_scalar(state, y, r)
    assert np.allclose(np.array(flt.x), x_ref[:, 0], rtol=1e-10, atol=1e-12)
    assert np.allclose(flt.P, p_ref, rtol=1e-9, atol=1e-12)
    assert np.array_equal(flt.P, flt.P.T)  # v v^T keeps it exactly symmetric


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_gps_fix_fused_equals_filterpys_joint_update(seed: int) -> None:
    """Position and velocity as four scalar updates against the library's one joint
    (Joseph-form) update of the four with R diagonal."""
    flt = _filter()
    _correlated(flt, seed)
    x0, p0 = np.array(flt.x).reshape(DIM_X, 1), flt.P.copy()
    h = np.zeros((4, DIM_X))
    h[0, 0] = h[1, 1] = h[2, 2] = h[3, 3] = 1.0
    z, r = np.array([3.0, -2.0, 0.4, 1.1]), np.diag([2.25, 2.25, 0.09, 0.09])
    x_ref, p_ref = filterpy_kalman.update(x0, p0, z, r, h)
    flt.fuse_position_velocity((3.0, -2.0), 2.25, (0.4, 1.1), 0.09)
    assert np.allclose(np.array(flt.x), x_ref[:, 0], rtol=1e-9, atol=1e-12)
    assert np.allclose(flt.P, p_ref, rtol=1e-9, atol=1e-12)


def _interpreted(function: Any) -> Any:
    """The Python a numba function was compiled from (itself without numba)."""
    return getattr(function, "py_func", function)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_compiled_covariance_algebra_gives_the_interpreted_bits(seed: int) -> None:
    """numba compiles covariance.py without fastmath: the same bits as the Python it is
    compiled from (the fallback without numba), and F P F^T + Q to rounding."""
    rng = np.random.default_rng(seed)
    a = rng.normal(0.0, 1.0, (DIM_X, DIM_X))
    p0, q = a @ a.T + DIM_X * np.eye(DIM_X), np.diag(rng.uniform(0.0, 1e-3, DIM_X))
    dt, dvn, dve, c, s = rng.normal(0.0, 0.1, 5).tolist()
    compiled, interpreted = p0.copy(), p0.copy()
    covariance.propagate(compiled, np.empty_like(p0), q, dt, dvn, dve, c, s)
    _interpreted(covariance.propagate)(interpreted, np.empty_like(p0), q, dt, dvn, dve, c, s)
    assert np.array_equal(compiled, interpreted)
    f = np.eye(DIM_X)
    f[0, 2] = f[1, 3] = dt
    f[4, 5] = -dt
    f[2, 4], f[3, 4], f[2, 6], f[2, 7], f[3, 6], f[3, 7] = -dve, dvn, -c, s, -s, -c
    assert np.allclose(compiled, f @ p0 @ f.T + q, rtol=1e-12, atol=1e-12)
    v_compiled, v_interpreted = np.empty(DIM_X), np.empty(DIM_X)
    root = covariance.fuse_scalar(compiled, 4, 0.04, v_compiled)
    assert root == _interpreted(covariance.fuse_scalar)(interpreted, 4, 0.04, v_interpreted)
    assert np.array_equal(compiled, interpreted) and np.array_equal(v_compiled, v_interpreted)


def test_yaw_fusion_wraps_the_innovation_and_the_state() -> None:
    flt = _filter()
    flt.reset({4: math.pi - 0.01}, 0.01)
    y, s = flt.yaw_innovation(-math.pi + 0.01, 0.01)  # 0.02 rad ahead, across +-pi
    assert y == pytest.approx(0.02) and s == pytest.approx(0.02)
    flt.fuse_yaw(y, 0.01)
    assert flt.x[4] == pytest.approx(math.pi) or flt.x[4] == pytest.approx(-math.pi)
    assert -math.pi < flt.x[4] <= math.pi
    assert flt.P[4, 4] == pytest.approx(0.005)


def test_batched_covariance_prediction_matches_the_per_step_one() -> None:
    steps = [(0.3, 0.15, 0.1), (0.25, 0.16, 0.12), (0.2, 0.14, 0.11)]
    settled_filter = settled()._filter
    batched, per_step = _filter(), _filter()
    for flt in (batched, per_step):
        flt.P[...] = settled_filter.P
        flt.x[:] = settled_filter.x
    p0 = batched.P.copy()
    for i, step in enumerate(steps):
        batched.predict(*step, 0.01)
        if i < COVARIANCE_BATCH_MAX - 1:
            assert np.array_equal(batched.P, p0)  # still batched: nothing has used P
        per_step.predict(*step, 0.01)
        per_step.yaw_innovation(0.0, 1.0)  # a measurement: brings P up to date, one step
    assert batched.x == per_step.x  # the state itself moves every sample either way
    change = np.abs(per_step.P - p0).max()
    assert change > 0.0
    # Only products of two steps' increments differ (~dt^2 * acceleration).
    assert np.abs(batched.P - per_step.P).max() < 0.01 * change


def test_a_measurement_brings_the_covariance_up_to_date_before_it_is_used() -> None:
    flt = _filter()
    _correlated(flt, 3)
    p0 = flt.P.copy()
    flt.predict(0.3, 0.1, 0.05, 0.01)
    assert np.array_equal(flt.P, p0)
    _, s = flt.yaw_innovation(0.0, 0.01)
    assert s == pytest.approx(flt.P[4, 4] + 0.01) and flt.P[4, 4] > p0[4, 4]


def test_outputs_are_cached_until_the_next_sample() -> None:
    est = settled()
    nav, health = est.nav_state(), est.health(2_000_000)
    assert est.nav_state() is nav and est.health(2_000_000) is health
    assert est.health(2_005_000) is not health and est.health(2_005_000).imu_age_s > 0.0
    est.on_imu(ImuSample(1_000, LEVEL, STILL))  # refused (not after the last), still a sample
    assert est.health(2_000_000).last_reason is not None
    assert est.on_imu(imu(2_010_000)) is None
    moved = est.nav_state()
    assert moved is not nav and moved.time_usec == 2_010_000
