"""The estimator against a synthetic boat with noisy, biased sensors (seeded).

The truth is built from a speed and a yaw-rate profile (plus roll/pitch from
waves and a water current), and the sensors from the truth exactly as the
hardware measures it: the accelerometer's specific force and the gyro's body
rates in FRD, the magnetometer's body field with a hard-iron offset, GPS with
white noise on top of a slowly wandering (Gauss-Markov) bias.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest

from autopilot.estimation import Estimator, EstimatorConfig, wrap_angle
from autopilot.types import NavState
from drivers.geo import LocalFrame
from drivers.samples import GpsFix, ImuSample, MagSample

G = 9.80665
DT = 0.01
T0_USEC = 1_000_000
ORIGIN = LocalFrame(37.9838, 23.7275)
DECLINATION_DEG = 5.0
MAG_OFFSET = (0.04, -0.03, 0.02)
GYRO_BIAS = (0.004, -0.006, 0.01)
ACCEL_BIAS = (0.05, -0.04, 0.03)

Profile = Callable[[np.ndarray], np.ndarray]
Sample = ImuSample | MagSample | GpsFix


@dataclass
class Run:
    events: list[Sample]
    t: np.ndarray  # seconds, at each IMU sample
    north: np.ndarray
    east: np.ndarray
    yaw: np.ndarray
    gps_error_m: list[tuple[float, float]] = field(default_factory=list)  # (t, error)


def _rotation(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """R_nb (body FRD to NED), one 3x3 per sample: Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr, cp, sp, cy, sy = (np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch),
                              np.cos(yaw), np.sin(yaw))  # fmt: skip
    r = np.empty((len(yaw), 3, 3))
    r[:, 0, 0] = cy * cp
    r[:, 0, 1] = cy * sp * sr - sy * cr
    r[:, 0, 2] = cy * sp * cr + sy * sr
    r[:, 1, 0] = sy * cp
    r[:, 1, 1] = sy * sp * sr + cy * cr
    r[:, 1, 2] = sy * sp * cr - cy * sr
    r[:, 2, 0] = -sp
    r[:, 2, 1] = cp * sr
    r[:, 2, 2] = cp * cr
    return r


def _cumtrapz(y: np.ndarray, start: float) -> np.ndarray:
    out = np.empty_like(y)
    out[0] = start
    out[1:] = start + np.cumsum(0.5 * (y[1:] + y[:-1]) * DT)
    return out


def simulate(
    seed: int,
    duration_s: float,
    speed: Profile,
    yaw_rate: Profile,
    yaw0_rad: float,
    *,
    waves_deg: float = 0.0,
    current: tuple[float, float] = (0.15, -0.1),
    gps_outage: tuple[float, float] | None = None,
    gps_offset: Callable[[float], tuple[float, float]] | None = None,
) -> Run:
    rng = np.random.default_rng(seed)
    n = round(duration_s / DT) + 1
    t = np.arange(n) * DT
    r = yaw_rate(t)
    yaw = _cumtrapz(r, yaw0_rad)
    u = speed(t)
    vn = u * np.cos(yaw) + current[0]
    ve = u * np.sin(yaw) + current[1]
    an, ae = np.gradient(vn, DT), np.gradient(ve, DT)
    north, east = _cumtrapz(vn, 0.0), _cumtrapz(ve, 0.0)
    amp = math.radians(waves_deg)
    roll = amp * np.sin(2 * np.pi * 0.25 * t)
    pitch = 0.5 * amp * np.sin(2 * np.pi * 0.4 * t + 1.0)
    roll_dot = amp * 2 * np.pi * 0.25 * np.cos(2 * np.pi * 0.25 * t)
    pitch_dot = 0.5 * amp * 2 * np.pi * 0.4 * np.cos(2 * np.pi * 0.4 * t + 1.0)
    rot = _rotation(roll, pitch, yaw)
    f_ned = np.stack([an, ae, np.full(n, -G)], axis=1)
    f_body = np.einsum("kji,kj->ki", rot, f_ned)
    gyro = np.stack(
        [
            roll_dot - r * np.sin(pitch),
            pitch_dot * np.cos(roll) + r * np.sin(roll) * np.cos(pitch),
            -pitch_dot * np.sin(roll) + r * np.cos(roll) * np.cos(pitch),
        ],
        axis=1,
    )
    accel_meas = f_body + np.array(ACCEL_BIAS) + rng.normal(0.0, 0.03, (n, 3))
    gyro_meas = gyro + np.array(GYRO_BIAS) + rng.normal(0.0, 0.003, (n, 3))
    dec = math.radians(DECLINATION_DEG)
    m_ned = np.array([0.25 * math.cos(dec), 0.25 * math.sin(dec), 0.40])
    mag_meas = (
        np.einsum("kji,j->ki", rot, m_ned) + np.array(MAG_OFFSET) + rng.normal(0.0, 0.01, (n, 3))
    )
    run = Run([], t, north, east, yaw)
    bias = rng.normal(0.0, 0.8, 2)
    gm_tau, gm_sigma = 30.0, 0.8
    for i in range(n):
        time_usec = T0_USEC + i * 10_000
        run.events.append(ImuSample(time_usec, tuple(accel_meas[i].tolist()),
                                    tuple(gyro_meas[i].tolist())))  # fmt: skip
        if i % 2 == 0:
            run.events.append(MagSample(time_usec, tuple(mag_meas[i].tolist())))
        if i % 20 == 0:
            alpha = math.exp(-0.2 / gm_tau)
            bias = alpha * bias + rng.normal(0.0, gm_sigma * math.sqrt(1 - alpha**2), 2)
            err = bias + rng.normal(0.0, 1.0, 2)
            if gps_outage is not None and gps_outage[0] <= t[i] < gps_outage[1]:
                continue
            off = gps_offset(t[i]) if gps_offset is not None else (0.0, 0.0)
            lat, lon, _ = ORIGIN.to_geodetic(north[i] + err[0] + off[0], east[i] + err[1] + off[1])
            vel = rng.normal(0.0, 0.1, 2)
            run.events.append(
                GpsFix(
                    time_usec, lat, lon, 10.0, vn[i] + vel[0], ve[i] + vel[1], 0.0, 1.5, 3.0, 3, 12
                )
            )
            run.gps_error_m.append((t[i], math.hypot(err[0], err[1])))
    return run


