"""Tuning from data, without the simulator: identification, refusal, design, the log adapter.

The synthetic plant is the Nomoto model itself, integrated on a 1 ms grid (finer
than, and independent of, the fit's exact 30 ms discretisation), flown through a
relay zig-zag on its noisy measured heading, its yaw rate measured with noise.
Costs about 5 s.
"""

from __future__ import annotations

import dataclasses
import math
import struct
import subprocess
import sys
import warnings
from pathlib import Path

import control
import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from autopilot.control.pid import FORM_POSITIONAL, FORM_VELOCITY, PositionalPID, VelocityPID
from autopilot.replay import LogError
from autopilot.tuning import Series, TuneSettings, identify_heading, identify_speed, propose
from autopilot.tuning.design import Gains, Plant, Targets, closed_loop, design_loop, discrete_plant
from autopilot.tuning.logdata import LogDataError, read_tlog
from drivers.hil import encode_actuators, encode_sensor
from drivers.mavlink import Encoder
from drivers.samples import ActuatorCommand, ImuSample

ROOT = Path(__file__).resolve().parents[1]
TS = 0.03


def nomoto_zigzag(
    plants: dict[float, tuple[float, float, float]],
    seconds_per_speed: float = 90.0,
    noise_radps: float = 0.01,
    seed: int = 3,
) -> Series:
    """A relay zig-zag (nozzle +-0.5, reversed 20 deg off course) at each speed in turn.

    `plants` maps a speed to its (K, T, dead time). The relay reads the measured
    heading, so the noise reaches the input as it would in closed loop.
    """
    rng = np.random.default_rng(seed)
    fine = 0.001
    sub = round(TS / fine)
    t, nozzle, rate, heading, speed = [], [], [], [], []
    k_total = 0
    for v, (gain, tc, tau) in plants.items():
        delay = [0.0] * round(tau / fine)
        r = psi = 0.0
        side = 1.0
        for _ in range(round(seconds_per_speed / TS)):
            measured_psi = psi + 0.002 * rng.standard_normal()
            if side * measured_psi >= math.radians(20.0):
                side = -side
            delta = 0.5 * side
            t.append(k_total * TS)
            nozzle.append(delta)
            rate.append(r + noise_radps * rng.standard_normal())
            heading.append(measured_psi)
            speed.append(v)
            k_total += 1
            for _ in range(sub):
                delay.append(delta)
                u = delay.pop(0)
                r += fine * (gain * u - r) / tc
                psi += fine * r
    return Series.from_arrays(
        t,
        nozzle=nozzle,
        throttle=np.full(len(t), 0.5),
        yaw_rate_radps=rate,
        heading_rad=heading,
        speed_mps=speed,
    )


def test_identification_recovers_k_t_and_dead_time_within_5_percent() -> None:
    truth = {1.0: (0.30, 0.65, 0.13), 2.0: (0.55, 0.40, 0.13)}
    model = identify_heading(nomoto_zigzag(truth))
    assert model.usable, [i.text for i in model.issues]
    assert len(model.usable_bins) == 2
    for b in model.usable_bins:
        assert b.fit is not None
        gain, tc, tau = truth[round(b.speed_mps)]
        assert b.fit.gain.value == pytest.approx(gain, rel=0.05)
        assert b.fit.time_constant.value == pytest.approx(tc, rel=0.05)
        assert b.fit.dead_time.value == pytest.approx(tau, rel=0.05)
        # The 95 % interval covers the truth, and the held-out data are accounted for.
        lo, hi = b.fit.gain.ci95
        assert lo <= gain <= hi
        assert b.fit.vaf_held_out_pct > 95.0
    # The schedule through the two speeds: the jet's authority grows with speed.
    assert model.gain is not None and model.gain.b > 0.0
    at = model.at(1.5)
    assert 0.30 < at.gain < 0.55


