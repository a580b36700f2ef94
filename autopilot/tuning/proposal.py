"""From a manoeuvre to proposed gains: identify both loops, design both PIDs, name the params.

`propose(series, settings)` is the whole of `python -m autopilot.tune LOG`
short of reading the log and printing: pure, so the live manoeuvre (`--connect`)
runs the same function on what it recorded, and shows and writes what it returns.

What is proposed, and from what:
- HDG_KP, HDG_KI, HDG_KD, HDG_FORM: the heading design on the Nomoto model at
  the design speed (its K and T from the speed schedule), checked at every
  identified speed (autopilot.tuning.design);
- SPD_KP, SPD_KI, SPD_KD, SPD_FORM: the speed design on the chosen speed model
  linearised at the design speed;
- CRUISE_THROTTLE: the throttle the speed model needs for CRUISE_SPEED in steady
  state, the feed-forward the speed PID adds its output to (in percent, as the
  parameter and ArduPilot Rover's have it).
A loop whose model is not usable gets no proposal, and the result says why.
Values outside the parameter table's ranges are refused, not clamped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from autopilot.control.pid import FORM_POSITIONAL, FORM_VELOCITY
from autopilot.params import PARAMETERS, Params
from autopilot.tuning.design import LoopDesign, Plant, Targets, design_loop
from autopilot.tuning.heading import HeadingModel, identify_heading
from autopilot.tuning.loop_sim import HeadingStep
from autopilot.tuning.series import Series
from autopilot.tuning.speed import SpeedModel, identify_speed

FORMS = {"positional": FORM_POSITIONAL, "velocity": FORM_VELOCITY}
HEADING_OVERSHOOT_PCT = 10.0  # a small step's, in the linear loop: the issue's limit
HEADING_SETTLING_S = 5.0
HEADING_REFERENCE_DEG = 5.0  # the small step (line-of-sight corrections are of this size)
# Steps through the autopilot's own loop (deg, overshoot target %): 90 deg as the
# heading-step scenario and a square's corners, at half the issue's 10 % for what the
# model misses; 20 deg as the zig-zag, where the D term's kick saturates the nozzle.
HEADING_STEPS = ((90.0, 5.0), (20.0, 10.0))
HEADING_STEP_S = 15.0  # simulated for this long
# Robustness of the heading loop on every identified plant (the design rule's step 2):
# the sensitivity peak Ms bounds how much any disturbance or model error is amplified
# (Ms 1.7 implies a gain margin of at least 7.3 dB and a phase margin of at least 34 deg
# whatever the loop's shape), and a load step at the nozzle, a steady yaw moment worth
# HEADING_LOAD_FRACTION of the nozzle's authority (the wind on the superstructure, a
# current across the hull), may leave at most HEADING_LOAD_ERROR_DEG of heading error.
# The load is in the nozzle's units because that is what any boat's jets can answer
# with: a hull that turns four times faster per degree of nozzle turns four times
# faster per newton-metre of wind too, and needs the same stiffness in nozzle per
# radian; a design on the reference step alone leaves such a boat soft.
HEADING_SENSITIVITY_PEAK = 1.7
HEADING_LOAD_FRACTION = 0.1
HEADING_LOAD_ERROR_DEG = 2.0
SPEED_OVERSHOOT_PCT = 5.0
# The speed loop runs under guidance's slower loops (station keeping's LOIT_KP, the
# approach's WP_ACCEL), which ask it to be well damped and settled in a few seconds, no
# faster: the gentlest gains that settle in this time are chosen (a faster speed loop
# chases the station keeper's commands, ahead and astern, and wanders off the point).
SPEED_SETTLING_S = 8.0
SPEED_REFERENCE_MPS = 0.5
SPEED_OUTPUT_LIMIT = 0.5  # throttle the PID may add to or take from the feed-forward
SIGNIFICANT = 4  # digits of a proposed value


@dataclass(frozen=True)
class TuneSettings:
    """What the design needs from the vehicle's parameters (defaults: the table's)."""

    form: int = FORM_POSITIONAL
    ctrl_ts: float = 0.03
    design_speed_mps: float = 1.5
    cruise_speed_mps: float = 1.5
    nozzle_max: float = 1.0
    nozzle_slew: float = 4.0
    heading_setpoint_slew_degps: float = 40.0

    @staticmethod
    def from_params(params: dict[str, float], form: int | None = None) -> TuneSettings:
        """From parameter values (a log's PARAM_VALUEs), each missing one at its default."""
        p = Params()
        for name, value in params.items():
            if name in p:
                p.set(name, value)  # a refused value keeps the default: the log is not trusted
        return TuneSettings(
            form=int(p["HDG_FORM"]) if form is None else form,
            ctrl_ts=p["CTRL_TS"],
            design_speed_mps=p["WP_SPEED"],
            cruise_speed_mps=p["CRUISE_SPEED"],
            nozzle_max=p["NOZZLE_MAX"],
            nozzle_slew=p["NOZZLE_SLEW"],
            heading_setpoint_slew_degps=p["HDG_SP_SLEW"],
        )

    def heading_targets(self) -> Targets:
        return Targets(
            overshoot_pct_max=HEADING_OVERSHOOT_PCT,
            settling_s_max=HEADING_SETTLING_S,
            reference_step=math.radians(HEADING_REFERENCE_DEG),
            reference_slew=math.radians(self.heading_setpoint_slew_degps),
            gain_max=_gain_max("HDG"),
            sensitivity_peak_max=HEADING_SENSITIVITY_PEAK,
            load_step=HEADING_LOAD_FRACTION * self.nozzle_max,
            load_error_max=math.radians(HEADING_LOAD_ERROR_DEG),
        )

    def heading_steps(self, plant: Plant) -> tuple[HeadingStep, ...]:
        """The steps through the autopilot's heading loop a design must pass: the large one
        first (its settling is what the design minimises), then the zig-zag's."""
        params = {
            "NOZZLE_MAX": self.nozzle_max,
            "NOZZLE_SLEW": self.nozzle_slew,
            "HDG_SP_SLEW": self.heading_setpoint_slew_degps,
        }
        return tuple(
            HeadingStep(
                plant,
                self.form,
                self.ctrl_ts,
                math.radians(step),
                self.design_speed_mps,
                HEADING_STEP_S,
                params,
                overshoot,
            )
            for step, overshoot in HEADING_STEPS
        )

    def speed_targets(self) -> Targets:
        return Targets(
            overshoot_pct_max=SPEED_OVERSHOOT_PCT,
            settling_s_max=SPEED_SETTLING_S,
            output_limit=SPEED_OUTPUT_LIMIT,
            reference_step=SPEED_REFERENCE_MPS,
            gain_max=_gain_max("SPD"),
            gentlest=True,
        )


def _gain_max(prefix: str) -> tuple[float, float, float]:
    specs = {spec.name: spec for spec in PARAMETERS}
    return specs[f"{prefix}_KP"].hi, specs[f"{prefix}_KI"].hi, specs[f"{prefix}_KD"].hi


@dataclass(frozen=True)
class Proposal:
    heading_model: HeadingModel
    speed_model: SpeedModel
    heading: LoopDesign | None
    speed: LoopDesign | None
    params: dict[str, float]  # name -> proposed value, only for what may be used
    refused: tuple[str, ...] = field(default=())  # why a loop or a value is not proposed
    settings: TuneSettings = field(default_factory=TuneSettings)
    warnings: tuple[str, ...] = field(default=())  # proposed, but short of a target

    @property
    def complete(self) -> bool:
        return self.heading is not None and self.speed is not None and not self.refused


def _round(value: float) -> float:
    return float(f"{value:.{SIGNIFICANT}g}")


def heading_plants(model: HeadingModel, design_speed_mps: float) -> list[Plant]:
    """The design speed's Nomoto model, then each usable speed bin's own."""
    at = model.at(design_speed_mps)
    lo, hi = model.speed_range_mps
    label = f"{min(max(design_speed_mps, lo), hi):.2f} m/s (design)"
    plants = [Plant(at.gain, at.time_constant_s, at.dead_time_s, True, label)]
    for b in model.usable_bins:
        assert b.fit is not None
        m = b.fit.model
        plants.append(
            Plant(m.gain, m.time_constant_s, m.dead_time_s, True, f"{b.speed_mps:.2f} m/s")
        )
    return plants


def speed_plants(model: SpeedModel, design_speed_mps: float) -> list[Plant]:
    """The speed model linearised at the design speed, and at the ends of the data's range."""
    lo, hi = model.speed_range_mps
    speeds = [min(max(design_speed_mps, max(lo, 0.3)), hi)]
    speeds += [v for v in (max(lo, 0.5 * design_speed_mps), hi) if abs(v - speeds[0]) > 0.1]
    plants = []
    for i, v in enumerate(speeds):
        m = model.linear_at(v)
        label = f"{v:.2f} m/s" + (" (design)" if i == 0 else "")
        plants.append(Plant(m.gain, m.time_constant_s, m.dead_time_s, False, label))
    return plants


def propose(series: Series, settings: TuneSettings | None = None) -> Proposal:
    settings = settings or TuneSettings()
    heading_model = identify_heading(series)
    speed_model = identify_speed(series)
    refused: list[str] = []
    warnings: list[str] = []
    params: dict[str, float] = {}
    heading = speed = None
    if heading_model.usable:
        plants = heading_plants(heading_model, settings.design_speed_mps)
        heading = design_loop(
            plants,
            settings.form,
            settings.ctrl_ts,
            settings.heading_targets(),
            settings.heading_steps(plants[0]),
        )
        _take(params, refused, warnings, "HDG", heading)
    else:
        refused += [f"heading: {i.text}" for i in heading_model.issues]
    if speed_model.usable:
        speed = design_loop(
            speed_plants(speed_model, settings.design_speed_mps),
            settings.form,
            settings.ctrl_ts,
            settings.speed_targets(),
        )
        _take(params, refused, warnings, "SPD", speed)
        _value(
            params,
            refused,
            "CRUISE_THROTTLE",
            100.0 * speed_model.cruise_throttle(settings.cruise_speed_mps),  # a percentage
        )
    else:
        refused += [f"speed: {i.text}" for i in speed_model.issues]
    return Proposal(
        heading_model,
        speed_model,
        heading,
        speed,
        params,
        tuple(refused),
        settings,
        tuple(warnings),
    )


_SPECS = {spec.name: spec for spec in PARAMETERS}


def _value(params: dict[str, float], refused: list[str], name: str, value: float) -> None:
    value = _round(value)
    reason = _SPECS[name].check(value)
    if reason is None:
        params[name] = value
    else:
        refused.append(f"not proposed: {reason}")


def _take(
    params: dict[str, float],
    refused: list[str],
    warnings: list[str],
    prefix: str,
    design: LoopDesign,
) -> None:
    """The design's gains as parameters, when they are admissible (a design that only misses
    its settling target is still proposed: the boat allows no faster loop, and says so)."""
    loop = "heading" if prefix == "HDG" else "speed"
    if not design.admissible:
        refused += [f"{loop}: no admissible gains: {r}" for r in design.reasons]
        return
    warnings += [f"{loop}: {r}" for r in design.reasons]
    gains = design.gains
    for suffix, value in (("KP", gains.kp), ("KI", gains.ki), ("KD", gains.kd)):
        _value(params, refused, f"{prefix}_{suffix}", value)
    params[f"{prefix}_FORM"] = float(design.form)