def config(**overrides: Any) -> EstimatorConfig:
    base = EstimatorConfig(
        mag_declination_deg=DECLINATION_DEG, mag_offset_gauss=MAG_OFFSET, gps_delay_s=0.0
    )
    return dataclasses.replace(base, **overrides)


@dataclass
class Result:
    states: list[NavState]
    est: Estimator
    notes: list[str]


def run_estimator(run: Run, cfg: EstimatorConfig | None = None) -> Result:
    est = Estimator(cfg or config(), ORIGIN)
    states: list[NavState] = []
    notes: list[str] = []
    for s in run.events:
        if isinstance(s, ImuSample):
            note = est.on_imu(s)
            states.append(est.nav_state())
        elif isinstance(s, MagSample):
            note = est.on_mag(s)
        else:
            note = est.on_gps(s)
        if note is not None:
            notes.append(note)
    return Result(states, est, notes)


def errors(run: Run, res: Result, t_from: float, t_to: float = math.inf) -> tuple[np.ndarray, ...]:
    sel = (run.t >= t_from) & (run.t < t_to)
    north = np.array([s.north_m for s in res.states])
    east = np.array([s.east_m for s in res.states])
    yaw = np.array([s.yaw_rad for s in res.states])
    pos_err = np.hypot(north - run.north, east - run.east)[sel]
    yaw_err = np.array([wrap_angle(a) for a in (yaw - run.yaw)[sel]])
    return pos_err, yaw_err


def rms(values: np.ndarray | list[float]) -> float:
    return float(np.sqrt(np.mean(np.square(values))))


def gps_rms(run: Run, t_from: float) -> float:
    return rms([e for t, e in run.gps_error_m if t >= t_from])


def constant(value: float) -> Profile:
    return lambda t: np.full_like(t, value)


def ramp(top: float, rise_s: float) -> Profile:
    return lambda t: top * np.clip(t / rise_s, 0.0, 1.0)


def test_straight_run_beats_gps_and_holds_heading() -> None:
    run = simulate(1, 90.0, ramp(1.5, 10.0), constant(0.0), math.radians(30.0))
    res = run_estimator(run)
    pos_err, yaw_err = errors(run, res, 20.0)
    assert rms(pos_err) < gps_rms(run, 20.0)
    assert math.degrees(rms(yaw_err)) < 3.0
    assert res.states[-1].healthy
    assert res.est.counters["imu_bad"] == res.est.counters["gps_bad"] == 0


def test_turning_run_in_waves_beats_gps_and_converges_gyro_bias() -> None:
    def weave(t: np.ndarray) -> np.ndarray:
        return 0.15 * np.sin(2 * np.pi * t / 40.0)

    run = simulate(2, 120.0, ramp(1.5, 10.0), weave, math.radians(-60.0), waves_deg=3.0)
    res = run_estimator(run)
    pos_err, yaw_err = errors(run, res, 20.0)
    assert rms(pos_err) < gps_rms(run, 20.0)
    assert math.degrees(rms(yaw_err)) < 3.0
    # The Euler yaw rate's bias is the body z bias to first order when nearly level.
    assert res.states[-1].gyro_bias_z_radps == pytest.approx(GYRO_BIAS[2], abs=0.002)
    assert abs(res.states[0].gyro_bias_z_radps - GYRO_BIAS[2]) > 0.008