def test_no_excitation_is_refused_with_the_reason() -> None:
    n = round(120.0 / TS)
    rng = np.random.default_rng(1)
    still = Series.from_arrays(
        np.arange(n) * TS,
        nozzle=np.full(n, 0.02),  # a trimmed, motionless helm
        throttle=np.full(n, 0.5),  # and a constant throttle
        yaw_rate_radps=0.005 * rng.standard_normal(n),
        speed_mps=1.5 + 0.05 * rng.standard_normal(n),
    )
    heading = identify_heading(still)
    assert not heading.usable
    assert {i.kind for i in heading.issues} == {"no_excitation"}
    assert "nozzle varied by" in heading.issues[0].text
    speed = identify_speed(still)
    assert not speed.usable and speed.issues[0].kind == "no_excitation"
    proposal = propose(still, TuneSettings())
    assert proposal.params == {} and not proposal.complete
    assert any("too little excitation" in reason for reason in proposal.refused)


def test_a_saturated_helm_is_refused_as_saturation() -> None:
    series = nomoto_zigzag({1.5: (0.45, 0.5, 0.1)}, seconds_per_speed=60.0)
    pinned = Series.from_arrays(
        series.t_s,
        nozzle=np.where(series.nozzle > 0, 1.0, series.nozzle),  # hard over, one side
        throttle=series.throttle,
        yaw_rate_radps=series.yaw_rate_radps,
        speed_mps=series.speed_mps,
    )
    pinned_more = Series.from_arrays(
        series.t_s,
        nozzle=np.where(np.arange(len(series)) % 10 < 7, 1.0, pinned.nozzle),
        throttle=series.throttle,
        yaw_rate_radps=series.yaw_rate_radps,
        speed_mps=series.speed_mps,
    )
    model = identify_heading(pinned_more)
    assert not model.usable
    assert "saturation" in {i.kind for b in model.bins for i in b.issues}


def _ramp(t: np.ndarray, targets: Targets) -> np.ndarray:
    return np.minimum(targets.reference_slew * t / targets.reference_step, 1.0)


@pytest.mark.parametrize("form", [FORM_POSITIONAL, FORM_VELOCITY])
def test_the_designed_loops_meet_their_targets_in_python_controls_step_response(
    form: int,
) -> None:
    settings = TuneSettings(form=form)
    heading_plant = Plant(0.42, 0.46, 0.06, True, "design")
    speed_plant = Plant(2.9, 2.5, 0.1, False, "design")
    for plant, targets in (
        (heading_plant, settings.heading_targets()),
        (speed_plant, settings.speed_targets()),
    ):
        design = design_loop([plant], form, TS, targets)
        assert design.met, design.reasons
        to_y, _, loop = closed_loop(form, design.gains, discrete_plant(plant, TS), TS)
        t = np.arange(round(30.0 / TS) + 1) * TS
        if math.isfinite(targets.reference_slew):  # the heading loop ramps its setpoint
            y = control.forced_response(to_y, t, _ramp(t, targets)).outputs
            info = control.step_info(y, t, SettlingTimeThreshold=0.02)
        else:
            info = control.step_info(to_y, t, SettlingTimeThreshold=0.02)
        assert info["Overshoot"] <= targets.overshoot_pct_max
        assert info["SettlingTime"] <= targets.settling_s_max
        assert np.all(np.abs(control.poles(to_y)) < 1.0)
        with warnings.catch_warnings():  # python-control says when it checks on a grid
            warnings.simplefilter("ignore", UserWarning)
            gm, pm, *_ = control.stability_margins(loop)
        assert pm >= targets.phase_margin_deg_min
        assert abs(20 * math.log10(gm)) >= targets.gain_margin_db_min


def test_the_heading_design_holds_a_load_and_states_its_sensitivity_peak() -> None:
    """The load target (design rule 4). On a lively plant (K 1.0 rad/s, T 0.8 s) the
    steps alone are met best by soft gains (a large step is ramp-limited) that a steady
    yaw moment of a tenth of the nozzle pushes 3 deg off; with the load target the gains
    are stiffer and hold it within 2 deg, and each stated figure is what python-control
    says of the loop: the load step's peak error on G / (1 + C G), and Ms = 1 / min |1 + L|
    on the unit circle, at most the target. The light boat's plant at 1.5 m/s (K 1.9,
    T 1.57 s), whose 90 deg step allows no gains that stiff, gets the stiffest admissible
    ones, with the shortfall said. Cost: about 5 s (the steps of three designs)."""
    settings = TuneSettings()
    targets = settings.heading_targets()
    lively = Plant(1.0, 0.8, 0.0, True, "design")
    steps = settings.heading_steps(lively)  # the 90 and 20 deg steps through the loop
    soft = design_loop([lively], FORM_POSITIONAL, TS, dataclasses.replace(
        targets, load_error_max=math.inf), steps)  # fmt: skip
    held = design_loop([lively], FORM_POSITIONAL, TS, targets, steps)
    assert held.met, held.reasons
    assert held.design.load_error_peak <= targets.load_error_max < soft.design.load_error_peak
    assert held.gains.kp > soft.gains.kp
    plant_z = discrete_plant(lively, TS)
    _, _, loop = closed_loop(FORM_POSITIONAL, held.gains, plant_z, TS)
    t = np.arange(round(30.0 / TS) + 1) * TS
    load = control.forced_response(control.feedback(plant_z, _controller(held.gains)), t,
                                   np.full(t.size, targets.load_step)).outputs  # fmt: skip
    assert float(np.max(np.abs(load))) == pytest.approx(held.design.load_error_peak, rel=1e-6)
    w = np.linspace(1e-3, math.pi / TS, 20000)
    ms = float(np.max(np.abs(control.feedback(1, loop).frequency_response(w).complex)))
    assert ms == pytest.approx(held.design.sensitivity_peak, rel=0.02)
    assert ms <= targets.sensitivity_peak_max
    light = Plant(1.9, 1.57, 0.0, True, "design")
    stiffest = design_loop([light], FORM_POSITIONAL, TS, targets, settings.heading_steps(light))
    assert stiffest.admissible and not stiffest.met
    assert any("load step" in r and "no stiffer loop" in r for r in stiffest.reasons)
    assert stiffest.design.load_error_peak > targets.load_error_max


def _controller(gains: Gains) -> control.TransferFunction:
    """C(z) of eq. (29), the positional PID, as a transfer function."""
    kd_ts = gains.kd / TS
    num = [gains.kp + kd_ts, gains.ki * TS - gains.kp - 2.0 * kd_ts, kd_ts]
    return control.tf(num, [1.0, -1.0, 0.0], TS)


@pytest.mark.parametrize("form", [FORM_POSITIONAL, FORM_VELOCITY])
def test_the_predicted_loop_is_the_autopilots_pid_on_the_held_plant(form: int) -> None:
    """As the paper's testbed checks Fig. 16 against eq. (66): the design's closed loop
    equals the autopilot's own PID class run sample by sample on the discrete plant."""
    plant = Plant(0.42, 0.46, 0.13, True)  # a dead time between samples: the extra state
    gains = Gains(3.0, 0.2, 0.3)
    plant_z = discrete_plant(plant, TS)
    to_y, to_m, _ = closed_loop(form, gains, plant_z, TS)
    t = np.arange(400) * TS
    predicted = control.step_response(to_y, t).outputs
    pid = (PositionalPID if form == FORM_POSITIONAL else VelocityPID)(*vars(gains).values(), TS)
    system = control.ss(plant_z)
    a, b, c = np.asarray(system.A), np.asarray(system.B).ravel(), np.asarray(system.C).ravel()
    x = np.zeros(a.shape[0])
    block, outputs = [], []
    for _ in t:
        y = float(c @ x)
        block.append(y)
        outputs.append(pid.update(1.0, y))
        x = a @ x + b * outputs[-1]
    assert np.max(np.abs(predicted - np.array(block))) < 1e-9
    assert np.max(np.abs(control.step_response(to_m, t).outputs - np.array(outputs))) < 1e-8


def test_the_discrete_plant_is_eq_60_for_an_integrator() -> None:
    """A lag far shorter than the period leaves the paper's T_s z^-1 / (1 - z^-1)."""
    plant_z = discrete_plant(Plant(1.0, 1e-7, 0.0, True), TS)
    t = np.arange(50) * TS
    u = np.sin(t)
    y = control.forced_response(plant_z, t, u).outputs
    expected = np.concatenate(([0.0], np.cumsum(TS * u)[:-1]))  # c[n] = c[n-1] + T_s m[n-1]
    assert np.max(np.abs(y - expected)) < 1e-6