def test_heading_wraps_across_pi_while_circling() -> None:
    run = simulate(3, 90.0, constant(1.5), constant(0.2), math.radians(170.0))
    res = run_estimator(run)
    _, yaw_err = errors(run, res, 10.0)
    assert math.degrees(rms(yaw_err)) < 3.0
    yaws = [s.yaw_rad for s in res.states]
    assert all(-math.pi < y <= math.pi for y in yaws)
    crossings = sum(1 for a, b in itertools.pairwise(yaws) if abs(b - a) > math.pi)
    assert crossings == 3  # from 170 deg, 0.2 rad/s for 90 s passes 180 deg three times
    assert res.est.counters["mag_gated"] < 0.01 * res.est.counters["mag_ok"]


def test_gps_outage_dead_reckons_and_recovers() -> None:
    run = simulate(4, 80.0, ramp(1.5, 10.0), constant(0.0), math.radians(100.0),
                   gps_outage=(40.0, 50.0))  # fmt: skip
    threshold = 1.0
    res = run_estimator(run, config(position_std_max_m=threshold))
    pos_err, _ = errors(run, res, 40.0, 50.0)
    assert pos_err.max() < 5.0
    during = [s for s in res.states if 40.0e6 <= s.time_usec - T0_USEC < 50.0e6]
    stds = [s.position_std_m for s in during]
    assert all(b >= a for a, b in itertools.pairwise(stds))
    assert stds[-1] > 2.0 * stds[0]
    assert during[0].position_healthy and stds[0] < threshold < stds[-1]
    assert all(s.position_healthy == (s.position_std_m <= threshold) for s in during)
    after = [s for s in res.states if s.time_usec - T0_USEC >= 55.0e6]
    assert all(s.position_healthy for s in after)
    pos_err_after, _ = errors(run, res, 55.0)
    assert rms(pos_err_after) < gps_rms(run, 55.0)
    assert res.est.counters["gps_pos_gated"] == 0


def test_dead_reckoning_time_limit_makes_position_unhealthy() -> None:
    run = simulate(5, 60.0, ramp(1.5, 10.0), constant(0.0), 0.0, gps_outage=(30.0, 60.1))
    res = run_estimator(run, config(dead_reckoning_max_s=3.0, position_std_max_m=50.0))
    by_time = {round((s.time_usec - T0_USEC) / 1e4): s for s in res.states}
    assert by_time[3250].position_healthy  # 2.7 s after the last fix at 29.8 s
    assert not by_time[3300].position_healthy  # 3.2 s after
    health = res.est.health(res.est.time_usec)
    assert not health.gps_healthy and not health.position_healthy and health.heading_healthy


def test_outlier_fix_is_rejected_and_counted() -> None:
    def glitch(t: float) -> tuple[float, float]:
        return (50.0, 0.0) if abs(t - 30.0) < 1e-6 else (0.0, 0.0)

    run = simulate(6, 60.0, ramp(1.5, 10.0), constant(0.05), 0.5, gps_offset=glitch)
    res = run_estimator(run)
    assert res.est.counters["gps_pos_gated"] == 1
    assert res.est.counters["gps_pos_resets"] == 0
    [note] = [n for n in res.notes if n.startswith("GPS rejected")]
    innovation, gate = (float(v) for v in note.split("innovation ")[1].split(" > "))
    assert innovation > 100.0 and gate == 11.8
    pos_err, _ = errors(run, res, 29.0, 35.0)
    assert pos_err.max() < 3.0


def test_persistent_gps_jump_resets_position_instead_of_locking_out() -> None:
    def jump(t: float) -> tuple[float, float]:
        return (0.0, 40.0) if t >= 30.0 else (0.0, 0.0)

    run = simulate(7, 60.0, ramp(1.5, 10.0), constant(0.0), 0.0, gps_offset=jump)
    res = run_estimator(run)
    cfg = res.est.config
    assert res.est.counters["gps_pos_gated"] == cfg.gps_reset_after
    assert res.est.counters["gps_pos_resets"] == 1
    assert any(n.startswith("GPS position reset to the fix after 10 rejections") for n in res.notes)
    final = res.states[-1]
    assert final.east_m - run.east[-1] == pytest.approx(40.0, abs=3.0)
    assert final.position_healthy


def test_same_inputs_give_the_same_outputs() -> None:
    run = simulate(8, 20.0, ramp(1.5, 5.0), constant(0.1), 1.0, waves_deg=2.0)
    first, second = run_estimator(run), run_estimator(run)
    assert first.states == second.states
    assert first.est.state_vector() == second.est.state_vector()
    assert first.est.counters == second.est.counters