# --------------------------------------------------------------------------- the log adapter


def _tlog(records: list[tuple[int, bytes]]) -> bytes:
    return b"".join(struct.pack(">Q", stamp) + packet for stamp, packet in records)


def test_a_tlog_becomes_the_series_and_garbage_is_counted(tmp_path: Path) -> None:
    sim, autopilot = Encoder(1, 1), Encoder(1, 1)
    records: list[tuple[int, bytes]] = []
    heartbeat = mav.MAVLink_heartbeat_message(
        mav.MAV_TYPE_SURFACE_BOAT, mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
        mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_SAFETY_ARMED, 15, 4, 3,
    )  # fmt: skip
    for k in range(100):
        t_usec = 1_000_000 + k * 30_000
        imu = ImuSample(t_usec, (0.0, 0.0, -9.81), (0.0, 0.0, 0.01 * k))
        records.append((t_usec, encode_sensor(sim, imu)))
        nozzle = math.nan if k == 50 else 0.5  # a hostile value: the previous one is kept
        command = ActuatorCommand(t_usec, 0.4, nozzle, 0.0)
        records.append((t_usec, encode_actuators(autopilot, command)))
        if k % 3 == 0:
            attitude = mav.MAVLink_attitude_message(t_usec // 1000, 0, 0, 0.01 * k, 0, 0, 0)
            records.append((t_usec, autopilot.encode(attitude)))
            position = mav.MAVLink_global_position_int_message(
                t_usec // 1000, 379838000, 237275000, 0, 0, 150, 0, 0, 0
            )
            records.append((t_usec, autopilot.encode(position)))
        if k % 33 == 0:
            records.append((t_usec, autopilot.encode(heartbeat)))
        if k == 70:
            records.append((t_usec, b"\x00\x01garbage\xfd\x09"))  # a damaged record
    path = tmp_path / "run.tlog"
    path.write_bytes(_tlog(records))
    data = read_tlog(path)
    s = data.series
    assert len(s) == 100 and s.ts == pytest.approx(0.03)
    assert np.all(s.nozzle == 0.5), "the NaN command is not taken"
    assert np.all(s.throttle == pytest.approx(0.4))
    assert s.yaw_rate_radps[10] == pytest.approx(0.1, abs=1e-6)
    # vx 150 cm/s northward, seen along a bow that turns at 0.33 rad/s
    ok = np.isfinite(s.speed_mps)
    assert np.max(np.abs(s.speed_mps[ok] - 1.5 * np.cos(s.heading_rad[ok]))) < 0.01
    assert data.bad_packets >= 1
    assert any("nozzle_nonfinite" in note for note in s.notes)
    assert s.engaged[-1]


def test_a_log_without_commands_is_a_clear_error(tmp_path: Path) -> None:
    heartbeat = Encoder(1, 1).encode(mav.MAVLink_heartbeat_message(11, 3, 0, 0, 3, 3))
    telemetry_only = tmp_path / "telemetry.tlog"
    telemetry_only.write_bytes(_tlog([(1_700_000_000_000_000 + k, heartbeat) for k in range(3)]))
    with pytest.raises(LogDataError, match="actuator commands"):
        read_tlog(telemetry_only)
    empty = tmp_path / "empty.tlog"
    empty.write_bytes(b"")
    with pytest.raises(LogError, match="empty"):
        read_tlog(empty)
    for args, message in (
        ([str(telemetry_only)], "actuator commands"),
        ([str(empty)], "empty file"),
        ([str(tmp_path / "missing.tlog")], "no such file"),
        (["--connect", "udpin:127.0.0.1:14550", str(empty)], "not both"),
    ):
        proc = subprocess.run(
            [sys.executable, "-m", "autopilot.tune", *args],
            capture_output=True,
            text=True,
            timeout=60,
            cwd=ROOT,
        )
        assert proc.returncode == 2
        assert message in proc.stderr and "Traceback" not in proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1
